"""Options shared by the baselines' command lines (``train``, ``evaluate``, ``tables``, ``demo``).

Every option that is not given keeps the value of the preset it starts from
(:data:`baselines.presets.PAPER`, ``--quick``: :data:`~baselines.presets.QUICK`, the demo's
:func:`~baselines.presets.demo_run`, the tables' plans), so the presets stay the one owner of
the defaults. The ground-truth options (``--settings``, ``--gravity``, ``--window-intervals``,
``--intrinsics``, ``--corrected-labels``) are :mod:`helmetposer_data.options`', the same as
``prepare``'s and ``export``'s.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from baselines.config import ANCHORS, FEEDS, HEADS, Feed, RunConfig
from helmetposer_data.config import DEPRECATED_LABELS, FRAMES, INPUT_WINDOWS, LABELS
from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.options import (
    add_groundtruth_options,
    groundtruth_from_options,
    warn_renamed_option,
)

__all__ = [
    "USER_ERRORS",
    "add_anchor_option",
    "add_groundtruth_options",
    "add_input_options",
    "add_model_options",
    "add_optim_options",
    "add_sample_options",
    "model_changes",
    "optim_changes",
    "overrides",
    "parse_feeds",
    "sample_changes",
]

#: What a command line prints as ``error: ...`` (exit 2) instead of a traceback: every error
#: of the package says what was wrong and what to do.
USER_ERRORS: tuple[type[Exception], ...] = (HelmetPoserError,)


def parse_feeds(text: str) -> tuple[Feed, ...]:
    """Parse ``--feeds a,b``: the feeds named, each one of :data:`~baselines.config.FEEDS`."""
    chosen = tuple(f.strip() for f in text.split(",") if f.strip())
    unknown = [f for f in chosen if f not in FEEDS]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(
            f"feeds {unknown or text!r}: choose from {','.join(FEEDS)}"
        )
    return chosen  # type: ignore[return-value]


def _label_option(text: str) -> str:
    """``--label``: a label of :data:`~helmetposer_data.config.LABELS`; old values warn."""
    if text in DEPRECATED_LABELS:
        warn_renamed_option(f"--label {text}", f"--label {DEPRECATED_LABELS[text]}")
        return DEPRECATED_LABELS[text]
    return text


def add_sample_options(p: argparse.ArgumentParser) -> None:
    """Add the sample-layout options (history, stride, input window, frame, label)."""
    g = p.add_argument_group("samples")
    g.add_argument(
        "--history",
        type=int,
        default=None,
        help="windows per sample (default: lstm 32, transformer 100)",
    )
    g.add_argument("--stride", type=int, default=None, help="windows between samples")
    g.add_argument(
        "--input-samples",
        dest="input_samples",
        type=int,
        default=None,
        help="w: IMU samples of each pre-integration window fed per step (10)",
    )
    # the older name of --input-samples (one release): "window" says neither which nor what
    g.add_argument("--window", dest="window_samples", type=int, help=argparse.SUPPRESS)
    g.add_argument(
        "--input-window",
        choices=INPUT_WINDOWS,
        default=None,
        help="last: the last w samples (paper); all: every sample; pooled: the "
        "whole window averaged into w chunks",
    )
    g.add_argument(
        "--frame",
        choices=FRAMES,
        default=None,
        help="imu (paper) or helmet (cross-IMU protocols always use helmet)",
    )
    g.add_argument(
        "--label",
        type=_label_option,
        choices=LABELS,
        default=None,
        help="per_window: the Eq. 10 label of each window (paper); denoised_track: the "
        "denoised bias track; intrinsics_corrected: the bias of intrinsics-corrected "
        "measurements",
    )


def sample_changes(args: argparse.Namespace) -> dict[str, object]:
    """The :class:`~helmetposer_data.config.SampleSettings` fields the options give."""
    keys = ("input_samples", "input_window", "frame", "label")
    changes = {k: getattr(args, k) for k in keys if getattr(args, k) is not None}
    if getattr(args, "window_samples", None) is not None:
        warn_renamed_option(
            "--window", "--input-samples (the samples of each pre-integration window fed per step)"
        )
        changes.setdefault("input_samples", args.window_samples)
    return changes


def add_optim_options(p: argparse.ArgumentParser) -> None:
    """Add the optimisation options (epochs, batch, learning rate, seed, device)."""
    g = p.add_argument_group("optimisation")
    g.add_argument("--epochs", type=int, default=None)
    g.add_argument("--batch-size", type=int, default=None, help="per process")
    g.add_argument("--lr", type=float, default=None)
    g.add_argument("--weight-decay", type=float, default=None)
    g.add_argument("--grad-clip", type=float, default=None, help="max grad norm; 0 disables")
    g.add_argument("--seed", type=int, default=None)
    g.add_argument("--device", choices=["cpu", "cuda", "auto"], default=None)
    g.add_argument("--num-workers", type=int, default=None)
    g.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    g.add_argument("--max-steps-per-epoch", type=int, default=None)


def optim_changes(args: argparse.Namespace) -> dict[str, object]:
    """The :class:`~baselines.config.OptimConfig` fields the options give."""
    keys = (
        "epochs",
        "batch_size",
        "lr",
        "weight_decay",
        "grad_clip",
        "seed",
        "device",
        "num_workers",
        "threads",
        "max_steps_per_epoch",
    )
    return {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}


def add_model_options(p: argparse.ArgumentParser) -> None:
    """Add the architecture options (head, sizes, dropout, linear skip)."""
    g = p.add_argument_group("model")
    g.add_argument(
        "--head",
        choices=HEADS,
        default=None,
        help="residual (default: output = previous bias + head) or plain (paper)",
    )
    g.add_argument(
        "--paper-head",
        dest="head",
        action="store_const",
        const="plain",
        help="same as --head plain",
    )
    g.add_argument("--hidden-size", type=int, default=None, help="LSTM hidden size (256)")
    g.add_argument("--num-layers", type=int, default=None, help="LSTM layers (2)")
    g.add_argument("--d-model", type=int, default=None, help="Transformer width (512)")
    g.add_argument("--nhead", type=int, default=None, help="Transformer heads (8)")
    g.add_argument("--num-encoder-layers", type=int, default=None)
    g.add_argument("--num-decoder-layers", type=int, default=None)
    g.add_argument("--dim-feedforward", type=int, default=None, help="Transformer FF (2048)")
    g.add_argument(
        "--dropout", type=float, default=None, help="dropout (default: LSTM 0, Transformer 0.1)"
    )
    g.add_argument(
        "--linear-skip",
        action="store_const",
        const=True,
        default=None,
        help="add a linear map of each step's input to the head (not in the paper)",
    )
    g.add_argument(
        "--non-causal-encoder",
        dest="causal_encoder",
        action="store_const",
        const=False,
        default=None,
        help="let the Transformer attend to later IMU windows of the history",
    )


def model_changes(args: argparse.Namespace) -> dict[str, object]:
    """The :class:`~baselines.config.ModelConfig` fields the options give."""
    keys = (
        "head",
        "hidden_size",
        "num_layers",
        "d_model",
        "nhead",
        "num_encoder_layers",
        "num_decoder_layers",
        "dim_feedforward",
        "dropout",
        "causal_encoder",
        "linear_skip",
    )
    return {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}


def add_anchor_option(p: argparse.ArgumentParser) -> None:
    """Add ``--anchor`` (previous bias or causal Kalman prediction)."""
    p.add_argument(
        "--anchor",
        choices=ANCHORS,
        default=None,
        help="bias input and residual start: previous (the paper: the previous bias) or "
        "kalman (the causal Kalman prediction over the past biases)",
    )


def add_input_options(p: argparse.ArgumentParser) -> None:
    """Add ``--anchor`` and ``--input-window`` (the demo's and the tables' inputs)."""
    add_anchor_option(p)
    p.add_argument(
        "--input-window",
        choices=INPUT_WINDOWS,
        default=None,
        help="last (the paper's last w samples), all, or pooled (default here: the whole "
        "window averaged into w chunks)",
    )


def overrides(config: RunConfig, args: argparse.Namespace) -> RunConfig:
    """``config`` with the model, optimiser, ground-truth and input options given."""
    config = config.with_model(**model_changes(args)).with_optim(**optim_changes(args))
    config = config.with_data(groundtruth=groundtruth_from_options(args, config.data.groundtruth))
    if args.input_window is not None:
        sample = replace(config.data.sample, input_window=args.input_window)
        config = config.with_data(sample=sample)
    if args.anchor is not None and config.data.bias_input:
        config = config.with_data(anchor=args.anchor)
    return config
