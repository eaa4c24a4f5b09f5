"""IMU-to-helmet calibration against independent known truth.

References: scipy's ``Rotation.align_vectors`` for Eq. 1; IMU data simulated here from the
analytic head of test_interpolation.py with a known mounting, clock offset and biases; the
synthetic twin's truth files (both IMUs, all three motions); and real EuRoC data, whose
ground truth is given in the IMU frame (so R_HI = I, p_HI = 0), also with a known synthetic
mounting applied to the poses.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helmetposer_data.groundtruth.calibration import (
    Calibration,
    CalibrationError,
    calibrate,
    procrustes_rotation,
)
from helmetposer_data.groundtruth.interpolation import interpolate_vicon, transform_track
from tests.test_interpolation import AnalyticHead, Sines, make_vicon

GRAVITY = 9.781
R_TRUE = Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix()
P_TRUE = np.array([0.05, -0.03, 0.12])
OFFSET_TRUE = 0.0123
BIAS_GYRO = np.array([0.01, -0.02, 0.005])
BIAS_ACC = np.array([0.1, -0.05, 0.2])
#: Time-offset tolerance [s]: the largest error measured on the twin and the analytic head is
#: 0.2 ms (90 s, six cases); 1.5x that, so an estimator off by 0.5 ms fails every case whose
#: own error is below 0.2 ms (the mutation check, docs/TESTING.md).
TIME_OFFSET_TOL_S = 3e-4


def rotation_error_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.rad2deg(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1))))


def simulate_imu(
    head: AnalyticHead,
    duration: float = 60.0,
    *,
    R_HI: np.ndarray = R_TRUE,
    p_HI: np.ndarray = P_TRUE,
    offset: float = OFFSET_TRUE,
    seed: int = 0,
) -> SimpleNamespace:
    """ImuSamples-like 200 Hz data: measured = true + bias + white noise, stamp = t + offset."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.3, duration - 0.3, 1 / 200)
    R_WH = head.rotation(t).as_matrix()
    w, al = head.omega_body(t), head.alpha_body(t)
    lever = np.cross(al, p_HI) + np.cross(w, np.cross(w, p_HI))
    a_WI = head.acceleration(t) + np.einsum("nij,nj->ni", R_WH, lever)
    R_WI = R_WH @ R_HI
    f_I = np.einsum("nji,nj->ni", R_WI, a_WI + np.array([0.0, 0.0, GRAVITY]))
    return SimpleNamespace(
        topic="/test/imu",
        t=t + offset,
        gyro=w @ R_HI + BIAS_GYRO + rng.normal(0, 1e-3, w.shape),
        acc=f_I + BIAS_ACC + rng.normal(0, 1e-2, f_I.shape),
        valid=np.ones(t.size, bool),
    )


# ------------------------------------------------------------------------------ Eq. 1


def test_procrustes_agrees_with_scipy_align_vectors() -> None:
    rng = np.random.default_rng(0)
    R = Rotation.random(random_state=1).as_matrix()
    A = rng.normal(size=(500, 3))
    B = A @ R.T + rng.normal(0, 0.05, (500, 3))
    R_hat, S = procrustes_rotation(A, B)
    reference, _ = Rotation.align_vectors(B, A)  # argmin sum ||B_i - R A_i||^2
    np.testing.assert_allclose(R_hat, reference.as_matrix(), atol=1e-12)
    assert S[0] >= S[1] >= S[2] > 0


def test_procrustes_det_fix_returns_a_rotation_for_reflected_data() -> None:
    A = np.random.default_rng(2).normal(size=(200, 3))
    R_hat, _ = procrustes_rotation(A, -A)  # the best orthogonal map is -I (det -1)
    assert np.linalg.det(R_hat) == pytest.approx(1.0)
    np.testing.assert_allclose(R_hat.T @ R_hat, np.eye(3), atol=1e-12)


# ------------------------------------------------------------------ analytic, known truth


@pytest.mark.parametrize("motion", ["walk", "run"])
def test_calibrate_recovers_an_analytic_mounting(motion: str) -> None:
    head = AnalyticHead(motion)
    cal = calibrate(simulate_imu(head, seed=4), make_vicon(head, 60.0, seed=4), gravity=GRAVITY)
    # measured (walk / run): 0.03 / 0.03 deg, 0.06 / 0.01 ms, 0.1 / 0.4 cm
    assert rotation_error_deg(cal.R_HI, R_TRUE) < 0.2
    assert abs(cal.time_offset_s - OFFSET_TRUE) < TIME_OFFSET_TOL_S
    assert np.linalg.norm(cal.p_HI - P_TRUE) < 0.01
    np.testing.assert_allclose(cal.bias_gyro, BIAS_GYRO, atol=1e-3)
    # Measured <= 3e-3 m/s^2 (the 0.03 deg rotation error moves 5e-3 m/s^2 of gravity); 0.01
    # is a fifth of the smallest component, so a zero or halved bias fails.
    np.testing.assert_allclose(cal.bias_acc, BIAS_ACC, atol=0.01)
    assert cal.quality > 0.99 and cal.correlation_peak > 0.99
    assert cal.n_samples > 10_000 and "procrustes" in cal.method
    # the reported uncertainties are honest within a factor of a few
    assert rotation_error_deg(cal.R_HI, R_TRUE) < 4 * np.rad2deg(cal.rotation_std_rad)
    assert abs(cal.time_offset_s - OFFSET_TRUE) < 4 * cal.time_offset_std_s + 1e-4


def test_calibration_skips_vicon_gaps_and_negative_offsets() -> None:
    head = AnalyticHead("walk")
    imu = simulate_imu(head, offset=-0.031, seed=5)
    vicon = make_vicon(head, 60.0, seed=5, drop=(25.0, 26.0))
    cal = calibrate(imu, vicon, gravity=GRAVITY)
    assert abs(cal.time_offset_s + 0.031) < TIME_OFFSET_TOL_S
    assert rotation_error_deg(cal.R_HI, R_TRUE) < 0.2
    assert np.linalg.norm(cal.p_HI - P_TRUE) < 0.01


def test_lever_arm_switch_and_why_it_is_on_by_default() -> None:
    head = AnalyticHead("walk")
    imu, vicon = simulate_imu(head, seed=6), make_vicon(head, 60.0, seed=6)
    with_arm = calibrate(imu, vicon, gravity=GRAVITY)
    without = calibrate(imu, vicon, gravity=GRAVITY, estimate_lever_arm=False)
    assert without.p_HI.tolist() == [0.0, 0.0, 0.0] and "lever" not in without.method
    np.testing.assert_allclose(with_arm.R_HI, without.R_HI, atol=1e-12)
    # the fitted lever arm explains part of the specific force ...
    assert with_arm.acc_residual_rms < 0.9 * without.acc_residual_rms
    # ... and makes the IMU-frame ground truth right: v_WI = v_WH + R_WH (omega_H x p_HI)
    t = np.arange(2.0, 58.0, 0.005)
    track = interpolate_vicon(vicon, t)
    v_true = head.velocity(t) + head.rotation(t).apply(np.cross(head.omega_body(t), P_TRUE))
    errors = {}
    for name, cal in (("with", with_arm), ("without", without)):
        v = transform_track(track, cal.R_HI, cal.p_HI).v
        errors[name] = float(np.sqrt(np.mean(np.sum((v - v_true) ** 2, axis=1))))
    # measured: 13 mm/s with the lever arm, 70 mm/s without
    assert errors["with"] < 0.02 and errors["without"] > 3 * errors["with"]


# ------------------------------------------------------------------------ weak motion


def still_head() -> AnalyticHead:
    head = AnalyticHead("walk")
    head.pos = [Sines(0.5, 0, [(0.002, 0.3, 0.0)]), Sines(0.2), Sines(1.6)]
    head.yaw = Sines(0.3, 0, [(0.005, 0.4, 0.0)])
    head.pitch = Sines(0.05, 0, [(0.003, 0.3, 1.0)])
    head.roll = Sines(0.0, 0, [(0.003, 0.2, 2.0)])
    return head


def yaw_only_head() -> AnalyticHead:
    head = AnalyticHead("walk")
    head.pitch, head.roll = Sines(0.05), Sines(0.0)
    return head


def test_too_little_rotation_raises_and_says_what_to_do() -> None:
    head = still_head()
    with pytest.raises(CalibrationError, match=r"too little rotation.*calibration=Calibration"):
        calibrate(simulate_imu(head), make_vicon(head, 60.0))


def test_rotation_about_one_axis_raises() -> None:
    head = yaw_only_head()
    with pytest.raises(CalibrationError, match=r"one axis only.*calibration="):
        calibrate(simulate_imu(head), make_vicon(head, 60.0))


def test_offset_beyond_the_search_range() -> None:
    head = AnalyticHead("walk")
    imu, vicon = simulate_imu(head, offset=0.08), make_vicon(head, 60.0)
    with pytest.raises(CalibrationError, match="raise max_offset_s"):
        calibrate(imu, vicon, max_offset_s=0.05)
    cal = calibrate(imu, vicon, max_offset_s=0.15)
    assert abs(cal.time_offset_s - 0.08) < TIME_OFFSET_TOL_S


def test_unrelated_imu_and_vicon_do_not_correlate() -> None:
    imu = simulate_imu(AnalyticHead("walk"))
    other = AnalyticHead("walk")
    other.yaw = Sines(0.0, 0, [(0.6, 0.13, 1.0), (0.3, 0.71, 0.0)])
    other.pitch = Sines(0.0, 0, [(0.2, 0.29, 0.0), (0.1, 1.1, 2.0)])
    other.roll = Sines(0.0, 0, [(0.2, 0.43, 3.0)])
    with pytest.raises(CalibrationError, match=r"do not correlate|poorly determined"):
        calibrate(imu, make_vicon(other, 60.0))


def test_too_few_imu_samples() -> None:
    head = AnalyticHead("walk")
    imu = simulate_imu(head)
    imu.valid[:] = False
    imu.valid[:150] = True
    with pytest.raises(CalibrationError, match="/test/imu: only 150 valid samples"):
        calibrate(imu, make_vicon(head, 60.0))


# ---------------------------------------------------------------------- constructors


def test_identity_known_and_dict_round_trip() -> None:
    ident = Calibration.identity()
    assert ident.R_HI.tolist() == np.eye(3).tolist() and ident.time_offset_s == 0.0
    known = Calibration.from_known(R_TRUE, P_TRUE, 0.004)
    assert known.method == "given" and known.p_HI.tolist() == P_TRUE.tolist()
    head = AnalyticHead("walk")
    fitted = calibrate(simulate_imu(head), make_vicon(head, 60.0))
    text = json.dumps(fitted.to_dict())
    back = Calibration.from_dict(json.loads(text))
    np.testing.assert_array_equal(back.R_HI, fitted.R_HI)
    np.testing.assert_array_equal(back.bias_acc, fitted.bias_acc)
    assert back.quality == fitted.quality and back.method == fitted.method
    with pytest.raises(CalibrationError, match="not a rotation"):
        Calibration.from_known(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(CalibrationError, match="3-vector"):
        Calibration.from_known(np.eye(3), [0.0, 1.0])
    with pytest.raises(CalibrationError, match="lacks"):
        Calibration.from_dict({"R_HI": np.eye(3).tolist()})


# ------------------------------------------------------------------------ synthetic twin


@pytest.fixture(scope="module")
def twin(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    from helmetposer_data import synthetic

    root = tmp_path_factory.mktemp("twin_cal")
    out = {}
    for sid in ("C_w", "C_r", "C_c"):
        # Version 1's twin (noise only); drift and tilt have their own tests.
        paths = synthetic.generate_sequence(
            root, sid, duration_s=90.0, seed=11, realism=synthetic.RealismConfig.basic()
        )
        out[sid] = (paths, synthetic.load_truth(paths.truth))
    return out


def twin_streams(truth, imu: str) -> tuple[SimpleNamespace, SimpleNamespace]:
    """IMU and Vicon messages exactly as the bag holds them (converted units)."""
    imu_data = SimpleNamespace(
        topic=str(truth[f"{imu}/topic"]),
        t=truth[f"{imu}/t_stamp"],
        gyro=truth[f"{imu}/gyro_meas"],
        acc=truth[f"{imu}/acc_meas"],
    )
    vicon = SimpleNamespace(
        topic=str(truth["vicon/topic"]),
        t=truth["vicon/t_stamp"],
        p=truth["vicon/p_WH_meas"],
        q_wxyz=truth["vicon/q_WH_meas_wxyz"],
    )
    return imu_data, vicon


@pytest.mark.parametrize("imu", ["livox", "vectornav"])
@pytest.mark.parametrize("sid", ["C_w", "C_r", "C_c"])
def test_twin_calibration_recovers_the_simulated_mounting(twin, sid: str, imu: str) -> None:
    _, truth = twin[sid]
    cal = calibrate(*twin_streams(truth, imu), gravity=truth.gravity)
    # measured over the six cases (90 s): <= 0.03 deg, <= 0.2 ms, <= 0.3 cm
    assert rotation_error_deg(cal.R_HI, truth[f"{imu}/R_HI"]) < 0.2
    assert abs(cal.time_offset_s - float(truth[f"{imu}/clock_offset_s"])) < TIME_OFFSET_TOL_S
    assert np.linalg.norm(cal.p_HI - truth[f"{imu}/p_HI"]) < 0.01
    np.testing.assert_allclose(cal.bias_gyro, truth[f"{imu}/bias_gyro"].mean(0), atol=2e-3)
    assert cal.quality > 0.99


def test_twin_through_the_bag_reader(twin) -> None:
    from helmetposer_data import bag

    paths, truth = twin["C_w"]
    imu = bag.read_imu(paths.bag, str(truth["livox/topic"]), acc_unit=str(truth["livox/acc_unit"]))
    vicon = bag.read_vicon(paths.bag, str(truth["vicon/topic"]))
    cal = calibrate(imu, vicon, gravity=truth.gravity)
    assert rotation_error_deg(cal.R_HI, truth["livox/R_HI"]) < 0.2
    assert abs(cal.time_offset_s - float(truth["livox/clock_offset_s"])) < TIME_OFFSET_TOL_S
    assert np.linalg.norm(cal.p_HI - truth["livox/p_HI"]) < 0.01


# ------------------------------------------------------------------------- real EuRoC


@pytest.fixture(scope="module")
def euroc(shared_dir: Path) -> dict[str, np.ndarray]:
    folder = shared_dir / "data" / "euroc_v1_02_medium"
    if not folder.is_dir():
        pytest.skip(f"EuRoC data not found at {folder}")
    imu = np.loadtxt(folder / "imu0.csv", delimiter=",", comments="#")
    gt = np.loadtxt(folder / "state_groundtruth_estimate0.csv", delimiter=",", comments="#")
    return {"imu": imu, "gt": gt}


@pytest.mark.parametrize("mounted", [False, True])
def test_euroc_real_data(euroc, mounted: bool) -> None:
    imu_rows, gt = euroc["imu"], euroc["gt"]
    poses = gt[::4]  # 200 Hz -> 50 Hz, a stand-in for the helmet Vicon
    rot_WB = Rotation.from_quat(np.c_[poses[:, 5:8], poses[:, 4]])
    p_WB = poses[:, 1:4]
    R_true, p_true = np.eye(3), np.zeros(3)
    if mounted:  # a helmet frame H rigidly attached to the body with a known pose
        rot_BH = Rotation.from_euler("xyz", [30, -50, 140], degrees=True)
        p_BH = np.array([0.08, -0.05, 0.12])
        rot_WB, p_WB = rot_WB * rot_BH, p_WB + rot_WB.apply(p_BH)
        R_true, p_true = rot_BH.inv().as_matrix(), -rot_BH.inv().apply(p_BH)
    q = rot_WB.as_quat()
    vicon = SimpleNamespace(
        topic="euroc/gt", t=poses[:, 0] * 1e-9, p=p_WB, q_wxyz=np.c_[q[:, 3], q[:, :3]]
    )
    imu = SimpleNamespace(
        topic="euroc/imu0", t=imu_rows[:, 0] * 1e-9, gyro=imu_rows[:, 1:4], acc=imu_rows[:, 4:7]
    )
    cal = calibrate(imu, vicon, gravity=9.81)
    # measured: 0.11 deg from identity, -1.03 ms, 0.18 cm (the reference's own accuracy)
    assert rotation_error_deg(cal.R_HI, R_true) < 0.3
    assert abs(cal.time_offset_s) < 3e-3
    assert np.linalg.norm(cal.p_HI - p_true) < 0.01
    # the jointly fitted constant biases agree with EuRoC's reference biases over the crop
    t_imu = imu.t
    inside = (gt[:, 0] * 1e-9 >= t_imu[0]) & (gt[:, 0] * 1e-9 <= t_imu[-1])
    np.testing.assert_allclose(cal.bias_gyro, np.median(gt[inside, 11:14], 0), atol=1e-3)
    np.testing.assert_allclose(cal.bias_acc, np.median(gt[inside, 14:17], 0), atol=0.03)


def test_imu_on_another_clock_is_aligned_through_record_stamps(twin) -> None:
    # e.g. a Livox whose header stamps count from its own power-on, not ROS time
    from dataclasses import replace

    from helmetposer_data import bag

    paths, truth = twin["C_w"]
    imu = bag.read_imu(paths.bag, str(truth["livox/topic"]), acc_unit="g")
    vicon = bag.read_vicon(paths.bag, str(truth["vicon/topic"]))
    jump = -1_699_998_765.4321  # header clock far from the recording clock
    far = replace(imu, t=imu.t + jump)
    with pytest.raises(CalibrationError):  # without record stamps nothing overlaps
        calibrate(SimpleNamespace(t=far.t, gyro=far.gyro, acc=far.acc), vicon)
    cal = calibrate(far, vicon, gravity=truth.gravity)
    true_offset = float(truth["livox/clock_offset_s"]) + jump
    assert abs(cal.time_offset_s - true_offset) < TIME_OFFSET_TOL_S
    assert rotation_error_deg(cal.R_HI, truth["livox/R_HI"]) < 0.2
    assert "record-stamp-prior" in cal.method
    from helmetposer_data.groundtruth import GroundTruthConfig, compute_ground_truth

    gt = compute_ground_truth(far, vicon, GroundTruthConfig(gravity=truth.gravity))
    assert gt.valid.mean() > 0.9
    assert abs(gt.t[0] - vicon.t[0]) < 1.0  # the samples now live on the Vicon clock
