"""IMU-aided Vicon (``groundtruth.aiding``) against a known pose truth.

The truth: a fast multi-axis rotation (up to ~6 rad/s, 1.3-4.7 Hz, beyond what a low-pass of
the Vicon rotations at the aided cut-off leaves alone), integrated at 4 kHz, and a walk with
head bobbing (1.9-7.6 Hz); the gyro is the body rate plus a constant bias at 200 Hz, the
accelerometer the specific force plus a constant bias, the Vicon the pose at 50 Hz of a
helmet frame rotated and shifted from the IMU's, with white noise.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helmetposer_data import so3
from helmetposer_data.config import ConfigError, GroundTruthConfig, aiding_cycles
from helmetposer_data.groundtruth.aiding import (
    MAX_DELTA_RAD,
    aid_vicon,
    aided_rotations,
    dead_reckoning,
)
from helmetposer_data.groundtruth.interpolation import lowpass
from helmetposer_data.streams import ViconArrays

BIAS = np.array([0.012, -0.007, 0.004])  # rad/s
ACC_BIAS = np.array([0.15, -0.08, 0.2])  # m/s^2
R_HI = Rotation.from_euler("xyz", [10.0, -25.0, 70.0], degrees=True).as_matrix()
P_HI = np.array([0.05, -0.02, 0.11])  # m
GRAVITY = 9.81
CUTOFF_HZ = 8.0
#: Head bobbing of a walk [m]: (amplitude, frequency [Hz], phase) per axis.
BOB = [(0.03, 1.9, 0.0), (0.01, 3.8, 0.5), (0.004, 7.6, 1.0)]


def _position(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IMU position in the world and its second derivative: 1.2 m/s forward, bobbing."""
    p = np.stack([1.2 * t, 0.1 * np.sin(2 * np.pi * 0.2 * t), 1.7 + 0 * t], axis=1)
    a = np.stack([0 * t, -0.1 * (2 * np.pi * 0.2) ** 2 * np.sin(2 * np.pi * 0.2 * t), 0 * t], 1)
    for axis, (amp, hz, phase) in enumerate(BOB):
        w = 2 * np.pi * hz
        p[:, axis] += amp * np.sin(w * t + phase)
        a[:, axis] -= amp * w**2 * np.sin(w * t + phase)
    return p, a


def _rate(t: np.ndarray) -> np.ndarray:
    """Body rate of the truth [rad/s]: a few head-motion-like tones per axis."""
    return np.stack(
        [
            2.5 * np.sin(2 * np.pi * 1.3 * t) + 1.0 * np.sin(2 * np.pi * 4.7 * t + 0.4),
            1.8 * np.cos(2 * np.pi * 2.1 * t) + 0.8 * np.sin(2 * np.pi * 3.9 * t),
            3.0 * np.sin(2 * np.pi * 0.7 * t + 1.0) + 1.2 * np.cos(2 * np.pi * 4.3 * t),
        ],
        axis=1,
    )


def _truth(duration: float = 30.0) -> dict[str, np.ndarray]:
    fine = np.arange(0.0, duration, 1 / 4000)
    rate = _rate(fine)
    steps = Rotation.from_rotvec(0.5 * (rate[:-1] + rate[1:]) * np.diff(fine)[:, None])
    R = np.empty((fine.size, 3, 3))
    R[0] = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    for i, step in enumerate(steps.as_matrix()):
        R[i + 1] = R[i] @ step
    imu = np.arange(0, fine.size, 20)  # 200 Hz
    vicon = np.arange(10, fine.size - 10, 80)  # 50 Hz, inside the IMU span
    p_WI, a_WI = _position(fine)
    force = np.einsum("kji,kj->ki", R[imu], a_WI[imu] - np.array([0.0, 0.0, -GRAVITY]))
    R_WH = R[vicon] @ R_HI.T
    return {
        "t_imu": fine[imu],
        "gyro": rate[imu] + BIAS,
        "acc": force + ACC_BIAS,
        "t_vicon": fine[vicon],
        "R_WI": R[vicon],
        "p_WH": p_WI[vicon] - R_WH @ P_HI,
    }


def _vicon(
    truth: dict[str, np.ndarray], noise_rad: float, seed: int = 0, noise_m: float = 0.0
) -> ViconArrays:
    rng = np.random.default_rng(seed)
    R_WH = truth["R_WI"] @ R_HI.T
    noisy = R_WH @ so3.exp(rng.normal(scale=noise_rad, size=(R_WH.shape[0], 3)))
    p = truth["p_WH"] + rng.normal(scale=noise_m, size=truth["p_WH"].shape)
    return ViconArrays(truth["t_vicon"], p, so3.matrix_to_quat(noisy))


def _error_mrad(q_wxyz: np.ndarray, truth: dict[str, np.ndarray]) -> np.ndarray:
    R = so3.quat_to_matrix(q_wxyz) @ R_HI
    return 1e3 * np.linalg.norm(so3.log(np.swapaxes(truth["R_WI"], 1, 2) @ R), axis=1)


def _aided(truth: dict[str, np.ndarray], vicon: ViconArrays, ok: np.ndarray | None = None):
    n = truth["t_imu"].size
    ok = np.ones(n, bool) if ok is None else ok
    return aided_rotations(vicon, truth["t_imu"], truth["gyro"], ok, R_HI, CUTOFF_HZ, 0.1)


def test_dead_reckoning_is_the_sequential_product() -> None:
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.004, 0.006, 1000))
    gyro = rng.normal(scale=2.0, size=(1000, 3))
    bias = np.array([0.1, -0.2, 0.05])
    reference = [Rotation.identity()]
    for i in range(999):
        step = 0.5 * (gyro[i] + gyro[i + 1] - 2 * bias) * (t[i + 1] - t[i])
        reference.append(reference[-1] * Rotation.from_rotvec(step))
    expected = np.stack([r.as_matrix() for r in reference])
    got = so3.quat_to_matrix(dead_reckoning(t, gyro, bias))
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_noise_free_vicon_comes_back_unchanged_where_a_lowpass_would_distort_it() -> None:
    truth = _truth()
    vicon = _vicon(truth, 0.0)
    result = _aided(truth, vicon)
    assert result.reason == "" and result.aided[5:-5].all()
    # The aided attitude keeps the motion: what is left is the 200 Hz dead reckoning's own
    # discretisation above the cut-off (measured at most 0.024 mrad).
    aided = _error_mrad(result.vicon.q_wxyz, truth)
    assert aided.max() < 0.05
    # The same cut-off on the rotations themselves takes far more off this motion (measured
    # RMS 0.42 mrad, up to 7.4 mrad; aided: RMS 0.002 mrad).
    q = so3.continuous_sign(vicon.q_wxyz)
    _, smoothed = lowpass(vicon.t, q, CUTOFF_HZ)
    smoothed /= np.linalg.norm(smoothed, axis=1, keepdims=True)
    plain = _error_mrad(smoothed, truth)
    assert plain.max() > 3.0 and np.sqrt(np.mean(plain**2)) > 50 * np.sqrt(np.mean(aided**2))
    np.testing.assert_allclose(result.bias_gyro, BIAS, atol=2e-4)


def test_the_vicon_noise_above_the_cutoff_goes() -> None:
    truth = _truth()
    vicon = _vicon(truth, 2e-3)
    raw = _error_mrad(vicon.q_wxyz, truth)
    aided = _error_mrad(_aided(truth, vicon).vicon.q_wxyz, truth)
    inner = slice(20, -20)  # the filter's edges
    ratio = np.sqrt(np.mean(aided[inner] ** 2) / np.mean(raw[inner] ** 2))
    # White noise at 50 Hz through an 8 Hz low-pass keeps about sqrt(8 / 25) = 0.57 of it.
    assert 0.45 < ratio < 0.7, ratio


def test_an_imu_fault_restarts_the_dead_reckoning() -> None:
    truth = _truth()
    gyro = truth["gyro"].copy()
    bad = slice(3000, 3010)  # 50 ms of bad samples, 15 s in
    gyro[bad] = 7.0  # garbage: integrated, it would rotate the reckoning by 0.35 rad
    ok = np.ones(gyro.shape[0], bool)
    ok[bad] = False
    faulty = {**truth, "gyro": gyro}
    result = _aided(faulty, _vicon(truth, 0.0), ok)
    assert result.reason == "" and result.n_stretches == 2
    error = _error_mrad(result.vicon.q_wxyz, truth)
    t_bad = truth["t_imu"][bad]
    far = (truth["t_vicon"] < t_bad[0] - 0.5) | (truth["t_vicon"] > t_bad[-1] + 0.5)
    assert error[far].max() < 0.05
    acc = truth["acc"].copy()
    acc[bad] = 80.0  # and the accelerometer's: 8 g for 50 ms
    both = aid_vicon(
        _vicon(truth, 0.0), truth["t_imu"], gyro, acc, ok, R_HI, P_HI, GRAVITY,
        (CUTOFF_HZ / 2, CUTOFF_HZ), 0.1,
    )  # fmt: skip
    assert both.positions is not None and both.positions.n_stretches == 2
    position_error = _position_error_mm(both.vicon.p, truth)
    assert position_error[far & (truth["t_vicon"] > 1) & (truth["t_vicon"] < 29)].max() < 0.1


def test_frames_that_disagree_leave_the_rotations_unaided() -> None:
    truth = _truth()
    vicon = _vicon(truth, 0.0)
    wrong = Rotation.from_euler("x", 90, degrees=True).as_matrix() @ R_HI
    n = truth["t_imu"].size
    result = aided_rotations(
        vicon, truth["t_imu"], truth["gyro"], np.ones(n, bool), wrong, CUTOFF_HZ, 0.1
    )
    assert result.max_delta_rad > MAX_DELTA_RAD
    assert "frames, clocks or the IMU" in result.reason
    assert not result.aided.any()
    np.testing.assert_array_equal(result.vicon.q_wxyz, vicon.q_wxyz)
    assert result.summary()["applied"] is False


def _aided_positions(truth: dict[str, np.ndarray], vicon: ViconArrays):
    n = truth["t_imu"].size
    return aid_vicon(
        vicon, truth["t_imu"], truth["gyro"], truth["acc"], np.ones(n, bool), R_HI, P_HI,
        GRAVITY, (CUTOFF_HZ / 2, CUTOFF_HZ), 0.1,
    )  # fmt: skip


def _position_error_mm(p: np.ndarray, truth: dict[str, np.ndarray]) -> np.ndarray:
    return 1e3 * np.linalg.norm(p - truth["p_WH"], axis=1)


def test_noise_free_positions_come_back_unchanged_where_a_lowpass_would_distort_them() -> None:
    truth = _truth()
    vicon = _vicon(truth, 0.0)
    result = _aided_positions(truth, vicon)
    assert result.positions_aided and result.rotations_aided
    inner = slice(20, -20)
    error = _position_error_mm(result.vicon.p, truth)[inner]
    # The accelerometer bias, the lever arm and the frames are taken care of: what is left
    # is the 200 Hz integration above the 4 Hz cut-off, the midpoint pre-integration's own
    # rule (0.5 % of the 7.6 Hz bobbing's 4 mm: measured at most 0.044 mm).
    assert error.max() < 0.1
    _, plain = lowpass(vicon.t, vicon.p, CUTOFF_HZ / 2)
    # The same cut-off on the positions takes the bobbing's 7.6 Hz (measured 2.9 mm at most).
    assert _position_error_mm(plain, truth)[inner].max() > 2.0


def test_the_position_noise_above_the_cutoff_goes() -> None:
    truth = _truth()
    vicon = _vicon(truth, 1e-3, noise_m=5e-4)
    raw = _position_error_mm(vicon.p, truth)[20:-20]
    aided = _position_error_mm(_aided_positions(truth, vicon).vicon.p, truth)[20:-20]
    ratio = np.sqrt(np.mean(aided**2) / np.mean(raw**2))
    # White noise at 50 Hz through a 4 Hz low-pass keeps about sqrt(4 / 25) = 0.4 of it.
    assert 0.3 < ratio < 0.5, ratio


def test_positions_without_rotations_and_none_at_all() -> None:
    truth = _truth()
    vicon = _vicon(truth, 0.0)
    n = truth["t_imu"].size
    args = (truth["t_imu"], truth["gyro"], truth["acc"], np.ones(n, bool), R_HI, P_HI, GRAVITY)
    only = aid_vicon(vicon, *args, (CUTOFF_HZ / 2, None), 0.1)
    assert only.rotations is None and only.positions_aided
    np.testing.assert_array_equal(only.vicon.q_wxyz, vicon.q_wxyz)
    assert _position_error_mm(only.vicon.p, truth)[20:-20].max() < 0.1
    off = aid_vicon(vicon, *args, (None, None), 0.1)
    assert off.vicon is vicon and off.summary()["positions"] == {"applied": False, "reason": "off"}


@pytest.mark.parametrize("value", [0.0, -1.0, "auto", True, (1.0,), (2.0, "x")])
def test_vicon_aiding_setting_is_checked(value: object) -> None:
    with pytest.raises(ConfigError, match="vicon_aiding"):
        GroundTruthConfig(vicon_aiding=value)  # type: ignore[arg-type]


def test_vicon_aiding_values() -> None:
    assert aiding_cycles(2.0) == (2.0, 2.0)
    assert aiding_cycles((3, None)) == (3.0, None)
    assert aiding_cycles(None) == (None, None)
    assert GroundTruthConfig().fingerprint() != GroundTruthConfig(vicon_aiding=None).fingerprint()


def test_vicon_aiding_survives_a_settings_file() -> None:
    import json

    config = GroundTruthConfig(vicon_aiding=(2.0, None))
    back = GroundTruthConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert back == config and back.fingerprint() == config.fingerprint()
    assert aiding_cycles(back.vicon_aiding) == (2.0, None)


def test_the_prepare_summary_says_what_was_aided_and_why_not() -> None:
    from helmetposer_data.cache import ImuSummary
    from helmetposer_data.prepare.summary import _aiding

    summary = ImuSummary(1, 0, 0.0, 0.0, 0.0, 1.0, None, None)
    assert _aiding(summary) == ""  # a file from before pipeline version 5
    truth = _truth()
    n = truth["t_imu"].size
    wrong = Rotation.from_euler("x", 90, degrees=True).as_matrix() @ R_HI
    aided = aid_vicon(
        _vicon(truth, 0.0), truth["t_imu"], truth["gyro"], truth["acc"], np.ones(n, bool),
        wrong, P_HI, GRAVITY, (4.0, CUTOFF_HZ), 0.1,
    )  # fmt: skip
    text = _aiding(replace(summary, vicon_aiding=aided.summary()))
    # The positions would turn the accelerometer by those rotations: not aided either.
    assert text.startswith("Vicon aided: positions NOT aided (the rotations were not aided: ")
    assert "rotations NOT aided (" in text and "frames, clocks or the IMU disagree" in text
    np.testing.assert_array_equal(aided.vicon.p, truth["p_WH"])  # the Vicon's, untouched
