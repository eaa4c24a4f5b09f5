"""The data model of a prepared file: typed, numpy only (no scipy, no ground-truth pipeline).

:func:`helmetposer_data.cache.open_sequence` returns a :class:`PreparedSequence`; each IMU is
a :class:`PreparedImu`. Its windows, pre-integration terms and biases are the pipeline's own
numpy-only types (``preintegration.Windows``, ``preintegration.Preintegrated``,
``biases.WindowBiases``, and from :mod:`helmetposer_data.groundtruth.records` the pose track
``PoseTrack``, the calibration ``Calibration`` and the corrected labels ``CorrectedLabels``):
one record type per concept, so code written for a ``GroundTruth`` (e.g.
:mod:`helmetposer_data.metrics`) reads a prepared file too. A file is read only when its key
(package and schema version) matches, so its records hold exactly the fields these types
name; ``GroundTruth`` fields without a place in the layout land in :attr:`PreparedImu.extra`.
The old names ``TrackArrays``, ``CalibrationRecord`` and ``CorrectedArrays`` still resolve
(to the pipeline's types) with a ``DeprecationWarning``, for one release.

Example:
    >>> import numpy as np
    >>> m = Moments.of(np.arange(12.0).reshape(4, 3))
    >>> m.count, m.mean.tolist(), m.std.round(3).tolist()
    (4, [4.5, 5.5, 6.5], [3.354, 3.354, 3.354])
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from helmetposer_data import registry
from helmetposer_data.config import GroundTruthConfig, settings_from_json
from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.groundtruth.records import Calibration, CorrectedLabels, ImuLabels, PoseTrack

__all__ = [
    "AttrValue",
    "CacheError",
    "ImuSummary",
    "Moments",
    "PreparedImu",
    "PreparedSequence",
    "RawImu",
    "ViconRaw",
]

#: A value stored as an HDF5 attribute (after decoding bytes and numpy scalars).
AttrValue = str | int | float | bool


class CacheError(HelmetPoserError, RuntimeError):
    """A prepared file is missing, unreadable, or built with other settings or versions."""


@dataclass(frozen=True)
class Moments:
    """Count, mean and co-moment matrix of a (n, d) sample, combinable across files.

    The full co-moment matrix (not only its diagonal) is kept so that statistics of the
    sample in another frame follow exactly: :meth:`rotated`.

    Attributes:
        count: Number of rows.
        mean: (d,) mean.
        m2: (d,d) sum of outer products of the deviations from the mean.
    """

    count: int
    mean: np.ndarray
    m2: np.ndarray

    @classmethod
    def of(cls, x: np.ndarray) -> Moments:
        """Moments of the rows of ``x`` (non-finite rows dropped)."""
        x = np.asarray(x, dtype=np.float64)
        x = x[np.isfinite(x).all(axis=1)]
        d = x.shape[1]
        if x.shape[0] == 0:
            return cls(0, np.zeros(d), np.zeros((d, d)))
        mean = x.mean(axis=0)
        dev = x - mean
        return cls(int(x.shape[0]), mean, dev.T @ dev)

    def combine(self, other: Moments) -> Moments:
        """Moments of the union of both samples (Chan et al. parallel update)."""
        n = self.count + other.count
        if other.count == 0:
            return self
        if self.count == 0:
            return other
        delta = other.mean - self.mean
        mean = self.mean + delta * (other.count / n)
        m2 = self.m2 + other.m2 + np.outer(delta, delta) * (self.count * other.count / n)
        return Moments(n, mean, m2)

    def rotated(self, rotation: np.ndarray) -> Moments:
        """Moments of ``x @ rotation.T`` (each row ``x`` mapped to ``rotation @ x``), exactly."""
        r = np.asarray(rotation, dtype=np.float64)
        return Moments(self.count, r @ self.mean, r @ self.m2 @ r.T)

    @property
    def std(self) -> np.ndarray:
        """(d,) population standard deviation."""
        return np.sqrt(np.diag(self.m2) / max(self.count, 1))


@dataclass(frozen=True)
class RawImu:
    """IMU samples as read from the bag (IMU clock), before any trimming.

    Attributes:
        topic: Bag topic.
        t: (N_raw,) header stamps [s] on the IMU clock.
        t_record: (N_raw,) bag record stamps [s].
        acc: (N_raw,3) specific force [m/s^2] (converted from g where the bag has g).
        gyro: (N_raw,3) angular rate [rad/s].
        valid: (N_raw,) False where the message had a non-finite value.
        acc_unit_detected: ``"g"`` or ``"m/s^2"``: the unit found in the bag.
        report: Reader counts (messages, unsorted, duplicates, non-finite).
        q_wxyz: (N_raw,4) the message's orientation, only when the sensor fills it.
    """

    topic: str
    t: np.ndarray
    t_record: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    valid: np.ndarray
    acc_unit_detected: str
    report: dict[str, object]
    q_wxyz: np.ndarray | None = None


class ViconRaw(NamedTuple):
    """Vicon helmet poses as read from the bag (``t, p, q_wxyz = seq.vicon``).

    Attributes:
        t: (M,) header stamps [s].
        p: (M,3) ``p_WH`` [m].
        q_wxyz: (M,4) ``q_WH``.
    """

    t: np.ndarray
    p: np.ndarray
    q_wxyz: np.ndarray


@dataclass(frozen=True, kw_only=True)
class PreparedImu(ImuLabels):
    """Everything a prepared file holds for one IMU, as numpy arrays.

    Attribute names match ``GroundTruth`` where they overlap, so
    :mod:`helmetposer_data.metrics` works on both. Sample arrays ``t, acc, gyro, track``
    cover the samples used for the ground truth (inside the Vicon span), with ``t`` on the
    Vicon clock; ``windows.start/stop`` index them. Per-window arrays have K rows.

    Attributes:
        name: IMU name (``livox``, ``vectornav`` or the user's own).
        topic: Bag topic.
        t: (N,) sample times on the Vicon clock [s].
        acc: (N,3) measured specific force [m/s^2].
        gyro: (N,3) measured angular rate [rad/s].
        track: Ground-truth pose of the IMU frame at ``t``.
        windows: Window index ranges.
        preint: Pre-integration at zero bias with the bias Jacobians.
        alpha_gt: (K,3) ground-truth alpha (Eq. 9) [m].
        beta_gt: (K,3) ground-truth beta [m/s].
        gamma_gt_wxyz: (K,4) ground-truth gamma.
        biases: Per-window ground-truth biases (Eq. 10) with residuals and solver figures.
        bias_acc_denoised: (K,3) denoised accelerometer bias track [m/s^2].
        bias_gyro_denoised: (K,3) denoised gyroscope bias track [rad/s].
        valid: (K,) window usable.
        imu_valid: (N,) IMU sample usable.
        calibration: IMU-to-helmet calibration used.
        config: Ground-truth settings the file was built with.
        acc_unit_detected: Unit found in the bag (``"g"`` or ``"m/s^2"``).
        report: Ground-truth report (counts, gaps, residual figures).
        raw: The samples as read from the bag.
        moments: ``"imu"`` (6 channels, samples of valid windows), ``"bias_window"`` and
            ``"bias_denoised"`` (6 channels, valid windows' labels), in the IMU frame; with
            corrected labels also ``"bias_corrected"`` and ``"bias_corrected_denoised"``.
        extra: ``GroundTruth`` fields without a place of their own in the layout
            (``imu_index``, ``reasons``, ``gravity_w``, ...).
        corrected: Labels of the intrinsics-corrected measurements, or None.
        derived: What prepare gave this IMU from the other recordings of the dataset
            (``calibration_source``: ``estimated`` / ``dataset`` / ``given``, notes, the
            device intrinsics' recordings); empty for a file built alone.
    """

    name: str
    topic: str
    acc_unit_detected: str
    report: dict[str, object]
    raw: RawImu
    moments: dict[str, Moments] = field(default_factory=dict)
    extra: dict[str, object] = field(default_factory=dict)
    corrected: CorrectedLabels | None = None
    derived: dict[str, object] = field(default_factory=dict)

    @property
    def intrinsics(self) -> dict[str, object] | None:
        """The recording's intrinsics report (``report["intrinsics"]``), or None.

        ``groundtruth.intrinsics.RecordingIntrinsics.from_dict`` rebuilds the estimates.
        """
        value = self.report.get("intrinsics")
        return dict(value) if isinstance(value, Mapping) else None

    @property
    def bias_acc(self) -> np.ndarray:
        """(K,3) per-window ground-truth accelerometer bias (Eq. 10) [m/s^2]."""
        return self.biases.bias_acc

    @property
    def bias_gyro(self) -> np.ndarray:
        """(K,3) per-window ground-truth gyroscope bias (Eq. 10) [rad/s]."""
        return self.biases.bias_gyro

    @property
    def residual_alpha(self) -> np.ndarray:
        """(K,) alpha residual after the bias fit [m]."""
        return self.biases.residual_alpha

    @property
    def residual_beta(self) -> np.ndarray:
        """(K,) beta residual after the bias fit [m/s]."""
        return self.biases.residual_beta

    @property
    def residual_gamma(self) -> np.ndarray:
        """(K,) gamma residual after the bias fit [rad]."""
        return self.biases.residual_gamma

    @property
    def n_windows(self) -> int:
        """Number of windows K."""
        return int(self.valid.shape[0])

    @property
    def n_invalid(self) -> int:
        """Number of invalid windows."""
        return int((~self.valid).sum())


@dataclass(frozen=True)
class PreparedSequence:
    """One prepared sequence read from its HDF5 file.

    Attributes:
        id: Sequence id (``A_w`` or the user's own).
        path: The HDF5 file.
        attrs: Root attributes (versions, bag sha256, settings, created, ...; docs/SCHEMA.md).
        imus: IMU name -> :class:`PreparedImu`.
        vicon: Raw Vicon poses ``(t, p, q_wxyz)``.
        vicon_valid: (M,) False where a Vicon message had a non-finite value.
    """

    id: str
    path: Path
    attrs: dict[str, AttrValue]
    imus: dict[str, PreparedImu]
    vicon: ViconRaw
    vicon_valid: np.ndarray

    def imu(self, name: str) -> PreparedImu:
        """The prepared IMU ``name`` (registry aliases such as ``"vn100"`` accepted).

        Raises:
            CacheError: The file has no such IMU.
        """
        if name in self.imus:
            return self.imus[name]
        with contextlib.suppress(registry.RegistryError):
            canonical = registry.parse_imu(name).name
            if canonical in self.imus:
                return self.imus[canonical]
        raise CacheError(
            f"{self.path}: sequence {self.id} has no IMU {name!r}; it has {sorted(self.imus)}"
        )

    @property
    def settings(self) -> GroundTruthConfig:
        """Ground-truth settings the file was built with."""
        return settings_from_json(str(self.attrs["config_json"]))


@dataclass(frozen=True)
class ImuSummary:
    """What ``prepare`` prints per IMU of a prepared file (read without the big arrays).

    Attributes:
        windows: Windows K. invalid: Invalid windows.
        rotation_residual_deg: RMS gyro-vs-Vicon rate angle after calibration [deg].
        time_offset_ms: IMU-Vicon clock offset [ms].
        lever_arm_cm: Norm of ``p_HI`` [cm].
        quality: Calibration quality (0-1).
        mean_bias_acc: (3,) mean per-window accelerometer bias over valid windows, or None.
        mean_bias_gyro: (3,) mean per-window gyroscope bias over valid windows, or None.
        n_by_reason: Windows per reason code name (``screening.REASONS``; one per window).
        tilt_deg: World tilt applied [deg] (0 when none), NaN when the file has none.
        tilt_angles_deg: (2,) its angles about x and y [deg] (empty when none).
        clock_drift_ppm: IMU clock drift against the Vicon clock [ppm].
        jitter_removed_ms: Stamp jitter removed by re-timing, RMS [ms], per stream
            (``imu``, ``vicon``).
        calibration: The calibration record (rotation, lever arm, clock, uncertainties).
        clock_prior_s: The record-stamp prior of the clock offset [s] (NaN: not stored).
        intrinsics: The recording's intrinsics report (``report["intrinsics"]``) or None.
        derived: What prepare gave the IMU from other recordings (``PreparedImu.derived``).
        gravity: Gravity magnitude the labels were computed with [m/s^2] (the settings').
        vicon_aiding: ``report["vicon_aiding"]`` (per kind, ``positions`` / ``rotations``:
            applied, cut-off, reason); empty in files from before pipeline version 5.
    """

    windows: int
    invalid: int
    rotation_residual_deg: float
    time_offset_ms: float
    lever_arm_cm: float
    quality: float
    mean_bias_acc: tuple[float, ...] | None
    mean_bias_gyro: tuple[float, ...] | None
    n_by_reason: dict[str, int] = field(default_factory=dict)
    tilt_deg: float = float("nan")
    tilt_angles_deg: tuple[float, ...] = ()
    clock_drift_ppm: float = 0.0
    jitter_removed_ms: dict[str, float] = field(default_factory=dict)
    calibration: Calibration | None = None
    clock_prior_s: float = float("nan")
    intrinsics: dict[str, object] | None = None
    derived: dict[str, object] = field(default_factory=dict)
    gravity: float = float("nan")
    vicon_aiding: dict[str, object] = field(default_factory=dict)

    @property
    def calibration_source(self) -> str:
        """``estimated`` (from this recording), ``dataset`` (the helmet's) or ``given``."""
        return str(self.derived.get("calibration_source", "estimated"))


#: Deprecated names of this module (one release): the pipeline's own records.
_DEPRECATED = {
    "TrackArrays": ("PoseTrack", PoseTrack),
    "CalibrationRecord": ("Calibration", Calibration),
    "CorrectedArrays": ("CorrectedLabels", CorrectedLabels),
}


def deprecated_record(name: str, module: str) -> type | None:
    """The record an old cache name stands for, with a ``DeprecationWarning`` (None: not one)."""
    found = _DEPRECATED.get(name)
    if found is None:
        return None
    new, record = found
    warnings.warn(
        f"{module}.{name} is deprecated: prepared files are read into "
        f"helmetposer_data.groundtruth.records.{new}; import that instead",
        DeprecationWarning,
        stacklevel=3,
    )
    return record


def __getattr__(name: str) -> object:
    record = deprecated_record(name, __name__)
    if record is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return record
