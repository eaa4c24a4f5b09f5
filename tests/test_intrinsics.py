"""Device intrinsics estimation (groundtruth.intrinsics) on constructed data with known truth.

The motion is an analytic head motion (yaw/pitch/roll sums of sinusoids, a walking loop with
gait sway and bob); the truth the estimator sees is what the pipeline sees: 50 Hz Vicon poses
with millimetre / 0.1 deg noise, smoothed and differentiated by ``interpolate_vicon``.
Measurements carry a known M = I + E (scale +-0.5 %, cross-axis 1-2 %), a slowly varying
bias (turn-on + warm-up + random walk) and ICM-40609-level white noise.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from helmetposer_data import so3
from helmetposer_data.config import INTRINSICS_SMOOTHING_HZ
from helmetposer_data.groundtruth import intrinsics as intr
from helmetposer_data.groundtruth.interpolation import interpolate_vicon
from tests.support.helmet_truth import coverage_counts, twin_intrinsics

GRAVITY = 9.81
RATE_HZ = 200.0
GYRO_NOISE = 0.004  # rad/s per sample at 200 Hz (ICM-40609 level)
ACC_NOISE = 0.02  # m/s^2 per sample
GYRO_TARGET = 1e-3  # issue 10: gyro intrinsics within 0.1 % per excited element
ACC_TARGET = 3e-3  # accel within 0.3 % where excited

E_GYRO = np.array([[0.004, 0.012, -0.015], [0.018, -0.005, 0.010], [-0.011, 0.014, 0.003]])
E_ACC = np.array([[-0.003, 0.015, 0.012], [-0.010, 0.005, -0.018], [0.013, 0.011, -0.004]])


def _sinusoids(t: np.ndarray, terms: list[tuple[float, float, float]]) -> tuple[np.ndarray, ...]:
    """Value, first and second derivative of sum(a sin(2 pi f t + p))."""
    v, d, dd = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for a, f, p in terms:
        w = 2.0 * math.pi * f
        v += a * np.sin(w * t + p)
        d += a * w * np.cos(w * t + p)
        dd -= a * w * w * np.sin(w * t + p)
    return v, d, dd


def _pose(t: np.ndarray, upright: bool, phase: float) -> tuple[np.ndarray, ...]:
    """Orientation R_WI, body rate, position and world acceleration of the analytic motion."""
    yaw, dyaw, _ = _sinusoids(t, [(0.8, 0.05, phase), (0.5, 0.23, 1.0), (0.15, 0.9, 2.0)])
    yaw, dyaw = yaw + 0.3 * t, dyaw + 0.3
    zero = np.zeros_like(t)
    pitch, dpitch, _ = (
        (zero, zero, zero)
        if upright
        else _sinusoids(t, [(0.2, 0.17, 0.5 + phase), (0.1, 0.61, 1.5), (0.03, 1.9, 0.1)])
    )
    roll, droll, _ = (
        (zero, zero, zero)
        if upright
        else _sinusoids(t, [(0.15, 0.13, 2.5), (0.08, 0.47, 0.2 + phase), (0.04, 0.95, 1.1)])
    )
    R = so3.euler_zyx_to_matrix(yaw, pitch, roll)
    omega = np.stack(
        [
            droll - dyaw * np.sin(pitch),
            dpitch * np.cos(roll) + dyaw * np.cos(pitch) * np.sin(roll),
            -dpitch * np.sin(roll) + dyaw * np.cos(pitch) * np.cos(roll),
        ],
        axis=1,
    )
    w0 = 0.3
    sx, _, sxdd = _sinusoids(t, [(0.03, 0.95, 0.4), (0.02, 1.9, 1.3)])
    sy, _, sydd = _sinusoids(t, [(0.02, 0.95, 2.0), (0.01, 2.85, 0.7)])
    bz, _, bzdd = (zero, zero, zero) if upright else _sinusoids(t, [(0.02, 1.9, 0.0)])
    p = np.stack([2.0 * np.cos(w0 * t) + sx, 3.0 * np.sin(w0 * t) + sy, 1.7 + bz], axis=1)
    a = np.stack(
        [-2.0 * w0**2 * np.cos(w0 * t) + sxdd, -3.0 * w0**2 * np.sin(w0 * t) + sydd, bzdd], axis=1
    )
    return R, omega, p, a


@dataclass(frozen=True)
class Recording:
    t: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    omega_true: np.ndarray
    f_true: np.ndarray
    omega_vicon: np.ndarray
    f_vicon: np.ndarray


def _glitches(tv: np.ndarray, p: np.ndarray, q: np.ndarray, rng: np.random.Generator) -> None:
    """Marker jumps (10 mm for 0.3 s) and orientation glitches (4 deg for 0.2 s), in place."""
    for start in rng.uniform(10.0, tv[-1] - 10.0, size=6):
        inside = (tv >= start) & (tv < start + 0.3)
        p[inside] += np.array([0.010, -0.006, 0.004])
    for start in rng.uniform(10.0, tv[-1] - 10.0, size=4):
        inside = (tv >= start) & (tv < start + 0.2)
        q[inside] = so3.quat_multiply(q[inside], so3.rotvec_to_quat(np.radians([4.0, -2.0, 1.0])))


@functools.cache
def recording(
    seed: int = 0, duration_s: float = 300.0, upright: bool = False, glitches: bool = False
) -> Recording:
    """One recording: measurements with E_GYRO/E_ACC, bias, noise; exact and Vicon truth."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.5, duration_s - 0.5, 1.0 / RATE_HZ)
    R, omega, _, a = _pose(t, upright, phase=0.7 * seed)
    g_W = np.array([0.0, 0.0, -GRAVITY])
    f = np.einsum("nji,nj->ni", R, a - g_W)
    walk = np.cumsum(rng.normal(size=(2, t.size, 3)), axis=1) * math.sqrt(1.0 / RATE_HZ)
    warm = (1.0 - np.exp(-t / 100.0))[:, None]
    b_g = rng.uniform(-0.02, 0.02, 3) + 2e-3 * warm + 1e-4 * walk[0]
    b_a = rng.uniform(-0.3, 0.3, 3) + 0.05 * warm + 2e-3 * walk[1]
    gyro = omega @ (np.eye(3) + E_GYRO).T + b_g + GYRO_NOISE * rng.normal(size=(*t.shape, 3))
    acc = f @ (np.eye(3) + E_ACC).T + b_a + ACC_NOISE * rng.normal(size=(*t.shape, 3))

    tv = np.arange(0.0, duration_s, 0.02)
    Rv, _, pv, _ = _pose(tv, upright, phase=0.7 * seed)
    pv = pv + 0.5e-3 * rng.normal(size=pv.shape)
    rot_noise = rng.normal(size=pv.shape) * math.radians(0.1) / math.sqrt(3.0)
    qv = so3.quat_multiply(so3.matrix_to_quat(Rv), so3.rotvec_to_quat(rot_noise))
    if glitches:
        _glitches(tv, pv, qv, rng)
    vicon = SimpleNamespace(t=tv, p=pv, q_wxyz=qv, valid=np.ones(tv.size, bool))
    # the pipeline fits the intrinsics against its own fixed low-pass (_stages)
    track = interpolate_vicon(vicon, t, smoothing=INTRINSICS_SMOOTHING_HZ)
    omega_v, f_v = intr.truth_from_track(track, GRAVITY)
    return Recording(t, gyro, acc, omega, f, omega_v, f_v)


def _window_mean(x: np.ndarray, window: np.ndarray) -> np.ndarray:
    count = np.bincount(window)
    return np.stack([np.bincount(window, x[:, j]) / count for j in range(3)], 1)[window]


def _errors(est: intr.IntrinsicsEstimate, E_true: np.ndarray) -> np.ndarray:
    return np.where(est.excited, np.abs(est.E - E_true), 0.0)


# -- accuracy ------------------------------------------------------------------------------


def test_recovers_gyro_intrinsics_within_issue_target_from_vicon_truth() -> None:
    rec = recording()
    est = intr.estimate_intrinsics(rec.t, rec.gyro, rec.omega_vicon, sensor="gyro", label="A/gyro")
    assert est.excited.all()
    assert _errors(est, E_GYRO).max() < GYRO_TARGET
    z = (est.E - E_GYRO) / est.standard_error
    assert np.abs(z).max() < 4.0  # the standard errors are honest
    assert (est.standard_error < 1e-3).all()
    assert (est.residual_rms < est.residual_rms_uncorrected).all()


def test_recovers_accel_intrinsics_within_issue_target_from_vicon_truth() -> None:
    rec = recording()
    est = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel")
    assert est.excited.all()
    assert _errors(est, E_ACC).max() < ACC_TARGET
    assert _errors(est, E_ACC).max() < 1e-3  # well inside the target on this motion
    z = (est.E - E_ACC) / est.standard_error
    assert np.abs(z).max() < 4.0


def test_exact_truth_gives_noise_limited_estimate() -> None:
    rec = recording()
    for sensor, meas, truth, E in (
        ("gyro", rec.gyro, rec.omega_true, E_GYRO),
        ("accel", rec.acc, rec.f_true, E_ACC),
    ):
        est = intr.estimate_intrinsics(rec.t, meas, truth, sensor=sensor)  # type: ignore[arg-type]
        assert est.excited.all()
        assert _errors(est, E).max() < 3e-4


def test_textbook_regression_on_raw_rates_misses_the_targets() -> None:
    """Why filter, integrate and regress truth on measurement: the textbook form is biased.

    Regressing ``meas - truth`` on the raw Vicon-derived truth per 0.5 s window attenuates E
    by the truth's noise (errors-in-variables), by several times the targets.
    """
    rec = recording()
    for meas, truth, E, target in (
        (rec.acc, rec.f_vicon, E_ACC, ACC_TARGET),
        (rec.gyro, rec.omega_vicon, E_GYRO, GYRO_TARGET),
    ):
        window = intr.segment_index(rec.t, 0.5)
        X, Y = (
            truth - _window_mean(truth, window),
            meas - truth - _window_mean(meas - truth, window),
        )
        E_textbook = np.linalg.lstsq(X, Y, rcond=None)[0].T  # = the dense solve with bias columns
        assert np.abs(np.diag(E_textbook - E)).max() > 3 * target
        assert (np.diag(E_textbook - E) < 0).all()  # attenuated
        sensor: intr.Sensor = "accel" if E is E_ACC else "gyro"
        est = intr.estimate_intrinsics(rec.t, meas, truth, sensor=sensor)
        assert _errors(est, E).max() < target


# -- observability -------------------------------------------------------------------------


def test_upright_head_holds_unexcited_elements() -> None:
    rec = recording(seed=3, upright=True)
    acc = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel")
    # Gravity only on z: the z column (scale and the x/y sensitivity to z) is confounded
    # with the bias and held; the horizontal motion excites the x and y columns.
    assert not acc.excited[:, 2].any()
    assert (acc.E[:, 2] == 0).all() and np.isinf(acc.standard_error[:, 2]).all()
    assert acc.excited[:, :2].all()
    assert _errors(acc, E_ACC).max() < ACC_TARGET
    gyro = intr.estimate_intrinsics(rec.t, rec.gyro, rec.omega_vicon, sensor="gyro")
    # Yaw only: only the z column of the gyroscope is excited.
    assert gyro.excited[:, 2].all() and not gyro.excited[:, :2].any()
    assert (gyro.E[:, :2] == 0).all()
    assert _errors(gyro, E_GYRO).max() < GYRO_TARGET


def test_upright_head_with_exact_truth_still_holds_the_z_column() -> None:
    """With a noise-free truth the z column has no variation at all: caught, not fitted."""
    rec = recording(seed=3, upright=True)
    acc = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_true, sensor="accel")
    assert not acc.excited[:, 2].any()
    assert acc.excited[:, :2].all()


def test_too_little_motion_raises_naming_the_recording() -> None:
    t = np.arange(0.0, 60.0, 1.0 / RATE_HZ)
    still = np.zeros((t.size, 3))
    meas = still + 0.01 + GYRO_NOISE * np.random.default_rng(0).normal(size=still.shape)
    with pytest.raises(intr.IntrinsicsError, match=r"B_r/livox.*too little motion"):
        intr.estimate_intrinsics(t, meas, still, sensor="gyro", label="B_r/livox")


# -- robustness ----------------------------------------------------------------------------


def test_robust_loss_rejects_gross_outlier_samples() -> None:
    """50 corrupted truth samples (0.08 %) break plain least squares, not the robust losses."""
    rec = recording()
    rng = np.random.default_rng(5)
    gyro_truth, acc_truth = rec.omega_vicon.copy(), rec.f_vicon.copy()
    for start in rng.integers(1000, rec.t.size - 1000, 5):
        gyro_truth[start : start + 10] += 1.0 * rng.normal(size=3)  # rad/s
        acc_truth[start : start + 10] += 10.0 * rng.normal(size=3)  # m/s^2
    plain = intr.estimate_intrinsics(rec.t, rec.gyro, gyro_truth, sensor="gyro", loss="none")
    assert _errors(plain, E_GYRO).max() > GYRO_TARGET
    for loss in ("tukey", "huber"):
        gyro = intr.estimate_intrinsics(rec.t, rec.gyro, gyro_truth, sensor="gyro", loss=loss)
        acc = intr.estimate_intrinsics(rec.t, rec.acc, acc_truth, sensor="accel", loss=loss)
        assert gyro.excited.all() and acc.excited.all()
        assert _errors(gyro, E_GYRO).max() < GYRO_TARGET
        assert _errors(acc, E_ACC).max() < ACC_TARGET
        assert gyro.n_outliers >= 50 and acc.n_outliers >= 50  # the burst, smeared by the low-pass


def test_robust_loss_handles_vicon_jumps_and_glitches() -> None:
    rec = recording(seed=1, glitches=True)
    robust = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel")
    plain = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel", loss="none")
    assert robust.n_outliers > 0 and plain.n_outliers == 0
    assert _errors(robust, E_ACC).max() < ACC_TARGET
    assert _errors(robust, E_ACC).max() < _errors(plain, E_ACC).max()
    gyro = intr.estimate_intrinsics(rec.t, rec.gyro, rec.omega_vicon, sensor="gyro")
    assert _errors(gyro, E_GYRO).max() < GYRO_TARGET


def test_gaps_and_excluded_samples_are_handled() -> None:
    rec = recording()
    truth = rec.omega_vicon.copy()
    truth[(rec.t > 50.0) & (rec.t < 51.3)] = np.nan  # a Vicon gap
    valid = ~((rec.t > 120.0) & (rec.t < 125.0))  # screened out
    window_index = intr.segment_index(rec.t, 1.5)
    window_index[(rec.t > 200.0) & (rec.t < 201.0)] = -1
    est = intr.estimate_intrinsics(rec.t, rec.gyro, truth, window_index, sensor="gyro", valid=valid)
    system = intr.build_system(rec.t, rec.gyro, truth, window_index, valid=valid)
    used = system.segment_of_sample >= 0
    assert not used[np.isnan(truth).any(1)].any() and not used[~valid].any()
    assert est.n_samples == int(used.sum()) < rec.t.size
    assert _errors(est, E_GYRO).max() < GYRO_TARGET


# -- the solver against a plain least-squares solve -----------------------------------------


def test_plain_fit_equals_dense_least_squares_of_the_same_system() -> None:
    rec = recording(duration_s=40.0)
    system = intr.build_system(rec.t, rec.acc, rec.f_vicon)
    coef = np.linalg.lstsq(system.dense_design(), system.response, rcond=None)[0]
    D = coef[:3].T
    est = intr.estimate_intrinsics(
        rec.t, rec.acc, rec.f_vicon, sensor="accel", loss="none", hold_standard_error=1.0
    )
    assert est.excited.all()
    np.testing.assert_allclose(est.E, np.linalg.inv(np.eye(3) + D) - np.eye(3), atol=1e-10)


# -- device combination ---------------------------------------------------------------------


def test_combine_device_pools_information_and_fills_unexcited_columns() -> None:
    fits = []
    for seed, upright in ((0, False), (2, False), (3, True)):
        rec = recording(seed=seed, upright=upright)
        fits.append(intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel"))
    device = intr.combine_device(fits, label="livox")
    assert device.n_recordings == 3 and device.excited.all()
    # inverse variance pools information; random effects (the default) adds the recordings'
    # excess scatter and the Student-t factor of 2 dof, never below it
    fixed = intr.combine_device(fits, label="livox", method="none")
    assert (fixed.standard_error < np.min([f.standard_error for f in fits], axis=0)).all()
    assert (device.standard_error >= fixed.standard_error).all()
    assert _errors(device, E_ACC).max() < ACC_TARGET
    assert device.spread is not None and np.isfinite(device.spread).all()
    # The upright recording alone holds the z column; the device estimate corrects it too.
    assert not fits[2].excited[:, 2].any()
    assert np.abs(device.E[:, 2] - E_ACC[:, 2]).max() < ACC_TARGET
    json.dumps(device.to_dict())


def test_combine_device_rejects_mixed_sensors_and_empty_input() -> None:
    rec = recording(duration_s=40.0)
    g = intr.estimate_intrinsics(rec.t, rec.gyro, rec.omega_vicon, sensor="gyro")
    a = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel")
    with pytest.raises(intr.IntrinsicsError, match="one sensor"):
        intr.combine_device([g, a])
    with pytest.raises(intr.IntrinsicsError, match="at least one"):
        intr.combine_device([])


# -- correction, rotation split, helpers ----------------------------------------------------


def test_correct_inverts_the_intrinsics() -> None:
    x = np.random.default_rng(0).normal(size=(100, 3))
    meas = x @ (np.eye(3) + E_ACC).T
    np.testing.assert_allclose(intr.correct(meas, E_ACC), x, atol=1e-12)
    with pytest.raises(intr.IntrinsicsError, match="singular"):
        intr.correct(meas, -np.eye(3))


def test_symmetric_part_and_absorbed_rotation() -> None:
    rec = recording(duration_s=40.0)
    est = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel")
    np.testing.assert_allclose(est.symmetric + so3.skew(est.absorbed_rotation_rad), est.E)
    np.testing.assert_allclose(est.symmetric, est.symmetric.T)
    # The antisymmetric part of E acts as a small rotation of the truth frame (R_HI error):
    theta = np.array([0.004, -0.002, 0.003])
    rotated = rec.f_vicon @ so3.exp(theta)  # truth in a frame rotated by -theta
    turned = intr.estimate_intrinsics(rec.t, rec.acc, rotated, sensor="accel")
    np.testing.assert_allclose(turned.symmetric, est.symmetric, atol=5e-4)
    np.testing.assert_allclose(
        turned.absorbed_rotation_rad - est.absorbed_rotation_rad, theta, atol=5e-4
    )
    # The device's E (in the gyro frame) turned into a recording's frame by its gyro rotation:
    gyro = replace(est, sensor="gyro", E=so3.skew(theta), label="gyro")
    combined = intr.device_correction(est, gyro)
    np.testing.assert_allclose(combined, (np.eye(3) + est.E) @ so3.exp(theta) - np.eye(3))
    np.testing.assert_allclose(intr.device_correction(est, None), est.E)
    with pytest.raises(intr.IntrinsicsError, match="gyro estimate"):
        intr.device_correction(est, turned)


def test_device_is_pooled_in_the_gyro_frame_with_the_accel_misalignment() -> None:
    """Recordings whose calibrations differ by a rotation: one device E in the gyro frame.

    Each recording's estimates are the device's (gyro symmetric, accel with a misalignment
    to the gyro, i.e. an antisymmetric part) seen in its calibration's frame, turned by its
    own ``theta`` (what the gyro's absorbed rotation measures). The pooled device is in the
    gyro frame, so it recovers the accel's whole E, its antisymmetric part included, and
    each recording is corrected with it turned back (issue 14 item 3: the antisymmetric part
    of the accelerometer is no longer each recording's own estimate).
    """
    rec = recording(duration_s=40.0)
    accel = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel")
    gyro_device = replace(accel, sensor="gyro", E=accel.symmetric, label="gyro")
    recordings = []
    for k, theta in enumerate(
        np.array([[0.006, -0.004, 0.002], [-0.003, 0.008, 0.0], [0, 0, 0.005]])
    ):
        recordings.append(
            intr.RecordingIntrinsics(
                gyro_device.rotated(theta), accel.rotated(theta), label=f"R{k}/livox"
            )
        )
    device = intr.combine_recordings(recordings, label="livox")
    assert device.accel is not None and device.gyro is not None
    # first order: the gyro's absorbed rotation is theta up to |S| |theta| (1.6e-4 rad here),
    # in and out of the gyro frame; the rotations themselves are 5e-3-1e-2
    second_order = 1e-4
    np.testing.assert_allclose(device.accel.E, accel.E, atol=second_order)  # antisymmetric too
    np.testing.assert_allclose(device.gyro.E, gyro_device.E, atol=second_order)
    for own in recordings:
        matrices, sources = own.correction(device)
        assert own.accel is not None and own.gyro is not None
        np.testing.assert_allclose(matrices["accel"], own.accel.E, atol=second_order)
        np.testing.assert_allclose(matrices["gyro"], own.gyro.E, atol=second_order)
        assert sources["accel"] == "device (3 recordings) in the recording's gyro frame"


def test_truth_from_track() -> None:
    q = so3.rotvec_to_quat(np.array([[0.0, 0.0, 0.0], [math.pi / 2, 0.0, 0.0]]))
    track = SimpleNamespace(
        q_wxyz=q, a=np.array([[1.0, 0, 0], [0, 0, 0]]), omega_body=np.ones((2, 3))
    )
    omega, f = intr.truth_from_track(track, GRAVITY)
    np.testing.assert_allclose(f[0], [1.0, 0.0, GRAVITY])
    np.testing.assert_allclose(f[1], [0.0, GRAVITY, 0.0], atol=1e-12)  # x-axis rolled 90 deg
    assert omega.shape == (2, 3)
    with pytest.raises(intr.IntrinsicsError, match="acceleration"):
        intr.truth_from_track(SimpleNamespace(q_wxyz=q, a=None, omega_body=q[:, 1:]), GRAVITY)


def test_bad_inputs_raise_with_the_fix() -> None:
    rec = recording(duration_s=40.0)
    t, gyro, truth = rec.t, rec.gyro, rec.omega_vicon
    with pytest.raises(intr.IntrinsicsError, match=r"A_w.*\(\d+, 3\)"):
        intr.estimate_intrinsics(t, gyro[:-1], truth, sensor="gyro", label="A_w")
    with pytest.raises(intr.IntrinsicsError, match="strictly increasing"):
        intr.estimate_intrinsics(t[::-1], gyro, truth, sensor="gyro")
    with pytest.raises(intr.IntrinsicsError, match="sensor must be"):
        intr.estimate_intrinsics(t, gyro, truth, sensor="magnetometer")  # type: ignore[arg-type]
    with pytest.raises(intr.IntrinsicsError, match="usable bias segments"):
        intr.estimate_intrinsics(t, gyro, np.full_like(truth, np.nan), sensor="gyro")
    with pytest.raises(intr.IntrinsicsError, match="integration_order"):
        intr.build_system(t, gyro, truth, integration_order=3)
    with pytest.raises(intr.IntrinsicsError, match="lowpass_hz"):
        intr.build_system(t, gyro, truth, lowpass_hz=-1.0)


def test_to_dict_is_json_and_marks_held_elements() -> None:
    rec = recording(seed=3, upright=True)
    report = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel").to_dict()
    text = json.dumps(report)
    assert report["standard_error"][0][2] is None and report["excited"][0][2] is False
    assert report["spread"] is None and "absorbed_rotation_deg" in text


# -- honest standard errors on the realistic twin --------------------------------------------


def test_standard_errors_cover_the_twin_truth(tmp_path: Path) -> None:
    """Excited elements lie within 2 SE of the twin's true E in >= 80 % of 8 recordings.

    8 realistic-twin recordings of 60 s (new devices and mounting each), the Livox, through
    the pipeline's calibration and intrinsics stage; truth in the calibration's frame
    (``framed_intrinsics``). The issue's target is 90 % (``bench_intrinsics.py --coverage
    20``: see docs/GROUNDTRUTH.md). Bound: with a true per-element coverage of 0.90 the share
    of n = 144 elements (8 x 2 sensors x 9) below 0.80 has probability 1e-4 for independent
    elements, about 2 % for an effective n of 40 (elements of one recording are
    correlated); the plain sandwich before issue 14 gave RMS z 1.3-1.5 (coverage 0.82-0.88
    for the Livox gyro).
    """
    inside = total = 0
    sequences = ("A_w", "A_r", "A_c", "B_w")
    for k in range(8):
        own, framed = twin_intrinsics(tmp_path, sequences[k % 4], 7 + 31 * k, 60.0, "livox")
        for sensor in ("gyro", "accel"):
            est = own.estimate(sensor)  # type: ignore[arg-type]
            assert est is not None
            for a, n in coverage_counts(est, framed[sensor]).values():  # type: ignore[index]
                inside, total = inside + a, total + n
    assert total >= 100  # most elements excited in 60 s of head motion
    assert inside / total >= 0.80, (inside, total)


def test_unexcited_sensor_is_all_held_and_corrects_with_zero() -> None:
    """Usable data without motion for any element: all held (E = 0), not missing (EuRoC)."""
    t = np.arange(0.0, 60.0, 1.0 / RATE_HZ)
    still = np.zeros((t.size, 3))
    meas = still + 0.01 + GYRO_NOISE * np.random.default_rng(0).normal(size=still.shape)
    with pytest.raises(intr.NotExcitedError) as caught:
        intr.estimate_intrinsics(t, meas, still, sensor="gyro", label="still")
    assert caught.value.n_segments > 0
    held = intr.IntrinsicsEstimate.all_held("accel", label="still/accel")
    assert len(held.held) == 9 and (held.E == 0).all()
    gyro = intr.estimate_intrinsics(*_gyro_inputs(), sensor="gyro")
    own = intr.RecordingIntrinsics(gyro=gyro, accel=held, label="still")
    matrices, sources = own.correction()
    assert (matrices["accel"] == 0).all() and sources["accel"] == "recording; held at 0: all"
    assert sources["gyro"] == "recording"
    json.dumps(own.to_dict())


def _gyro_inputs() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rec = recording(duration_s=40.0)
    return rec.t, rec.gyro, rec.omega_vicon


def test_intrinsics_track_is_the_fixed_fit_of_the_confirmed_vicon(tmp_path) -> None:
    """The intrinsics track is the ``INTRINSICS_SMOOTHING_HZ`` fit of the confirmed Vicon."""
    import dataclasses

    from helmetposer_data import synthetic
    from helmetposer_data.bag import read_sequence
    from helmetposer_data.config import GroundTruthConfig
    from helmetposer_data.groundtruth import _stages as stages
    from helmetposer_data.groundtruth.interpolation import fit_vicon

    synthetic.generate_sequence(tmp_path, "A_w", duration_s=40.0)
    rec = read_sequence(tmp_path / "A_w.bag", {"livox": "/livox/imu"}, "/vicon/helmet")
    config = GroundTruthConfig(intrinsics="estimate")
    front = stages.front_of(rec.imus["livox"], rec.vicon, config)
    calibration = stages.estimated_calibration(front, config)
    front = stages.confirmed(front, calibration, config)
    samples = stages.intrinsics_samples(front, calibration, config)
    refit = fit_vicon(front.vicon_rt, max_gap_s=config.max_gap_s, smoothing=INTRINSICS_SMOOTHING_HZ)
    fresh = stages.samples_of(dataclasses.replace(front, spline=refit), calibration, config)
    for name in ("p", "q_wxyz", "v", "omega_body", "a"):
        np.testing.assert_array_equal(getattr(samples.track, name), getattr(fresh.track, name))
