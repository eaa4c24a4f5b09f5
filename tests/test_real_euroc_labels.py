"""Real EuRoC V1_02: per-window labels not worse than main a2451b2 (issue 14's "Done when").

Reference: the EuRoC state estimate's bias columns at the window middles (independent of the
pipeline; ``tests.test_groundtruth._euroc_streams``). Default settings, g = 9.81, identity
and estimated calibration. The bounds are the issue's criterion itself ("per-window RMS vs the
reference not worse than" main a2451b2), i.e. a2451b2's figures measured with this same
reference and statistic (``git archive a2451b2``, this test's computation):
gyro 3.31 / 2.77 mrad/s, acc 0.0588 / 0.0597 m/s^2 (identity / estimated calibration).
Measured with the IMU-aided Vicon (pipeline version 5): gyro 2.32 / 1.54, acc 0.0587 /
0.0594 (``python benchmarks/bench_aiding.py --euroc``; version 4 missed the acc by 1 %).
"""

from __future__ import annotations

import numpy as np
import pytest

from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import compute_ground_truth
from helmetposer_data.groundtruth.calibration import Calibration
from tests.test_groundtruth import _euroc_streams

#: main a2451b2, (identity, estimated calibration): gyro [rad/s], acc [m/s^2].
A2451B2_GYRO = (3.31e-3, 2.77e-3)
A2451B2_ACC = (0.0588, 0.0597)
CALIBRATIONS = {"identity": Calibration.identity(), "estimated": None}


def _rms_norm(diff: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


def _label_rms(calibration: Calibration | None) -> tuple[float, float]:
    """(gyro, acc) per-window RMS of the label error norm against the reference."""
    imu, vicon, state = _euroc_streams()
    gt = compute_ground_truth(imu, vicon, GroundTruthConfig(gravity=9.81), calibration=calibration)
    assert gt.valid.sum() > 60
    t_ref = state[:, 0] * 1e-9
    ref = np.stack([np.interp(gt.windows.t_mid, t_ref, state[:, c]) for c in range(11, 17)], 1)
    v = gt.valid
    return (
        _rms_norm(gt.biases.bias_gyro[v] - ref[v, :3]),
        _rms_norm(gt.biases.bias_acc[v] - ref[v, 3:]),
    )


@pytest.mark.parametrize("index,name", list(enumerate(CALIBRATIONS)))
def test_euroc_gyro_labels_not_worse_than_a2451b2(index: int, name: str) -> None:
    gyro, _ = _label_rms(CALIBRATIONS[name])
    assert gyro <= A2451B2_GYRO[index]


@pytest.mark.parametrize("index,name", list(enumerate(CALIBRATIONS)))
def test_euroc_acc_labels_not_worse_than_a2451b2(index: int, name: str) -> None:
    _, acc = _label_rms(CALIBRATIONS[name])
    assert acc <= A2451B2_ACC[index]
