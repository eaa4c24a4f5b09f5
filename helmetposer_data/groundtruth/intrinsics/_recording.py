"""Both sensors of one recording, and of one device over its recordings (the pipeline hook).

:func:`estimate_recording` runs the gyroscope and the accelerometer fit of one IMU of one
recording against its Vicon pose track. The accelerometer fit also solves, jointly with E,
a correction of the lever arm ``p_HI`` and the world tilt (two angles) the truth was built
with: both enter the true specific force, and an error of either would otherwise leak into
E (a 16 mm lever-arm error, what the calibration's own fit makes when the accelerometer has
2 % cross-axis errors, moves E by 0.4 %; a 0.1 deg tilt by 0.01 %). The gyroscope's
g-sensitivity (``gyro = M omega + G f + b``) is not estimated: its gravity part is nearly
collinear with E in the integrated fit (the change of gravity in the IMU frame is linear in
the rotation, the integrated rate), and solving it jointly made E worse on the twin
(docs/GROUNDTRUTH.md); it stays in the corrected gyro labels.

:func:`combine_recordings` pools one device's recordings (:func:`combine_device` per
sensor: random effects, so that recordings that disagree beyond their standard errors are
weighted more equally and the device's standard error covers its error) into a
:class:`DeviceIntrinsics` in the device's gyro frame (each recording turned so that its
gyroscope's E is symmetric, :meth:`RecordingIntrinsics.in_gyro_frame`);
:meth:`RecordingIntrinsics.correction` gives the matrices a recording's measurements are
corrected with (the device's whole E turned into the recording's frame by its own gyro
rotation, :func:`device_correction`).

Why the whole E (issue 14 item 3, "corrected labels unbiased"): in the gyro frame the
accelerometer's antisymmetric part is the accelerometer-to-gyroscope misalignment, a
property of the device like its symmetric part. Taking it from each recording instead
(before: the device's symmetric part plus the recording's own absorbed rotation) kept that
recording's own estimation error in the gravity column (an upright head's accelerometer
sees gravity on one axis, so that column is the least determined, 0.05-0.2 % per 120 s
recording): its error times g is the corrected label's offset, and a recording's error
did not average out over the recordings. Pooled in the gyro frame it has the device's
standard error; what is left per recording is the gyro frame's own error (the gyro's
antisymmetric standard error, smaller).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from helmetposer_data.groundtruth.intrinsics._model import (
    IntrinsicsError,
    IntrinsicsEstimate,
    IntrinsicsReport,
    NotExcitedError,
    Sensor,
    TrackLike,
)
from helmetposer_data.groundtruth.intrinsics._pooling import DEFAULT_TAU_METHOD, TauMethod
from helmetposer_data.groundtruth.intrinsics._truth import (
    gravity_vector,
    lever_arm_jacobian,
    tilt_jacobian,
    truth_from_track,
)

#: Shared truth parameters of the accelerometer fit: lever arm (3, [m]), then tilt (2, [rad]).
LEVER_ARM = slice(0, 3)
TILT = slice(3, 5)


@dataclass(frozen=True)
class RecordingIntrinsics:
    """The intrinsics of one IMU estimated from one recording.

    Attributes:
        gyro: Gyroscope estimate, or None when the recording cannot determine it.
        accel: Accelerometer estimate (``truth_correction``: lever arm [m], tilt [rad]), or
            None.
        problems: Why a sensor has no estimate (messages naming the recording).
        label: Where it comes from (e.g. ``"A_w/livox"``).
    """

    gyro: IntrinsicsEstimate | None
    accel: IntrinsicsEstimate | None
    problems: tuple[str, ...] = ()
    label: str = ""

    @property
    def lever_arm_correction_m(self) -> np.ndarray:
        """(3,) correction of the lever arm the truth was built with [m] (NaN: none)."""
        if self.accel is None or self.accel.truth_correction.size < 3:
            return np.full(3, np.nan)
        return np.asarray(self.accel.truth_correction[LEVER_ARM].copy())

    @property
    def lever_arm_std_m(self) -> np.ndarray:
        """(3,) its standard errors [m] (NaN: none)."""
        if self.accel is None or self.accel.truth_correction_std.size < 3:
            return np.full(3, np.nan)
        return np.asarray(self.accel.truth_correction_std[LEVER_ARM].copy())

    @property
    def tilt_rad(self) -> np.ndarray:
        """(2,) residual world tilt (about x, y) the accelerometer fit found [rad] (NaN: none)."""
        if self.accel is None or self.accel.truth_correction.size < 5:
            return np.full(2, np.nan)
        return np.asarray(self.accel.truth_correction[TILT].copy())

    def estimate(self, sensor: Sensor) -> IntrinsicsEstimate | None:
        """The estimate of ``sensor``."""
        return self.gyro if sensor == "gyro" else self.accel

    @property
    def gyro_rotation_rad(self) -> np.ndarray:
        """(3,) the gyroscope's absorbed rotation: this frame's offset from the gyro triad's.

        Zero when there is no gyro estimate (the frame is then taken as the gyro's).
        """
        if self.gyro is None:
            return np.zeros(3)
        return np.asarray(self.gyro.absorbed_rotation_rad)

    def in_gyro_frame(self) -> RecordingIntrinsics:
        """Both estimates in the frame in which the gyroscope's E is symmetric.

        The frame every recording of a device shares (``R_HI`` turned by the gyro's
        absorbed rotation, as ``compute_ground_truth`` refines it), so that estimates of
        several recordings can be pooled element by element.
        """
        return self.rotated(-self.gyro_rotation_rad)

    def rotated(self, phi: np.ndarray) -> RecordingIntrinsics:
        """Both estimates in the IMU frame turned by ``Exp(phi)`` (``R_HI -> R_HI Exp(phi)``).

        The lever arm (helmet frame) and the tilt (world frame) do not change.
        """
        return replace(
            self,
            gyro=None if self.gyro is None else self.gyro.rotated(phi),
            accel=None if self.accel is None else self.accel.rotated(phi),
        )

    def correction(
        self, device: DeviceIntrinsics | None = None
    ) -> tuple[dict[Sensor, np.ndarray], dict[Sensor, str]]:
        """The E to correct each sensor's measurements with, and where it comes from.

        With a device estimate (in the device's gyro frame, :func:`combine_recordings`):
        the device's whole E turned into this recording's frame by its own gyro rotation
        (:func:`device_correction`; a recording whose calibration was refined with its
        intrinsics is already in its gyro frame, the turn is then ~0); without one: this
        recording's own E. Held elements are 0
        (an estimate that holds all, :meth:`IntrinsicsEstimate.all_held`, corrects with
        E = 0); the source names them (``"recording; held at 0: all"``,
        ``"recording; held at 0: xz yz zz"``).

        Raises:
            IntrinsicsError: A sensor has neither (the message names the recording).
        """
        matrices: dict[Sensor, np.ndarray] = {}
        sources: dict[Sensor, str] = {}
        for sensor in ("gyro", "accel"):
            own = self.estimate(sensor)
            pooled = None if device is None else device.estimate(sensor)
            if pooled is not None:
                matrices[sensor] = device_correction(pooled, self.gyro)
                sources[sensor] = f"device ({pooled.n_recordings} recordings)"
                if self.gyro is not None:
                    sources[sensor] += " in the recording's gyro frame"
                sources[sensor] += _held_note(pooled)
            elif own is not None:
                matrices[sensor] = own.E.copy()
                sources[sensor] = "recording" + _held_note(own)
            else:
                why = "; ".join(self.problems) or "not estimated"
                raise IntrinsicsError(
                    f"{self.label or 'recording'}: no {sensor} intrinsics to correct with ({why}); "
                    "prepare it together with other recordings of the same device "
                    "(prepare_root combines them) or use corrected_labels=False"
                )
        return matrices, sources

    def to_dict(self) -> dict[str, object]:
        """JSON-friendly summary (the estimates' ``to_dict``, lever arm and tilt figures)."""
        return {
            "label": self.label,
            "gyro": None if self.gyro is None else self.gyro.to_dict(),
            "accel": None if self.accel is None else self.accel.to_dict(),
            "problems": list(self.problems),
            "lever_arm_correction_mm": _listed(1e3 * self.lever_arm_correction_m),
            "lever_arm_std_mm": _listed(1e3 * self.lever_arm_std_m),
            "tilt_deg": _listed(np.degrees(self.tilt_rad)),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> RecordingIntrinsics:
        """Inverse of :meth:`to_dict` (e.g. from a prepared file's report).

        Raises:
            IntrinsicsError: Not such a summary.
        """
        estimates: dict[str, IntrinsicsEstimate | None] = {}
        for sensor in ("gyro", "accel"):
            value = data.get(sensor)
            estimates[sensor] = (
                None
                if value is None
                else IntrinsicsEstimate.from_dict(cast(Mapping[str, object], value))
            )
        problems = data.get("problems", [])
        return cls(
            gyro=estimates["gyro"],
            accel=estimates["accel"],
            problems=tuple(str(p) for p in cast(list[object], problems)),
            label=str(data.get("label", "")),
        )


@dataclass(frozen=True)
class DeviceIntrinsics:
    """One device's intrinsics pooled over its recordings (:func:`combine_recordings`).

    Attributes:
        gyro: Combined gyroscope estimate (None: no recording determined it).
        accel: Combined accelerometer estimate (None: no recording determined it).
        label: The device (e.g. ``"livox"``).
        recordings: Labels of the recordings combined.
    """

    gyro: IntrinsicsEstimate | None
    accel: IntrinsicsEstimate | None
    label: str = ""
    recordings: tuple[str, ...] = ()

    def estimate(self, sensor: Sensor) -> IntrinsicsEstimate | None:
        """The combined estimate of ``sensor``."""
        return self.gyro if sensor == "gyro" else self.accel

    def to_dict(self) -> dict[str, IntrinsicsReport | str | list[str] | None]:
        """JSON-friendly summary."""
        return {
            "label": self.label,
            "recordings": list(self.recordings),
            "gyro": None if self.gyro is None else self.gyro.to_dict(),
            "accel": None if self.accel is None else self.accel.to_dict(),
        }


def device_correction(
    device: IntrinsicsEstimate, recording_gyro: IntrinsicsEstimate | None
) -> np.ndarray:
    """The E to correct one recording with: the device's E turned into the recording's frame.

    Args:
        device: :func:`combine_recordings`' estimate of a sensor, in the device's gyro frame.
        recording_gyro: That recording's own gyro estimate in its calibration's frame (its
            absorbed rotation is the frame's offset from the gyro triad's); None: the frame
            is taken as the gyro's.

    Returns:
        (3,3) ``(I + E_device) Exp(theta) - I`` with ``theta`` the recording's gyro rotation
        (held elements of the device stay 0).
    """
    if recording_gyro is not None and recording_gyro.sensor != "gyro":
        raise IntrinsicsError(
            f"device_correction needs the recording's gyro estimate, got the "
            f"{recording_gyro.sensor} of {recording_gyro.label!r}"
        )
    theta = np.zeros(3) if recording_gyro is None else recording_gyro.absorbed_rotation_rad
    return np.asarray(device.rotated(theta).E)


def _held_note(est: IntrinsicsEstimate) -> str:
    """``"; held at 0: xz yz"`` (``"all"`` when every element is held), or ``""``."""
    held = est.held
    if not held:
        return ""
    return "; held at 0: " + ("all" if len(held) == 9 else " ".join(held))


def _listed(values: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in values]


def estimate_recording(
    t: np.ndarray,
    acc: np.ndarray,
    gyro: np.ndarray,
    track: TrackLike,
    R_HI: np.ndarray,
    gravity: float | np.ndarray,
    *,
    valid: np.ndarray | None = None,
    smoothing: tuple[float | None, float | None] = (None, None),
    label: str = "",
) -> RecordingIntrinsics:
    """Gyroscope and accelerometer intrinsics of one IMU of one recording.

    Args:
        t: (N,) sample times on the Vicon clock [s].
        acc: (N,3) measured specific force [m/s^2].
        gyro: (N,3) measured angular rate [rad/s].
        track: The IMU-frame pose track at ``t`` (with ``a`` and ``alpha_body``).
        R_HI: (3,3) the calibration's rotation (for the lever-arm Jacobian).
        gravity: Gravity magnitude or (3,) world gravity the truth is built with.
        valid: (N,) samples to use.
        smoothing: ``(position_hz, rotation_hz)`` cut-offs of the Vicon fit the track comes
            from (``interpolation.smoothing_cutoffs``): the accelerometer (mostly position
            driven) is low-passed like the positions, the gyroscope like the rotations, so
            that both sides of each fit have the same spectrum.
        label: Name of the recording and IMU (e.g. ``"A_w/livox"``).

    Returns:
        The estimates. A sensor whose data are usable but excite no element gets an
        estimate that holds all (:meth:`IntrinsicsEstimate.all_held`, E = 0; real EuRoC's
        accelerometer); one whose data cannot be used at all (too short, no truth) is
        None. Either way the reason is in ``problems``.
    """
    from helmetposer_data.groundtruth.intrinsics import estimate_intrinsics

    omega_I, f_I = truth_from_track(track, gravity)
    g_W = gravity_vector(gravity)
    shared = np.concatenate([lever_arm_jacobian(track, R_HI), tilt_jacobian(track, g_W)], axis=2)
    problems: list[str] = []
    results: dict[str, IntrinsicsEstimate | None] = {}
    position_hz, rotation_hz = smoothing
    fits = (
        ("gyro", gyro, omega_I, None, rotation_hz),
        ("accel", acc, f_I, shared, position_hz),
    )
    for sensor, meas, truth, jac, prefilter in fits:
        try:
            results[sensor] = estimate_intrinsics(
                t,
                meas,
                truth,
                sensor=cast(Sensor, sensor),
                valid=valid,
                truth_jacobian=jac,
                meas_lowpass_hz=prefilter,
                label=f"{label}/{sensor}" if label else sensor,
            )
        except NotExcitedError as exc:
            # usable data, nothing separable: every element held (E = 0), not a failure
            results[sensor] = IntrinsicsEstimate.all_held(
                cast(Sensor, sensor),
                n_samples=exc.n_samples,
                n_segments=exc.n_segments,
                label=f"{label}/{sensor}" if label else sensor,
            )
            problems.append(f"{exc} (all {sensor} elements held at 0)")
        except IntrinsicsError as exc:
            results[sensor] = None
            problems.append(str(exc))
    return RecordingIntrinsics(results["gyro"], results["accel"], tuple(problems), label)


def combine_recordings(
    recordings: Sequence[RecordingIntrinsics],
    *,
    label: str = "",
    method: TauMethod = DEFAULT_TAU_METHOD,
) -> DeviceIntrinsics:
    """Pool one device's per-recording estimates, per sensor (:func:`combine_device`).

    Each recording is first turned into its gyro frame (:meth:`RecordingIntrinsics.in_gyro_frame`),
    so the result is in the device's gyro frame, where the accelerometer's antisymmetric
    part (its misalignment to the gyroscope) is a device property too (module docstring).
    Recordings without an estimate of a sensor are left out of that sensor (and out of
    ``recordings`` when they have none); a sensor no recording determined stays None.
    ``method``: the estimator of the between-recording variance of :func:`combine_device`
    (random effects, Paule-Mandel by default; ``"none"``: the fixed-effect combination).
    """
    from helmetposer_data.groundtruth.intrinsics import combine_device

    framed = [r.in_gyro_frame() for r in recordings]
    pooled: dict[str, IntrinsicsEstimate | None] = {}
    for sensor in ("gyro", "accel"):
        found = [e for r in framed if (e := r.estimate(sensor)) is not None]
        try:
            pooled[sensor] = combine_device(found, label=label, method=method) if found else None
        except IntrinsicsError:
            pooled[sensor] = None
    used = tuple(r.label for r in recordings if r.gyro is not None or r.accel is not None)
    return DeviceIntrinsics(pooled["gyro"], pooled["accel"], label, used)
