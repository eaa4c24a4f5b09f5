"""IMU-aided Vicon: the motion capture's noise removed without touching the motion.

A low-pass of the Vicon removes its noise and, with it, the part of the motion above the
cut-off: on real motion capture (BROAD) and on the twin's heel strikes that distortion is the
largest error of the labels (docs/GROUNDTRUTH.md, "IMU-aided Vicon"). Here the low-pass acts
on the *difference* between the Vicon and the IMU's dead reckoning instead, which holds the
Vicon's noise and the slow drift of the reckoning but not the motion, which both share:

- rotations (:func:`aided_rotations`): ``delta(t) = Log(C^T R_WI,vicon(t) R_dr(t)^T)``
  (world frame, C a constant anchor per stretch, R_dr the gyro's midpoint dead reckoning);
  the aided attitude is ``C Exp(lowpass(delta)) R_dr``;
- positions (:func:`aided_positions`): the Vicon's IMU-frame position minus the double
  integral of the specific force turned into the world by the (aided) attitude, less its
  quadratic trend per stretch; the aided position is the integral plus the low-passed difference.

Below the cut-off the aided Vicon is the Vicon's, above it the IMU's. The cut-offs are set in
cycles per pre-integration window (``GroundTruthConfig.vicon_aiding``; 2 by default: 4 Hz
for 0.5 s windows). The reckonings restart at every IMU fault (a bad sample, a dropout) and
the differences are low-passed per stretch between faults and Vicon gaps. The gyro bias of
the rotation reckoning is estimated on the fly (the median per-interval rate difference, then
a least-squares drift fit), so the difference stays small (beyond :data:`MAX_DELTA_RAD` the
rotations are left as they are and the summary says why); the positions' trend takes the
accelerometer bias, the initial velocity and gravity's error alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import CubicHermiteSpline

from helmetposer_data import so3
from helmetposer_data.groundtruth.interpolation import InterpolationError, lowpass
from helmetposer_data.streams import ViconArrays

__all__ = [
    "MAX_DELTA_RAD",
    "MIN_STRETCH_SAMPLES",
    "AidedPositions",
    "AidedRotations",
    "AidedVicon",
    "aid_vicon",
    "aided_positions",
    "aided_rotations",
    "aiding_summary",
    "dead_reckoning",
]

#: A Vicon-vs-gyro difference larger than this [rad] means the frames, clocks or the bias
#: estimate are wrong: the rotations are then left unaided.
MAX_DELTA_RAD = 0.3
#: Stretches with fewer Vicon samples are left unaided (too short to low-pass).
MIN_STRETCH_SAMPLES = 16
#: Steps per block of the dead reckoning's prefix product.
_BLOCK = 64


def _summary(
    aided: np.ndarray, cutoff_hz: float, n_stretches: int, reason: str
) -> dict[str, object]:
    """The summary fields both kinds share."""
    return {
        "applied": not reason,
        "cutoff_hz": round(cutoff_hz, 3),
        "share_aided": round(float(aided.mean()) if aided.size else 0.0, 4),
        "n_stretches": n_stretches,
        "reason": reason,
    }


@dataclass(frozen=True)
class AidedRotations:
    """The Vicon with IMU-aided rotations, and what was done.

    Attributes:
        vicon: The Vicon samples, ``q_wxyz`` replaced by the aided attitude (world <- helmet)
            where ``aided``; positions, stamps and ``valid`` unchanged.
        aided: (M,) samples whose rotation was aided.
        cutoff_hz: Low-pass cut-off of the Vicon-vs-gyro difference [Hz].
        bias_gyro: (3,) gyro bias of the dead reckoning [rad/s] (not a label).
        max_delta_rad: Largest Vicon-vs-gyro difference after the drift fit [rad].
        n_stretches: Stretches low-passed on their own (between IMU faults and Vicon gaps).
        reason: Empty when aided; else why the rotations were left as they are.
    """

    vicon: ViconArrays
    aided: np.ndarray
    cutoff_hz: float
    bias_gyro: np.ndarray
    max_delta_rad: float
    n_stretches: int
    reason: str = ""

    def summary(self) -> dict[str, object]:
        """JSON-friendly summary (``GroundTruth.report["vicon_aiding"]["rotations"]``)."""
        return {
            **_summary(self.aided, self.cutoff_hz, self.n_stretches, self.reason),
            "bias_gyro_rad_s": [round(float(b), 6) for b in self.bias_gyro],
            "max_delta_mrad": round(1e3 * self.max_delta_rad, 3),
        }


def dead_reckoning(t: np.ndarray, gyro: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """(N,4) rotations ``R_dr(t_k) = prod_i Exp(((w_i + w_i+1) / 2 - bias) dt_i)``, R_dr(t_0) = I.

    The midpoint rule of the pre-integration (``preintegration``, scheme ``"midpoint"``), as
    a blocked prefix product: within blocks of :data:`_BLOCK` steps side by side, then the
    blocks' running products (log2 passes).
    """
    rate = np.asarray(gyro, np.float64) - np.asarray(bias, np.float64)
    step = 0.5 * (rate[:-1] + rate[1:]) * np.diff(t)[:, None]
    q = np.concatenate([[[1.0, 0.0, 0.0, 0.0]], so3.rotvec_to_quat(step)])
    n = q.shape[0]
    n_blocks = -(-n // _BLOCK)
    padded = np.zeros((n_blocks * _BLOCK, 4))
    padded[:, 0] = 1.0
    padded[:n] = q
    blocks = padded.reshape(n_blocks, _BLOCK, 4).transpose(1, 0, 2).copy()  # (B, blocks, 4)
    for i in range(1, _BLOCK):
        blocks[i] = so3.quat_multiply(blocks[i - 1], blocks[i])
    # The running product of the block totals (exclusive), in log2(blocks) passes.
    prefix = np.concatenate([[[1.0, 0.0, 0.0, 0.0]], blocks[-1, :-1]])
    shift = 1
    while shift < n_blocks:
        prefix[shift:] = so3.quat_multiply(prefix[:-shift], prefix[shift:])
        shift *= 2
    out = so3.quat_multiply(prefix[None], blocks).transpose(1, 0, 2).reshape(-1, 4)[:n]
    return np.asarray(out / np.linalg.norm(out, axis=1, keepdims=True))


def _at_times(t_src: np.ndarray, q_src: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """(M,4) rotations of a densely sampled ``q_src`` (N,4) at ``t_query``.

    Normalised linear interpolation between neighbouring samples: between 200 Hz samples the
    rotation turns by at most a few 10 mrad, where it differs from the geodesic by far less
    than 1 urad.
    """
    i = np.clip(np.searchsorted(t_src, t_query) - 1, 0, t_src.shape[0] - 2)
    frac = ((t_query - t_src[i]) / (t_src[i + 1] - t_src[i]))[:, None]
    q0, q1 = q_src[i], q_src[i + 1]
    q1 = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0, -q1, q1)
    q = (1.0 - frac) * q0 + frac * q1
    return np.asarray(q / np.linalg.norm(q, axis=1, keepdims=True))


def _stretch_ids(
    t_vicon: np.ndarray, t_imu: np.ndarray, imu_fault: np.ndarray, max_gap_s: float
) -> np.ndarray:
    """(M,) stretch number of each Vicon sample: a new one after a Vicon gap or an IMU fault."""
    faults = t_imu[imu_fault]
    new = np.zeros(t_vicon.shape[0], bool)
    new[1:] = np.diff(t_vicon) > max_gap_s
    if faults.size:
        # A fault between two Vicon samples starts a new stretch at the later one.
        before = np.searchsorted(faults, t_vicon[1:], side="right")
        after = np.searchsorted(faults, t_vicon[:-1], side="left")
        new[1:] |= before > after
    return np.cumsum(new)


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` of unit quaternions."""
    return so3.quat_multiply(so3.quat_conjugate(a), b)


def _median_bias(q_v: np.ndarray, q_d: np.ndarray, t_v: np.ndarray) -> np.ndarray:
    """Gyro bias from the median per-Vicon-interval rate difference (robust start)."""
    dt = np.diff(t_v)[:, None]
    vicon_rate = so3.quat_to_rotvec(_relative(q_v[:-1], q_v[1:])) / dt
    gyro_rate = so3.quat_to_rotvec(_relative(q_d[:-1], q_d[1:])) / dt
    return np.asarray(np.median(gyro_rate - vicon_rate, axis=0))


def _deltas(q_v: np.ndarray, q_d: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-stretch anchors C (M,4) and differences ``Log(C^-1 q_v q_d^-1)`` (M,3)."""
    first = np.r_[0, np.flatnonzero(np.diff(ids)) + 1]
    anchor_of = so3.quat_multiply(q_v[first], so3.quat_conjugate(q_d[first]))
    C = anchor_of[np.searchsorted(first, np.arange(ids.shape[0]), side="right") - 1]
    inner = so3.quat_multiply(q_v, so3.quat_conjugate(q_d))
    return C, so3.quat_to_rotvec(_relative(C, inner))


def _drift_fit(
    delta: np.ndarray, R_v: np.ndarray, t_v: np.ndarray, ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The bias b left in the dead reckoning, ``delta ~ c_s - I b`` per stretch s, and I.

    ``I(t) = int R_WI dt`` (M,3,3): a bias b turns the reckoning by ``Exp(-I b)`` in the
    world frame (first order).
    """
    integral = cumulative_trapezoid(R_v, t_v, axis=0, initial=0.0)
    # Frisch-Waugh: the stretch constants out by demeaning both sides per stretch.
    y, X = delta.copy(), -integral
    for s in np.unique(ids):
        sel = ids == s
        y[sel] -= y[sel].mean(axis=0)
        X[sel] -= X[sel].mean(axis=0)
    solution, *_ = np.linalg.lstsq(X.reshape(-1, 3), y.reshape(-1), rcond=None)
    return np.asarray(solution), integral


def _lowpass_stretches(
    t: np.ndarray, values: np.ndarray, ids: np.ndarray, cutoff_hz: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """``values`` low-passed per stretch; which samples were, and how many stretches."""
    smooth = values.copy()
    done = np.zeros(t.shape[0], bool)
    n_stretches = 0
    for s in np.unique(ids):
        sel = np.flatnonzero(ids == s)
        if sel.size < MIN_STRETCH_SAMPLES:
            continue
        try:
            grid, low = lowpass(t[sel], values[sel], cutoff_hz)
        except InterpolationError:
            continue
        if grid.shape[0] != sel.size or not np.array_equal(grid, t[sel]):
            low = np.stack([np.interp(t[sel], grid, low[:, c]) for c in range(low.shape[1])], 1)
        smooth[sel] = low
        done[sel] = True
        n_stretches += 1
    return smooth, done, n_stretches


def aided_rotations(
    vicon: ViconArrays,
    t_imu: np.ndarray,
    gyro: np.ndarray,
    imu_ok: np.ndarray,
    R_HI: np.ndarray,
    cutoff_hz: float,
    max_gap_s: float,
) -> AidedRotations:
    """The Vicon's rotations low-passed against the gyro's dead reckoning.

    Args:
        vicon: Re-timed Vicon samples (``valid`` marks those to use; others are kept as is).
        t_imu: (N,) IMU sample times on the Vicon clock (``Calibration.vicon_time``) [s].
        gyro: (N,3) measured angular rate in the IMU frame [rad/s].
        imu_ok: (N,) usable IMU samples, both samples around a dropout marked unusable
            (``_stages._mark_imu_dropouts``): the dead reckoning restarts at each.
        R_HI: (3,3) IMU frame in the helmet (Vicon body) frame.
        cutoff_hz: Low-pass cut-off of the Vicon-vs-gyro difference [Hz].
        max_gap_s: Vicon gaps longer than this split the stretches.

    Returns:
        The :class:`AidedRotations`; where the difference cannot be formed or is implausibly
        large (frames, clocks), the Vicon unchanged with the reason.
    """
    t_imu = np.asarray(t_imu, np.float64)
    ok = np.asarray(imu_ok, bool) & np.isfinite(gyro).all(axis=1)
    gyro = np.where(ok[:, None], gyro, 0.0)
    valid = np.ones(vicon.t.shape, bool) if vicon.valid is None else np.asarray(vicon.valid, bool)
    use = valid & (vicon.t > t_imu[0]) & (vicon.t < t_imu[-1]) & np.isfinite(vicon.q_wxyz).all(1)

    def unaided(reason: str, bias: np.ndarray, delta_max: float) -> AidedRotations:
        none = np.zeros(vicon.t.shape, bool)
        return AidedRotations(vicon, none, cutoff_hz, bias, delta_max, 0, reason)

    if use.sum() < MIN_STRETCH_SAMPLES:
        return unaided("too few Vicon samples inside the IMU span", np.zeros(3), float("nan"))
    t_v = vicon.t[use]
    q_HI = so3.matrix_to_quat(R_HI)
    q_v = so3.quat_multiply(vicon.q_wxyz[use], q_HI)  # world <- IMU, by the Vicon
    ids = _stretch_ids(t_v, t_imu, ~ok, max_gap_s)
    bias = _median_bias(q_v, _at_times(t_imu, dead_reckoning(t_imu, gyro, np.zeros(3)), t_v), t_v)
    q_d = _at_times(t_imu, dead_reckoning(t_imu, gyro, bias), t_v)
    _, delta = _deltas(q_v, q_d, ids)
    left, integral = _drift_fit(delta, so3.quat_to_matrix(q_v), t_v, ids)
    bias = bias + left
    # The reckoning at the refined bias without integrating again: what is left of it is
    # second order and smooth, which the low-pass keeps.
    q_d = so3.quat_multiply(so3.rotvec_to_quat(-np.einsum("kij,j->ki", integral, left)), q_d)
    C, delta = _deltas(q_v, q_d, ids)
    largest = float(np.abs(delta).max())
    if not largest <= MAX_DELTA_RAD:
        return unaided(
            f"the Vicon and the gyro's dead reckoning differ by up to {largest:.2f} rad (more "
            f"than {MAX_DELTA_RAD} rad): frames, clocks or the IMU disagree with the Vicon",
            bias,
            largest,
        )
    smooth, aided_use, n_stretches = _lowpass_stretches(t_v, delta, ids, cutoff_hz)
    sel = aided_use
    q_new = so3.quat_multiply(C[sel], so3.rotvec_to_quat(smooth[sel]))
    q_new = so3.quat_multiply(so3.quat_multiply(q_new, q_d[sel]), so3.quat_conjugate(q_HI))
    q = np.array(vicon.q_wxyz, dtype=np.float64, copy=True)
    rows = np.flatnonzero(use)[sel]
    q[rows] = so3.canonical_sign(q_new / np.linalg.norm(q_new, axis=1, keepdims=True))
    aided = np.zeros(vicon.t.shape, bool)
    aided[rows] = True
    return AidedRotations(
        ViconArrays.of(vicon, q_wxyz=q), aided, cutoff_hz, bias, largest, n_stretches
    )


@dataclass(frozen=True)
class AidedPositions:
    """The Vicon with IMU-aided positions, and what was done.

    Attributes:
        vicon: The Vicon samples, ``p`` replaced by the aided position (helmet origin in the
            world) where ``aided``; rotations, stamps and ``valid`` unchanged.
        aided: (M,) samples whose position was aided.
        cutoff_hz: Low-pass cut-off of the Vicon-vs-accelerometer difference [Hz].
        max_residual_m: Largest difference left after each stretch's trend [m].
        n_stretches: Stretches low-passed on their own.
        reason: Empty when aided; else why the positions were left as they are.
    """

    vicon: ViconArrays
    aided: np.ndarray
    cutoff_hz: float
    max_residual_m: float
    n_stretches: int
    reason: str = ""

    def summary(self) -> dict[str, object]:
        """JSON-friendly summary (``GroundTruth.report["vicon_aiding"]["positions"]``)."""
        return {
            **_summary(self.aided, self.cutoff_hz, self.n_stretches, self.reason),
            "max_residual_mm": round(1e3 * self.max_residual_m, 3),
        }


def _trend(tt: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The least-squares quadratic of ``d`` (n,3) in ``tt`` per axis.

    An offset, a velocity and a constant acceleration (gravity's error, a tilt, the
    accelerometer bias as the stretch's mean attitude turns it). Removed before the low-pass
    and added back, so it only has to keep the difference small at the stretch's ends; what
    it leaves (the bias as the attitude changes) is slow and the low-pass keeps it.
    """
    X = np.stack([np.ones_like(tt), tt, tt**2], axis=1)
    coef, *_ = np.linalg.lstsq(X, d, rcond=None)
    return np.asarray(X @ coef)


def aided_positions(
    vicon: ViconArrays,
    t_imu: np.ndarray,
    acc: np.ndarray,
    imu_ok: np.ndarray,
    R_HI: np.ndarray,
    p_HI: np.ndarray,
    gravity: float,
    cutoff_hz: float,
    max_gap_s: float,
) -> AidedPositions:
    """The Vicon's positions low-passed against the accelerometer's double integration.

    The accelerometer, turned into the world by the Vicon's attitude (the aided one when the
    rotations were aided), gravity added, is integrated twice per stretch (between IMU faults
    and Vicon gaps); the difference to the Vicon's IMU-frame position, less its trend (a
    quadratic per stretch: offset, velocity, constant acceleration), is low-passed and the
    rest taken from the integration: the Vicon's noise goes, the motion stays.

    Args:
        vicon: Re-timed Vicon samples (``valid`` marks those to use; others are kept as is).
        t_imu: (N,) IMU sample times on the Vicon clock [s].
        acc: (N,3) measured specific force in the IMU frame [m/s^2].
        imu_ok: (N,) usable IMU samples, dropouts marked (bad ones end a stretch).
        R_HI: (3,3) IMU frame in the helmet frame.
        p_HI: (3,) IMU origin in the helmet frame [m].
        gravity: Gravity magnitude [m/s^2] (a level world: a tilt is part of the trend).
        cutoff_hz: Low-pass cut-off of the difference [Hz].
        max_gap_s: Vicon gaps longer than this split the stretches.

    Returns:
        The :class:`AidedPositions`.
    """
    t_imu = np.asarray(t_imu, np.float64)
    ok = np.asarray(imu_ok, bool) & np.isfinite(acc).all(axis=1)
    valid = np.ones(vicon.t.shape, bool) if vicon.valid is None else np.asarray(vicon.valid, bool)
    finite = np.isfinite(vicon.p).all(1) & np.isfinite(vicon.q_wxyz).all(1)
    use = valid & finite & (vicon.t > t_imu[0]) & (vicon.t < t_imu[-1])
    if use.sum() < MIN_STRETCH_SAMPLES:
        none = np.zeros(vicon.t.shape, bool)
        return AidedPositions(vicon, none, cutoff_hz, float("nan"), 0, "too few Vicon samples")
    t_v = vicon.t[use]
    q_v = vicon.q_wxyz[use]
    R_v = so3.quat_to_matrix(q_v)
    p_I = vicon.p[use] + R_v @ np.asarray(p_HI, np.float64)  # IMU origin, by the Vicon
    ids = _stretch_ids(t_v, t_imu, ~ok, max_gap_s)
    # The attitude at the IMU samples between the Vicon's (aided: smooth, gyro-shaped).
    q_WI = so3.quat_multiply(
        _at_times(t_v, so3.canonical_sign(q_v), t_imu), so3.matrix_to_quat(R_HI)
    )
    force = so3.quat_rotate(q_WI, np.where(ok[:, None], acc, 0.0))
    force[:, 2] -= gravity
    p_new = np.array(vicon.p, dtype=np.float64, copy=True)
    rows = np.flatnonzero(use)
    aided = np.zeros(vicon.t.shape, bool)
    largest, n_stretches = 0.0, 0
    for s in np.unique(ids):
        sel = np.flatnonzero(ids == s)
        if sel.size < MIN_STRETCH_SAMPLES:
            continue
        span = (t_imu >= t_v[sel[0]] - 0.05) & (t_imu <= t_v[sel[-1]] + 0.05)
        ti = t_imu[span]
        v_dr = cumulative_trapezoid(force[span], ti, axis=0, initial=0.0)
        p_dr = cumulative_trapezoid(v_dr, ti, axis=0, initial=0.0)
        at = t_v[sel]
        p_at = CubicHermiteSpline(ti, p_dr, v_dr, axis=0)(at)
        d = p_I[sel] - p_at
        trend = _trend(at - at.mean(), d)
        low, done, n = _lowpass_stretches(at, d - trend, np.zeros(at.shape[0], int), cutoff_hz)
        if not done.all():
            continue
        largest = max(largest, float(np.abs(d - trend).max()))
        p_aided = p_at + trend + low
        p_new[rows[sel]] = p_aided - R_v[sel] @ np.asarray(p_HI, np.float64)
        aided[rows[sel]] = True
        n_stretches += n
    if not aided.any():
        return AidedPositions(vicon, aided, cutoff_hz, largest, 0, "no stretch long enough")
    return AidedPositions(ViconArrays.of(vicon, p=p_new), aided, cutoff_hz, largest, n_stretches)


@dataclass(frozen=True)
class AidedVicon:
    """The Vicon with its aided rotations and positions (either may be off or not applied).

    Attributes:
        vicon: The Vicon samples the ground truth's fit takes.
        rotations: What the rotation aiding did (None: off).
        positions: What the position aiding did (None: off).
    """

    vicon: ViconArrays
    rotations: AidedRotations | None
    positions: AidedPositions | None

    @property
    def rotations_aided(self) -> bool:
        """The rotations were aided (the fit must not low-pass them again)."""
        return self.rotations is not None and not self.rotations.reason

    @property
    def positions_aided(self) -> bool:
        """The positions were aided (the fit must not low-pass them again)."""
        return self.positions is not None and not self.positions.reason

    def summary(self) -> dict[str, object]:
        """JSON-friendly summary (``GroundTruth.report["vicon_aiding"]``)."""
        return {
            "rotations": _off() if self.rotations is None else self.rotations.summary(),
            "positions": _off() if self.positions is None else self.positions.summary(),
        }


def _off() -> dict[str, object]:
    """The summary of a kind that the settings switched off (a new dict: reports are edited)."""
    return {"applied": False, "reason": "off"}


def aiding_summary(aided: AidedVicon | None) -> dict[str, object]:
    """``report["vicon_aiding"]``: what was aided, or both kinds off (``vicon_aiding=None``)."""
    return aided.summary() if aided is not None else {"rotations": _off(), "positions": _off()}


def aid_vicon(
    vicon: ViconArrays,
    t_imu: np.ndarray,
    gyro: np.ndarray,
    acc: np.ndarray,
    imu_ok: np.ndarray,
    R_HI: np.ndarray,
    p_HI: np.ndarray,
    gravity: float,
    cutoffs_hz: tuple[float | None, float | None],
    max_gap_s: float,
) -> AidedVicon:
    """The Vicon's rotations aided by the gyro, then its positions by the accelerometer.

    Args:
        vicon: Re-timed, confirmed Vicon samples.
        t_imu: (N,) IMU sample times on the Vicon clock [s].
        gyro: (N,3) measured angular rate [rad/s].
        acc: (N,3) measured specific force [m/s^2].
        imu_ok: (N,) usable IMU samples, both samples around a dropout marked unusable.
        R_HI: (3,3) IMU frame in the helmet frame.
        p_HI: (3,) IMU origin in the helmet frame [m].
        gravity: Gravity magnitude [m/s^2].
        cutoffs_hz: ``(positions, rotations)`` cut-offs [Hz]; None switches that kind off.
        max_gap_s: Vicon gaps longer than this split the stretches.

    Returns:
        The :class:`AidedVicon`.
    """
    position_hz, rotation_hz = cutoffs_hz
    rotations = positions = None
    if rotation_hz is not None:
        rotations = aided_rotations(vicon, t_imu, gyro, imu_ok, R_HI, rotation_hz, max_gap_s)
        if not rotations.reason:
            vicon = rotations.vicon
    if position_hz is not None and rotations is not None and rotations.reason:
        # The positions turn the accelerometer by these rotations: what kept the rotations
        # from being aided (frames, clocks) would put the wrong motion into the positions.
        none = np.zeros(vicon.t.shape, bool)
        reason = f"the rotations were not aided: {rotations.reason}"
        positions = AidedPositions(vicon, none, position_hz, float("nan"), 0, reason)
    elif position_hz is not None:
        positions = aided_positions(
            vicon, t_imu, acc, imu_ok, R_HI, p_HI, gravity, position_hz, max_gap_s
        )
        if not positions.reason:
            vicon = positions.vicon
    return AidedVicon(vicon, rotations, positions)
