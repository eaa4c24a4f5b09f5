"""Honest standard errors and the separability decision of groundtruth.intrinsics (issue 14).

The standard errors are a delete-one-block jackknife (blocks of
``intrinsics.JACKKNIFE_BLOCK_S`` of consecutive bias segments) scaled by the Student-t
factor of each element's effective degrees of freedom, so +-2 SE should cover the truth
with probability 0.954 when the
residuals are correlated within a block and the fit's nuisance (bias segments, shared
parameters) is solved jointly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom
from scipy.stats import t as student_t

from helmetposer_data.groundtruth import intrinsics as intr
from helmetposer_data.groundtruth.intrinsics._solver import (
    effective_dof,
    jackknife_blocks,
    small_sample_factor,
)
from tests.test_intrinsics import E_ACC, recording

RATE_HZ = 200.0


def test_blocks_are_runs_of_consecutive_segments_without_a_stub() -> None:
    assert jackknife_blocks(12, 4).tolist() == [0] * 4 + [1] * 4 + [2] * 4
    # a last run shorter than half a block joins the one before it
    assert jackknife_blocks(9, 4).tolist() == [0] * 4 + [1] * 5
    assert jackknife_blocks(3, 1).tolist() == [0, 1, 2]


def test_small_sample_factor_restores_the_two_se_coverage() -> None:
    """(t_dof/2)^2: |t_dof| <= 2 sqrt(factor) has probability 0.954, whole or fractional dof."""
    dofs = np.array([1.0, 2.5, 5.0, 9.0, 29.0])
    half_width = 2.0 * np.sqrt(small_sample_factor(dofs))
    coverage = 2.0 * student_t.cdf(half_width, dofs) - 1.0
    assert coverage == pytest.approx(np.full(dofs.size, 0.9545), abs=1e-3)
    assert small_sample_factor(np.array([999.0]))[0] == pytest.approx(1.0, abs=5e-3)


def test_effective_dof_matches_the_spread_of_a_simulated_jackknife_variance() -> None:
    """Satterthwaite's dof against Monte Carlo: 2 / dof = var(V) / mean(V)^2 of the variance.

    ``V = sum_b (u_b - mean u)^2`` with independent ``u_b ~ N(0, v_b)``: equal blocks give
    ``G - 1`` exactly (a chi-square), one block carrying everything gives 1, and uneven
    leverage lies between, where the moment match is checked by simulation.
    """
    rng = np.random.default_rng(3)
    cases = np.array(
        [
            [1.0] * 7,
            [1.0] + [0.0] * 6,
            [25.0, 16.0, 1.0, 1.0, 0.5, 0.2, 0.1],
            [4.0, 4.0] + [0.3] * 5,
        ]
    ).T  # (G, p): one column per case
    dof = effective_dof(cases)
    assert dof[0] == pytest.approx(6.0) and dof[1] == pytest.approx(1.0)
    assert 1.0 < dof[2] < dof[3] < 6.0
    u = rng.normal(size=(200_000, *cases.shape)) * np.sqrt(cases)
    V = ((u - u.mean(axis=1, keepdims=True)) ** 2).sum(axis=1)
    simulated = 2.0 * V.mean(axis=0) ** 2 / V.var(axis=0)
    assert dof[[0, 2, 3]] == pytest.approx(simulated[[0, 2, 3]], rel=0.02)


def test_block_jackknife_covers_the_truth_where_two_blocks_carry_the_excitation(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Known E, excitation in 2 of 7 blocks, white noise: +-2 SE covers as the t model says.

    60 s gyro recordings (15 segments of 4 s, 7 blocks of 2): the rate is 40x larger in
    two of the blocks. The block count's G - 1 = 6 degrees of freedom takes the five quiet
    blocks as information about the variance (their shifts are near 0), so the same fits
    with that factor cover less, below the 0.90 a user reads into +-2 SE; the effective
    dof (about 2 here) restores it. Bound: 60 recordings x 9 elements built for 0.954; the
    elements of one recording share the blocks, so take an effective n of 60 x 3 = 180:
    below 0.90 with probability binom.cdf(162, 180, 0.954) < 1 %.
    """
    from helmetposer_data.groundtruth.intrinsics import _solver

    rng = np.random.default_rng(8)
    t = np.arange(0.0, 60.0, 1.0 / RATE_HZ)
    E = np.array([[0.004, 0.012, -0.015], [0.018, -0.005, 0.010], [-0.011, 0.014, 0.003]])
    burst = ((t > 9.0) & (t < 15.0)) | ((t > 33.0) & (t < 39.0))
    freq = np.array([0.6, 1.1, 1.7])
    recordings = []
    for _ in range(60):
        phase = rng.uniform(0, 2 * math.pi, size=(3, 3))
        x = sum(np.sin(2 * math.pi * f * t[:, None] + phase[i]) for i, f in enumerate(freq))
        rate = np.asarray(x) * np.where(burst, 2.0, 0.05)[:, None]
        meas = rate @ (np.eye(3) + E).T + 2e-3 * rng.normal(size=rate.shape)
        recordings.append((meas, rate))

    def share_inside() -> float:
        inside = total = 0
        for meas, rate in recordings:
            est = intr.estimate_intrinsics(t, meas, rate, sensor="gyro", loss="none")
            assert est.excited.all()
            z = np.abs(est.E - E) / est.standard_error
            inside, total = inside + int((z <= 2).sum()), total + z.size
        return inside / total

    assert binom.cdf(162, 180, 0.954) < 0.01
    effective = share_inside()
    assert effective >= 0.90, effective
    monkeypatch.setattr(_solver, "effective_dof", lambda v: np.full(v.shape[1], v.shape[0] - 1.0))
    block_count = share_inside()
    assert block_count < 0.90 < effective, (block_count, effective)


def _correlated_noise(rng: np.random.Generator, n: int, tau_s: float, std: float) -> np.ndarray:
    """(n,3) AR(1) noise with correlation time ``tau_s`` (a motion-correlated truth error)."""
    a = math.exp(-1.0 / (RATE_HZ * tau_s))
    e = rng.normal(size=(n, 3)) * std * math.sqrt(1 - a * a)
    out = np.empty_like(e)
    out[0] = e[0] / math.sqrt(1 - a * a)
    for k in range(1, n):
        out[k] = a * out[k - 1] + e[k]
    return out


def test_block_jackknife_covers_the_truth_under_correlated_truth_errors() -> None:
    """Known E, a truth error correlated over 1 s: +-2 SE covers it as the t model says.

    12 recordings of 60 s (the analytic walking motion of tests/test_intrinsics.py, exact
    truth plus AR(1) errors of 0.02 m/s^2 with a 1 s correlation time, i.e. many 2 s
    segments long), 9 accelerometer elements each. Bound: the SEs are built for 0.954; the
    elements of one recording are correlated, so take an effective n of 12 x 3 = 36: the
    share inside is below 0.80 with probability binom.cdf(28, 36, 0.954) < 1 %.
    """
    rng = np.random.default_rng(5)
    inside = total = 0
    z_per_segment = []
    for seed in range(12):
        rec = recording(seed=seed, duration_s=60.0)
        truth = rec.f_true + _correlated_noise(rng, rec.t.size, 1.0, 0.02)
        est = intr.estimate_intrinsics(rec.t, rec.acc, truth, sensor="accel")
        z = np.abs(est.E - E_ACC)[est.excited] / est.standard_error[est.excited]
        inside, total = inside + int((z <= 2).sum()), total + z.size
        one = intr.estimate_intrinsics(
            rec.t, rec.acc, truth, sensor="accel", jackknife_block_s=intr.DEFAULT_SEGMENT_S["accel"]
        )
        z_per_segment.extend((np.abs(one.E - E_ACC) / one.standard_error)[one.excited])
    assert binom.cdf(28, 36, 0.954) < 0.01
    assert total >= 90  # most elements separable on this motion
    assert inside / total >= 0.80, (inside, total)
    # the per-segment jackknife (segments as independent) is the overconfident one
    share_per_segment = float((np.asarray(z_per_segment) <= 2).mean())
    assert share_per_segment < inside / total, (share_per_segment, inside / total)


def test_a_recording_that_cannot_separate_an_element_holds_and_reports_it() -> None:
    """Upright head (gravity on z only): the z column is held, reported, not corrected."""
    rec = recording(seed=3, upright=True)
    acc = intr.estimate_intrinsics(rec.t, rec.acc, rec.f_vicon, sensor="accel", label="up/accel")
    gyro = intr.estimate_intrinsics(rec.t, rec.gyro, rec.omega_vicon, sensor="gyro")
    assert not acc.excited[:, 2].any() and (acc.E[:, 2] == 0).all()
    own = intr.RecordingIntrinsics(gyro=gyro, accel=acc, label="up")
    matrices, sources = own.correction()
    assert (matrices["accel"][:, 2] == 0).all()
    assert sources["accel"].startswith("recording; held at 0:")
    assert set(acc.held) == {name for name in acc.held if name.endswith("z")}
    assert len(acc.held) == 3
    report = acc.to_dict()
    assert sum(1 for row in report["excited"] for v in row if not v) == 3  # type: ignore[union-attr]


def _linear_twin(rise_C: float, k_s: np.ndarray, G: np.ndarray) -> dict[str, np.ndarray]:
    """A twin truth mapping for one IMU: a known M, a constant warm-up rise, a g-sensitivity."""
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 40.0, 1.0 / RATE_HZ)
    phase = rng.uniform(0, 2 * math.pi, size=(3, 3))
    freq = np.array([0.7, 1.3, 1.9])
    x = sum(np.sin(2 * math.pi * f * t[:, None] + phase[i]) for i, f in enumerate(freq))
    f_I = np.array([0.0, 0.0, 9.81]) + 2.0 * x[:, ::-1]
    M = np.eye(3) + np.array(
        [[0.004, 0.012, -0.015], [0.018, -0.005, 0.010], [-0.011, 0.014, 0.003]]
    )
    error = x @ (M - np.eye(3)).T + rise_C * k_s * x + f_I @ G.T
    bias = 0.01 + 1e-3 * t[:, None] * np.ones(3)
    return {
        "imu/t_rel": t,
        "imu/omega_I": x,
        "imu/f_I": f_I,
        "imu/error_gyro": error + bias,
        "imu/bias_gyro": bias,
        "M": M,
    }


def test_effective_truth_is_the_device_matrix_of_a_linear_sensor() -> None:
    """No g-sensitivity: the truth is M - I plus the (constant) warm-up term, exactly.

    Independent reference: the twin's own parameters; the band regression of a linear
    sensor must return them to round-off whatever the motion.
    """
    from tests.support.helmet_truth import linear_effective_intrinsics

    k_s = np.array([4e-4, -2e-4, 1e-4])
    twin = _linear_twin(5.0, k_s, np.zeros((3, 3)))
    idx = np.arange(twin["imu/t_rel"].size)
    E = linear_effective_intrinsics(twin, "imu", idx, "gyro")
    expected = twin["M"] - np.eye(3) + np.diag(5.0 * k_s)
    assert np.abs(E - expected).max() < 1e-9


def test_effective_truth_takes_the_g_sensitivity_a_linear_fit_must_take() -> None:
    """A g-sensitivity ``G f`` with ``f`` a linear function of the rate is an E of ``G A``.

    The twin's ``f = g + A x`` (A a known 3x3, here 2 x the axis reversal): ``G f`` is a
    constant (a bias) plus ``G A x``, which any linear model must take as intrinsics. The
    earlier truth (``M - I`` only) missed it.
    """
    from tests.support.helmet_truth import linear_effective_intrinsics

    G = np.full((3, 3), 1.8e-4) * np.array([[1, -1, 0.5], [0.3, 1, -1], [-0.7, 0.2, 1]])
    twin = _linear_twin(0.0, np.zeros(3), G)
    idx = np.arange(twin["imu/t_rel"].size)
    E = linear_effective_intrinsics(twin, "imu", idx, "gyro")
    A = 2.0 * np.eye(3)[::-1]
    assert np.abs(E - (twin["M"] - np.eye(3) + G @ A)).max() < 1e-9
    assert np.abs(G @ A).max() > 1e-4  # as large as the Livox gyro's standard errors
