"""Steps 1-9 of the pipeline as functions (:mod:`helmetposer_data.groundtruth`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from helmetposer_data import so3
from helmetposer_data.config import (
    CALIBRATION_SMOOTHING_HZ,
    INTRINSICS_SMOOTHING_HZ,
    GroundTruthConfig,
    Smoothing,
    aiding_cycles,
)
from helmetposer_data.groundtruth import intrinsics as intr
from helmetposer_data.groundtruth._model import (
    IMU_GAP_FACTOR,
    LEVER_ARM_REFINE_MAX_M,
    LEVER_ARM_REFINE_MAX_STD_M,
    MAX_OUTLIER_SHARE,
    ROTATION_REFINE_MAX_RAD,
    GroundTruthError,
)
from helmetposer_data.groundtruth.aiding import AidedVicon, aid_vicon
from helmetposer_data.groundtruth.biases import (
    GroundTruthDeltas,
    Linearization,
    WindowBiases,
    gravity_gain,
    resolve_window_biases,
    solve_linearized,
    vicon_deltas,
)
from helmetposer_data.groundtruth.calibration import (
    Calibration,
    CalibrationError,
    calibrate,
    clock_prior_s,
)
from helmetposer_data.groundtruth.interpolation import (
    InterpolationError,
    PoseTrack,
    ViconSpline,
    fit_vicon,
    transform_track,
)
from helmetposer_data.groundtruth.preintegration import (
    Preintegrated,
    Windows,
)
from helmetposer_data.groundtruth.retiming import Retiming, retime
from helmetposer_data.groundtruth.screening import (
    ViconScreen,
    check_with_imu,
    screen_residuals,
    screen_vicon,
)
from helmetposer_data.groundtruth.tilt import WorldTilt, estimate_tilt
from helmetposer_data.streams import (
    ImuArrays,
    ImuStream,
    ViconArrays,
    ViconStream,
    optional_array,
    topic_of,
)


def _imu_arrays(imu: ImuStream) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    topic = topic_of(imu, "<imu>")
    t = np.asarray(imu.t, float).reshape(-1)
    acc = np.asarray(imu.acc, float)
    gyro = np.asarray(imu.gyro, float)
    if acc.shape != (t.size, 3) or gyro.shape != (t.size, 3):
        raise GroundTruthError(
            f"IMU {topic}: t {t.shape}, acc {acc.shape}, gyro {gyro.shape} do not match; "
            "read it with helmetposer_data.bag.read_imu"
        )
    given = optional_array(imu, "valid")
    valid = np.ones(t.size, bool) if given is None else given.astype(bool).reshape(-1)
    if valid.shape != t.shape:
        raise GroundTruthError(f"IMU {topic}: valid {valid.shape} does not match t {t.shape}")
    valid &= np.isfinite(acc).all(axis=1) & np.isfinite(gyro).all(axis=1)
    return t, acc, gyro, valid


def _vicon_span(vicon: ViconStream) -> tuple[float, float]:
    t = np.asarray(vicon.t, float)
    given = optional_array(vicon, "valid")
    ok = (np.ones(t.size, bool) if given is None else given.astype(bool)) & np.isfinite(t)
    if ok.sum() < 2:
        raise GroundTruthError(
            f"Vicon {topic_of(vicon, '<vicon>')}: {int(ok.sum())} valid poses; the recording "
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
    return np.asarray((count[windows.stop + 1] - count[windows.start]) > 0)


def _retimed(
    stamps: np.ndarray, stream: ImuStream | ViconStream, config: GroundTruthConfig, name: str
) -> Retiming:
    """The stream's stamps re-timed (or unchanged, with the reason, when not asked/supported)."""
    if not config.retime_stamps:
        return Retiming(stamps, False, float("nan"), 0.0, 0.0, 0, "", "switched off")
    if not np.all(np.isfinite(stamps)):
        return Retiming(stamps, False, float("nan"), 0.0, 0.0, 0, "", "non-finite stamps")
    return retime(stamps, optional_array(stream, "seq"), name=name)


def _screened(
    vicon: ViconArrays, config: GroundTruthConfig, where: str
) -> tuple[ViconArrays, ViconSpline | None, ViconSpline | None, ViconScreen | None]:
    """The Vicon screen's candidate outliers, and the fits of the calibration and the screen.

    Screened against the calibration's fixed low-pass (not the ground truth's, which may
    follow a jump where it keeps the whole band), innovations scaled by the local motion.
    Returns the Vicon without the candidate intervals (the calibration's data), its
    ``CALIBRATION_SMOOTHING_HZ`` fit, the screened fit (of all samples; both None when not
    screened) and the screen.
    """
    if not config.screen_windows:
        return vicon, None, None, None
    try:
        screened = fit_vicon(vicon, max_gap_s=config.max_gap_s, smoothing=CALIBRATION_SMOOTHING_HZ)
        screen = screen_vicon(vicon, screened, config)
        if screen.intervals.size == 0:
            return vicon, screened, screened, screen
        valid = np.ones(vicon.t.shape, bool) if vicon.valid is None else vicon.valid.astype(bool)
        clean = ViconArrays.of(vicon, valid=valid & ~screen.inside(vicon.t))
        fit = fit_vicon(clean, max_gap_s=config.max_gap_s, smoothing=CALIBRATION_SMOOTHING_HZ)
    except InterpolationError as exc:
        raise GroundTruthError(f"{where}: {exc}") from exc
    return clean, fit, screened, screen


def _outlier_share(vicon: ViconArrays, screen: ViconScreen) -> float:
    """Share of the valid Vicon samples inside the screen's intervals."""
    valid = np.ones(vicon.t.shape, bool) if vicon.valid is None else vicon.valid.astype(bool)
    return float((screen.inside(vicon.t) & valid).sum() / max(1, valid.sum()))


def _outlier_error(where: str, share: float, screen: ViconScreen) -> GroundTruthError:
    confirmed = screen.confirmed.shape[0]
    return GroundTruthError(
        f"{where}: {100 * share:.0f} % of the Vicon samples lie in "
        f"{screen.intervals.shape[0]} outlier intervals (jumps or glitches the IMU does not "
        f"confirm as motion; {confirmed} others it does; more than "
        f"{100 * MAX_OUTLIER_SHARE:.0f} %): this Vicon recording cannot give ground "
        "truth; check the marker set, or pass screen_windows=False to use it anyway"
    )


def _calibrate(
    imu: ImuStream, vicon: ViconStream, config: GroundTruthConfig, spline: ViconSpline | None
) -> Calibration:
    try:
        return calibrate(
            imu,
            vicon,
            gravity=config.gravity,
            estimate_lever_arm=config.estimate_lever_arm,
            max_offset_s=config.max_offset_s,
            max_gap_s=config.max_gap_s,
            smoothing=CALIBRATION_SMOOTHING_HZ,
            estimate_drift=config.estimate_clock_drift,
            vicon_spline=spline,
        )
    except (CalibrationError, InterpolationError) as exc:
        raise GroundTruthError(
            f"calibration of IMU {topic_of(imu, '<imu>')} against Vicon "
            f"{topic_of(vicon, '<vicon>')} failed: {exc}. Pass a known calibration "
            "(calibration=Calibration.from_known(R_HI, p_HI, time_offset_s))"
        ) from exc


@dataclass(frozen=True)
class Solution:
    deltas: GroundTruthDeltas
    biases: WindowBiases
    tilt: WorldTilt
    flags: dict[str, np.ndarray]
    vicon_screen: ViconScreen | None


def _base_flags(
    windows: Windows, deltas: GroundTruthDeltas, biases: WindowBiases, imu_ok: np.ndarray
) -> dict[str, np.ndarray]:
    finite = np.isfinite(biases.bias_acc).all(axis=1) & np.isfinite(biases.bias_gyro).all(axis=1)
    return {
        "vicon_gap": ~deltas.valid,
        "imu": _windows_touching(windows, ~imu_ok),
        "nonfinite": ~finite,
        "not_converged": finite & ~biases.converged,
    }


def _clean(flags: dict[str, np.ndarray]) -> np.ndarray:
    return np.asarray(~np.any(np.stack(list(flags.values())), axis=0))


def solve_labels(
    t: np.ndarray,
    acc: np.ndarray,
    gyro: np.ndarray,
    imu_ok: np.ndarray,
    track: PoseTrack,
    windows: Windows,
    preint: Preintegrated,
    screen: ViconScreen | None,
    spline: ViconSpline,
    config: GroundTruthConfig,
) -> Solution:
    """Steps 6-9: deltas, biases, Vicon screening, tilt, residual screening."""
    deltas = vicon_deltas(track, windows, config.gravity)
    biases, lin = solve_linearized(
        t,
        acc,
        gyro,
        windows,
        deltas,
        scheme=config.scheme,
        max_iterations=config.max_iterations,
        initial=preint,
    )
    flags = _base_flags(windows, deltas, biases, imu_ok)
    if screen is not None:
        # The samples of an outlier interval were left out of the fit: its windows lie in
        # a gap of the refitted trajectory, counted as outliers, not as Vicon gaps.
        outlier = screen.windows_touching(windows.t0, windows.t1, spline.margin_s)
        flags["vicon_outlier"] = outlier
        flags["vicon_gap"] &= ~outlier
        flags["nonfinite"] &= ~outlier
    tilt = WorldTilt.level(config.gravity, "switched off")
    if config.estimate_tilt:
        deltas, biases, tilt = _tilted(track, windows, deltas, biases, lin, flags, config)
    if config.screen_windows:
        residuals = np.stack(
            [biases.residual_alpha, biases.residual_beta, biases.residual_gamma], axis=1
        )
        result = screen_residuals(residuals, _clean(flags), config)
        flags["residual_outlier"] = result.outlier
    return Solution(deltas, biases, tilt, flags, screen)


def _tilted(
    track: PoseTrack,
    windows: Windows,
    deltas: GroundTruthDeltas,
    biases: WindowBiases,
    lin: Linearization,
    flags: dict[str, np.ndarray],
    config: GroundTruthConfig,
) -> tuple[GroundTruthDeltas, WindowBiases, WorldTilt]:
    """The world tilt from the level solution; deltas and biases re-solved with it."""
    q0 = track.q_wxyz[windows.start]  # the rotations at the window starts only
    R0 = so3.quat_to_matrix(np.where(np.isfinite(q0), q0, 1.0))
    gain = gravity_gain(lin, deltas, R0)
    tilt = estimate_tilt(
        windows.t_mid,
        biases.bias_acc,
        gain,
        _clean(flags),
        config.gravity,
        config,
    )
    if not tilt.applied:
        return deltas, biases, tilt
    deltas = vicon_deltas(track, windows, gravity_w=tilt.gravity_w)
    return deltas, resolve_window_biases(lin, deltas), tilt


@dataclass(frozen=True)
class Front:
    """Steps 1-2: the re-timed streams, the Vicon screen and fit.

    Before :func:`confirmed` (``spline`` None): ``vicon_rt`` lacks the screen's candidate
    intervals (the calibration's data) and ``calibration_spline`` is its
    ``CALIBRATION_SMOOTHING_HZ`` fit. After it: the intervals the IMU confirmed as motion are
    back, ``screen`` keeps only the others, and ``spline`` is the ground truth's fit.
    """

    where: str
    imu_clock: Retiming
    vicon_clock: Retiming
    imu_rt: ImuArrays
    vicon_rt: ViconArrays
    spline: ViconSpline | None
    screen: ViconScreen | None
    acc: np.ndarray
    gyro: np.ndarray
    sample_ok: np.ndarray
    vicon_all: ViconArrays | None = None
    calibration_spline: ViconSpline | None = None
    screened_spline: ViconSpline | None = None
    shared: ViconFront | None = None
    aiding: AidedVicon | None = None

    @property
    def clock_prior_s(self) -> float:
        """The record-stamp offset prior of the re-timed streams (``calibration.clock_prior_s``)."""
        return clock_prior_s(self.imu_rt, self.vicon_rt)


@dataclass
class ViconFront:
    """The recording-level part of the front: the Vicon re-timed, screened and fitted.

    It depends on the Vicon stream and the settings only, so the IMUs of one recording share
    it (:func:`vicon_front_of`, then ``front_of(imu, vicon, config, shared)``): the re-timing,
    the screen and its fixed fits are computed once per recording, and the ground truth's
    fits of the same Vicon samples (:meth:`fit`) once per distinct set of samples.

    Attributes:
        vicon: The stream it was computed from (``front_of`` checks it is the same object).
        config: The settings it was computed with.
        clock: The Vicon re-timing.
        vicon_all: The re-timed Vicon.
        vicon_rt: ``vicon_all`` without the screen's candidate intervals.
        calibration_spline: The ``CALIBRATION_SMOOTHING_HZ`` fit of ``vicon_rt`` (None: not
            screened).
        screened_spline: The screen's fit of ``vicon_all`` (None: not screened).
        screen: The screen (None: not screened).
    """

    vicon: ViconStream
    config: GroundTruthConfig
    clock: Retiming
    vicon_all: ViconArrays
    vicon_rt: ViconArrays
    calibration_spline: ViconSpline | None
    screened_spline: ViconSpline | None
    screen: ViconScreen | None
    _fits: dict[tuple[object, ...], ViconSpline] = field(default_factory=dict, repr=False)

    def fit(self, vicon: ViconArrays, smoothing: Smoothing) -> ViconSpline:
        """``fit_vicon(vicon, max_gap_s=config.max_gap_s, smoothing=smoothing)``, remembered.

        The same result as the call (a deterministic function of its inputs): a ``vicon``
        made of this front's re-timed samples (the same arrays) with the same ``valid`` mask
        gets the fit computed for the first IMU. Any other stream is fitted as asked.

        Raises:
            InterpolationError: The Vicon cannot be fitted (not remembered).
        """
        base = self.vicon_all
        if not (vicon.t is base.t and vicon.p is base.p and vicon.q_wxyz is base.q_wxyz):
            return fit_vicon(vicon, max_gap_s=self.config.max_gap_s, smoothing=smoothing)
        valid = None if vicon.valid is None else np.asarray(vicon.valid, bool).tobytes()
        key = (repr(smoothing), valid)
        if key not in self._fits:
            self._fits[key] = fit_vicon(vicon, max_gap_s=self.config.max_gap_s, smoothing=smoothing)
        return self._fits[key]


def vicon_front_of(vicon: ViconStream, config: GroundTruthConfig) -> ViconFront | None:
    """The recording-level front of ``vicon`` for every IMU of the recording, or None.

    None where it cannot be computed: each IMU's :func:`front_of` then computes its own and
    raises the error that names it (the same error as without sharing).
    """
    try:
        return _vicon_front(vicon, config, "")
    except (ValueError, RuntimeError):
        return None


def _vicon_front(vicon: ViconStream, config: GroundTruthConfig, where: str) -> ViconFront:
    """The Vicon re-timed, screened and fitted (errors name ``where``)."""
    vicon_t = np.asarray(vicon.t, dtype=np.float64)
    clock = _retimed(vicon_t, vicon, config, topic_of(vicon, "<vicon>"))
    vicon_all = ViconArrays.of(vicon, t=clock.t)
    vicon_rt, fit, screened, screen = _screened(vicon_all, config, where)
    return ViconFront(vicon, config, clock, vicon_all, vicon_rt, fit, screened, screen)


def front_of(
    imu: ImuStream,
    vicon: ViconStream,
    config: GroundTruthConfig,
    shared: ViconFront | None = None,
) -> Front:
    """Steps 1-2 for one IMU: its stamps re-timed, and the Vicon's (``shared``'s when given).

    ``shared`` (:func:`vicon_front_of` of the same ``vicon`` and ``config``) gives the same
    front without re-timing, screening and fitting the Vicon again; without it (or made from
    another stream or settings) the front computes its own.
    """
    where = f"IMU {topic_of(imu, '<imu>')} vs Vicon {topic_of(vicon, '<vicon>')}"
    t_stamp, acc_all, gyro_all, ok_all = _imu_arrays(imu)
    imu_clock = _retimed(t_stamp, imu, config, topic_of(imu, "<imu>"))
    if shared is None or shared.vicon is not vicon or shared.config != config:
        shared = _vicon_front(vicon, config, where)
    imu_rt = ImuArrays.of(imu, t=imu_clock.t)
    return Front(
        where,
        imu_clock,
        shared.clock,
        imu_rt,
        shared.vicon_rt,
        None,
        shared.screen,
        acc_all,
        gyro_all,
        ok_all,
        shared.vicon_all,
        shared.calibration_spline,
        shared.screened_spline,
        shared,
    )


def estimated_calibration(front: Front, config: GroundTruthConfig) -> Calibration:
    """The calibration on the Vicon without the screen's candidate intervals.

    Raises:
        GroundTruthError: The calibration failed (where the candidates are more than
            ``MAX_OUTLIER_SHARE`` of the Vicon, the error says so: a Vicon made of jumps).
    """
    try:
        return _calibrate(front.imu_rt, front.vicon_rt, config, front.calibration_spline)
    except GroundTruthError as exc:
        screen, vicon = front.screen, front.vicon_all
        if screen is not None and vicon is not None:
            share = _outlier_share(vicon, screen)
            if share > MAX_OUTLIER_SHARE:
                raise _outlier_error(front.where, share, screen) from exc
        raise


def _confirmed_screen(
    front: Front, calibration: Calibration, config: GroundTruthConfig
) -> ViconScreen:
    """The screen without the intervals the IMU confirms as motion (:func:`check_with_imu`)."""
    screen, vicon = front.screen, front.vicon_all
    assert screen is not None and vicon is not None
    screened = front.screened_spline
    assert screened is not None
    t_imu = calibration.vicon_time(front.imu_clock.t)
    imu_ok, _ = _mark_imu_dropouts(t_imu, front.sample_ok)
    check = check_with_imu(
        screen,
        vicon,
        screened,
        t_imu,
        front.gyro,
        front.acc,
        imu_ok,
        (calibration.R_HI, calibration.p_HI, config.gravity),
    )
    return screen.keeping(~check.confirmed)


def _fit(
    front: Front, vicon: ViconArrays, config: GroundTruthConfig, smoothing: Smoothing
) -> ViconSpline:
    """``fit_vicon`` of ``vicon`` with the settings' gap (remembered by a shared front)."""
    if front.shared is not None:
        return front.shared.fit(vicon, smoothing)
    return fit_vicon(vicon, max_gap_s=config.max_gap_s, smoothing=smoothing)


def confirmed(front: Front, calibration: Calibration, config: GroundTruthConfig) -> Front:
    """Step 3: the screen's intervals checked with the IMU, the ground truth's Vicon fit.

    Intervals the IMU confirms as motion are fitted as they are; the others are left out
    (their windows are ``vicon_outlier``). More than ``MAX_OUTLIER_SHARE`` of the Vicon
    inside them is an error.

    Raises:
        GroundTruthError: Too many outliers, or the Vicon cannot be fitted.
    """
    if front.spline is not None:
        return front
    screen, vicon = front.screen, front.vicon_rt
    try:
        if screen is not None and screen.intervals.size and front.vicon_all is not None:
            screen = _confirmed_screen(front, calibration, config)
            share = _outlier_share(front.vicon_all, screen)
            if share > MAX_OUTLIER_SHARE:
                raise _outlier_error(front.where, share, screen)
            all_valid = front.vicon_all.valid
            valid = np.ones(vicon.t.shape, bool) if all_valid is None else all_valid.astype(bool)
            vicon = ViconArrays.of(front.vicon_all, valid=valid & ~screen.inside(vicon.t))
        aiding = None
        if aiding_cycles(config.vicon_aiding) != (None, None):
            aiding = _aided(front, vicon, calibration, config)
        spline = _ground_truth_fit(front, vicon, aiding, config)
    except InterpolationError as exc:
        raise GroundTruthError(f"{front.where}: {exc}") from exc
    return replace(front, vicon_rt=vicon, spline=spline, screen=screen, aiding=aiding)


def _ground_truth_fit(
    front: Front, vicon: ViconArrays, aiding: AidedVicon | None, config: GroundTruthConfig
) -> ViconSpline:
    """The ground truth's fit: the aided kinds as they are, the others at their cut-offs.

    The ``vicon_smoothing_hz`` fit of the confirmed Vicon is made only where a kind is left
    unaided: its cut-off is that kind's (shared by a recording's IMUs, ``ViconFront``).
    """
    positions = aiding is not None and aiding.positions_aided
    rotations = aiding is not None and aiding.rotations_aided
    if aiding is None or not (positions or rotations):
        return _fit(front, vicon, config, config.vicon_smoothing_hz)
    position_hz: float | None = None
    rotation_hz: float | None = None
    if not (positions and rotations):
        position_hz, rotation_hz = _fit(front, vicon, config, config.vicon_smoothing_hz).smoothing
    smoothing = (None if positions else position_hz, None if rotations else rotation_hz)
    return fit_vicon(aiding.vicon, max_gap_s=config.max_gap_s, smoothing=smoothing)


def _aided(
    front: Front, vicon: ViconArrays, calibration: Calibration, config: GroundTruthConfig
) -> AidedVicon:
    """The confirmed Vicon aided by this IMU (``aiding``): cycles per window to Hz."""
    t_imu = calibration.vicon_time(front.imu_clock.t)
    imu_ok, _ = _mark_imu_dropouts(t_imu, front.sample_ok)
    window_s = config.window_intervals * float(np.median(np.diff(t_imu)))
    position, rotation = aiding_cycles(config.vicon_aiding)
    cutoffs = (
        None if position is None else position / window_s,
        None if rotation is None else rotation / window_s,
    )
    return aid_vicon(
        vicon,
        t_imu,
        front.gyro,
        front.acc,
        imu_ok,
        calibration.R_HI,
        calibration.p_HI,
        config.gravity,
        cutoffs,
        config.max_gap_s,
    )


@dataclass(frozen=True)
class Samples:
    """Step 4: the IMU samples inside the Vicon span, on the Vicon clock, and their track."""

    t: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    imu_ok: np.ndarray
    n_dropouts: int
    inside: np.ndarray
    track: PoseTrack
    smoothing: tuple[float | None, float | None] = (None, None)


def samples_of(front: Front, calibration: Calibration, config: GroundTruthConfig) -> Samples:
    if front.spline is None:
        raise GroundTruthError(f"{front.where}: internal: samples_of needs the confirmed front")
    t_all = calibration.vicon_time(front.imu_clock.t)
    lo, hi = _vicon_span(front.vicon_rt)
    inside = (t_all >= lo) & (t_all <= hi)
    n_needed = config.window_intervals + 1
    if inside.sum() < n_needed:
        raise GroundTruthError(
            f"{front.where}: only {int(inside.sum())} IMU samples fall inside the Vicon span "
            f"[{lo:.3f}, {hi:.3f}] s after the clock offset {calibration.time_offset_s:+.4f} s; "
            f"{n_needed} are needed for one window. Check the topics and clocks"
        )
    t = t_all[inside]
    imu_ok, n_dropouts = _mark_imu_dropouts(t, front.sample_ok[inside])
    track = transform_track(front.spline.evaluate(t), calibration.R_HI, calibration.p_HI)
    acc, gyro = front.acc[inside], front.gyro[inside]
    return Samples(t, acc, gyro, imu_ok, n_dropouts, inside, track, front.spline.smoothing)


def intrinsics_samples(
    front: Front, calibration: Calibration, config: GroundTruthConfig
) -> Samples:
    """The samples against a fixed-cut-off fit of the confirmed Vicon (the intrinsics' truth).

    The intrinsics regression compares the IMU with rates and specific forces differentiated
    from the track, low-passed alike on both sides (``INTRINSICS_SMOOTHING_HZ``; the
    accelerometer is low-passed at its position cut-off): the labels' ``"auto"`` fit keeps
    the Vicon's noise up to where the motion ends, which the second derivative turns into
    regression noise. Not the calibration's (8, 6) Hz: there the truth's chain (world-frame
    acceleration turned by a rotation smoothed at another cut-off) is not the IMU-frame
    low-pass of the measurement, an error of the accelerometer's gravity column shared by
    the recordings (docs/GROUNDTRUTH.md, "The intrinsics stage").
    """
    if front.spline is None:
        raise GroundTruthError(f"{front.where}: internal: intrinsics need the confirmed front")
    try:
        spline = _fit(front, front.vicon_rt, config, INTRINSICS_SMOOTHING_HZ)
    except InterpolationError as exc:
        raise GroundTruthError(f"{front.where}: {exc}") from exc
    return samples_of(replace(front, spline=spline), calibration, config)


def own_intrinsics(
    samples: Samples, calibration: Calibration, config: GroundTruthConfig, label: str
) -> intr.RecordingIntrinsics:
    """The recording's intrinsics against its track (level gravity; the fit solves the tilt)."""
    return intr.estimate_recording(
        samples.t,
        samples.acc,
        samples.gyro,
        samples.track,
        calibration.R_HI,
        config.gravity,
        valid=samples.imu_ok & samples.track.valid,
        smoothing=samples.smoothing,
        label=label,
    )


def _lever_arm(
    calibration: Calibration, own: intr.RecordingIntrinsics, config: GroundTruthConfig
) -> tuple[Calibration, str]:
    """The calibration with the intrinsics fit's lever arm, and what was done."""
    shift, std = own.lever_arm_correction_m, own.lever_arm_std_m
    if not config.estimate_lever_arm or not np.isfinite(shift).all():
        return calibration, "lever arm not estimated"
    if std.max() > LEVER_ARM_REFINE_MAX_STD_M:
        return calibration, f"lever arm kept: standard error {1e3 * std.max():.1f} mm"
    if np.linalg.norm(shift) > LEVER_ARM_REFINE_MAX_M:
        return calibration, (
            f"lever arm kept: the intrinsics fit moves it by {1e3 * np.linalg.norm(shift):.0f} "
            f"mm (more than {1e3 * LEVER_ARM_REFINE_MAX_M:.0f} mm): check the calibration"
        )
    refined = replace(
        calibration,
        p_HI=calibration.p_HI + shift,
        lever_arm_std_m=float(std.max()),
        method=calibration.method + "+lever-arm-with-intrinsics",
    )
    return refined, f"lever arm moved {1e3 * np.linalg.norm(shift):.1f} mm"


def _rotation(
    calibration: Calibration, own: intr.RecordingIntrinsics
) -> tuple[Calibration, intr.RecordingIntrinsics, str]:
    """``R_HI`` turned so that the gyroscope's E is symmetric, and the estimates with it."""
    gyro = own.gyro
    if gyro is None or not gyro.excited.all():
        return calibration, own, "rotation kept: gyro intrinsics not fully excited"
    theta = gyro.absorbed_rotation_rad
    angle_deg = float(np.degrees(np.linalg.norm(theta)))
    if np.linalg.norm(theta) > ROTATION_REFINE_MAX_RAD:
        return (
            calibration,
            own,
            (
                f"rotation kept: the gyro fit turns it by {angle_deg:.2f} deg (more than "
                f"{np.degrees(ROTATION_REFINE_MAX_RAD):.1f} deg): check the calibration"
            ),
        )
    refined = replace(
        calibration,
        R_HI=calibration.R_HI @ so3.exp(-theta),
        method=calibration.method + "+rotation-with-intrinsics",
    )
    return (
        refined,
        own.rotated(-theta),
        f"rotation turned {angle_deg:.3f} deg",
    )


def refined_calibration(
    calibration: Calibration, own: intr.RecordingIntrinsics, config: GroundTruthConfig
) -> tuple[Calibration, intr.RecordingIntrinsics, str]:
    """An estimated calibration refined with the recording's intrinsics fit.

    The lever arm takes the accelerometer fit's correction (:data:`LEVER_ARM_REFINE_MAX_STD_M`,
    :data:`LEVER_ARM_REFINE_MAX_M`); ``R_HI`` is turned by the gyroscope's absorbed rotation,
    so that the gyroscope's E is symmetric (the IMU frame is the gyro triad's, the same in
    every recording: the rotation a cross-axis error adds to the rate alignment, which
    depends on the motion, is removed), and the estimates are turned with it.

    Returns:
        The calibration, the estimates in its frame, and what was done.
    """
    calibration, lever = _lever_arm(calibration, own, config)
    calibration, own, rotation = _rotation(calibration, own)
    return calibration, own, f"{lever}; {rotation}"
