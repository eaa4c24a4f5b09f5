"""Truth of the realistic twin for intrinsics, calibration and label checks.

Shared by ``tests/test_helmet.py`` and ``benchmarks/bench_helmet.py``.

The twin's sensitivity is ``M(t) = M + diag(k_s) (T(t) - T0)`` (``synthetic.devices``): a
fixed device matrix plus a warm-up term, and the gyro's g-sensitivity and both sensors'
second-order terms beside it. An estimate over a recording sees what a linear model of all
of that gives on the recording's motion, so the intrinsics it should find are
:func:`linear_effective_intrinsics`: the least-squares map of the true rate / specific force onto
the twin's noise-free, bias-free measurement in the fit's band (3 Hz, integrated and
detrended per bias segment; the coverage truth). :func:`effective_intrinsics` keeps the
earlier device-level truth of the accuracy targets. Estimates are compared on
their symmetric parts: the antisymmetric part of ``E`` is a rotation of the IMU axes that
the calibration's ``R_HI`` takes (``intrinsics`` module docstring).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from helmetposer_data import so3
from helmetposer_data.groundtruth.intrinsics import IntrinsicsEstimate, RecordingIntrinsics, Sensor
from helmetposer_data.groundtruth.preintegration import Windows

if TYPE_CHECKING:
    from helmetposer_data.config import GroundTruthConfig
    from helmetposer_data.groundtruth._stages import Front
    from helmetposer_data.groundtruth.records import Calibration
    from helmetposer_data.synthetic import SyntheticTruth


class Truth(Protocol):
    """A twin truth file (``synthetic.SyntheticTruth``) or a mapping of its arrays."""

    def __getitem__(self, key: str, /) -> np.ndarray: ...


def symmetric(E: np.ndarray) -> np.ndarray:
    """Symmetric part of a 3x3 matrix."""
    return 0.5 * (E + E.T)


def linear_effective_intrinsics(
    truth: Truth,
    imu: str,
    idx: np.ndarray,
    sensor: Sensor,
    lowpass_hz: float = 3.0,
    segment_s: float | None = None,
) -> np.ndarray:
    """(3,3) the intrinsics the samples ``idx`` of a recording should give (module docstring).

    The E a linear model of the twin's sensor should give on this motion: the
    least-squares map of the true rate / specific force onto the twin's noise-free,
    bias-free measurement (``x + error - bias``: ``M(t) x``, the warm-up term, the gyro's
    ``G f`` and ``Q f^2``, the accel's ``K_2 f^2``) in the band the fit uses (both sides
    low-passed at ``lowpass_hz``, integrated once from each bias segment's start and
    detrended per segment with a constant and a slope). Computed here on the twin's true
    signals, independently of the estimator's code. Issue 14: the earlier truth
    (``M - I`` plus the excitation-weighted warm-up plus :func:`quadratic_slope` on the
    diagonal) left out the gyro's g-sensitivity, whose projection on the rate (gravity in
    the IMU frame turns with the rotation) moved the Livox gyro's effective E by up to
    0.08 %, as much as its standard errors (RMS z 1.11 -> 0.94 on 30 training recordings).

    ``idx``: the samples the pipeline used (``GroundTruth.imu_index``); ``segment_s``: the
    fit's bias segment (default: ``intrinsics.DEFAULT_SEGMENT_S[sensor]``).
    """
    from scipy.signal import butter, sosfiltfilt

    from helmetposer_data.groundtruth.intrinsics import DEFAULT_SEGMENT_S

    x_key, error_key, bias_key = _SIGNALS[sensor]
    idx = np.asarray(idx)
    t = np.asarray(truth[f"{imu}/t_rel"], dtype=np.float64)
    x = np.asarray(truth[f"{imu}/{x_key}"], dtype=np.float64)
    error = np.asarray(truth[f"{imu}/{error_key}"]) - np.asarray(truth[f"{imu}/{bias_key}"])
    y = x + error
    rate = 1.0 / float(np.median(np.diff(t)))
    sos = butter(4, lowpass_hz, fs=rate, output="sos")
    t, x, y = t[idx], sosfiltfilt(sos, x, axis=0)[idx], sosfiltfilt(sos, y, axis=0)[idx]
    length = DEFAULT_SEGMENT_S[sensor] if segment_s is None else segment_s
    X, Y = _segment_band(t, x, length), _segment_band(t, y, length)
    M = np.linalg.solve(X.T @ X, X.T @ Y).T
    return np.asarray(M - np.eye(3))


_SIGNALS: dict[Sensor, tuple[str, str, str]] = {
    "gyro": ("omega_I", "error_gyro", "bias_gyro"),
    "accel": ("f_I", "error_acc", "bias_acc"),
}


def _segment_band(t: np.ndarray, v: np.ndarray, segment_s: float) -> np.ndarray:
    """(n,3) ``v`` integrated from each segment's start, minus its per-segment line."""
    seg = np.floor((t - t[0]) / segment_s).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    out = np.zeros_like(v)
    for a, b in zip(starts, np.r_[starts[1:], t.size], strict=True):
        if b - a < 3:
            continue
        tt, part = t[a:b], v[a:b]
        step = np.zeros_like(part)
        step[1:] = 0.5 * (part[1:] + part[:-1]) * np.diff(tt)[:, None]
        integral = np.cumsum(step, axis=0)
        u = (2.0 * tt - tt[0] - tt[-1]) / (tt[-1] - tt[0])
        basis = np.stack([np.ones_like(u), u], axis=1)
        out[a:b] = integral - basis @ np.linalg.lstsq(basis, integral, rcond=None)[0]
    return out


_KEYS: dict[Sensor, tuple[str, str, str]] = {
    "gyro": ("M_gyro", "gyro_scale_tc", "omega_I"),
    "accel": ("M_acc", "acc_scale_tc", "f_I"),
}


def effective_intrinsics(truth: Truth, imu: str, idx: np.ndarray, sensor: Sensor) -> np.ndarray:
    """(3,3) ``M - I`` plus the excitation-weighted warm-up plus :func:`quadratic_slope`.

    The device-level truth of the accuracy targets (``tests/test_helmet.py``,
    ``bench_helmet.py``); it leaves out the gyro's g-sensitivity projection, which
    :func:`linear_effective_intrinsics` (the coverage truth) includes.

    ``idx``: the samples the pipeline used (``GroundTruth.imu_index``).
    """
    M_key, tc_key, x_key = _KEYS[sensor]
    rise = truth[f"{imu}/temperature_C"][idx] - truth[f"{imu}/temperature_start_C"]
    x = truth[f"{imu}/{x_key}"][idx]
    weight = (x - x.mean(axis=0)) ** 2
    mean_rise = (weight * rise[:, None]).sum(axis=0) / weight.sum(axis=0)
    E = truth[f"{imu}/{M_key}"] - np.eye(3) + np.diag(truth[f"{imu}/{tc_key}"] * mean_rise)
    if sensor == "accel":
        E = E + np.diag(quadratic_slope(truth, imu, idx))
    return np.asarray(E)


def quadratic_slope(
    truth: Truth, imu: str, idx: np.ndarray, lowpass_hz: float = 3.0, segment_s: float = 2.0
) -> np.ndarray:
    """(3,) the scale error the accelerometer's ``K_2 f^2`` term looks like to a linear fit.

    ``k_2 f^2`` has the local slope ``2 k_2 f``: on the axis that sees gravity
    (``|f| ~ g``) a 1e-4 per m/s^2 coefficient is a 0.2 % scale error, which a linear
    model must take as one. The slope a fit sees is the regression of ``k_2 f^2`` on ``f``
    in the band it uses: both low-passed (Butterworth order 4, zero phase, ``lowpass_hz``)
    and centred per ``segment_s`` segment (the per-segment bias), computed here on the
    twin's true specific force, independently of the estimator's code.
    """
    from scipy.signal import butter, sosfiltfilt

    k2 = np.asarray(truth[f"{imu}/acc_quadratic"], dtype=np.float64)
    if not np.any(k2):
        return np.zeros(3)
    t = np.asarray(truth[f"{imu}/t_rel"])[idx]
    f = np.asarray(truth[f"{imu}/f_I"])[idx]
    rate = 1.0 / float(np.median(np.diff(t)))
    sos = butter(4, lowpass_hz, fs=rate, output="sos")
    x, y = sosfiltfilt(sos, f, axis=0), sosfiltfilt(sos, f**2, axis=0)
    seg = np.floor((t - t[0]) / segment_s).astype(np.int64)
    count = np.bincount(seg)

    def centred(v: np.ndarray) -> np.ndarray:
        return v - np.stack([np.bincount(seg, v[:, j]) / count for j in range(3)], 1)[seg]

    xc, yc = centred(x), centred(y)
    return np.asarray(k2 * (xc * yc).sum(axis=0) / (xc**2).sum(axis=0))


def symmetric_error(est: IntrinsicsEstimate, E_true: np.ndarray) -> float:
    """Largest |symmetric-part error| over the elements excited in both (i, j) and (j, i)."""
    excited = est.excited & est.excited.T
    error = np.abs(symmetric(est.E) - symmetric(E_true))
    return float(error[excited].max()) if excited.any() else float("nan")


def pooled_truth(
    estimates: Sequence[IntrinsicsEstimate],
    truths: Sequence[np.ndarray],
    tau: np.ndarray | None = None,
) -> np.ndarray:
    """(3,3) the recordings' effective E pooled as ``intrinsics.combine_device`` pools them.

    Each recording's truth is taken in its estimate's frame (its symmetric part plus the
    estimate's own antisymmetric part, which the calibration decides) and weighted element
    by element like the estimates: ``1 / (se_i^2 + tau^2)`` with ``tau`` the device's
    between-recording standard deviation (``IntrinsicsEstimate.between_recording_std``;
    None or NaN: 0, inverse-variance weights); compare symmetric parts.
    """
    tau2 = np.zeros((3, 3)) if tau is None else np.nan_to_num(np.asarray(tau) ** 2, nan=0.0)
    weight = np.stack(
        [
            np.where(e.excited, 1.0 / (np.maximum(e.standard_error, 1e-12) ** 2 + tau2), 0.0)
            for e in estimates
        ]
    )
    framed = np.stack(
        [symmetric(t) + 0.5 * (e.E - e.E.T) for e, t in zip(estimates, truths, strict=True)]
    )
    return (weight * framed).sum(axis=0) / np.maximum(weight.sum(axis=0), 1e-300)


def effective_additive_bias(
    truth: Truth, imu: str, idx: np.ndarray, w: Windows, sensor: Sensor = "accel"
) -> np.ndarray:
    """(K,3) per window: the additive bias a linear model of the twin's sensor has.

    The twin's clean measurement (``x + error``: bias, ``M(t) x``, warm-up, the accel's
    ``K_2 f^2``, the gyro's ``G f``) minus ``(I + E) x`` with ``E`` the recording's
    :func:`linear_effective_intrinsics` (in the twin's mounting frame, the sensor's axes),
    window means as :func:`window_means`. For a linear sensor it is the additive bias (plus
    the warm-up's time-varying part); with ``K_2 f^2`` it adds what a linear model cannot
    take as a scale: ``k_2 f^2 - 2 k_2 g f ~ -k_2 g^2`` on the axis that sees gravity (up
    to 0.01 m/s^2 on the Livox). That constant is indistinguishable from a bias for any
    linear model (``meas = M x + b``), so it is the corrected label's truth (issue 14 item
    3). Computed on the twin's true signals, independently of the estimator.
    """
    x_key, error_key, _ = _SIGNALS[sensor]
    x = np.asarray(truth[f"{imu}/{x_key}"], dtype=np.float64)
    error = np.asarray(truth[f"{imu}/{error_key}"], dtype=np.float64)
    E = linear_effective_intrinsics(truth, imu, idx, sensor)
    return window_means(error - x @ E.T, idx, w)


def window_means(values: np.ndarray, idx: np.ndarray, w: Windows) -> np.ndarray:
    """(K,3) interval-midpoint mean of per-sample twin values over the pipeline's windows.

    ``idx``: the samples the pipeline used (``GroundTruth.imu_index``); ``w`` its windows.
    """
    return w.midpoint_mean(values[idx])


def rms(x: np.ndarray, valid: np.ndarray) -> float:
    """RMS over the valid rows (all components)."""
    return float(np.sqrt(np.mean(x[valid] ** 2)))


def gyro_frame(truth: Truth, imu: str) -> np.ndarray:
    """(3,3) the true ``R_HI`` of the frame in which the twin's gyro matrix is symmetric.

    The twin's gyro matrix ``M_g`` has an antisymmetric part ``[theta]x``; the IMU frame in
    which the gyro's E is symmetric is the true mounting turned by ``Exp(-theta)`` (the
    frame ``intrinsics.combine_recordings`` pools a device in).
    """
    E = truth[f"{imu}/M_gyro"] - np.eye(3)
    anti = 0.5 * (E - E.T)
    theta = np.array([anti[2, 1], anti[0, 2], anti[1, 0]])
    return np.asarray(truth[f"{imu}/R_HI"] @ so3.exp(-theta))


def frame_error_deg(R_HI: np.ndarray, truth: Truth, imu: str) -> float:
    """Angle [deg] between ``R_HI`` and the mounting in the gyro's symmetric frame."""
    frame = gyro_frame(truth, imu)
    return float(np.degrees(np.linalg.norm(so3.log(np.asarray(R_HI).T @ frame))))


def framed_intrinsics(
    truth: Truth, imu: str, idx: np.ndarray, sensor: Sensor, R_HI: np.ndarray
) -> np.ndarray:
    """(3,3) :func:`linear_effective_intrinsics` in the frame of a calibration's ``R_HI``.

    An estimate is made against the truth moved to the IMU frame of the calibration in use,
    ``x_cal = R_HI^T R_true x``, so the matrix it should find is ``M R_true^T R_HI - I``
    exactly (all nine elements). The symmetric-part comparison (:func:`symmetric_error`)
    neglects ``E [delta]x``: 0.02 % for 2 % cross-axis errors and a 0.5 deg ``R_HI``
    error, as large as the standard errors.
    """
    M = np.eye(3) + linear_effective_intrinsics(truth, imu, idx, sensor)
    return M @ (np.asarray(truth[f"{imu}/R_HI"]).T @ np.asarray(R_HI)) - np.eye(3)


def coverage_counts(
    est: IntrinsicsEstimate, E_true: np.ndarray, n_se: float = 2.0
) -> dict[str, tuple[int, int]]:
    """``{"scale": (within, excited), "cross": (within, excited)}``: elements within n_se SE."""
    z = np.abs(est.E - E_true) / np.where(est.excited, est.standard_error, np.inf)
    diag = np.eye(3, dtype=bool)
    out = {}
    for name, mask in (("scale", diag), ("cross", ~diag)):
        use = mask & est.excited
        out[name] = (int((z[use] <= n_se).sum()), int(use.sum()))
    return out


def twin_front(
    folder: Path, sequence: str, seed: int, duration_s: float, imu: str, realism: object = None
) -> tuple[SyntheticTruth, Front, Calibration, GroundTruthConfig]:
    """One twin recording generated and taken through calibration and IMU confirmation.

    Returns ``(truth, front, calibration, settings)``: the twin's truth file, the confirmed
    front of ``_stages`` (Vicon intervals the IMU confirmed back in), the estimated
    calibration and the ``GroundTruthConfig(intrinsics="estimate")`` used.
    """
    from helmetposer_data import synthetic
    from helmetposer_data.bag import read_sequence
    from helmetposer_data.config import GroundTruthConfig
    from helmetposer_data.groundtruth import _stages as stages
    from helmetposer_data.layout import DatasetRoot

    root = DatasetRoot(folder)
    config = synthetic.RealismConfig() if realism is None else realism
    synthetic.generate_sequence(
        root,
        sequence,
        duration_s=duration_s,
        seed=seed,
        realism=config,  # type: ignore[arg-type]
    )
    truth = synthetic.load_truth(root.truth(sequence))
    recording = read_sequence(
        root.raw(sequence), {imu: TOPICS[imu]}, "/vicon/helmet", acc_units=ACC_UNITS.get(imu)
    )
    settings = GroundTruthConfig(intrinsics="estimate")
    front = stages.front_of(recording.imus[imu], recording.vicon, settings)
    calibration = stages.estimated_calibration(front, settings)
    front = stages.confirmed(front, calibration, settings)
    return truth, front, calibration, settings


def twin_intrinsics(
    folder: Path, sequence: str, seed: int, duration_s: float, imu: str, realism: object = None
) -> tuple[RecordingIntrinsics, dict[Sensor, np.ndarray]]:
    """One twin recording through the pipeline's calibration and intrinsics stage.

    Returns the recording's intrinsics (``compute_ground_truth``'s, in its calibration's
    frame) and the true E in that frame per sensor (:func:`framed_intrinsics`).
    """
    from helmetposer_data.groundtruth import _stages as stages

    truth, front, calibration, settings = twin_front(
        folder, sequence, seed, duration_s, imu, realism
    )
    samples = stages.intrinsics_samples(front, calibration, settings)
    own = stages.own_intrinsics(samples, calibration, settings, imu)
    idx = np.flatnonzero(samples.inside)
    sensors: tuple[Sensor, ...] = ("gyro", "accel")
    framed = {s: framed_intrinsics(truth, imu, idx, s, calibration.R_HI) for s in sensors}
    return own, framed


#: Topics of the twin's IMUs.
TOPICS = {"livox": "/livox/imu", "vectornav": "/vectorNAV/IMU"}
#: The Livox publishes g; the VN-100 m/s^2 (read as the unit it states).
ACC_UNITS: dict[str, dict[str, str]] = {"livox": {"livox": "g"}}
