"""Our per-window labels against an independent generator, a gtsam batch smoother (issue 10).

``gtsam_smoother.smooth_biases`` shares no code with the package's label path (no spline, no
Eq. 10 solver, its own pose interpolation and gtsam's pre-integration). Per window and per axis:

- on the synthetic twin with noise only (``RealismConfig.basic()``: IMU white noise,
  quantization, stamp jitter, Vicon noise; known truth), both are compared with the twin's
  truth in the delivered frame with Eq. 10's weighting (``synthetic.labels.delivered_truth``)
  and bounded by floors computed from the noise alone (``tests.support.label_floor``: the
  analytic raw-edge floor from the IMU and Vicon noise densities), never from our own error:
  ours within that floor and without a mean offset beyond what the noise explains; gtsam,
  which pools windows through the IMU's random walk, within a quarter of it.
  (On the realistic default twin the device intrinsics make each window's effective error
  follow the motion, which a random-walk smoother cannot follow: benchmarks/bench_labels.py
  measures that case, section 5; tests/test_realistic_twin.py checks ours there);
- on real EuRoC V1_02 (``../shared``), the per-window RMS of both against EuRoC's reference
  biases is bounded (not only the medians); the bounds are derived in the test.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helmetposer_data import so3, synthetic
from helmetposer_data.bag import AccUnit, RecordedSequence, read_sequence
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import compute_ground_truth
from helmetposer_data.groundtruth.calibration import Calibration
from helmetposer_data.streams import ViconArrays
from helmetposer_data.synthetic import SyntheticTruth
from tests.support.gtsam_smoother import (
    EUROC_ADIS16448,
    EurocRecording,
    SmootherSettings,
    interpolate_poses,
    load_euroc,
    rms_per_axis,
    shared_windows,
    smooth_biases,
)
from tests.support.label_floor import (
    edge_floor_from_noise,
    mean_offset,
    mean_offset_bound,
)
from tests.support.twin_labels import compare_with_smoother
from tests.support.twin_labels import labels as window_labels

IMUS = {"livox": "/livox/imu", "vectornav": "/vectorNAV/IMU"}
ACC_UNITS: dict[str, AccUnit] = {"livox": "g", "vectornav": "m/s^2"}
DURATION_S = 60.0
EUROC_GRAVITY = 9.81
Twin = tuple[RecordedSequence, SyntheticTruth]
#: SOURCE.md of the EuRoC excerpt: the median over windows agrees with the reference within
#: about 1e-3 rad/s and 0.03 m/s^2 per axis; this is the slow (window-to-window constant)
#: disagreement the reference allows.
EUROC_SLOW_TOLERANCE = {"acc": 0.03, "gyro": 1e-3}
#: The gyro scatter's cap: the raw-edge floor of the ADIS16448's white noise and the
#: smoother's Vicon-grade pose noise (1 mm, 0.1 deg at 100 Hz; tests.support.label_floor):
#: 5.0e-3 rad/s (measured scatter 1.2-2.2e-3). The accelerometer's raw-edge floor (0.2 m/s^2,
#: velocity by differences of 1 mm poses) bounds nothing useful, so there the bound is (1)'s.
EUROC_EDGE_FLOOR = edge_floor_from_noise(
    acc_noise_density=EUROC_ADIS16448.acc_noise_density,
    gyro_noise_density=EUROC_ADIS16448.gyro_noise_density,
    pos_sigma_m=1e-3,
    rot_sigma_rad=float(np.deg2rad(0.1)),
    vicon_interval_s=0.01,
    gravity=EUROC_GRAVITY,
)


# --------------------------------------------------------------------------- pose interpolation


def test_pose_interpolation_is_exact_for_cubics_and_refuses_gaps() -> None:
    t = np.arange(0.0, 2.0, 0.02)
    t = np.delete(t, np.arange(60, 70))  # a 0.22 s gap
    cubic = np.stack([t**3 - t, 0.5 * t**2, np.full_like(t, 1.7)], axis=1)
    rotvec = np.stack([0.3 * t, -0.2 * t, 0.1 * t], axis=1)  # one axis: Log is linear in t
    vicon = ViconArrays(t=t, p=cubic, q_wxyz=so3.rotvec_to_quat(rotvec))
    t_query = np.array([0.031, 0.5, 1.0, 1.25, 1.9, 0.01, 1.975])
    p, R, ok = interpolate_poses(vicon, t_query, max_gap_s=0.1)
    # Inside: exact; 1.25 s is inside the gap, 0.01 s and 1.975 s lack a full stencil.
    assert ok.tolist() == [True, True, True, False, True, False, False]
    tq = t_query[ok]
    expected = np.stack([tq**3 - tq, 0.5 * tq**2, np.full_like(tq, 1.7)], axis=1)
    np.testing.assert_allclose(p[ok], expected, atol=1e-12)
    rv = np.stack([0.3 * tq, -0.2 * tq, 0.1 * tq], axis=1)
    np.testing.assert_allclose(R[ok], so3.exp(rv), atol=1e-12)
    assert np.isnan(p[~ok]).all() and np.isnan(R[~ok]).all()


# --------------------------------------------------------------------------- synthetic twin


@pytest.fixture(scope="module")
def twins(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Twin]:
    root = tmp_path_factory.mktemp("twin")
    out: dict[str, Twin] = {}
    for sequence_id in ("A_w", "A_r", "A_c"):
        paths = synthetic.generate_sequence(
            root, sequence_id, duration_s=DURATION_S, realism=synthetic.RealismConfig.basic()
        )
        recording = read_sequence(paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
        out[sequence_id] = (recording, synthetic.load_truth(paths.truth))
    return out


@pytest.mark.parametrize("sequence_id", ["A_w", "A_r", "A_c"])
@pytest.mark.parametrize("imu", ["livox", "vectornav"])
def test_twin_labels_and_gtsam_match_the_truth_within_the_noise_floor(
    twins: dict[str, Twin], sequence_id: str, imu: str
) -> None:
    recording, truth = twins[sequence_id]
    both = compare_with_smoother(recording, truth, imu)
    theirs, valid, floor = both.theirs, both.valid, both.floor
    # The same windows; Levenberg-Marquardt converged.
    assert 0 < theirs.iterations < 50 and theirs.error_final < 1e-3 * theirs.error_initial
    assert valid.mean() > 0.9
    for kind in ("acc", "gyro"):
        ours_error, smoother_errors = both.errors(kind)
        # Ours: per-window noise well below the raw-edge floor, and no mean offset beyond
        # what that noise explains. Measured (python benchmarks/bench_realistic_floor.py
        # --basic, pipeline version 6): 0.0071-0.0099 m/s^2 against 0.051 (0.14-0.19x),
        # 0.91-1.23e-3 rad/s against 2.85e-3 (0.32-0.43x); version 4, before the IMU-aided
        # Vicon, 0.41-0.53x. The caps are test_realistic_twin.py's (0.3x / 0.6x), so a
        # pipeline that lost the aiding fails here.
        ours_rms = rms_per_axis(ours_error, valid)
        share = 0.3 if kind == "acc" else 0.6
        assert (ours_rms < share * floor[kind]).all(), (kind, ours_rms, floor[kind])
        offset = np.abs(mean_offset(ours_error, valid))
        bound = mean_offset_bound(np.full(3, floor[kind]), int(valid.sum()))
        assert (offset < bound).all(), (kind, offset, bound)
        # gtsam pools ~10 s of windows through the random walk: within a quarter of the
        # single-window floor (measured 0.007-0.074x it).
        smoother_error = rms_per_axis(smoother_errors, valid)
        assert (smoother_error < 0.25 * floor[kind]).all(), (kind, smoother_error, floor[kind])


# --------------------------------------------------------------------------- real EuRoC


@pytest.fixture(scope="module")
def euroc(shared_dir: Path) -> EurocRecording:
    folder = shared_dir / "data" / "euroc_v1_02_medium"
    if not folder.is_dir():
        pytest.skip(f"EuRoC V1_02 excerpt not found at {folder}")
    return load_euroc(folder)


def test_euroc_per_window_rms_against_the_reference_biases(euroc: EurocRecording) -> None:
    # T_BS is the identity and the two files share a clock (SOURCE.md).
    ours = compute_ground_truth(
        euroc.imu, euroc.vicon, GroundTruthConfig(gravity=EUROC_GRAVITY), Calibration.identity()
    )
    # Vicon-grade pose noise (1 mm, 0.1 deg per axis) and the ADIS16448's datasheet noise and
    # random walk. The smoother's chi^2/dof is then 10.6 (0.7-1.0 on the twin): this pose source
    # is noisier than that relative to this IMU. With 0.5-2 mm and the datasheet walk (2)
    # below holds (measured up to 0.025 m/s^2); a 10x walk, which fits (chi^2/dof 0.7-2.3),
    # lets the bias wander and gives 0.024-0.040 m/s^2 (benchmarks/bench_labels.py).
    settings = SmootherSettings(
        gravity=EUROC_GRAVITY,
        noise=EUROC_ADIS16448,
        pos_sigma_m=1e-3,
        rot_sigma_rad=np.deg2rad(0.1),
    )
    theirs = smooth_biases(
        euroc.imu,
        euroc.vicon,
        np.eye(3),
        np.zeros(3),
        0.0,
        settings,
        first_window_at=float(ours.windows.t0[0]),
    )
    n = shared_windows(ours.windows.t0, ours.windows.t1, theirs)
    valid = ours.valid[:n] & theirs.valid[:n]
    assert valid.sum() > 60  # the 40 s IMU excerpt: 77 windows
    ref_acc, ref_gyro = euroc.reference_window_bias(theirs.t, theirs.start[:n], theirs.stop[:n])
    ref = {"acc": ref_acc, "gyro": ref_gyro}
    for kind in ("acc", "gyro"):
        labels, smooth = window_labels(ours, kind, n), window_labels(theirs, kind, n)
        denoised = getattr(ours, f"bias_{kind}_denoised")[:n]
        # The label noise on this recording, without the reference: the per-window labels'
        # scatter about their own denoised track (measured 0.025-0.036 m/s^2,
        # 1.2-2.2e-3 rad/s; above the twin's floor: a MAV's vibration and its pose source).
        scatter = rms_per_axis(labels - denoised, valid)
        tolerance = EUROC_SLOW_TOLERANCE[kind]
        # (1) Ours: that noise (+10 %) plus at most the slow disagreement the reference allows.
        # Measured 0.027-0.040 m/s^2 against bounds 0.040-0.050; 1.2-2.3e-3 rad/s against
        # 1.6-2.7e-3 (the figures moved a little with the pipeline's re-timing and tilt).
        ours_rms = rms_per_axis(labels - ref[kind], valid)
        assert (ours_rms < np.hypot(1.1 * scatter, tolerance)).all(), (kind, ours_rms, scatter)
        # The gyro noise stays below the raw-edge floor of the noise figures, so (1) cannot
        # run away with it (the accelerometer's is no bound: see EUROC_EDGE_FLOOR).
        if kind == "gyro":
            assert (scatter < EUROC_EDGE_FLOOR[kind]).all(), (kind, scatter)
        # (2) gtsam: a smoother with the IMU's random walk leaves no white label noise (0.01-0.2x
        # the floor on the twin), so only the slow tolerance remains. Measured 0.016-0.022 m/s^2,
        # 1.3-2.5e-4 rad/s.
        smooth_rms = rms_per_axis(smooth - ref[kind], valid)
        assert (smooth_rms < tolerance).all(), (kind, smooth_rms)
        # (3) The two generators agree within 1.5x the label noise, as on the twin (measured
        # 0.85-1.17x).
        agreement = rms_per_axis(labels - smooth, valid)
        assert (agreement < 1.5 * scatter).all(), (kind, agreement, scatter)
        # The medians as well (SOURCE.md's figure).
        median = np.abs(np.median(labels[valid] - ref[kind][valid], axis=0))
        assert (median < tolerance).all(), (kind, median)
