"""Vicon interpolation against independent truth: analytic trajectories and the synthetic twin.

The analytic head (:class:`AnalyticHead`) is a sum of sinusoids in position and Euler angles
whose derivatives are written out by hand here, independent of the package. The synthetic twin
(``synthetic.generate_sequence``) is checked against its own closed-form trajectory.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from helmetposer_data.config import CALIBRATION_SMOOTHING_HZ
from helmetposer_data.groundtruth.interpolation import (
    FILTER_ORDER,
    InterpolationError,
    PoseTrack,
    cubic_spline,
    fit_vicon,
    interpolate_vicon,
    is_even,
    lowpass,
    smoothing_cutoffs,
    transform_track,
)

VICON_RATE = 50.0
POS_NOISE_M = 0.5e-3
ROT_NOISE_RAD = np.deg2rad(0.1) / np.sqrt(3)  # per axis: 0.1 deg RMS angle, like the twin


class Sines:
    """``offset + slope t + sum A sin(2 pi f t + phase)`` and its exact derivatives."""

    def __init__(self, offset: float = 0.0, slope: float = 0.0, terms=()) -> None:
        self.offset, self.slope, self.terms = offset, slope, list(terms)

    def __call__(self, t: np.ndarray, n: int = 0) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        if n == 0:
            out += self.offset + self.slope * t
        elif n == 1:
            out += self.slope
        for amp, freq, phase in self.terms:
            w = 2 * np.pi * freq
            out += amp * w**n * np.sin(w * t + phase + n * np.pi / 2)
        return out


class AnalyticHead:
    """A walking / running head on a 2 m circle, yaw following the path plus look-around.

    Rotation content stays below about 3 Hz and translation below about 6 Hz (the band the
    default smoothing is meant for: docs/CALIBRATION.md).
    """

    def __init__(self, motion: str = "walk") -> None:
        k = {"walk": 1.0, "run": 1.5}[motion]
        step = 1.8 * k
        turn = 0.5 * k  # rad/s around the circle
        f_turn = turn / (2 * np.pi)
        self.pos = [
            Sines(0, 0, [(2.0, f_turn, np.pi / 2), (0.02 * k, step / 2, 0.2)]),
            Sines(0, 0, [(2.0, f_turn, 0.0), (0.03 * k, step / 2, 1.3)]),
            Sines(1.6, 0, [(0.025 * k, step, 0.0), (0.004 * k, 2 * step, 1.0)]),
        ]
        self.yaw = Sines(
            np.pi / 2, turn, [(0.45, 0.23, 0.0), (0.05, step / 2, 0.7), (0.1, 0.61, 2)]
        )
        self.pitch = Sines(0.05, 0, [(0.18, 0.37, 0.4), (0.03 * k, step, 0.0), (0.04, 0.9, 0.3)])
        self.roll = Sines(0.0, 0, [(0.12, 0.17, 1.0), (0.04 * k, step / 2, 0.5), (0.06, 0.83, 0)])

    def position(self, t):
        return np.stack([c(t) for c in self.pos], -1)

    def velocity(self, t):
        return np.stack([c(t, 1) for c in self.pos], -1)

    def acceleration(self, t):
        return np.stack([c(t, 2) for c in self.pos], -1)

    def rotation(self, t) -> Rotation:
        # intrinsic ZYX: R = Rz(yaw) Ry(pitch) Rx(roll)
        return Rotation.from_euler("ZYX", np.stack([self.yaw(t), self.pitch(t), self.roll(t)], -1))

    def q_wxyz(self, t):
        q = self.rotation(t).as_quat()
        return np.concatenate([q[:, 3:], q[:, :3]], 1)

    def omega_body(self, t):
        th, ph = self.pitch(t), self.roll(t)
        dps, dth, dph = self.yaw(t, 1), self.pitch(t, 1), self.roll(t, 1)
        return np.stack(
            [
                dph - dps * np.sin(th),
                dth * np.cos(ph) + dps * np.sin(ph) * np.cos(th),
                -dth * np.sin(ph) + dps * np.cos(ph) * np.cos(th),
            ],
            -1,
        )

    def alpha_body(self, t):
        th, ph = self.pitch(t), self.roll(t)
        dps, dth, dph = self.yaw(t, 1), self.pitch(t, 1), self.roll(t, 1)
        ddps, ddth, ddph = self.yaw(t, 2), self.pitch(t, 2), self.roll(t, 2)
        sf, cf, st, ct = np.sin(ph), np.cos(ph), np.sin(th), np.cos(th)
        return np.stack(
            [
                ddph - ddps * st - dps * dth * ct,
                ddth * cf
                - dth * dph * sf
                + ddps * sf * ct
                + dps * dph * cf * ct
                - dps * dth * sf * st,
                -ddth * sf
                - dth * dph * cf
                + ddps * cf * ct
                - dps * dph * sf * ct
                - dps * dth * cf * st,
            ],
            -1,
        )


def make_vicon(
    head: AnalyticHead,
    duration: float = 40.0,
    *,
    noise: bool = True,
    seed: int = 0,
    drop: tuple[float, float] | None = None,
) -> SimpleNamespace:
    """ViconPoses-like samples of the analytic head at 50 Hz (optionally noisy, with a hole)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / VICON_RATE)
    if drop is not None:
        t = t[(t < drop[0]) | (t > drop[1])]
    p = head.position(t)
    rot = head.rotation(t)
    if noise:
        p = p + rng.normal(0, POS_NOISE_M, p.shape)
        rot = rot * Rotation.from_rotvec(rng.normal(0, ROT_NOISE_RAD, (t.size, 3)))
    q = rot.as_quat()
    q_wxyz = np.concatenate([q[:, 3:], q[:, :3]], 1)
    q_wxyz *= np.where(q_wxyz[:, :1] < 0, -1.0, 1.0)  # published with w >= 0, like the twin
    return SimpleNamespace(
        topic="/test/vicon", t=t, p=p, q_wxyz=q_wxyz, valid=np.ones(t.size, bool)
    )


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.atleast_2d(e) ** 2, axis=-1))))


def angle_rms(q_a: np.ndarray, q_b: np.ndarray) -> float:
    d = np.abs(np.sum(q_a * q_b, axis=1))
    return float(np.sqrt(np.mean((2 * np.arccos(np.clip(d, 0, 1))) ** 2)))


def errors(track: PoseTrack, head: AnalyticHead) -> dict[str, float]:
    ok = track.valid
    t = track.t[ok]
    return {
        "p": rms(track.p[ok] - head.position(t)),
        "q": angle_rms(track.q_wxyz[ok], head.q_wxyz(t)),
        "v": rms(track.v[ok] - head.velocity(t)),
        "w": rms(track.omega_body[ok] - head.omega_body(t)),
        "a": rms(track.a[ok] - head.acceleration(t)),
        "alpha": rms(track.alpha_body[ok] - head.alpha_body(t)),
    }


# ------------------------------------------------------------------------------ low-pass


def test_lowpass_has_the_documented_butterworth_response() -> None:
    fs, fc = 50.0, 6.0
    t = np.arange(0, 60, 1 / fs)
    freqs = [0.5, 2.0, 4.0, 6.0, 8.0, 12.0]
    y = sum(np.sin(2 * np.pi * f * t + f) for f in freqs)
    _, out = lowpass(t, y, fc)
    inner = slice(500, -500)  # away from the padding transients
    basis = np.concatenate(
        [np.stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)], 1) for f in freqs], 1
    )
    coef, *_ = np.linalg.lstsq(basis[inner], out[inner], rcond=None)
    gains = np.hypot(coef[0::2], coef[1::2])
    # digital Butterworth (bilinear transform): the frequency axis is warped by tan(pi f / fs)
    ratio = np.tan(np.pi * np.array(freqs) / fs) / np.tan(np.pi * fc / fs)
    expected = 1.0 / (1.0 + ratio ** (2 * FILTER_ORDER))
    np.testing.assert_allclose(gains, expected, atol=2e-3)
    # zero phase: the filtered 2 Hz component keeps its phase
    phase = np.arctan2(coef[3], coef[2])
    assert abs(phase - 2.0) < 1e-3


def test_lowpass_resamples_uneven_samples() -> None:
    rng = np.random.default_rng(3)
    t = np.sort(np.arange(0, 20, 0.02) + rng.uniform(-2e-3, 2e-3, 1000))
    grid, out = lowpass(t, np.sin(2 * np.pi * 1.0 * t), 8.0)
    assert np.allclose(np.diff(grid), np.diff(grid)[0])
    assert np.max(np.abs(out[50:-50] - np.sin(2 * np.pi * grid[50:-50]))) < 2e-3


def test_smoothing_argument_forms() -> None:
    assert smoothing_cutoffs(None) == (None, None)
    assert smoothing_cutoffs(7) == (7.0, 7.0)
    assert smoothing_cutoffs((8.0, None)) == (8.0, None)
    assert smoothing_cutoffs(CALIBRATION_SMOOTHING_HZ) == tuple(CALIBRATION_SMOOTHING_HZ)
    for bad in (-1.0, (1.0, 2.0, 3.0), "fast"):
        with pytest.raises(InterpolationError, match="smoothing"):
            smoothing_cutoffs(bad)


# ----------------------------------------------------------------- analytic trajectories


@pytest.mark.parametrize("motion", ["walk", "run"])
def test_interpolating_spline_recovers_noise_free_truth(motion: str) -> None:
    head = AnalyticHead(motion)
    vicon = make_vicon(head, noise=False)
    track = interpolate_vicon(vicon, np.arange(1.0, 39.0, 0.005), smoothing=None)
    assert track.valid.all()
    e = errors(track, head)
    # measured (walk / run): p 2e-7 / 2e-6 m, q 1e-7 / 8e-7 rad, v 4e-5 / 3e-4 m/s,
    # w 2e-5 / 1.3e-4 rad/s, a 0.015 / 0.12 m/s^2, alpha 0.007 / 0.05 rad/s^2
    # Position: the truncation error of an interpolating cubic spline away from its ends is
    # at most 5/384 h^4 max|f^(4)| per axis (Hall & Meyer 1976), h = 1/50 s the Vicon
    # period, f^(4) exact from the analytic head (walk 3.0e-6 m, run 2.3e-5 m); float64
    # round-off (1e-16 x 2 m) is negligible. The RMS over axes is at most the norm of the
    # per-axis bounds.
    tq = np.arange(0.0, 40.0, 1e-3)
    f4 = np.array([np.abs(c(tq, 4)).max() for c in head.pos])
    p_bound = float(np.linalg.norm(5.0 / 384.0 * (1.0 / VICON_RATE) ** 4 * f4))
    assert e["p"] < p_bound, (e["p"], p_bound)
    q_bound = _quaternion_spline_bound(head)
    assert e["q"] < q_bound, (e["q"], q_bound)
    assert e["v"] < 1e-3 and e["w"] < 1e-3
    assert e["a"] < 0.3 and e["alpha"] < 0.2


def _quaternion_spline_bound(head: AnalyticHead) -> float:
    """Angle bound [rad] of the interpolating spline of the quaternion components.

    Each component's truncation error is at most 5/384 h^4 max|q^(4)| (as for positions);
    the normalised quaternion is off by at most that norm, the rotation angle by twice it.
    q^(4) of the analytic head by a central difference (step 2 ms: its own error is
    O(step^2) of q^(6), far below the bound's digits).
    """
    step, tq = 2e-3, np.arange(0.5, 39.5, 1e-3)
    q = [head.q_wxyz(tq + k * step) for k in (-2, -1, 0, 1, 2)]
    d4 = (q[0] - 4 * q[1] + 6 * q[2] - 4 * q[3] + q[4]) / step**4
    per_component = 5.0 / 384.0 * (1.0 / VICON_RATE) ** 4 * np.abs(d4).max(axis=0)
    return float(2.0 * np.linalg.norm(per_component))


def test_interpolating_spline_agrees_with_scipy_rotation_spline() -> None:
    head = AnalyticHead("walk")
    vicon = make_vicon(head, duration=20.0, noise=False)
    tq = np.arange(1.0, 19.0, 0.005)
    track = interpolate_vicon(vicon, tq, smoothing=None)
    q = vicon.q_wxyz
    reference = RotationSpline(vicon.t, Rotation.from_quat(np.c_[q[:, 1:], q[:, :1]]))
    ref_q = reference(tq).as_quat()
    # Both interpolate the same samples, each within its truncation bound of the truth (ours:
    # _quaternion_spline_bound; scipy's cubic in the rotation vector is of the same order):
    # apart by at most twice the bound.
    bound = 2.0 * _quaternion_spline_bound(head)
    assert angle_rms(track.q_wxyz, np.c_[ref_q[:, 3:], ref_q[:, :3]]) < bound
    # RotationSpline's first derivative is the body-frame angular rate
    assert rms(track.omega_body - reference(tq, 1)) < 1e-3


@pytest.mark.parametrize("motion", ["walk", "run"])
def test_default_smoothing_beats_interpolation_on_noisy_vicon(motion: str) -> None:
    head = AnalyticHead(motion)
    vicon = make_vicon(head, duration=60.0, seed=1)
    tq = np.arange(1.0, 59.0, 0.005)
    smooth = errors(interpolate_vicon(vicon, tq), head)
    raw = errors(interpolate_vicon(vicon, tq, smoothing=None), head)
    # measured (walk / run): p 0.47 / 0.48 mm, q 0.046 deg, v 13 mm/s, w 16 mrad/s,
    # a 0.49 / 0.51 m/s^2, alpha 0.47 rad/s^2 (no smoothing: 0.81 mm, 0.093 deg, 68 mm/s,
    # 135 mrad/s, 8.5 m/s^2, 17 rad/s^2)
    assert smooth["p"] < 0.8e-3 and smooth["q"] < np.deg2rad(0.07)
    assert smooth["v"] < 0.025 and smooth["w"] < 0.03
    assert smooth["a"] < 1.2 and smooth["alpha"] < 1.0
    for key in ("v", "w", "a", "alpha"):
        assert smooth[key] < 0.5 * raw[key], key


def test_quaternion_sign_flips_do_not_change_the_track() -> None:
    head = AnalyticHead("walk")
    vicon = make_vicon(head, duration=20.0)
    flipped = SimpleNamespace(**vars(vicon))
    signs = np.where(np.random.default_rng(5).random(vicon.t.size) < 0.5, -1.0, 1.0)
    flipped.q_wxyz = vicon.q_wxyz * signs[:, None]
    tq = np.arange(0.5, 19.5, 0.005)
    a, b = interpolate_vicon(vicon, tq), interpolate_vicon(flipped, tq)
    same_sign = np.sign(np.sum(a.q_wxyz * b.q_wxyz, axis=1))[:, None]
    np.testing.assert_allclose(a.q_wxyz, same_sign * b.q_wxyz, atol=1e-12)
    np.testing.assert_allclose(a.omega_body, b.omega_body, atol=1e-9)
    np.testing.assert_allclose(a.alpha_body, b.alpha_body, atol=1e-7)
    # and the flipped input is still right
    assert errors(b, head)["w"] < 0.03


def test_gap_is_flagged_and_never_interpolated_across() -> None:
    head = AnalyticHead("walk")
    vicon = make_vicon(head, noise=False, drop=(20.0, 20.5))
    tq = np.arange(10.0, 30.0, 0.005)
    track = interpolate_vicon(vicon, tq)
    assert track.n_gaps == 1
    g0, g1 = track.gaps[0]
    assert g0 == pytest.approx(19.98) and g1 == pytest.approx(20.52)
    period = 1 / VICON_RATE
    near = (tq > g0 - period) & (tq < g1 + period)
    assert not track.valid[near].any()
    assert track.valid[~near].all()
    assert np.isnan(track.p[near]).all() and np.isnan(track.omega_body[near]).all()
    # the segments either side are fitted separately: away from the gap nothing is bent
    far = track.valid & ((tq < g0 - 0.2) | (tq > g1 + 0.2))
    e_far = rms(track.v[far] - head.velocity(tq[far]))
    e_all = errors(interpolate_vicon(make_vicon(head, noise=False), tq[far]), head)["v"]
    assert e_far < 2 * e_all + 1e-4


def test_wider_edge_margin_and_max_gap() -> None:
    head = AnalyticHead("walk")
    vicon = make_vicon(head, noise=False, drop=(20.0, 20.5))
    tq = np.arange(10.0, 30.0, 0.005)
    wide = interpolate_vicon(vicon, tq, edge_margin_s=0.1)
    assert not wide.valid[(tq > 19.88) & (tq < 20.62)].any()
    assert wide.valid[(tq < 19.87) | (tq > 20.63)].all()
    bridged = interpolate_vicon(vicon, tq, max_gap_s=1.0)
    assert bridged.n_gaps == 0 and bridged.valid.all()


def test_short_hole_and_invalid_samples_are_bridged() -> None:
    head = AnalyticHead("walk")
    vicon = make_vicon(head, duration=20.0, noise=False)
    vicon.valid[500] = False  # one missing sample: 40 ms < max_gap_s
    vicon.p[500] = np.nan  # values of invalid samples are ignored
    track = interpolate_vicon(vicon, np.arange(1.0, 19.0, 0.005), smoothing=None)
    assert track.n_gaps == 0 and track.valid.all()
    assert errors(track, head)["v"] < 2e-3


def test_outside_the_vicon_span_is_invalid() -> None:
    vicon = make_vicon(AnalyticHead("walk"), duration=10.0)
    track = interpolate_vicon(vicon, np.array([-0.1, 0.0, 5.0, vicon.t[-1], vicon.t[-1] + 0.01]))
    assert track.valid.tolist() == [False, True, True, True, False]


def test_bad_inputs_raise_with_the_cause() -> None:
    vicon = make_vicon(AnalyticHead("walk"), duration=5.0)
    few = SimpleNamespace(t=vicon.t[:4], p=vicon.p[:4], q_wxyz=vicon.q_wxyz[:4])
    with pytest.raises(InterpolationError, match="only 4 valid samples"):
        interpolate_vicon(few, np.array([0.01]))
    unsorted = SimpleNamespace(**vars(vicon))
    unsorted.t = vicon.t.copy()
    unsorted.t[[10, 11]] = unsorted.t[[11, 10]]
    with pytest.raises(InterpolationError, match=r"/test/vicon.*not strictly increasing"):
        interpolate_vicon(unsorted, np.array([1.0]))
    nan = SimpleNamespace(**vars(vicon))
    nan.q_wxyz = vicon.q_wxyz.copy()
    nan.q_wxyz[7, 2] = np.nan
    with pytest.raises(InterpolationError, match=r"NaN/inf.*index 7.*valid=False"):
        interpolate_vicon(nan, np.array([1.0]))
    with pytest.raises(InterpolationError, match="max_gap_s"):
        interpolate_vicon(vicon, np.array([1.0]), max_gap_s=0.0)
    with pytest.raises(InterpolationError, match="query times are not finite"):
        interpolate_vicon(vicon, np.array([1.0, np.nan]))
    islands = SimpleNamespace(**vars(vicon))
    islands.t = np.arange(vicon.t.size) * 0.5  # every sample alone between gaps
    with pytest.raises(InterpolationError, match="no contiguous stretch"):
        interpolate_vicon(islands, np.array([1.0]))


def test_transform_track_matches_finite_differences_of_the_imu_pose() -> None:
    head = AnalyticHead("walk")
    R_HI = Rotation.from_euler("xyz", [10, -80, 35], degrees=True).as_matrix()
    p_HI = np.array([0.06, -0.04, 0.15])
    tq = np.arange(1.0, 19.0, 0.01)
    helmet = PoseTrack(
        t=tq,
        p=head.position(tq),
        q_wxyz=head.q_wxyz(tq),
        v=head.velocity(tq),
        omega_body=head.omega_body(tq),
        valid=np.ones(tq.size, bool),
        gaps=np.zeros((0, 2)),
        a=head.acceleration(tq),
        alpha_body=head.alpha_body(tq),
    )
    imu = transform_track(helmet, R_HI, p_HI)

    def p_wi(t):
        return head.position(t) + head.rotation(t).apply(p_HI)

    def r_wi(t):
        return head.rotation(t).as_matrix() @ R_HI

    h = 1e-4
    np.testing.assert_allclose(imu.p, p_wi(tq), atol=1e-12)
    np.testing.assert_allclose(imu.v, (p_wi(tq + h) - p_wi(tq - h)) / (2 * h), atol=1e-6)
    acc_fd = (p_wi(tq + h) - 2 * p_wi(tq) + p_wi(tq - h)) / h**2
    np.testing.assert_allclose(imu.a, acc_fd, atol=1e-3)
    np.testing.assert_allclose(imu.rotation_matrices, r_wi(tq), atol=1e-12)
    dR = (r_wi(tq + h) - r_wi(tq - h)) / (2 * h)
    skew = np.einsum("nji,njk->nik", r_wi(tq), dR)
    omega_fd = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], 1)
    np.testing.assert_allclose(imu.omega_body, omega_fd, atol=1e-6)
    alpha_fd = (imu_omega(head, R_HI, tq + h) - imu_omega(head, R_HI, tq - h)) / (2 * h)
    np.testing.assert_allclose(imu.alpha_body, alpha_fd, atol=1e-5)
    # quaternion continuity is kept (no sign jumps between neighbours)
    assert np.all(np.sum(imu.q_wxyz[1:] * imu.q_wxyz[:-1], axis=1) > 0)


def imu_omega(head: AnalyticHead, R_HI: np.ndarray, t: np.ndarray) -> np.ndarray:
    return head.omega_body(t) @ R_HI


# ------------------------------------------------------------------------ synthetic twin


@pytest.fixture(scope="module")
def twin(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    from helmetposer_data import synthetic

    root = tmp_path_factory.mktemp("twin")
    out = {}
    for sid in ("B_w", "B_r", "B_c"):
        # Version 1's twin (noise only): the closed form is in its level world frame.
        paths = synthetic.generate_sequence(
            root, sid, duration_s=60.0, seed=3, realism=synthetic.RealismConfig.basic()
        )
        out[sid] = synthetic.load_truth(paths.truth)
    return out


def twin_vicon(truth) -> SimpleNamespace:
    """The Vicon messages exactly as the bag holds them."""
    return SimpleNamespace(
        topic=str(truth["vicon/topic"]),
        t=truth["vicon/t_stamp"],
        p=truth["vicon/p_WH_meas"],
        q_wxyz=truth["vicon/q_WH_meas_wxyz"],
        valid=np.ones(truth["vicon/t_stamp"].size, bool),
    )


@pytest.mark.parametrize("sid", ["B_w", "B_r", "B_c"])
def test_twin_helmet_track_vs_closed_form_truth(twin, sid: str) -> None:
    truth = twin[sid]
    traj, origin = truth.trajectory(), truth.time_origin_s
    vicon = twin_vicon(truth)
    tq = truth["livox/t_true"]
    track = interpolate_vicon(vicon, tq)
    ok = track.valid
    tt = tq[ok] - origin
    # measured over walk / run / stairs (60 s, seed 3): p 0.40-0.52 mm, q 0.047 deg,
    # v 8-16 mm/s, w 17 mrad/s
    assert rms(track.p[ok] - traj.position(tt)) < 0.8e-3
    assert angle_rms(track.q_wxyz[ok], traj.q_wxyz(tt)) < np.deg2rad(0.07)
    assert rms(track.v[ok] - traj.velocity(tt)) < 0.025
    assert rms(track.omega_body[ok] - traj.omega_body(tt)) < 0.03
    # every simulated occlusion is a gap, and nothing inside one is valid
    dropouts = truth["vicon/dropouts"]
    assert track.n_gaps == dropouts.shape[0]
    for d0, d1 in dropouts:
        assert np.any((track.gaps[:, 0] <= d0) & (track.gaps[:, 1] >= d1))
        assert not ok[(tq >= d0) & (tq <= d1)].any()
    assert ok.mean() > 0.95


def test_twin_imu_track_vs_truth(twin) -> None:
    truth = twin["B_w"]
    for imu in ("livox", "vectornav"):
        tq = truth[f"{imu}/t_true"]
        track = transform_track(
            interpolate_vicon(twin_vicon(truth), tq), truth[f"{imu}/R_HI"], truth[f"{imu}/p_HI"]
        )
        ok = track.valid
        assert rms(track.p[ok] - truth[f"{imu}/p_WI"][ok]) < 1e-3
        assert rms(track.v[ok] - truth[f"{imu}/v_WI"][ok]) < 0.03
        assert angle_rms(track.q_wxyz[ok], truth[f"{imu}/q_WI_wxyz"][ok]) < np.deg2rad(0.07)
        assert rms(track.omega_body[ok] - truth[f"{imu}/omega_I"][ok]) < 0.03


def test_fit_once_evaluate_many_matches_one_call() -> None:
    vicon = make_vicon(AnalyticHead("walk"), duration=10.0)
    tq = np.arange(0.5, 9.5, 0.01)
    spline = fit_vicon(vicon)
    a, b = spline.evaluate(tq), interpolate_vicon(vicon, tq)
    np.testing.assert_array_equal(a.p, b.p)
    np.testing.assert_array_equal(spline.body_rate(tq), b.omega_body)
    assert spline.valid_at(tq).all()
    # cubic spline through the raw positions is an independent check of the no-smoothing path
    raw = interpolate_vicon(vicon, tq, smoothing=None)
    np.testing.assert_allclose(raw.p, CubicSpline(vicon.t, vicon.p)(tq), atol=1e-12)


def test_queries_in_any_order_across_gaps_give_the_same_track() -> None:
    vicon = make_vicon(AnalyticHead("run"), duration=12.0, drop=(5.0, 5.6))
    vicon.valid[300:340] = False  # a second gap (0.8 s), so three segments
    spline = fit_vicon(vicon)
    tq = np.r_[np.arange(-0.5, 12.5, 0.005), 5.3, 7.0]  # outside, in both gaps, on a segment
    order = np.random.default_rng(1).permutation(tq.size)
    ordered, shuffled = spline.evaluate(tq), spline.evaluate(tq[order])
    for name in ("p", "q_wxyz", "v", "omega_body", "a", "alpha_body"):
        np.testing.assert_array_equal(getattr(shuffled, name), getattr(ordered, name)[order])
    np.testing.assert_array_equal(shuffled.valid, ordered.valid[order])
    assert 0 < ordered.valid.mean() < 1
    omega, alpha = spline.rates(tq)
    np.testing.assert_array_equal(omega, ordered.omega_body)
    np.testing.assert_array_equal(alpha, ordered.alpha_body)
    np.testing.assert_array_equal(spline.body_rate(tq), ordered.omega_body)
    assert np.isnan(spline.body_rate(np.array([20.0, 30.0]))).all()
    assert spline.evaluate(np.zeros(0)).p.shape == (0, 3)
    # valid_at changes only at the boundaries: constant within boundary_distance of a time
    distance = spline.boundary_distance(tq)
    for shift in (-0.9, 0.9):
        near = np.abs(shift) * 0.01 < distance
        moved = spline.valid_at(tq + shift * 0.01)
        np.testing.assert_array_equal(moved[near], ordered.valid[near])
    assert (~(spline.valid_at(tq + 0.009) == ordered.valid) <= (distance <= 0.009)).all()


def test_cubic_spline_is_scipys() -> None:
    rng = np.random.default_rng(2)
    x = 1.7e9 + np.cumsum(0.005 + rng.uniform(0.0, 0.002, 3000))
    y = rng.normal(size=(3000, 4)).cumsum(axis=0)
    ours, scipys = cubic_spline(x, y), CubicSpline(x, y)
    q = np.sort(rng.uniform(x[0], x[-1], 500))
    for nu in (0, 1, 2):  # the same arithmetic: bit for bit with scipy 1.17
        expected = scipys(q, nu)
        np.testing.assert_allclose(
            ours(q, nu), expected, rtol=0, atol=1e-12 * np.abs(expected).max()
        )
    with pytest.raises(InterpolationError, match="finite"):
        cubic_spline(x, np.where(np.arange(3000)[:, None] == 7, np.nan, y))
    assert is_even(1.7e9 + np.arange(60_001) * 0.005)  # quantised absolute stamps
    assert not is_even(np.delete(np.arange(100) * 0.005, 50))
