"""Benchmark and accuracy figures of the ground-truth pipeline on the synthetic twin.

Speed (default): a 5-minute synthetic sequence (bag written once into a temp folder), the
whole pipeline (calibrate, interpolate, pre-integrate, solve, denoise) timed, and the
pre-integration work side by side with

(a) gtsam: a per-window loop of ``PreintegratedImuMeasurementsManifold.integrateMeasurement``
    per sample plus ``predict`` for the bias Jacobians (the same Euler scheme, same values);
(b) a straightforward per-sample Python implementation of our midpoint scheme.

Each implementation does one pass (every window, values and bias Jacobians); the pipeline
does ``n_passes`` of them (zero bias + solver re-integrations), reported too.

Accuracy (``--accuracy``): every motion and IMU, version 1's noisy twin and the noise-free
twin, euler and midpoint: RMS error of the per-window and denoised biases against the
simulated truth, the calibration errors and the Delta-alpha figures. These are the tables of
docs/GROUNDTRUTH.md.

Realistic (``--realistic``): issue 10's proof on the realistic twin (every effect on) with its
clean companion: label RMS against the noise floor, tilt and drift errors, jitter removed,
every Vicon jump and glitch with the windows it touches and how many were flagged, and the
lag-1 correlation of the label errors.

Screening (``--screening``): the Vicon screening alone on ``--sequences`` realistic twins:
how many of their own jumps and glitches it flags, how much time it flags elsewhere, and
the share of injected jumps of 3-8 mm it finds (``--injected`` per sequence and size).

Usage:
    python benchmarks/bench_groundtruth.py [--duration 300] [--repeat 3]
    python benchmarks/bench_groundtruth.py --accuracy [--duration 300]
    python benchmarks/bench_groundtruth.py --realistic [--duration 300]
    python benchmarks/bench_groundtruth.py --screening [--sequences 12] [--injected 8]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from helmetposer_data import registry, so3, synthetic
from helmetposer_data.bag import read_sequence, read_vicon
from helmetposer_data.config import (
    CALIBRATION_SMOOTHING_HZ,
    DEFAULT_SMOOTHING_HZ,
    GroundTruthConfig,
)
from helmetposer_data.groundtruth import compute_ground_truth, vicon_front
from helmetposer_data.groundtruth.calibration import Calibration, calibrate
from helmetposer_data.groundtruth.preintegration import preintegrate
from helmetposer_data.metrics import evaluate_correction, oracle_report
from tests.support.effects import versus_clean
from tests.support.gtsam_reference import gtsam_windows

IMUS = {"livox": "/livox/imu", "vectornav": "/vectorNAV/IMU"}
#: Version 1's twin (noise only): the accuracy tables score labels against the additive bias.
BASIC = synthetic.RealismConfig.basic()
#: The issue-10 steps switched off (version 1's pipeline), for the speed comparison.
PLAIN = {
    "retime_stamps": False,
    "estimate_clock_drift": False,
    "estimate_tilt": False,
    "screen_windows": False,
}
ACC_UNITS = {"livox": "g", "vectornav": "m/s^2"}


def best_of(repeat: int, fn, *args, **kwargs):
    """Minimum wall time over ``repeat`` runs and the last result."""
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn(*args, **kwargs)
        times.append(time.perf_counter() - t0)
    return min(times), result


# --------------------------------------------------------------------------- baselines


def gtsam_pass(t, acc, gyro, windows, bias_acc, bias_gyro):
    """(a) One pre-integration pass with gtsam: values and bias Jacobians per window."""
    return np.array([w.alpha for w in gtsam_windows(t, acc, gyro, windows, bias_acc, bias_gyro)])


def python_pass(t, acc, gyro, windows, bias_acc, bias_gyro):
    """(b) One midpoint pass, sample by sample in Python (values and bias Jacobians)."""
    out = np.zeros((len(windows), 3))
    for k, (start, stop) in enumerate(zip(windows.start, windows.stop, strict=True)):
        ba, bg = bias_acc[k], bias_gyro[k]
        R, Jg = np.eye(3), np.zeros((3, 3))
        alpha, beta = np.zeros(3), np.zeros(3)
        Jaa, Jag, Jba, Jbg = (np.zeros((3, 3)) for _ in range(4))
        for i in range(start, stop):
            h = t[i + 1] - t[i]
            phi = (0.5 * (gyro[i] + gyro[i + 1]) - bg) * h
            dR = so3.exp(phi)
            R1 = R @ dR
            Jg1 = dR.T @ Jg - so3.right_jacobian(phi) * h
            f0, f1 = acc[i] - ba, acc[i + 1] - ba
            a = 0.5 * (R @ f0 + R1 @ f1)
            da_ba = -0.5 * (R + R1)
            da_bg = -0.5 * (R @ so3.skew(f0) @ Jg + R1 @ so3.skew(f1) @ Jg1)
            alpha = alpha + beta * h + 0.5 * a * h * h
            Jaa = Jaa + Jba * h + 0.5 * da_ba * h * h
            Jag = Jag + Jbg * h + 0.5 * da_bg * h * h
            beta = beta + a * h
            Jba = Jba + da_ba * h
            Jbg = Jbg + da_bg * h
            R, Jg = R1, Jg1
        out[k] = alpha
    return out


# --------------------------------------------------------------------------- speed


def run_speed(args) -> str:
    scratch = tempfile.TemporaryDirectory(prefix="bench_gt_")  # deleted on return
    root = Path(scratch.name)
    paths = synthetic.generate_sequence(root, args.sequence, duration_s=args.duration)
    t_read, recording = best_of(
        args.repeat, read_sequence, paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS
    )
    imu, vicon = recording.imus[args.imu], recording.vicon
    gravity = synthetic.load_truth(paths.truth).gravity
    config = GroundTruthConfig(gravity=gravity)
    # Interleaved repetitions, so that a change of machine load hits all three alike.
    whole, cal_times, rest, plain, pair, pair_unaided = [], [], [], [], [], []
    plain_config = replace(config, **PLAIN)

    def both_imus(config: GroundTruthConfig = config) -> None:
        """Both IMUs of the sequence as prepare computes them: the Vicon's work shared."""
        shared = vicon_front(vicon, config)
        for other in recording.imus.values():
            compute_ground_truth(other, vicon, config, vicon_front=shared)

    for _ in range(args.repeat):
        sec, gt = best_of(1, compute_ground_truth, imu, vicon, config)
        whole.append(sec)
        plain.append(best_of(1, compute_ground_truth, imu, vicon, plain_config)[0])
        sec, cal = best_of(1, calibrate, imu, vicon, gravity=gravity)
        cal_times.append(sec)
        rest.append(best_of(1, compute_ground_truth, imu, vicon, config, cal)[0])
        pair.append(best_of(1, both_imus)[0])
        pair_unaided.append(best_of(1, both_imus, replace(config, vicon_aiding=None))[0])
    t_whole, t_cal, t_rest = min(whole), min(cal_times), min(rest)
    n_passes = int(gt.biases.n_iter[gt.valid].max())  # zero bias + re-integrations

    w = gt.windows
    ba, bg = np.nan_to_num(gt.biases.bias_acc), np.nan_to_num(gt.biases.bias_gyro)
    acc, gyro = gt.acc, gt.gyro
    t_ours_mid, ours_mid = best_of(args.repeat, preintegrate, gt.t, acc, gyro, w, ba, bg)
    t_ours_eul, ours_eul = best_of(
        args.repeat, preintegrate, gt.t, acc, gyro, w, ba, bg, scheme="euler"
    )
    t_gtsam, alpha_gtsam = best_of(1, gtsam_pass, gt.t, acc, gyro, w, ba, bg)
    t_python, alpha_python = best_of(1, python_pass, gt.t, acc, gyro, w, ba, bg)
    diff_gtsam = np.abs(alpha_gtsam - ours_eul.alpha).max()
    diff_python = np.abs(alpha_python - ours_mid.alpha).max()

    rows = [
        ("read bag (2 IMUs + Vicon, bag.read_sequence)", t_read, ""),
        ("calibrate (calibration.py)", t_cal, ""),
        ("ground truth with a given calibration", t_rest, ""),
        ("**whole pipeline** (compute_ground_truth)", t_whole, ""),
        ("whole pipeline, issue-10 steps off (version 1)", min(plain), ""),
        ("**both IMUs of the sequence**, Vicon front shared (prepare)", min(pair), "< 1 s"),
        (
            "both IMUs, vicon_aiding=None (version 4)",
            min(pair_unaided),
            f"aided {min(pair) / min(pair_unaided):.2f}x",
        ),
        ("pre-integration pass, ours midpoint", t_ours_mid, "1.0x"),
        ("pre-integration pass, ours euler", t_ours_eul, f"{t_ours_mid / t_ours_eul:.2f}x"),
        ("(a) gtsam per-window loop (euler)", t_gtsam, f"ours {t_gtsam / t_ours_eul:.1f}x faster"),
        ("(b) per-sample Python (midpoint)", t_python, f"ours {t_python / t_ours_mid:.1f}x faster"),
        (
            f"pipeline pre-integration work ({n_passes} passes): ours / gtsam",
            n_passes * t_ours_mid,
            f"gtsam {n_passes * t_gtsam:.2f} s",
        ),
    ]
    lines = [
        f"Sequence {args.sequence}, IMU {args.imu}, {args.duration:.0f} s: {len(gt.t)} IMU "
        f"samples, {len(w)} windows of {config.window_intervals} intervals; best of "
        f"{args.repeat} (baselines: 1 run).",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.2f}; numpy {np.__version__}.",
        "",
        "| step | time [s] | ratio |",
        "| --- | ---: | --- |",
        *[f"| {name} | {sec:.3f} | {ratio} |" for name, sec, ratio in rows],
        "",
        f"Same numbers: max |alpha| difference ours-euler vs gtsam {diff_gtsam:.1e} m, "
        f"ours-midpoint vs per-sample Python {diff_python:.1e} m.",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- accuracy


def _true_window_bias(gt, truth, imu):
    """Mean simulated bias over each window's samples (matched by sample index)."""
    idx = gt.imu_index
    out = []
    for key in ("bias_acc", "bias_gyro"):
        cum = np.concatenate([np.zeros((1, 3)), np.cumsum(truth[f"{imu}/{key}"][idx], axis=0)])
        w = gt.windows
        out.append((cum[w.stop + 1] - cum[w.start]) / (w.stop - w.start + 1)[:, None])
    return out


def _rms(x, valid):
    return float(np.sqrt(np.mean(x[valid] ** 2)))


def run_accuracy(args) -> str:
    scratch = tempfile.TemporaryDirectory(prefix="bench_gt_acc_")  # deleted on return
    root = Path(scratch.name)
    labels = [
        "| sequence | IMU | twin | scheme | window gyro [rad/s] | window acc [m/s^2] | "
        "denoised gyro | denoised acc | valid |",
        "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    calib = [
        "| sequence | IMU | rotation [deg] | time offset [ms] | lever arm [mm] |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    metric = [
        "| sequence | IMU | Delta-alpha before [m] | oracle after [m] | oracle reduction | "
        "true-bias reduction | denoised reduction |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for sequence_id in ("A_w", "A_r", "A_c"):
        for ideal in (False, True):
            paths = synthetic.generate_sequence(
                root,
                sequence_id,
                duration_s=args.duration,
                realism=synthetic.RealismConfig.ideal() if ideal else BASIC,
            )
            truth = synthetic.load_truth(paths.truth)
            recording = read_sequence(paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
            for imu in IMUS:
                cal = None
                for scheme in ("euler", "midpoint"):
                    config = GroundTruthConfig(gravity=truth.gravity, scheme=scheme)
                    if ideal:  # the noise-free twin isolates the scheme: known calibration
                        cal = Calibration.from_known(
                            truth[f"{imu}/R_HI"],
                            truth[f"{imu}/p_HI"],
                            float(truth[f"{imu}/clock_offset_s"]),
                        )
                    gt = compute_ground_truth(recording.imus[imu], recording.vicon, config, cal)
                    cal = gt.calibration
                    ba, bg = _true_window_bias(gt, truth, imu)
                    v = gt.valid
                    labels.append(
                        f"| {sequence_id} | {imu} | {'noise-free' if ideal else 'noisy'} | "
                        f"{scheme} | {_rms(gt.biases.bias_gyro - bg, v):.1e} | "
                        f"{_rms(gt.biases.bias_acc - ba, v):.1e} | "
                        f"{_rms(gt.bias_gyro_denoised - bg, v):.1e} | "
                        f"{_rms(gt.bias_acc_denoised - ba, v):.1e} | {v.sum()}/{v.size} |"
                    )
                    if ideal or scheme != "midpoint":
                        continue
                    rot = so3.log(cal.R_HI.T @ truth[f"{imu}/R_HI"])
                    offset_err = abs(cal.time_offset_s - float(truth[f"{imu}/clock_offset_s"]))
                    calib.append(
                        f"| {sequence_id} | {imu} | {np.rad2deg(np.linalg.norm(rot)):.3f} | "
                        f"{1e3 * offset_err:.3f} | "
                        f"{1e3 * np.linalg.norm(cal.p_HI - truth[f'{imu}/p_HI']):.1f} |"
                    )
                    oracle = oracle_report(gt)
                    true_fix = evaluate_correction(gt, ba, bg)
                    denoised = evaluate_correction(gt, gt.bias_acc_denoised, gt.bias_gyro_denoised)
                    metric.append(
                        f"| {sequence_id} | {imu} | {oracle.alpha_before:.4f} | "
                        f"{oracle.alpha_after:.4f} | {oracle.alpha_reduction:.3f} | "
                        f"{true_fix.alpha_reduction:.3f} | {denoised.alpha_reduction:.3f} |"
                    )
    return "\n".join(
        [
            f"Synthetic twin, {args.duration:.0f} s per sequence, seed 0. RMS error against the "
            "simulated bias (mean over each window's samples), valid windows only.",
            "",
            *labels,
            "",
            "Calibration through the pipeline (noisy twin):",
            "",
            *calib,
            "",
            "Delta-alpha (Eq. 12, midpoint, noisy twin):",
            "",
            *metric,
        ]
    )


def run_smoothing_sweep(args) -> str:
    """Per-window label error against the Vicon smoothing setting (livox, known calibration)."""
    scratch = tempfile.TemporaryDirectory(prefix="bench_gt_smooth_")  # deleted on return
    root = Path(scratch.name)
    settings = [None, 4.0, 6.0, 8.0, (8.0, 6.0), 12.0, "auto"]
    motions = ("A_w", "A_r", "A_c")
    rows = {str(s): [] for s in settings}
    for sequence_id in motions:
        paths = synthetic.generate_sequence(
            root, sequence_id, duration_s=args.duration, realism=BASIC
        )
        truth = synthetic.load_truth(paths.truth)
        recording = read_sequence(paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
        cal = Calibration.from_known(
            truth["livox/R_HI"], truth["livox/p_HI"], float(truth["livox/clock_offset_s"])
        )
        for setting in settings:
            config = GroundTruthConfig(gravity=truth.gravity, vicon_smoothing_hz=setting)
            gt = compute_ground_truth(recording.imus["livox"], recording.vicon, config, cal)
            ba, bg = _true_window_bias(gt, truth, "livox")
            v = gt.valid
            rows[str(setting)].append(
                f"{_rms(gt.biases.bias_gyro - bg, v):.1e} / {_rms(gt.biases.bias_acc - ba, v):.1e}"
            )
    lines = [
        f"Per-window label RMS error, gyro [rad/s] / acc [m/s^2]; livox, {args.duration:.0f} s, "
        "known calibration, midpoint.",
        "",
        "| Vicon low-pass (positions, rotations) [Hz] | walk | run | stairs |",
        "| --- | --- | --- | --- |",
    ]
    for setting in settings:
        name = "none (interpolating)" if setting is None else str(setting)
        if setting == DEFAULT_SMOOTHING_HZ:
            name = f"**{name} (default)**"
        lines.append(f"| {name} | " + " | ".join(rows[str(setting)]) + " |")
    return "\n".join(lines)


def _events(truth):
    """(start, end, size, kind) of every simulated Vicon jump [m] and glitch [deg]."""
    jumps = np.asarray(truth["vicon/jumps"]).reshape(-1, 2)
    sizes = np.linalg.norm(np.asarray(truth["vicon/jump_offsets_m"]).reshape(-1, 3), axis=1)
    glitches = np.asarray(truth["vicon/glitches"]).reshape(-1, 2)
    angles = np.rad2deg(np.linalg.norm(np.asarray(truth["vicon/glitch_rotvecs_rad"]), axis=-1))
    return [(a, b, d, "jump") for (a, b), d in zip(jumps, sizes, strict=True)] + [
        (a, b, d, "glitch") for (a, b), d in zip(glitches, np.ravel(angles), strict=True)
    ]


def _lag1(gt, truth, imu):
    """Mean lag-1 correlation of the per-window label errors (acc, gyro) on valid pairs."""
    ba, bg = _true_window_bias(gt, truth, imu)
    ok = gt.valid[1:] & gt.valid[:-1]
    out = []
    for label, true in ((gt.biases.bias_acc, ba), (gt.biases.bias_gyro, bg)):
        e = label - true
        out.append(np.mean([np.corrcoef(e[1:, a][ok], e[:-1, a][ok])[0, 1] for a in range(3)]))
    return out


def run_realistic(args) -> str:
    """Issue 10's proof on the realistic twin: labels vs the clean companion, estimates."""
    scratch = tempfile.TemporaryDirectory(prefix="bench_gt_real_")  # deleted on return
    root = Path(scratch.name)
    rows = [
        "| sequence | IMU | acc / floor [m/s^2] | gyro / floor [rad/s] | invalid | "
        "tilt error [deg] | drift true / est. [ppm] | IMU / Vicon jitter removed [ms] |",
        "| --- | --- | --- | --- | ---: | ---: | --- | --- |",
    ]
    screen = [
        "| sequence | fault | size | windows touching | flagged |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    lag = ["| sequence | IMU | lag-1 acc | lag-1 gyro |", "| --- | --- | ---: | ---: |"]
    for sequence_id in ("A_w", "A_r", "A_c"):
        synthetic.generate_sequence(
            root, sequence_id, duration_s=args.duration, clean_companion=True
        )
        gts, truths = {}, {}
        for variant, stem in (("main", ""), ("clean", ".clean"), ("noise", ".noise")):
            truths[variant] = synthetic.load_truth(root / f"{sequence_id}{stem}.truth.npz")
            rec = read_sequence(
                root / f"{sequence_id}{stem}.bag", IMUS, "/vicon/helmet", acc_units=ACC_UNITS
            )
            config = GroundTruthConfig(gravity=truths[variant].gravity)
            gts[variant] = {i: compute_ground_truth(rec.imus[i], rec.vicon, config) for i in IMUS}
        truth = truths["main"]
        g_true = np.asarray(truth["vicon/gravity_V"])
        for imu in IMUS:
            gt, clean = gts["main"][imu], gts["clean"][imu]
            acc, gyro = versus_clean(gt, clean)
            acc_floor, gyro_floor = versus_clean(gts["noise"][imu], clean)
            cos = g_true @ gt.gravity_w / (np.linalg.norm(g_true) * np.linalg.norm(gt.gravity_w))
            retiming = gt.report["retiming"]
            jitter = [
                f"{r['jitter_rms_ms']:.3f}" if r["applied"] else "not re-timed"
                for r in (retiming["imu"], retiming["vicon"])
            ]
            rows.append(
                f"| {sequence_id} | {imu} | {acc:.4f} / {acc_floor:.4f} ({acc / acc_floor:.2f}) | "
                f"{gyro:.2e} / {gyro_floor:.2e} ({gyro / gyro_floor:.2f}) | "
                f"{100 * (~gt.valid).mean():.1f} % | "
                f"{np.rad2deg(np.arccos(min(1.0, cos))):.4f} | "
                f"{float(truth[f'{imu}/clock_drift_ppm']):.1f} / "
                f"{gt.calibration.clock_drift_ppm:.1f} | {' / '.join(jitter)} |"
            )
        gt = gts["main"]["livox"]
        for start, end, size, kind in _events(truth):
            touching = (gt.windows.t1 >= start) & (gt.windows.t0 <= end)
            unit = f"{1e3 * size:.1f} mm" if kind == "jump" else f"{size:.1f} deg"
            screen.append(
                f"| {sequence_id} | {kind} | {unit} | {touching.sum()} | "
                f"{(~gt.valid[touching]).sum()} |"
            )
        basic = synthetic.generate_sequence(
            root / "basic", sequence_id, duration_s=args.duration, realism=BASIC
        )
        rec = read_sequence(basic.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
        truth = synthetic.load_truth(basic.truth)
        for imu in IMUS:
            gt = compute_ground_truth(
                rec.imus[imu], rec.vicon, GroundTruthConfig(gravity=truth.gravity)
            )
            rho_acc, rho_gyro = _lag1(gt, truth, imu)
            lag.append(f"| {sequence_id} | {imu} | {rho_acc:+.2f} | {rho_gyro:+.2f} |")
    return "\n".join(
        [
            f"Realistic twin (every effect on), {args.duration:.0f} s, seed 0: labels minus the "
            "clean companion's (RMS over windows valid in both) against the noise floor (the "
            "noise-only variant minus the clean one); ratio in brackets.",
            "",
            *rows,
            "",
            "Vicon faults (livox windows):",
            "",
            *screen,
            "",
            "Lag-1 correlation of the per-window label errors (version 1's twin, vs the "
            "simulated bias):",
            "",
            *lag,
        ]
    )


def _screen(vicon, config: GroundTruthConfig, imu=None):
    """The pipeline's Vicon screening: re-timed stamps, fit, screen; with ``imu``, the
    intervals the IMU confirms as motion dropped (estimated calibration, as the pipeline)."""
    from helmetposer_data.groundtruth import _stages
    from helmetposer_data.groundtruth.interpolation import fit_vicon
    from helmetposer_data.groundtruth.retiming import retime
    from helmetposer_data.groundtruth.screening import screen_vicon
    from helmetposer_data.streams import ViconArrays

    if imu is not None:
        front = _stages.front_of(imu, vicon, config)
        calibration = _stages.estimated_calibration(front, config)
        front = _stages.confirmed(front, calibration, config)
        return front.vicon_clock.t, front.screen
    clock = retime(vicon.t, getattr(vicon, "seq", None))
    stream = ViconArrays.of(vicon, t=clock.t)
    spline = fit_vicon(stream, max_gap_s=config.max_gap_s, smoothing=CALIBRATION_SMOOTHING_HZ)
    return stream.t, screen_vicon(stream, spline, config)


def _covered(intervals: np.ndarray, start: float, end: float, margin: float) -> bool:
    """Whether ``[start, end]`` lies inside the union of the intervals widened by ``margin``."""
    reach = start
    for lo, hi in sorted((lo - margin, hi + margin) for lo, hi in intervals):
        if lo <= reach:
            reach = max(reach, hi)
    return reach >= end


def _injected(vicon, events, rng: np.random.Generator, size_m: float, count: int):
    """The Vicon stream with ``count`` jumps of ``size_m`` (0.1-0.5 s, random direction) added
    away from the simulated events and the dropouts; and their intervals."""
    from types import SimpleNamespace

    p, added = np.array(vicon.p, dtype=float), []
    dropouts = np.r_[False, np.diff(vicon.t) > 0.05]
    for _ in range(count):
        for _ in range(200):
            start = vicon.t[0] + rng.uniform(5.0, vicon.t[-1] - vicon.t[0] - 10.0)
            end = start + rng.uniform(0.1, 0.5)
            busy = [(a, b) for a, b, _, _ in events] + added
            if all(end < a - 1.5 or start > b + 1.5 for a, b in busy) and not np.any(
                dropouts & (vicon.t > start - 0.5) & (vicon.t < end + 0.5)
            ):
                break
        direction = rng.normal(size=3)
        p[(vicon.t >= start) & (vicon.t <= end)] += size_m * direction / np.linalg.norm(direction)
        added.append((start, end))
    fields = {k: getattr(vicon, k, None) for k in ("t", "q_wxyz", "valid", "topic", "seq")}
    return SimpleNamespace(p=p, **fields), added


def run_screening(args) -> str:
    """Vicon screening on the realistic twin: its own jumps and glitches, injected jumps."""
    scratch = tempfile.TemporaryDirectory(prefix="bench_gt_screen_")  # deleted on return
    root = Path(scratch.name)
    config, rng = GroundTruthConfig(), np.random.default_rng(42)
    sizes_mm = (3, 4, 5, 6, 8)
    found = dict.fromkeys(sizes_mm, 0)
    n_natural = n_natural_found = n_false = 0
    false_s = total_s = 0.0
    ids = list(registry.SEQUENCES)[: args.sequences]
    for sequence_id in ids:
        paths = synthetic.generate_sequence(root, sequence_id, duration_s=args.duration)
        truth = synthetic.load_truth(paths.truth)
        vicon = read_vicon(paths.bag, "/vicon/helmet")
        imu = read_sequence(paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS).imus["livox"]
        events = _events(truth)
        t, screen = _screen(vicon, config, imu)
        total_s += float(t[-1] - t[0])
        for start, end, _, _ in events:
            n_natural += 1
            n_natural_found += _covered(screen.intervals, start, end, 0.02)
        for lo, hi in screen.intervals:
            if not any(hi >= a - 0.7 and lo <= b + 0.7 for a, b, _, _ in events):
                n_false, false_s = n_false + 1, false_s + float(hi - lo)
        for size in sizes_mm:
            faulty, added = _injected(vicon, events, rng, 1e-3 * size, args.injected)
            _, screen = _screen(faulty, config, imu)
            found[size] += sum(_covered(screen.intervals, a, b, 0.02) for a, b in added)
    n_injected = len(ids) * args.injected
    lines = [
        f"Realistic twin, {len(ids)} sequences x {args.duration:.0f} s (seed 0), Vicon noise "
        "0.5 mm: the pipeline's Vicon screening (re-timed stamps, fit, screen_vicon, the "
        "intervals the livox IMU confirms as motion dropped: check_with_imu).",
        "",
        f"- the twin's own jumps and glitches flagged: {n_natural_found}/{n_natural}; intervals "
        f"away from them: {n_false} ({100 * false_s / total_s:.3f} % of the time)",
        f"- injected jumps (0.1-0.5 s, random direction, {args.injected} per sequence and size):",
        "",
        "| jump size [mm] | " + " | ".join(str(s) for s in sizes_mm) + " |",
        "| --- |" + " ---: |" * len(sizes_mm),
        "| flagged | "
        + " | ".join(
            f"{found[s]}/{n_injected} ({100 * found[s] / n_injected:.0f} %)" for s in sizes_mm
        )
        + " |",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=300.0, help="sequence length [s]")
    parser.add_argument("--sequence", default="A_w", help="synthetic sequence id (speed)")
    parser.add_argument("--imu", default="livox", choices=sorted(IMUS), help="IMU (speed)")
    parser.add_argument("--repeat", type=int, default=3, help="timing repetitions")
    parser.add_argument("--accuracy", action="store_true", help="accuracy tables instead")
    parser.add_argument(
        "--smoothing-sweep", action="store_true", help="label error vs Vicon smoothing instead"
    )
    parser.add_argument(
        "--realistic", action="store_true", help="issue-10 proof on the realistic twin instead"
    )
    parser.add_argument(
        "--screening", action="store_true", help="Vicon jump detection rates instead"
    )
    parser.add_argument("--sequences", type=int, default=12, help="sequences (screening)")
    parser.add_argument("--injected", type=int, default=8, help="jumps per size (screening)")
    args = parser.parse_args()
    if args.screening:
        print(run_screening(args))
    elif args.realistic:
        print(run_realistic(args))
    elif args.smoothing_sweep:
        print(run_smoothing_sweep(args))
    else:
        print(run_accuracy(args) if args.accuracy else run_speed(args))


if __name__ == "__main__":
    main()
