"""Types and limits of the ground-truth pipeline (:mod:`helmetposer_data.groundtruth`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.groundtruth import intrinsics as intr
from helmetposer_data.groundtruth.records import (
    Calibration,
    CorrectedLabels,
    ImuLabels,
)

#: An IMU interval longer than this many median sample periods is a dropout: the windows
#: containing it are invalid (pre-integrating across it would hold one sample too long).
IMU_GAP_FACTOR = 2.5
#: More of the Vicon samples than this inside outlier intervals is an error, not a screen.
MAX_OUTLIER_SHARE = 0.2
#: The lever-arm correction of the intrinsics fit is applied to an estimated calibration when
#: every axis's standard error is below this [m] ...
LEVER_ARM_REFINE_MAX_STD_M = 0.005
#: ... and the correction is below this [m] (a larger one means a wrong calibration: reported).
LEVER_ARM_REFINE_MAX_M = 0.05
#: ``R_HI`` is turned by the gyroscope fit's absorbed rotation when it is below this [rad].
ROTATION_REFINE_MAX_RAD = float(np.deg2rad(2.0))


class GroundTruthError(HelmetPoserError, RuntimeError):
    """The ground truth of a recording cannot be computed (the message says why and how)."""


@dataclass(frozen=True, kw_only=True)
class GroundTruth(ImuLabels):
    """Ground truth of one IMU of one recording (the fields of :class:`ImuLabels` and these).

    Attributes:
        config: The settings used.
        calibration: IMU-to-helmet calibration used.
        t: (N,) IMU sample times on the Vicon clock (``calibration.vicon_time`` of the
            re-timed stamps) [s].
        acc: (N,3) measured specific force [m/s^2] (samples inside the Vicon span).
        gyro: (N,3) measured angular rate [rad/s].
        track: Ground truth of the IMU frame at ``t`` (``p_WI``, ``q_WI``, ``v_WI``, valid).
        windows: The K windows.
        preint: Pre-integration at zero bias.
        alpha_gt: (K,3) Eq. 9 alpha [m] (with ``gravity_w``).
        beta_gt: (K,3) Eq. 9 beta [m/s].
        gamma_gt_wxyz: (K,4) Eq. 9 gamma.
        biases: Per-window ground-truth biases with quality fields (Eq. 10).
        bias_acc_denoised: (K,3) denoised accelerometer bias track [m/s^2].
        bias_gyro_denoised: (K,3) denoised gyroscope bias track [rad/s].
        valid: (K,) window usable (``reasons == 0``).
        imu_valid: (N,) IMU sample usable (finite, not next to an IMU dropout).
        report: Counts and figures (see ``compute_ground_truth``).
        reasons: (K,) int8 reason code per window (``screening.REASONS``; 0 = valid).
        imu_index: (N,) index of each sample in the IMU stream given.
        gravity_w: (3,) gravity in the Vicon world frame used for the labels [m/s^2].
        intrinsics: The recording's own intrinsics (``config.intrinsics == "estimate"``),
            else None.
        corrected: The corrected labels (``config.corrected_labels``), else None.
    """

    report: dict[str, object] = field(default_factory=dict)
    reasons: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    imu_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    gravity_w: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    intrinsics: intr.RecordingIntrinsics | None = None
    corrected: CorrectedLabels | None = None


@dataclass(frozen=True)
class RecordingSurvey:
    """Prepare's first pass over one IMU of one recording (:func:`survey_recording`).

    Attributes:
        calibration: The estimated calibration (unrefined by the intrinsics fit: the one the
            paper labels use), or None when calibration failed.
        intrinsics: The recording's own intrinsics (``config.intrinsics == "estimate"`` and
            a calibration), else None.
        clock_prior_s: The record-stamp prior of the clock offset (``clock_prior_s``), for a
            calibration taken from other recordings.
        error: Why the calibration failed ("" when it did not).
        lever_arm: What became of the intrinsics fit's lever-arm correction.
    """

    calibration: Calibration | None
    intrinsics: intr.RecordingIntrinsics | None
    clock_prior_s: float
    error: str = ""
    lever_arm: str = ""


@dataclass(frozen=True)
class HelmetCalibration:
    """A calibration taken from the other recordings of the helmet (one per helmet).

    ``R_HI`` and ``p_HI`` are the helmet's; the clock is the recording's own: its record-stamp
    prior (``calibration.clock_prior_s``) plus the offset the other recordings show over
    their priors (the transport-delay difference, stable per device).

    Attributes:
        R_HI: (3,3) rotation IMU -> helmet.
        p_HI: (3,) lever arm [m].
        offset_minus_prior_s: Median over the recordings of ``time_offset_s - prior`` [s].
        method: Label stored in ``Calibration.method``.
    """

    R_HI: np.ndarray
    p_HI: np.ndarray  # noqa: N815 (the frame convention of docs/ARCHITECTURE.md)
    offset_minus_prior_s: float
    method: str = "helmet"

    def for_prior(self, prior_s: float) -> Calibration:
        """The calibration of a recording whose record-stamp prior is ``prior_s``."""
        return Calibration.from_known(
            self.R_HI, self.p_HI, prior_s + self.offset_minus_prior_s, method=self.method
        )
