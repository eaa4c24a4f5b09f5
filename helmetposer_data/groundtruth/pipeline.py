"""The pipeline in order: :func:`compute_ground_truth`, :func:`survey_recording`, both at once.

See :mod:`helmetposer_data.groundtruth` for the steps.
"""

from __future__ import annotations

import numpy as np

from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import intrinsics as intr
from helmetposer_data.groundtruth._labels import (
    build_report,
    calibration_summary,
    corrected_labels,
    corrected_summary,
    denoised_track,
)
from helmetposer_data.groundtruth._model import (
    GroundTruth,
    GroundTruthError,
    HelmetCalibration,
    RecordingSurvey,
)
from helmetposer_data.groundtruth._stages import (
    Front,
    ViconFront,
    confirmed,
    estimated_calibration,
    front_of,
    intrinsics_samples,
    own_intrinsics,
    refined_calibration,
    samples_of,
    solve_labels,
    vicon_front_of,
)
from helmetposer_data.groundtruth.aiding import aiding_summary
from helmetposer_data.groundtruth.biases import vicon_deltas
from helmetposer_data.groundtruth.calibration import Calibration
from helmetposer_data.groundtruth.preintegration import (
    PreintegrationError,
    make_windows,
    preintegrate,
)
from helmetposer_data.groundtruth.screening import reason_codes
from helmetposer_data.streams import ImuStream, ViconStream, topic_of

__all__ = [
    "SurveyedRecording",
    "ViconFront",
    "compute_ground_truth",
    "survey_recording",
    "vicon_front",
]


def vicon_front(vicon: ViconStream, config: GroundTruthConfig | None = None) -> ViconFront | None:
    """The Vicon's part of the pipeline, computed once for every IMU of a recording.

    The Vicon re-timing, its screen and fixed fits (and, remembered as the IMUs ask for them,
    the ground truth's fits of the same samples) depend on the Vicon and the settings only.
    Pass the result as ``vicon_front=`` to :func:`compute_ground_truth`,
    :func:`survey_recording` or :class:`SurveyedRecording` of each IMU of the recording (the
    same ``vicon`` object and ``config``): the same results, the Vicon work done once.

    Returns:
        The shared front, or None where the Vicon cannot give one (then each IMU computes its
        own and raises the error that names it).
    """
    return vicon_front_of(vicon, GroundTruthConfig() if config is None else config)


def _survey(
    front: Front, config: GroundTruthConfig, name: str
) -> tuple[RecordingSurvey, Front | None]:
    """The survey of one IMU from its front, and the front confirmed with its calibration.

    The confirmed front (None where the survey did not confirm: no intrinsics, or a failed
    calibration) lets :class:`SurveyedRecording` reuse the IMU confirmation and the fit.
    """
    try:
        calibration = estimated_calibration(front, config)
    except GroundTruthError as exc:
        return RecordingSurvey(None, None, front.clock_prior_s, str(exc)), None
    own, lever, confirmed_front = None, "", None
    if config.intrinsics == "estimate":
        confirmed_front = confirmed(front, calibration, config)
        samples = intrinsics_samples(confirmed_front, calibration, config)
        own = own_intrinsics(samples, calibration, config, name)
        # The paper labels take this calibration whatever the intrinsics mode (issue 14), so
        # the survey reports it unrefined; compute_ground_truth refines it for the corrected
        # labels from (calibration, intrinsics) alone.
        _, _, lever = refined_calibration(calibration, own, config)
    return RecordingSurvey(calibration, own, front.clock_prior_s, "", lever), confirmed_front


def survey_recording(
    imu: ImuStream,
    vicon: ViconStream,
    config: GroundTruthConfig | None = None,
    *,
    vicon_front: ViconFront | None = None,
) -> RecordingSurvey:
    """Calibration and (with ``config.intrinsics == "estimate"``) intrinsics of one IMU.

    What :func:`compute_ground_truth` does before the labels, without them: prepare's
    first pass, whose calibrations and intrinsics are compared and combined over the
    dataset before the labels are solved (``prepare.helmet``). A failed calibration is
    returned (``error``), not raised. :class:`SurveyedRecording` gives the same survey and
    then the labels from the same re-timed streams. ``vicon_front``: :func:`vicon_front` of
    the same Vicon and settings (the same result, the Vicon's work shared between IMUs).

    Raises:
        GroundTruthError: The streams cannot give ground truth at all (Vicon unusable, no
            overlap), whatever the calibration.
    """
    config = GroundTruthConfig() if config is None else config
    front = front_of(imu, vicon, config, vicon_front)
    return _survey(front, config, topic_of(imu, "<imu>"))[0]


class SurveyedRecording:
    """One IMU against the Vicon: the survey, then the labels, re-timing the streams once.

    ``SurveyedRecording(imu, vicon, config).survey`` is :func:`survey_recording`'s result
    (the same code on the same front) and :meth:`ground_truth` is
    :func:`compute_ground_truth` (same arguments, same numbers) without re-timing and
    screening the streams again: prepare's single pass reads a bag once, surveys it and
    builds its file. ``vicon_front``: :func:`vicon_front` of the same Vicon and settings,
    shared by the recording's IMUs (the same results).

    Raises:
        GroundTruthError: (constructor) The streams cannot give ground truth at all.
    """

    def __init__(
        self,
        imu: ImuStream,
        vicon: ViconStream,
        config: GroundTruthConfig | None = None,
        *,
        vicon_front: ViconFront | None = None,
    ) -> None:
        self.config = GroundTruthConfig() if config is None else config
        self._name = topic_of(imu, "<imu>")
        self._front = front_of(imu, vicon, self.config, vicon_front)
        self.survey, self._confirmed = _survey(self._front, self.config, self._name)

    def ground_truth(
        self,
        calibration: Calibration | HelmetCalibration | None = None,
        *,
        intrinsics: intr.RecordingIntrinsics | None = None,
        device: intr.DeviceIntrinsics | None = None,
    ) -> GroundTruth:
        """:func:`compute_ground_truth` of this IMU with these inputs.

        Without a calibration it takes the survey's (the same estimate on the same front, so
        the calibration is not solved twice), and with it the survey's intrinsics and its
        confirmed front.
        """
        front = self._front
        own = self.survey.calibration
        if calibration is None and own is not None:
            calibration = own
            if intrinsics is None and self.config.intrinsics == "estimate":
                intrinsics = self.survey.intrinsics
            front = self._confirmed or front
        return _ground_truth(front, self.config, calibration, intrinsics, device, self._name)


def compute_ground_truth(
    imu: ImuStream,
    vicon: ViconStream,
    config: GroundTruthConfig | None = None,
    calibration: Calibration | HelmetCalibration | None = None,
    *,
    intrinsics: intr.RecordingIntrinsics | None = None,
    device: intr.DeviceIntrinsics | None = None,
    vicon_front: ViconFront | None = None,
) -> GroundTruth:
    """Ground-truth pre-integration terms and biases of one IMU against the Vicon.

    Args:
        imu: ``bag.ImuSamples`` (or any :class:`~helmetposer_data.streams.ImuStream`:
            ``t``, ``acc``, ``gyro``, optional ``valid``, ``topic``, ``t_record``, ``seq``).
        vicon: ``bag.ViconPoses`` (or any :class:`~helmetposer_data.streams.ViconStream`:
            ``t``, ``p``, ``q_wxyz``, optional ``valid``, ``topic``, ``t_record``, ``seq``).
        config: Settings; defaults to ``GroundTruthConfig()``.
        calibration: A known calibration (its clock refers to the re-timed stamps, which keep
            the mean stamp); estimated with ``calibrate`` when None. A given calibration is
            used as is (its lever arm is not refined). A :class:`HelmetCalibration` (the
            helmet's, from other recordings) gets this recording's clock from its
            record-stamp prior. The paper labels use this calibration in every intrinsics
            mode (issue 14: they do not depend on it); with intrinsics estimated here, it is
            refined by the intrinsics fit (lever arm, gyro frame) for the corrected labels
            only (``report["intrinsics"]["refined_calibration"]``,
            ``report["corrected"]["calibration"]``).
        intrinsics: The recording's own intrinsics estimated with this calibration (in its
            frame: ``GroundTruth.intrinsics`` of an earlier run); estimated here when None
            and ``config.intrinsics == "estimate"``.
        device: The device's intrinsics over its recordings
            (``intrinsics.combine_recordings``): the corrected labels use its symmetric
            part with this recording's absorbed rotation; without it, the recording's own.
        vicon_front: :func:`vicon_front` of the same ``vicon`` and ``config``, shared by the
            IMUs of the recording: the same result without the Vicon's re-timing, screen and
            fits computed again (ignored when made from another stream or settings).

    Returns:
        The :class:`GroundTruth`. Its ``report`` holds: ``n_samples``, ``n_samples_dropped``
        (outside the Vicon span), ``n_bad_imu_samples``, ``n_imu_dropouts``, ``n_windows``,
        ``n_valid``, ``n_invalid``, invalid-window counts by cause (``n_invalid_vicon_gap``,
        ``n_invalid_imu``, ``n_invalid_nonfinite``, ``n_invalid_vicon_outlier``,
        ``n_invalid_residual_outlier``, ``n_not_converged``; a window can have several
        causes), ``n_by_reason`` (one reason per window) and the ``reasons`` mapping,
        ``n_vicon_gaps``, ``vicon_gaps`` (list of [start, end]), ``retiming`` (per stream:
        applied, jitter removed [ms], missing frames), ``world_tilt`` (applied, deg, 1-sigma),
        ``clock_drift_ppm``, ``clock_prior_s``, ``vicon_screen`` (outlier samples and
        intervals), median/95th-percentile residuals, median ``cond``, max ``n_iter``, the
        mean and std of the per-window biases, the calibration summary, the config
        fingerprint, ``corrected_labels``, and with intrinsics ``intrinsics`` (the estimates,
        lever arm and tilt of the fit, ``lever_arm``: what became of its correction) and
        ``corrected`` (the E used and where it comes from).

    Raises:
        GroundTruthError: Calibration failed, too few samples overlap the Vicon data, the
            Vicon data cannot be interpolated, or corrected labels were asked for and no
            intrinsics could be estimated.
    """
    config = GroundTruthConfig() if config is None else config
    front = front_of(imu, vicon, config, vicon_front)
    return _ground_truth(front, config, calibration, intrinsics, device, topic_of(imu, "<imu>"))


def _ground_truth(
    front: Front,
    config: GroundTruthConfig,
    calibration: Calibration | HelmetCalibration | None,
    intrinsics: intr.RecordingIntrinsics | None,
    device: intr.DeviceIntrinsics | None,
    name: str,
) -> GroundTruth:
    """:func:`compute_ground_truth` from the (unconfirmed) front of the streams."""
    if isinstance(calibration, HelmetCalibration):
        calibration = calibration.for_prior(front.clock_prior_s)
    elif calibration is None:
        calibration = estimated_calibration(front, config)
    front = confirmed(front, calibration, config)
    # The paper labels use this calibration whatever the intrinsics mode (issue 14): the
    # intrinsics fit's refinement serves the corrected labels only.
    samples = samples_of(front, calibration, config)
    if config.intrinsics == "estimate" and intrinsics is None:
        intrinsics = own_intrinsics(
            intrinsics_samples(front, calibration, config),
            calibration,
            config,
            name,
        )
    # The accelerometer's E is fitted with a lever-arm correction and the gyro's E is made
    # symmetric by turning R_HI: the corrected labels use that refined calibration and the
    # estimates in its frame. A function of (calibration, intrinsics) only, so prepare's
    # second pass (both given) gets the first pass's.
    refined, framed, lever = calibration, intrinsics, ""
    if intrinsics is not None:
        refined, framed, lever = refined_calibration(calibration, intrinsics, config)
    t, imu_ok = samples.t, samples.imu_ok
    assert front.spline is not None  # confirmed
    try:
        windows = make_windows(t, config.window_intervals)
    except PreintegrationError as exc:
        raise GroundTruthError(f"{front.where}: {exc}") from exc
    # Bad IMU samples are zeroed for integration: their windows are flagged anyway and the
    # NaN would only spread into the Jacobians of the neighbours' quality figures.
    acc_int = np.where(imu_ok[:, None], samples.acc, 0.0)
    gyro_int = np.where(imu_ok[:, None], samples.gyro, 0.0)
    preint = preintegrate(t, acc_int, gyro_int, windows, scheme=config.scheme)
    sol = solve_labels(
        t,
        acc_int,
        gyro_int,
        imu_ok,
        samples.track,
        windows,
        preint,
        front.screen,
        front.spline,
        config,
    )
    reasons = reason_codes(sol.flags)
    valid = reasons == 0
    denoised = denoised_track(windows, sol.biases, valid, config)
    corrected = None
    if config.corrected_labels:
        deltas = sol.deltas
        if refined is not calibration:
            # Same clock, same samples and windows; the refined R_HI and lever arm move the
            # track: its deltas with the paper solution's gravity (tilt).
            track = samples_of(front, refined, config).track
            deltas = vicon_deltas(track, windows, gravity_w=sol.tilt.gravity_w)
        corrected = corrected_labels(
            t,
            acc_int,
            gyro_int,
            windows,
            deltas,
            valid,
            config,
            framed,
            device,
            front.where,
        )
    report = build_report(
        config, calibration, samples.track, windows, sol, reasons, imu_ok, samples.n_dropouts
    )
    report["n_samples_dropped"] = int((~samples.inside).sum())
    report["vicon_smoothing_hz"] = [None if c is None else round(c, 2) for c in samples.smoothing]
    report["vicon_aiding"] = aiding_summary(front.aiding)
    report["retiming"] = {"imu": front.imu_clock.summary(), "vicon": front.vicon_clock.summary()}
    report["clock_prior_s"] = front.clock_prior_s
    report["corrected_labels"] = config.corrected_labels
    if intrinsics is not None:
        report["intrinsics"] = {
            **intrinsics.to_dict(),
            "lever_arm": lever,
            "refined_calibration": calibration_summary(refined),
        }
    if corrected is not None:
        report["corrected"] = {
            **corrected_summary(corrected, valid),
            "calibration": calibration_summary(refined),
        }
    return GroundTruth(
        config=config,
        calibration=calibration,
        t=t,
        acc=samples.acc,
        gyro=samples.gyro,
        track=samples.track,
        windows=windows,
        preint=preint,
        alpha_gt=sol.deltas.alpha,
        beta_gt=sol.deltas.beta,
        gamma_gt_wxyz=sol.deltas.gamma_wxyz,
        biases=sol.biases,
        bias_acc_denoised=denoised[:, :3],
        bias_gyro_denoised=denoised[:, 3:],
        valid=valid,
        imu_valid=imu_ok,
        report=report,
        reasons=reasons,
        imu_index=np.flatnonzero(samples.inside),
        gravity_w=sol.tilt.gravity_w,
        intrinsics=intrinsics,
        corrected=corrected,
    )
