"""The ground-truth pipeline in one call: IMU + Vicon -> per-window ground-truth biases.

``compute_ground_truth(imu, vicon, config)`` runs, for one IMU of one recording:

1. stamp re-timing (``retiming.retime``, ``config.retime_stamps``): IMU and Vicon stamps put
   back on their fixed-rate clocks where the stamps support it (arrival jitter removed);
2. the Vicon trajectory fitted once (low-passed cubic splines, ``interpolation.fit_vicon``);
3. calibration (``calibration.calibrate``, unless one is given): ``R_HI``, lever arm
   ``p_HI``, the clock offset and (``config.estimate_clock_drift``) a linear clock drift;
4. IMU stamps moved to the Vicon clock (``Calibration.vicon_time``) and samples outside the
   Vicon span dropped; the Vicon pose at those times, moved to the IMU frame;
5. windows of ``window_intervals`` IMU intervals, pre-integration at zero bias (Eq. 4-8);
6. the ground-truth deltas (Eq. 9) and per-window biases (Eq. 10, iterated);
7. screening (``config.screen_windows``): Vicon innovation outliers (jumps, glitches);
8. the world tilt (``config.estimate_tilt``): gravity in the Vicon frame estimated with the
   biases (``tilt.estimate_tilt``) and the deltas and biases re-solved with it;
9. screening of the pre-integration residuals, reason codes, the denoised track, a report.

With ``config.intrinsics == "estimate"``, after step 4 the gyro and accel 3x3 intrinsics are
estimated against the Vicon truth (``intrinsics.estimate_recording``: the accelerometer fit
solves a lever-arm correction and a residual tilt with E), an estimated calibration takes
the corrected lever arm, and with ``config.corrected_labels`` the labels of the
measurements corrected with the intrinsics are solved too (:class:`CorrectedLabels`; the
paper's Eq. 10 labels are always computed). :func:`survey_recording` runs steps 1-4 and the
intrinsics only: prepare's first pass (one calibration per helmet, intrinsics per device);
:class:`SurveyedRecording` gives that survey and then the labels, re-timing the streams once.

A window is *valid* when its reason code is 0 (``screening.REASONS``): none of its samples
is inside or next to a Vicon gap longer than ``max_gap_s``, none is a bad IMU sample (NaN/inf,
or next to an IMU dropout longer than ``IMU_GAP_FACTOR`` sample periods), everything is
finite, it touches no Vicon outlier, its residuals are not outliers and the solver converged.

Example:
    >>> from helmetposer_data.bag import read_sequence  # doctest: +SKIP
    >>> rec = read_sequence("A_w.bag", {"livox": "/livox/imu"}, "/vicon/helmet")  # doctest: +SKIP
    >>> gt = compute_ground_truth(rec.imus["livox"], rec.vicon)  # doctest: +SKIP
    >>> gt.biases.bias_gyro.shape, gt.report["n_valid"]  # doctest: +SKIP
    ((599, 3), 594)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

# Names load their module on first use: the records (``records``, ``biases``,
# ``preintegration``) are numpy-only and the cache reads them without scipy.
_LAZY = {
    "compute_ground_truth": "helmetposer_data.groundtruth.pipeline",
    "survey_recording": "helmetposer_data.groundtruth.pipeline",
    "SurveyedRecording": "helmetposer_data.groundtruth.pipeline",
    "vicon_front": "helmetposer_data.groundtruth.pipeline",
    "GroundTruth": "helmetposer_data.groundtruth._model",
    "GroundTruthError": "helmetposer_data.groundtruth._model",
    "HelmetCalibration": "helmetposer_data.groundtruth._model",
    "RecordingSurvey": "helmetposer_data.groundtruth._model",
    "IMU_GAP_FACTOR": "helmetposer_data.groundtruth._model",
    "LEVER_ARM_REFINE_MAX_M": "helmetposer_data.groundtruth._model",
    "LEVER_ARM_REFINE_MAX_STD_M": "helmetposer_data.groundtruth._model",
    "MAX_OUTLIER_SHARE": "helmetposer_data.groundtruth._model",
    "ROTATION_REFINE_MAX_RAD": "helmetposer_data.groundtruth._model",
    "CorrectedLabels": "helmetposer_data.groundtruth._model",
    "REASONS": "helmetposer_data.groundtruth.screening",
    "GroundTruthConfig": "helmetposer_data.config",
}

__all__ = sorted(_LAZY)

if TYPE_CHECKING:  # pragma: no cover
    from helmetposer_data.config import GroundTruthConfig  # noqa: F401
    from helmetposer_data.groundtruth._model import (  # noqa: F401
        IMU_GAP_FACTOR,
        LEVER_ARM_REFINE_MAX_M,
        LEVER_ARM_REFINE_MAX_STD_M,
        MAX_OUTLIER_SHARE,
        ROTATION_REFINE_MAX_RAD,
        CorrectedLabels,
        GroundTruth,
        GroundTruthError,
        HelmetCalibration,
        RecordingSurvey,
    )
    from helmetposer_data.groundtruth.pipeline import (  # noqa: F401
        SurveyedRecording,
        compute_ground_truth,
        survey_recording,
        vicon_front,
    )
    from helmetposer_data.groundtruth.screening import REASONS  # noqa: F401


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'helmetposer_data.groundtruth' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
