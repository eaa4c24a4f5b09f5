"""The ground-truth options of every command line, one definition (prepare, export, baselines).

``--settings FILE.json`` (a :meth:`GroundTruthConfig.to_dict` object or a prepared slot's
``settings.json``), then ``--gravity``, ``--window-intervals``, ``--intrinsics`` and
``--corrected-labels`` on top. The settings select the prepared slot a command reads or builds
(``ROOT/prepared/<fingerprint>/``). ``--gt-config`` is the older name of ``--settings``
(the baselines' commands had it) and ``--label-kind paper|corrected`` the older form of
``--corrected-labels``; both keep working for one release.

Example:
    >>> import argparse
    >>> parser = argparse.ArgumentParser()
    >>> add_groundtruth_options(parser)
    >>> args = parser.parse_args(["--gravity", "9.81"])
    >>> groundtruth_from_options(args).gravity
    9.81
"""

from __future__ import annotations

import argparse
import warnings
from dataclasses import replace
from pathlib import Path

from helmetposer_data.config import (
    INTRINSICS_MODES,
    LABEL_KINDS,
    GroundTruthConfig,
    read_settings_file,
)

__all__ = ["add_groundtruth_options", "groundtruth_from_options"]

#: option destination -> GroundTruthConfig field
_FIELDS = {
    "gravity": "gravity",
    "window_intervals": "window_intervals",
    "intrinsics": "intrinsics",
    "corrected_labels": "corrected_labels",
}


def add_groundtruth_options(parser: argparse.ArgumentParser) -> None:
    """Add the ground-truth options (one argument group) to ``parser``."""
    group = parser.add_argument_group("ground-truth settings (select the prepared slot)")
    group.add_argument(
        "--settings",
        type=Path,
        default=None,
        help="GroundTruthConfig fields as JSON (or a prepared slot's settings.json)",
    )
    group.add_argument("--gt-config", type=Path, default=None, help=argparse.SUPPRESS)
    group.add_argument("--gravity", type=float, default=None, help="gravity magnitude [m/s^2]")
    group.add_argument(
        "--window-intervals",
        type=int,
        default=None,
        help="IMU intervals per pre-integration window (100 = 0.5 s at 200 Hz)",
    )
    group.add_argument(
        "--intrinsics",
        choices=INTRINSICS_MODES,
        default=None,
        help="estimate the IMU intrinsics (default off)",
    )
    group.add_argument(
        "--corrected-labels",
        action="store_const",
        const=True,
        default=None,
        help="also store the labels of intrinsics-corrected measurements (needs "
        "--intrinsics estimate)",
    )
    group.add_argument("--label-kind", choices=LABEL_KINDS, default=None, help=argparse.SUPPRESS)


def groundtruth_from_options(
    args: argparse.Namespace, base: GroundTruthConfig | None = None
) -> GroundTruthConfig:
    """The settings the options ask for: ``--settings`` (else ``base``), then the single flags.

    Args:
        args: Parsed options of a parser given to :func:`add_groundtruth_options`.
        base: Settings used when no ``--settings`` file is given (default settings if None).

    Raises:
        ConfigError: The settings file cannot be read, or a value is out of range.
    """
    path = args.settings
    if getattr(args, "gt_config", None) is not None:
        warn_renamed_option("--gt-config", "--settings (the same option in every command)")
        path = path or args.gt_config
    if getattr(args, "label_kind", None) is not None:
        new = "--corrected-labels" if args.label_kind == "corrected" else "the default"
        warn_renamed_option(f"--label-kind {args.label_kind}", new)
        if getattr(args, "corrected_labels", None) is None:
            args.corrected_labels = args.label_kind == "corrected"
    settings = read_settings_file(path) if path is not None else base or GroundTruthConfig()
    changes = {
        field: getattr(args, dest)
        for dest, field in _FIELDS.items()
        if getattr(args, dest, None) is not None
    }
    return replace(settings, **changes) if changes else settings


def warn_renamed_option(old: str, new: str) -> None:
    """Warn (DeprecationWarning, at the caller's caller) that a command-line option was renamed.

    Args:
        old: The spelling used, e.g. ``"--gt-config"`` or ``"--label window"``.
        new: What to write instead (a reason in brackets where useful).
    """
    warnings.warn(
        f"{old} is now {new}; the old spelling goes in the next release",
        DeprecationWarning,
        stacklevel=3,
    )
