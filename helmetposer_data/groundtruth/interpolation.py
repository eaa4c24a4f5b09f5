"""Vicon pose, velocity and angular rate at arbitrary (IMU) times, with gap flags.

The Vicon stream gives the helmet pose ``p_WH``, ``q_WH_wxyz`` at about 50 Hz with
millimetre / tenth-of-a-degree noise and occasional occlusions. This module turns it into
a continuous, differentiable trajectory:

- Positions and the (sign-continuous) quaternion components are low-passed per contiguous
  segment with a zero-phase Butterworth filter (order 4, run forward and backward: magnitude
  about ``1 / (1 + (f / f_c)^8)``, flat pass band, half gain at ``f_c``), then interpolated with a
  cubic spline. ``smoothing`` gives ``f_c`` in Hz, one value for both or a pair
  ``(position_hz, rotation_hz)``; the default :data:`DEFAULT_SMOOTHING_HZ` was measured on the
  synthetic twin (docs/CALIBRATION.md). ``smoothing=None`` gives the interpolating cubic spline.
- Velocity and acceleration are the spline's derivatives. The unit quaternion is the
  normalised spline value; the body angular rate and acceleration follow analytically from
  the spline's derivatives (``omega_body = 2 vec(q* (x) q') / |q|^2``).
- Vicon gaps longer than ``max_gap_s`` split the data into segments fitted separately, so a
  gap never bends its neighbours; query times inside a gap or within one Vicon period of its
  edges, and times outside the Vicon span, are flagged invalid (their values are NaN).

Example:
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> t = np.arange(0.0, 2.0, 0.02)
    >>> vicon = SimpleNamespace(t=t, p=np.c_[t, 0 * t, 0 * t],
    ...                         q_wxyz=np.tile([1.0, 0, 0, 0], (t.size, 1)),
    ...                         valid=np.ones(t.size, bool))
    >>> track = interpolate_vicon(vicon, np.array([0.5, 1.0]))
    >>> np.round(track.v[:, 0], 6).tolist()
    [1.0, 1.0]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import cast

import numpy as np
from scipy.interpolate import CubicSpline, PPoly
from scipy.linalg import solve_banded
from scipy.signal import butter, filtfilt

from helmetposer_data import so3
from helmetposer_data.config import DEFAULT_SMOOTHING_HZ, GroundTruthConfig, Smoothing
from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.groundtruth.records import PoseTrack
from helmetposer_data.streams import ViconStream, optional_array, topic_of

__all__ = [
    "DEFAULT_MAX_GAP_S",
    "FILTER_ORDER",
    "MIN_SEGMENT_SAMPLES",
    "InterpolationError",
    "PoseTrack",
    "ViconSpline",
    "adaptive_cutoffs",
    "cubic_spline",
    "filter_even",
    "fit_vicon",
    "interpolate_vicon",
    "is_even",
    "lowpass",
    "resolve_smoothing",
    "smoothing_cutoffs",
    "to_even_grid",
    "transform_track",
]

#: Order of the Butterworth low-pass run forward and backward by :func:`lowpass`.
FILTER_ORDER = 4

#: Stamps within this fraction of a step of an even grid are filtered as they are (the
#: position error of that approximation is below 1e-3 of a step's motion).
EVEN_TOLERANCE = 1e-3

#: Consecutive valid Vicon samples further apart than this (s) bound a gap (an occlusion);
#: the value is ``GroundTruthConfig.max_gap_s``'s (the one owner).
DEFAULT_MAX_GAP_S = GroundTruthConfig.max_gap_s

#: ``"auto"`` smoothing: Welch segment length [s] of the spectra (0.2 Hz resolution).
AUTO_SEGMENT_S = 5.0
#: ``"auto"`` smoothing: the noise floor is the median power above this fraction of Nyquist.
AUTO_FLOOR_BAND = 0.7
#: ``"auto"`` smoothing: the cut-off is the lowest frequency where the power falls below this
#: multiple of the noise floor (2: signal power = noise power, Wiener's half-gain point).
AUTO_FLOOR_RATIO = 2.0
#: ``"auto"`` smoothing: the low-pass's gain at a component above the noise is at least the
#: Wiener gain ``S / (S + N)``, capped at this (a strong gait harmonic must pass, not sit at
#: the half-gain point: 0.95 puts the cut-off up to 1.45 times above it).
AUTO_MIN_GAIN = 0.95
#: ``"auto"`` smoothing needs this much data [s] (else no smoothing).
AUTO_MIN_S = 20.0

#: A contiguous Vicon segment needs at least this many samples to be fitted.
MIN_SEGMENT_SAMPLES = 5


class InterpolationError(HelmetPoserError, ValueError):
    """The Vicon data cannot be interpolated (too few samples, non-finite, unsorted)."""


def smoothing_cutoffs(smoothing: Smoothing) -> tuple[float | None, float | None]:
    """``(position_hz, rotation_hz)`` from a ``smoothing`` argument (not ``"auto"``).

    ``"auto"`` depends on the data: :func:`resolve_smoothing` turns it into cut-offs.

    Raises:
        InterpolationError: On anything but None, a positive number or a pair of them.
    """
    if isinstance(smoothing, str):
        raise InterpolationError(
            f"smoothing={smoothing!r} depends on the data: resolve it with "
            "resolve_smoothing(smoothing, t, p, q) (fit_vicon does), or give cut-offs in Hz"
        )
    pair = smoothing if isinstance(smoothing, (tuple, list)) else (smoothing, smoothing)
    if len(pair) != 2:
        raise InterpolationError(
            f"smoothing={smoothing!r}: give one cut-off in Hz, a pair (position_hz, rotation_hz) "
            "or None"
        )
    for value in pair:
        if value is not None and not (isinstance(value, (int, float)) and value >= 0):
            raise InterpolationError(
                f"smoothing={smoothing!r}: cut-offs must be non-negative numbers (Hz) or None"
            )
    return tuple(None if not v else float(v) for v in pair)  # type: ignore[return-value]


def _welch(y: np.ndarray, fs: float, nper: int) -> tuple[np.ndarray, np.ndarray]:
    """Welch power spectral density per column: Hann segments, half overlap, linear detrend.

    (``scipy.signal.welch``'s estimate up to its one-sided scaling, which the relative
    criterion of :func:`_crossing_hz` does not need; a fifth of its time here.)
    """
    starts = np.arange(0, y.shape[0] - nper + 1, nper // 2)
    seg = np.stack([y[a : a + nper] for a in starts])  # (S, nper, m)
    x = np.linspace(-1.0, 1.0, nper)[None, :, None]
    slope = np.sum(seg * x, axis=1, keepdims=True) / np.sum(x * x)
    seg = seg - seg.mean(axis=1, keepdims=True) - slope * x
    spectrum = np.fft.rfft(seg * np.hanning(nper)[None, :, None], axis=1)
    power = np.mean(np.abs(spectrum) ** 2, axis=0) / fs
    return np.fft.rfftfreq(nper, 1.0 / fs), power


def _crossing_hz(t: np.ndarray, y: np.ndarray, segments: list[slice]) -> float | None:
    """The lowest cut-off whose low-pass passes what ``y``'s spectrum holds above its noise.

    The power spectral density (Welch, :data:`AUTO_SEGMENT_S` segments, averaged over the
    contiguous ``segments`` long enough) summed over the columns; the noise floor ``N`` is
    its median above :data:`AUTO_FLOOR_BAND` of Nyquist (white measurement noise is flat
    there, motion falls steeply). Every bin where the motion's power ``S`` (the excess over
    the floor) is at least ``N`` (the power at least :data:`AUTO_FLOOR_RATIO` times the
    floor: Wiener's half-gain point) must get at least the Wiener gain ``S / (S + N)``,
    capped at :data:`AUTO_MIN_GAIN`, from the Butterworth ``1 / (1 + (f / f_c)^8)``:
    ``f_c >= f (g / (1 - g))^(1/8)``; the cut-off is the largest such bound. Where the
    spectrum falls smoothly this is about where it meets twice the floor; a strong gait
    harmonic passes whole (a cut-off at the harmonic would halve it). None when a bin in
    the floor band is above (motion up to the Nyquist frequency: nothing to smooth), the
    cut-off reaches the floor band, or there is too little data.
    """
    total, weight, freq = None, 0, None
    for sel in segments:
        grid, values = to_even_grid(t[sel], y[sel])
        if grid[-1] - grid[0] < AUTO_SEGMENT_S:
            continue
        fs = (grid.shape[0] - 1) / (grid[-1] - grid[0])
        freq, power = _welch(values, fs, round(AUTO_SEGMENT_S * fs))
        n = grid.shape[0]
        total = power.sum(axis=1) * n if total is None else total + power.sum(axis=1) * n
        weight += n
    if total is None or freq is None or weight / (freq[-1] * 2) < AUTO_MIN_S:
        return None
    total = total / weight
    band = freq >= AUTO_FLOOR_BAND * freq[-1]
    floor = float(np.median(total[band]))
    above = np.flatnonzero((total >= AUTO_FLOOR_RATIO * floor) & ~band)
    if above.size == 0 or above[-1] + 1 >= np.flatnonzero(band)[0]:
        return None
    gain = np.minimum(1.0 - floor / total[above], AUTO_MIN_GAIN)  # S / (S + N), capped
    cutoff = float(np.max(freq[above] * (gain / (1.0 - gain)) ** (1.0 / (2 * FILTER_ORDER))))
    cutoff = max(cutoff, float(freq[above[-1] + 1]))
    return None if cutoff >= freq[np.flatnonzero(band)[0]] else cutoff


def adaptive_cutoffs(
    t: np.ndarray, p: np.ndarray, q_wxyz: np.ndarray, segments: list[slice] | None = None
) -> tuple[float | None, float | None]:
    """``(position_hz, rotation_hz)`` where each signal's spectrum meets its noise floor.

    The ``"auto"`` smoothing: the low-pass passes what the data resolve above the noise and
    stops where noise dominates, per recording. Slow motion in noisy Vicon (the twin, 0.5 mm)
    gets a few Hz; fast motion in quiet motion capture (BROAD's OptiTrack, EuRoC's Vicon)
    keeps its whole band (no smoothing: a fixed low-pass distorts it, docs/GROUNDTRUTH.md).

    Args:
        t: (M,) valid sample times [s].
        p: (M,3) positions [m].
        q_wxyz: (M,4) sign-continuous unit quaternions.
        segments: Contiguous stretches (slices of the samples); None: all in one.

    Returns:
        The cut-offs (None: no smoothing of that kind).
    """
    segments = [slice(0, t.shape[0])] if segments is None else segments
    return _crossing_hz(t, p, segments), _crossing_hz(t, q_wxyz, segments)


def resolve_smoothing(
    smoothing: Smoothing,
    t: np.ndarray,
    p: np.ndarray,
    q_wxyz: np.ndarray,
    segments: list[slice] | None = None,
) -> tuple[float | None, float | None]:
    """The cut-offs of a ``smoothing`` argument for these samples (``"auto"`` resolved).

    Raises:
        InterpolationError: On a string other than ``"auto"`` or invalid cut-offs.
    """
    if isinstance(smoothing, str):
        if smoothing != "auto":
            raise InterpolationError(
                f"smoothing={smoothing!r}: give 'auto', one cut-off in Hz, a pair "
                "(position_hz, rotation_hz) or None"
            )
        return adaptive_cutoffs(t, p, q_wxyz, segments)
    return smoothing_cutoffs(smoothing)


def lowpass(
    t: np.ndarray, y: np.ndarray, cutoff_hz: float | Sequence[float | None] | None
) -> tuple[np.ndarray, np.ndarray]:
    """Zero-phase low-pass of samples: Butterworth forward-backward on an even grid.

    The filter (digital Butterworth of order :data:`FILTER_ORDER`, run forward and backward)
    has the magnitude response ``1 / (1 + (tan(pi f / fs) / tan(pi cutoff_hz / fs))^8)``, about
    ``1 / (1 + (f / cutoff_hz)^8)`` well below the Nyquist frequency: zero phase, flat pass band,
    half gain at ``cutoff_hz``. Samples that are not evenly spaced (jittered stamps, a dropped
    sample) are first resampled onto an even grid with the interpolating cubic spline.

    Args:
        t: (n,) strictly increasing sample times [s], n >= 3.
        y: (n,) or (n, m) samples.
        cutoff_hz: Half-gain frequency [Hz], or one per column of ``y``; None or 0 leaves the
            samples (or that column) unfiltered.

    Returns:
        ``(t_out, y_out)``: the (possibly resampled) times and the filtered values.

    Raises:
        InterpolationError: On fewer than 3 samples or a negative cut-off.
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.shape[0] < 3:
        raise InterpolationError(f"low-pass filtering needs at least 3 samples, got {t.shape[0]}")
    columns = 1 if y.ndim == 1 else y.shape[1]
    cutoffs: list[float | None] = (
        list(cutoff_hz)
        if isinstance(cutoff_hz, (list, tuple))
        else [cast(float | None, cutoff_hz)] * columns
    )
    if len(cutoffs) != columns:
        raise InterpolationError(f"{len(cutoffs)} cut-offs given for {columns} columns")
    for value in cutoffs:
        if value is not None and not value >= 0:
            raise InterpolationError(f"smoothing cut-off must be positive (Hz), got {value}")
    if not any(cutoffs):
        return t, y
    grid, y = to_even_grid(t, y)
    if y.ndim == 1:
        return grid, filter_even(grid, y, cutoffs[0])
    out = y.copy()
    for value in set(cutoffs):
        cols = [k for k, c in enumerate(cutoffs) if c == value]
        out[:, cols] = filter_even(grid, y[:, cols], value)
    return grid, out


def cubic_spline(x: np.ndarray, y: np.ndarray) -> PPoly:
    """The interpolating not-a-knot cubic spline of ``scipy.interpolate.CubicSpline(x, y)``.

    The same arithmetic (slopes from the banded system, Hermite coefficients; bit for bit
    the numbers of scipy 1.17), without the general class's conversions and copies: about a
    fifth faster on the long IMU and Vicon runs. Short inputs and other shapes go to
    ``CubicSpline`` itself.

    Args:
        x: (n,) strictly increasing, finite knots.
        y: (n, m) finite values.

    Returns:
        The spline (call it with ``(t)`` or ``(t, derivative)``).

    Raises:
        InterpolationError: Knots not strictly increasing, or non-finite knots or values.
    """
    if y.ndim != 2 or x.shape[0] < 4:
        return CubicSpline(x, y)
    n = x.shape[0]
    dx = np.diff(x)
    if not (np.all(dx > 0) and np.isfinite(x[[0, -1]]).all() and np.isfinite(y).all()):
        raise InterpolationError(
            "a cubic spline needs strictly increasing finite knots and finite values"
        )
    dxr = dx[:, None]
    # The element-wise operations below are scipy's, in its order, written into buffers
    # (``out=``) instead of fresh temporaries: the same numbers, fewer large allocations.
    slope = np.diff(y, axis=0).astype(np.float64, copy=False)
    np.divide(slope, dxr, out=slope)
    banded = np.zeros((3, n))
    rhs = np.empty(y.shape)
    banded[1, 1:-1] = 2 * (dx[:-1] + dx[1:])
    banded[0, 2:] = dx[:-1]
    banded[-1, :-2] = dx[1:]
    inner = rhs[1:-1]
    np.multiply(dxr[1:], slope[:-1], out=inner)
    inner += dxr[:-1] * slope[1:]
    inner *= 3
    # not-a-knot at both ends
    banded[1, 0] = dx[1]
    banded[0, 1] = x[2] - x[0]
    d = x[2] - x[0]
    rhs[0] = ((dxr[0] + 2 * d) * dxr[1] * slope[0] + dxr[0] ** 2 * slope[1]) / d
    banded[1, -1] = dx[-2]
    banded[-1, -2] = x[-1] - x[-3]
    d = x[-1] - x[-3]
    rhs[-1] = (dxr[-1] ** 2 * slope[-2] + (2 * d + dxr[-1]) * dxr[-2] * slope[-1]) / d
    s = solve_banded((1, 1), banded, rhs, overwrite_ab=True, overwrite_b=True, check_finite=False)
    c = np.empty((4, n - 1, y.shape[1]))
    t = np.add(s[:-1], s[1:], out=c[1])  # c[1] is written last: ``t`` lives there first
    t -= 2 * slope
    t /= dxr
    np.divide(t, dxr, out=c[0])
    np.subtract(slope, s[:-1], out=slope)  # slope is not needed after this
    slope /= dxr
    np.subtract(slope, t, out=c[1])
    c[2] = s[:-1]
    c[3] = y[:-1]
    return PPoly.construct_fast(c, x)


def is_even(t: np.ndarray) -> bool:
    """Whether the stamps lie within ``EVEN_TOLERANCE`` of a step of an even grid of their own.

    The grid is ``linspace(t[0], t[-1], t.size)``: re-timed stamps pass (absolute float64
    stamps resolve only 0.24 us, 5e-5 of a 200 Hz step); stamps with a missing sample or
    jitter do not. (Counting the steps as ``(t[-1] - t[0]) / median(diff(t))`` would miss
    them: the median of quantised intervals is off by up to 5e-5, 3 steps in 60 000.)
    """
    t = np.asarray(t, dtype=np.float64)
    if t.shape[0] < 2:
        return True
    step = (t[-1] - t[0]) / (t.shape[0] - 1)
    grid = np.linspace(t[0], t[-1], t.shape[0])
    return bool(np.max(np.abs(grid - t)) <= EVEN_TOLERANCE * step)


def to_even_grid(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The samples on an even grid from t[0] to t[-1] (``t`` and ``y`` themselves when even).

    Even stamps (:func:`is_even`) are returned as they are; others are resampled with the
    interpolating cubic spline onto ``round((t[-1] - t[0]) / median(diff(t))) + 1`` points.

    Args:
        t: (n,) strictly increasing times [s].
        y: (n,) or (n, m) samples.

    Returns:
        ``(grid, y_grid)``; ``grid is t`` when the stamps were even.
    """
    if is_even(t):
        return t, y
    step = float(np.median(np.diff(t)))
    steps = max(1, round((t[-1] - t[0]) / step))
    grid = np.linspace(t[0], t[-1], steps + 1)
    return grid, cubic_spline(t, y.reshape(t.shape[0], -1))(grid).reshape((-1, *y.shape[1:]))


def filter_even(grid: np.ndarray, y: np.ndarray, cutoff_hz: float | None) -> np.ndarray:
    """Forward-backward Butterworth on evenly spaced samples (identity at or above Nyquist).

    Args:
        grid: (n,) evenly spaced times [s] (:func:`to_even_grid`).
        y: (n,) or (n, m) samples on ``grid``.
        cutoff_hz: Half-gain frequency [Hz]; None or 0 leaves the samples unfiltered.

    Returns:
        The filtered samples (``y`` itself when not filtered).
    """
    nyquist = 0.5 * (grid.shape[0] - 1) / (grid[-1] - grid[0])
    if cutoff_hz is None or cutoff_hz == 0 or cutoff_hz >= nyquist:
        return y
    b, a = _butter(float(f"{cutoff_hz / nyquist:.12g}"))
    return np.asarray(filtfilt(b, a, y, axis=0, padlen=min(3 * len(b), grid.shape[0] - 1)))


@lru_cache(maxsize=256)
def _butter(normalized: float) -> tuple[np.ndarray, np.ndarray]:
    """The Butterworth of :data:`FILTER_ORDER` at ``normalized`` (of Nyquist), designed once.

    (``scipy.signal.butter`` takes 2 ms, a fifth of a segment's fit; the cut-off is rounded
    to 12 digits so that the segments of one recording share the design.)
    """
    b, a = butter(FILTER_ORDER, normalized)
    return b, a


def _conj_product_vec(q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Vector part of ``conj(q) (x) d`` for (N,4) scalar-first quaternions."""
    return so3.quat_multiply(so3.quat_conjugate(q), d)[:, 1:]


@dataclass(frozen=True)
class _Segment:
    t0: float
    t1: float
    position: PPoly  # columns: p (3)
    rotation: PPoly  # columns: q_wxyz (4)
    pose: PPoly  # both, columns p and q_wxyz (the same knots): one search per evaluation


class ViconSpline:
    """A fitted Vicon trajectory, evaluated at any times with :meth:`evaluate`.

    Build it with :func:`fit_vicon`; :func:`interpolate_vicon` is fit + evaluate in one call.
    Fitting once and evaluating many times is what the calibration's time-offset search does.

    Attributes:
        gaps: (K,2) start/end times of the gaps longer than ``max_gap_s``.
        period_s: Nominal Vicon sample period (median spacing of valid samples).
        margin_s: Query times closer than this to a gap edge are invalid.
        smoothing: The cut-offs used ``(position_hz, rotation_hz)`` (None: interpolating;
            ``"auto"`` resolved to numbers).
        span: (t_first, t_last) of the valid Vicon samples.
    """

    def __init__(
        self,
        segments: list[_Segment],
        gaps: np.ndarray,
        period_s: float,
        margin_s: float,
        smoothing: tuple[float | None, float | None],
        span: tuple[float, float],
    ) -> None:
        self._segments = segments
        self._starts = np.array([s.t0 for s in segments])
        self._ends = np.array([s.t1 for s in segments])
        self.gaps = gaps
        self.period_s = period_s
        self.margin_s = margin_s
        self.smoothing = smoothing
        self.span = span
        # Gaps widened by the margin, by start, with the running maximum of their ends: a
        # time is near a gap iff it is before that maximum of the last gap starting before it.
        widened = np.asarray(gaps, dtype=np.float64).reshape(-1, 2)
        order = np.argsort(widened[:, 0] - margin_s, kind="stable")
        self._gap_lo = widened[order, 0] - margin_s
        self._gap_hi = np.maximum.accumulate(widened[order, 1] + margin_s)
        self._boundaries = np.sort(
            np.r_[self._starts, self._ends, widened[:, 0] - margin_s, widened[:, 1] + margin_s]
        )

    def valid_at(self, t_query: np.ndarray) -> np.ndarray:
        """Which query times can be evaluated (inside a fitted segment, away from gaps).

        Args:
            t_query: (N,) times [s] on the Vicon clock.

        Returns:
            (N,) bool.
        """
        t_query = np.asarray(t_query, dtype=np.float64)
        return self._segment_index(t_query) >= 0

    def boundary_distance(self, t_query: np.ndarray) -> np.ndarray:
        """Distance [s] of each query time to the nearest time where :meth:`valid_at` changes.

        Args:
            t_query: (N,) times [s] on the Vicon clock.

        Returns:
            (N,) distances (``valid_at`` is the same everywhere closer than that).
        """
        t_query = np.asarray(t_query, dtype=np.float64)
        edges = self._boundaries
        i = np.clip(np.searchsorted(edges, t_query), 1, edges.size - 1)
        return np.asarray(np.minimum(np.abs(t_query - edges[i - 1]), np.abs(edges[i] - t_query)))

    def evaluate(self, t_query: np.ndarray) -> PoseTrack:
        """Pose, velocity, acceleration and body rates at the query times.

        Args:
            t_query: (N,) times [s] on the Vicon clock, any order.

        Returns:
            The :class:`PoseTrack` (frame ``H``); invalid entries are NaN.

        Raises:
            InterpolationError: On non-finite query times.
        """
        t_query = self._finite(t_query)
        n = t_query.shape[0]
        value = np.full((n, 7), np.nan)
        first = np.full((n, 7), np.nan)
        second = np.full((n, 7), np.nan)
        index = self._segment_index(t_query)
        for segment, sel in self._selections(index):
            t_sel = t_query[sel]
            # ``pose`` holds both splines' coefficients side by side: each column is
            # evaluated as by its own spline (the same numbers), the knots searched once.
            value[sel] = segment.pose(t_sel)
            first[sel] = segment.pose(t_sel, 1)
            second[sel] = segment.pose(t_sel, 2)
        return _track_from_spline(t_query, value, first, second, index >= 0, self.gaps)

    def body_rate(self, t_query: np.ndarray) -> np.ndarray:
        """Body angular rate only (cheaper than :meth:`evaluate`; for repeated searches).

        Args:
            t_query: (N,) times [s] on the Vicon clock, any order (finite).

        Returns:
            (N,3) ``omega_body`` [rad/s], NaN where not valid.
        """
        t_query = np.asarray(t_query, dtype=np.float64).reshape(-1)
        q = np.full((t_query.shape[0], 4), np.nan)
        dq = np.full((t_query.shape[0], 4), np.nan)
        for segment, sel in self._selections(self._segment_index(t_query)):
            q[sel] = segment.rotation(t_query[sel])
            dq[sel] = segment.rotation(t_query[sel], 1)
        return np.asarray(2.0 * _conj_product_vec(q, dq) / np.einsum("ij,ij->i", q, q)[:, None])

    def rates(self, t_query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Body angular rate and acceleration only (what the clock refinement needs).

        Args:
            t_query: (N,) times [s] on the Vicon clock, any order.

        Returns:
            ``(omega_body, alpha_body)``, each (N,3), as :meth:`evaluate` gives them.

        Raises:
            InterpolationError: On non-finite query times.
        """
        t_query = self._finite(t_query)
        q, dq, ddq = (np.full((t_query.shape[0], 4), np.nan) for _ in range(3))
        for segment, sel in self._selections(self._segment_index(t_query)):
            t_sel = t_query[sel]
            q[sel] = segment.rotation(t_sel)
            dq[sel] = segment.rotation(t_sel, 1)
            ddq[sel] = segment.rotation(t_sel, 2)
        return _body_rates(q, dq, ddq)

    def _selections(self, index: np.ndarray) -> list[tuple[_Segment, slice | np.ndarray]]:
        """(segment, the queries it evaluates) for every segment used, in query order.

        A segment's queries are a slice when they are contiguous (sorted query times), else
        their indices.
        """
        order = np.argsort(index, kind="stable")
        ordered = index[order]
        first = int(np.searchsorted(ordered, 0))  # -1 (no segment) sorts first
        ks, lo = np.unique(ordered[first:], return_index=True)
        out: list[tuple[_Segment, slice | np.ndarray]] = []
        if ks.size == 0:  # no query inside a segment
            return out
        hi = np.r_[lo[1:], ordered.size - first]
        for k, a, b in zip(ks.tolist(), (lo + first).tolist(), (hi + first).tolist(), strict=True):
            where = order[a:b]
            if where[-1] - where[0] + 1 == where.size:
                out.append((self._segments[k], slice(int(where[0]), int(where[-1]) + 1)))
            else:
                out.append((self._segments[k], where))
        return out

    @staticmethod
    def _finite(t_query: np.ndarray) -> np.ndarray:
        t_query = np.asarray(t_query, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(t_query)):
            raise InterpolationError(
                f"{int(np.sum(~np.isfinite(t_query)))} query times are not finite; "
                "pass finite times on the Vicon clock"
            )
        return t_query

    def _segment_index(self, t_query: np.ndarray) -> np.ndarray:
        """Index of the segment that may evaluate each query time, -1 where none may."""
        k = np.searchsorted(self._starts, t_query, side="right") - 1
        k_safe = np.clip(k, 0, None)
        inside = (k >= 0) & (t_query >= self._starts[k_safe]) & (t_query <= self._ends[k_safe])
        near_gap = np.zeros(t_query.shape, dtype=bool)
        if self._gap_lo.size:
            last = np.searchsorted(self._gap_lo, t_query, side="left") - 1
            near_gap = (last >= 0) & (t_query < self._gap_hi[np.clip(last, 0, None)])
        return np.where(inside & ~near_gap, k, -1)


def _body_rates(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body rate and acceleration from a (non-unit) quaternion and its two derivatives."""
    norm2 = np.einsum("ij,ij->i", q, q)[:, None]
    omega = 2.0 * _conj_product_vec(q, dq) / norm2
    # d/dt [2 vec(q* dq) / |q|^2]; vec(dq* dq) vanishes.
    alpha = 2.0 * _conj_product_vec(q, ddq) / norm2 - omega * (
        2.0 * np.einsum("ij,ij->i", q, dq)[:, None] / norm2
    )
    return omega, alpha


def _track_from_spline(
    t: np.ndarray,
    value: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    valid: np.ndarray,
    gaps: np.ndarray,
) -> PoseTrack:
    """Pose and derivatives from the (p, q) spline value and its first two derivatives."""
    q = value[:, 3:]
    omega, alpha = _body_rates(q, first[:, 3:], second[:, 3:])
    return PoseTrack(
        t=t,
        p=value[:, :3],
        q_wxyz=q / np.sqrt(np.einsum("ij,ij->i", q, q))[:, None],
        v=first[:, :3],
        omega_body=omega,
        valid=valid,
        gaps=gaps,
        a=second[:, :3],
        alpha_body=alpha,
    )


def _topic(vicon: object) -> str:
    return topic_of(vicon, "<vicon>")


def _checked_samples(vicon: ViconStream) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Valid Vicon samples (t, p, unit q) after the checks; raises with the cause."""
    topic = _topic(vicon)
    t = np.asarray(vicon.t, dtype=np.float64).reshape(-1)
    p = np.asarray(vicon.p, dtype=np.float64)
    q = np.asarray(vicon.q_wxyz, dtype=np.float64)
    given = optional_array(vicon, "valid")
    valid = np.ones(t.shape, bool) if given is None else given.astype(bool)
    if p.shape != (t.size, 3) or q.shape != (t.size, 4) or valid.shape != t.shape:
        raise InterpolationError(
            f"Vicon topic {topic}: shapes t {t.shape}, p {p.shape}, q_wxyz {q.shape}, "
            f"valid {valid.shape} do not match; expected (M,), (M,3), (M,4), (M,)"
        )
    if not np.all(np.isfinite(t)):
        raise InterpolationError(
            f"Vicon topic {topic}: {int(np.sum(~np.isfinite(t)))} stamps are not finite"
        )
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InterpolationError(
            f"Vicon topic {topic}: stamps are not strictly increasing ({bad.size} times; first "
            f"at index {i}, t={t[i]:.6f} after {t[i - 1]:.6f}); sort and deduplicate them "
            "(bag.read_vicon does)"
        )
    nonfinite = valid & ~(np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1))
    if np.any(nonfinite):
        i = int(np.flatnonzero(nonfinite)[0])
        raise InterpolationError(
            f"Vicon topic {topic}: {int(nonfinite.sum())} samples marked valid hold NaN/inf "
            f"(first at index {i}, t={t[i]:.6f}); set valid=False for them"
        )
    norm = np.linalg.norm(q, axis=1)
    degenerate = valid & ~(norm > 0.5)
    if np.any(degenerate):
        i = int(np.flatnonzero(degenerate)[0])
        raise InterpolationError(
            f"Vicon topic {topic}: {int(degenerate.sum())} valid samples have a quaternion of "
            f"norm far from 1 (first at index {i}, |q|={norm[i]:.3g}); set valid=False for them"
        )
    keep = valid
    if keep.sum() < MIN_SEGMENT_SAMPLES:
        raise InterpolationError(
            f"Vicon topic {topic}: only {int(keep.sum())} valid samples of {t.size}; at least "
            f"{MIN_SEGMENT_SAMPLES} are needed"
        )
    return t[keep], p[keep], q[keep] / norm[keep, None]


def fit_vicon(
    vicon: ViconStream,
    *,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    smoothing: Smoothing = DEFAULT_SMOOTHING_HZ,
    edge_margin_s: float | None = None,
) -> ViconSpline:
    """Fit the Vicon trajectory per contiguous segment.

    Args:
        vicon: A :class:`helmetposer_data.bag.ViconPoses` or any object with ``t`` (M,),
            ``p`` (M,3), ``q_wxyz`` (M,4) and optionally ``valid`` (M,).
        max_gap_s: Consecutive valid samples further apart than this bound a gap.
        smoothing: Low-pass half-gain frequency [Hz], or ``(position_hz, rotation_hz)``;
            None for the interpolating cubic spline; ``"auto"`` (the default) for cut-offs
            where the data's spectrum meets its noise floor (:func:`adaptive_cutoffs`).
        edge_margin_s: Query times closer than this to a gap edge are invalid; None for one
            Vicon period (the median spacing of the valid samples).

    Returns:
        The fitted :class:`ViconSpline`.

    Raises:
        InterpolationError: Too few valid samples, non-finite values marked valid, unsorted
            or duplicate stamps, or no segment with at least ``MIN_SEGMENT_SAMPLES`` samples.
    """
    if not isinstance(smoothing, str):
        smoothing_cutoffs(smoothing)  # checked before the data
    if not max_gap_s > 0 or (edge_margin_s is not None and not edge_margin_s >= 0):
        raise InterpolationError(
            f"max_gap_s={max_gap_s!r} must be positive and edge_margin_s={edge_margin_s!r} "
            "non-negative (seconds)"
        )
    t, p, q = _checked_samples(vicon)
    breaks = np.flatnonzero(np.diff(t) > max_gap_s)
    gaps = np.stack([t[breaks], t[breaks + 1]], axis=1) if breaks.size else np.zeros((0, 2))
    dt = np.diff(t)
    period = float(np.median(dt[dt <= max_gap_s])) if np.any(dt <= max_gap_s) else max_gap_s
    stretches = [
        slice(int(lo), int(hi))
        for lo, hi in zip(np.r_[0, breaks + 1], np.r_[breaks + 1, t.size], strict=True)
        if hi - lo >= MIN_SEGMENT_SAMPLES
    ]
    q = q.copy()
    for sel in stretches:
        q[sel] = so3.continuous_sign(q[sel])
    cutoffs = resolve_smoothing(smoothing, t, p, q, stretches)
    segments = [_fit_segment(t[sel], p[sel], q[sel], cutoffs) for sel in stretches]
    if not segments:
        raise InterpolationError(
            f"Vicon topic {_topic(vicon)}: no contiguous stretch of {MIN_SEGMENT_SAMPLES} or more "
            f"samples without a gap > {max_gap_s} s ({len(gaps)} gaps); raise max_gap_s?"
        )
    margin = period if edge_margin_s is None else float(edge_margin_s)
    return ViconSpline(segments, gaps, period, margin, cutoffs, (float(t[0]), float(t[-1])))


def _fit_segment(
    t: np.ndarray, p: np.ndarray, q: np.ndarray, cutoffs: tuple[float | None, float | None]
) -> _Segment:
    """One spline over (p, q) of a contiguous segment, each low-passed with its own cut-off."""
    columns = [cutoffs[0]] * 3 + [cutoffs[1]] * 4
    grid, values = lowpass(t, np.concatenate([p, q], axis=1), columns)
    # Two splines (each column's spline is the same as in one 7-column fit): the rates need
    # only the rotation's; the pose evaluation takes both at once (their coefficients joined).
    position, rotation = cubic_spline(grid, values[:, :3]), cubic_spline(grid, values[:, 3:])
    joined = np.concatenate([position.c, rotation.c], axis=2)
    return _Segment(
        float(t[0]),
        float(t[-1]),
        position,
        rotation,
        PPoly.construct_fast(joined, position.x, position.extrapolate),
    )


def interpolate_vicon(
    vicon: ViconStream,
    t_query: np.ndarray,
    *,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    smoothing: Smoothing = DEFAULT_SMOOTHING_HZ,
    edge_margin_s: float | None = None,
) -> PoseTrack:
    """Helmet pose, velocity, acceleration and body rates at the query times.

    Args:
        vicon: A :class:`helmetposer_data.bag.ViconPoses` or any object with ``t``, ``p``,
            ``q_wxyz`` and optionally ``valid``.
        t_query: (N,) query times [s] on the Vicon clock (e.g. IMU stamps - time offset).
        max_gap_s: Consecutive valid Vicon samples further apart than this bound a gap; query
            times inside it or within one Vicon period of its edges are invalid.
        smoothing: Low-pass half-gain frequency [Hz] for positions and rotations, or a pair
            ``(position_hz, rotation_hz)``, or ``"auto"`` (default :data:`DEFAULT_SMOOTHING_HZ`:
            :func:`adaptive_cutoffs`); None for the interpolating cubic spline.
        edge_margin_s: Query times closer than this to a gap edge are invalid; None for one
            Vicon period.

    Returns:
        The :class:`PoseTrack` in the helmet frame, NaN where not valid.

    Raises:
        InterpolationError: See :func:`fit_vicon`; also non-finite query times.
    """
    spline = fit_vicon(vicon, max_gap_s=max_gap_s, smoothing=smoothing, edge_margin_s=edge_margin_s)
    return spline.evaluate(t_query)


def transform_track(track: PoseTrack, R_HI: np.ndarray, p_HI: np.ndarray) -> PoseTrack:
    """The track of the IMU frame rigidly attached to the helmet.

    ``R_WI = R_WH R_HI``, ``p_WI = p_WH + R_WH p_HI``,
    ``v_WI = v_WH + R_WH (omega_H x p_HI)``, ``omega_I = R_HI^T omega_H``,
    ``a_WI = a_WH + R_WH (alpha_H x p_HI + omega_H x (omega_H x p_HI))``,
    ``alpha_I = R_HI^T alpha_H``.

    Args:
        track: Helmet track (frame ``H``).
        R_HI: (3,3) rotation IMU -> helmet.
        p_HI: (3,) IMU origin in the helmet frame [m].

    Returns:
        The :class:`PoseTrack` of frame ``I`` (same times, validity and gaps).
    """
    R_HI = np.asarray(R_HI, dtype=np.float64)
    p_HI = np.asarray(p_HI, dtype=np.float64).reshape(3)
    R_WH = so3.quat_to_matrix(track.q_wxyz)
    omega, alpha = track.omega_body, track.alpha_body
    lever_rate = np.cross(omega, p_HI)
    p = track.p + R_WH @ p_HI
    v = track.v + np.einsum("nij,nj->ni", R_WH, lever_rate)
    a = None
    if track.a is not None and alpha is not None:
        lever_acc = np.cross(alpha, p_HI) + np.cross(omega, lever_rate)
        a = track.a + np.einsum("nij,nj->ni", R_WH, lever_acc)
    q = so3.quat_multiply(track.q_wxyz, so3.matrix_to_quat(R_HI)[None, :])
    return replace(
        track,
        p=p,
        q_wxyz=q,
        v=v,
        omega_body=omega @ R_HI,
        a=a,
        alpha_body=None if alpha is None else alpha @ R_HI,
    )
