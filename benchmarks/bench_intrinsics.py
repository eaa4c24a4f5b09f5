"""Speed and accuracy of the device-intrinsics estimator (helmetposer_data.groundtruth.intrinsics).

Data: the twin's head motion (``synthetic.HeadTrajectory``) sampled at 200 Hz for an IMU
with a known mounting; measurements ``M (omega_I | f_I) + b(t) + n`` with a known
``M = I + E`` (scale +-0.5 %, cross-axis 1-2 %), turn-on + warm-up + random-walk bias and
ICM-40609-level white noise; the truth is what the pipeline sees: 50 Hz Vicon poses with
0.5 mm / 0.1 deg noise through ``interpolate_vicon`` (default smoothing), moved to the IMU
frame with the true mounting.

Speed (default): one 5-minute sequence; ``estimate_intrinsics`` (robust, with the
excitation holds) and its plain solve (``loss="none"``) side by side with
``np.linalg.lstsq`` of the same system (the dense design ``[regressor | per-segment
nuisance]``), which must give the same E.

Accuracy (``--accuracy``): every motion, several seeds: the error of each element of E
against the known E (bias over seeds, scatter, worst element), the honesty of the standard
errors (RMS z-score), and the textbook regression (measurement on truth, raw rates,
per-window bias) beside it.

Coverage (``--coverage N``): N realistic-twin recordings (sequences A_w, A_r, A_c, B_w, B_r,
B_c in turn, a new seed each: new devices and mounting), both IMUs, through the pipeline's
calibration and intrinsics stage; per IMU, sensor and element class (scale, cross-axis) the
share of excited elements within 2 standard errors of the truth in the calibration's frame
(``tests.support.helmet_truth.framed_intrinsics``), the RMS z-score and the held count.

Usage:
    python benchmarks/bench_intrinsics.py [--duration 300] [--repeat 5] [--segment-s 2]
    python benchmarks/bench_intrinsics.py --accuracy [--seeds 4]
    python benchmarks/bench_intrinsics.py --coverage 20 [--duration 120] [--smooth] [--per-element]
    python benchmarks/bench_intrinsics.py --coverage 30 --duration 120 --train \
        [--without g_sensitivity]  # the diagnosis: own recordings, one effect off
    python benchmarks/bench_intrinsics.py --chain 8 --duration 120 --train-seed 4100 \
        [--without vicon_noise]
        # issue 14 item 3: which part of the Vicon-derived truth makes the accel error
    python benchmarks/bench_intrinsics.py --broad --intrinsics-smoothing 8,6  # real BROAD
    python benchmarks/bench_intrinsics.py --euroc [--block-count-dof]  # real EuRoC V1_02
    python benchmarks/bench_intrinsics.py --coverage 30 --duration 120 --train \
        [--block-count-dof]  # the SEs' degrees of freedom per element, or G - 1 (before)

Chain (``--chain N``): N running (``--chain-motion``) twin recordings (G_r, H_r, I_r, J_r, seeds
``--train-seed`` + 31 k, never the benchmark's), both IMUs; the accelerometer fit repeated
with parts of its truth replaced by the twin's exact values (true gravity direction, true
motion acceleration, the noise-free Vicon poses through the pipeline's spline at the true
mounting and times, cut-offs (8, 6) / (16, 16) / none, the exact specific force, robust or
plain weights; at (16, 16) also plain weights, without the jointly solved lever arm and
tilt, with their Jacobian from the (8, 6) Hz fit, and the noise-free or measured poses at the
estimated mounting and clock); per variant the mean and RMS over the recordings of
the error of the column that sees gravity (or ``--chain-column``) [%] and its RMS z.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from helmetposer_data import so3
from helmetposer_data.groundtruth import intrinsics as intr
from helmetposer_data.groundtruth.interpolation import interpolate_vicon, transform_track
from helmetposer_data.synthetic import HeadTrajectory

GRAVITY = 9.78
E_GYRO = np.array([[0.004, 0.012, -0.015], [0.018, -0.005, 0.010], [-0.011, 0.014, 0.003]])
E_ACC = np.array([[-0.003, 0.015, 0.012], [-0.010, 0.005, -0.018], [0.013, 0.011, -0.004]])
MOTIONS = {"w": "walk", "r": "run", "c": "stairs"}


def simulate(sequence: str, seed: int, duration_s: float) -> dict[str, np.ndarray]:
    """Measurements and Vicon-derived truth of one IMU on the twin's head motion."""
    rng = np.random.default_rng(seed)
    traj = HeadTrajectory.for_sequence(sequence, duration_s=duration_s, seed=seed)
    R_HI = so3.exp(rng.normal(size=3) * 0.03)
    p_HI = np.array([0.05, 0.01, 0.10])
    t = np.arange(0.5, duration_s - 0.5, 1.0 / 200.0)
    motion = traj.imu_motion(t, R_HI, p_HI, GRAVITY)
    dt = 1.0 / 200.0
    walk = np.cumsum(rng.normal(size=(2, t.size, 3)), axis=1) * math.sqrt(dt)
    warm = (1.0 - np.exp(-t / 100.0))[:, None]
    b_g = rng.uniform(-0.02, 0.02, 3) + 2e-3 * warm + 1e-4 * walk[0]
    b_a = rng.uniform(-0.3, 0.3, 3) + 0.05 * warm + 2e-3 * walk[1]
    gyro = motion.omega_I @ (np.eye(3) + E_GYRO).T + b_g + 0.004 * rng.normal(size=(t.size, 3))
    acc = motion.f_I @ (np.eye(3) + E_ACC).T + b_a + 0.02 * rng.normal(size=(t.size, 3))
    tv = np.arange(0.0, duration_s, 0.02)
    head = traj.evaluate(tv)
    p = head.p + 0.5e-3 * rng.normal(size=head.p.shape)
    noise = rng.normal(size=(tv.size, 3)) * math.radians(0.1) / math.sqrt(3.0)
    q = so3.quat_multiply(head.q_wxyz, so3.rotvec_to_quat(noise))
    vicon = SimpleNamespace(t=tv, p=p, q_wxyz=q, valid=np.ones(tv.size, bool))
    track = transform_track(interpolate_vicon(vicon, t), R_HI, p_HI)
    omega_v, f_v = intr.truth_from_track(track, GRAVITY)
    return {"t": t, "gyro": gyro, "acc": acc, "omega": omega_v, "f": f_v}


def best_of(repeat: int, fn, *args, **kwargs):
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn(*args, **kwargs)
        times.append(time.perf_counter() - t0)
    return min(times), result


def speed(args: argparse.Namespace) -> None:
    data = simulate("A_w", 0, args.duration)
    t = data["t"]
    print(
        f"# Speed: {args.duration:.0f} s at 200 Hz ({t.size} samples), bias segments of "
        f"{args.segment_s or intr.DEFAULT_SEGMENT_S}; best of {args.repeat}; "
        f"Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.machine()}\n"
    )
    print(
        "| sensor | estimate (robust) [ms] | plain solve [ms] | build system [ms] | "
        "np.linalg.lstsq [ms] | lstsq / plain | lstsq / robust | same E |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for sensor, meas, truth in (
        ("gyro", data["gyro"], data["omega"]),
        ("accel", data["acc"], data["f"]),
    ):
        window = intr.segment_index(t, args.segment_s or intr.DEFAULT_SEGMENT_S[sensor])
        t_robust, _ = best_of(
            args.repeat, intr.estimate_intrinsics, t, meas, truth, window, sensor=sensor
        )
        t_plain, plain = best_of(
            args.repeat,
            intr.estimate_intrinsics,
            t,
            meas,
            truth,
            window,
            sensor=sensor,
            loss="none",
            hold_standard_error=1.0,
        )
        t_build, system = best_of(args.repeat, intr.build_system, t, meas, truth, window)
        design = system.dense_design()

        def dense(
            design: np.ndarray = design, response: np.ndarray = system.response
        ) -> np.ndarray:
            coef = np.linalg.lstsq(design, response, rcond=None)[0]
            return np.linalg.inv(np.eye(3) + coef[:3].T) - np.eye(3)

        t_dense, E_dense = best_of(max(1, args.repeat // 2), dense)
        same = bool(np.allclose(E_dense, plain.E, atol=1e-9))
        print(
            f"| {sensor} | {t_robust * 1e3:.1f} | {t_plain * 1e3:.1f} | {t_build * 1e3:.1f} | "
            f"{t_dense * 1e3:.0f} | {t_dense / t_plain:.0f}x | {t_dense / t_robust:.1f}x | "
            f"{same} (design {design.shape[0]}x{design.shape[1]}) |"
        )


def textbook(t: np.ndarray, meas: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Measurement on truth, raw rates, a bias per 0.5 s window (the naive estimator)."""
    window = intr.segment_index(t, 0.5)
    count = np.bincount(window)

    def demean(x: np.ndarray) -> np.ndarray:
        return x - np.stack([np.bincount(window, x[:, j]) / count for j in range(3)], 1)[window]

    return np.linalg.lstsq(demean(truth), demean(meas - truth), rcond=None)[0].T


def accuracy(args: argparse.Namespace) -> None:
    print(
        f"# Accuracy: {args.duration:.0f} s per recording, seeds 0..{args.seeds - 1}, errors of E "
        "in % (max over the 9 elements); z: RMS of error / standard error\n"
    )
    print("| motion | sensor | bias | scatter | worst | z RMS | excited | textbook worst |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for code, name in MOTIONS.items():
        results: dict[str, list] = {"gyro": [], "accel": []}
        for seed in range(args.seeds):
            data = simulate(f"A_{code}", seed, args.duration)
            for sensor, meas, truth, E in (
                ("gyro", data["gyro"], data["omega"], E_GYRO),
                ("accel", data["acc"], data["f"], E_ACC),
            ):
                est = intr.estimate_intrinsics(data["t"], meas, truth, sensor=sensor)
                naive = textbook(data["t"], meas, truth)
                results[sensor].append((est.E - E, est.standard_error, est.excited, naive - E))
        for sensor, rows in results.items():
            err = np.array([r[0] for r in rows]) * 100
            z = np.array([r[0] / r[1] for r in rows])
            excited = np.array([r[2].sum() for r in rows])
            naive = np.array([r[3] for r in rows]) * 100
            print(
                f"| {name} | {sensor} | {np.abs(err.mean(0)).max():.3f} | {err.std(0).max():.3f} | "
                f"{np.abs(err).max():.3f} | {np.sqrt(np.mean(z**2)):.2f} | "
                f"{excited.min()}-{excited.max()} | {np.abs(naive).max():.2f} |"
            )


def coverage(args: argparse.Namespace) -> None:
    import tempfile

    from helmetposer_data import synthetic
    from tests.support.helmet_truth import TOPICS, coverage_counts, twin_intrinsics

    realism = synthetic.RealismConfig()
    if args.smooth:
        realism = realism.smooth_motion()
    realism = realism.without(*[n for n in args.without.split(",") if n])
    sequences = ("A_w", "A_r", "A_c", "B_w", "B_r", "B_c")
    if args.train:  # the diagnosis recordings (issue 14 item 3), never the benchmark's
        sequences = ("G_w", "G_r", "G_c", "H_w", "H_r", "H_c")
    within: dict[tuple[str, str, str], list[int]] = {}
    z2: dict[tuple[str, str], list[float]] = {}
    held: dict[tuple[str, str], int] = {}
    offsets: dict[str, list[np.ndarray]] = {}
    per_element: dict[tuple[str, str], list[tuple[str, np.ndarray]]] = {}
    with tempfile.TemporaryDirectory() as folder:
        for k in range(args.coverage):
            seq, seed = sequences[k % len(sequences)], 100 * k + k // len(sequences)
            if args.train:
                seed = args.train_seed + 53 * k
            for imu in TOPICS:
                own, framed = twin_intrinsics(Path(folder), seq, seed, args.duration, imu, realism)
                offsets.setdefault(imu, []).append(corrected_offset(Path(folder), seq, imu))
                for sensor in ("gyro", "accel"):
                    est = own.estimate(sensor)  # type: ignore[arg-type]
                    key = (imu, sensor)
                    if est is None:
                        held[key] = held.get(key, 0) + 9
                        continue
                    held[key] = held.get(key, 0) + len(est.held)
                    z = (est.E - framed[sensor]) / est.standard_error  # type: ignore[index]
                    z2.setdefault(key, []).extend((z[est.excited] ** 2).tolist())
                    per_element.setdefault(key, []).append(
                        (seq[-1], np.where(est.excited, z, np.nan))
                    )
                    counts = coverage_counts(est, framed[sensor])  # type: ignore[index]
                    for name, (inside, n) in counts.items():
                        cell = within.setdefault((imu, sensor, name), [0, 0])
                        cell[0] += inside
                        cell[1] += n
    print(
        f"# Coverage: {args.coverage} twin recordings of {args.duration:.0f} s "
        f"({'smooth' if args.smooth else 'default'} motion), both IMUs; share of excited "
        "elements within 2 SE of the truth; intrinsics truth's Vicon cut-offs "
        f"{_smoothing()} Hz\n"
    )
    print("| IMU | sensor | scale | cross-axis | z RMS | held |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for imu in TOPICS:
        for sensor in ("gyro", "accel"):
            cells = [within.get((imu, sensor, c), [0, 0]) for c in ("scale", "cross")]
            text = [f"{a / max(b, 1):.2f} ({a}/{b})" for a, b in cells]
            z = np.asarray(z2.get((imu, sensor), [np.nan]))
            print(
                f"| {imu} | {sensor} | {text[0]} | {text[1]} | {np.sqrt(z.mean()):.2f} | "
                f"{held.get((imu, sensor), 0)} |"
            )

    print(
        "\nCorrected accel labels (recording's own E) minus the twin's additive bias "
        "(window means), mean over the valid windows per recording and axis [m/s^2]\n"
    )
    print("| IMU | max over recordings (x / y / z) | mean over recordings (x / y / z) |")
    print("| --- | --- | --- |")
    for imu, rows in offsets.items():
        off = np.asarray(rows)
        worst = " / ".join(f"{v:.4f}" for v in np.abs(off).max(axis=0))
        mean = " / ".join(f"{v:+.4f}" for v in off.mean(axis=0))
        print(f"| {imu} | {worst} | {mean} |")
    if args.per_element:
        _print_per_element(per_element)


def _print_per_element(per_element: dict[tuple[str, str], list[tuple[str, np.ndarray]]]) -> None:
    """Mean and RMS z of every element over the recordings, and the RMS z per motion."""
    print("\nPer element: mean z / RMS z over the recordings, rows xx xy xz / yx .. / zx ..\n")
    print("| IMU | sensor | mean z | RMS z | RMS z walk / run / stairs |")
    print("| --- | --- | --- | --- | --- |")
    for (imu, sensor), items in per_element.items():
        zs = np.stack([z for _, z in items])
        mean, rms_z = np.nanmean(zs, axis=0), np.sqrt(np.nanmean(zs**2, axis=0))
        rows = [" ".join(f"{v:+.2f}" for v in row) for row in mean]
        rms_rows = [" ".join(f"{v:.2f}" for v in row) for row in rms_z]
        motions = []
        for motion in "wrc":
            chosen = [z for m, z in items if m == motion]
            value = np.sqrt(np.nanmean(np.stack(chosen) ** 2)) if chosen else float("nan")
            motions.append(f"{value:.2f}")
        print(
            f"| {imu} | {sensor} | {' / '.join(rows)} | {' / '.join(rms_rows)} | "
            f"{' / '.join(motions)} |"
        )


def _accel_fit(
    samples: SimpleNamespace,
    truth: np.ndarray,
    jac: np.ndarray | None,
    prefilter: float | None,
    loss: str = "tukey",
) -> intr.IntrinsicsEstimate:
    ok = samples.valid & np.isfinite(truth).all(axis=1)
    return intr.estimate_intrinsics(
        samples.t,
        samples.acc,
        truth,
        sensor="accel",
        valid=ok,
        truth_jacobian=jac,
        meas_lowpass_hz=prefilter,
        loss=loss,  # type: ignore[arg-type]
    )


def _chain_variants(folder: Path, sequence: str, seed: int, args: argparse.Namespace, imu: str):
    """{variant: (E error [%], SE [%])} of one recording's accelerometer and the gravity column."""
    from dataclasses import replace

    from helmetposer_data import synthetic
    from helmetposer_data.groundtruth import _stages
    from tests.support.helmet_truth import (
        framed_intrinsics,
        linear_effective_intrinsics,
        twin_front,
    )

    realism = synthetic.RealismConfig().without(*[n for n in args.without.split(",") if n])
    truth, front, cal, config = twin_front(folder, sequence, seed, args.duration, imu, realism)
    idx_all = None
    g_W = intr.gravity_vector(config.gravity)
    R_true, p_true = np.asarray(truth[f"{imu}/R_HI"]), np.asarray(truth[f"{imu}/p_HI"])
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    tv = np.asarray(truth["vicon/t_true"])
    clean = SimpleNamespace(
        t=tv,
        p=np.asarray(truth["vicon/p_WH"]),
        q_wxyz=np.asarray(truth["vicon/q_WH_wxyz"]),
        valid=np.ones(tv.size, bool),
    )
    smooth_jac: np.ndarray | None = None  # the (8, 6) pass's, for the (16, 16) one
    for cut in ((8.0, 6.0), (16.0, 16.0)):
        spline = _stages._fit(front, front.vicon_rt, config, cut)
        smp = _stages.samples_of(replace(front, spline=spline), cal, config)
        idx = np.flatnonzero(smp.inside)
        idx_all = idx if idx_all is None else idx_all
        sm = SimpleNamespace(t=smp.t, acc=smp.acc, valid=smp.imu_ok & smp.track.valid)
        _, f_v = intr.truth_from_track(smp.track, config.gravity)
        jac = np.concatenate(
            [intr.lever_arm_jacobian(smp.track, cal.R_HI), intr.tilt_jacobian(smp.track, g_W)],
            axis=2,
        )
        ref_cal = framed_intrinsics(truth, imu, idx, "accel", cal.R_HI)
        name = f"pipeline {cut[0]:g},{cut[1]:g} Hz"
        est = _accel_fit(sm, f_v, jac, cut[0])
        out[name] = (est.E - ref_cal, est.standard_error)
        if cut == (16.0, 16.0):
            est = _accel_fit(sm, f_v, None, cut[0])
            out[name + ", lever arm and tilt not solved"] = (est.E - ref_cal, est.standard_error)
            est = _accel_fit(sm, f_v, jac, cut[0], "none")
            out[name + ", plain weights"] = (est.E - ref_cal, est.standard_error)
            if smooth_jac is not None and smooth_jac.shape == jac.shape:
                est = _accel_fit(sm, f_v, smooth_jac, cut[0])
                out[name + ", their Jacobian from the 8,6 Hz fit"] = (
                    est.E - ref_cal,
                    est.standard_error,
                )
        if cut == (8.0, 6.0):
            smooth_jac = jac
            est = _accel_fit(sm, f_v, jac, cut[0], "none")
            out[name + ", plain weights"] = (est.E - ref_cal, est.standard_error)
            C = cal.R_HI.T @ R_true  # true IMU frame -> the calibration's
            R_t = so3.quat_to_matrix(np.asarray(truth[f"{imu}/q_WI_wxyz"])[idx])
            g_t = np.array([0.0, 0.0, -float(truth["gravity"])])
            G_t = -np.einsum("nji,j->ni", R_t, g_t) @ C.T
            A_t = np.asarray(truth[f"{imu}/f_I"])[idx] @ C.T - G_t
            G_v = -np.einsum("nji,j->ni", so3.quat_to_matrix(smp.track.q_wxyz), g_W)
            A_v = f_v - G_v
            est = _accel_fit(sm, A_v + G_t, jac, cut[0])
            out[name + ", true gravity direction"] = (est.E - ref_cal, est.standard_error)
            est = _accel_fit(sm, A_t + G_v, jac, cut[0])
            out[name + ", true motion acceleration"] = (est.E - ref_cal, est.standard_error)
            ref = linear_effective_intrinsics(truth, imu, idx, "accel")
            t_true = np.asarray(truth[f"{imu}/t_true"])[idx]
            for label, chain_cut in (("8,6", cut), ("16,16", (16.0, 16.0)), ("none", None)):
                track = transform_track(
                    interpolate_vicon(clean, t_true, smoothing=chain_cut), R_true, p_true
                )
                _, f_c = intr.truth_from_track(track, float(truth["gravity"]))
                pre = None if chain_cut is None else chain_cut[0]
                est = _accel_fit(sm, f_c, None, pre)
                out[f"noise-free Vicon, true mounting, {label} Hz"] = (
                    est.E - ref,
                    est.standard_error,
                )
            # poses through the pipeline's spline at the estimated mounting, the lever arm
            # solved: noise-free at the true and at the pipeline's times, then measured
            noisy = SimpleNamespace(
                t=tv,
                p=np.asarray(truth["vicon/p_WH_meas"]),
                q_wxyz=np.asarray(truth["vicon/q_WH_meas_wxyz"]),
                valid=np.ones(tv.size, bool),
            )
            for label, poses, times in (
                ("noise-free Vicon, estimated mounting", clean, t_true),
                ("noise-free Vicon, estimated mounting and clock", clean, smp.t),
                ("measured Vicon (level world), estimated mounting and clock", noisy, smp.t),
            ):
                track = transform_track(
                    interpolate_vicon(poses, times, smoothing=(16.0, 16.0)), cal.R_HI, cal.p_HI
                )
                _, f_c = intr.truth_from_track(track, float(truth["gravity"]))
                est = _accel_fit(sm, f_c, jac, 16.0)
                out[f"{label}, 16,16 Hz"] = (est.E - ref_cal, est.standard_error)
            f_true = np.asarray(truth[f"{imu}/f_I"])[idx]
            for loss in ("tukey", "none"):
                est = _accel_fit(sm, f_true, None, None, loss)
                out[f"exact specific force, {loss}"] = (est.E - ref, est.standard_error)
    assert idx_all is not None
    column = int(np.argmax(np.abs(np.asarray(truth[f"{imu}/f_I"])[idx_all].mean(axis=0))))
    if args.chain_column >= 0:
        column = args.chain_column
    return {k: (100 * e[:, column], 100 * se[:, column]) for k, (e, se) in out.items()}, column


def chain(args: argparse.Namespace) -> None:
    import tempfile

    sequences = tuple(f"{subject}_{args.chain_motion}" for subject in "GHIJ")
    rows: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray]]] = {}
    columns: dict[str, set[int]] = {}
    with tempfile.TemporaryDirectory() as folder:
        for k in range(args.chain):
            seq, seed = sequences[k % len(sequences)], args.train_seed + 31 * k
            for imu in ("livox", "vectornav"):
                result, column = _chain_variants(Path(folder), seq, seed, args, imu)
                columns.setdefault(imu, set()).add(column)
                for name, value in result.items():
                    rows.setdefault((imu, name), []).append(value)
    print(
        f"# Chain: {args.chain} twin recordings ({args.chain_motion}) of {args.duration:.0f} s "
        "(seeds "
        f"{args.train_seed} + 31 k; off: {args.without or 'nothing'}); accelerometer, the "
        f"column {args.chain_column if args.chain_column >= 0 else 'that sees gravity'} "
        "(x / y / z rows), estimate minus truth [%]\n"
    )
    print("| IMU | truth of the fit | mean over recordings | RMS over recordings | RMS z |")
    print("| --- | --- | --- | --- | ---: |")
    for (imu, name), values in rows.items():
        err = np.array([v[0] for v in values])
        z = err / np.array([v[1] for v in values])
        mean = " / ".join(f"{v:+.3f}" for v in err.mean(axis=0))
        spread = " / ".join(f"{v:.3f}" for v in np.sqrt((err**2).mean(axis=0)))
        print(f"| {imu} | {name} | {mean} | {spread} | {np.sqrt((z**2).mean()):.2f} |")
    print(f"\ncolumns that see gravity: {columns}")


def broad() -> None:
    """Real BROAD (one IMU, six trials): the accel fit's residual, SEs and E per trial."""
    from helmetposer_data.config import GroundTruthConfig
    from helmetposer_data.groundtruth import compute_ground_truth
    from tests.support.broad import BROAD_GRAVITY, load_broad

    folder = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "broad"
    if not folder.is_dir():
        folder = Path("/work/shared/data/broad")
    config = GroundTruthConfig(intrinsics="estimate", gravity=BROAD_GRAVITY)
    print(
        f"# BROAD accelerometer intrinsics, intrinsics truth's Vicon cut-offs {_smoothing()} Hz"
        "\n\n| trial | residual RMS x / y / z [m/s^2] | median SE [%] | E diagonal [%] |"
    )
    print("| --- | --- | ---: | --- |")
    estimates = []
    for path in sorted(folder.glob("*.npz")):
        rec = load_broad(path)
        gt = compute_ground_truth(rec.imu, rec.vicon, config)
        est = None if gt.intrinsics is None else gt.intrinsics.accel
        if est is None or not est.excited.all():
            print(f"| {path.stem} | not all elements excited | | |")
            continue
        estimates.append(est)
        resid = " / ".join(f"{v:.4f}" for v in est.residual_rms)
        diag = " / ".join(f"{100 * v:+.3f}" for v in np.diag(est.E))
        print(f"| {path.stem} | {resid} | {100 * np.median(est.standard_error):.3f} | {diag} |")
    if len(estimates) > 1:
        E = np.array([e.E for e in estimates])
        z = (E - E.mean(axis=0)) / np.array([e.standard_error for e in estimates])
        print(f"\nRMS z of the trials' E about their mean: {np.sqrt(np.mean(z**2)):.2f}")


def euroc() -> None:
    """Real EuRoC V1_02 (one IMU): the own intrinsics of both sensors, their SEs and holds."""
    from helmetposer_data.config import GroundTruthConfig
    from helmetposer_data.groundtruth import compute_ground_truth
    from tests.conftest import SHARED_DIR
    from tests.support.gtsam_smoother import load_euroc

    data = load_euroc(SHARED_DIR / "data" / "euroc_v1_02_medium")
    config = GroundTruthConfig(gravity=9.81, intrinsics="estimate")
    gt = compute_ground_truth(data.imu, data.vicon, config)
    assert gt.intrinsics is not None
    print("# EuRoC V1_02 own intrinsics\n\n| sensor | E diagonal [%] | SE range [%] | held |")
    print("| --- | --- | --- | --- |")
    for sensor in ("gyro", "accel"):
        est = gt.intrinsics.estimate(sensor)  # type: ignore[arg-type]
        if est is None:
            print(f"| {sensor} | not estimated | | |")
            continue
        se = 100 * est.standard_error[est.excited]
        span = f"{se.min():.3f}-{se.max():.3f}" if se.size else "-"
        diag = " / ".join(f"{100 * v:+.3f}" for v in np.diag(est.E))
        print(f"| {sensor} | {diag} | {span} | {len(est.held)} of 9 |")


def _smoothing() -> tuple[float, float]:
    from helmetposer_data.groundtruth import _stages

    return _stages.INTRINSICS_SMOOTHING_HZ


def corrected_offset(folder: Path, sequence: str, imu: str) -> np.ndarray:
    """(3,) mean over valid windows of the corrected accel label minus the additive bias."""
    from helmetposer_data import synthetic
    from helmetposer_data.bag import read_sequence
    from helmetposer_data.config import GroundTruthConfig
    from helmetposer_data.groundtruth import compute_ground_truth
    from helmetposer_data.layout import DatasetRoot
    from tests.support.helmet_truth import ACC_UNITS, TOPICS, window_means

    root = DatasetRoot(folder)
    truth = synthetic.load_truth(root.truth(sequence))
    recording = read_sequence(
        root.raw(sequence), {imu: TOPICS[imu]}, "/vicon/helmet", acc_units=ACC_UNITS.get(imu)
    )
    config = GroundTruthConfig(intrinsics="estimate", corrected_labels=True)
    gt = compute_ground_truth(recording.imus[imu], recording.vicon, config)
    assert gt.corrected is not None
    bias = window_means(truth[f"{imu}/bias_acc"], gt.imu_index, gt.windows)
    return np.asarray((gt.corrected.biases.bias_acc - bias)[gt.valid].mean(axis=0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--segment-s", type=float, default=None, help="default: per sensor")
    parser.add_argument("--accuracy", action="store_true")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--coverage", type=int, default=0, help="twin recordings (0: off)")
    parser.add_argument("--smooth", action="store_true", help="coverage on the smooth motion")
    parser.add_argument("--without", default="", help="coverage: twin effects off (a,b,...)")
    parser.add_argument(
        "--per-element", action="store_true", help="coverage: mean / RMS z of every element"
    )
    parser.add_argument(
        "--train", action="store_true", help="coverage on G_*, H_*, seeds 9000 + 53 k"
    )
    parser.add_argument("--chain", type=int, default=0, help="chain diagnosis recordings")
    parser.add_argument("--chain-motion", default="r", choices=("w", "r", "c"))
    parser.add_argument(
        "--chain-column", type=int, default=-1, help="chain: column 0-2 (default: gravity's)"
    )
    parser.add_argument("--broad", action="store_true", help="real BROAD accel fits")
    parser.add_argument("--euroc", action="store_true", help="real EuRoC V1_02 own intrinsics")
    parser.add_argument(
        "--train-seed", type=int, default=9000, help="--train: first seed (seeds S + 53 k)"
    )
    parser.add_argument(
        "--intrinsics-smoothing",
        default="",
        help="coverage: the intrinsics truth's Vicon cut-offs P,R [Hz] (default: the config's)",
    )
    parser.add_argument(
        "--block-count-dof",
        action="store_true",
        help="the jackknife's t factor from the block count (G - 1, before pipeline version 6)",
    )
    args = parser.parse_args()
    if args.block_count_dof:
        from helmetposer_data.groundtruth.intrinsics import _solver

        _solver.effective_dof = lambda v: np.full(v.shape[1], v.shape[0] - 1.0)  # type: ignore[assignment]
    if args.intrinsics_smoothing:
        from helmetposer_data.groundtruth import _stages

        pos, rot = (float(v) for v in args.intrinsics_smoothing.split(","))
        _stages.INTRINSICS_SMOOTHING_HZ = (pos, rot)  # type: ignore[misc]
    if args.broad:
        broad()
    elif args.euroc:
        euroc()
    elif args.chain:
        chain(args)
    elif args.coverage:
        coverage(args)
    elif args.accuracy:
        accuracy(args)
    else:
        speed(args)


if __name__ == "__main__":
    main()
