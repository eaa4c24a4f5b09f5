"""Calibration of an IMU to the Vicon helmet frame: time offset, rotation (Eq. 1), lever arm.

:func:`calibrate` estimates, from one recording with enough head rotation:

1. The time offset between the IMU stamps and the Vicon stamps (same sign as the IMU clock in
   docs/ARCHITECTURE.md: Vicon time = IMU stamp - ``time_offset_s``): the normalised
   cross-correlation of the angular-rate norms ``|gyro|`` and ``|omega_H|`` (rotation
   invariant) on a grid of one IMU period with a parabolic peak, then refined by Gauss-Newton
   on the residual of the rate alignment below, jointly with a linear clock drift of the IMU
   stamps (kept when significant, an error beyond ``MAX_DRIFT_PPM``).
2. The rotation ``R_HI`` by the paper's Eq. 1, the orthogonal Procrustes problem
   ``argmin_R sum_i ||R A_i - B_i||^2`` solved by SVD with the det = +1 fix, where the sets are
   angular-rate vectors: ``A_i = omega_H`` (Vicon body rate at the aligned time) and
   ``B_i = gyro_i - b_g`` (IMU frame), both centred, which estimates the constant gyro bias
   ``b_g`` jointly. This is the small-interval limit of the hand-eye formulation on relative
   rotations (their logarithms are ``omega dt``) and needs no integration. ``R = R_IH``;
   the result is stored as ``R_HI = R^T``.
3. The lever arm ``p_HI`` and a constant accelerometer bias by linear least squares on the
   specific force ``R_HI f_I = R_WH^T (a_WH - g_W) + (alpha_H x + omega_H x omega_H x) p_HI
   + R_HI b_a``, with the Vicon-derived (smoothed) ``a_WH``, ``omega_H``, ``alpha_H`` and the
   accelerometer low-passed by the same zero-phase filter.

The IMU rates and specific forces are low-passed with the Vicon smoothing filter
(:func:`groundtruth.interpolation.lowpass`) so that both sides have the same spectrum.
Weak motion (too little rotation, rotation about one axis only, an unobservable lever arm)
raises :class:`CalibrationError`; pass a known calibration instead
(``Calibration.from_known(R_HI, p_HI, time_offset_s)``) where the pipeline accepts
``calibration=``.

Example:
    >>> cal = Calibration.identity()
    >>> cal.R_HI.tolist() == np.eye(3).tolist(), cal.time_offset_s
    (True, 0.0)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import PPoly

from helmetposer_data import so3
from helmetposer_data.config import CALIBRATION_SMOOTHING_HZ, Smoothing
from helmetposer_data.groundtruth.interpolation import (
    DEFAULT_MAX_GAP_S,
    ViconSpline,
    cubic_spline,
    filter_even,
    fit_vicon,
    smoothing_cutoffs,
    to_even_grid,
)
from helmetposer_data.groundtruth.records import Calibration, CalibrationError, PoseTrack
from helmetposer_data.registry import DEFAULT_GRAVITY
from helmetposer_data.streams import ImuArrays, ImuStream, ViconStream, optional_array, topic_of

__all__ = [
    "DRIFT_SIGNIFICANCE",
    "MAX_DRIFT_PPM",
    "MAX_LEVER_ARM_STD_M",
    "MAX_ROTATION_STD_RAD",
    "MIN_CORRELATION",
    "MIN_EXCITATION_RATIO",
    "MIN_RATE_RMS",
    "Calibration",
    "CalibrationError",
    "calibrate",
    "clock_prior_s",
    "procrustes_rotation",
]

#: Below this RMS of the (centred) Vicon body rate [rad/s] the motion is too weak.
MIN_RATE_RMS = 0.05
#: Below this ratio of the second to the first singular value of the Procrustes
#: cross-covariance, the rotation is about one axis only and R is not determined.
MIN_EXCITATION_RATIO = 0.02
#: Above this estimated 1-sigma rotation uncertainty [rad] the calibration is rejected.
MAX_ROTATION_STD_RAD = float(np.deg2rad(0.5))
#: Above this estimated 1-sigma lever-arm uncertainty [m] the lever arm is rejected.
MAX_LEVER_ARM_STD_M = 0.02
#: Below this peak correlation of the rate norms, IMU and Vicon do not match.
MIN_CORRELATION = 0.5
#: Gauss-Newton iterations of the time-offset refinement at most, and its tolerance [s].
MAX_OFFSET_ITERATIONS = 8
OFFSET_TOLERANCE_S = 1e-6
#: A clock drift estimate below this many standard deviations is not used (drift = 0).
DRIFT_SIGNIFICANCE = 3.0
#: A clock drift beyond this [ppm] is an error (crystals drift 10-50 ppm; no clock drifts so).
MAX_DRIFT_PPM = 500.0
#: Samples used at most by the time-offset refinement, and by the lever-arm fit (strided).
MAX_SEARCH_SAMPLES = 10_000
MAX_LEVER_ARM_SAMPLES = 20_000
#: Rates below this [rad/s] are left out of the angle residual (direction undefined).
MIN_RATE_FOR_ANGLE = 0.5
#: Contiguous IMU runs are split where consecutive stamps are further apart than this
#: multiple of the median period.
LOWPASS_RUN_GAP_FACTOR = 5.0
#: Times this close [s] to a Vicon spline boundary count as next to it (the rounding of an
#: absolute stamp minus an offset is below 2.4e-7 s).
_BOUNDARY_SLACK_S = 1e-6

_PASS_KNOWN = (
    "pass a known calibration instead, e.g. calibration=Calibration.from_known(R_HI, p_HI, "
    "time_offset_s) (or Calibration.identity())"
)


def procrustes_rotation(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Paper Eq. 1: ``argmin_R sum_i ||R A_i - B_i||^2`` over rotations, by SVD.

    ``M = sum_i B_i A_i^T = U S V^T`` and ``R = U diag(1, 1, det(U V^T)) V^T`` (the det fix
    keeps a proper rotation when the data would prefer a reflection).

    Args:
        A: (N,3) vectors (or (N,3,3) matrices) in the source frame.
        B: (N,3) vectors (or (N,3,3) matrices) in the target frame.

    Returns:
        ``(R, singular_values)``: the (3,3) rotation and the singular values of M.
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    M = np.einsum("n...i,n...j->ij", B, A)
    U, S, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt, S


@dataclass(frozen=True)
class _ImuData:
    topic: str
    t: np.ndarray  # stamps of the usable samples
    gyro: np.ndarray  # low-passed at the rotation cut-off
    gyro_pos: np.ndarray  # low-passed at the position cut-off
    acc: np.ndarray  # low-passed at the position cut-off
    gyro_dot: np.ndarray  # time derivative of gyro_pos


def calibrate(
    imu: ImuStream,
    vicon: ViconStream,
    *,
    gravity: float = DEFAULT_GRAVITY,
    estimate_lever_arm: bool = True,
    max_offset_s: float = 0.05,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    smoothing: Smoothing = CALIBRATION_SMOOTHING_HZ,
    estimate_drift: bool = True,
    vicon_spline: ViconSpline | None = None,
) -> Calibration:
    """Estimate clock offset and drift, rotation ``R_HI`` (Eq. 1) and lever arm ``p_HI``.

    Args:
        imu: A :class:`helmetposer_data.bag.ImuSamples` or any object with ``t`` (N,),
            ``gyro`` (N,3), ``acc`` (N,3) and optionally ``valid`` (N,) and ``topic``.
        vicon: A :class:`helmetposer_data.bag.ViconPoses` or any object with ``t``, ``p``,
            ``q_wxyz`` and optionally ``valid`` and ``topic``.
        gravity: Gravity magnitude [m/s^2] (``g_W = (0, 0, -gravity)``).
        estimate_lever_arm: Estimate ``p_HI`` (else zeros; the accelerometer bias is still
            fitted).
        max_offset_s: The time offset is searched in ``[-max_offset_s, max_offset_s]``
            around zero, or, when the bag's record stamps show that the IMU header stamps
            are on another clock (a coarse offset beyond ``max_offset_s``, see
            :func:`clock_prior_s`), around that coarse offset.
        max_gap_s: Vicon gaps longer than this are left out (see ``interpolate_vicon``).
        smoothing: Half-gain frequency [Hz] of the zero-phase low-pass applied to the Vicon
            data and, identically, to the IMU data: one value or ``(position_hz,
            rotation_hz)``; the gyro is filtered like the Vicon rotations for the rate
            alignment and like the positions (with the accelerometer) for the lever arm. None
            for no smoothing.
        estimate_drift: Estimate a linear clock drift of the IMU stamps against the Vicon
            clock jointly with the offset; kept only when significant (more than
            ``DRIFT_SIGNIFICANCE`` standard deviations), else zero.
        vicon_spline: ``fit_vicon(vicon, max_gap_s=max_gap_s, smoothing=smoothing)`` when
            the caller has it already (saves the fit); its cut-offs must be ``smoothing``'s.

    Returns:
        The :class:`Calibration`.

    Raises:
        CalibrationError: Too few samples, motion too weak for the rotation, time offset or
            lever arm, IMU and Vicon rates that do not correlate, or a clock drift beyond
            ``MAX_DRIFT_PPM``.
        InterpolationError: When the Vicon data cannot be interpolated.
    """
    if vicon_spline is not None and vicon_spline.smoothing != smoothing_cutoffs(smoothing):
        raise CalibrationError(
            f"vicon_spline was fitted with cut-offs {vicon_spline.smoothing} Hz but smoothing="
            f"{smoothing!r} was asked for; fit it with the same smoothing or pass None"
        )
    options = (gravity, estimate_lever_arm, max_offset_s, max_gap_s, smoothing, estimate_drift)
    prior = clock_prior_s(imu, vicon)
    if abs(prior) > max_offset_s:
        # The header stamps come from different clocks (e.g. a lidar's own clock): align them
        # coarsely through the bag's record stamps, then search +-max_offset_s around that.
        shifted = ImuArrays.of(imu, t=np.asarray(imu.t, dtype=np.float64) - prior)
        fine = _calibrate(shifted, vicon, *options, vicon_spline)
        return replace(
            fine,
            time_offset_s=fine.time_offset_s + prior,
            clock_reference_s=fine.clock_reference_s + prior,
            method=fine.method + f"+record-stamp-prior({prior:+.3f}s)",
        )
    return _calibrate(imu, vicon, *options, vicon_spline)


def clock_prior_s(imu: ImuStream, vicon: ViconStream) -> float:
    """Coarse IMU clock offset from the bag's record stamps; 0.0 when they are not known.

    Both streams are recorded by one ROS clock, so ``t_record - t`` differs between them by
    the IMU's clock offset (plus the difference of the transport delays, milliseconds):
    ``offset ~ median(vicon.t_record - vicon.t) - median(imu.t_record - imu.t)``.
    """
    imu_rec, vicon_rec = optional_array(imu, "t_record"), optional_array(vicon, "t_record")
    if imu_rec is None or vicon_rec is None or len(imu_rec) == 0 or len(vicon_rec) == 0:
        return 0.0
    imu_lag = np.median(np.asarray(imu_rec, np.float64) - np.asarray(imu.t, np.float64))
    vicon_lag = np.median(np.asarray(vicon_rec, np.float64) - np.asarray(vicon.t, np.float64))
    prior = float(vicon_lag - imu_lag)
    return prior if np.isfinite(prior) else 0.0


def _calibrate(
    imu: ImuStream,
    vicon: ViconStream,
    gravity: float,
    estimate_lever_arm: bool,
    max_offset_s: float,
    max_gap_s: float,
    smoothing: Smoothing,
    estimate_drift: bool,
    vicon_spline: ViconSpline | None,
) -> Calibration:
    position_hz, rotation_hz = smoothing_cutoffs(smoothing)
    data = _prepare_imu(imu, position_hz, rotation_hz)
    vicon_topic = topic_of(vicon, "<vicon>")
    where = f"IMU {data.topic} vs Vicon {vicon_topic}"
    spline = vicon_spline or fit_vicon(vicon, max_gap_s=max_gap_s, smoothing=smoothing)
    keep = _usable_for_offsets(spline, data.t, max_offset_s)
    if keep.sum() < 200:
        raise CalibrationError(
            f"{where}: only {int(keep.sum())} IMU samples overlap the Vicon data (need 200); "
            f"check that both topics cover the same time span, or {_PASS_KNOWN}"
        )
    t, gyro = data.t[keep], data.gyro[keep]
    _check_rotation_excitation(spline.body_rate(t[:: _stride(t.size)]), where)
    coarse, peak = _coarse_offset(spline, t, gyro, max_offset_s, where)
    clock = _refine_clock(spline, t, gyro, coarse, rotation_hz, max_offset_s, estimate_drift, where)
    rates = spline.body_rate(t - clock.offset - clock.drift * (t - clock.reference))
    R_HI, bias_gyro, rot = _rotation_from_rates(rates, gyro, rotation_hz, t, where)
    # The lever-arm terms sit in the specific force, so its gyro is filtered like the positions.
    sel = np.flatnonzero(keep)[:: _stride(t.size, MAX_LEVER_ARM_SAMPLES)]
    t_sel = data.t[sel]
    track = spline.evaluate(t_sel - clock.offset - clock.drift * (t_sel - clock.reference))
    omega_H = (data.gyro_pos[sel] - bias_gyro) @ R_HI.T
    alpha_H = data.gyro_dot[sel] @ R_HI.T
    p_HI, bias_acc, acc_rms, lever_std = _lever_arm(
        track,
        data.acc[sel],
        omega_H,
        alpha_H,
        R_HI,
        gravity,
        estimate_lever_arm,
        position_hz,
        t,
        where,
    )
    method = "xcorr+procrustes-rates" + ("+lever-arm-lsq" if estimate_lever_arm else "")
    if clock.drift:
        method += "+clock-drift"
    return Calibration(
        R_HI=R_HI,
        p_HI=p_HI,
        time_offset_s=clock.offset,
        rotation_residual_rad=rot["angle_rms"],
        quality=rot["quality"],
        n_samples=int(t.size),
        method=method,
        bias_gyro=bias_gyro,
        bias_acc=bias_acc,
        rate_residual_rms=rot["rate_rms"],
        acc_residual_rms=acc_rms,
        rotation_std_rad=rot["std"],
        lever_arm_std_m=lever_std,
        time_offset_std_s=clock.offset_std,
        correlation_peak=peak,
        excitation_ratio=rot["excitation"],
        gravity=float(gravity),
        clock_drift_ppm=1e6 * clock.drift,
        clock_reference_s=clock.reference,
        clock_drift_std_ppm=1e6 * clock.drift_std,
        clock_drift_estimate_ppm=1e6 * clock.drift_estimate,
    )


def _prepare_imu(imu: ImuStream, position_hz: float | None, rotation_hz: float | None) -> _ImuData:
    """Usable IMU samples (valid, finite), gyro and acc low-passed per contiguous run."""
    topic = topic_of(imu, "<imu>")
    t = np.asarray(imu.t, dtype=np.float64).reshape(-1)
    gyro = np.asarray(imu.gyro, dtype=np.float64)
    acc = np.asarray(imu.acc, dtype=np.float64)
    if gyro.shape != (t.size, 3) or acc.shape != (t.size, 3):
        raise CalibrationError(
            f"IMU {topic}: shapes t {t.shape}, gyro {gyro.shape}, acc {acc.shape} do not match"
        )
    given = optional_array(imu, "valid")
    valid = np.ones(t.size, bool) if given is None else given.astype(bool)
    ok = valid & np.isfinite(t) & np.all(np.isfinite(gyro), 1) & np.all(np.isfinite(acc), 1)
    t, gyro, acc = t[ok], gyro[ok], acc[ok]
    if t.size < 200:
        raise CalibrationError(f"IMU {topic}: only {t.size} valid samples (need 200)")
    if np.any(np.diff(t) <= 0):
        raise CalibrationError(
            f"IMU {topic}: stamps are not strictly increasing; sort and deduplicate them "
            "(bag.read_imu does)"
        )
    value, derivative = _lowpass_runs(t, gyro, acc, position_hz, rotation_hz)
    return _ImuData(topic, t, value[:, 6:], value[:, :3], value[:, 3:6], derivative)


def _lowpass_runs(
    t: np.ndarray,
    gyro: np.ndarray,
    acc: np.ndarray,
    position_hz: float | None,
    rotation_hz: float | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Zero-phase low-pass per run between IMU dropouts, and the gyro's derivative.

    Returns the filtered values at the stamps, columns gyro and acc at the position cut-off
    (the lever arm), gyro at the rotation cut-off, and the time derivative of the first three
    (the gyro at the position cut-off). Each run is put on an even grid once
    (:func:`~helmetposer_data.groundtruth.interpolation.to_even_grid`, the six measured columns) and
    filtered there, as :func:`~groundtruth.interpolation.lowpass` does column by column.
    """
    y = np.concatenate([gyro, acc], axis=1)
    dt = np.diff(t)
    breaks = np.flatnonzero(dt > LOWPASS_RUN_GAP_FACTOR * np.median(dt)) + 1
    value = np.concatenate([y, gyro], axis=1)
    derivative = np.zeros((t.size, 3))
    for lo, hi in zip(np.r_[0, breaks], np.r_[breaks, t.size], strict=True):
        if hi - lo < 16:
            continue
        run = t[lo:hi]
        grid, on_grid = (
            (run, y[lo:hi]) if not (position_hz or rotation_hz) else to_even_grid(run, y[lo:hi])
        )
        filtered = np.concatenate(
            [
                filter_even(grid, on_grid, position_hz),
                filter_even(grid, on_grid[:, :3], rotation_hz),
            ],
            axis=1,
        )
        if grid is run:  # evenly spaced: the filtered samples are the values at the stamps
            value[lo:hi] = filtered
            derivative[lo:hi] = _derivative_at_knots(cubic_spline(grid, filtered[:, :3]))
        else:
            spline = cubic_spline(grid, filtered)
            value[lo:hi] = spline(run)
            first = PPoly.construct_fast(spline.c[..., :3], spline.x)  # the gyro columns
            derivative[lo:hi] = first(run, 1)
    return value, derivative


def _derivative_at_knots(spline: PPoly) -> np.ndarray:
    """``spline(spline.x, 1)`` of a cubic, without the evaluation.

    At a knot that starts a piece the derivative is the piece's linear coefficient
    (``PPoly`` evaluates ``c2 + 0 * ...`` there: the same number, ``+ 0.0`` making a -0.0
    a 0.0 as it does); the last knot ends the last piece and is evaluated.
    """
    out = np.empty((spline.x.shape[0], *spline.c.shape[2:]))
    np.add(spline.c[2], 0.0, out=out[:-1])
    out[-1:] = spline(spline.x[-1:], 1)
    return out


def _usable_for_offsets(spline: ViconSpline, t: np.ndarray, max_offset_s: float) -> np.ndarray:
    """IMU samples whose Vicon time is valid for every offset in the search range.

    The offsets are tried every half Vicon period, but only near the spline's boundaries
    (segment ends, gap margins): elsewhere validity is the same for all of them.
    """
    step = 0.5 * spline.period_s
    offsets = [min(d, max_offset_s) for d in np.arange(-max_offset_s, max_offset_s + step, step)]
    keep = spline.valid_at(t - offsets[0])
    near = spline.boundary_distance(t) <= max_offset_s + _BOUNDARY_SLACK_S
    t_near, keep_near = t[near], keep[near]
    for d in offsets[1:]:
        keep_near &= spline.valid_at(t_near - d)
    keep[near] = keep_near
    return keep


def _stride(n: int, limit: int = MAX_SEARCH_SAMPLES) -> int:
    return max(1, int(np.ceil(n / limit)))


def _coarse_offset(
    spline: ViconSpline, t: np.ndarray, gyro: np.ndarray, max_offset_s: float, where: str
) -> tuple[float, float]:
    """Offset maximising the correlation of the rate norms (lags of one grid step + parabola).

    Both norms live on one even grid (step: the IMU period), so a candidate offset of ``j``
    steps is a shift of the Vicon array by ``j``: one Vicon evaluation for all candidates.
    """
    step = float(np.median(np.diff(t)))
    lags = int(np.ceil(max_offset_s / step))
    grid = np.arange(t[0], t[-1], step)
    gyro_norm = np.interp(grid, t, np.linalg.norm(gyro, axis=1))
    extended = np.arange(-lags, grid.size + lags) * step + t[0]
    rate_norm = np.linalg.norm(spline.body_rate(extended), axis=1)
    # Row i holds the Vicon norms for offset (i - lags) * step: Vicon time = stamp - offset,
    # so a positive offset reads the Vicon array that many samples earlier.
    windows = np.lib.stride_tricks.sliding_window_view(rate_norm, grid.size)[::-1]
    corr = _masked_correlation(gyro_norm, windows)
    k = int(np.argmax(corr))
    peak = float(corr[k])
    if peak < MIN_CORRELATION:
        raise CalibrationError(
            f"{where}: the angular-rate norms do not correlate (peak r={peak:.2f} < "
            f"{MIN_CORRELATION}): wrong IMU/Vicon pairing, too little rotation, or a clock "
            f"offset beyond max_offset_s={max_offset_s}; {_PASS_KNOWN}"
        )
    if k in (0, corr.size - 1):
        raise CalibrationError(
            f"{where}: the time offset lies at the search limit "
            f"({(k - lags) * step * 1e3:+.1f} ms); raise max_offset_s"
        )
    y0, y1, y2 = corr[k - 1 : k + 2]
    denom = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / denom if denom < 0 else 0.0
    return float((k - lags + shift) * step), peak


def _masked_correlation(g: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Pearson correlation of ``g`` with each row of ``windows`` over the rows' finite entries."""
    ok = np.isfinite(windows)
    w = np.where(ok, windows, 0.0)
    gm = np.where(ok, g[None, :], 0.0)
    n = ok.sum(axis=1)
    n_safe = np.maximum(n, 1)
    sg, sw = gm.sum(axis=1), w.sum(axis=1)
    cov = np.einsum("ij,ij->i", gm, w) - sg * sw / n_safe
    var_g = np.einsum("ij,ij->i", gm, gm) - sg**2 / n_safe
    var_w = np.einsum("ij,ij->i", w, w) - sw**2 / n_safe
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.sqrt(var_g * var_w)
    return np.where((n >= 100) & np.isfinite(corr), corr, -1.0)


def _centred_procrustes(rates: np.ndarray, gyro: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R_IH and gyro bias from Eq. 1 on centred rate vectors."""
    R_IH, _ = procrustes_rotation(rates - rates.mean(axis=0), gyro - gyro.mean(axis=0))
    return R_IH, gyro.mean(axis=0) - R_IH @ rates.mean(axis=0)


@dataclass(frozen=True)
class _ClockFit:
    offset: float  # at the reference stamp [s]
    drift: float  # ds/ds, 0 when not significant
    reference: float  # IMU stamp where ``offset`` holds [s]
    offset_std: float
    drift_std: float
    drift_estimate: float  # the drift before the significance test


def _clock_normal_equations(
    spline: ViconSpline,
    ts: np.ndarray,
    gs: np.ndarray,
    offset: float,
    drift: float,
    tau: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Gauss-Newton system (2x2 H, gradient, rss) of the rate alignment at (offset, drift)."""
    omega, jacobian = spline.rates(ts - offset - drift * tau)
    R_IH, bias = _centred_procrustes(omega, gs)
    residual = (gs - bias) @ R_IH - omega
    jj = np.einsum("ij,ij->i", jacobian, jacobian)
    jr = np.einsum("ij,ij->i", jacobian, residual)
    H = np.array([[jj.sum(), (jj * tau).sum()], [(jj * tau).sum(), (jj * tau * tau).sum()]])
    return H, np.array([jr.sum(), (jr * tau).sum()]), float(np.sum(residual * residual))


def _refine_clock(
    spline: ViconSpline,
    t: np.ndarray,
    gyro: np.ndarray,
    coarse: float,
    smoothing: float | None,
    max_offset_s: float,
    estimate_drift: bool,
    where: str,
) -> _ClockFit:
    """Gauss-Newton on offset (and drift) of the rate alignment, R and bias re-solved each step.

    Vicon time = stamp - offset - drift (stamp - reference). Residual ``r_i = R_HI (gyro_i - b)
    - omega_H(t_i')`` has ``dr/d offset = alpha_H(t_i')`` (the body angular acceleration) and
    ``dr/d drift = alpha_H(t_i') (t_i - reference)``, so each step costs one Vicon evaluation.
    A drift smaller than ``DRIFT_SIGNIFICANCE`` standard deviations is set to zero and the
    offset refitted alone.
    """
    s = _stride(t.size)
    ts, gs = t[::s], gyro[::s]
    reference = float(ts.mean())
    tau = ts - reference
    x = np.array([coarse, 0.0])
    free = [0, 1] if estimate_drift else [0]
    H = np.eye(2)
    rss = float("nan")
    drift_estimate = 0.0
    for attempt in range(2):
        for _ in range(MAX_OFFSET_ITERATIONS):
            H, grad, rss = _clock_normal_equations(spline, ts, gs, x[0], x[1], tau)
            step = np.zeros(2)
            step[free] = -np.linalg.solve(H[np.ix_(free, free)], grad[free])
            x += step
            _check_clock(x, max_offset_s, where)
            if abs(step[0]) < OFFSET_TOLERANCE_S and abs(step[1] * tau.max()) < OFFSET_TOLERANCE_S:
                break
        cov = _clock_covariance(H, free, rss, ts, smoothing)
        if attempt == 1 or len(free) == 1:
            break
        drift_estimate = float(x[1])
        if abs(x[1]) >= DRIFT_SIGNIFICANCE * np.sqrt(cov[1, 1]):
            break
        x[1], free = 0.0, [0]  # not supported by the data: no drift, offset alone
    drift_cov = _clock_covariance(H, [0, 1], rss, ts, smoothing) if estimate_drift else cov
    return _ClockFit(
        offset=float(x[0]),
        drift=float(x[1]),
        reference=reference,
        offset_std=float(np.sqrt(cov[0, 0])),
        drift_std=float(np.sqrt(drift_cov[1, 1])) if estimate_drift else float("nan"),
        drift_estimate=drift_estimate if estimate_drift else 0.0,
    )


def _clock_covariance(
    H: np.ndarray, free: list[int], rss: float, ts: np.ndarray, smoothing: float | None
) -> np.ndarray:
    """Covariance of the free clock parameters (zeros elsewhere), inflated for the low-pass."""
    sigma2 = rss / max(1, 3 * ts.size - 6 - len(free))
    cov = np.zeros((2, 2))
    cov[np.ix_(free, free)] = np.linalg.inv(H[np.ix_(free, free)]) * sigma2
    return cov * _inflation(ts.size, ts, smoothing)


def _check_clock(x: np.ndarray, max_offset_s: float, where: str) -> None:
    if abs(x[1]) * 1e6 > MAX_DRIFT_PPM:
        raise CalibrationError(
            f"{where}: the IMU clock drifts {x[1] * 1e6:+.0f} ppm against the Vicon clock "
            f"(more than {MAX_DRIFT_PPM:.0f} ppm): the stamps are not on a running clock "
            "(wrong stamp source, or a rate given in the wrong unit); check the IMU header "
            f"stamps, or {_PASS_KNOWN}"
        )
    if abs(x[0]) > max_offset_s:
        raise CalibrationError(
            f"{where}: the time offset left the search range ({x[0] * 1e3:+.1f} ms); "
            "raise max_offset_s"
        )


def _inflation(n_used: int, t: np.ndarray, smoothing: float | None) -> float:
    """Variance inflation for ``n_used`` samples of noise low-passed to ``smoothing`` Hz.

    Low-passed noise has about ``2 * bandwidth * duration`` independent values; least-squares
    variances computed as if the ``n_used`` samples were independent are scaled up by the ratio.
    """
    duration = float(t[-1] - t[0])
    rate = (t.size - 1) / duration
    bandwidth = rate / 2 if smoothing is None else min(rate / 2, float(smoothing))
    return max(1.0, n_used / max(1.0, 2.0 * bandwidth * duration))


def _check_rotation_excitation(rates: np.ndarray, where: str) -> float:
    """RMS of the centred Vicon body rate; raises when the head hardly rotates."""
    ok = np.all(np.isfinite(rates), axis=1)
    centred = rates[ok] - rates[ok].mean(axis=0)
    rate_rms = float(np.sqrt(np.mean(np.sum(centred * centred, axis=1))))
    if not rate_rms >= MIN_RATE_RMS:
        raise CalibrationError(
            f"{where}: too little rotation to calibrate (RMS Vicon body rate "
            f"{rate_rms:.3f} rad/s < {MIN_RATE_RMS}); record head turns about all axes, or "
            f"{_PASS_KNOWN}"
        )
    return rate_rms


def _rotation_from_rates(
    rates: np.ndarray,
    gyro: np.ndarray,
    smoothing: float | None,
    t: np.ndarray,
    where: str,
) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Eq. 1 on centred rate vectors: R_IH, then R_HI, bias and quality figures."""
    _check_rotation_excitation(rates, where)
    a = rates - rates.mean(axis=0)
    b = gyro - gyro.mean(axis=0)
    R_IH, S = procrustes_rotation(a, b)
    excitation = float(S[1] / S[0])
    if excitation < MIN_EXCITATION_RATIO:
        raise CalibrationError(
            f"{where}: the rotation is about one axis only (Procrustes singular values "
            f"{S[0]:.3g}, {S[1]:.3g}, {S[2]:.3g}; ratio {excitation:.4f} < "
            f"{MIN_EXCITATION_RATIO}): R_HI is not determined; record head turns about "
            f"several axes, or {_PASS_KNOWN}"
        )
    R_HI = R_IH.T
    bias = gyro.mean(axis=0) - R_IH @ rates.mean(axis=0)
    u = (gyro - bias) @ R_IH  # rows: R_HI (gyro - b), helmet frame
    residual = u - rates
    rss = float(np.sum(residual**2))
    sigma2 = rss / max(1, 3 * t.size - 6)
    info = np.einsum("ni,ni->", a, a) * np.eye(3) - np.einsum("ni,nj->ij", a, a)
    inflation = _inflation(t.size, t, smoothing)
    cov = np.linalg.inv(info) * sigma2 * inflation
    std = float(np.sqrt(np.max(np.linalg.eigvalsh(cov))))
    if std > MAX_ROTATION_STD_RAD:
        raise CalibrationError(
            f"{where}: the rotation is poorly determined (1-sigma {np.rad2deg(std):.2f} deg > "
            f"{np.rad2deg(MAX_ROTATION_STD_RAD):.2f} deg); record more varied head motion, or "
            f"{_PASS_KNOWN}"
        )
    fast = np.linalg.norm(rates, axis=1) > MIN_RATE_FOR_ANGLE
    angle = float("nan")
    if fast.sum() >= 10:
        cos = np.einsum("ni,ni->n", u[fast], rates[fast]) / (
            np.linalg.norm(u[fast], axis=1) * np.linalg.norm(rates[fast], axis=1)
        )
        angle = float(np.sqrt(np.mean(np.arccos(np.clip(cos, -1.0, 1.0)) ** 2)))
    figures = {
        "quality": float(np.clip(1.0 - rss / np.sum(a * a), 0.0, 1.0)),
        "rate_rms": float(np.sqrt(rss / residual.size)),
        "std": std,
        "excitation": excitation,
        "angle_rms": angle,
    }
    return R_HI, bias, figures


def _skew_products(omega: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """(N,3,3) matrices ``[alpha]x + [omega]x^2`` (the lever-arm regressor)."""
    omega_x = so3.skew(omega)
    return np.asarray(so3.skew(alpha) + omega_x @ omega_x)


def _lever_arm(
    track: PoseTrack,
    acc: np.ndarray,
    omega_H: np.ndarray,
    alpha_H: np.ndarray,
    R_HI: np.ndarray,
    gravity: float,
    estimate: bool,
    smoothing: float | None,
    t: np.ndarray,
    where: str,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Least squares for (p_HI, R_HI b_a) from the specific force; p_HI = 0 when not estimated."""
    R_WH = so3.quat_to_matrix(track.q_wxyz)
    g_W = np.array([0.0, 0.0, -gravity])
    # y = R_HI f - R_WH^T (a_WH - g_W) = ([alpha]x + [omega]x^2) p + R_HI b_a
    y = acc @ R_HI.T - np.einsum("nji,nj->ni", R_WH, track.a - g_W)
    n = y.shape[0]
    if estimate:
        A = np.concatenate([_skew_products(omega_H, alpha_H), np.tile(np.eye(3), (n, 1, 1))], 2)
    else:
        A = np.tile(np.eye(3), (n, 1, 1))
    A2, y2 = A.reshape(3 * n, -1), y.reshape(3 * n)
    normal = A2.T @ A2
    x = np.linalg.solve(normal, A2.T @ y2)
    residual = y2 - A2 @ x
    rms = float(np.sqrt(np.mean(residual**2)))
    if not estimate:
        return np.zeros(3), R_HI.T @ x, rms, float("nan")
    sigma2 = float(residual @ residual) / max(1, 3 * n - 6)
    inflation = _inflation(n, t, smoothing)
    cov = np.linalg.inv(normal) * sigma2 * inflation
    std = float(np.sqrt(np.max(np.diag(cov)[:3])))
    if not std <= MAX_LEVER_ARM_STD_M:
        raise CalibrationError(
            f"{where}: the lever arm is poorly determined (1-sigma {std * 100:.1f} cm > "
            f"{MAX_LEVER_ARM_STD_M * 100:.0f} cm): too little angular rate / acceleration; pass "
            f"estimate_lever_arm=False (p_HI = 0), or {_PASS_KNOWN}"
        )
    return x[:3], R_HI.T @ x[3:], rms, std
