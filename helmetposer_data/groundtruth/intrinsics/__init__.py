"""Device intrinsics of an IMU (scale and cross-axis errors) from its Vicon ground truth.

Model, per IMU and sensor (gyroscope or accelerometer)::

    gyro = M_g w_I + b_g(t) + n        acc = M_a f_I + b_a(t) + n        M = I + E

``w_I`` and ``f_I = R_WI^T (a_WI - g_W)`` are the true angular rate and specific force in the
IMU frame (the pipeline's pose track moved to the IMU frame; :func:`truth_from_track`), ``E``
holds the scale errors (diagonal) and the cross-axis errors (off-diagonal), and ``b(t)`` is
a slowly varying bias, modelled as constant per *segment* (:data:`DEFAULT_SEGMENT_S`: 4 s
for the gyroscope, 2 s for the accelerometer, or the caller's ``window_index``) and solved
jointly with ``E``.

Method (:func:`estimate_intrinsics`), measured on the synthetic twin with a Vicon-derived
truth (``benchmarks/bench_intrinsics.py --accuracy``):

1. The same zero-phase low-pass (:data:`DEFAULT_LOWPASS_HZ`, Butterworth order 4 run forward
   and backward) is applied to the measurement and to the truth, and both are integrated
   :data:`DEFAULT_INTEGRATION_ORDER` times from the start of each segment. Both are linear
   operators applied to both sides, so the model holds exactly afterwards (the bias becomes
   a polynomial in time per segment, solved as nuisance). They matter: a Vicon-derived rate
   is the derivative of a pose, so its noise grows with frequency (0.01 rad/s and 0.3 m/s^2
   RMS on the twin) and the smoothed truth lacks the motion above its cut-off (running).
   The low-pass keeps the band where the truth is faithful, the integration whitens the
   derivative noise.
2. The truth is regressed on the measurement (``truth = M^-1 (meas - b)``): the noisier side
   is the response, where least squares tolerates noise. The opposite regression
   (measurement on truth, the textbook form, on the raw rates) attenuates ``E`` by the
   truth's noise: its worst element is off by 3-5 % (gyroscope) and 5-56 %
   (accelerometer) on the twin.
3. The per-segment nuisance is eliminated exactly (Frisch-Waugh-Lovell: weighted per-segment
   polynomial projection, O(N)), leaving a 3-unknown weighted least-squares problem per
   axis. Iteratively re-weighted least squares with Tukey's biweight (or Huber) on the
   per-sample residual distance, started from ``E = 0``, removes Vicon outliers (marker
   jumps, orientation glitches).
4. Standard errors are the delete-one-block jackknife (blocks of :data:`JACKKNIFE_BLOCK_S`
   of consecutive segments, exact for the linear fit with the final weights, each block with
   its own leverage), since integrated and low-passed residuals are correlated over a gait
   cycle or a head turn, times the Student-t factor of each parameter's effective degrees
   of freedom (``_solver.effective_dof``: fewer than the blocks where a few of them carry
   the excitation); they are marginal over the bias and the shared parameters (solved
   jointly). On 20 twin recordings of 120 s, 0.93-1.00 of the excited elements lie within
   2 SE of the truth per IMU, sensor and element class (``bench_intrinsics.py
   --coverage``, docs/GROUNDTRUTH.md).

Accuracy on the twin (300 s recordings, walk / run / stairs, 4 seeds each): worst element
0.04-0.08 % (gyroscope) and 0.07-0.15 % (accelerometer); the standard errors are honest
(RMS z-score 0.8-1.4) except for the running accelerometer (2.4: its sharp specific-force
peaks lie beyond the smoothed truth's band, leaving a bias of about 0.05 %). Not modelled:
a gyroscope g-sensitivity (0.1 deg/s/g adds up to 0.03 %) and a temperature-dependent
sensitivity (the estimate is then the excitation-weighted mean over the recording).

Observability: an element ``E_ij`` is *excited* when its standard error is at most
``hold_standard_error`` (:data:`HOLD_STANDARD_ERROR`: a third of the 1-2 % a consumer
MEMS cross-axis error may have) in both the regression of truth on measurement and that
of measurement on truth, the latter catching a column that varies only by noise (the
accelerometer z axis of an upright head sees only gravity, whose scale is then confounded
with the z bias). Elements that are not excited are *held* at 0, removed one at a time, the
worst first, and reported (``excited`` False, ``standard_error`` inf).

The antisymmetric part of E: a small rotation of the IMU axes, ``E = S + [theta]x`` with
``S`` symmetric, is indistinguishable from an error of the mounting rotation ``R_HI``. The
estimate keeps the general 3x3 (it is what maps the measurement onto the truth frame in use,
so :func:`correct` uses all of it) and reports the split: :attr:`IntrinsicsEstimate.symmetric`
(scale and symmetric cross-axis: the device's intrinsics) and
:attr:`IntrinsicsEstimate.absorbed_rotation_rad` (``theta``, absorbed by ``R_HI``). For the
gyroscope, whose rates calibrate ``R_HI`` (``calibration.calibrate``), ``theta`` is close
to 0 by construction; for the accelerometer it is the accelerometer-to-gyroscope
misalignment plus the error of ``R_HI``. Because ``R_HI`` is estimated per recording,
``theta`` is a property of a recording's calibration. In the gyro frame (``R_HI`` turned
by the gyro's ``theta``, the same for every recording of a device) the accelerometer's
``theta`` is its misalignment to the gyroscope, a device property: :func:`combine_recordings`
pools in that frame and :func:`device_correction` turns the device's whole E into a
recording's frame by that recording's gyro ``theta``.

Shared truth parameters (``truth_jacobian``): parameters the truth was built with can be
solved jointly with E, exactly (the nuisance is eliminated from their columns as from the
measurement's), e.g. the lever arm (:func:`lever_arm_jacobian`) and the world tilt
(:func:`tilt_jacobian`): an error of the lever arm leaks into the accelerometer's E (a 16
mm error, what the calibration's own fit makes beside 2 % cross-axis errors, moves it by
0.4 %; solved jointly, the lever arm comes out within 1 mm and E within 0.1 %).

Pipeline hook (``GroundTruthConfig(intrinsics="estimate")``): ``compute_ground_truth``
calls :func:`estimate_recording` (both sensors, the accelerometer with the lever arm and the
tilt) after the calibration, moves an estimated calibration's lever arm by the correction
and turns its ``R_HI`` by the gyroscope's absorbed rotation (so that the gyro's E is
symmetric: one IMU frame for every recording), reports the estimates, and with
``corrected_labels=True`` solves labels on the measurements corrected with
:meth:`RecordingIntrinsics.correction` (the device's values from ``prepare``'s
:func:`combine_recordings` when given). ``prepare`` pools the recordings of each device.

Example:
    >>> import numpy as np
    >>> t = np.arange(0.0, 60.0, 0.005)
    >>> w = np.stack([np.sin(2.1 * t), np.sin(2.9 * t + 1), np.sin(1.7 * t + 2)], axis=1)
    >>> E = np.diag([0.004, -0.003, 0.002])
    >>> fit = estimate_intrinsics(t, w @ (np.eye(3) + E).T + 0.01, w, sensor="gyro")
    >>> bool(np.allclose(fit.E, E, atol=1e-6)), fit.excited.all().item()
    (True, True)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from helmetposer_data.groundtruth.intrinsics._model import (
    DEFAULT_INTEGRATION_ORDER,
    DEFAULT_LOWPASS_HZ,
    DEFAULT_SEGMENT_S,
    HOLD_STANDARD_ERROR,
    JACKKNIFE_BLOCK_S,
    LOSSES,
    MIN_JACKKNIFE_BLOCKS,
    OUTLIER_WEIGHT,
    SENSORS,
    IntrinsicsError,
    IntrinsicsEstimate,
    IntrinsicsReport,
    Loss,
    NotExcitedError,
    RegressionSystem,
    Sensor,
    TrackLike,
    standard_error_of,
)
from helmetposer_data.groundtruth.intrinsics._pooling import (
    DEFAULT_TAU_METHOD,
    TAU_METHODS,
    Pooled,
    TauMethod,
    random_effects,
)
from helmetposer_data.groundtruth.intrinsics._recording import (
    DeviceIntrinsics,
    RecordingIntrinsics,
    combine_recordings,
    device_correction,
    estimate_recording,
)
from helmetposer_data.groundtruth.intrinsics._solver import residual_rms, robust_fit, to_intrinsics
from helmetposer_data.groundtruth.intrinsics._system import build_system, segment_index
from helmetposer_data.groundtruth.intrinsics._truth import (
    gravity_vector,
    lever_arm_jacobian,
    tilt_jacobian,
    truth_from_track,
)

__all__ = [
    "DEFAULT_INTEGRATION_ORDER",
    "DEFAULT_LOWPASS_HZ",
    "DEFAULT_SEGMENT_S",
    "DEFAULT_TAU_METHOD",
    "HOLD_STANDARD_ERROR",
    "LOSSES",
    "OUTLIER_WEIGHT",
    "SENSORS",
    "TAU_METHODS",
    "DeviceIntrinsics",
    "IntrinsicsError",
    "IntrinsicsEstimate",
    "IntrinsicsReport",
    "Loss",
    "NotExcitedError",
    "Pooled",
    "RecordingIntrinsics",
    "RegressionSystem",
    "Sensor",
    "TauMethod",
    "TrackLike",
    "build_system",
    "combine_device",
    "combine_recordings",
    "correct",
    "device_correction",
    "estimate_intrinsics",
    "estimate_recording",
    "gravity_vector",
    "lever_arm_jacobian",
    "random_effects",
    "segment_index",
    "tilt_jacobian",
    "truth_from_track",
]


def correct(meas: np.ndarray, E: np.ndarray | IntrinsicsEstimate) -> np.ndarray:
    """Remove intrinsics from measurements: ``M^-1 meas`` per sample, ``M = I + E``.

    The bias is not removed: ``M^-1 (M x + b) = x + M^-1 b``, so the additive bias a label
    of the corrected measurements carries is ``M^-1 b`` (within ``|E| |b|`` of ``b``).

    Args:
        meas: (N,3) measurements (rates or specific forces).
        E: (3,3) intrinsics, or an :class:`IntrinsicsEstimate`.

    Returns:
        (N,3) corrected measurements.

    Raises:
        IntrinsicsError: Wrong shapes or a singular ``I + E``.
    """
    E = E.E if isinstance(E, IntrinsicsEstimate) else np.asarray(E, dtype=np.float64)
    meas = np.asarray(meas, dtype=np.float64)
    if E.shape != (3, 3) or meas.shape[-1:] != (3,):
        raise IntrinsicsError(f"correct needs (N,3) measurements and a (3,3) E, got {meas.shape}")
    M = np.eye(3) + E
    if not np.isfinite(M).all() or abs(np.linalg.det(M)) < 1e-6:
        raise IntrinsicsError(f"I + E is singular or not finite ({E.tolist()}); check the estimate")
    return np.asarray(np.linalg.solve(M, meas.reshape(-1, 3).T).T.reshape(meas.shape))


def estimate_intrinsics(
    t: np.ndarray,
    meas: np.ndarray,
    truth: np.ndarray,
    window_index: np.ndarray | None = None,
    *,
    sensor: Sensor,
    valid: np.ndarray | None = None,
    lowpass_hz: float | None = DEFAULT_LOWPASS_HZ,
    integration_order: int = DEFAULT_INTEGRATION_ORDER,
    loss: Loss = "tukey",
    hold_standard_error: float = HOLD_STANDARD_ERROR,
    truth_jacobian: np.ndarray | None = None,
    meas_lowpass_hz: float | None = None,
    jackknife_block_s: float = JACKKNIFE_BLOCK_S,
    label: str = "",
) -> IntrinsicsEstimate:
    """Estimate one sensor's 3x3 intrinsics E from its measurements and the true values.

    See the module docstring for the model and the method.

    Args:
        t: (N,) increasing sample times [s] (on the truth's clock).
        meas: (N,3) measurements (rad/s for the gyroscope, m/s^2 for the accelerometer).
        truth: (N,3) true angular rate or specific force in the IMU frame (NaN where unknown).
        window_index: (N,) bias segment of each sample, -1 to leave a sample out; default
            :func:`segment_index` with the sensor's :data:`DEFAULT_SEGMENT_S`.
        sensor: ``"gyro"`` or ``"accel"``.
        valid: (N,) samples to use (default: all finite ones).
        lowpass_hz: Low-pass applied to measurement and truth alike [Hz]; None: none.
        integration_order: Integrations applied to both sides (0, 1 or 2).
        loss: ``"tukey"`` (default), ``"huber"`` or ``"none"`` (plain least squares).
        hold_standard_error: Elements with a larger standard error are held at 0.
        truth_jacobian: (N,3,m) derivative of ``truth`` with respect to ``m`` parameters
            the truth was built with (:func:`lever_arm_jacobian`, :func:`tilt_jacobian`),
            estimated jointly with E (``truth + J delta`` fits): an error of those
            parameters would otherwise leak into E. None: the truth is taken as exact.
        meas_lowpass_hz: The smoothing the truth already had, applied to the measurement
            first (a Vicon fit's cut-off: its attenuation in the fit's band, 0.4 % at 3 Hz
            for a 6 Hz cut-off, would otherwise bias the scale factors); None: none.
        jackknife_block_s: Length of the jackknife's blocks of consecutive segments [s]
            (:data:`JACKKNIFE_BLOCK_S`; shortened so that there are at least
            :data:`MIN_JACKKNIFE_BLOCKS`).
        label: Name of the data (e.g. ``"A_w/livox"``) for messages and reports.

    Returns:
        The :class:`IntrinsicsEstimate` (``truth_correction``: ``delta``).

    Raises:
        IntrinsicsError: Bad inputs or too little data.
        NotExcitedError: No element excited at all (an :class:`IntrinsicsError`).
    """
    if sensor not in SENSORS:
        raise IntrinsicsError(f"sensor must be one of {SENSORS}, not {sensor!r}")
    if loss not in LOSSES:
        raise IntrinsicsError(f"loss must be one of {LOSSES}, not {loss!r}")
    if not hold_standard_error > 0:
        raise IntrinsicsError(f"hold_standard_error must be > 0, not {hold_standard_error}")
    name = label or sensor
    system = build_system(
        t,
        meas,
        truth,
        window_index,
        valid=valid,
        segment_s=DEFAULT_SEGMENT_S[sensor],
        lowpass_hz=lowpass_hz,
        integration_order=integration_order,
        truth_jacobian=truth_jacobian,
        meas_lowpass_hz=meas_lowpass_hz,
        label=name,
    )
    blocks = _block_segments(t, system, jackknife_block_s)
    fit = robust_fit(system, loss, hold_standard_error, blocks)
    E, cov = to_intrinsics(fit.D, fit.cov_d, fit.free)
    if not fit.free.any():
        raise NotExcitedError(
            f"{name}: no {sensor} intrinsic element is excited (standard errors above "
            f"{hold_standard_error:g}): the recording has too little motion, or outliers "
            "dominate the residuals (check the truth for Vicon jumps; use loss='tukey'); "
            "combine several recordings or use a device estimate",
            n_samples=int(system.sample.size),
            n_segments=system.n_segments,
        )
    inlier = fit.weights >= OUTLIER_WEIGHT
    truth_filtered = system.truth_filtered
    if system.jacobian_filtered is not None:
        truth_filtered = truth_filtered + system.jacobian_filtered @ fit.delta
    residual = truth_filtered - system.meas_filtered
    return IntrinsicsEstimate(
        sensor=sensor,
        E=E,
        standard_error=standard_error_of(cov, fit.free),
        excited=fit.free.reshape(3, 3).copy(),
        covariance=cov,
        residual_rms=residual_rms(
            truth_filtered - correct(system.meas_filtered, E), system, inlier
        ),
        residual_rms_uncorrected=residual_rms(residual, system, inlier),
        n_samples=int(system.sample.size),
        n_segments=system.n_segments,
        n_outliers=int(np.count_nonzero(fit.weights < OUTLIER_WEIGHT)),
        label=label,
        truth_correction=fit.delta.copy(),
        truth_correction_std=np.sqrt(np.clip(np.diag(fit.cov_delta), 0, None)),
    )


def _block_segments(t: np.ndarray, system: RegressionSystem, block_s: float) -> int:
    """Segments per jackknife block: ``block_s`` over the median segment duration."""
    if not block_s > 0:
        raise IntrinsicsError(f"jackknife_block_s must be > 0 s, not {block_s}")
    times = np.asarray(t, dtype=np.float64)[system.sample]
    start, stop = system.segment_start[:-1], system.segment_start[1:] - 1
    duration = float(np.median(times[stop] - times[start])) if start.size else block_s
    per_block = round(block_s / max(duration, 1e-9))
    return max(1, min(per_block, system.n_segments // MIN_JACKKNIFE_BLOCKS))


def combine_device(
    estimates: Sequence[IntrinsicsEstimate],
    *,
    hold_standard_error: float = HOLD_STANDARD_ERROR,
    method: TauMethod = DEFAULT_TAU_METHOD,
    label: str = "",
) -> IntrinsicsEstimate:
    """Random-effects combination of one sensor's estimates over a device's recordings.

    Element by element over the recordings that excite it (:func:`random_effects`): the
    between-recording variance ``tau^2`` is estimated (Paule-Mandel by default; R. C. Paule,
    J. Mandel, J. Res. Natl. Bur. Stand. 87 (1982) 377-385; or DerSimonian-Laird, Control.
    Clin. Trials 7 (1986) 177-188), each recording weighted by ``1 / (se_i^2 + tau^2)``, and
    the standard error is the modified Hartung-Knapp one (Stat. Med. 20 (2001) 3875; Roever
    et al., BMC Med. Res. Methodol. 15 (2015) 99) times the Student-t factor of ``k - 1``
    degrees of freedom, so that +-2 SE covers the device value. Why: the recordings of one
    device disagree far beyond their standard errors (each has its own deterministic error:
    the Vicon chain's floor in the accelerometer's gravity column, the warm-up's change of the
    scale factors, the g-sensitivity leaking in differently per motion); inverse-variance
    weights then pull an element towards the recordings with small standard errors and large
    errors and state a standard error that misses the device error (issue 14 item 3: 8.7
    device SEs on a Livox gravity-column element of the twin; ``method="none"`` is that
    fixed-effect combination, kept for comparison). The pooled ``tau`` is reported
    (:attr:`IntrinsicsEstimate.between_recording_std`).

    An element is excited in the result when its random-effects standard error without the
    small-sample factor (``sqrt(1 / sum w_i)``) is at most ``hold_standard_error``, so motion
    that no single recording excites enough can still determine it together; the factor
    (7x with two recordings) says how well the interval is known, not whether the motion
    determines the element. Element-wise, not with the full information matrices: those
    extrapolate when the recordings disagree (on the twin a pooled scale factor fell 0.05 %
    outside the three recordings' values); element-wise weights keep every pooled element a
    weighted mean of the recordings' values. The antisymmetric part averages the recordings'
    rotations: a device property only when the estimates share one frame
    (:func:`combine_recordings` turns each recording into its gyro frame first).

    Args:
        estimates: Per-recording estimates of the same sensor.
        hold_standard_error: Elements with a larger pooled standard error are held at 0.
        method: Estimator of ``tau^2`` (``"paule_mandel"``, ``"dersimonian_laird"``, or
            ``"none"``: inverse-variance weights, tau = 0, no small-sample factor).
        label: Name of the device for reports.

    Returns:
        The combined :class:`IntrinsicsEstimate` (``n_recordings``, ``spread`` and
        ``between_recording_std`` filled in; a diagonal covariance).

    Raises:
        IntrinsicsError: No estimates, mixed sensors, or nothing excited in any recording.
    """
    if not estimates:
        raise IntrinsicsError("combine_device needs at least one estimate")
    sensors = {e.sensor for e in estimates}
    if len(sensors) > 1:
        raise IntrinsicsError(f"combine_device got estimates of {sorted(sensors)}; pass one sensor")
    values = np.stack([e.E.ravel() for e in estimates])
    variances = np.stack([np.diag(e.covariance) for e in estimates])
    usable = np.stack([e.excited.ravel() for e in estimates]) & (variances > 0)
    vec, var, tau = np.zeros(9), np.zeros(9), np.full(9, math.nan)
    free = np.zeros(9, dtype=bool)
    for j in range(9):
        rows = usable[:, j]
        if not rows.any():
            continue
        pooled = random_effects(values[rows, j], variances[rows, j], method=method)
        if pooled.information_standard_error > hold_standard_error:
            continue
        free[j] = True
        vec[j], var[j] = pooled.mean, pooled.standard_error**2
        tau[j] = pooled.tau if pooled.n >= 2 else math.nan
    if not free.any():
        raise IntrinsicsError(
            f"{label or 'device'}: no element excited in the {len(estimates)} recordings combined"
        )
    cov = np.diag(var)
    n = np.array([e.n_samples for e in estimates], dtype=np.float64)
    rms = np.stack([e.residual_rms for e in estimates])
    raw = np.stack([e.residual_rms_uncorrected for e in estimates])
    return IntrinsicsEstimate(
        sensor=estimates[0].sensor,
        E=vec.reshape(3, 3),
        standard_error=standard_error_of(cov, free),
        excited=free.reshape(3, 3),
        covariance=cov,
        residual_rms=np.sqrt((n[:, None] * rms**2).sum(0) / n.sum()),
        residual_rms_uncorrected=np.sqrt((n[:, None] * raw**2).sum(0) / n.sum()),
        n_samples=int(n.sum()),
        n_segments=sum(e.n_segments for e in estimates),
        n_outliers=sum(e.n_outliers for e in estimates),
        label=label,
        n_recordings=sum(e.n_recordings for e in estimates),
        spread=_spread(estimates),
        between_recording_std=np.where(free, tau, math.nan).reshape(3, 3),
    )


def _spread(estimates: Sequence[IntrinsicsEstimate]) -> np.ndarray:
    """(3,3) standard deviation of each element over the recordings exciting it (NaN: < 2)."""
    values = np.stack([e.E for e in estimates])
    excited = np.stack([e.excited for e in estimates])
    count = excited.sum(0)
    mean = np.where(excited, values, 0.0).sum(0) / np.maximum(count, 1)
    var = np.where(excited, (values - mean) ** 2, 0.0).sum(0) / np.maximum(count - 1, 1)
    return np.where(count >= 2, np.sqrt(var), math.nan)
