"""One calibration per helmet, one intrinsics estimate per device, over a dataset's recordings.

The mounting of an IMU on the helmet (``R_HI``, ``p_HI``) and its intrinsics are properties
of the hardware, the same in every recording; the clock offset and drift and the bias are
per power-on. ``prepare`` estimates the calibration (and, with ``intrinsics="estimate"``,
the intrinsics) per recording in its first pass (the survey of every recording of the root,
:mod:`~helmetposer_data.prepare.survey`), then here, from the recordings' own estimates
(:class:`OwnEstimate`):

- :func:`helmet_of` combines the good calibrations of one IMU over the recordings into the
  helmet's (:class:`ImuHelmet`): the weighted chordal mean of the rotations (weights
  ``1 / rotation_std^2``) and the weighted mean of the lever arms (``1 / lever_arm_std^2``),
  with their spread over the recordings (RMS and largest angle [deg] and distance [mm]);
  the clock of a recording without its own calibration is its record-stamp prior plus the
  median offset the other recordings show over theirs
  (:class:`~helmetposer_data.groundtruth.HelmetCalibration`);
- a recording whose calibration failed (``CalibrationError``: too little motion) or is
  *weak* (:func:`weakness`: a rotation standard error above
  :data:`WEAK_ROTATION_STD_RAD` or a lever-arm one above :data:`WEAK_LEVER_ARM_STD_M`,
  half the limits at which calibration gives up) is prepared with the helmet's calibration
  instead of being lost, and its summary says so; this needs at least
  :data:`MIN_HELMET_RECORDINGS` good recordings of the IMU;
- the recordings' intrinsics of one IMU (one physical device across the dataset: the Livox
  and the VectorNav) are pooled with ``intrinsics.combine_recordings`` (in the device's gyro
  frame, random effects per element: the between-recording spread ``tau`` is estimated and
  reported, and the device's standard error includes it); with ``corrected_labels=True``
  every recording's labels are solved with the device's whole E turned into the recording's
  frame (``intrinsics.device_correction``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from helmetposer_data import so3
from helmetposer_data.cache import DerivedInputs, ImuSummary
from helmetposer_data.groundtruth import HelmetCalibration
from helmetposer_data.groundtruth.calibration import (
    MAX_LEVER_ARM_STD_M,
    MAX_ROTATION_STD_RAD,
    Calibration,
)
from helmetposer_data.groundtruth.intrinsics import (
    DeviceIntrinsics,
    IntrinsicsError,
    RecordingIntrinsics,
    combine_recordings,
)

__all__ = [
    "MIN_HELMET_RECORDINGS",
    "WEAK_LEVER_ARM_STD_M",
    "WEAK_ROTATION_STD_RAD",
    "ImuHelmet",
    "OwnEstimate",
    "helmet_of",
    "intrinsics_from",
    "intrinsics_of",
    "owns_of_summaries",
    "weakness",
]

#: A calibration whose rotation standard error is above this [rad] is weak (half the limit).
WEAK_ROTATION_STD_RAD = 0.5 * MAX_ROTATION_STD_RAD
#: A calibration whose lever-arm standard error is above this [m] is weak (half the limit).
WEAK_LEVER_ARM_STD_M = 0.5 * MAX_LEVER_ARM_STD_M
#: Good recordings of an IMU needed before its calibration replaces a recording's own.
MIN_HELMET_RECORDINGS = 2
#: Floors of the weights' standard errors (a near-zero one would take all the weight).
_ROTATION_STD_FLOOR_RAD = 1e-4
_LEVER_ARM_STD_FLOOR_M = 1e-4


def _finite(value: float) -> float:
    return float(value) if isinstance(value, (int, float)) else math.nan


def weakness(record: Calibration) -> str:
    """Why a calibration is weak ("" when it is not): its uncertainties above the limits."""
    rotation = _finite(record.rotation_std_rad)
    lever = _finite(record.lever_arm_std_m)
    reasons = []
    if rotation > WEAK_ROTATION_STD_RAD:
        reasons.append(
            f"rotation standard error {math.degrees(rotation):.2f} deg > "
            f"{math.degrees(WEAK_ROTATION_STD_RAD):.2f} deg"
        )
    if lever > WEAK_LEVER_ARM_STD_M:
        reasons.append(
            f"lever-arm standard error {1e3 * lever:.1f} mm > {1e3 * WEAK_LEVER_ARM_STD_M:.0f} mm"
        )
    return "; ".join(reasons)


def intrinsics_from(report: Mapping[str, object] | None, label: str) -> RecordingIntrinsics | None:
    """The recording intrinsics a report (``RecordingIntrinsics.to_dict()``) holds, or None."""
    if report is None:
        return None
    try:
        return replace(RecordingIntrinsics.from_dict(report), label=label)
    except IntrinsicsError:
        return None


def intrinsics_of(summary: ImuSummary, label: str) -> RecordingIntrinsics | None:
    """The recording's own intrinsics stored in its file's report (None: none, unreadable)."""
    return intrinsics_from(summary.intrinsics, label)


def _chordal_mean(rotations: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to the weighted mean matrix (SVD, det +1)."""
    U, _, Vt = np.linalg.svd(np.einsum("n,nij->ij", weights, rotations))
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    return np.asarray(U @ D @ Vt)


@dataclass(frozen=True)
class ImuHelmet:
    """The helmet's calibration of one IMU and the device's intrinsics, over the dataset.

    Attributes:
        imu: IMU name.
        calibration: The helmet's calibration (None: fewer than
            :data:`MIN_HELMET_RECORDINGS` good recordings).
        recordings: Sequence ids whose own calibration entered it.
        rotation_deviation_deg: Sequence id -> angle of its own ``R_HI`` from the helmet's
            [deg] (every recording with its own calibration, weak ones too).
        lever_arm_deviation_mm: Sequence id -> distance of its own ``p_HI`` [mm].
        weak: Sequence id -> why its calibration is weak.
        device: The device's intrinsics pooled over the recordings (None: intrinsics off).
    """

    imu: str
    calibration: HelmetCalibration | None
    recordings: tuple[str, ...]
    rotation_deviation_deg: dict[str, float] = field(default_factory=dict)
    lever_arm_deviation_mm: dict[str, float] = field(default_factory=dict)
    weak: dict[str, str] = field(default_factory=dict)
    device: DeviceIntrinsics | None = None

    def spread(self) -> dict[str, float]:
        """RMS and largest deviation of the good recordings from the helmet's.

        Keys ``rotation_rms_deg``, ``rotation_max_deg``, ``lever_arm_rms_mm``,
        ``lever_arm_max_mm`` (NaN without a helmet calibration).
        """
        out = {}
        for name, values in (
            ("rotation", [self.rotation_deviation_deg[s] for s in self.recordings]),
            ("lever_arm", [self.lever_arm_deviation_mm[s] for s in self.recordings]),
        ):
            unit = "deg" if name == "rotation" else "mm"
            v = np.asarray(values, dtype=float)
            out[f"{name}_rms_{unit}"] = float(np.sqrt(np.mean(v**2))) if v.size else math.nan
            out[f"{name}_max_{unit}"] = float(v.max()) if v.size else math.nan
        return out

    def fallback(self, own: Calibration | None, reason: str) -> DerivedInputs | None:
        """The inputs that replace a failed (``own`` None) or weak calibration, or None."""
        if self.calibration is None:
            return None
        helmet = self.calibration
        n = len(self.recordings)
        if own is None:
            note = (
                f"calibration failed ({reason}); used the helmet's calibration of {n} "
                "recordings, the clock from the record stamps (a few ms uncertain)"
            )
            return DerivedInputs(calibration=helmet, calibration_source="dataset", notes=(note,))
        note = (
            f"calibration weak ({reason}); used the helmet's rotation and lever arm of {n} "
            "recordings, the recording's own clock"
        )
        merged = replace(own, R_HI=helmet.R_HI, p_HI=helmet.p_HI, method=helmet.method)
        return DerivedInputs(calibration=merged, calibration_source="dataset", notes=(note,))


@dataclass(frozen=True)
class OwnEstimate:
    """One recording's own calibration of one IMU (and its own intrinsics).

    Attributes:
        sequence_id: The recording.
        calibration: Its own (estimated) calibration.
        prior_s: The record-stamp prior of its clock offset [s] (NaN: unknown).
        intrinsics: Its own intrinsics (None: not estimated or not readable).
    """

    sequence_id: str
    calibration: Calibration
    prior_s: float = math.nan
    intrinsics: RecordingIntrinsics | None = None

    @property
    def rotation_std(self) -> float:
        """Weight's standard error of the rotation [rad] (floored; the limit when unknown)."""
        value = _finite(self.calibration.rotation_std_rad)
        return max(value if math.isfinite(value) else MAX_ROTATION_STD_RAD, _ROTATION_STD_FLOOR_RAD)

    @property
    def lever_arm_std(self) -> float:
        """Weight's standard error of the lever arm [m] (floored; the limit when unknown)."""
        value = _finite(self.calibration.lever_arm_std_m)
        return max(value if math.isfinite(value) else MAX_LEVER_ARM_STD_M, _LEVER_ARM_STD_FLOOR_M)


def owns_of_summaries(
    imu: str, summaries: Mapping[str, Mapping[str, ImuSummary]]
) -> list[OwnEstimate]:
    """The recordings whose prepared file holds their own (estimated) calibration of ``imu``."""
    out = []
    for seq, per_imu in sorted(summaries.items()):
        summary = per_imu.get(imu)
        if summary is None or summary.calibration is None:
            continue
        if summary.calibration_source == "estimated":
            own = intrinsics_of(summary, f"{seq}/{imu}")
            out.append(OwnEstimate(seq, summary.calibration, summary.clock_prior_s, own))
    return out


def _helmet_calibration(good: Sequence[OwnEstimate]) -> HelmetCalibration | None:
    if len(good) < MIN_HELMET_RECORDINGS:
        return None
    rotations = np.stack([np.asarray(o.calibration.R_HI, dtype=float) for o in good])
    lever = np.stack([np.asarray(o.calibration.p_HI, dtype=float) for o in good])
    w_rot = np.array([o.rotation_std**-2 for o in good])
    w_lev = np.array([o.lever_arm_std**-2 for o in good])
    deltas = [o.calibration.time_offset_s - o.prior_s for o in good if math.isfinite(o.prior_s)]
    return HelmetCalibration(
        R_HI=_chordal_mean(rotations, w_rot / w_rot.sum()),
        p_HI=(w_lev[:, None] * lever).sum(0) / w_lev.sum(),
        offset_minus_prior_s=float(np.median(deltas)) if deltas else 0.0,
        method=f"helmet-dataset({len(good)} recordings)",
    )


def helmet_of(
    imu: str,
    owns: Sequence[OwnEstimate] | Mapping[str, Mapping[str, ImuSummary]],
    *,
    with_intrinsics: bool = False,
) -> ImuHelmet:
    """The helmet's calibration of ``imu`` (and its device intrinsics) from the recordings.

    The result depends only on the set of recordings given (not on their order).

    Args:
        imu: IMU name.
        owns: The recordings' own estimates of ``imu`` (prepare's survey), or sequence id ->
            IMU name -> :func:`~helmetposer_data.cache.read_summary` of prepared files (those
            holding their own calibration are used: :func:`owns_of_summaries`).
        with_intrinsics: Pool the recordings' own intrinsics (``intrinsics="estimate"``) of
            the recordings that keep their own calibration.

    Returns:
        The :class:`ImuHelmet`.
    """
    if isinstance(owns, Mapping):
        owns = owns_of_summaries(imu, owns)
    owns = sorted(owns, key=lambda o: o.sequence_id)
    weak = {o.sequence_id: why for o in owns if (why := weakness(o.calibration))}
    good = [o for o in owns if o.sequence_id not in weak]
    helmet = _helmet_calibration(good)
    rotation, lever = {}, {}
    if helmet is not None:
        for o in owns:
            rel = np.asarray(o.calibration.R_HI, dtype=float).T @ helmet.R_HI
            rotation[o.sequence_id] = float(np.degrees(np.linalg.norm(so3.log(rel))))
            dist = np.linalg.norm(np.asarray(o.calibration.p_HI, dtype=float) - helmet.p_HI)
            lever[o.sequence_id] = float(1e3 * dist)
    device = None
    if with_intrinsics:
        keep_own = good if helmet is not None else owns
        found = [o.intrinsics for o in keep_own if o.intrinsics is not None]
        device = combine_recordings(found, label=imu) if found else None
    return ImuHelmet(
        imu=imu,
        calibration=helmet,
        recordings=tuple(o.sequence_id for o in good) if helmet is not None else (),
        rotation_deviation_deg=rotation,
        lever_arm_deviation_mm=lever,
        weak=weak,
        device=device,
    )
