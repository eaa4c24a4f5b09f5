"""Random-effects pooling of a device's recordings (issue 14 item 3: an honest device SE).

Known answers: per-recording estimates drawn with a known between-recording spread ``tau``
(``y_i = mu + u_i + e_i``, ``u_i ~ N(0, tau^2)``, ``e_i ~ N(0, se_i^2)``). Every bound is
derived from the model (the exact chi-square law of the sample variance, binomial
coverage), none taken from a run.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import chi2, norm

from helmetposer_data.groundtruth import intrinsics as intr
from helmetposer_data.groundtruth.intrinsics import IntrinsicsEstimate, random_effects

NOMINAL = float(2 * norm.cdf(2.0) - 1)  # +-2 SE: 95.45 %
REPLICATES = 2000
# 4 binomial standard deviations below the nominal coverage of REPLICATES draws
COVERAGE_FLOOR = NOMINAL - 4 * math.sqrt(NOMINAL * (1 - NOMINAL) / REPLICATES)
METHODS = ("paule_mandel", "dersimonian_laird")


def _draw(
    rng: np.random.Generator, k: int, tau: float, mu: float = 2e-3
) -> tuple[np.ndarray, np.ndarray]:
    """k estimates with standard errors spread over a factor 4 (as the twin's recordings)."""
    se = 4e-4 * np.exp(rng.uniform(np.log(0.5), np.log(2.0), k))
    return mu + rng.normal(0.0, tau, k) + rng.normal(0.0, se), se**2


@pytest.mark.parametrize("method", METHODS)
def test_tau_is_recovered_within_its_exact_sampling_law(method: str) -> None:
    """Equal variances: both estimators are ``s^2 - v``, with ``s^2 ~ (v + tau^2) chi2/(k-1)``."""
    rng = np.random.default_rng(14)
    k, se, tau = 200, 4e-4, 1e-3
    y = 2e-3 + rng.normal(0.0, tau, k) + rng.normal(0.0, se, k)
    pooled = random_effects(y, np.full(k, se**2), method=method)  # type: ignore[arg-type]
    statistic = (k - 1) * (pooled.tau**2 + se**2) / (tau**2 + se**2)
    assert 1e-4 < chi2.cdf(statistic, k - 1) < 1 - 1e-4
    assert pooled.tau**2 == pytest.approx(np.var(y, ddof=1) - se**2, rel=1e-6)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("tau", [0.0, 8e-4])
def test_the_pooled_value_is_covered_by_two_standard_errors(method: str, tau: float) -> None:
    """9 recordings as a device has them: +-2 SE covers the device value at the nominal rate.

    ``tau`` 0 (the recordings agree) and twice the median standard error (the twin's
    gravity column); the fixed-effect combination (``"none"``) is shown to fail the same
    bound when ``tau > 0``, so the test can fail.
    """
    rng = np.random.default_rng(7 if tau else 8)
    mu, k = 2e-3, 9
    covered = {method: 0, "none": 0}
    z = []
    for _ in range(REPLICATES):
        y, v = _draw(rng, k, tau, mu)
        for m in covered:
            pooled = random_effects(y, v, method=m)  # type: ignore[arg-type]
            covered[m] += abs(pooled.mean - mu) <= 2 * pooled.standard_error
            if m == method:
                z.append((pooled.mean - mu) / pooled.standard_error)
    assert covered[method] / REPLICATES >= COVERAGE_FLOOR, covered
    assert abs(np.mean(z)) < 4 / math.sqrt(REPLICATES)  # unbiased (|z| RMS <= 1 by coverage)
    if tau:
        # inverse variance with tau = 2 se: its SE is ~1/sqrt(5) of the truth's spread
        assert covered["none"] / REPLICATES < COVERAGE_FLOOR - 0.2, covered


def test_one_recording_and_agreeing_recordings() -> None:
    one = random_effects(np.array([1e-3]), np.array([4e-8]))
    assert (one.mean, one.standard_error, one.tau, one.n) == (1e-3, pytest.approx(2e-4), 0.0, 1)
    same = random_effects(np.full(5, 1e-3), np.full(5, 4e-8))
    assert same.tau == 0.0 and same.q == 0.0
    # q < 1 is taken as 1 (modified Hartung-Knapp), then the t factor of 4 dof
    assert same.standard_error == pytest.approx(math.sqrt(4e-8 / 5 * intr._pooling.t_factor(4)))
    with pytest.raises(intr.IntrinsicsError, match="positive"):
        random_effects(np.array([1.0, 2.0]), np.array([1.0, 0.0]))
    with pytest.raises(intr.IntrinsicsError, match="as many"):
        random_effects(np.array([1.0, 2.0]), np.array([1.0]))
    with pytest.raises(intr.IntrinsicsError, match="unknown tau method"):
        random_effects(np.array([1.0]), np.array([1.0]), method="reml")  # type: ignore[arg-type]


def _estimate(E: np.ndarray, se: np.ndarray, excited: np.ndarray) -> IntrinsicsEstimate:
    var = np.where(excited, se**2, 0.0).ravel()
    return IntrinsicsEstimate(
        sensor="accel",
        E=np.where(excited, E, 0.0),
        standard_error=np.where(excited, se, np.inf),
        excited=excited,
        covariance=np.diag(var),
        residual_rms=np.full(3, 0.1),
        residual_rms_uncorrected=np.full(3, 0.2),
        n_samples=1000,
        n_segments=50,
        n_outliers=0,
    )


def test_combine_device_pools_each_element_with_random_effects() -> None:
    """A gravity column that scatters beyond its SEs: tau found, the device E covered."""
    rng = np.random.default_rng(3)
    k = 9
    E_dev = rng.normal(0.0, 5e-3, (3, 3))
    tau = np.zeros((3, 3))
    tau[:, 2] = 1.2e-3  # the gravity column of an upright head
    se = 4e-4 * np.exp(rng.uniform(np.log(0.5), np.log(2.0), (k, 3, 3)))
    excited = np.ones((3, 3), dtype=bool)
    fits = []
    for i in range(k):
        E = E_dev + rng.normal(0.0, 1.0, (3, 3)) * tau + rng.normal(0.0, 1.0, (3, 3)) * se[i]
        held = excited.copy()
        held[0, 0] = i > 0  # only the first recording does not excite xx
        fits.append(_estimate(E, se[i], held))
    device = intr.combine_device(fits, label="livox")
    fixed = intr.combine_device(fits, label="livox", method="none")
    assert device.excited.all() and device.between_recording_std is not None
    z = (device.E - E_dev) / device.standard_error
    # 9 elements, each |z| <= 2 with 95.4 %: 4 or more outside has probability < 1e-3
    assert np.count_nonzero(np.abs(z) > 2) <= 3, z
    # the gravity column's tau is found; where the recordings agree tau stays near 0
    # (tau^2 + se^2 is chi2 with 8 dof: below 3.3x at the 0.999 quantile, tau below 2.3x)
    assert (device.between_recording_std[:, 2] > 0).all()
    assert (device.between_recording_std[:, 2] < 3.0 * tau[:, 2]).all()
    assert (device.standard_error[:, 2] > 2 * fixed.standard_error[:, 2]).all()
    # the fixed-effect combination is the inverse-variance mean with no tau
    w = np.stack([1.0 / f.standard_error**2 for f in fits])
    mean = (w * np.stack([f.E for f in fits])).sum(0) / w.sum(0)
    np.testing.assert_allclose(fixed.E[1:, :], mean[1:, :], rtol=1e-12)
    assert fixed.between_recording_std is not None
    assert np.nanmax(fixed.between_recording_std) == 0.0
    # reported and round-tripped
    report = device.to_dict()
    json.dumps(report)
    back = IntrinsicsEstimate.from_dict(report)
    assert back.between_recording_std is not None
    np.testing.assert_allclose(back.between_recording_std, device.between_recording_std)


def test_combine_device_holds_on_the_information_not_on_the_small_sample_factor() -> None:
    """Two recordings: the t factor (1 dof, ~7x) widens the SE but does not hold the element."""
    excited = np.ones((3, 3), dtype=bool)
    se = np.full((3, 3), 2e-3)
    fits = [_estimate(np.full((3, 3), 1e-3), se, excited) for _ in range(2)]
    device = intr.combine_device(fits, hold_standard_error=5e-3)
    assert device.excited.all()
    assert (device.standard_error > 5e-3).all()  # sqrt(2e-6) * 7
    weak = [_estimate(np.full((3, 3), 1e-3), np.full((3, 3), 8e-3), excited) for _ in range(2)]
    with pytest.raises(intr.IntrinsicsError, match="no element excited"):
        intr.combine_device(weak, hold_standard_error=5e-3)
