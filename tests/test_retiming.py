"""Stamp re-timing (issue 10 g): jitter removed on fixed-rate clocks, left alone elsewhere."""

from __future__ import annotations

import numpy as np
import pytest

from helmetposer_data.groundtruth.retiming import RetimingError, retime


def clock_stamps(
    n: int, period: float, jitter: float, *, drop: slice | None = None, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(true tick times, stamps with clipped Gaussian jitter); ``drop`` removes frames."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    if drop is not None:
        k = np.delete(k, np.arange(n)[drop])
    true = 12.5 + period * (1.0 + 30e-6) * k
    return true, true + np.clip(rng.normal(size=k.size), -3.0, 3.0) * jitter


@pytest.mark.parametrize(("period", "jitter"), [(0.02, 3e-4), (0.005, 3e-4), (0.005, 4e-4)])
def test_jitter_is_removed_and_dropouts_stay_missing(period: float, jitter: float) -> None:
    true, stamps = clock_stamps(20_000, period, jitter, drop=slice(5000, 5012))
    result = retime(stamps, name="test")
    assert result.applied and result.source == "rounding" and result.reason == ""
    assert result.n_missing == 12
    assert result.period_s == pytest.approx(period * (1 + 30e-6), rel=1e-7)
    # The jitter removed is the jitter put in (clipped at 3 sigma: 0.9866 of it) ...
    assert result.jitter_rms_s == pytest.approx(0.9866 * jitter, rel=0.03)
    # ... and what is left is a small fraction of it (the wander average over 10 s).
    assert np.sqrt(np.mean((result.t - true) ** 2)) < 0.1 * jitter
    assert result.summary()["jitter_rms_ms"] == pytest.approx(1e3 * result.jitter_rms_s)


def test_a_dropout_after_publishing_leaves_a_seq_gap() -> None:
    """Messages lost by the recorder: a gap in the stamps and in seq (ROS1 counts published)."""
    true, stamps = clock_stamps(3000, 0.02, 2e-4, drop=slice(1000, 1100))
    seq = np.r_[np.arange(1000), np.arange(1100, 3000)] + 7
    result = retime(stamps, seq, name="vicon")
    assert result.applied and result.source == "seq" and result.n_missing == 100
    assert np.sqrt(np.mean((result.t - true) ** 2)) < 0.1 * 2e-4


@pytest.mark.parametrize("n_dropped", [1, 3])
def test_a_dropout_before_publishing_leaves_seq_continuous(n_dropped: int) -> None:
    """Frames the driver never published: a gap in the stamps, none in seq (issue 14).

    Numbering the frames by seq squeezed the dropout (every later frame one period early);
    the frames come from the stamps, seq only bounds them.
    """
    true, stamps = clock_stamps(5000, 0.005, 2e-4, drop=slice(2500, 2500 + n_dropped))
    seq = np.arange(stamps.size) + 40  # 99.98 % of the seq steps agree with the stamps
    result = retime(stamps, seq, name="imu")
    assert result.applied, result.reason
    assert result.source == "seq" and result.n_missing == n_dropped
    assert np.sqrt(np.mean((result.t - true) ** 2)) < 0.1 * 2e-4
    assert np.abs(result.t - true).max() < 0.2 * 0.005  # no frame moved by a period


def test_seq_that_contradicts_the_stamps_is_refused_and_a_restarted_seq_ignored() -> None:
    true, stamps = clock_stamps(3000, 0.02, 2e-4)
    seq = np.arange(3000)
    seq[1500:] += 5  # seq says 5 messages were lost where the stamps show none
    result = retime(stamps, seq, name="vicon")
    assert not result.applied and "seq" in result.reason and np.array_equal(result.t, stamps)
    restarted = np.r_[np.arange(1500), np.arange(1500)]  # the driver restarted: no dropout info
    again = retime(stamps, restarted, name="vicon")
    assert again.applied and again.source == "rounding" and again.n_missing == 0
    assert np.sqrt(np.mean((again.t - true) ** 2)) < 0.1 * 2e-4


def test_a_slowly_wandering_clock_is_followed() -> None:
    k = np.arange(60_000)
    wander = 2e-4 * np.sin(2 * np.pi * k / 60_000)  # 0.2 ms over 5 minutes (temperature)
    true = 3.0 + 0.005 * k + wander
    stamps = true + np.random.default_rng(1).normal(0.0, 2e-4, k.size)
    result = retime(stamps)
    assert result.applied
    assert np.abs(result.t - true).max() < 5e-5


def _arrival_stamps(
    n: int, period: float, latency_std: float, drop: tuple[int, ...] = (), seed: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """True sample times and arrival stamps: one-sided exponential latency, bursts."""
    rng = np.random.default_rng(seed)
    k = np.delete(np.arange(n), list(drop))
    true = 7.0 + period * (1 + 3e-5) * k  # a device crystal 30 ppm fast
    latency = 3e-3 + np.minimum(rng.exponential(latency_std, k.size), 6 * latency_std)
    gap = 5e-5 * np.arange(k.size)  # a packet never arrives before the one sent earlier
    return true, gap + np.maximum.accumulate(true + latency - gap)


def test_arrival_stamps_with_bursts_are_put_back_on_the_device_clock() -> None:
    true, stamps = _arrival_stamps(60_000, 0.005, 4.5e-4, drop=(1000, 30_000, 30_001))
    dt = np.diff(stamps)
    assert (dt < 0.5 * 0.005).sum() > 50  # bursts: the plain clock fit refuses them
    result = retime(stamps, name="vn100")
    assert result.applied and result.source == "arrival" and result.n_missing == 3
    # The clock is the device's up to a constant (the mean latency stays in the stamps).
    error = (result.t - true) - np.mean(result.t - true)
    assert np.abs(error).max() < 2e-5, np.abs(error).max()
    assert abs(np.mean(result.t - stamps)) < 1e-9  # the mean stamp is kept


def test_stamps_not_on_a_fixed_rate_clock_are_left_alone() -> None:
    rng = np.random.default_rng(2)
    irregular = np.cumsum(rng.uniform(0.001, 0.01, 5000))
    result = retime(irregular, name="irregular")
    assert not result.applied and np.array_equal(result.t, irregular)
    assert "fixed-rate clock" in result.reason
    # Bursts of buffered messages: two stamps per tick.
    burst = np.sort(np.repeat(np.arange(3000) * 0.02, 2) + rng.uniform(0, 1e-3, 6000))
    result = retime(burst, name="bursts")
    assert not result.applied and "bursts" in result.reason
    # Latency of most of a period: the frames cannot be numbered.
    _, late = _arrival_stamps(5000, 0.005, 2e-3)
    result = retime(late, name="late")
    assert not result.applied and "as arrival stamps" in result.reason
    # Jitter of a third of a period is not jitter any more.
    _, noisy = clock_stamps(5000, 0.005, 1.5e-3)
    assert not retime(noisy).applied
    assert not retime(np.arange(10.0)).applied  # too few
    assert "strictly increasing" in retime(np.r_[np.arange(100.0), 50.0]).reason


def test_bad_input_raises() -> None:
    with pytest.raises(RetimingError, match="finite"):
        retime(np.array([0.0, np.nan, 1.0]), name="imu")
