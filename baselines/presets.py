"""The baselines' presets, derived from one another by ``dataclasses.replace``.

:data:`PAPER` (the paper's settings, Sec. III-C and IV, with the residual head) is the root;
:data:`QUICK` (``train --quick``, ``tables --quick``) and the demo's runs
(:func:`demo_run`) derive from it, :func:`learning_run` adds the inputs that let the networks
learn. The run configuration itself (:class:`~baselines.config.RunConfig` and its parts) is
:mod:`baselines.config`; nothing here is copied field by field.

Example:
    >>> PAPER.model.hidden_size, QUICK.model.hidden_size
    (256, 32)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from baselines.config import Feed, ModelKind, RunConfig

__all__ = [
    "IMU_ONLY_WEIGHT_DECAY",
    "PAPER",
    "POOLED_KINDS",
    "QUICK",
    "TwinSpec",
    "demo_base",
    "demo_run",
    "is_paper_setup",
    "learning_run",
    "learning_window",
    "paper_setup",
]


@dataclass(frozen=True)
class TwinSpec:
    """A small synthetic twin simulated when a root holds no recordings.

    Attributes:
        subjects: Subjects simulated (comma separated).
        duration_s: Length of each sequence [s].
        seed: Seed of the twin.
    """

    subjects: str = "A,B,C,D,E,F,G,H,I,J"
    duration_s: float = 90.0
    seed: int = 0


#: The paper's settings (Sec. III-C, IV) with the residual head; every preset derives from it.
PAPER = RunConfig()

#: ``--quick``: tiny networks and short epochs.
QUICK = replace(
    PAPER,
    model=replace(PAPER.model, hidden_size=32, d_model=32, nhead=4, dim_feedforward=64),
    optim=replace(PAPER.optim, epochs=2, batch_size=16, max_steps_per_epoch=25),
)


#: Weight decay of the ``imu-only`` runs of the demo and the tables (:func:`learning_run`).
IMU_ONLY_WEIGHT_DECAY = 1e-2


#: Model kinds whose runs with a bias input read the whole window pooled (``learning_run``);
#: the others keep the paper's last ``w = 10`` samples. Chosen on validation subject C at the
#: demo's sizes (``python -m benchmarks.select_baselines --size demo --kind K --seeds 3
#: --variants "TF current,TF last"``, docs/BASELINES.md): the LSTM's truth RMS 0.0139 vs
#: 0.0175 m/s^2 and 0.89 vs 1.40 mrad/s, beyond the seed spread; the Transformer's a tie
#: (0.0201 vs 0.0202, 1.785 vs 1.785), so it keeps the paper's setting.
POOLED_KINDS: tuple[ModelKind, ...] = ("lstm",)


def learning_window(config: RunConfig, feed: Feed) -> RunConfig:
    """``config`` with the input window :func:`learning_run` gives its model kind and feed.

    ``pooled`` for ``imu-only`` and for the kinds in :data:`POOLED_KINDS`, else the paper's
    (:data:`PAPER`'s ``input_window``).
    """
    pooled = feed == "imu-only" or config.model.kind in POOLED_KINDS
    window = "pooled" if pooled else PAPER.data.sample.input_window
    return config.with_data(sample=replace(config.data.sample, input_window=window))


def learning_run(config: RunConfig, feed: Feed) -> RunConfig:
    """``config`` for ``feed`` with the inputs that let the networks learn (demo, tables).

    Not in the paper. First chosen by comparing the test subject D (issue 15: not a
    selection); re-checked on validation subject C by ``benchmarks/select_baselines.py``
    (docs/BASELINES.md, "Selection on validation only"): the Kalman anchor is confirmed, the
    pooled window for the LSTM at the demo's sizes (:data:`POOLED_KINDS`), the imu-only
    choices are not confirmed (every imu-only variant is below the static start at the
    sweep's size):

    - with a bias input: the ``kalman`` anchor (the residual head starts from the causal
      Kalman prediction) and, for the LSTM, the whole window pooled into ``w`` chunks
      (``input_window="pooled"``), so the head sees the window's mean motion
      (:func:`learning_window`);
    - ``imu-only``: the pooled window, the running-mean ``context`` row, the
      ``linear_skip`` and weight decay :data:`IMU_ONLY_WEIGHT_DECAY` at half the learning
      rate (24 training recordings: the network must not memorize them).

    The window depends on the model kind: set the kind first (``with_kind``), or apply
    :func:`learning_window` after changing it.
    """
    run = learning_window(config.with_data(feed=feed), feed)
    if feed != "imu-only":
        return run.with_data(anchor="kalman")
    run = run.with_data(context=True).with_model(linear_skip=True)
    return run.with_optim(weight_decay=IMU_ONLY_WEIGHT_DECAY, lr=config.optim.lr / 2)


def demo_base(kind: ModelKind) -> RunConfig:
    """The demo's sizes for one model kind, before :func:`learning_run`'s inputs.

    Small networks (LSTM 2x64; Transformer d_model 64, 4 heads, FF 128), 30 epochs of
    batch 16 at lr 2e-3 on one thread; the Transformer trains on histories of 50 windows
    with stride 25 (more samples from the 90 s twin sequences).
    """
    base = replace(
        PAPER,
        model=replace(PAPER.model, hidden_size=64, d_model=64, nhead=4, dim_feedforward=128),
        optim=replace(PAPER.optim, epochs=30, batch_size=16, lr=2e-3, threads=1),
    )
    if kind == "transformer":
        return base.with_kind("transformer", history=50, stride=25)
    return base.with_kind(kind)


def demo_run(kind: ModelKind, feed: Feed = "teacher-forced") -> RunConfig:
    """The demo's run of one model kind and feed: :func:`demo_base` with :func:`learning_run`."""
    return learning_run(demo_base(kind), feed)


def paper_setup(config: RunConfig) -> RunConfig:
    """``config`` with the paper's own inputs and head (the "as in the paper" rows).

    The plain head (output = head, no residual), the previous window's ground-truth label
    as the bias input (``anchor="previous"``), the last ``w = 10`` samples of the window
    (``input_window="last"``), no context row, no linear skip; teacher-forced training.
    Sizes, epochs and the optimizer stay ``config``'s, so the rows differ from the improved
    variants only by what the paper specifies.
    """
    sample = replace(config.data.sample, input_window="last", input_samples=10)
    run = config.with_data(feed="teacher-forced", sample=sample, anchor="previous", context=False)
    return run.with_model(head="plain", linear_skip=False).with_optim(
        weight_decay=PAPER.optim.weight_decay
    )


def is_paper_setup(config: RunConfig) -> bool:
    """Whether a run has the paper's inputs and head (:func:`paper_setup`)."""
    data, model = config.data, config.model
    return (
        model.head == "plain"
        and not model.linear_skip
        and data.anchor == "previous"
        and not data.context
        and data.sample.input_window == "last"
        and data.sample.input_samples == 10
    )
