"""The realistic twin against its truth: every effect on, labels within 1.15x the noise floor.

The twin (``synthetic.generate_sequence``, default realism) writes the recording, its clean
companion (same biases, intrinsics and dropouts; no noise, tilt, jumps, glitches, jitter or
drift) and the noise-only variant (the clean one plus sensor and Vicon noise). Running,
120 s, both IMUs.

Against the truth (issues 14 and 18): the truth is the twin's noise-free effective error in
the delivered frame with Eq. 10's weighting (``synthetic.labels.delivered_truth``). The
floor is the noise-only variant's labels against its truth; it must itself stay below the
analytic raw-edge floor computed from the noise densities (``tests.support.label_floor``),
so a pipeline error shared by every variant cannot raise the bound. The recording's labels
stay within 1.15x the floor, and their mean offset within what noise explains. Also against
the clean companion (issue 10's proof).
"""

from __future__ import annotations

import numpy as np
import pytest

from helmetposer_data.groundtruth import GroundTruth
from helmetposer_data.groundtruth.screening import REASONS
from tests.support.effects import versus_clean
from tests.support.label_floor import edge_floor, mean_offset, mean_offset_bound, rms
from tests.support.twin_labels import IMUS, Run, realistic_run, versus_truth

#: Every jump of the twin (5-15 mm) from 6 mm up must be screened (issue 14's bound); at 0.5 mm
#: Vicon noise the screening finds 84 % of injected 5 mm jumps and all of 6 mm
#: (``benchmarks/bench_groundtruth.py --screening``); running's heel strikes hide some 5 mm ones.
DETECTABLE_JUMP_M = 0.006


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    return realistic_run(tmp_path_factory.mktemp("realistic"), "A_r", duration_s=120.0)


def _pooled(diff: np.ndarray, valid: np.ndarray) -> float:
    return float(np.sqrt(np.mean(rms(diff, valid) ** 2)))


@pytest.mark.parametrize("kind", ["acc", "gyro"])
@pytest.mark.parametrize("imu", sorted(IMUS))
def test_labels_match_the_delivered_truth_within_15_percent_of_the_noise_floor(
    run, imu: str, kind: str
) -> None:
    main, noise = run["main"][imu], run["noise"][imu]
    valid = main.valid & noise.valid
    floor = rms(versus_truth(run, "noise", imu, kind), valid)
    # The floor is the noise's, not the pipeline's: below the analytic raw-edge floor. The
    # IMU-aided Vicon (pipeline version 5) takes the Vicon's noise without the motion, so the
    # floor is well below raw edges (measured 0.16-0.21x the cap for acc, 0.36-0.43x for
    # gyro; version 4's low-pass could not beat raw edges: 0.87-1.06x and 0.5-0.8x); 0.3x
    # and 0.6x the cap still fail a shared +0.1 m/s^2 / +5 mrad/s shift of every label (acc
    # floor sqrt(0.01^2 + 0.1^2) = 0.1 > 0.015; gyro 5.1 > 1.7 mrad/s).
    cap = edge_floor(run["noise"]["truth"], imu)[kind]
    assert (floor < (0.3 if kind == "acc" else 0.6) * cap).all(), (kind, floor, cap)
    diff = versus_truth(run, "main", imu, kind)
    # Issue 14's target. Measured (seed 0, 120 s; `python benchmarks/bench_realistic_floor.py`
    # prints these figures): acc 1.009 (livox) / 1.018 (vectornav), gyro
    # 1.001 / 1.001; floors 0.0102 / 0.0090 m/s^2 and 1.13 / 1.12 mrad/s pooled over the axes
    # (with the VN-100's arrival stamps re-timed; before that, this test measured 1.26).
    assert _pooled(diff, valid) < 1.15 * _pooled(floor[None, :], np.ones(1, bool)), (
        kind,
        rms(diff, valid),
        floor,
    )
    # No constant offset against the truth beyond what the noise explains (a shift of the
    # labels, a wrong frame or a wrong gravity would show here first).
    offset = np.abs(mean_offset(diff, valid))
    bound = mean_offset_bound(floor, int(valid.sum()))
    assert (offset < bound).all(), (kind, offset, bound)


@pytest.mark.parametrize("imu", sorted(IMUS))
def test_labels_stay_within_15_percent_of_the_noise_floor(run, imu: str) -> None:
    main, noise = run["main"][imu], run["noise"][imu]
    clean = run["clean"][imu]
    assert isinstance(main, GroundTruth) and isinstance(noise, GroundTruth)
    assert isinstance(clean, GroundTruth)
    acc, gyro = versus_clean(main, clean)
    acc_floor, gyro_floor = versus_clean(noise, clean)
    # Measured (seed 0): ratios 1.026 / 1.007 (livox), 1.037 / 1.007 (vectornav).
    assert acc < 1.15 * acc_floor and gyro < 1.15 * gyro_floor
    assert (~main.valid).mean() <= 0.08


@pytest.mark.parametrize("imu", sorted(IMUS))
def test_tilt_and_drift_match_the_simulation(run, imu: str) -> None:
    truth = run["main"]["truth"]
    gt = run["main"][imu]
    assert isinstance(gt, GroundTruth)
    g_true = np.asarray(truth["vicon/gravity_V"])
    cos = g_true @ gt.gravity_w / (np.linalg.norm(g_true) * np.linalg.norm(gt.gravity_w))
    assert np.rad2deg(np.arccos(min(1.0, cos))) < 0.05  # measured 0.003 / 0.001 deg
    drift_true = float(truth[f"{imu}/clock_drift_ppm"])
    cal = gt.calibration
    # The time offset where the calibration states it (its clock reference; the simulated
    # offset holds at t_rel = 0 and the stamps drift by drift_true ppm from there).
    t_ref = cal.clock_reference_s - truth.time_origin_s
    offset_true = float(truth[f"{imu}/clock_offset_s"]) + 1e-6 * drift_true * t_ref
    # Measured error 0.01-0.08 ms; bound: 3x its stated 1-sigma, at least 0.25 ms (the
    # largest error measured on the twin, 0.2 ms, plus margin), so a 0.5 ms error fails.
    error = abs(cal.time_offset_s - offset_true)
    assert error < max(2.5e-4, 3.0 * cal.time_offset_std_s), (error, cal.time_offset_std_s)
    # Two minutes give a 1-sigma of ~2 ppm (five minutes: ~1 ppm, tests/test_effects.py).
    assert abs(cal.clock_drift_ppm - drift_true) < max(2.0, 3.0 * cal.clock_drift_std_ppm)
    if drift_true == 0.0:
        assert cal.clock_drift_ppm == 0.0  # the VN-100 is stamped on the host clock


@pytest.mark.parametrize("imu", sorted(IMUS))
def test_every_detectable_jump_and_every_glitch_is_screened(run, imu: str) -> None:
    truth = run["main"]["truth"]
    gt = run["main"][imu]
    assert isinstance(gt, GroundTruth)
    w = gt.windows
    events = [
        (start, end)
        for (start, end), offset in zip(
            np.asarray(truth["vicon/jumps"]).reshape(-1, 2),
            np.asarray(truth["vicon/jump_offsets_m"]).reshape(-1, 3),
            strict=True,
        )
        if np.linalg.norm(offset) >= DETECTABLE_JUMP_M
    ]
    events += [tuple(g) for g in np.asarray(truth["vicon/glitches"]).reshape(-1, 2)]
    assert events
    for start, end in events:
        touching = (w.t1 >= start) & (w.t0 <= end)
        assert touching.any() and not gt.valid[touching].any(), (start, end)
        assert (gt.reasons[touching] == REASONS["vicon_outlier"]).all()
