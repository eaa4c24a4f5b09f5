"""The ground truth on REAL motion capture (BROAD): issue 14's "Done when" with default settings.

The reference is independent of the pipeline: the rest-phase mean gyro of each trial
(``tests.support.broad.rest_gyro_bias``; a MEMS gyro bias does not move over a 3-minute trial).
Bounds: the issue's right-hand column (no Vicon smoothing, no screening, the best that was
measured before this work), the denoised track within 1.1x of that column's, and at most 2 %
of the windows invalid for non-gap reasons.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import compute_ground_truth
from helmetposer_data.groundtruth.screening import REASONS
from tests.conftest import REPO_ROOT, SHARED_DIR
from tests.support.broad import BROAD_GRAVITY, load_broad

VENDORED = REPO_ROOT / "tests" / "data" / "broad" / "03_undisturbed_slow_rotation_C_first75s.npz"
SHARED = SHARED_DIR / "data" / "broad"
#: trial -> (gyro label RMS, denoised RMS) [mrad/s] of the issue's right-hand column.
ISSUE_COLUMN = {
    "03": (8.1, 0.87),
    "07": (13.9, 1.00),
    "10": (6.5, 0.47),
    "15": (19.8, 1.78),
    "24": (10.3, 0.78),
    "32": (7.6, 0.94),
}
MAX_NON_GAP_SHARE = 0.02


def _rms_norm(diff: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


def _check(path: Path) -> None:
    rec = load_broad(path)
    gt = compute_ground_truth(rec.imu, rec.vicon, GroundTruthConfig(gravity=BROAD_GRAVITY))
    non_gap = (gt.reasons != 0) & (gt.reasons != REASONS["vicon_gap"])
    assert non_gap.mean() <= MAX_NON_GAP_SHARE, np.bincount(gt.reasons).tolist()
    label_bound, denoised_bound = ISSUE_COLUMN[rec.trial]
    label = 1e3 * _rms_norm(gt.biases.bias_gyro[gt.valid] - rec.rest_bias_gyro)
    denoised = 1e3 * _rms_norm(gt.bias_gyro_denoised[gt.valid] - rec.rest_bias_gyro)
    assert label <= label_bound
    assert denoised <= 1.1 * denoised_bound


def test_vendored_broad_trial_keeps_its_windows_and_labels() -> None:
    """Every clone: 75 s of trial 03 (its start rest included)."""
    rec = load_broad(VENDORED)
    assert rec.fs == pytest.approx(285.714, abs=1e-3)  # a non-200 Hz IMU: windows of 0.35 s
    gt = compute_ground_truth(rec.imu, rec.vicon, GroundTruthConfig(gravity=BROAD_GRAVITY))
    assert gt.windows.t1[0] - gt.windows.t0[0] == pytest.approx(100 / rec.fs, rel=1e-3)
    non_gap = (gt.reasons != 0) & (gt.reasons != REASONS["vicon_gap"])
    assert non_gap.mean() <= MAX_NON_GAP_SHARE
    label = 1e3 * _rms_norm(gt.biases.bias_gyro[gt.valid] - rec.rest_bias_gyro)
    assert label <= ISSUE_COLUMN["03"][0]


@pytest.mark.parametrize("trial", sorted(ISSUE_COLUMN))
def test_shared_broad_trials_meet_the_issue(trial: str) -> None:
    files = sorted(SHARED.glob(f"{trial}_*.npz"))
    if not files:
        pytest.skip(f"BROAD trial {trial} not found in {SHARED} (only CI and dev machines have it)")
    _check(files[0])
