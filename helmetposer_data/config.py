"""Every setting of the package, as plain typed dataclasses (importable without scipy or torch).

Two settings objects, one per concern:

- :class:`GroundTruthConfig`: how a recording becomes ground truth (gravity, the
  pre-integration window in IMU intervals, the scheme, Vicon smoothing, gap handling, the
  solver). Its :meth:`~GroundTruthConfig.fingerprint` keys the prepared files: each
  fingerprint has its own folder under ``ROOT/prepared/`` (:mod:`helmetposer_data.layout`),
  so two experiments with different settings never overwrite each other.
- :class:`SampleSettings`: how prepared windows become network samples (the sample format,
  the ``input_samples`` fed per window, history and stride, target, label, normalisation).
  These do not touch the prepared files.

Names that say which window and which label (issue 16; the old spellings keep working for one
release with a ``DeprecationWarning`` naming the new one, settings files and prepared files
written by older versions included, see :func:`migrate_settings_file`):

- ``GroundTruthConfig.corrected_labels`` (bool; was ``label_kind="paper" | "corrected"``):
  also compute the labels of the intrinsics-corrected measurements.
- ``SampleSettings.label``: ``"per_window"`` (the Eq. 10 label of each pre-integration
  window; was ``"window"``), ``"denoised_track"`` (was ``"denoised"``),
  ``"intrinsics_corrected"`` (was ``"corrected"``).
- ``SampleSettings.kind="preintegration"`` (was ``"window"``): one pre-integration window,
  all its IMU samples and its ground-truth pre-integration terms, in physical units.

The two windows are named apart on purpose: ``GroundTruthConfig.window_intervals`` is the
pre-integration window (100 IMU intervals = 0.5 s at 200 Hz, paper Sec. III-B);
``SampleSettings.input_samples`` is the number of IMU samples of each window a network sees
(the last w = 10, paper Sec. III-C).

Example:
    >>> from helmetposer_data.config import GroundTruthConfig, SampleSettings
    >>> GroundTruthConfig(window_intervals=200).window_intervals
    200
    >>> SampleSettings("transformer").resolved_history
    100
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import warnings
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar, cast, get_args

from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.registry import DEFAULT_GRAVITY

__all__ = [
    "CALIBRATION_SMOOTHING_HZ",
    "DEFAULT_AIDING",
    "DEFAULT_DENOISE_TIMESCALE_S",
    "DEFAULT_SMOOTHING_HZ",
    "DEPRECATED_LABELS",
    "DEPRECATED_SAMPLE_KINDS",
    "FRAMES",
    "INPUT_WINDOWS",
    "INTRINSICS_MODES",
    "INTRINSICS_SMOOTHING_HZ",
    "LABELS",
    "LABEL_KINDS",
    "PIPELINE_VERSION",
    "SAMPLE_DEFAULTS",
    "SAMPLE_KINDS",
    "SCHEMES",
    "TARGETS",
    "Aiding",
    "ConfigError",
    "Frame",
    "GroundTruthConfig",
    "InputWindow",
    "IntrinsicsMode",
    "Label",
    "LabelKind",
    "SampleKind",
    "SampleSettings",
    "Scheme",
    "Smoothing",
    "Target",
    "aiding_cycles",
    "migrate_settings_file",
    "read_settings_file",
    "sample_kind",
    "settings_from_json",
]

#: Version of the ground-truth numerics; part of the fingerprint, so prepared files are
#: rebuilt when the numerics change. 5: the IMU-aided Vicon; 6: the intrinsics' standard
#: errors with each element's effective degrees of freedom (labels with intrinsics off as 5's).
PIPELINE_VERSION = 6

Scheme = Literal["midpoint", "euler"]
#: Pre-integration schemes (``preintegration.preintegrate``).
SCHEMES: tuple[Scheme, ...] = get_args(Scheme)

IntrinsicsMode = Literal["off", "estimate"]
#: ``off``: the paper's pipeline; ``estimate``: gyro and accel 3x3 intrinsics (scale and
#: cross-axis) estimated per recording from the Vicon truth, reported, and (with prepare)
#: combined over the recordings of one device (:mod:`helmetposer_data.groundtruth.intrinsics`).
INTRINSICS_MODES: tuple[IntrinsicsMode, ...] = get_args(IntrinsicsMode)
LabelKind = Literal["paper", "corrected"]
#: Deprecated (one release): the values of the former ``GroundTruthConfig.label_kind``, now
#: the boolean ``corrected_labels`` (``"paper"`` = False, ``"corrected"`` = True).
LABEL_KINDS: tuple[LabelKind, ...] = get_args(LabelKind)

#: Vicon low-pass cutoff(s) [Hz]: one value for positions and rotations, a
#: (positions, rotations) pair, None for no smoothing (the interpolating spline), or
#: ``"auto"``: cut-offs chosen per recording where the signal's spectrum meets the noise
#: floor (``groundtruth.interpolation.adaptive_cutoffs``).
Smoothing = float | tuple[float | None, float | None] | Literal["auto"] | None

#: Default Vicon smoothing of the ground truth: ``"auto"``, chosen on real motion capture
#: (BROAD, EuRoC V1_02) and the twin (docs/GROUNDTRUTH.md, "Real motion capture").
DEFAULT_SMOOTHING_HZ: Smoothing = "auto"

#: IMU-aided Vicon smoothing (``groundtruth.aiding``), in cycles per pre-integration window:
#: one value for positions and rotations, a (positions, rotations) pair (None switches that
#: kind off), or None for none (pipeline version 4).
Aiding = float | tuple[float | None, float | None] | None

#: Default aiding: 2 cycles per window for both (4 Hz for 0.5 s windows), chosen on the twin
#: against its truth, BROAD and EuRoC V1_02 (docs/GROUNDTRUTH.md, "IMU-aided Vicon").
DEFAULT_AIDING: Aiding = 2.0


def aiding_cycles(aiding: Aiding) -> tuple[float | None, float | None]:
    """``(positions, rotations)`` cycles per window of an ``Aiding`` value (None: off).

    Raises:
        ConfigError: Anything but None, a positive number or a pair of them.
    """
    pair = aiding if isinstance(aiding, (tuple, list)) else (aiding, aiding)
    if len(pair) != 2 or not all(_cycles_ok(v) for v in pair):
        raise ConfigError(
            f"vicon_aiding={aiding!r}: give cycles per window (e.g. 2.0), a (positions, "
            "rotations) pair of them (None switches one off) or None"
        )
    return (
        None if pair[0] is None else float(pair[0]),
        None if pair[1] is None else float(pair[1]),
    )


def _cycles_ok(value: object) -> bool:
    if value is None:
        return True
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0


#: Fixed Vicon low-pass of the calibration (positions, rotations) [Hz]: it filters the IMU
#: identically, so both sides keep the same spectrum whatever the motion
#: (``benchmarks/bench_groundtruth.py --smoothing-sweep``, docs/CALIBRATION.md).
CALIBRATION_SMOOTHING_HZ: tuple[float, float] = (8.0, 6.0)

#: Fixed Vicon low-pass of the intrinsics fit's truth (positions, rotations) [Hz]; the
#: accelerometer is low-passed at the position cut-off alike. Above the calibration's: at
#: (8, 6) the truth's nonlinear chain (world-frame acceleration turned by a rotation smoothed
#: at another cut-off, lever-arm terms) differs from the IMU-frame low-pass of the
#: measurement by up to 0.2 % in the accelerometer's gravity column on running recordings,
#: the same in every recording (docs/GROUNDTRUTH.md, "The intrinsics stage", issue 14 item 3).
INTRINSICS_SMOOTHING_HZ: tuple[float, float] = (16.0, 16.0)

#: Gaussian timescale (sigma) of the denoised bias track [s].
DEFAULT_DENOISE_TIMESCALE_S = 10.0

SampleKind = Literal["lstm", "transformer", "preintegration"]
#: ``lstm`` / ``transformer``: histories of windows for the networks; ``preintegration``: one
#: pre-integration window with all its samples and ground-truth terms, physical units.
SAMPLE_KINDS: tuple[SampleKind, ...] = get_args(SampleKind)
#: Old sample kinds -> new (accepted with a DeprecationWarning for one release).
DEPRECATED_SAMPLE_KINDS: dict[str, SampleKind] = {"window": "preintegration"}
#: sample kind -> (history, stride) defaults (paper Sec. III-C): LSTM histories of 32 windows
#: with 50 % overlap, Transformer histories of 100 windows without overlap.
SAMPLE_DEFAULTS: dict[str, tuple[int, int]] = {"lstm": (32, 16), "transformer": (100, 100)}

Target = Literal["both", "acc", "gyro"]
TARGETS: tuple[Target, ...] = get_args(Target)
Frame = Literal["imu", "helmet"]
#: ``imu``: inputs and labels in each IMU's own frame (the paper); ``helmet``: rotated into the
#: helmet frame with the calibration ``R_HI``, so that both IMUs read alike (cross-IMU protocols).
FRAMES: tuple[Frame, ...] = get_args(Frame)
InputWindow = Literal["last", "all", "pooled"]
#: ``last``: the last ``input_samples`` samples of each window (the paper's reading);
#: ``all``: every sample of the window (``window_intervals + 1``); ``pooled``: the whole window
#: averaged over ``input_samples`` equal chunks (same shape as ``last``, sees the whole window).
INPUT_WINDOWS: tuple[InputWindow, ...] = get_args(InputWindow)
Label = Literal["per_window", "denoised_track", "intrinsics_corrected"]
#: ``per_window``: the bias of each pre-integration window, paper Eq. 10; ``denoised_track``:
#: the denoised bias track; ``intrinsics_corrected``: the additive bias after correcting the
#: measurements with the estimated intrinsics (needs
#: ``GroundTruthConfig(intrinsics="estimate", corrected_labels=True)``).
LABELS: tuple[Label, ...] = get_args(Label)
#: Old label values -> new (accepted with a DeprecationWarning for one release).
DEPRECATED_LABELS: dict[str, Label] = {
    "window": "per_window",
    "denoised": "denoised_track",
    "corrected": "intrinsics_corrected",
}

_T = TypeVar("_T")


class ConfigError(HelmetPoserError, ValueError):
    """A setting out of range or of the wrong kind (the message lists every problem)."""


def _deprecated(message: str, stacklevel: int) -> None:
    """A DeprecationWarning for an old spelling, attributed ``stacklevel`` frames up."""
    warnings.warn(
        f"{message}; the old spelling goes in the next release",
        DeprecationWarning,
        stacklevel=stacklevel + 1,
    )


def _renamed_value(
    owner: str, field: str, value: object, renames: Mapping[str, str], stacklevel: int
) -> object:
    """``value``, or its new spelling (with a DeprecationWarning) when it is an old one."""
    if isinstance(value, str) and value in renames:
        new = renames[value]
        _deprecated(f"{owner}{field}={value!r} is now {field}={new!r}", stacklevel + 1)
        return new
    return value


def sample_kind(name: str, *, stacklevel: int = 2) -> SampleKind:
    """The sample kind ``name`` (case and blanks ignored; old kinds warn and map).

    Args:
        name: ``"lstm"``, ``"transformer"`` or ``"preintegration"`` (``"window"``: its older
            name, accepted for one release with a DeprecationWarning).
        stacklevel: Where the warning points, as for :func:`warnings.warn` called by the caller.

    Raises:
        ConfigError: Not a sample kind.
    """
    kind = _renamed_value(
        "", "sample", str(name).strip().lower(), DEPRECATED_SAMPLE_KINDS, stacklevel + 1
    )
    if kind not in SAMPLE_KINDS:
        raise ConfigError(f"sample kind {name!r} is not one of {list(SAMPLE_KINDS)}")
    return kind


def _corrected_from_label_kind(label_kind: object, where: str, hint: str, stacklevel: int) -> bool:
    """``corrected_labels`` for a value of the former ``label_kind`` (warns)."""
    if label_kind not in LABEL_KINDS:
        raise ConfigError(
            f"{where}: label_kind {label_kind!r} is not one of {list(LABEL_KINDS)} (label_kind "
            "is now the boolean corrected_labels)"
        )
    corrected = label_kind == "corrected"
    _deprecated(
        f"{where}: label_kind={label_kind!r} is now corrected_labels={corrected}{hint}",
        stacklevel + 1,
    )
    return corrected


def _migrated_settings(
    data: Mapping[str, object], where: str, hint: str, stacklevel: int
) -> dict[str, object]:
    """Settings fields in this version's spelling (``label_kind`` -> ``corrected_labels``)."""
    out = dict(data)
    if "label_kind" in out:
        corrected = _corrected_from_label_kind(out.pop("label_kind"), where, hint, stacklevel + 1)
        if out.setdefault("corrected_labels", corrected) != corrected:
            raise ConfigError(
                f"{where}: label_kind and corrected_labels disagree; keep corrected_labels only"
            )
    return out


def _positive_int(value: object, name: str, problems: list[str]) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        problems.append(f"{name} must be a positive integer, not {value!r}")


def _positive(value: float, name: str, unit: str, problems: list[str]) -> None:
    if not value > 0:
        problems.append(f"{name} must be > 0 {unit}, not {value!r}")


def _choice(value: object, allowed: tuple[str, ...], name: str, problems: list[str]) -> None:
    if value not in allowed:
        problems.append(f"{name} {value!r} is not one of {list(allowed)}")


def _raise(cls: type, problems: list[str]) -> None:
    if problems:
        raise ConfigError(f"invalid {cls.__name__}: " + "; ".join(problems))


def _from_mapping(cls: type[_T], data: Mapping[str, object]) -> _T:
    names = {f.name for f in dataclasses.fields(cast(type, cls))}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(
            f"unknown {cls.__name__} keys {sorted(unknown)}; valid keys: {sorted(names)}"
        )
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**values)


@dataclass(frozen=True)
class GroundTruthConfig:
    """Settings of the ground-truth pipeline; their fingerprint keys the prepared files.

    Attributes:
        gravity: Gravity magnitude [m/s^2]; the default is the recording lab's (Singapore).
        window_intervals: IMU intervals per pre-integration window (100 = 0.5 s at 200 Hz,
            the paper's). Not the network input (that is ``SampleSettings.input_samples``).
        scheme: Pre-integration scheme; ``"midpoint"`` recovers the synthetic truth better
            (docs/GROUNDTRUTH.md).
        max_gap_s: Vicon gaps longer than this invalidate the windows they touch [s].
        estimate_lever_arm: Estimate the IMU lever arm during calibration.
        max_iterations: Re-integrations of the per-window bias solver.
        denoise_timescale_s: Gaussian timescale (sigma) of the denoised bias track [s].
        vicon_smoothing_hz: Vicon smoothing of the ground truth: ``"auto"`` (the default:
            per recording, the cut-offs where the data's spectrum meets its noise floor,
            ``interpolation.adaptive_cutoffs``), low-pass cut-offs [Hz] (one value, or a
            (positions, rotations) pair), or None for no smoothing. Calibration keeps its own
            fixed smoothing (:data:`CALIBRATION_SMOOTHING_HZ`; it filters the IMU alike).
            A kind that ``vicon_aiding`` aids is not low-passed again.
        vicon_aiding: IMU-aided Vicon smoothing (``groundtruth.aiding``): the difference
            between the Vicon and the IMU's dead reckoning (the gyro's for the rotations,
            the accelerometer's double integration for the positions) is low-passed at this
            many cycles per pre-integration window (2, the default: 4 Hz for 0.5 s windows)
            and the IMU supplies the motion above it, so the Vicon's noise goes without the
            motion. A (positions, rotations) pair sets each (None: that kind is smoothed
            by ``vicon_smoothing_hz``); None: no aiding (pipeline version 4).
        max_offset_s: Search range of the IMU-Vicon clock offset [s].
        retime_stamps: Re-time IMU and Vicon stamps on a robust clock fit where the stamps
            support it (``retiming.retime``: removes the driver's arrival jitter).
        estimate_clock_drift: Estimate a linear IMU clock drift with the offset (kept when
            significant; beyond 500 ppm is an error).
        estimate_tilt: Estimate the world tilt (gravity direction in the Vicon frame) with
            the biases and build the labels with it (``tilt.estimate_tilt``).
        tilt_knot_s: Knot spacing of the bias model of the tilt estimate [s].
        max_tilt_std_deg: The tilt is applied when its 1-sigma is below this [deg].
        screen_windows: Flag windows with Vicon outliers (jumps, glitches) or outlying
            pre-integration residuals as invalid (``screening``).
        screen_z_vicon: Robust z-score of a Vicon innovation outlier.
        screen_z_residual: Robust z-score of a residual outlier window (alpha, beta).
        screen_z_box: Robust z-score of the box test (a Vicon jump there and back).
        intrinsics: ``"off"`` (the paper) or ``"estimate"``: the IMU's gyro and accel 3x3
            intrinsics (scale and cross-axis) estimated per recording against the Vicon
            truth, jointly with a correction of the lever arm (which an estimated
            calibration then uses), and reported (``GroundTruth.intrinsics``).
        corrected_labels: Also compute the labels of the measurements corrected with the
            estimated intrinsics (the additive bias, ``GroundTruth.corrected``); needs
            ``intrinsics="estimate"``. False (the default): the Eq. 10 labels only, which are
            always computed. Formerly ``label_kind="paper" | "corrected"`` (still accepted as
            a keyword, in ``from_dict`` and in files, for one release, with a
            DeprecationWarning).
    """

    gravity: float = DEFAULT_GRAVITY
    window_intervals: int = 100
    scheme: Scheme = "midpoint"
    max_gap_s: float = 0.1
    estimate_lever_arm: bool = True
    max_iterations: int = 5
    denoise_timescale_s: float = DEFAULT_DENOISE_TIMESCALE_S
    vicon_smoothing_hz: Smoothing = DEFAULT_SMOOTHING_HZ
    vicon_aiding: Aiding = DEFAULT_AIDING
    max_offset_s: float = 0.05
    retime_stamps: bool = True
    estimate_clock_drift: bool = True
    estimate_tilt: bool = True
    tilt_knot_s: float = 10.0
    max_tilt_std_deg: float = 0.05
    screen_windows: bool = True
    screen_z_vicon: float = 7.0
    screen_z_residual: float = 6.0
    screen_z_box: float = 6.0
    intrinsics: IntrinsicsMode = "off"
    corrected_labels: bool = False

    def __post_init__(self) -> None:
        problems: list[str] = []
        _choice(self.scheme, SCHEMES, "scheme", problems)
        _choice(self.intrinsics, INTRINSICS_MODES, "intrinsics", problems)
        if not isinstance(self.corrected_labels, bool):
            problems.append(f"corrected_labels must be a bool, not {self.corrected_labels!r}")
        elif self.corrected_labels and self.intrinsics != "estimate":
            problems.append(
                "corrected_labels=True needs intrinsics='estimate' (the labels are solved on "
                "measurements corrected with the estimated intrinsics)"
            )
        _positive(self.tilt_knot_s, "tilt_knot_s", "s", problems)
        _positive(self.max_tilt_std_deg, "max_tilt_std_deg", "deg", problems)
        _positive(self.screen_z_vicon, "screen_z_vicon", "", problems)
        _positive(self.screen_z_residual, "screen_z_residual", "", problems)
        _positive(self.screen_z_box, "screen_z_box", "", problems)
        _positive_int(self.window_intervals, "window_intervals", problems)
        _positive(self.gravity, "gravity", "m/s^2", problems)
        _positive(self.max_gap_s, "max_gap_s", "s", problems)
        _positive_int(self.max_iterations, "max_iterations", problems)
        _positive(self.denoise_timescale_s, "denoise_timescale_s", "s", problems)
        _positive(self.max_offset_s, "max_offset_s", "s", problems)
        try:
            aiding_cycles(self.vicon_aiding)
        except ConfigError as exc:
            problems.append(str(exc))
        _raise(type(self), problems)

    @property
    def label_kind(self) -> LabelKind:
        """Deprecated: ``"corrected"`` where :attr:`corrected_labels`, else ``"paper"``."""
        _deprecated("GroundTruthConfig.label_kind is now corrected_labels (a bool)", 2)
        return "corrected" if self.corrected_labels else "paper"

    def to_dict(self) -> dict[str, object]:
        """Plain-Python representation (JSON / HDF5 attribute friendly)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> GroundTruthConfig:
        """Inverse of :meth:`to_dict` (JSON lists become tuples); unknown keys raise.

        The former ``label_kind`` key is read as ``corrected_labels`` (DeprecationWarning).

        Raises:
            ConfigError: An unknown key or a value out of range.
        """
        return _from_mapping(cls, _migrated_settings(data, "GroundTruthConfig.from_dict", "", 2))

    def fingerprint(self) -> str:
        """Stable 12-hex-digit hash of the settings and :data:`PIPELINE_VERSION`.

        ``corrected_labels`` enters as the former ``label_kind`` (``"paper"`` /
        ``"corrected"``), so the rename kept every fingerprint, and with it every prepared
        slot, as it was.
        """
        fields = self.to_dict()
        fields["label_kind"] = "corrected" if fields.pop("corrected_labels") else "paper"
        payload = {"pipeline_version": PIPELINE_VERSION, **fields}
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=float)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def differences(self, other: GroundTruthConfig) -> dict[str, tuple[object, object]]:
        """Fields whose values differ: ``{name: (self's, other's)}``."""
        mine, theirs = self.to_dict(), other.to_dict()
        return {k: (mine[k], theirs[k]) for k in mine if mine[k] != theirs[k]}

    def describe(self) -> str:
        """One line naming the settings that differ from the defaults (``defaults`` if none)."""
        changed = GroundTruthConfig().differences(self)
        if not changed:
            return "defaults"
        return ", ".join(f"{k}={v[1]!r}" for k, v in sorted(changed.items()))


def _accept_label_kind(cls: type[_T]) -> type[_T]:
    """Let ``cls(..., label_kind=...)`` keep working for one release (it warns)."""
    init = cast(Callable[..., None], cls.__init__)

    @functools.wraps(init)
    def __init__(self: Any, *args: Any, label_kind: object = None, **kwargs: Any) -> None:  # noqa: N807
        if label_kind is not None:  # given, it wins (dataclasses.replace passes every field)
            kwargs["corrected_labels"] = _corrected_from_label_kind(label_kind, cls.__name__, "", 2)
        init(self, *args, **kwargs)

    setattr(cls, "__init__", __init__)  # noqa: B010 (mypy: no method assignment)
    return cls


_accept_label_kind(GroundTruthConfig)


@dataclass(frozen=True)
class SampleSettings:
    """How prepared windows become samples of ``HelmetPoserDataset``.

    Attributes:
        kind: ``"lstm"`` (histories of 32 windows, stride 16), ``"transformer"`` (100 windows,
            no overlap) or ``"preintegration"`` (one pre-integration window with all its
            samples and ground-truth pre-integration terms, in physical units; formerly
            ``"window"``).
        input_samples: IMU samples of each window fed to a network: the last ``w`` samples
            (paper: 10). At most ``window_intervals + 1``.
        input_window: Which samples of the window: ``last`` (the paper), ``all`` or
            ``pooled`` (see :data:`INPUT_WINDOWS`).
        frame: ``imu`` (the paper) or ``helmet`` (inputs and labels rotated by ``R_HI``).
        history: Windows per sample; None takes :data:`SAMPLE_DEFAULTS` (1 for
            ``preintegration``).
        stride: Windows between sample starts; None: 16 for lstm (half a custom history),
            the history for transformer.
        target: ``"both"`` (6 channels), ``"acc"`` or ``"gyro"`` (3 channels).
        label: ``"per_window"`` (the Eq. 10 label of each window), ``"denoised_track"`` (the
            denoised bias track) or ``"intrinsics_corrected"`` (the additive bias of
            intrinsics-corrected measurements). The former values ``"window"``,
            ``"denoised"``, ``"corrected"`` are accepted for one release (they warn).
        normalize: Normalise ``imu`` and ``prev_bias`` with the training statistics.
    """

    kind: SampleKind = "lstm"
    input_samples: int = 10
    input_window: InputWindow = "last"
    frame: Frame = "imu"
    history: int | None = None
    stride: int | None = None
    target: Target = "both"
    label: Label = "per_window"
    normalize: bool = True

    def __post_init__(self) -> None:
        # __post_init__ <- __init__ <- the caller: stacklevel 3 points at the caller
        for name, renames in (("kind", DEPRECATED_SAMPLE_KINDS), ("label", DEPRECATED_LABELS)):
            value = _renamed_value("SampleSettings ", name, getattr(self, name), renames, 3)
            object.__setattr__(self, name, value)
        problems: list[str] = []
        _choice(self.kind, SAMPLE_KINDS, "kind", problems)
        _choice(self.target, TARGETS, "target", problems)
        _choice(self.label, LABELS, "label", problems)
        _choice(self.input_window, INPUT_WINDOWS, "input_window", problems)
        _choice(self.frame, FRAMES, "frame", problems)
        _positive_int(self.input_samples, "input_samples", problems)
        for name in ("history", "stride"):
            value = getattr(self, name)
            if value is not None:
                _positive_int(value, name, problems)
                if self.kind == "preintegration":
                    problems.append(f"{name} applies to kind='lstm'/'transformer' only")
        _raise(type(self), problems)

    def _history_and_stride(self) -> tuple[int, int]:
        if self.kind == "preintegration":
            return 1, 1
        default_history, default_stride = SAMPLE_DEFAULTS[self.kind]
        history = default_history if self.history is None else self.history
        if self.stride is not None:
            return history, self.stride
        if self.history is None:
            return history, default_stride
        return history, (max(1, history // 2) if self.kind == "lstm" else history)

    @property
    def resolved_history(self) -> int:
        """Windows per sample (``history``, or the kind's default)."""
        return self._history_and_stride()[0]

    @property
    def resolved_stride(self) -> int:
        """Windows between sample starts (``stride``, or the kind's default)."""
        return self._history_and_stride()[1]

    def to_dict(self) -> dict[str, object]:
        """Plain-Python representation."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> SampleSettings:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ConfigError``.

        Former values (``kind="window"``, ``label="window"`` ...; a checkpoint of an older
        release) are read in the new spelling with a DeprecationWarning.
        """
        values = dict(data)
        for name, renames in (("kind", DEPRECATED_SAMPLE_KINDS), ("label", DEPRECATED_LABELS)):
            if name in values:
                values[name] = _renamed_value(
                    "saved SampleSettings ", name, values[name], renames, 2
                )
        return _from_mapping(cls, values)


def settings_from_json(text: str, *, where: str = "settings") -> GroundTruthConfig:
    """The one reader of ground-truth settings JSON (files, slots and prepared files alike).

    Takes a :meth:`GroundTruthConfig.to_dict` object or a prepared slot's ``settings.json``
    (whose ``"settings"`` key holds that object). Unknown keys are an error, whoever reads:
    they are a typo in a user's file or the settings of another version of the package.

    Args:
        text: The JSON text.
        where: Where it comes from (a path, an HDF5 attribute), for the error message.

    Raises:
        ConfigError: Not JSON, not an object, an unknown key or a value out of range.
    """
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ConfigError(f"{where}: not JSON ({exc})") from None
    if isinstance(data, dict) and isinstance(data.get("settings"), dict):
        data = data["settings"]
    if not isinstance(data, dict):
        raise ConfigError(
            f"{where}: expected a JSON object of GroundTruthConfig fields "
            "(GroundTruthConfig.to_dict() or a prepared slot's settings.json)"
        )
    hint = (
        "; the file stays readable for one release: rewrite it with "
        "helmetposer_data.config.migrate_settings_file(path)"
        if Path(where).suffix == ".json"
        else " (written by an older release)"
    )
    data = _migrated_settings(data, where, hint, 2)
    try:
        return GroundTruthConfig.from_dict(data)
    except ConfigError as exc:
        raise ConfigError(
            f"{where}: {exc} (written by another version of helmetposer-data? rebuild it, "
            "or write the settings with GroundTruthConfig.to_dict())"
        ) from None


def read_settings_file(path: str | os.PathLike[str]) -> GroundTruthConfig:
    """Ground-truth settings from a JSON file (:func:`settings_from_json`'s rules).

    Raises:
        ConfigError: The file cannot be read or holds no valid settings.
    """
    file = Path(path).expanduser()
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{file}: cannot read the settings file ({exc})") from None
    return settings_from_json(text, where=str(file))


def migrate_settings_file(path: str | os.PathLike[str]) -> bool:
    """Rewrite a settings JSON file of an older release in this release's spelling.

    Takes the files :func:`read_settings_file` reads (a :meth:`GroundTruthConfig.to_dict`
    object or a prepared slot's ``settings.json``). ``label_kind`` becomes
    ``corrected_labels``; the fingerprint, and so the slot, stays the same. The file is
    replaced atomically (:mod:`helmetposer_data.atomic`).

    Args:
        path: The JSON file.

    Returns:
        True if the file was rewritten, False if it was current already.

    Raises:
        ConfigError: The file cannot be read or holds no valid settings.
    """
    from helmetposer_data import atomic  # stdlib-only; imported here to keep config's imports

    file = Path(path).expanduser()
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{file}: cannot read the settings file ({exc})") from None
    wrapped = isinstance(data, dict) and isinstance(data.get("settings"), dict)
    fields = data["settings"] if wrapped else data
    if not isinstance(fields, dict) or "label_kind" not in fields:
        read_settings_file(file)  # current, or an error that says what is wrong
        return False
    with warnings.catch_warnings():  # the rewrite is the answer to the warning
        warnings.simplefilter("ignore", DeprecationWarning)
        migrated = GroundTruthConfig.from_dict(_migrated_settings(fields, str(file), "", 1))
    new_fields = migrated.to_dict()
    atomic.write_json(file, {**data, "settings": new_fields} if wrapped else new_fields)
    return True
