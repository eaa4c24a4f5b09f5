"""The one configuration of the baselines: data, ground truth, model, optimiser.

:class:`RunConfig` composes four parts, each the only owner of its fields:

- :class:`DataConfig`: the dataset root, the split protocol, the IMU, the sample layout
  (:class:`~helmetposer_data.config.SampleSettings`: history, stride, input window, frame,
  label), the ground-truth settings (:class:`~helmetposer_data.config.GroundTruthConfig`:
  they pick the prepared slot the run reads) and the **bias feed** (:data:`FEEDS`).
- :class:`ModelConfig`: the architecture (kind, sizes, residual or plain head).
- :class:`OptimConfig`: epochs, batches, learning rate, seed, device, threads.
- :class:`RunConfig`: the three plus the output folder and run switches.

Every preset is derived from :data:`PAPER` (the paper's settings with the residual head) by
``dataclasses.replace``: :data:`QUICK` (``train --quick``, ``tables --quick``) and the
demo's runs (:func:`demo_run`). Nothing is copied field by field.

The three feeds (``DataConfig.feed``) say what the network gets as its bias input:

- ``teacher-forced`` (the paper): the previous window's ground-truth bias;
- ``autoregressive`` (deployable): the ground truth only for the first window, then the
  network's own previous prediction; trained like teacher-forced, the validation loss that
  picks ``best.pt`` is computed autoregressively;
- ``imu-only``: no bias input at all, in training and evaluation.

Two data options expose what a network can learn beyond the bias it is handed (not in the
paper; ``baselines.steps``):

- ``anchor``: the bias input and the residual head's starting point. ``previous`` (the
  paper): the previous window's bias; ``kalman``: the causal Kalman prediction over the
  past labels (the ``causal Kalman`` reference row), so a residual head only has to learn
  what the labels' filter cannot know: the motion-dependent error of window ``k``.
- ``context``: one more input row per step, the running mean of the IMU windows since the
  recording's start (causal, IMU only): the long-run average that shows the turn-on bias.

Example:
    >>> from baselines.presets import PAPER, QUICK
    >>> QUICK.model.hidden_size, PAPER.model.hidden_size
    (32, 256)
    >>> PAPER.with_kind("transformer").data.sample.resolved_history
    100
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, TypeVar, cast, get_args

from helmetposer_data.config import (
    ConfigError,
    GroundTruthConfig,
    SampleSettings,
    read_settings_file,
)
from helmetposer_data.errors import HelmetPoserError

__all__ = [
    "ANCHORS",
    "FEEDS",
    "HEADS",
    "MODEL_KINDS",
    "Anchor",
    "BaselineConfigError",
    "DataConfig",
    "Feed",
    "Head",
    "ModelConfig",
    "ModelKind",
    "OptimConfig",
    "RunConfig",
    "training_feeds",
]

Feed = Literal["teacher-forced", "autoregressive", "imu-only"]
#: The three bias feeds (evaluation protocols), see the module docstring.
FEEDS: tuple[Feed, ...] = get_args(Feed)
Head = Literal["residual", "plain"]
#: ``residual``: output = previous bias + head (persistence is the starting point);
#: ``plain``: the paper's head, output = head.
HEADS: tuple[Head, ...] = get_args(Head)
Anchor = Literal["previous", "kalman"]
#: ``previous``: the previous window's bias (the paper); ``kalman``: the causal Kalman
#: prediction over the past biases (module docstring).
ANCHORS: tuple[Anchor, ...] = get_args(Anchor)
ModelKind = Literal["lstm", "transformer"]
MODEL_KINDS: tuple[ModelKind, ...] = get_args(ModelKind)

#: JSON-ready values of a configuration dict.
ConfigValue = str | int | float | bool | None | list["ConfigValue"] | dict[str, "ConfigValue"]


def training_feeds(feeds: Iterable[Feed]) -> list[Feed]:
    """The feeds to train for ``feeds``.

    One pair with a bias input serves both ``teacher-forced`` and ``autoregressive``
    (trained teacher-forced); ``imu-only`` needs its own.
    """
    wanted = set(feeds)
    out: list[Feed] = []
    if {"teacher-forced", "autoregressive"} & wanted:
        out.append("teacher-forced")
    if "imu-only" in wanted:
        out.append("imu-only")
    return out


class BaselineConfigError(HelmetPoserError, ValueError):
    """A baselines setting out of range, or two settings that contradict each other."""


def _check(problems: list[str], owner: str) -> None:
    if problems:
        raise BaselineConfigError(f"invalid {owner}: " + "; ".join(problems))


def _positive(value: object, name: str, problems: list[str]) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        problems.append(f"{name} must be a positive integer, not {value!r}")


@dataclass(frozen=True)
class ModelConfig:
    """The architecture of both networks (accelerometer and gyroscope).

    The sizes are the paper's: LSTM 2 layers x 256 hidden, unidirectional; Transformer with
    8 heads, 2 encoder and 2 decoder layers, ``d_model`` 512, feed-forward 2048.

    Attributes:
        kind: ``"lstm"`` or ``"transformer"``.
        head: ``"residual"`` (default, not in the paper: output = previous bias + head) or
            ``"plain"`` (the paper's). Without a bias input (``imu-only``) both are plain.
        hidden_size: LSTM hidden size.
        num_layers: LSTM layers.
        d_model: Transformer width.
        nhead: Transformer heads.
        num_encoder_layers: Transformer encoder layers.
        num_decoder_layers: Transformer decoder layers.
        dim_feedforward: Transformer feed-forward width.
        dropout: Dropout; None: 0 between LSTM layers, 0.1 in the Transformer.
        causal_encoder: The Transformer's prediction for step ``k`` sees IMU windows ``<= k``
            only (an online predictor).
        linear_skip: Add a linear map of the step's input (IMU rows and bias input) to the
            head's output (not in the paper): the motion-dependent sensor error is linear in
            the window's mean motion, so this path learns it with few parameters.
    """

    kind: ModelKind = "lstm"
    head: Head = "residual"
    hidden_size: int = 256
    num_layers: int = 2
    d_model: int = 512
    nhead: int = 8
    num_encoder_layers: int = 2
    num_decoder_layers: int = 2
    dim_feedforward: int = 2048
    dropout: float | None = None
    causal_encoder: bool = True
    linear_skip: bool = False

    def __post_init__(self) -> None:
        problems: list[str] = []
        if self.kind not in MODEL_KINDS:
            problems.append(f"model kind {self.kind!r} is unknown; use 'lstm' or 'transformer'")
        if self.head not in HEADS:
            problems.append(f"head {self.head!r} is unknown; use 'residual' or 'plain'")
        for name in ("hidden_size", "num_layers", "d_model", "nhead", "dim_feedforward"):
            _positive(getattr(self, name), name, problems)
        if self.kind == "transformer" and self.d_model % max(1, self.nhead):
            problems.append(
                f"d_model {self.d_model} is not divisible by nhead {self.nhead}; "
                "choose d_model as a multiple of the number of heads"
            )
        if self.dropout is not None and not 0 <= self.dropout < 1:
            problems.append(f"dropout must be in [0, 1), not {self.dropout}")
        _check(problems, "ModelConfig")

    @property
    def residual(self) -> bool:
        """Whether the head adds the previous bias."""
        return self.head == "residual"

    @property
    def resolved_dropout(self) -> float:
        """The dropout used (the kind's default when ``dropout`` is None)."""
        if self.dropout is not None:
            return self.dropout
        return 0.0 if self.kind == "lstm" else 0.1

    def describe(self, both_kinds: bool = False) -> str:
        """One line for captions (``both_kinds``: the sizes of the LSTM and the Transformer)."""
        lstm = f"LSTM {self.num_layers}x{self.hidden_size}"
        transformer = (
            f"Transformer d_model {self.d_model} / {self.nhead} heads / FF "
            f"{self.dim_feedforward} ({self.num_encoder_layers}+{self.num_decoder_layers})"
        )
        if both_kinds:
            size = f"{lstm}, {transformer}"
        else:
            size = lstm if self.kind == "lstm" else transformer
        skip = " + linear skip" if self.linear_skip else ""
        return f"{size}, {self.head} head{skip}"


@dataclass(frozen=True)
class DataConfig:
    """Which data a run trains or evaluates on, and how the bias input is fed.

    Attributes:
        root: Dataset root (None: ``helmetposer_data.layout.default_root()``).
        protocol: Split preset or list spec of :mod:`helmetposer_data.splits`.
        imu: IMU of every split; None: the protocol's IMU of each split. A protocol whose
            splits use different IMUs (``cross_imu``) decides itself.
        sample: Sample layout (kind, history, stride, input window, frame, label). A
            protocol reading two IMUs always uses the helmet frame (``frame="helmet"``).
        groundtruth: Ground-truth settings; they select the prepared slot read (and built).
        feed: ``teacher-forced``, ``autoregressive`` or ``imu-only`` (module docstring).
        anchor: The bias input: ``previous`` (the paper) or ``kalman`` (module docstring).
        context: Add the running-mean row to every step's input (module docstring).
    """

    root: str | None = None
    protocol: str = "paper"
    imu: str | None = None
    sample: SampleSettings = field(default_factory=SampleSettings)
    groundtruth: GroundTruthConfig = field(default_factory=GroundTruthConfig)
    feed: Feed = "teacher-forced"
    anchor: Anchor = "previous"
    context: bool = False

    def __post_init__(self) -> None:
        problems: list[str] = []
        if self.feed not in FEEDS:
            problems.append(f"feed {self.feed!r} is unknown; use one of {list(FEEDS)}")
        if self.anchor not in ANCHORS:
            problems.append(f"anchor {self.anchor!r} is unknown; use one of {list(ANCHORS)}")
        if self.sample.kind == "preintegration":
            problems.append(
                "sample kind 'preintegration' has no history; use 'lstm' or 'transformer'"
            )
        if self.sample.input_samples > self.groundtruth.window_intervals + 1:
            problems.append(
                f"input_samples {self.sample.input_samples} exceeds the "
                f"{self.groundtruth.window_intervals + 1} samples of a window"
            )
        if self.sample.label == "intrinsics_corrected":
            problems.append(
                "label 'intrinsics_corrected' is the bias of intrinsics-corrected measurements, "
                "but the baselines score Δα on the raw ones; use label 'per_window'"
            )
        if self.sample.label == "denoised_track" and self.feed != "imu-only":
            # The baselines build their bias inputs (previous label, Kalman anchor) from the
            # label series itself; the two-sided denoised track would hand them the target.
            problems.append(
                "label 'denoised_track' with a bias input would feed the network the two-sided "
                "track (the target and the future); use label 'per_window' or feed 'imu-only'"
            )
        _check(problems, "DataConfig")

    @property
    def bias_input(self) -> bool:
        """Whether the networks get a bias input (every feed but ``imu-only``)."""
        return self.feed != "imu-only"

    @property
    def step_samples(self) -> int:
        """IMU samples per step the network sees (``all``: the whole window)."""
        if self.sample.input_window == "all":
            return self.groundtruth.window_intervals + 1
        return self.sample.input_samples

    @property
    def step_rows(self) -> int:
        """6-channel rows of a step's input: the IMU samples, plus the context row."""
        return self.step_samples + int(self.context)

    def describe(self) -> str:
        """One line for captions."""
        s = self.sample
        window = f"w={s.input_samples}" if s.input_window != "all" else "whole window"
        gt = self.groundtruth.describe()
        anchor = f", anchor {self.anchor}" if self.bias_input else ""
        context = ", running-mean context" if self.context else ""
        return (
            f"protocol {self.protocol}, feed {self.feed}{anchor}{context}, history "
            f"{s.resolved_history}, {window} ({s.input_window}), frame {s.frame}, label "
            f"{s.label}, ground truth: {gt}"
        )


@dataclass(frozen=True)
class OptimConfig:
    """How long and how a run trains.

    Attributes:
        epochs: Total epochs (a resumed run continues up to this number).
        batch_size: Samples per batch (per process under DDP).
        lr: Adam learning rate.
        weight_decay: Adam weight decay.
        grad_clip: Max gradient norm per network; 0 disables clipping.
        seed: Seed of torch, numpy, python and the data order.
        device: ``cpu``, ``cuda`` or ``auto``.
        num_workers: DataLoader workers.
        threads: torch CPU threads for the run (None: torch's default); restored after.
        max_steps_per_epoch: Stop an epoch after this many batches (None: all).
    """

    epochs: int = 200
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    seed: int = 0
    device: str = "cpu"
    num_workers: int = 0
    threads: int | None = None
    max_steps_per_epoch: int | None = None

    def __post_init__(self) -> None:
        problems: list[str] = []
        for name in ("epochs", "batch_size"):
            _positive(getattr(self, name), name, problems)
        if self.device not in ("cpu", "cuda", "auto"):
            problems.append(f"device {self.device!r} is unknown; use cpu, cuda or auto")
        if not self.lr > 0:
            problems.append(f"lr must be > 0, not {self.lr}")
        _check(problems, "OptimConfig")

    def describe(self) -> str:
        """One line for captions."""
        cap = (
            f", at most {self.max_steps_per_epoch} batches/epoch"
            if self.max_steps_per_epoch
            else ""
        )
        return f"{self.epochs} epochs, batch {self.batch_size}, lr {self.lr}{cap}"


@dataclass(frozen=True)
class RunConfig:
    """One training run: data, model, optimiser, and where it writes.

    Attributes:
        data: The data and the bias feed.
        model: The architecture.
        optim: The optimisation.
        out: Output folder of checkpoints and losses (None: not set yet).
        resume: Continue from ``out/last.pt`` when it exists.
        progress: Show tqdm bars.
        plots: Write ``losses.png`` (with matplotlib; about 1 s per run).
    """

    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    out: str | None = None
    resume: bool = False
    progress: bool = True
    plots: bool = True

    def __post_init__(self) -> None:
        if self.data.sample.kind != self.model.kind:
            raise BaselineConfigError(
                f"the model is a {self.model.kind} but the samples are {self.data.sample.kind} "
                "histories; use RunConfig.with_kind() to change both"
            )

    def with_kind(
        self, kind: ModelKind, *, history: int | None = None, stride: int | None = None
    ) -> RunConfig:
        """The same run with another model kind (and its sample layout)."""
        sample = replace(self.data.sample, kind=kind, history=history, stride=stride)
        return replace(
            self, data=replace(self.data, sample=sample), model=replace(self.model, kind=kind)
        )

    def with_data(self, **changes: object) -> RunConfig:
        """The same run with ``DataConfig`` fields replaced."""
        return replace(self, data=replace(self.data, **changes))  # type: ignore[arg-type]

    def with_optim(self, **changes: object) -> RunConfig:
        """The same run with ``OptimConfig`` fields replaced."""
        return replace(self, optim=replace(self.optim, **changes))  # type: ignore[arg-type]

    def with_model(self, **changes: object) -> RunConfig:
        """The same run with ``ModelConfig`` fields replaced."""
        return replace(self, model=replace(self.model, **changes))  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, ConfigValue]:
        """Nested plain-Python form (stored in checkpoints; :meth:`from_dict` inverts it)."""
        data = dataclasses.asdict(self)
        plain: dict[str, ConfigValue] = json.loads(json.dumps(data))  # tuples -> lists
        return plain

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> RunConfig:
        """Inverse of :meth:`to_dict`.

        Raises:
            BaselineConfigError: Unknown keys or invalid values.
        """
        try:
            part = _section(data, "data")
            data_config = _build(
                DataConfig,
                part,
                sample=SampleSettings.from_dict(_section(part, "sample")),
                groundtruth=GroundTruthConfig.from_dict(_section(part, "groundtruth")),
            )
            return _build(
                cls,
                data,
                data=data_config,
                model=_build(ModelConfig, _section(data, "model")),
                optim=_build(OptimConfig, _section(data, "optim")),
            )
        except (TypeError, ConfigError) as exc:
            raise BaselineConfigError(f"cannot rebuild a RunConfig: {exc}") from None

    def describe(self) -> str:
        """One line for captions."""
        return f"{self.model.describe()}; {self.optim.describe()}; {self.data.describe()}"


def _section(data: Mapping[str, object], key: str) -> Mapping[str, object]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise BaselineConfigError(f"configuration section {key!r} must be a mapping")
    return value


_T = TypeVar("_T")


def _build(cls: Callable[..., _T], values: Mapping[str, object], **nested: object) -> _T:
    """``cls(**values)`` with the nested sections replaced by ``nested``; unknown keys raise."""
    names = {f.name for f in dataclasses.fields(cast(type, cls))}
    unknown = set(values) - names
    if unknown:
        raise BaselineConfigError(
            f"unknown {getattr(cls, '__name__', cls)} keys {sorted(unknown)}; "
            f"valid keys: {sorted(names)}"
        )
    return cls(**{**{k: v for k, v in values.items() if k not in nested}, **nested})


_MOVED_TO_PRESETS = (
    "IMU_ONLY_WEIGHT_DECAY",
    "PAPER",
    "QUICK",
    "TwinSpec",
    "demo_run",
    "learning_run",
)


def load_groundtruth_config(path: str | Path) -> GroundTruthConfig:
    """Deprecated: :func:`helmetposer_data.config.read_settings_file` (one reader for all)."""
    warnings.warn(
        "baselines.config.load_groundtruth_config is helmetposer_data.config.read_settings_file "
        "(goes in the next release)",
        DeprecationWarning,
        stacklevel=2,
    )
    return read_settings_file(path)


def __getattr__(name: str) -> object:
    if name in _MOVED_TO_PRESETS:
        warnings.warn(
            f"baselines.config.{name} moved to baselines.presets.{name} (the presets apart "
            "from the run configuration); the old name goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        import baselines.presets

        return getattr(baselines.presets, name)
    raise AttributeError(f"module 'baselines.config' has no attribute {name!r}")
