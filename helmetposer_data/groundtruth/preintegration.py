"""IMU pre-integration over fixed windows with bias Jacobians (paper Eq. 4-8).

A *window* is a run of IMU samples ``[start, stop]`` (stop inclusive, so ``stop - start``
intervals; 100 intervals = 0.5 s at 200 Hz by default). Over each window the raw samples are
integrated in the frame of the IMU at the window start (``b_k``)::

    alpha = position change, beta = velocity change, gamma = rotation (q_wxyz, b_k <- b_{k+1})

without gravity (specific force only), exactly as in VINS-Mono and the paper. The integration
loops over the sample index *inside* a window (100 steps) and is vectorized over all windows.

Two schemes:

``"euler"``
    Eq. 4-6 as written: zero-order hold on sample ``i`` over ``[t_i, t_{i+1}]`` and the exact
    rotation increment ``Exp((w_i - b_g) dt)``. This is what gtsam's manifold pre-integration
    computes (``PreintegratedImuMeasurementsManifold``); the Jacobians are the exact derivatives
    of the recursion.
``"midpoint"`` (default)
    VINS-Mono's ``midPointIntegration``: the rotation advances by the mean rate of samples ``i``
    and ``i+1``, and position/velocity use the mean of the two rotated specific forces. The
    Jacobians are the derivatives of that recursion: the VINS-Mono ``F`` matrix without its
    small-angle shortcuts (``Exp(w dt) ~ I + [w dt]x``, ``J_r ~ I``), so they agree with finite
    differences. On the synthetic twin it recovers the true biases far better than ``euler``
    (figures in docs/GROUNDTRUTH.md), hence the default.

Bias Jacobians follow Eq. 10's convention (right perturbation of the rotation)::

    alpha(b + d) ~ alpha(b) + J_alpha_ba d_ba + J_alpha_bg d_bg
    beta(b + d)  ~ beta(b)  + J_beta_ba d_ba  + J_beta_bg d_bg
    gamma(b + d) ~ gamma(b) * Exp(J_gamma_bg d_bg)

Example:
    >>> import numpy as np
    >>> t = np.arange(201) * 0.005
    >>> acc = np.tile([0.0, 0.0, 9.81], (201, 1)); gyro = np.zeros((201, 3))
    >>> windows = make_windows(t, window_intervals=100)
    >>> pre = preintegrate(t, acc, gyro, windows)
    >>> np.round(pre.beta, 6).tolist()
    [[0.0, 0.0, 4.905], [0.0, 0.0, 4.905]]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from helmetposer_data import so3
from helmetposer_data.config import SCHEMES, Scheme
from helmetposer_data.errors import HelmetPoserError

__all__ = [
    "SCHEMES",
    "Preintegrated",
    "PreintegrationError",
    "Scheme",
    "Windows",
    "make_windows",
    "preintegrate",
]


class PreintegrationError(HelmetPoserError, ValueError):
    """Inputs that cannot be pre-integrated: shapes, non-monotonic time, too-short windows."""


@dataclass(frozen=True)
class Windows:
    """Sample index ranges of the pre-integration windows.

    Attributes:
        start: (K,) index of each window's first sample.
        stop: (K,) index of each window's last sample (inclusive): ``stop - start`` intervals.
        t0: (K,) time of the first sample [s].
        t1: (K,) time of the last sample [s].
    """

    start: np.ndarray
    stop: np.ndarray
    t0: np.ndarray
    t1: np.ndarray

    def __len__(self) -> int:
        return int(self.start.shape[0])

    @property
    def t_mid(self) -> np.ndarray:
        """(K,) window mid times [s] (where a per-window bias is attributed)."""
        return np.asarray(0.5 * (self.t0 + self.t1))

    @property
    def dt(self) -> np.ndarray:
        """(K,) window durations [s]."""
        return np.asarray(self.t1 - self.t0)

    def midpoint_mean(self, values: np.ndarray) -> np.ndarray:
        """(K,D) interval-midpoint mean of per-sample ``values`` (N,D) over each window.

        ``sum_k (v_k + v_{k+1}) / 2`` over the window's intervals divided by their number:
        the constant that shifts a window's midpoint pre-integration like ``values`` does, to
        first order (the twin's per-window effective error).
        """
        x = np.asarray(values, dtype=np.float64)
        cum = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
        inner = cum[self.stop] - cum[self.start + 1]  # samples start+1 .. stop-1
        ends = 0.5 * (x[self.start] + x[self.stop])
        return np.asarray((inner + ends) / (self.stop - self.start)[:, None])


@dataclass(frozen=True)
class Preintegrated:
    """Pre-integrated measurements of K windows (Eq. 4-6) and their bias Jacobians (Eq. 7-8).

    Attributes:
        alpha: (K,3) position change in the start frame b_k, gravity excluded [m].
        beta: (K,3) velocity change in b_k, gravity excluded [m/s].
        gamma_wxyz: (K,4) rotation b_k <- b_{k+1} (unit quaternion, w >= 0).
        dt: (K,) integrated time [s].
        J_alpha_ba: (K,3,3) d alpha / d b_a.
        J_alpha_bg: (K,3,3) d alpha / d b_g.
        J_beta_ba: (K,3,3) d beta / d b_a.
        J_beta_bg: (K,3,3) d beta / d b_g.
        J_gamma_bg: (K,3,3) d Log(gamma(b)^-1 gamma(b + d)) / d d_bg (right perturbation).
        scheme: ``"midpoint"`` or ``"euler"``.
    """

    alpha: np.ndarray
    beta: np.ndarray
    gamma_wxyz: np.ndarray
    dt: np.ndarray
    J_alpha_ba: np.ndarray
    J_alpha_bg: np.ndarray
    J_beta_ba: np.ndarray
    J_beta_bg: np.ndarray
    J_gamma_bg: np.ndarray
    scheme: Scheme = "midpoint"

    def __len__(self) -> int:
        return int(self.alpha.shape[0])

    @property
    def rotation(self) -> np.ndarray:
        """(K,3,3) rotation matrices of ``gamma_wxyz``."""
        return so3.quat_to_matrix(self.gamma_wxyz)


# --------------------------------------------------------------------------- windows


def _check_time(t: np.ndarray, name: str = "t") -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise PreintegrationError(f"{name} must be a 1-D array of times [s], got shape {t.shape}")
    if not np.isfinite(t).all():
        raise PreintegrationError(
            f"{name} has {int((~np.isfinite(t)).sum())} non-finite stamps; drop those samples first"
        )
    steps = np.diff(t)
    if (steps <= 0).any():
        first = int(np.flatnonzero(steps <= 0)[0])
        raise PreintegrationError(
            f"{name} is not strictly increasing (t[{first + 1}] = {t[first + 1]!r} <= "
            f"t[{first}] = {t[first]!r}); sort the samples and drop duplicate stamps first"
        )
    return t


def make_windows(t: np.ndarray, window_intervals: int = 100, stride: int | None = None) -> Windows:
    """Cut a sample sequence into pre-integration windows.

    Window ``k`` covers samples ``[k * stride, k * stride + window_intervals]`` (inclusive), i.e.
    ``window_intervals`` intervals; with the default ``stride = window_intervals`` consecutive
    windows share their boundary sample, like the paper's ``b_k -> b_{k+1}`` steps. Trailing
    samples that do not fill a window are left out.

    Args:
        t: (N,) strictly increasing sample times [s].
        window_intervals: Intervals per window (100 = 0.5 s at 200 Hz).
        stride: Samples between window starts; defaults to ``window_intervals``.

    Returns:
        The windows.

    Raises:
        PreintegrationError: Non-monotonic time, a non-positive size, or fewer than
            ``window_intervals + 1`` samples.
    """
    t = _check_time(t)
    if int(window_intervals) != window_intervals or window_intervals < 1:
        raise PreintegrationError(
            f"window_intervals must be a positive integer, got {window_intervals}"
        )
    window_intervals = int(window_intervals)
    stride = window_intervals if stride is None else stride
    if int(stride) != stride or stride < 1:
        raise PreintegrationError(f"stride must be a positive integer, got {stride}")
    stride = int(stride)
    n = t.shape[0]
    if n < window_intervals + 1:
        raise PreintegrationError(
            f"{n} samples cannot fill one window of {window_intervals} intervals "
            f"({window_intervals + 1} samples); use a longer sequence or smaller window_intervals"
        )
    start = np.arange(0, n - window_intervals, stride, dtype=np.int64)
    stop = start + window_intervals
    return Windows(start=start, stop=stop, t0=t[start], t1=t[stop])


# --------------------------------------------------------------------------- integration


def _per_window_bias(bias: np.ndarray | None, n_windows: int, name: str) -> np.ndarray:
    if bias is None:
        return np.zeros((n_windows, 3))
    bias = np.asarray(bias, dtype=float)
    if bias.shape == (3,):
        return np.broadcast_to(bias, (n_windows, 3))
    if bias.shape == (n_windows, 3):
        return bias
    raise PreintegrationError(
        f"{name} must have shape (3,) or (K, 3) = ({n_windows}, 3), got {bias.shape}"
    )


def _check_windows(windows: Windows, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    start = np.asarray(windows.start, dtype=np.int64)
    stop = np.asarray(windows.stop, dtype=np.int64)
    if start.ndim != 1 or start.shape != stop.shape:
        raise PreintegrationError(
            f"windows.start and windows.stop must be 1-D of equal length, got {start.shape} "
            f"and {stop.shape}"
        )
    if start.size and (start.min() < 0 or stop.max() >= n_samples):
        raise PreintegrationError(
            f"windows index samples {start.min()}..{stop.max()} but there are only {n_samples}; "
            "build them with make_windows(t) on the same samples"
        )
    if (stop <= start).any():
        raise PreintegrationError(
            f"{int((stop <= start).sum())} windows have stop <= start (need at least one "
            "interval per window)"
        )
    return start, stop


def _check_samples(t: np.ndarray, acc: np.ndarray, gyro: np.ndarray) -> tuple[np.ndarray, ...]:
    t = _check_time(t)
    acc = np.asarray(acc, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    for name, arr in (("acc", acc), ("gyro", gyro)):
        if arr.shape != (t.shape[0], 3):
            raise PreintegrationError(
                f"{name} must have shape (N, 3) = ({t.shape[0]}, 3) like t, got {arr.shape}"
            )
    return t, acc, gyro


# Samples (window x step) processed per block: bounds the memory of the precomputed
# increments (a few hundred bytes per sample) for hour-long sequences.
_BLOCK_SAMPLES = 1 << 17


def _step_inputs(
    t: np.ndarray,
    acc: np.ndarray,
    gyro: np.ndarray,
    start: np.ndarray,
    stop: np.ndarray,
    ba: np.ndarray,
    bg: np.ndarray,
    scheme: Scheme,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Everything that does not depend on the running state, for all steps at once.

    Returns:
        h (S,K) step lengths (0 past a window's stop), force (S+1,K,3) bias-corrected samples,
        dR (S,K,3,3) rotation increments, Jr_h (S,K,3,3) their right Jacobians times h.
    """
    last = t.shape[0] - 1
    n_steps = int((stop - start).max())
    offsets = np.arange(n_steps + 1)[:, None]
    idx = np.minimum(start[None, :] + offsets, last)  # (S+1, K)
    length = (stop - start)[None, :]
    # Samples a window never reads (the midpoint scheme reads its stop sample, euler does not)
    # are zeroed so that a NaN there cannot leak in through a zero-length step.
    unused = offsets >= length + (0 if scheme == "euler" else 1)
    force = np.where(unused[..., None], 0.0, acc[idx] - ba[None])
    rate = np.where(unused[..., None], 0.0, gyro[idx] - bg[None])
    h = np.where(offsets[:-1] >= length, 0.0, t[idx[1:]] - t[idx[:-1]])
    omega = rate[:-1] if scheme == "euler" else 0.5 * (rate[:-1] + rate[1:])
    dR, Jr_h = _rotation_increments(omega * h[..., None], h)
    return h, force, dR, Jr_h


def _rotation_increments(phi: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Exp(phi)`` and ``J_r(phi) h`` of every step (:mod:`helmetposer_data.so3`)."""
    dR, Jr = so3.exp_and_right_jacobian(phi)
    Jr *= h[..., None, None]
    return dR, Jr


def _integrate_block(
    t: np.ndarray,
    acc: np.ndarray,
    gyro: np.ndarray,
    start: np.ndarray,
    stop: np.ndarray,
    ba: np.ndarray,
    bg: np.ndarray,
    scheme: Scheme,
) -> dict[str, np.ndarray]:
    """Pre-integrate one block of windows; loops over the step index only."""
    h_all, force, dR_all, Jr_h_all = _step_inputs(t, acc, gyro, start, stop, ba, bg, scheme)
    n_windows = start.shape[0]
    R = np.broadcast_to(np.eye(3), (n_windows, 3, 3)).copy()
    J_gamma = np.zeros((n_windows, 3, 3))
    # The position and velocity terms with their bias Jacobians side by side, columns
    # [value | d/db_a | d/db_g]: alpha, J_alpha_ba, J_alpha_bg in ``pos``, the beta terms in
    # ``vel``, this step's increments (rotated force and its derivatives) in ``inc``. One
    # update of the stacked arrays does the same element-wise products and sums as one
    # update per term.
    pos = np.zeros((n_windows, 3, 7))
    vel = np.zeros((n_windows, 3, 7))
    inc = np.empty((n_windows, 3, 7))
    step_vel, step_inc = np.empty((n_windows, 3, 7)), np.empty((n_windows, 3, 7))
    # Rotated specific force R f and its derivatives: d/db_a = -R and
    # d/db_g = -R [f]x J_gamma = -[R f]x R J_gamma.
    a_rot = np.einsum("kij,kj->ki", R, force[0])
    da_dbg = np.zeros((n_windows, 3, 3))
    for i in range(h_all.shape[0]):
        h = h_all[i][:, None, None]
        R1 = R @ dR_all[i]
        J1 = np.swapaxes(dR_all[i], 1, 2) @ J_gamma - Jr_h_all[i]
        if scheme == "euler":
            inc[..., 0] = a_rot
            np.negative(R, out=inc[..., 1:4])
            inc[..., 4:] = da_dbg
            a_rot = np.einsum("kij,kj->ki", R1, force[i + 1])
            da_dbg = -so3.skew(a_rot) @ (R1 @ J1)
        else:
            # Midpoint: the mean of this sample's and the next one's rotated force; the next
            # one's is carried over as the following step's first.
            a_next = np.einsum("kij,kj->ki", R1, force[i + 1])
            da_dbg_next = -so3.skew(a_next) @ (R1 @ J1)
            np.multiply(0.5, a_rot + a_next, out=inc[..., 0])
            np.multiply(-0.5, R + R1, out=inc[..., 1:4])
            np.multiply(0.5, da_dbg + da_dbg_next, out=inc[..., 4:])
            a_rot, da_dbg = a_next, da_dbg_next
        # pos += vel * h + inc * (0.5 * h * h); vel += inc * h: the same operations in the
        # same order, into two buffers instead of four temporaries.
        np.multiply(vel, h, out=step_vel)
        np.multiply(inc, 0.5 * h * h, out=step_inc)
        step_vel += step_inc
        pos += step_vel
        np.multiply(inc, h, out=step_inc)
        vel += step_inc
        R, J_gamma = R1, J1
    return {
        "alpha": pos[..., 0],
        "beta": vel[..., 0],
        "R": R,
        "J_alpha_ba": pos[..., 1:4],
        "J_alpha_bg": pos[..., 4:],
        "J_beta_ba": vel[..., 1:4],
        "J_beta_bg": vel[..., 4:],
        "J_gamma_bg": J_gamma,
    }


def preintegrate(
    t: np.ndarray,
    acc: np.ndarray,
    gyro: np.ndarray,
    windows: Windows,
    bias_acc: np.ndarray | None = None,
    bias_gyro: np.ndarray | None = None,
    scheme: Scheme = "midpoint",
) -> Preintegrated:
    """Pre-integrate every window at a given bias (Eq. 4-6) with bias Jacobians (Eq. 7-8).

    The bias is constant inside a window (the paper's assumption). Sample spacing may be
    non-uniform: each step uses its own ``t[i+1] - t[i]``. Windows of unequal length are
    allowed (shorter ones simply stop advancing). A window containing a non-finite sample
    comes out non-finite; the others are unaffected.

    Args:
        t: (N,) strictly increasing sample times [s].
        acc: (N,3) measured specific force [m/s^2] (true + bias).
        gyro: (N,3) measured angular rate [rad/s] (true + bias).
        windows: Windows over these samples (``make_windows``).
        bias_acc: Accelerometer bias subtracted before integrating: (3,), (K,3) or None (zero).
        bias_gyro: Gyroscope bias: (3,), (K,3) or None (zero).
        scheme: ``"midpoint"`` (default, VINS-Mono) or ``"euler"`` (Eq. 4-6 as written).

    Returns:
        The pre-integrated values and Jacobians of all K windows.

    Raises:
        PreintegrationError: Bad shapes, non-monotonic time, windows outside the samples,
            or an unknown scheme.
    """
    if scheme not in SCHEMES:
        raise PreintegrationError(f"unknown scheme {scheme!r}; use one of {SCHEMES}")
    t, acc, gyro = _check_samples(t, acc, gyro)
    start, stop = _check_windows(windows, t.shape[0])
    n_windows = start.shape[0]
    ba = _per_window_bias(bias_acc, n_windows, "bias_acc")
    bg = _per_window_bias(bias_gyro, n_windows, "bias_gyro")
    n_steps = int((stop - start).max()) if n_windows else 1
    block = max(1, _BLOCK_SAMPLES // n_steps)
    parts = []
    with np.errstate(invalid="ignore"):  # NaN samples make their window NaN, by design
        for lo in range(0, n_windows, block):
            sl = slice(lo, lo + block)
            parts.append(
                _integrate_block(t, acc, gyro, start[sl], stop[sl], ba[sl], bg[sl], scheme)
            )
    if not parts:
        raise PreintegrationError("no windows to pre-integrate; make_windows gave none")
    out = {key: np.concatenate([part[key] for part in parts]) for key in parts[0]}
    return Preintegrated(
        alpha=out["alpha"],
        beta=out["beta"],
        gamma_wxyz=so3.matrix_to_quat(out["R"]),
        dt=t[stop] - t[start],
        J_alpha_ba=out["J_alpha_ba"],
        J_alpha_bg=out["J_alpha_bg"],
        J_beta_ba=out["J_beta_ba"],
        J_beta_bg=out["J_beta_bg"],
        J_gamma_bg=out["J_gamma_bg"],
        scheme=scheme,
    )
