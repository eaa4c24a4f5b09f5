"""Intrinsics in the pipeline, label kinds and one calibration per helmet, on the realistic twin.

Generates realistic-twin recordings (every effect on, ``synthetic.generate_dataset``) into a
dataset root and prepares them twice with ``prepare_root`` (2 workers by default): with the
default settings (paper labels, intrinsics off) and with ``intrinsics="estimate",
corrected_labels=True`` (both passes: per recording, then the device-wide values). Then:

1. per recording and IMU, the own intrinsics against the twin (worst symmetric-part error of
   the excited elements, against the temperature-aware effective E of
   ``tests/support/helmet_truth.py``), the lever-arm error and the IMU-frame error of the
   calibration with and without intrinsics;
2. per IMU, the device estimate combined over the recordings against the pooled truth;
3. labels: paper labels vs the twin's effective per-window error and vs its additive bias,
   corrected labels (window and denoised) vs the additive bias (RMS over valid windows), and
   the corrected accel labels' mean offset per recording (max and mean over the recordings);
4. the calibration spread over the recordings (deg, mm), with and without intrinsics;
5. wall times of both preparations.

Usage:
    python benchmarks/bench_helmet.py [--sequences A_w,A_r,A_c] [--duration 300] [--workers 2]
    python benchmarks/bench_helmet.py --duration 120 --sequences A_w,A_r,A_c,B_w,B_r,B_c
    python benchmarks/bench_helmet.py --without temperature,g_sensitivity  # what corrected
        labels cannot model: the warm-up sensitivity and the gyro g-sensitivity
    python benchmarks/bench_helmet.py --tau-method none  # the device pooled with inverse
        variances (before issue 14 item 3's random effects)
"""

from __future__ import annotations

import argparse
import functools
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from helmetposer_data import synthetic
from helmetposer_data.cache import PreparedImu, open_sequence
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth.intrinsics import (
    DEFAULT_TAU_METHOD,
    SENSORS,
    TAU_METHODS,
    IntrinsicsEstimate,
    RecordingIntrinsics,
    combine_recordings,
)
from helmetposer_data.layout import DatasetRoot
from helmetposer_data.prepare import PrepareResult, helmet, prepare_root, summarize
from tests.support.helmet_truth import (
    effective_additive_bias,
    effective_intrinsics,
    frame_error_deg,
    framed_intrinsics,
    gyro_frame,
    pooled_truth,
    rms,
    symmetric_error,
    window_means,
)

IMUS = ("livox", "vectornav")
CORRECTED = GroundTruthConfig(intrinsics="estimate", corrected_labels=True)


def _prepare(
    root: Path, settings: GroundTruthConfig, workers: int
) -> tuple[list[PrepareResult], float]:
    started = time.perf_counter()
    results = prepare_root(root, settings=settings, workers=workers, progress=False, force=True)
    failed = [r for r in results if r.error]
    if failed:
        raise SystemExit(f"preparing failed: {[(r.sequence_id, r.error) for r in failed]}")
    return results, time.perf_counter() - started


def _imu(root: Path, seq: str, settings: GroundTruthConfig, imu: str) -> PreparedImu:
    return open_sequence(DatasetRoot(root).prepared(seq, settings)).imu(imu)


def _index(imu: PreparedImu) -> np.ndarray:
    return np.asarray(imu.extra["imu_index"], dtype=np.int64)


def _own_table(root: Path, seqs: list[str], truths: dict) -> dict:
    """Table 1; returns the per-IMU (estimates, truths) for the combined check."""
    print("## 1. Own intrinsics per recording (worst symmetric-part error of excited elements)\n")
    print(
        "| recording | IMU | gyro [%] | accel [%] | excited g/a | lever arm err [mm] "
        "(paper -> refined with intrinsics) | frame err [deg] (paper -> refined) |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    pooled: dict = {imu: {"gyro": ([], [], []), "accel": ([], [], [])} for imu in IMUS}
    for seq in seqs:
        truth = truths[seq]
        for name in IMUS:
            imu = _imu(root, seq, CORRECTED, name)
            paper = _imu(root, seq, GroundTruthConfig(), name)
            own = RecordingIntrinsics.from_dict(imu.intrinsics or {})
            idx = _index(imu)
            errors, excited = [], []
            for sensor in SENSORS:
                est = own.estimate(sensor)
                if est is None:
                    errors.append("n/a")
                    excited.append("0")
                    continue
                E_true = effective_intrinsics(truth, name, idx, sensor)
                errors.append(f"{100 * symmetric_error(est, E_true):.3f}")
                excited.append(str(int(est.excited.sum())))
                # the device is pooled in the gyro frame: its truth there
                framed = own.in_gyro_frame().estimate(sensor)
                assert framed is not None
                pooled[name][sensor][0].append(framed)
                pooled[name][sensor][2].append(seq)
                pooled[name][sensor][1].append(
                    framed_intrinsics(truth, name, idx, sensor, gyro_frame(truth, name))
                )
            p_true = truth[f"{name}/p_HI"]
            # the file's calibration is the paper labels' in every mode (issue 14); the one
            # refined with the intrinsics (corrected labels) is in the report
            refined = imu.report["intrinsics"]["refined_calibration"]  # type: ignore[index]
            p_HI = [paper.calibration.p_HI, np.asarray(refined["p_HI"])]
            R_HI = [paper.calibration.R_HI, np.asarray(refined["R_HI"])]
            lever = [1e3 * np.linalg.norm(p - p_true) for p in p_HI]
            frame = [frame_error_deg(R, truth, name) for R in R_HI]
            print(
                f"| {seq} | {name} | {errors[0]} | {errors[1]} | {'/'.join(excited)} | "
                f"{lever[0]:.1f} -> {lever[1]:.1f} | {frame[0]:.3f} -> {frame[1]:.3f} |"
            )
    return pooled


def _device_table(results: list[PrepareResult], pooled: dict) -> None:
    print(
        "\n## 2. Device estimate (in its gyro frame) over the recordings vs the pooled truth "
        "(linear effective E in the twin's gyro frame)\n"
    )
    print(
        "| IMU | sensor | recordings | worst symmetric error [%] | worst 1-sigma [%] | "
        "tau, between-recording SD, rows xx xy xz / yx .. / zx .. [%] |"
    )
    print("| --- | --- | ---: | ---: | ---: | --- |")
    helmets = summarize(results, CORRECTED).helmets
    for name in IMUS:
        device = helmets[name].device
        for sensor in SENSORS:
            est = None if device is None else device.estimate(sensor)
            estimates, truths, _ = pooled[name][sensor]
            if est is None or not estimates:
                print(f"| {name} | {sensor} | 0 | n/a | n/a | n/a |")
                continue
            error = symmetric_error(est, pooled_truth(estimates, truths, est.between_recording_std))
            worst = float(np.max(np.where(est.excited, est.standard_error, 0.0)))
            print(
                f"| {name} | {sensor} | {est.n_recordings} | {100 * error:.3f} | "
                f"{100 * worst:.3f} | {_tau(est)} |"
            )


def _gravity_column_table(pooled: dict, truths: dict) -> None:
    """Per recording: its own accel E's error in the column of the mean specific force."""
    print(
        "\nOwn accel E per recording (in its gyro frame) minus the twin's linear effective E "
        "(in the twin's gyro frame), the column of the axis that sees gravity, [%] (SE):\n"
    )
    print("| IMU | column | recording | x row | y row | z row |")
    print("| --- | --- | --- | ---: | ---: | ---: |")
    for name in IMUS:
        estimates, framed, seqs = pooled[name]["accel"]
        if not estimates:
            continue
        f = np.mean([np.mean(truths[s][f"{name}/f_I"], axis=0) for s in seqs], axis=0)
        j = int(np.argmax(np.abs(f)))
        errors = np.array([e.E[:, j] - t[:, j] for e, t in zip(estimates, framed, strict=True)])
        for seq, est, err in zip(seqs, estimates, errors, strict=True):
            cells = " | ".join(
                f"{100 * err[i]:+.3f} ({100 * est.standard_error[i, j]:.3f})" for i in range(3)
            )
            print(f"| {name} | {'xyz'[j]} | {seq} | {cells} |")
        mean = " | ".join(f"{100 * v:+.3f}" for v in errors.mean(axis=0))
        print(f"| {name} | {'xyz'[j]} | plain mean | {mean} |")


def _tau(est: IntrinsicsEstimate) -> str:
    """The device's between-recording SD per element, row by row [%] (n/a: none)."""
    tau = est.between_recording_std
    if tau is None:
        return "n/a"
    return " / ".join(
        " ".join("n/a" if not np.isfinite(v) else f"{100 * v:.3f}" for v in row) for row in tau
    )


def _offset_se(device: IntrinsicsEstimate | None, f_mean: np.ndarray) -> np.ndarray:
    """(3,) the SE of a label offset ``-(dE f)`` from the device accel's covariance."""
    if device is None:
        return np.full(3, np.nan)
    blocks = [device.covariance[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(3)]
    return np.sqrt([float(f_mean @ c @ f_mean) for c in blocks])


def _label_table(root: Path, seqs: list[str], truths: dict, results: list[PrepareResult]) -> None:
    print("\n## 3. Labels (RMS over valid windows; acc [m/s^2], gyro [rad/s])\n")
    print(
        "| recording | IMU | paper vs effective acc / gyro | paper vs additive bias acc / gyro | "
        "corrected vs bias acc / gyro | corrected denoised vs bias acc / gyro | "
        "corrected acc mean offset x / y / z |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    offsets: dict[str, list[np.ndarray]] = {name: [] for name in IMUS}
    effective: dict[str, list[np.ndarray]] = {name: [] for name in IMUS}
    forces: dict[str, list[np.ndarray]] = {name: [] for name in IMUS}
    for seq in seqs:
        truth = truths[seq]
        for name in IMUS:
            imu = _imu(root, seq, CORRECTED, name)
            idx, v = _index(imu), imu.valid
            eff = [
                window_means(truth[f"{name}/error_{k}"], idx, imu.windows) for k in ("acc", "gyro")
            ]
            bias = [
                window_means(truth[f"{name}/bias_{k}"], idx, imu.windows) for k in ("acc", "gyro")
            ]
            c = imu.corrected
            assert c is not None
            offset = np.mean(c.biases.bias_acc[v] - bias[0][v], axis=0)
            offsets[name].append(offset)
            linear = effective_additive_bias(truth, name, idx, imu.windows)
            effective[name].append(np.mean(c.biases.bias_acc[v] - linear[v], axis=0))
            forces[name].append(window_means(truth[f"{name}/f_I"], idx, imu.windows)[v].mean(0))
            print(
                f"| {seq} | {name} | {_pair(imu.bias_acc, imu.bias_gyro, eff, v)} | "
                f"{_pair(imu.bias_acc, imu.bias_gyro, bias, v)} | "
                f"{_pair(c.biases.bias_acc, c.biases.bias_gyro, bias, v)} | "
                f"{_pair(c.bias_acc_denoised, c.bias_gyro_denoised, bias, v)} | "
                f"{_xyz(offset)} |"
            )
    helmets = summarize(results, CORRECTED).helmets
    se = {}
    for name in IMUS:
        device = helmets[name].device
        se[name] = _offset_se(
            None if device is None else device.accel, np.mean(forces[name], axis=0)
        )
    for what, table in (
        ("the additive bias", offsets),
        (
            "the effective additive bias (the bias of the twin's sensor as a linear model sees "
            "it: helmet_truth.effective_additive_bias)",
            effective,
        ),
    ):
        _offset_table(what, table, se)


def _offset_table(
    what: str, offsets: dict[str, list[np.ndarray]], device_se: dict[str, np.ndarray]
) -> None:
    print(
        "\nCorrected accel labels (the device's intrinsics, as prepared) minus "
        f"{what}, mean over each recording's valid windows [m/s^2]; the mean's SE from the "
        "device accel's covariance (its error is shared by all recordings: sqrt(f C_i f), f "
        "the mean true specific force) and from the recordings' scatter:\n"
    )
    print(
        "| IMU | recordings | max abs (x / y / z) | mean (x / y / z) | "
        "SE from the device E (x / y / z) | mean / SE device (x / y / z) | "
        "SE from the scatter (x / y / z) |"
    )
    print("| --- | ---: | --- | --- | --- | --- | --- |")
    for name, rows in offsets.items():
        table = np.array(rows)
        scatter = (
            np.std(table, axis=0, ddof=1) / np.sqrt(len(rows)) if len(rows) > 1 else table * np.nan
        )
        print(
            f"| {name} | {len(rows)} | {_xyz(np.max(np.abs(table), axis=0))} | "
            f"{_xyz(np.mean(table, axis=0), signed=True)} | {_xyz(device_se[name])} | "
            f"{_z(np.mean(table, axis=0) / device_se[name])} | {_xyz(scatter)} |"
        )


def _z(values: np.ndarray) -> str:
    return " / ".join(f"{float(x):+.1f}" for x in values)


def _xyz(values: np.ndarray, *, signed: bool = False) -> str:
    form = "{:+.4f}" if signed else "{:.4f}"
    return " / ".join(form.format(float(x)) for x in values)


def _pair(acc: np.ndarray, gyro: np.ndarray, ref: list[np.ndarray], valid: np.ndarray) -> str:
    return f"{rms(acc - ref[0], valid):.4f} / {rms(gyro - ref[1], valid):.5f}"


def _spread_table(paper: list[PrepareResult], corrected: list[PrepareResult]) -> None:
    print("\n## 4. Calibration spread over the recordings (RMS / max)\n")
    print("| IMU | settings | rotation [deg] | lever arm [mm] | tilt by subject [deg] (spread) |")
    print("| --- | --- | --- | --- | --- |")
    for label, results, settings in (
        ("paper", paper, GroundTruthConfig()),
        ("intrinsics", corrected, CORRECTED),
    ):
        summary = summarize(results, settings)
        tilt = ", ".join(
            f"{t.subject}: {t.mean_deg:.3f} ({t.spread_deg:.3f})" for t in summary.tilt.values()
        )
        for name in IMUS:
            s = summary.helmets[name].spread()
            print(
                f"| {name} | {label} | {s['rotation_rms_deg']:.3f} / {s['rotation_max_deg']:.3f} "
                f"| {s['lever_arm_rms_mm']:.2f} / {s['lever_arm_max_mm']:.2f} | {tilt} |"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sequences", default="A_w,A_r,A_c")
    parser.add_argument("--duration", type=float, default=300.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--root", type=Path, help="dataset root to use (default: a temp dir)")
    parser.add_argument(
        "--without",
        default="",
        help="twin effects to switch off, e.g. temperature,g_sensitivity (RealismConfig names)",
    )
    parser.add_argument(
        "--tau-method",
        choices=TAU_METHODS,
        default=DEFAULT_TAU_METHOD,
        help="estimator of the between-recording variance of the device combination "
        "(random effects; none: the earlier inverse-variance combination)",
    )
    args = parser.parse_args()
    # the dataset-wide pass runs in this process: pool the devices with the chosen method
    helmet.combine_recordings = functools.partial(  # type: ignore[assignment]
        combine_recordings, method=args.tau_method
    )
    realism = synthetic.RealismConfig().without(*[n for n in args.without.split(",") if n])
    seqs = args.sequences.split(",")
    with tempfile.TemporaryDirectory(prefix="bench_helmet_") as tmp:
        root = args.root or Path(tmp)
        started = time.perf_counter()
        synthetic.generate_dataset(
            DatasetRoot(root),
            seqs,
            duration_s=args.duration,
            seed=args.seed,
            workers=args.workers,
            realism=realism,
        )
        generated = time.perf_counter() - started
        truths = {s: synthetic.load_truth(DatasetRoot(root).truth(s)) for s in seqs}
        paper, t_paper = _prepare(root, GroundTruthConfig(), args.workers)
        corrected, t_corrected = _prepare(root, CORRECTED, args.workers)
        print(
            f"# Helmet, intrinsics and label kinds: {len(seqs)} x {args.duration:.0f} s twin "
            f"({args.sequences}; {realism.describe()}), seed {args.seed}; device combination "
            f"{args.tau_method}; {args.workers} "
            f"workers; Python {platform.python_version()}, numpy {np.__version__}\n"
        )
        pooled = _own_table(root, seqs, truths)
        _device_table(corrected, pooled)
        _gravity_column_table(pooled, truths)
        _label_table(root, seqs, truths, corrected)
        _spread_table(paper, corrected)
        print("\n## 5. Wall time\n")
        print("| step | total [s] | per sequence [s] |")
        print("| --- | ---: | ---: |")
        n = len(seqs)
        for label, seconds in (
            ("generate the twin", generated),
            ("prepare, paper (defaults)", t_paper),
            ("prepare, intrinsics + corrected (both passes)", t_corrected),
        ):
            print(f"| {label} | {seconds:.1f} | {seconds / n:.2f} |")


if __name__ == "__main__":
    main()
