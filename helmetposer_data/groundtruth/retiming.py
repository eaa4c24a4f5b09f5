"""Stamp re-timing: fixed-rate frames put back on their clock (issue 10 g).

Vicon frames come at a hardware-fixed rate and IMU samples at a crystal rate, but the stamps a
driver writes carry its arrival jitter (0.1-0.5 ms). Differentiating the Vicon poses or
integrating the IMU over jittered stamps turns that jitter into label noise. When the data
supports it, :func:`retime` replaces the stamps by a robust clock fit::

    t_k = a + b k + w(k)          k: frame number, w: slow clock wander

- ``k`` comes from rounding the stamp intervals to whole periods and then each stamp to the
  nearest tick of the fitted clock, so dropped frames are missing ``k`` (never squeezed).
  Header sequence numbers (``seq``) do not number the frames: ROS1 ``seq`` counts the
  messages a driver *published*, so a frame the driver never published (a sensor or driver
  dropout) leaves no gap in ``seq``, and numbering by ``seq`` would squeeze it (one such
  dropout shifted every later frame by a period and the re-timing was refused). A gap in
  ``seq`` is a dropout after publishing: at least that many frames passed. So ``seq``, when
  given and increasing, is a check: the frame steps must be at least its steps, else the
  stamps are left alone (the reason says so);
- ``a, b``: least squares, refitted without outliers (beyond 5 robust sigma or 0.3 periods);
- ``w``: the fit residual averaged over ``wander_s`` (10 s), which keeps a slowly drifting
  crystal (temperature) and removes the sample-to-sample jitter; kept only where it stands
  out of its own averaging noise (3 sigma), else the clock is the straight line.

*Supported* means: stamps strictly increasing, one stamp per clock tick, at least 99 % of
the stamps within ``0.3`` periods of the fit, none further than 0.4 periods, and a jitter
(RMS of stamp minus fit) below ``0.1`` period. Where that fails on the clock's shape
(bursts, stamps off the grid, too much jitter), the stamps are tried as *arrival stamps*
(:func:`_arrival_clock`: a driver that stamps on arrival adds a one-sided latency, and a
late message holds the next ones into a burst; the clock is the stamps' lower envelope;
``source`` ``"arrival"``). Anything else (irregular sampling, latency of most of a period or
more) is left as stamped and the reason is reported.
Limit: the frame numbering from the intervals is reliable up to about 0.08 periods of jitter (0.4
ms at 200 Hz, 1.6 ms at 50 Hz); beyond, neighbouring stamps swap ticks and the stamps are
left alone. The fit keeps the mean stamp (least squares passes through the centroid), so a
constant transport delay stays in the stamps and is absorbed by the calibration's clock
offset.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> k = np.r_[0:500, 510:1000]          # ten frames dropped
    >>> stamps = 3.0 + 0.02 * k + rng.normal(0.0, 3e-4, k.size)
    >>> result = retime(stamps, name="vicon")
    >>> result.applied, result.n_missing, round(result.jitter_rms_s * 1e3, 1)
    (True, 10, 0.3)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.robust import robust_std

__all__ = ["MAX_JITTER_PERIODS", "Retiming", "RetimingError", "retime"]

#: Stamps whose jitter RMS exceeds this fraction of the period are not re-timed.
MAX_JITTER_PERIODS = 0.1
#: An interval counts as on the grid when within this many periods of a whole number.
GRID_TOLERANCE_PERIODS = 0.3
#: Fraction of the intervals that must lie on the grid.
MIN_ON_GRID = 0.99
#: A re-timed stamp may move at most this many periods.
MAX_SHIFT_PERIODS = 0.4
#: Default averaging window of the clock wander [s].
DEFAULT_WANDER_S = 10.0
#: The clock wander is kept when its RMS exceeds this many times its averaging noise.
WANDER_SIGNIFICANCE = 3.0
#: Fewer stamps than this are never re-timed.
MIN_STAMPS = 50
#: Arrival stamps: samples per block of the lower-envelope fit, and its quantile.
ARRIVAL_BLOCK = 200
ARRIVAL_QUANTILE = 0.02
#: Arrival stamps: a stamp more than this many periods before the clock counts as "before".
ARRIVAL_BELOW_PERIODS = 0.1
#: Arrival stamps: at most this share of the stamps may lie before the clock.
ARRIVAL_MAX_BELOW = 0.01
#: Arrival stamps: latencies beyond this many periods above the clock make numbering ambiguous.
ARRIVAL_MAX_LATENCY_PERIODS = 0.85


class RetimingError(HelmetPoserError, ValueError):
    """Stamps that cannot be examined at all (not 1-D, not finite)."""


@dataclass(frozen=True)
class Retiming:
    """Result of :func:`retime` for one stream.

    Attributes:
        t: (N,) the re-timed stamps, or the stamps unchanged when not applied [s].
        applied: Whether the stamps were replaced.
        period_s: Nominal frame period of the fit (NaN when not determined) [s].
        jitter_rms_s: RMS of stamp minus clock fit: the jitter removed (0 when not applied) [s].
        jitter_max_s: Largest ``|stamp - clock fit|`` (0 when not applied) [s].
        n_missing: Frames missing between the first and the last stamp (dropouts).
        source: ``"rounding"`` (frames from the stamps), ``"seq"`` (frames from the stamps,
            checked against the header sequence numbers) or ``"arrival"`` (the lower
            envelope of arrival stamps); ``""`` if not applied.
        reason: Why the stamps were left as they are (``""`` when applied).
    """

    t: np.ndarray
    applied: bool
    period_s: float
    jitter_rms_s: float
    jitter_max_s: float
    n_missing: int
    source: str
    reason: str

    def summary(self) -> dict[str, object]:
        """Report entry (JSON friendly): applied, period, jitter removed [ms], missing frames."""
        return {
            "applied": self.applied,
            "period_s": self.period_s,
            "jitter_rms_ms": 1e3 * self.jitter_rms_s,
            "jitter_max_ms": 1e3 * self.jitter_max_s,
            "n_missing": self.n_missing,
            "source": self.source,
            "reason": self.reason,
        }


def _unchanged(t: np.ndarray, reason: str, period: float = float("nan")) -> Retiming:
    return Retiming(t, False, period, 0.0, 0.0, 0, "", reason)


def _provisional_frames(t: np.ndarray, period: float) -> np.ndarray:
    """Frame numbers from the stamp intervals rounded to whole periods."""
    steps = np.rint(np.diff(t) / period)
    # No floor at one step: a late stamp rounds one interval up and the next one down, so the
    # running sum recovers; the single mis-numbered frame is fixed against the clock fit.
    return np.concatenate([[0.0], np.cumsum(steps)])


def _seq_steps(seq: np.ndarray | None, t: np.ndarray) -> np.ndarray | None:
    """(N-1,) steps of the header sequence numbers, None when absent or not increasing.

    A counter that restarts (a driver restarted) or is not per message says nothing about
    dropouts: it is not used.
    """
    if seq is None:
        return None
    seq = np.asarray(seq)
    if seq.shape != t.shape:
        return None
    steps = np.diff(seq.astype(np.int64))
    return steps if np.all(steps >= 1) else None


def _line_fit(k: np.ndarray, t: np.ndarray, period: float) -> tuple[float, float, np.ndarray]:
    """Least-squares ``t = a + b k``, refitted without outliers; returns a, b and inliers."""
    keep = np.ones(k.shape, bool)
    a = b = 0.0
    for _ in range(3):
        k_keep, t_keep = k[keep], t[keep]
        k_mean, t_mean = k_keep.mean(), t_keep.mean()
        kc = k_keep - k_mean
        b = float(np.dot(kc, t_keep - t_mean) / np.dot(kc, kc))
        a = float(t_mean - b * k_mean)
        residual = t - (a + b * k)
        r_keep = residual[keep]
        sigma = float(robust_std(r_keep, axis=None))
        new = np.abs(residual) <= min(max(5.0 * sigma, 1e-9), GRID_TOLERANCE_PERIODS * period)
        if new.sum() < MIN_STAMPS or np.array_equal(new, keep):
            break
        keep = new
    return a, b, keep


def _moving_means(
    columns: tuple[np.ndarray, ...], k: np.ndarray, half_width: float
) -> list[np.ndarray]:
    """Mean of each array over the samples whose frame number is within ``half_width`` of each.

    The window bounds are found once for all arrays (``k`` sorted).
    """
    lo = np.searchsorted(k, k - half_width, side="left")
    hi = np.searchsorted(k, k + half_width, side="right")
    count = hi - lo
    means = []
    for x in columns:
        cum = np.concatenate([[0.0], np.cumsum(x)])
        means.append((cum[hi] - cum[lo]) / count)
    return means


def _clock(
    k: np.ndarray, t: np.ndarray, period: float, wander_s: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Clock fit ``a + b k + w(k)`` at every frame, the inlier mask and the period ``b``."""
    a, b, inliers = _line_fit(k, t, period)
    residual = t - (a + b * k)
    half = 0.5 * wander_s / b
    # The wander is averaged over inliers only (an outlier stamp must not bend its neighbours).
    weight, mean_residual = _moving_means(
        (inliers.astype(np.float64), np.where(inliers, residual, 0.0)), k, half
    )
    wander = mean_residual / np.maximum(weight, 1e-12)
    # Kept only when it stands out of the averaging noise (jitter / sqrt(frames averaged)):
    # a clock that is linear keeps exactly linear stamps.
    noise = float(np.std(residual[inliers])) / np.sqrt(max(1.0, 2.0 * half))
    if float(np.sqrt(np.mean(wander**2))) < WANDER_SIGNIFICANCE * noise:
        wander = np.zeros_like(wander)
    return a + b * k + wander, inliers, b


def _block_frames(t: np.ndarray, period: float) -> np.ndarray:
    """Frame numbers inside one block from its least-latency stamp (drops included).

    With a latency shorter than a period, ``floor((t - envelope) / period)`` is the frame
    count since the block's start, whatever was dropped in between.
    """
    i = np.arange(t.size)
    envelope = float(np.min(t - period * i))
    return np.floor((t - envelope) / period + ARRIVAL_BELOW_PERIODS)


def _arrival_frames(t: np.ndarray, period: float) -> np.ndarray:
    """Frame numbers of arrival stamps: block by block, each block chained to the last."""
    k = np.empty(t.size)
    for lo in range(0, t.size, ARRIVAL_BLOCK):
        sel = slice(lo, min(t.size, lo + ARRIVAL_BLOCK))
        local = _block_frames(t[sel], period)
        if lo == 0:
            k[sel] = local
            continue
        prev = slice(max(0, lo - ARRIVAL_BLOCK), lo)
        envelope = float(np.min(t[prev] - period * k[prev]))
        first = np.floor((t[lo] - envelope) / period + ARRIVAL_BELOW_PERIODS)
        k[sel] = local - local[0] + max(first, k[lo - 1] + 1)
    return k


def _lower_envelope(k: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """``a + b k`` through the low quantile of the stamps, block by block (least latency)."""
    a, b = np.polyfit(k, t, 1)[::-1]
    residual = t - (a + b * k)
    n_blocks = max(1, k.size // ARRIVAL_BLOCK)
    size = k.size // n_blocks  # the last few stamps beyond n_blocks * size are left out
    shape = (n_blocks, size)
    centre = k[: n_blocks * size].reshape(shape).mean(axis=1)
    low = np.quantile(residual[: n_blocks * size].reshape(shape), ARRIVAL_QUANTILE, axis=1)
    if n_blocks < 2:
        return float(a + low[0]), float(b)
    da, db = np.polyfit(centre, low, 1)[::-1]
    return float(a + da), float(b + db)


def _arrival_clock(t: np.ndarray, seq_steps: np.ndarray | None, refused: str) -> Retiming:
    """Stamps with one-sided arrival latency (``refused``: why the plain clock fit was not).

    A driver that stamps on arrival adds a latency that is never negative; a late message
    holds the next ones, which then arrive in a burst. The device's clock is the stamps'
    lower envelope: frames numbered block by block from each block's least-latency stamp
    (:func:`_arrival_frames`), a line fitted through each block's low quantile, every frame
    numbered against that line, the line refitted.
    Supported when the latencies above that line are one-sided (at most
    :data:`ARRIVAL_MAX_BELOW` of them more than :data:`ARRIVAL_BELOW_PERIODS` periods below
    it) and shorter than :data:`ARRIVAL_MAX_LATENCY_PERIODS` periods, so the numbering is
    unambiguous. The re-timed stamps keep the mean stamp, like the plain fit (the mean latency
    stays for the calibration's clock offset).
    """
    period = float(np.median(np.diff(t)))
    k = _arrival_frames(t, period)
    for _ in range(2):
        a, b = _lower_envelope(k, t)
        k = np.floor((t - a) / b + ARRIVAL_BELOW_PERIODS)
    a, b = _lower_envelope(k, t)
    latency = t - (a + b * k)
    below = float(np.mean(latency < -ARRIVAL_BELOW_PERIODS * b))
    reason = ""
    if np.any(np.diff(k) < 1):
        reason = "the frames cannot be numbered"
    elif seq_steps is not None and np.any(np.diff(k) < seq_steps):
        reason = "the frame steps are shorter than the header seq says"
    elif below > ARRIVAL_MAX_BELOW:
        reason = f"{100 * below:.1f} % of the stamps lie before the clock: not one-sided latency"
    elif latency.max() > ARRIVAL_MAX_LATENCY_PERIODS * b:
        reason = (
            f"arrival latency up to {latency.max() * 1e3:.3f} ms (more than "
            f"{ARRIVAL_MAX_LATENCY_PERIODS} periods): the frame numbering is ambiguous"
        )
    if reason:
        return _unchanged(t, f"{refused}; as arrival stamps: {reason}", b)
    fitted = a + b * k + float(np.mean(latency))
    removed = t - fitted
    n_missing = int(k[-1] - k[0] + 1 - k.size)
    return Retiming(
        fitted, True, b, float(np.sqrt(np.mean(removed**2))), float(np.abs(removed).max()),
        n_missing, "arrival", "",
    )  # fmt: skip


def retime(
    t: np.ndarray,
    seq: np.ndarray | None = None,
    *,
    name: str = "<stream>",
    wander_s: float = DEFAULT_WANDER_S,
) -> Retiming:
    """Re-time fixed-rate stamps on a robust clock fit when the data supports it.

    Args:
        t: (N,) stamps [s], strictly increasing (others are left as they are).
        seq: (N,) header sequence numbers (ROS1 ``seq``: published messages), or None; a
            check of the frame numbering, never its source (module docstring).
        name: Stream name for messages.
        wander_s: Averaging window of the slow clock wander kept in the stamps [s].

    Returns:
        The :class:`Retiming` (``applied`` False, with the ``reason``, when not supported).

    Raises:
        RetimingError: ``t`` is not a 1-D array of finite stamps.
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise RetimingError(f"{name}: stamps must be a 1-D array of finite times [s]")
    if t.size < MIN_STAMPS:
        return _unchanged(t, f"only {t.size} stamps (need {MIN_STAMPS})")
    dt = np.diff(t)
    if np.any(dt <= 0):
        return _unchanged(t, f"{int(np.sum(dt <= 0))} stamps are not strictly increasing")
    period = float(np.median(dt))
    k = _provisional_frames(t, period)
    if np.any(np.diff(k) < 0):
        return _unchanged(t, "the stamp intervals do not number the frames consistently", period)
    fitted, _, b = _clock(k, t, period, wander_s)
    k = k + np.rint((t - fitted) / b)  # each frame to the nearest clock tick
    fitted, _, b = _clock(k, t, period, wander_s)
    seq_steps = _seq_steps(seq, t)
    source = "rounding" if seq_steps is None else "seq"
    if seq_steps is not None and np.any(np.diff(k) < seq_steps):
        short = int(np.sum(np.diff(k) < seq_steps))
        return _unchanged(
            t,
            f"{short} intervals are shorter than the header seq says (a seq gap of n is at "
            f"least n frames of a {b * 1e3:.3f} ms clock): the stamps and seq disagree",
            b,
        )
    if np.any(np.diff(k) < 1):
        shared = int(np.sum(np.diff(k) < 1))
        burst = (
            f"{shared} pairs of stamps fall on one tick of a {b * 1e3:.3f} ms clock: bursts "
            "of buffered messages, not a fixed-rate clock"
        )
        return _arrival_clock(t, seq_steps, burst)
    removed = t - fitted
    on_grid = float(np.mean(np.abs(removed) <= GRID_TOLERANCE_PERIODS * b))
    if on_grid < MIN_ON_GRID:
        off_grid = (
            f"only {100 * on_grid:.1f} % of the stamps lie within {GRID_TOLERANCE_PERIODS} "
            f"periods of a {b * 1e3:.3f} ms clock (need {100 * MIN_ON_GRID:.0f} %): not a "
            "fixed-rate clock"
        )
        return _arrival_clock(t, seq_steps, off_grid)
    jitter_rms = float(np.sqrt(np.mean(removed**2)))
    jitter_max = float(np.max(np.abs(removed)))
    if jitter_max > MAX_SHIFT_PERIODS * b or np.any(np.diff(fitted) <= 0):
        ambiguous = (
            f"the clock fit would move a stamp by {jitter_max * 1e3:.3f} ms, more than "
            f"{MAX_SHIFT_PERIODS} periods: the frame numbering is ambiguous"
        )
        return _arrival_clock(t, seq_steps, ambiguous)
    if jitter_rms > MAX_JITTER_PERIODS * b:
        jitter = f"stamp jitter {jitter_rms * 1e3:.3f} ms RMS exceeds {MAX_JITTER_PERIODS} periods"
        return _arrival_clock(t, seq_steps, jitter)
    n_missing = int(k[-1] - k[0] + 1 - k.size)
    return Retiming(fitted, True, b, jitter_rms, jitter_max, n_missing, source, "")
