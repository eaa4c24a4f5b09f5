"""The synthetic HelmetPoser twin: real ROS1 bags with known truth.

The real recordings cannot be downloaded everywhere the project is built and tested, so
this module simulates them: a subject walking, running or climbing stairs around a
Vicon room with a helmet carrying the two IMUs. It writes

- ``A_w.bag``: a ROS1 bag written with ``rosbags.rosbag1.Writer`` (chunk compression
  none, bz2 or lz4) holding ``/livox/imu`` and ``/vectorNAV/IMU`` (``sensor_msgs/msg/Imu``,
  200 Hz) and ``/vicon/helmet`` (``geometry_msgs/msg/PoseStamped`` or
  ``geometry_msgs/msg/TransformStamped``, 50 Hz), with header stamps and bag record stamps;
- ``A_w.truth.npz``: everything that was simulated (see the key list below).

The head motion is an analytic function of time (:class:`HeadTrajectory`): positions,
Euler angles and all their first and second time derivatives are computed in closed form
(forward-mode differentiation of the formulas), so the simulated gyroscope and
accelerometer are exactly consistent with the trajectory:
``omega_I = R_HI^T omega_H`` and
``f_I = R_WI^T (a_WI - g_W)``, ``a_WI = a_WH + R_WH (alpha_H x p_HI + omega_H x (omega_H x p_HI))``,
``g_W = (0, 0, -gravity)``; measured = true + bias + noise (then quantized).

Motion model:
    A smooth closed loop (ellipse with a small third harmonic, inside +-3 x +-4 m),
    traversed at a near-constant speed (the loop is re-parametrized by arc length with a
    Fourier time warp). Arc length = step length x step count, so the stride follows the
    subject's height (paper Table 1). Walking: 1.8-2.1 steps/s, 3-5 cm peak-to-peak head
    bob at the step rate, lateral sway at half the step rate. Running: 2.6-3.0 steps/s,
    6-10 cm bob with sharpened troughs (specific-force peaks well beyond 1.5 g). Stairs:
    1.5-1.8 steps/s on a smaller loop carrying one up-flight and one down-flight per lap
    (5-8 steps of 0.15-0.18 m rise). The head heading follows the path tangent, plus a
    look-around of sums of sinusoids (tens of degrees yaw, about 10 deg pitch and roll) and
    gait-coupled nods and rolls. Head height is the subject height minus 0.1 m. Every
    sequence starts and ends with a few seconds of standing still (only millimetre
    postural sway), with smooth (C2) transitions.

IMU error models (values in :data:`LIVOX_MODEL` / :data:`VECTORNAV_MODEL`):
    turn-on bias, a warm-up drift ``b_th (1 - exp(-t/tau))`` plus a random walk integrated
    per sample (the bias used at every sample is stored), white noise (discrete standard
    deviation = noise density x sqrt(rate)), 16-bit quantization for the ICM40609
    (+-8 g, +-2000 deg/s) and float32 output for the VN-100. Each IMU has its own
    mounting rotation (nominal axis permutation plus 1-3 deg misalignment), lever arm
    (5-20 cm), clock offset (2-8 ms, random sign), stamp jitter (0.1-0.5 ms, truncated
    at 3 sigma) and a small sample-rate error. The Livox publishes acceleration in g
    (``1 g = STANDARD_GRAVITY = 9.80665 m/s^2``, the unit, not the local gravity).

Vicon:
    50 Hz on the reference clock (header stamp = true time), 0.5 mm position noise per
    axis, orientation noise of 0.1 deg RMS angle, published quaternion with ``w >= 0``,
    and a few occlusion dropouts (0.1-1 s without messages) per five minutes.

Clock: ``t_stamp = t_true + clock_offset_s + jitter``. All times in the truth file are
absolute float64 seconds, like the bag stamps; the trajectory's own time is
``t - time_origin_s`` (use :meth:`SyntheticTruth.trajectory` to rebuild it).

Truth file keys (``{imu}`` is ``livox`` or ``vectornav``; N IMU samples, M Vicon messages):

``{imu}/t_true`` (N,)
    sample time on the true (Vicon) clock [s].
``{imu}/t_rel`` (N,)
    the same on the trajectory's own clock, ``t_true - time_origin_s``, computed exactly
    (absolute float64 times resolve only about 0.24 us; use this for exact comparisons).
``{imu}/t_stamp`` (N,)
    header stamp as published [s] (``t_true + clock_offset_s + jitter``, rounded to ns).
``{imu}/t_stamp_ns`` (N,) int64
    the same stamp, exact, in nanoseconds.
``{imu}/t_record`` (N,)
    bag record (receive) stamp [s].
``{imu}/jitter_s`` (N,)
    the stamp jitter of each sample [s].
``{imu}/bias_acc``, ``{imu}/bias_gyro`` (N,3)
    the true bias at every sample [m/s^2], [rad/s], in the IMU frame.
``{imu}/omega_I`` (N,3)
    true angular rate in the IMU frame [rad/s] (noise-free gyro minus bias).
``{imu}/f_I`` (N,3)
    true specific force at the IMU origin in the IMU frame [m/s^2].
``{imu}/acc_meas``, ``{imu}/gyro_meas`` (N,3)
    what the bag holds, converted to m/s^2 and rad/s.
``{imu}/p_WI``, ``{imu}/v_WI``, ``{imu}/a_WI`` (N,3)
    true IMU position, velocity and acceleration in the world frame at ``t_true``.
``{imu}/q_WI_wxyz`` (N,4)
    true IMU orientation (sign continuous in time).
``{imu}/R_HI`` (3,3), ``{imu}/p_HI`` (3,)
    mounting: IMU-to-helmet rotation and lever arm [m].
``{imu}/clock_offset_s``, ``{imu}/jitter_std_s``, ``{imu}/rate_hz``
    clock offset, jitter standard deviation, true sample rate (with its rate error).
``{imu}/acc_noise_density``, ``{imu}/gyro_noise_density``
    white noise [m/s^2/sqrt(Hz)], [rad/s/sqrt(Hz)].
``{imu}/acc_noise_std``, ``{imu}/gyro_noise_std``
    the per-sample standard deviations used (density x sqrt(rate)).
``{imu}/acc_bias_walk``, ``{imu}/gyro_bias_walk``
    random-walk intensities [m/s^2/sqrt(s)], [rad/s/sqrt(s)].
``{imu}/acc_bias_turn_on``, ``{imu}/gyro_bias_turn_on`` (3,)
    the turn-on biases; ``{imu}/acc_bias_drift``, ``{imu}/gyro_bias_drift`` (3,) the warm-up
    drift amplitudes and ``{imu}/bias_drift_tau_s`` its time constant.
``{imu}/acc_lsb``, ``{imu}/gyro_lsb``
    quantization step [m/s^2], [rad/s] (0: no quantization).
``{imu}/acc_unit``, ``{imu}/acc_unit_scale``
    unit of ``linear_acceleration`` in the bag (``"g"`` or ``"m/s^2"``) and m/s^2 per unit.
``{imu}/topic``, ``{imu}/frame_id``
    topic and header frame id.
``vectornav/orientation_yaw_offset_rad``
    yaw of the VN-100's own reference frame in the world frame (its orientation field is
    ``q_z(offset) q_WI`` with 0.2 deg noise).
``vicon/t_true``, ``vicon/t_rel``, ``vicon/t_stamp``, ``vicon/t_stamp_ns``, ``vicon/t_record`` (M,)
    times of the published messages (stamp = true time; ``t_rel`` and ``t_stamp_ns`` as
    for the IMUs).
``vicon/p_WH`` (M,3), ``vicon/q_WH_wxyz`` (M,4)
    noise-free helmet pose where published (quaternion sign continuous in time).
``vicon/p_WH_meas`` (M,3), ``vicon/q_WH_meas_wxyz`` (M,4)
    what the bag holds (noisy; ``w >= 0``).
``vicon/v_WH`` (M,3), ``vicon/omega_H`` (M,3)
    true helmet velocity (world) and angular rate (helmet frame).
``vicon/dropouts`` (K,2)
    ``[start, end]`` of each occlusion: no message has a stamp inside.
``vicon/pos_noise_m``, ``vicon/rot_noise_rad``
    per-axis position noise std [m]; per-axis rotation-vector noise std [rad].
``vicon/topic``, ``vicon/msg_type``, ``vicon/frame_id``
    as written.
``gravity``, ``seed``, ``sequence_id``, ``duration_s``, ``subject``, ``motion``,
``subject_height_m``, ``time_origin_s``, ``ideal``, ``generator_version``
    scalars describing the run (``ideal``: noise-free variant).
``trajectory/params_json``
    the :class:`TrajectoryParams` as JSON (exact; rebuilds the :class:`HeadTrajectory`).
``motion/step_frequency_hz``, ``motion/step_length_m``, ``motion/bob_ptp_m``,
``motion/stair_rise_m``, ``motion/stair_steps``
    the main gait figures drawn for this sequence.

Example:
    >>> from helmetposer_data import synthetic
    >>> paths = synthetic.generate_sequence("/tmp/twin", "A_w", duration_s=30)  # doctest: +SKIP
    >>> truth = synthetic.load_truth(paths.truth)  # doctest: +SKIP
    >>> truth["livox/bias_acc"].shape  # doctest: +SKIP
    (5999, 3)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from helmetposer_data import registry
from helmetposer_data.registry import DEFAULT_GRAVITY

__all__ = [
    "LIVOX_MODEL",
    "STANDARD_GRAVITY",
    "VECTORNAV_MODEL",
    "HeadState",
    "HeadTrajectory",
    "ImuErrorModel",
    "ImuMotion",
    "SyntheticError",
    "SyntheticPaths",
    "SyntheticTruth",
    "TrajectoryParams",
    "generate_dataset",
    "generate_sequence",
    "load_truth",
    "main",
]

GENERATOR_VERSION = 1

#: The unit "g" in which the Livox driver publishes acceleration [m/s^2 per g].
STANDARD_GRAVITY = 9.80665

#: Half extents of the simulated Vicon room (x, y) [m]; every position stays inside.
ROOM_HALF_EXTENT_M = (3.0, 4.0)

#: Time origin of sequence index 0 [s since the Unix epoch]; each sequence adds an hour.
TIME_ORIGIN_BASE_S = 1_700_000_000

_VICON_RATE_HZ = registry.VICON.rate_hz
_ROOM_MARGIN_M = 0.15
_COMPRESSIONS = ("none", "bz2", "lz4")
_VICON_TYPES = {
    "PoseStamped": "geometry_msgs/msg/PoseStamped",
    "TransformStamped": "geometry_msgs/msg/TransformStamped",
}
_ACC_UNITS = {"g": STANDARD_GRAVITY, "m/s^2": 1.0}
_DEFAULT_TOPICS = {
    "livox": registry.IMUS["livox"].topic,
    "vectornav": registry.IMUS["vectornav"].topic,
    "vicon": registry.VICON.topic,
}
_CALLER_IDS = {"livox": "/livox_lidar_publisher2", "vectornav": "/vectornav", "vicon": "/vicon"}
_STREAMS = {"trajectory": 0, "livox": 1, "vectornav": 2, "vicon": 3}


class SyntheticError(ValueError):
    """Invalid generation options, or a truth file that is missing or incomplete."""


# --------------------------------------------------------------------------------------
# Forward-mode derivatives: a value with its first and second time derivatives.
# --------------------------------------------------------------------------------------


class _Jet:
    """A signal ``v(t)`` with its exact derivatives ``d1 = dv/dt`` and ``d2 = d2v/dt2``."""

    __slots__ = ("d1", "d2", "v")

    def __init__(self, v: Any, d1: Any, d2: Any) -> None:
        self.v = np.asarray(v, dtype=float)
        self.d1 = np.asarray(d1, dtype=float)
        self.d2 = np.asarray(d2, dtype=float)

    @staticmethod
    def const(value: float | np.ndarray) -> _Jet:
        return _Jet(value, 0.0, 0.0)

    @staticmethod
    def wrap(other: _Jet | float | np.ndarray) -> _Jet:
        return other if isinstance(other, _Jet) else _Jet.const(other)

    def __add__(self, other: _Jet | float) -> _Jet:
        o = _Jet.wrap(other)
        return _Jet(self.v + o.v, self.d1 + o.d1, self.d2 + o.d2)

    __radd__ = __add__

    def __neg__(self) -> _Jet:
        return _Jet(-self.v, -self.d1, -self.d2)

    def __sub__(self, other: _Jet | float) -> _Jet:
        return self + (-_Jet.wrap(other))

    def __rsub__(self, other: _Jet | float) -> _Jet:
        return _Jet.wrap(other) + (-self)

    def __mul__(self, other: _Jet | float) -> _Jet:
        if not isinstance(other, _Jet):
            return _Jet(self.v * other, self.d1 * other, self.d2 * other)
        return _Jet(
            self.v * other.v,
            self.d1 * other.v + self.v * other.d1,
            self.d2 * other.v + 2.0 * self.d1 * other.d1 + self.v * other.d2,
        )

    __rmul__ = __mul__

    def __truediv__(self, other: _Jet | float) -> _Jet:
        if not isinstance(other, _Jet):
            return self * (1.0 / other)
        inv = 1.0 / other.v
        recip = _Jet(inv, -other.d1 * inv**2, -other.d2 * inv**2 + 2.0 * other.d1**2 * inv**3)
        return self * recip

    def compose(self, f: np.ndarray, f1: np.ndarray, f2: np.ndarray) -> _Jet:
        """Chain rule for ``g(t) = F(self(t))`` given ``F, F', F''`` at ``self.v``."""
        return _Jet(f, f1 * self.d1, f2 * self.d1**2 + f1 * self.d2)

    def sin(self) -> _Jet:
        s, c = np.sin(self.v), np.cos(self.v)
        return self.compose(s, c, -s)

    def cos(self) -> _Jet:
        s, c = np.sin(self.v), np.cos(self.v)
        return self.compose(c, -s, -c)

    def sqrt(self) -> _Jet:
        r = np.sqrt(self.v)
        return self.compose(r, 0.5 / r, -0.25 / r**3)


def _atan2(y: _Jet, x: _Jet) -> _Jet:
    r2 = x * x + y * y
    num = x.v * y.d1 - y.v * x.d1
    num_d1 = x.v * y.d2 - y.v * x.d2
    d1 = num / r2.v
    d2 = (num_d1 * r2.v - num * r2.d1) / r2.v**2
    return _Jet(np.arctan2(y.v, x.v), d1, d2)


def _sinusoids(t: _Jet, terms: Iterable[tuple[float, float, float]]) -> _Jet:
    """Sum of ``amp * sin(2 pi f t + phase)`` over ``terms``."""
    total = _Jet.const(np.zeros_like(t.v))
    for amp, freq, phase in terms:
        total = total + amp * (2.0 * math.pi * freq * t + phase).sin()
    return total


# --------------------------------------------------------------------------------------
# Trajectory parameters and the analytic head trajectory.
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrajectoryParams:
    """Every number that defines one head trajectory (all SI units, angles in rad).

    Build with :meth:`HeadTrajectory.random`; stored exactly as JSON in the truth file.

    Attributes:
        motion: ``"w"``, ``"r"`` or ``"c"``.
        duration_s: Length of the sequence; the subject stands still before ``stand_start_s``
            and during the last ``stand_end_s``.
        stand_start_s: Standing time at the start.
        stand_end_s: Standing time at the end.
        ramp_s: Duration of the smooth start/stop transitions.
        head_height_m: Helmet origin height above the floor when standing.
        center_xy: Loop centre [m].
        loop_a: Loop semi-axis along x [m].
        loop_b: Loop semi-axis along y [m].
        loop_a3: Third-harmonic amplitude along x [m].
        loop_b3: Third-harmonic amplitude along y [m].
        direction: +1 counter-clockwise, -1 clockwise.
        loop_perimeter_m: Arc length of one lap [m].
        loop_phase0: Starting point on the loop (uniform-speed parameter) [rad].
        warp_sin: Sine coefficients ``k = 1..K`` of the arc-length warp.
        warp_cos: Cosine coefficients of the arc-length warp.
        step_freq_hz: Mean step frequency [steps/s].
        step_freq_mod: ``(beta, f_mod, phase)``: the step rate is ``f0 (1 + beta cos(...))``.
        step_length_m: Distance along the loop per step [m].
        bob_ptp_m: Peak-to-peak vertical head bob [m].
        bob_h2: Relative amplitude of the bob's second harmonic.
        bob_phase2: Phase of that harmonic [rad].
        bob_scale: Scale that makes the bob waveform's peak-to-peak exactly ``bob_ptp_m``.
        sway_amp_m: Lateral sway amplitude at half the step rate [m].
        sway_phase: Sway phase [rad].
        surge_amp_m: Fore-aft oscillation at the step rate [m].
        surge_phase: Surge phase [rad].
        stair_rise_m: Rise per stair step [m] (0 when not climbing stairs).
        stair_steps: Steps per flight.
        stair_landing_steps: Steps walked on each landing.
        stair_offset_steps: Where in the up/landing/down/landing cycle the sequence starts.
        yaw_terms: Look-around ``(amp, freq, phase)`` terms of yaw.
        pitch_terms: Look-around terms of pitch.
        roll_terms: Look-around terms of roll.
        pitch_mean_rad: Mean pitch while moving (positive: nose down).
        yaw_gait: ``(amp, phase)`` of yaw at half the step rate.
        pitch_gait: ``(amp, phase)`` of the nod at the step rate.
        roll_gait: ``(amp, phase)`` of roll at half the step rate.
        micro_pos: Postural sway ``(amp, freq, phase)`` per axis x, y, z (always on).
        micro_ang: Postural head wobble per angle yaw, pitch, roll (always on).
    """

    motion: str
    duration_s: float
    stand_start_s: float
    stand_end_s: float
    ramp_s: float
    head_height_m: float
    center_xy: tuple[float, float]
    loop_a: float
    loop_b: float
    loop_a3: float
    loop_b3: float
    direction: int
    loop_perimeter_m: float
    loop_phase0: float
    warp_sin: tuple[float, ...]
    warp_cos: tuple[float, ...]
    step_freq_hz: float
    step_freq_mod: tuple[float, float, float]
    step_length_m: float
    bob_ptp_m: float
    bob_h2: float
    bob_phase2: float
    bob_scale: float
    sway_amp_m: float
    sway_phase: float
    surge_amp_m: float
    surge_phase: float
    stair_rise_m: float
    stair_steps: int
    stair_landing_steps: int
    stair_offset_steps: float
    yaw_terms: tuple[tuple[float, float, float], ...]
    pitch_terms: tuple[tuple[float, float, float], ...]
    roll_terms: tuple[tuple[float, float, float], ...]
    pitch_mean_rad: float
    yaw_gait: tuple[float, float]
    pitch_gait: tuple[float, float]
    roll_gait: tuple[float, float]
    micro_pos: tuple[tuple[float, float, float], ...]
    micro_ang: tuple[tuple[float, float, float], ...]

    def to_json(self) -> str:
        """Serialize exactly (floats round-trip through ``repr``)."""
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> TrajectoryParams:
        """Inverse of :meth:`to_json`."""
        raw = json.loads(text)
        names = {f.name for f in fields(cls)}
        if set(raw) != names:
            raise SyntheticError(
                f"trajectory parameters do not match this version: missing "
                f"{sorted(names - set(raw))}, unknown {sorted(set(raw) - names)}; "
                "regenerate the sequence with this version of helmetposer_data"
            )
        return cls(**{k: _tuplify(v) for k, v in raw.items()})


def _tuplify(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_tuplify(v) for v in value)
    return value


@dataclass(frozen=True)
class HeadState:
    """The helmet frame H at a set of times (all arrays have the time axis first).

    Attributes:
        t: (N,) trajectory time [s].
        p: (N,3) position ``p_WH`` [m].
        v: (N,3) velocity [m/s] (world frame).
        a: (N,3) acceleration [m/s^2] (world frame).
        R: (N,3,3) rotation ``R_WH``.
        q_wxyz: (N,4) unit quaternion of ``R_WH``, sign continuous in time.
        omega_body: (N,3) angular rate in the helmet frame [rad/s].
        alpha_body: (N,3) its time derivative [rad/s^2] (helmet frame).
        euler_zyx: (N,3) yaw, pitch, roll [rad] with ``R_WH = Rz(yaw) Ry(pitch) Rx(roll)``.
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    R: np.ndarray
    q_wxyz: np.ndarray
    omega_body: np.ndarray
    alpha_body: np.ndarray
    euler_zyx: np.ndarray


@dataclass(frozen=True)
class ImuMotion:
    """The true motion of an IMU rigidly mounted on the helmet.

    Attributes:
        t: (N,) trajectory time [s].
        p_WI: (N,3) IMU origin in the world [m].
        v_WI: (N,3) its velocity [m/s].
        a_WI: (N,3) its acceleration [m/s^2].
        R_WI: (N,3,3) IMU orientation.
        q_WI_wxyz: (N,4) the same as a quaternion (sign continuous).
        omega_I: (N,3) angular rate in the IMU frame [rad/s] (an ideal gyro).
        alpha_I: (N,3) angular acceleration in the IMU frame [rad/s^2].
        f_I: (N,3) specific force in the IMU frame [m/s^2] (an ideal accelerometer).
    """

    t: np.ndarray
    p_WI: np.ndarray  # noqa: N815
    v_WI: np.ndarray  # noqa: N815
    a_WI: np.ndarray  # noqa: N815
    R_WI: np.ndarray
    q_WI_wxyz: np.ndarray  # noqa: N815
    omega_I: np.ndarray  # noqa: N815
    alpha_I: np.ndarray  # noqa: N815
    f_I: np.ndarray  # noqa: N815


def _smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smoothstep S on [0, 1] (C2 at both ends): S, S', S'' and the integral of S."""
    x = np.clip(x, 0.0, 1.0)
    s = x**3 * (10.0 - 15.0 * x + 6.0 * x**2)
    s1 = 30.0 * x**2 * (1.0 - x) ** 2
    s2 = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    integral = x**4 * (2.5 - 3.0 * x + x**2)
    return s, s1, s2, integral


def _stair_profile(x: np.ndarray, n_up: int, n_land: int) -> tuple[np.ndarray, ...]:
    """Height in stair steps (and its 1st/2nd derivative) at step count ``x`` in the cycle.

    The cycle is ``n_up`` steps up, ``n_land`` on the top landing, ``n_up`` down and
    ``n_land`` on the bottom landing. Within a flight each step rises smoothly as
    ``y - sin(2 pi y) / (2 pi)``, so height, vertical velocity and acceleration are continuous.
    """
    cycle = 2 * (n_up + n_land)
    x = np.mod(x, cycle)
    two_pi = 2.0 * math.pi
    z = np.zeros_like(x)
    z1 = np.zeros_like(x)
    z2 = np.zeros_like(x)
    up = x < n_up
    top = (x >= n_up) & (x < n_up + n_land)
    down_start = n_up + n_land
    down = (x >= down_start) & (x < down_start + n_up)
    y = x[up]
    z[up] = y - np.sin(two_pi * y) / two_pi
    z1[up] = 1.0 - np.cos(two_pi * y)
    z2[up] = two_pi * np.sin(two_pi * y)
    z[top] = n_up
    y = x[down] - down_start
    z[down] = n_up - (y - np.sin(two_pi * y) / two_pi)
    z1[down] = -(1.0 - np.cos(two_pi * y))
    z2[down] = -two_pi * np.sin(two_pi * y)
    return z, z1, z2


def _euler_to_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty((*np.shape(yaw), 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def _euler_to_quat(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        axis=-1,
    )


def _body_rates(yaw: _Jet, pitch: _Jet, roll: _Jet) -> tuple[np.ndarray, np.ndarray]:
    """Body angular rate and its derivative for ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    sp, cp = np.sin(pitch.v), np.cos(pitch.v)
    sr, cr = np.sin(roll.v), np.cos(roll.v)
    y1, p1, r1 = yaw.d1, pitch.d1, roll.d1
    y2, p2, r2 = yaw.d2, pitch.d2, roll.d2
    omega = np.stack(
        [
            r1 - y1 * sp,
            p1 * cr + y1 * cp * sr,
            -p1 * sr + y1 * cp * cr,
        ],
        axis=-1,
    )
    alpha = np.stack(
        [
            r2 - y2 * sp - y1 * cp * p1,
            p2 * cr - p1 * sr * r1 + y2 * cp * sr - y1 * sp * p1 * sr + y1 * cp * cr * r1,
            -p2 * sr - p1 * cr * r1 + y2 * cp * cr - y1 * sp * p1 * cr - y1 * cp * sr * r1,
        ],
        axis=-1,
    )
    return omega, alpha


class HeadTrajectory:
    """The analytic motion of the helmet frame H (Vicon body) for one sequence.

    Every method takes trajectory times ``t`` (float or array, seconds from the start of
    the sequence; for truth-file times subtract ``time_origin_s``) and is vectorized.
    Derivatives are exact (closed form), never numerical.

    Args:
        params: The trajectory definition.

    Example:
        >>> traj = HeadTrajectory.for_sequence("A_w", duration_s=60.0, seed=0)
        >>> traj.position([0.0, 30.0]).shape
        (2, 3)
    """

    def __init__(self, params: TrajectoryParams) -> None:
        self.params = params

    # -- construction -------------------------------------------------------------------

    @classmethod
    def for_sequence(
        cls, sequence_id: str = "A_w", *, duration_s: float = 300.0, seed: int = 0
    ) -> HeadTrajectory:
        """The trajectory :func:`generate_sequence` uses for this sequence, seed and duration."""
        sequence = _parse_sequence(sequence_id)
        rng = _stream_rng(seed, sequence, "trajectory")
        return cls.random(sequence.subject, sequence.motion, duration_s=duration_s, rng=rng)

    @classmethod
    def random(
        cls,
        subject: registry.Subject | str,
        motion: registry.Motion | str,
        *,
        duration_s: float = 300.0,
        rng: np.random.Generator,
    ) -> HeadTrajectory:
        """Draw a trajectory for a subject (height sets head height and stride) and motion.

        Raises:
            SyntheticError: ``duration_s`` is too short or not finite.
        """
        subject = registry.parse_subject(subject)
        motion = registry.parse_motion(motion)
        if not (math.isfinite(duration_s) and duration_s >= 2.0):
            raise SyntheticError(
                f"duration_s={duration_s!r}: a synthetic sequence needs at least 2 s"
            )
        return cls(_draw_params(subject, motion.id, float(duration_s), rng))

    # -- evaluation ---------------------------------------------------------------------

    def _activity(self, t: np.ndarray) -> tuple[_Jet, _Jet]:
        """Activity envelope e(t) in [0, 1] and its integral E(t), as jets."""
        p = self.params
        t_up = p.stand_start_s
        t_down = p.duration_s - p.stand_end_s - p.ramp_s
        ramp = p.ramp_s
        s_up, s1_up, s2_up, i_up = _smoothstep((t - t_up) / ramp)
        s_dn, s1_dn, s2_dn, i_dn = _smoothstep((t - t_down) / ramp)
        e = s_up - s_dn
        e1 = (s1_up - s1_dn) / ramp
        e2 = (s2_up - s2_dn) / ramp**2
        up_full = ramp * i_up + np.clip(t - t_up - ramp, 0.0, None)
        down_full = ramp * i_dn + np.clip(t - t_down - ramp, 0.0, None)
        big_e = up_full - down_full
        return _Jet(e, e1, e2), _Jet(big_e, e, e1)

    def _step_phase(self, active_time: _Jet) -> _Jet:
        """Step count psi(t) (steps since the start)."""
        p = self.params
        beta, f_mod, phase = p.step_freq_mod
        arg = 2.0 * math.pi * f_mod * active_time + phase
        wobble = (beta / (2.0 * math.pi * f_mod)) * (arg.sin() - math.sin(phase))
        return p.step_freq_hz * (active_time + wobble)

    def _loop_point(self, phi: _Jet) -> tuple[_Jet, _Jet, _Jet, _Jet]:
        """Loop point (x, y) and tangent (dx/dphi, dy/dphi) at loop parameter ``phi``."""
        p = self.params
        d = float(p.direction)
        x = p.center_xy[0] + p.loop_a * phi.cos() + p.loop_a3 * (3.0 * phi).cos()
        y = p.center_xy[1] + d * (p.loop_b * phi.sin() + p.loop_b3 * (3.0 * phi).sin())
        tx = -p.loop_a * phi.sin() - 3.0 * p.loop_a3 * (3.0 * phi).sin()
        ty = d * (p.loop_b * phi.cos() + 3.0 * p.loop_b3 * (3.0 * phi).cos())
        return x, y, tx, ty

    def _jets(self, t: np.ndarray) -> tuple[list[_Jet], list[_Jet]]:
        """Position (x, y, z) and Euler angles (yaw, pitch, roll) as jets of time."""
        p = self.params
        tj = _Jet(t, np.ones_like(t), np.zeros_like(t))
        e, big_e = self._activity(t)
        psi = self._step_phase(big_e)
        two_pi = 2.0 * math.pi

        s = p.step_length_m * psi + p.surge_amp_m * e * (two_pi * psi + p.surge_phase).sin()
        u = (two_pi / p.loop_perimeter_m) * s + p.loop_phase0
        phi = u
        for k, (cs, cc) in enumerate(zip(p.warp_sin, p.warp_cos, strict=True), start=1):
            phi = phi + cs * (k * u).sin() + cc * (k * u).cos()
        x, y, tx, ty = self._loop_point(phi)
        norm = (tx * tx + ty * ty).sqrt()
        nx, ny = -ty / norm, tx / norm
        sway = p.sway_amp_m * e * (math.pi * psi + p.sway_phase).sin()
        mx, my, mz = (_sinusoids(tj, [term]) for term in p.micro_pos)
        px = x + sway * nx + mx
        py = y + sway * ny + my

        bob_wave = (two_pi * psi).cos() + p.bob_h2 * (2.0 * two_pi * psi + p.bob_phase2).cos()
        pz = p.head_height_m + (0.5 * p.bob_ptp_m * p.bob_scale) * e * bob_wave + mz
        if p.stair_rise_m > 0.0:
            xs = psi + p.stair_offset_steps
            steps = xs.compose(*_stair_profile(xs.v, p.stair_steps, p.stair_landing_steps))
            pz = pz + p.stair_rise_m * steps

        reference = float(p.direction) * (phi + 0.5 * math.pi)
        deviation = _atan2(ty, tx) - reference
        deviation.v = np.mod(deviation.v + math.pi, two_pi) - math.pi
        heading = reference + deviation
        my_, mp_, mr_ = (_sinusoids(tj, [term]) for term in p.micro_ang)
        yaw = (
            heading
            + e * _sinusoids(tj, p.yaw_terms)
            + p.yaw_gait[0] * e * (math.pi * psi + p.yaw_gait[1]).sin()
            + my_
        )
        pitch = (
            e * (_sinusoids(tj, p.pitch_terms) + p.pitch_mean_rad)
            + p.pitch_gait[0] * e * (two_pi * psi + p.pitch_gait[1]).sin()
            + mp_
        )
        roll = (
            e * _sinusoids(tj, p.roll_terms)
            + p.roll_gait[0] * e * (math.pi * psi + p.roll_gait[1]).sin()
            + mr_
        )
        return [px, py, pz], [yaw, pitch, roll]

    def evaluate(self, t: Any) -> HeadState:
        """Everything about the helmet frame at times ``t`` in one pass."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.ndim != 1:
            raise SyntheticError(f"times must be a scalar or a 1-D array, got shape {t.shape}")
        pos, (yaw, pitch, roll) = self._jets(t)
        omega, alpha = _body_rates(yaw, pitch, roll)
        return HeadState(
            t=t,
            p=np.stack([c.v for c in pos], axis=-1),
            v=np.stack([c.d1 for c in pos], axis=-1),
            a=np.stack([c.d2 for c in pos], axis=-1),
            R=_euler_to_matrix(yaw.v, pitch.v, roll.v),
            q_wxyz=_euler_to_quat(yaw.v, pitch.v, roll.v),
            omega_body=omega,
            alpha_body=alpha,
            euler_zyx=np.stack([yaw.v, pitch.v, roll.v], axis=-1),
        )

    def position(self, t: Any) -> np.ndarray:
        """``p_WH`` (N,3) [m]."""
        return self.evaluate(t).p

    def velocity(self, t: Any) -> np.ndarray:
        """World-frame velocity (N,3) [m/s]."""
        return self.evaluate(t).v

    def acceleration(self, t: Any) -> np.ndarray:
        """World-frame acceleration (N,3) [m/s^2] (gravity not included)."""
        return self.evaluate(t).a

    def q_wxyz(self, t: Any) -> np.ndarray:
        """``q_WH`` (N,4), scalar first, sign continuous in time."""
        return self.evaluate(t).q_wxyz

    def rotation(self, t: Any) -> np.ndarray:
        """``R_WH`` (N,3,3)."""
        return self.evaluate(t).R

    def omega_body(self, t: Any) -> np.ndarray:
        """Angular rate in the helmet frame (N,3) [rad/s]."""
        return self.evaluate(t).omega_body

    def alpha_body(self, t: Any) -> np.ndarray:
        """Angular acceleration in the helmet frame (N,3) [rad/s^2]."""
        return self.evaluate(t).alpha_body

    def imu_motion(
        self, t: Any, R_HI: np.ndarray, p_HI: np.ndarray, gravity: float = DEFAULT_GRAVITY
    ) -> ImuMotion:
        """True motion and ideal measurements of an IMU with mounting ``(R_HI, p_HI)``."""
        head = self.evaluate(t)
        R_HI = np.asarray(R_HI, dtype=float)
        p_HI = np.asarray(p_HI, dtype=float)
        omega, alpha = head.omega_body, head.alpha_body
        lever = np.broadcast_to(p_HI, omega.shape)
        w_x_p = np.cross(omega, lever)
        centripetal = np.cross(omega, w_x_p)
        tangential = np.cross(alpha, lever)
        p_WI = head.p + head.R @ p_HI
        v_WI = head.v + np.einsum("nij,nj->ni", head.R, w_x_p)
        a_WI = head.a + np.einsum("nij,nj->ni", head.R, tangential + centripetal)
        R_WI = head.R @ R_HI
        g_W = np.array([0.0, 0.0, -gravity])
        f_I = np.einsum("nji,nj->ni", R_WI, a_WI - g_W)
        q_HI = _matrix_to_quat(R_HI)
        return ImuMotion(
            t=head.t,
            p_WI=p_WI,
            v_WI=v_WI,
            a_WI=a_WI,
            R_WI=R_WI,
            q_WI_wxyz=_quat_multiply(head.q_wxyz, q_HI),
            omega_I=omega @ R_HI,
            alpha_I=alpha @ R_HI,
            f_I=f_I,
        )


def _loop_geometry(a: float, b: float, a3: float, b3: float, n: int = 8192) -> dict[str, Any]:
    """Perimeter, arc-length warp coefficients and shape checks of one loop."""
    phi = np.arange(n) * (2.0 * math.pi / n)
    dx = -a * np.sin(phi) - 3.0 * a3 * np.sin(3.0 * phi)
    dy = b * np.cos(phi) + 3.0 * b3 * np.cos(3.0 * phi)
    ddx = -a * np.cos(phi) - 9.0 * a3 * np.cos(3.0 * phi)
    ddy = -b * np.sin(phi) - 9.0 * b3 * np.sin(3.0 * phi)
    speed = np.hypot(dx, dy)
    perimeter = float(speed.mean() * 2.0 * math.pi)  # spectrally accurate for periodic data
    # arc length s(phi) via the FFT antiderivative of the periodic speed
    spec = np.fft.rfft(speed - speed.mean())
    k = np.arange(spec.size)
    k[0] = 1
    anti = np.fft.irfft(spec / (1j * k), n)
    s = speed.mean() * phi + anti - anti[0]
    u_of_phi = 2.0 * math.pi * s / perimeter
    u = np.arange(n) * (2.0 * math.pi / n)
    phi_of_u = np.interp(u, np.append(u_of_phi, 2.0 * math.pi), np.append(phi, 2.0 * math.pi))
    spec = np.fft.rfft(phi_of_u - u) / n
    n_harm = 24
    warp_sin = tuple(float(-2.0 * spec[j].imag) for j in range(1, n_harm + 1))
    warp_cos = tuple(float(2.0 * spec[j].real) for j in range(1, n_harm + 1))
    curvature_sign = dx * ddy - dy * ddx
    heading = np.arctan2(dy, dx)
    deviation = np.mod(heading - phi - 0.5 * math.pi + math.pi, 2.0 * math.pi) - math.pi
    return {
        "perimeter": perimeter,
        "warp_sin": warp_sin,
        "warp_cos": warp_cos,
        "convex": bool(np.all(curvature_sign > 0)),
        "max_deviation": float(np.max(np.abs(deviation))),
    }


_MOTION_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "w": {
        "step_freq": (1.83, 2.07),
        "step_length_per_height": (0.39, 0.44),
        "bob_ptp": (0.033, 0.047),
        "bob_h2": (0.0, 0.1),
        "sway": (0.015, 0.03),
        "surge": (0.005, 0.012),
        "loop_a": (1.8, 2.4),
        "loop_b": (2.6, 3.3),
        "pitch_mean": (0.0, 0.1),
        "nod": (0.01, 0.03),
    },
    "r": {
        "step_freq": (2.63, 2.97),
        "step_length_per_height": (0.42, 0.48),
        "bob_ptp": (0.065, 0.095),
        "bob_h2": (0.15, 0.3),
        "sway": (0.01, 0.025),
        "surge": (0.01, 0.02),
        "loop_a": (2.2, 2.5),
        "loop_b": (2.9, 3.3),
        "pitch_mean": (0.0, 0.08),
        "nod": (0.02, 0.05),
    },
    "c": {
        "step_freq": (1.5, 1.8),
        "tread": (0.27, 0.32),
        "bob_ptp": (0.01, 0.02),
        "bob_h2": (0.0, 0.1),
        "sway": (0.01, 0.02),
        "surge": (0.003, 0.008),
        "loop_a": (1.2, 1.6),
        "loop_b": (2.0, 2.6),
        "pitch_mean": (0.1, 0.25),
        "nod": (0.01, 0.03),
        "stair_rise": (0.15, 0.18),
    },
}


def _draw_params(
    subject: registry.Subject, motion: str, duration_s: float, rng: np.random.Generator
) -> TrajectoryParams:
    """Draw one trajectory; the draw order is fixed so a seed always gives the same result."""
    rr = _MOTION_RANGES[motion]

    def uni(key_or_range: str | tuple[float, float]) -> float:
        lo, hi = rr[key_or_range] if isinstance(key_or_range, str) else key_or_range
        return float(rng.uniform(lo, hi))

    stand_start = min(uni((3.0, 5.0)), 0.15 * duration_s)
    stand_end = min(3.0, 0.1 * duration_s)
    ramp = min(2.5, 0.1 * duration_s)
    head_height = subject.height_m - 0.10 + uni((-0.02, 0.02))
    center = (uni((-0.2, 0.2)), uni((-0.2, 0.2)))
    direction = 1 if rng.random() < 0.5 else -1
    for _ in range(100):
        a, b = uni("loop_a"), uni("loop_b")
        a3, b3 = a * uni((-0.04, 0.04)), b * uni((-0.04, 0.04))
        geo = _loop_geometry(a, b, a3, b3)
        if geo["convex"] and geo["max_deviation"] < 0.4 * math.pi:
            break
    else:  # pragma: no cover - the ranges above always give convex loops
        raise SyntheticError("could not draw a convex loop; this is a bug in synthetic.py")
    loop_phase0 = uni((0.0, 2.0 * math.pi))
    step_freq = uni("step_freq")
    step_freq_mod = (uni((0.004, 0.01)), uni((0.01, 0.03)), uni((0.0, 2.0 * math.pi)))
    stair_rise, n_up, n_land, stair_offset = 0.0, 0, 0, 0.0
    if motion == "c":
        tread = uni("tread")
        cycle = 2 * max(8, round(geo["perimeter"] / (2.0 * tread)))
        step_length = geo["perimeter"] / cycle
        n_up = int(rng.integers(5, 9))
        n_land = cycle // 2 - n_up
        stair_rise = uni("stair_rise")
        stair_offset = 2 * n_up + n_land + n_land // 2 + 0.5
    else:
        step_length = subject.height_m * uni("step_length_per_height")
    bob_ptp = uni("bob_ptp")
    bob_h2 = uni("bob_h2")
    # running: a negative second harmonic sharpens the trough (foot strike)
    bob_phase2 = math.pi + uni((-0.3, 0.3)) if motion == "r" else uni((0.0, 2.0 * math.pi))
    grid = np.linspace(0.0, 2.0 * math.pi, 4097)
    wave = np.cos(grid) + bob_h2 * np.cos(2.0 * grid + bob_phase2)
    bob_scale = float(2.0 / (wave.max() - wave.min()))
    sway, sway_phase = uni("sway"), uni((0.0, 2.0 * math.pi))
    surge, surge_phase = uni("surge"), uni((0.0, 2.0 * math.pi))
    yaw_terms = tuple(
        (uni((0.1, 0.3)), uni(band), uni((0.0, 2.0 * math.pi)))
        for band in ((0.03, 0.1), (0.1, 0.22), (0.22, 0.4))
    )
    pitch_terms = tuple(
        (uni((0.04, 0.09)), uni(band), uni((0.0, 2.0 * math.pi)))
        for band in ((0.05, 0.2), (0.2, 0.5))
    )
    roll_terms = tuple(
        (uni((0.03, 0.07)), uni(band), uni((0.0, 2.0 * math.pi)))
        for band in ((0.05, 0.2), (0.2, 0.5))
    )
    pitch_mean = uni("pitch_mean")
    yaw_gait = (uni((0.02, 0.05)), uni((0.0, 2.0 * math.pi)))
    pitch_gait = (uni("nod"), uni((0.0, 2.0 * math.pi)))
    roll_gait = (uni((0.01, 0.04)), uni((0.0, 2.0 * math.pi)))
    micro_pos = (
        (uni((0.001, 0.003)), uni((0.15, 0.35)), uni((0.0, 2.0 * math.pi))),
        (uni((0.001, 0.003)), uni((0.15, 0.35)), uni((0.0, 2.0 * math.pi))),
        (uni((0.0005, 0.0015)), uni((0.2, 0.3)), uni((0.0, 2.0 * math.pi))),
    )
    micro_ang = tuple(
        (uni((0.002, 0.006)), uni((0.1, 0.4)), uni((0.0, 2.0 * math.pi))) for _ in range(3)
    )
    return TrajectoryParams(
        motion=motion,
        duration_s=duration_s,
        stand_start_s=stand_start,
        stand_end_s=stand_end,
        ramp_s=ramp,
        head_height_m=head_height,
        center_xy=center,
        loop_a=a,
        loop_b=b,
        loop_a3=a3,
        loop_b3=b3,
        direction=direction,
        loop_perimeter_m=geo["perimeter"],
        loop_phase0=loop_phase0,
        warp_sin=geo["warp_sin"],
        warp_cos=geo["warp_cos"],
        step_freq_hz=step_freq,
        step_freq_mod=step_freq_mod,
        step_length_m=step_length,
        bob_ptp_m=bob_ptp,
        bob_h2=bob_h2,
        bob_phase2=bob_phase2,
        bob_scale=bob_scale,
        sway_amp_m=sway,
        sway_phase=sway_phase,
        surge_amp_m=surge,
        surge_phase=surge_phase,
        stair_rise_m=stair_rise,
        stair_steps=n_up,
        stair_landing_steps=n_land,
        stair_offset_steps=stair_offset,
        yaw_terms=yaw_terms,
        pitch_terms=pitch_terms,
        roll_terms=roll_terms,
        pitch_mean_rad=pitch_mean,
        yaw_gait=yaw_gait,
        pitch_gait=pitch_gait,
        roll_gait=roll_gait,
        micro_pos=micro_pos,
        micro_ang=micro_ang,
    )


# --------------------------------------------------------------------------------------
# Quaternion helpers (scalar first, Hamilton).
# --------------------------------------------------------------------------------------


def _quat_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = np.moveaxis(np.asarray(q1, dtype=float), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(np.asarray(q2, dtype=float), -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def _rotvec_to_quat(rv: np.ndarray) -> np.ndarray:
    rv = np.asarray(rv, dtype=float)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 for small angles
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half), rv * scale], axis=-1)


def _rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    rv = np.asarray(rv, dtype=float)
    angle = float(np.linalg.norm(rv))
    if angle < 1e-15:
        return np.eye(3)
    k = rv / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def _matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Quaternion (w >= 0) of a single rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float)
    trace = np.trace(m)
    candidates = [trace, m[0, 0], m[1, 1], m[2, 2]]
    i = int(np.argmax(candidates))
    if i == 0:
        w = 0.5 * math.sqrt(1.0 + trace)
        q = [
            w,
            (m[2, 1] - m[1, 2]) / (4 * w),
            (m[0, 2] - m[2, 0]) / (4 * w),
            (m[1, 0] - m[0, 1]) / (4 * w),
        ]
    else:
        j, k = (i % 3) + 1, ((i + 1) % 3) + 1
        a, b, c = i - 1, j - 1, k - 1
        r = 0.5 * math.sqrt(1.0 + m[a, a] - m[b, b] - m[c, c])
        q = [0.0] * 4
        q[0] = (m[c, b] - m[b, c]) / (4 * r)
        q[i] = r
        q[j] = (m[b, a] + m[a, b]) / (4 * r)
        q[k] = (m[c, a] + m[a, c]) / (4 * r)
    out = np.array(q)
    out /= np.linalg.norm(out)
    return out if out[0] >= 0 else -out


# --------------------------------------------------------------------------------------
# IMU error models and simulation.
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImuErrorModel:
    """Error model and mounting ranges of one helmet IMU (SI units).

    Attributes:
        name: Registry IMU name.
        frame_id: Header frame id the real driver uses.
        acc_noise_density: Accelerometer white noise [m/s^2/sqrt(Hz)].
        gyro_noise_density: Gyroscope white noise [rad/s/sqrt(Hz)].
        acc_bias_walk: Accelerometer bias random walk [m/s^2/sqrt(s)].
        gyro_bias_walk: Gyroscope bias random walk [rad/s/sqrt(s)].
        acc_turn_on: Range of the per-axis turn-on bias magnitude [m/s^2] (random sign).
        gyro_turn_on: Same for the gyroscope [rad/s].
        acc_drift: Range of the per-axis warm-up drift amplitude [m/s^2] (random sign).
        gyro_drift: Same for the gyroscope [rad/s].
        drift_tau_s: Range of the warm-up time constant [s].
        acc_full_scale_g: 16-bit full scale of the accelerometer [g]; 0: float output.
        gyro_full_scale_dps: 16-bit full scale of the gyroscope [deg/s]; 0: float output.
        float32_output: Values pass through float32 (the VN-100 binary protocol).
        rate_error_ppm: Bound of the sample-clock rate error [ppm].
        clock_offset_s: Range of the clock offset magnitude [s] (random sign).
        jitter_std_s: Range of the stamp jitter standard deviation [s].
        latency_s: Range of the minimum transport latency to the recorder [s].
        nominal_R_HI: Nominal mounting rotation (axis permutation) before misalignment.
        misalignment_deg: Range of the random misalignment angle [deg].
        lever_arm_box: Per-axis ranges of the lever arm in the helmet frame [m].
        orientation_noise_rad: Noise of a published orientation (0: orientation not published).
    """

    name: str
    frame_id: str
    acc_noise_density: float
    gyro_noise_density: float
    acc_bias_walk: float
    gyro_bias_walk: float
    acc_turn_on: tuple[float, float]
    gyro_turn_on: tuple[float, float]
    acc_drift: tuple[float, float]
    gyro_drift: tuple[float, float]
    drift_tau_s: tuple[float, float]
    acc_full_scale_g: float
    gyro_full_scale_dps: float
    float32_output: bool
    rate_error_ppm: float
    clock_offset_s: tuple[float, float]
    jitter_std_s: tuple[float, float]
    latency_s: tuple[float, float]
    nominal_R_HI: tuple[tuple[float, float, float], ...]  # noqa: N815
    misalignment_deg: tuple[float, float]
    lever_arm_box: tuple[tuple[float, float], ...]
    orientation_noise_rad: float = 0.0

    @property
    def acc_lsb(self) -> float:
        """Accelerometer quantization step [m/s^2] (0 when not quantized)."""
        return self.acc_full_scale_g * 2.0 / 65536.0 * STANDARD_GRAVITY

    @property
    def gyro_lsb(self) -> float:
        """Gyroscope quantization step [rad/s] (0 when not quantized)."""
        return math.radians(self.gyro_full_scale_dps * 2.0 / 65536.0)


_DEG_S = math.pi / 180.0

#: ICM40609 in the Livox Mid-360: consumer grade. White noise a little above the datasheet
#: (100 ug/sqrt(Hz), 0.0038 deg/s/sqrt(Hz)) for the lidar motor's vibration.
LIVOX_MODEL = ImuErrorModel(
    name="livox",
    frame_id="livox_frame",
    acc_noise_density=1.5e-3,
    gyro_noise_density=0.006 * _DEG_S,
    acc_bias_walk=2.0e-3,
    gyro_bias_walk=1.0e-4,
    acc_turn_on=(0.1, 0.5),
    gyro_turn_on=(0.005, 0.02),
    acc_drift=(0.02, 0.05),
    gyro_drift=(0.0005, 0.002),
    drift_tau_s=(60.0, 180.0),
    acc_full_scale_g=8.0,
    gyro_full_scale_dps=2000.0,
    float32_output=False,
    rate_error_ppm=30.0,
    clock_offset_s=(0.002, 0.008),
    jitter_std_s=(1.0e-4, 5.0e-4),
    latency_s=(0.0005, 0.002),
    nominal_R_HI=((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    misalignment_deg=(1.0, 3.0),
    lever_arm_box=((0.02, 0.08), (-0.03, 0.03), (0.08, 0.14)),
)

#: VectorNav VN-100: industrial grade, lower noise, smaller and more stable bias; body axes
#: x forward, y right, z down; float32 output and an orientation estimate.
VECTORNAV_MODEL = ImuErrorModel(
    name="vectornav",
    frame_id="vectornav",
    acc_noise_density=0.8e-3,
    gyro_noise_density=0.0035 * _DEG_S,
    acc_bias_walk=4.0e-4,
    gyro_bias_walk=1.5e-5,
    acc_turn_on=(0.02, 0.08),
    gyro_turn_on=(0.0005, 0.002),
    acc_drift=(0.005, 0.015),
    gyro_drift=(0.0001, 0.0004),
    drift_tau_s=(60.0, 180.0),
    acc_full_scale_g=0.0,
    gyro_full_scale_dps=0.0,
    float32_output=True,
    rate_error_ppm=10.0,
    clock_offset_s=(0.002, 0.008),
    jitter_std_s=(1.0e-4, 5.0e-4),
    latency_s=(0.001, 0.003),
    nominal_R_HI=((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
    misalignment_deg=(1.0, 3.0),
    lever_arm_box=((-0.15, -0.08), (-0.04, 0.04), (-0.02, 0.05)),
    orientation_noise_rad=math.radians(0.2),
)

_IMU_MODELS = {"livox": LIVOX_MODEL, "vectornav": VECTORNAV_MODEL}


def _random_sign(rng: np.random.Generator, size: int) -> np.ndarray:
    return np.where(rng.random(size) < 0.5, -1.0, 1.0)


def _draw_mounting(model: ImuErrorModel, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = math.radians(rng.uniform(*model.misalignment_deg))
    R_HI = np.asarray(model.nominal_R_HI) @ _rotvec_to_matrix(axis * angle)
    for _ in range(100):
        p_HI = np.array([rng.uniform(lo, hi) for lo, hi in model.lever_arm_box])
        if 0.05 <= np.linalg.norm(p_HI) <= 0.2:
            break
    return R_HI, p_HI


def _simulate_imu(
    traj: HeadTrajectory,
    model: ImuErrorModel,
    rng: np.random.Generator,
    *,
    gravity: float,
    time_origin_ns: int,
    acc_unit: str,
    ideal: bool,
) -> dict[str, Any]:
    """Sample one IMU along the trajectory; returns truth arrays and message fields."""
    duration = traj.params.duration_s
    R_HI, p_HI = _draw_mounting(model, rng)
    clock_offset = float(rng.uniform(*model.clock_offset_s) * _random_sign(rng, 1)[0])
    jitter_std = float(rng.uniform(*model.jitter_std_s))
    rate_error = rng.uniform(-1.0, 1.0) * model.rate_error_ppm * 1e-6
    rate = registry.IMUS[model.name].rate_hz * (1.0 + rate_error)
    acc_b0 = rng.uniform(*model.acc_turn_on, size=3) * _random_sign(rng, 3)
    gyro_b0 = rng.uniform(*model.gyro_turn_on, size=3) * _random_sign(rng, 3)
    acc_drift = rng.uniform(*model.acc_drift, size=3) * _random_sign(rng, 3)
    gyro_drift = rng.uniform(*model.gyro_drift, size=3) * _random_sign(rng, 3)
    drift_tau = float(rng.uniform(*model.drift_tau_s))
    latency_min = float(rng.uniform(*model.latency_s))
    yaw_offset = float(rng.uniform(-math.pi, math.pi))

    t0 = float(rng.uniform(0.0, 1.0 / rate))
    tau = t0 + np.arange(math.ceil((duration - t0) * rate) + 1) / rate
    tau = tau[tau < duration]
    n = tau.size
    motion = traj.imu_motion(tau, R_HI, p_HI, gravity)

    dt = 1.0 / rate
    warm = 1.0 - np.exp(-tau / drift_tau)
    acc_walk = np.cumsum(rng.normal(size=(n, 3)) * (model.acc_bias_walk * math.sqrt(dt)), axis=0)
    gyro_walk = np.cumsum(rng.normal(size=(n, 3)) * (model.gyro_bias_walk * math.sqrt(dt)), axis=0)
    acc_walk -= acc_walk[0]
    gyro_walk -= gyro_walk[0]
    bias_acc = acc_b0 + warm[:, None] * acc_drift + acc_walk
    bias_gyro = gyro_b0 + warm[:, None] * gyro_drift + gyro_walk

    acc_std = model.acc_noise_density * math.sqrt(rate)
    gyro_std = model.gyro_noise_density * math.sqrt(rate)
    acc_noise = rng.normal(size=(n, 3)) * acc_std
    gyro_noise = rng.normal(size=(n, 3)) * gyro_std
    jitter = np.clip(rng.normal(size=n), -3.0, 3.0) * jitter_std
    latency = latency_min + rng.exponential(0.3e-3, size=n)
    orient_noise = rng.normal(size=(n, 3)) * model.orientation_noise_rad
    if ideal:
        acc_noise[:] = 0.0
        gyro_noise[:] = 0.0
        jitter[:] = 0.0
        orient_noise[:] = 0.0
    acc_true_meas = motion.f_I + bias_acc + acc_noise
    gyro_true_meas = motion.omega_I + bias_gyro + gyro_noise

    unit_scale = STANDARD_GRAVITY if (model.name == "livox" and acc_unit == "g") else 1.0
    acc_lsb, gyro_lsb = model.acc_lsb, model.gyro_lsb
    if acc_lsb > 0 and not ideal:
        counts = np.clip(np.rint(acc_true_meas / acc_lsb), -32768, 32767)
        acc_meas = counts * acc_lsb
        counts = np.clip(np.rint(gyro_true_meas / gyro_lsb), -32768, 32767)
        gyro_meas = counts * gyro_lsb
    else:
        acc_meas, gyro_meas = acc_true_meas, gyro_true_meas
        acc_lsb = gyro_lsb = 0.0
    acc_pub = acc_meas / unit_scale
    if model.float32_output and not ideal:
        acc_pub = acc_pub.astype(np.float32).astype(np.float64)
        gyro_meas = gyro_meas.astype(np.float32).astype(np.float64)
    acc_meas = acc_pub * unit_scale

    stamp_ns = time_origin_ns + np.rint((tau + clock_offset + jitter) * 1e9).astype(np.int64)
    record_ns = time_origin_ns + np.rint((tau + latency) * 1e9).astype(np.int64)
    if model.orientation_noise_rad > 0:
        q_ref = np.array([math.cos(yaw_offset / 2), 0.0, 0.0, math.sin(yaw_offset / 2)])
        q_pub = _quat_multiply(
            _quat_multiply(q_ref, motion.q_WI_wxyz), _rotvec_to_quat(orient_noise)
        )
        orientation_xyzw = q_pub[:, [1, 2, 3, 0]]
        cov = [model.orientation_noise_rad**2, acc_std**2, gyro_std**2]
    else:
        orientation_xyzw = np.zeros((n, 4))
        cov = [0.0, 0.0, 0.0]

    time_origin_s = time_origin_ns // 1_000_000_000
    truth = {
        "t_true": time_origin_s + tau,
        "t_rel": tau,
        "t_stamp": _ns_to_seconds(stamp_ns),
        "t_stamp_ns": stamp_ns,
        "t_record": _ns_to_seconds(record_ns),
        "jitter_s": jitter,
        "bias_acc": bias_acc,
        "bias_gyro": bias_gyro,
        "omega_I": motion.omega_I,
        "f_I": motion.f_I,
        "acc_meas": acc_meas,
        "gyro_meas": gyro_meas,
        "p_WI": motion.p_WI,
        "v_WI": motion.v_WI,
        "a_WI": motion.a_WI,
        "q_WI_wxyz": motion.q_WI_wxyz,
        "R_HI": R_HI,
        "p_HI": p_HI,
        "clock_offset_s": clock_offset,
        "jitter_std_s": 0.0 if ideal else jitter_std,
        "rate_hz": rate,
        "acc_noise_density": 0.0 if ideal else model.acc_noise_density,
        "gyro_noise_density": 0.0 if ideal else model.gyro_noise_density,
        "acc_noise_std": 0.0 if ideal else acc_std,
        "gyro_noise_std": 0.0 if ideal else gyro_std,
        "acc_bias_walk": model.acc_bias_walk,
        "gyro_bias_walk": model.gyro_bias_walk,
        "acc_bias_turn_on": acc_b0,
        "gyro_bias_turn_on": gyro_b0,
        "acc_bias_drift": acc_drift,
        "gyro_bias_drift": gyro_drift,
        "bias_drift_tau_s": drift_tau,
        "acc_lsb": acc_lsb,
        "gyro_lsb": gyro_lsb,
        "acc_unit": "g" if unit_scale != 1.0 else "m/s^2",
        "acc_unit_scale": unit_scale,
        "frame_id": model.frame_id,
    }
    if model.orientation_noise_rad > 0:
        truth["orientation_yaw_offset_rad"] = yaw_offset
    message = {
        "stamp_ns": stamp_ns,
        "record_ns": record_ns,
        "orientation_xyzw": orientation_xyzw,
        "gyro": gyro_meas,
        "acc": acc_pub,
        "covariance_diag": cov,
    }
    return {"truth": truth, "message": message}


def _ns_to_seconds(ns: np.ndarray) -> np.ndarray:
    """Nanosecond stamps to float seconds as ``sec + nsec * 1e-9`` (what a reader computes)."""
    sec, nsec = np.divmod(ns, 1_000_000_000)
    return sec.astype(np.float64) + nsec.astype(np.float64) * 1e-9


def _draw_dropouts(duration: float, rng: np.random.Generator) -> np.ndarray:
    """Occlusions in trajectory time: a few per five minutes, 0.1-1 s each, disjoint."""
    if duration < 15.0:
        return np.zeros((0, 2))
    count = 1 + int(rng.poisson(3.0 * duration / 300.0))
    lo, hi = min(5.0, 0.25 * duration), duration - 2.0
    chosen: list[tuple[float, float]] = []
    for _ in range(50 * count):
        if len(chosen) == count:
            break
        length = float(rng.uniform(0.1, 1.0))
        start = float(rng.uniform(lo, hi - length))
        if all(start > e + 0.5 or start + length < s - 0.5 for s, e in chosen):
            chosen.append((start, start + length))
    return np.array(sorted(chosen), dtype=float).reshape(-1, 2)


def _simulate_vicon(
    traj: HeadTrajectory,
    rng: np.random.Generator,
    *,
    time_origin_ns: int,
    ideal: bool,
) -> dict[str, Any]:
    duration = traj.params.duration_s
    pos_noise = 0.5e-3
    rot_noise = math.radians(0.1) / math.sqrt(3.0)
    t0 = float(rng.uniform(0.0, 0.02))
    tau_all = t0 + np.arange(math.floor((duration - t0) * _VICON_RATE_HZ) + 1) / _VICON_RATE_HZ
    tau_all = tau_all[tau_all < duration]
    dropouts = _draw_dropouts(duration, rng)
    keep = np.ones(tau_all.size, dtype=bool)
    for start, end in dropouts:
        keep &= ~((tau_all >= start) & (tau_all <= end))
    tau = tau_all[keep]
    head = traj.evaluate(tau)
    p_noise = rng.normal(size=(tau.size, 3)) * pos_noise
    r_noise = rng.normal(size=(tau.size, 3)) * rot_noise
    latency = rng.uniform(0.002, 0.004) + rng.exponential(0.5e-3, size=tau.size)
    if ideal:
        p_noise[:] = 0.0
        r_noise[:] = 0.0
    p_meas = head.p + p_noise
    q_meas = _quat_multiply(head.q_wxyz, _rotvec_to_quat(r_noise))
    q_meas *= np.where(q_meas[:, :1] < 0, -1.0, 1.0)
    stamp_ns = time_origin_ns + np.rint(tau * 1e9).astype(np.int64)
    record_ns = time_origin_ns + np.rint((tau + latency) * 1e9).astype(np.int64)
    time_origin_s = time_origin_ns // 1_000_000_000
    truth = {
        "t_true": time_origin_s + tau,
        "t_rel": tau,
        "t_stamp": _ns_to_seconds(stamp_ns),
        "t_stamp_ns": stamp_ns,
        "t_record": _ns_to_seconds(record_ns),
        "p_WH": head.p,
        "q_WH_wxyz": head.q_wxyz,
        "v_WH": head.v,
        "omega_H": head.omega_body,
        "p_WH_meas": p_meas,
        "q_WH_meas_wxyz": q_meas,
        "dropouts": time_origin_s + dropouts,
        "pos_noise_m": 0.0 if ideal else pos_noise,
        "rot_noise_rad": 0.0 if ideal else rot_noise,
        "frame_id": "world",
    }
    message = {"stamp_ns": stamp_ns, "record_ns": record_ns, "p": p_meas, "q_wxyz": q_meas}
    return {"truth": truth, "message": message}


# --------------------------------------------------------------------------------------
# ROS1 serialization: fixed-layout messages built as numpy records.
# --------------------------------------------------------------------------------------


def _header_fields(frame_id: str) -> list[tuple[str, Any]]:
    return [
        ("seq", "<u4"),
        ("sec", "<u4"),
        ("nsec", "<u4"),
        ("frame_len", "<u4"),
        ("frame_id", f"S{len(frame_id.encode())}"),
    ]


def _fill_header(buf: np.ndarray, frame_id: str, stamp_ns: np.ndarray) -> None:
    sec, nsec = np.divmod(stamp_ns, 1_000_000_000)
    buf["seq"] = np.arange(buf.size, dtype=np.uint32)
    buf["sec"] = sec
    buf["nsec"] = nsec
    buf["frame_len"] = len(frame_id.encode())
    buf["frame_id"] = frame_id.encode()


def _imu_records(frame_id: str, msg: Mapping[str, Any]) -> np.ndarray:
    """``sensor_msgs/msg/Imu`` messages, ROS1 wire layout, one record per message."""
    dtype = np.dtype(
        [
            *_header_fields(frame_id),
            ("orientation", "<f8", 4),
            ("orientation_cov", "<f8", 9),
            ("angular_velocity", "<f8", 3),
            ("angular_velocity_cov", "<f8", 9),
            ("linear_acceleration", "<f8", 3),
            ("linear_acceleration_cov", "<f8", 9),
        ]
    )
    buf = np.zeros(len(msg["stamp_ns"]), dtype=dtype)
    _fill_header(buf, frame_id, msg["stamp_ns"])
    buf["orientation"] = msg["orientation_xyzw"]
    buf["angular_velocity"] = msg["gyro"]
    buf["linear_acceleration"] = msg["acc"]
    var_q, var_a, var_g = msg["covariance_diag"]
    for name, var in (
        ("orientation_cov", var_q),
        ("angular_velocity_cov", var_g),
        ("linear_acceleration_cov", var_a),
    ):
        buf[name][:, [0, 4, 8]] = var
    return buf


def _vicon_records(frame_id: str, msg: Mapping[str, Any], msg_type: str) -> np.ndarray:
    """PoseStamped or TransformStamped messages, ROS1 wire layout."""
    child = "vicon/helmet/helmet"
    extra = [] if msg_type == "PoseStamped" else [("child_len", "<u4"), ("child", f"S{len(child)}")]
    dtype = np.dtype(
        [*_header_fields(frame_id), *extra, ("position", "<f8", 3), ("orientation", "<f8", 4)]
    )
    buf = np.zeros(len(msg["stamp_ns"]), dtype=dtype)
    _fill_header(buf, frame_id, msg["stamp_ns"])
    if extra:
        buf["child_len"] = len(child)
        buf["child"] = child.encode()
    buf["position"] = msg["p"]
    buf["orientation"] = msg["q_wxyz"][:, [1, 2, 3, 0]]
    return buf


def _write_bag(
    path: Path,
    streams: list[tuple[str, str, str, np.ndarray, np.ndarray]],
    compression: str,
) -> None:
    """Write ``(name, topic, msgtype, records, record_ns)`` streams in record-time order.

    The bag is written to a temporary name beside ``path`` and renamed when complete.
    """
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS1_NOETIC)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    order_ns = np.concatenate([s[4] for s in streams])
    which = np.concatenate([np.full(s[3].size, i) for i, s in enumerate(streams)])
    index = np.concatenate([np.arange(s[3].size) for s in streams])
    order = np.lexsort((index, which, order_ns))
    try:
        writer = Writer(tmp)
        if compression != "none":
            writer.set_compression(getattr(Writer.CompressionFormat, compression.upper()))
        with writer:
            conns = [
                writer.add_connection(
                    topic, msgtype, typestore=typestore, callerid=_CALLER_IDS.get(name)
                )
                for name, topic, msgtype, _, _ in streams
            ]
            views = [memoryview(s[3].tobytes()) for s in streams]
            sizes = [s[3].dtype.itemsize for s in streams]
            write = writer.write
            for stamp, i, k in zip(
                order_ns[order].tolist(), which[order].tolist(), index[order].tolist(), strict=True
            ):
                size = sizes[i]
                write(conns[i], stamp, views[i][k * size : (k + 1) * size])
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_npz(path: Path, arrays: Mapping[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()})
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# --------------------------------------------------------------------------------------
# Public generation API.
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticPaths:
    """What :func:`generate_sequence` wrote.

    Attributes:
        bag: The ROS1 bag (``A_w.bag``).
        truth: The truth file beside it (``A_w.truth.npz``).
        sequence_id: Sequence id such as ``A_w``.
        counts: Messages per IMU name / ``vicon``.
        seconds: Wall time the generation took.
    """

    bag: Path
    truth: Path
    sequence_id: str
    counts: dict[str, int] = field(default_factory=dict, compare=False)
    seconds: float = field(default=0.0, compare=False)


def _parse_sequence(sequence_id: str | registry.Sequence) -> registry.Sequence:
    try:
        return registry.parse_sequence(sequence_id)
    except registry.RegistryError as exc:
        raise SyntheticError(f"cannot simulate {sequence_id!r}: {exc}") from None


def _stream_rng(seed: int, sequence: registry.Sequence, stream: str) -> np.random.Generator:
    """Independent generator per (seed, subject, motion, stream)."""
    subject_index = list(registry.SUBJECTS).index(sequence.subject.id)
    motion_index = list(registry.MOTIONS).index(sequence.motion.id)
    return np.random.default_rng([seed, subject_index, motion_index, _STREAMS[stream]])


def _time_origin_s(sequence: registry.Sequence) -> int:
    return TIME_ORIGIN_BASE_S + 3600 * list(registry.SEQUENCES).index(sequence.id)


def _check_options(
    seed: Any, compression: str, vicon_msg_type: str, acc_unit: str, gravity: float
) -> None:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SyntheticError(f"seed={seed!r}: use a non-negative integer")
    if compression not in _COMPRESSIONS:
        raise SyntheticError(
            f"compression={compression!r}: choose one of {', '.join(_COMPRESSIONS)}"
        )
    if vicon_msg_type not in _VICON_TYPES:
        raise SyntheticError(
            f"vicon_msg_type={vicon_msg_type!r}: choose one of {', '.join(_VICON_TYPES)}"
        )
    if acc_unit not in _ACC_UNITS:
        raise SyntheticError(f"acc_unit={acc_unit!r}: choose 'g' or 'm/s^2'")
    if not (math.isfinite(gravity) and 9.0 < gravity < 10.5):
        raise SyntheticError(f"gravity={gravity!r}: give a magnitude in m/s^2 near 9.8")


def generate_sequence(
    out_dir: str | os.PathLike[str],
    sequence_id: str = "A_w",
    *,
    duration_s: float = 300.0,
    seed: int = 0,
    compression: str = "none",
    vicon_msg_type: str = "PoseStamped",
    gravity: float = DEFAULT_GRAVITY,
    acc_unit: str = "g",
    topics: Mapping[str, str] | None = None,
    ideal: bool = False,
) -> SyntheticPaths:
    """Simulate one sequence and write ``{out_dir}/{id}.bag`` and ``{id}.truth.npz``.

    Existing files of the same name are replaced (atomically). The result depends only on
    ``(sequence_id, seed, duration_s)`` and the options, never on other sequences.

    Args:
        out_dir: Folder to write into (created if needed).
        sequence_id: Registry id such as ``"A_w"`` (subject height and motion come from it).
        duration_s: Length of the recording [s] (at least 2).
        seed: Non-negative integer; the same seed gives identical files.
        compression: Bag chunk compression: ``"none"``, ``"bz2"`` or ``"lz4"``.
        vicon_msg_type: ``"PoseStamped"`` or ``"TransformStamped"`` for ``/vicon/helmet``.
        gravity: Gravity magnitude of the simulated lab [m/s^2].
        acc_unit: Unit of the Livox acceleration in the bag: ``"g"`` (like the real driver)
            or ``"m/s^2"``. The VectorNav always publishes m/s^2.
        topics: Override topic names: keys ``livox``, ``vectornav``, ``vicon``.
        ideal: Noise-free variant: no white noise, quantization, stamp jitter, Vicon noise
            (biases, drifts, offsets, mounting and dropouts are kept).

    Returns:
        The paths written, with message counts and the time taken.

    Raises:
        SyntheticError: An unknown sequence id or an invalid option.
    """
    started = time.perf_counter()
    sequence = _parse_sequence(sequence_id)
    _check_options(seed, compression, vicon_msg_type, acc_unit, gravity)
    topic_names = dict(_DEFAULT_TOPICS)
    unknown = set(topics or {}) - set(topic_names)
    if unknown:
        raise SyntheticError(
            f"topics: unknown keys {sorted(unknown)}; use 'livox', 'vectornav' and 'vicon'"
        )
    topic_names.update(topics or {})
    out = Path(out_dir).expanduser()
    out.mkdir(parents=True, exist_ok=True)

    traj = HeadTrajectory.for_sequence(sequence.id, duration_s=duration_s, seed=int(seed))
    origin_s = _time_origin_s(sequence)
    origin_ns = origin_s * 1_000_000_000
    imus = {
        name: _simulate_imu(
            traj,
            model,
            _stream_rng(int(seed), sequence, name),
            gravity=gravity,
            time_origin_ns=origin_ns,
            acc_unit=acc_unit,
            ideal=ideal,
        )
        for name, model in _IMU_MODELS.items()
    }
    vicon = _simulate_vicon(
        traj, _stream_rng(int(seed), sequence, "vicon"), time_origin_ns=origin_ns, ideal=ideal
    )

    streams = [
        (
            name,
            topic_names[name],
            registry.IMUS[name].msg_type,
            _imu_records(_IMU_MODELS[name].frame_id, sim["message"]),
            sim["message"]["record_ns"],
        )
        for name, sim in imus.items()
    ]
    streams.append(
        (
            "vicon",
            topic_names["vicon"],
            _VICON_TYPES[vicon_msg_type],
            _vicon_records("world", vicon["message"], vicon_msg_type),
            vicon["message"]["record_ns"],
        )
    )
    bag_path = out / sequence.filename
    truth_path = out / f"{sequence.id}.truth.npz"
    _write_bag(bag_path, streams, compression)

    arrays: dict[str, Any] = {}
    for name, sim in imus.items():
        arrays.update({f"{name}/{k}": v for k, v in sim["truth"].items()})
        arrays[f"{name}/topic"] = topic_names[name]
    arrays.update({f"vicon/{k}": v for k, v in vicon["truth"].items()})
    arrays["vicon/topic"] = topic_names["vicon"]
    arrays["vicon/msg_type"] = _VICON_TYPES[vicon_msg_type]
    p = traj.params
    arrays.update(
        {
            "gravity": float(gravity),
            "seed": int(seed),
            "sequence_id": sequence.id,
            "duration_s": float(duration_s),
            "subject": sequence.subject.id,
            "motion": sequence.motion.id,
            "subject_height_m": sequence.subject.height_m,
            "time_origin_s": float(origin_s),
            "ideal": bool(ideal),
            "generator_version": GENERATOR_VERSION,
            "trajectory/params_json": p.to_json(),
            "motion/step_frequency_hz": p.step_freq_hz,
            "motion/step_length_m": p.step_length_m,
            "motion/bob_ptp_m": p.bob_ptp_m,
            "motion/stair_rise_m": p.stair_rise_m,
            "motion/stair_steps": p.stair_steps,
        }
    )
    _write_npz(truth_path, arrays)
    counts = {name: int(sim["truth"]["t_true"].size) for name, sim in imus.items()}
    counts["vicon"] = int(vicon["truth"]["t_true"].size)
    return SyntheticPaths(
        bag=bag_path,
        truth=truth_path,
        sequence_id=sequence.id,
        counts=counts,
        seconds=time.perf_counter() - started,
    )


def _generate_one(args: tuple[str, str, dict[str, Any]]) -> SyntheticPaths:
    root, sequence_id, kwargs = args
    return generate_sequence(root, sequence_id, **kwargs)


def generate_dataset(
    root: str | os.PathLike[str],
    sequences: str | Iterable[str] | None = None,
    *,
    duration_s: float = 300.0,
    seed: int = 0,
    compression: str = "none",
    workers: int = 1,
    subjects: str | Iterable[str] | None = None,
    motions: str | Iterable[str] | None = None,
    vicon_msg_type: str = "PoseStamped",
    gravity: float = DEFAULT_GRAVITY,
    ideal: bool = False,
    progress: Callable[[SyntheticPaths], None] | None = None,
) -> list[SyntheticPaths]:
    """Simulate several sequences (all 30 by default) into ``root``.

    Each sequence is generated exactly as :func:`generate_sequence` would alone, so the
    result does not depend on the selection or on ``workers``.

    Args:
        root: Folder for the bags and truth files.
        sequences: Ids (list or comma-separated string); ``None`` selects all that match
            ``subjects`` and ``motions``.
        duration_s: Length of every sequence [s].
        seed: Base seed.
        compression: Bag chunk compression.
        workers: Processes to use (1: in this process).
        subjects: Restrict to these subjects (e.g. ``"A,B"``).
        motions: Restrict to these motions (e.g. ``"w"``).
        vicon_msg_type: ``"PoseStamped"`` or ``"TransformStamped"``.
        gravity: Gravity magnitude [m/s^2].
        ideal: Noise-free variant (see :func:`generate_sequence`).
        progress: Called with each result as it completes.

    Returns:
        One :class:`SyntheticPaths` per sequence, in registry order.

    Raises:
        SyntheticError: Unknown ids, subjects or motions, or invalid options.
    """
    try:
        selected = registry.select_sequences(
            subjects=subjects, motions=motions, sequences=sequences
        )
    except registry.RegistryError as exc:
        raise SyntheticError(f"cannot select sequences to simulate: {exc}") from None
    _check_options(seed, compression, vicon_msg_type, "g", gravity)
    if not isinstance(workers, int) or workers < 1:
        raise SyntheticError(f"workers={workers!r}: use a positive integer")
    kwargs = {
        "duration_s": duration_s,
        "seed": seed,
        "compression": compression,
        "vicon_msg_type": vicon_msg_type,
        "gravity": gravity,
        "ideal": ideal,
    }
    jobs = [(str(root), seq.id, kwargs) for seq in selected]
    results: list[SyntheticPaths] = []
    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            results.append(_generate_one(job))
            if progress:
                progress(results[-1])
        return results
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        for result in pool.map(_generate_one, jobs):
            results.append(result)
            if progress:
                progress(result)
    return results


# --------------------------------------------------------------------------------------
# Reading the truth back.
# --------------------------------------------------------------------------------------

_REQUIRED_IMU_KEYS = (
    "t_true",
    "t_stamp",
    "bias_acc",
    "bias_gyro",
    "R_HI",
    "p_HI",
    "clock_offset_s",
    "acc_noise_density",
    "gyro_noise_density",
    "acc_bias_walk",
    "gyro_bias_walk",
    "p_WI",
    "q_WI_wxyz",
    "v_WI",
    "omega_I",
    "f_I",
)
_REQUIRED_KEYS = (
    *(f"{imu}/{k}" for imu in _IMU_MODELS for k in _REQUIRED_IMU_KEYS),
    "vicon/t_true",
    "vicon/p_WH",
    "vicon/q_WH_wxyz",
    "vicon/dropouts",
    "vicon/pos_noise_m",
    "vicon/rot_noise_rad",
    "gravity",
    "seed",
    "sequence_id",
    "duration_s",
    "time_origin_s",
    "trajectory/params_json",
)


@dataclass(frozen=True)
class SyntheticTruth:
    """The contents of a truth file: a read-only mapping of key -> numpy array.

    Scalars come back as Python values through the properties (``truth.gravity``) and as
    0-d arrays through indexing (``truth["gravity"]``).

    Attributes:
        path: The file read.
        arrays: Every key of the file.
    """

    path: Path
    arrays: dict[str, np.ndarray]

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self.arrays[key]
        except KeyError:
            raise KeyError(
                f"{self.path}: no key {key!r}; keys are {', '.join(sorted(self.arrays))}"
            ) from None

    def __contains__(self, key: object) -> bool:
        return key in self.arrays

    def keys(self) -> list[str]:
        """All keys, sorted."""
        return sorted(self.arrays)

    def scalar(self, key: str) -> Any:
        """A 0-d entry as a Python value."""
        return self[key].item()

    @property
    def sequence_id(self) -> str:
        """Sequence id such as ``A_w``."""
        return str(self.scalar("sequence_id"))

    @property
    def gravity(self) -> float:
        """Gravity magnitude used [m/s^2]."""
        return float(self.scalar("gravity"))

    @property
    def seed(self) -> int:
        """Seed used."""
        return int(self.scalar("seed"))

    @property
    def duration_s(self) -> float:
        """Sequence length [s]."""
        return float(self.scalar("duration_s"))

    @property
    def time_origin_s(self) -> float:
        """Absolute time of trajectory time zero [s]."""
        return float(self.scalar("time_origin_s"))

    @property
    def imu_names(self) -> list[str]:
        """IMU names present (``livox``, ``vectornav``)."""
        return [name for name in _IMU_MODELS if f"{name}/t_true" in self.arrays]

    def trajectory(self) -> HeadTrajectory:
        """The analytic trajectory (takes ``t - time_origin_s``)."""
        return HeadTrajectory(
            TrajectoryParams.from_json(str(self.scalar("trajectory/params_json")))
        )


def load_truth(path: str | os.PathLike[str]) -> SyntheticTruth:
    """Read a truth file written by :func:`generate_sequence`.

    Raises:
        SyntheticError: The file is missing, unreadable or lacks required keys.
    """
    path = Path(path).expanduser()
    if not path.is_file():
        raise SyntheticError(
            f"{path}: no truth file; generate one with "
            "`python -m helmetposer_data.synthetic --root DIR --sequences ID`"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise SyntheticError(f"{path}: not a readable truth file ({exc}); regenerate it") from None
    missing = [k for k in _REQUIRED_KEYS if k not in arrays]
    if missing:
        raise SyntheticError(
            f"{path}: truth file lacks {', '.join(missing)}; regenerate it with this version"
        )
    return SyntheticTruth(path=path, arrays=arrays)


# --------------------------------------------------------------------------------------
# Command line.
# --------------------------------------------------------------------------------------


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m helmetposer_data.synthetic",
        description="Write synthetic HelmetPoser sequences: ROS1 bags plus truth files.",
    )
    parser.add_argument("--root", required=True, type=Path, help="output folder")
    parser.add_argument("--sequences", help="comma-separated ids, e.g. A_w,B_r")
    parser.add_argument("--subjects", help="comma-separated subjects, e.g. A,B")
    parser.add_argument("--motions", help="comma-separated motions: w, r, c")
    parser.add_argument("--duration", type=float, default=300.0, help="seconds (default 300)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--compression", choices=_COMPRESSIONS, default="none")
    parser.add_argument("--vicon-type", choices=tuple(_VICON_TYPES), default="PoseStamped")
    parser.add_argument("--gravity", type=float, default=DEFAULT_GRAVITY)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--ideal", action="store_true", help="noise-free variant")
    return parser


def _describe(paths: SyntheticPaths) -> str:
    size_bag = paths.bag.stat().st_size / 1e6
    size_truth = paths.truth.stat().st_size / 1e6
    counts = ", ".join(f"{k} {v}" for k, v in paths.counts.items())
    return (
        f"{paths.sequence_id}: {paths.bag} ({size_bag:.1f} MB), {paths.truth.name} "
        f"({size_truth:.1f} MB); messages: {counts}; {paths.seconds:.2f} s"
    )


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    args = _build_parser().parse_args(argv)
    started = time.perf_counter()
    try:
        results = generate_dataset(
            args.root,
            args.sequences,
            subjects=args.subjects,
            motions=args.motions,
            duration_s=args.duration,
            seed=args.seed,
            compression=args.compression,
            vicon_msg_type=args.vicon_type,
            gravity=args.gravity,
            workers=args.workers,
            ideal=args.ideal,
            progress=lambda p: print(_describe(p), flush=True),
        )
    except SyntheticError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    dropouts = ""
    if results:
        truth = load_truth(results[-1].truth)
        dropouts = f" (last: {truth['vicon/dropouts'].shape[0]} Vicon dropouts)"
    print(
        f"wrote {len(results)} sequence(s) to {args.root} in "
        f"{time.perf_counter() - started:.2f} s{dropouts}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
