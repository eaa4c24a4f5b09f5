"""The ground-truth pipeline in one call: IMU + Vicon -> per-window ground-truth biases.

``compute_ground_truth(imu, vicon, config)`` runs, for one IMU of one recording:

1. calibration (``calibration.calibrate``, unless one is given): ``R_HI``, lever arm
   ``p_HI`` and the clock offset;
2. IMU stamps moved to the Vicon clock (``t = stamp - time_offset_s``) and samples outside
   the Vicon span dropped;
3. the Vicon pose interpolated at those times (low-passed cubic splines) and moved to the IMU frame;
4. windows of ``window_samples`` intervals, pre-integration at zero bias (Eq. 4-8);
5. the ground-truth deltas (Eq. 9), per-window biases (Eq. 10, iterated), a denoised track;
6. validity flags and a report.

A window is *valid* when none of its samples is inside or next to a Vicon gap longer than
``max_gap_s``, none is a bad IMU sample (NaN/inf, or an IMU dropout longer than
``IMU_GAP_FACTOR`` sample periods), everything is finite and the solver converged.

Example:
    >>> from helmetposer_data.bag import read_sequence  # doctest: +SKIP
    >>> rec = read_sequence("A_w.bag", {"livox": "/livox/imu"}, "/vicon/helmet")  # doctest: +SKIP
    >>> gt = compute_ground_truth(rec.imus["livox"], rec.vicon)  # doctest: +SKIP
    >>> gt.biases.bias_gyro.shape, gt.report["n_valid"]  # doctest: +SKIP
    ((599, 3), 594)
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from helmetposer_data.biases import (
    DEFAULT_DENOISE_TIMESCALE_S,
    GroundTruthDeltas,
    WindowBiases,
    denoise_biases,
    solve_window_biases,
    vicon_deltas,
)
from helmetposer_data.calibration import Calibration, CalibrationError, calibrate
from helmetposer_data.interpolation import (
    DEFAULT_SMOOTHING_HZ,
    InterpolationError,
    PoseTrack,
    Smoothing,
    interpolate_vicon,
    transform_track,
)
from helmetposer_data.preintegration import (
    SCHEMES,
    Preintegrated,
    PreintegrationError,
    Windows,
    make_windows,
    preintegrate,
)
from helmetposer_data.registry import DEFAULT_GRAVITY

__all__ = [
    "IMU_GAP_FACTOR",
    "GroundTruth",
    "GroundTruthConfig",
    "GroundTruthError",
    "compute_ground_truth",
]

#: An IMU interval longer than this many median sample periods is a dropout: the windows
#: containing it are invalid (pre-integrating across it would hold one sample too long).
IMU_GAP_FACTOR = 2.5

#: Version of the pipeline's numerics; part of the fingerprint so caches rebuild on change.
PIPELINE_VERSION = 1


class GroundTruthError(RuntimeError):
    """The ground truth of a recording cannot be computed (the message says why and how)."""


@dataclass(frozen=True)
class GroundTruthConfig:
    """Settings of the ground-truth pipeline (their fingerprint keys the cache).

    Attributes:
        gravity: Gravity magnitude [m/s^2]; the default is the recording lab's (Singapore).
        window_samples: IMU intervals per window (100 = 0.5 s at 200 Hz, the paper's).
        scheme: Pre-integration scheme; ``"midpoint"`` recovers the synthetic truth better
            (docs/GROUNDTRUTH.md).
        max_gap_s: Vicon gaps longer than this invalidate the windows they touch [s].
        estimate_lever_arm: Estimate the IMU lever arm during calibration.
        max_iterations: Re-integrations of the per-window bias solver.
        denoise_timescale_s: Gaussian timescale (sigma) of the denoised bias track [s].
        vicon_smoothing_hz: Low-pass cutoffs of the Vicon smoothing used for the ground truth
            [Hz]: one value, or a (positions, rotations) pair; None for no smoothing (the
            interpolating spline). Calibration keeps its own default smoothing, which its
            lever-arm estimate needs.
        max_offset_s: Search range of the IMU-Vicon clock offset [s].
    """

    gravity: float = DEFAULT_GRAVITY
    window_samples: int = 100
    scheme: str = "midpoint"
    max_gap_s: float = 0.1
    estimate_lever_arm: bool = True
    max_iterations: int = 5
    denoise_timescale_s: float = DEFAULT_DENOISE_TIMESCALE_S
    vicon_smoothing_hz: Smoothing = DEFAULT_SMOOTHING_HZ
    max_offset_s: float = 0.05

    def __post_init__(self) -> None:
        problems = []
        if self.scheme not in SCHEMES:
            problems.append(f"scheme {self.scheme!r} is not one of {SCHEMES}")
        if int(self.window_samples) != self.window_samples or self.window_samples < 1:
            problems.append(f"window_samples must be a positive integer, not {self.window_samples}")
        if not self.gravity > 0:
            problems.append(f"gravity must be > 0 m/s^2, not {self.gravity}")
        if not self.max_gap_s > 0:
            problems.append(f"max_gap_s must be > 0 s, not {self.max_gap_s}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            problems.append(f"max_iterations must be a positive integer, not {self.max_iterations}")
        if not self.denoise_timescale_s > 0:
            problems.append(f"denoise_timescale_s must be > 0 s, not {self.denoise_timescale_s}")
        if problems:
            raise GroundTruthError("invalid GroundTruthConfig: " + "; ".join(problems))

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python representation (JSON / HDF5 attribute friendly)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GroundTruthConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``GroundTruthError``."""
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise GroundTruthError(
                f"unknown GroundTruthConfig keys {sorted(unknown)}; "
                f"valid keys: {sorted(cls.__dataclass_fields__)}"
            )
        fields = dict(data)
        if isinstance(fields.get("vicon_smoothing_hz"), list):  # JSON turns tuples into lists
            fields["vicon_smoothing_hz"] = tuple(fields["vicon_smoothing_hz"])
        return cls(**fields)

    def fingerprint(self) -> str:
        """Stable 16-hex-digit hash of the settings and the pipeline version (cache key)."""
        payload = {"pipeline_version": PIPELINE_VERSION, **self.to_dict()}
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=float)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class GroundTruth:
    """Ground truth of one IMU of one recording.

    Attributes:
        config: The settings used.
        calibration: IMU-to-helmet calibration used.
        t: (N,) IMU sample times on the Vicon clock (stamp - time_offset_s) [s].
        acc: (N,3) measured specific force [m/s^2] (samples inside the Vicon span).
        gyro: (N,3) measured angular rate [rad/s].
        track: Ground truth of the IMU frame at ``t`` (``p_WI``, ``q_WI``, ``v_WI``, valid).
        windows: The K windows.
        preint: Pre-integration at zero bias.
        alpha_gt: (K,3) Eq. 9 alpha [m].
        beta_gt: (K,3) Eq. 9 beta [m/s].
        gamma_gt_wxyz: (K,4) Eq. 9 gamma.
        biases: Per-window ground-truth biases with quality fields (Eq. 10).
        bias_acc_denoised: (K,3) denoised accelerometer bias track [m/s^2].
        bias_gyro_denoised: (K,3) denoised gyroscope bias track [rad/s].
        valid: (K,) window usable.
        imu_valid: (N,) IMU sample usable (finite, not next to an IMU dropout).
        report: Counts and figures (see ``compute_ground_truth``).
    """

    config: GroundTruthConfig
    calibration: Calibration
    t: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    track: PoseTrack
    windows: Windows
    preint: Preintegrated
    alpha_gt: np.ndarray
    beta_gt: np.ndarray
    gamma_gt_wxyz: np.ndarray
    biases: WindowBiases
    bias_acc_denoised: np.ndarray
    bias_gyro_denoised: np.ndarray
    valid: np.ndarray
    imu_valid: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    report: dict[str, Any] = field(default_factory=dict)

    @property
    def t_mid(self) -> np.ndarray:
        """(K,) window mid times [s] on the Vicon clock."""
        return self.windows.t_mid


def _topic(obj: Any, default: str) -> str:
    return str(getattr(obj, "topic", default))


def _imu_arrays(imu: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    topic = _topic(imu, "<imu>")
    t = np.asarray(imu.t, float).reshape(-1)
    acc = np.asarray(imu.acc, float)
    gyro = np.asarray(imu.gyro, float)
    if acc.shape != (t.size, 3) or gyro.shape != (t.size, 3):
        raise GroundTruthError(
            f"IMU {topic}: t {t.shape}, acc {acc.shape}, gyro {gyro.shape} do not match; "
            "read it with helmetposer_data.bag.read_imu"
        )
    valid = getattr(imu, "valid", None)
    valid = np.ones(t.size, bool) if valid is None else np.asarray(valid, bool).copy()
    valid &= np.isfinite(acc).all(axis=1) & np.isfinite(gyro).all(axis=1)
    return t, acc, gyro, valid


def _vicon_span(vicon: Any) -> tuple[float, float]:
    t = np.asarray(vicon.t, float)
    ok = np.asarray(getattr(vicon, "valid", np.ones(t.size, bool)), bool) & np.isfinite(t)
    if ok.sum() < 2:
        raise GroundTruthError(
            f"Vicon {_topic(vicon, '<vicon>')}: {int(ok.sum())} valid poses; the recording "
            "has no usable ground truth"
        )
    return float(t[ok].min()), float(t[ok].max())


def _mark_imu_dropouts(t: np.ndarray, sample_ok: np.ndarray) -> tuple[np.ndarray, int]:
    """Flag both samples around an interval longer than ``IMU_GAP_FACTOR`` periods."""
    steps = np.diff(t)
    long = steps > IMU_GAP_FACTOR * np.median(steps)
    ok = sample_ok.copy()
    ok[:-1] &= ~long
    ok[1:] &= ~long
    return ok, int(long.sum())


def _windows_touching(windows: Windows, sample_bad: np.ndarray) -> np.ndarray:
    """(K,) True where any sample in ``[start, stop]`` is bad."""
    count = np.concatenate([[0], np.cumsum(sample_bad)])
    return (count[windows.stop + 1] - count[windows.start]) > 0


def _calibrate(imu: Any, vicon: Any, config: GroundTruthConfig) -> Calibration:
    try:
        return calibrate(
            imu,
            vicon,
            gravity=config.gravity,
            estimate_lever_arm=config.estimate_lever_arm,
            max_offset_s=config.max_offset_s,
            max_gap_s=config.max_gap_s,
        )
    except (CalibrationError, InterpolationError) as exc:
        raise GroundTruthError(
            f"calibration of IMU {_topic(imu, '<imu>')} against Vicon "
            f"{_topic(vicon, '<vicon>')} failed: {exc}. Pass a known calibration "
            "(calibration=Calibration.from_known(R_HI, p_HI, time_offset_s))"
        ) from exc


def compute_ground_truth(
    imu: Any,
    vicon: Any,
    config: GroundTruthConfig | None = None,
    calibration: Calibration | None = None,
) -> GroundTruth:
    """Ground-truth pre-integration terms and biases of one IMU against the Vicon.

    Args:
        imu: ``bag.ImuSamples`` (or any object with ``t``, ``acc``, ``gyro``, optional
            ``valid`` and ``topic``).
        vicon: ``bag.ViconPoses`` (or any object with ``t``, ``p``, ``q_wxyz``, optional
            ``valid`` and ``topic``).
        config: Settings; defaults to ``GroundTruthConfig()``.
        calibration: A known calibration; estimated with ``calibrate`` when None.

    Returns:
        The :class:`GroundTruth`. Its ``report`` holds: ``n_samples``, ``n_samples_dropped``
        (outside the Vicon span), ``n_bad_imu_samples``, ``n_imu_dropouts``, ``n_windows``,
        ``n_valid``, ``n_invalid``, invalid-window counts by cause (``n_invalid_vicon_gap``,
        ``n_invalid_imu``, ``n_invalid_nonfinite``, ``n_not_converged``; a window can have
        several causes: the pose is NaN inside a Vicon gap), ``n_vicon_gaps``,
        ``vicon_gaps`` (list of [start, end]), median/95th-percentile residuals, median
        ``cond``, max ``n_iter``, the mean and std of the per-window biases, the
        calibration summary and the config fingerprint.

    Raises:
        GroundTruthError: Calibration failed, too few samples overlap the Vicon data, or the
            Vicon data cannot be interpolated.
    """
    config = GroundTruthConfig() if config is None else config
    imu_topic, vicon_topic = _topic(imu, "<imu>"), _topic(vicon, "<vicon>")
    where = f"IMU {imu_topic} vs Vicon {vicon_topic}"
    t_stamp, acc_all, gyro_all, ok_all = _imu_arrays(imu)
    if calibration is None:
        calibration = _calibrate(imu, vicon, config)
    t_all = t_stamp - calibration.time_offset_s
    lo, hi = _vicon_span(vicon)
    inside = (t_all >= lo) & (t_all <= hi)
    n_needed = config.window_samples + 1
    if inside.sum() < n_needed:
        raise GroundTruthError(
            f"{where}: only {int(inside.sum())} IMU samples fall inside the Vicon span "
            f"[{lo:.3f}, {hi:.3f}] s after the clock offset {calibration.time_offset_s:+.4f} s; "
            f"{n_needed} are needed for one window. Check the topics and clocks"
        )
    t, acc, gyro = t_all[inside], acc_all[inside], gyro_all[inside]
    imu_ok, n_dropouts = _mark_imu_dropouts(t, ok_all[inside])
    try:
        track_H = interpolate_vicon(
            vicon, t, max_gap_s=config.max_gap_s, smoothing=config.vicon_smoothing_hz
        )
        windows = make_windows(t, config.window_samples)
    except (InterpolationError, PreintegrationError) as exc:
        raise GroundTruthError(f"{where}: {exc}") from exc
    track = transform_track(track_H, calibration.R_HI, calibration.p_HI)
    # Bad IMU samples are zeroed for integration: their windows are flagged anyway and the
    # NaN would only spread into the Jacobians of the neighbours' quality figures.
    acc_int = np.where(imu_ok[:, None], acc, 0.0)
    gyro_int = np.where(imu_ok[:, None], gyro, 0.0)
    preint = preintegrate(t, acc_int, gyro_int, windows, scheme=config.scheme)
    deltas = vicon_deltas(track, windows, config.gravity)
    biases = solve_window_biases(
        t,
        acc_int,
        gyro_int,
        windows,
        deltas,
        scheme=config.scheme,
        max_iterations=config.max_iterations,
        initial=preint,
    )
    causes = _invalid_causes(windows, deltas, biases, imu_ok)
    valid = ~np.any(np.stack(list(causes.values())), axis=0)
    t_mid = windows.t_mid
    denoised = denoise_biases(
        t_mid,
        np.concatenate([biases.bias_acc, biases.bias_gyro], axis=1),
        valid,
        timescale_s=config.denoise_timescale_s,
    )
    bias_acc_denoised, bias_gyro_denoised = denoised[:, :3], denoised[:, 3:]
    report = _report(config, calibration, track, windows, biases, valid, causes, imu_ok, n_dropouts)
    report["n_samples_dropped"] = int((~inside).sum())
    return GroundTruth(
        config=config,
        calibration=calibration,
        t=t,
        acc=acc,
        gyro=gyro,
        track=track,
        windows=windows,
        preint=preint,
        alpha_gt=deltas.alpha,
        beta_gt=deltas.beta,
        gamma_gt_wxyz=deltas.gamma_wxyz,
        biases=biases,
        bias_acc_denoised=bias_acc_denoised,
        bias_gyro_denoised=bias_gyro_denoised,
        valid=valid,
        imu_valid=imu_ok,
        report=report,
    )


def _invalid_causes(
    windows: Windows, deltas: GroundTruthDeltas, biases: WindowBiases, imu_ok: np.ndarray
) -> dict[str, np.ndarray]:
    finite = np.isfinite(biases.bias_acc).all(axis=1) & np.isfinite(biases.bias_gyro).all(axis=1)
    return {
        "vicon_gap": ~deltas.valid,
        "imu": _windows_touching(windows, ~imu_ok),
        "nonfinite": ~finite,
        "not_converged": finite & ~biases.converged,
    }


def _stats(values: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    v = values[valid & np.isfinite(values)]
    if v.size == 0:
        return {"median": float("nan"), "p95": float("nan")}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}


def _report(
    config: GroundTruthConfig,
    calibration: Calibration,
    track: PoseTrack,
    windows: Windows,
    biases: WindowBiases,
    valid: np.ndarray,
    causes: dict[str, np.ndarray],
    imu_ok: np.ndarray,
    n_dropouts: int,
) -> dict[str, Any]:
    report: dict[str, Any] = {
        "fingerprint": config.fingerprint(),
        "n_samples": int(imu_ok.size),
        "n_bad_imu_samples": int((~imu_ok).sum()),
        "n_imu_dropouts": n_dropouts,
        "n_windows": len(windows),
        "n_valid": int(valid.sum()),
        "n_invalid": int((~valid).sum()),
        "n_vicon_gaps": int(track.gaps.shape[0]),
        "vicon_gaps": np.asarray(track.gaps).tolist(),
        "calibration": {
            "method": calibration.method,
            "time_offset_s": float(calibration.time_offset_s),
            "rotation_residual_rad": float(calibration.rotation_residual_rad),
            "quality": float(calibration.quality),
            "p_HI": np.asarray(calibration.p_HI).tolist(),
        },
    }
    for cause, flags in causes.items():
        key = "n_not_converged" if cause == "not_converged" else f"n_invalid_{cause}"
        report[key] = int(flags.sum())
    for name in ("residual_alpha", "residual_beta", "residual_gamma", "cond"):
        stats = _stats(getattr(biases, name), valid)
        report[f"{name}_median"] = stats["median"]
        report[f"{name}_p95"] = stats["p95"]
    report["n_iter_max"] = int(biases.n_iter[valid].max()) if valid.any() else 0
    for name in ("bias_acc", "bias_gyro"):
        values = getattr(biases, name)[valid]
        report[f"{name}_mean"] = values.mean(axis=0).tolist() if values.size else [np.nan] * 3
        report[f"{name}_std"] = values.std(axis=0).tolist() if values.size else [np.nan] * 3
    return report
