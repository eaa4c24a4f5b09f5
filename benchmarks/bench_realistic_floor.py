"""The figures of ``tests/test_realistic_twin.py``: labels against the truth and the noise floor.

The realistic twin A_r, 120 s, seed 0 (the test's fixture: the recording, its clean companion
and its noise-only variant), both IMUs, default settings. Printed per IMU and sensor: the
pooled RMS of the labels against the delivered truth over the noise-only floor (the test's
1.15x bound), the floor itself, the floor over the analytic raw-edge cap per axis (the test's
0.3x / 0.6x bound), and the labels against the clean companion over the noise-only variant's
(issue 10's bound). These are the numbers in the test's comments and in docs/TESTING.md.

With ``--basic``: the figures of ``tests/test_independent_labels.py`` instead (noise-only
twins, ours and gtsam's batch smoother against the truth and the raw-edge floor).

Usage:
    python benchmarks/bench_realistic_floor.py [--duration 120] [--seed 0]
    python benchmarks/bench_realistic_floor.py --basic
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from helmetposer_data import synthetic
from helmetposer_data.bag import read_sequence
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import GroundTruth, compute_ground_truth
from helmetposer_data.synthetic.labels import delivered_truth
from tests.support.effects import versus_clean
from tests.support.label_floor import edge_floor, rms

IMUS = {"livox": "/livox/imu", "vectornav": "/vectorNAV/IMU"}
ACC_UNITS = {"livox": "g", "vectornav": "m/s^2"}


def _run(root: Path, duration: float, seed: int) -> dict[str, dict[str, object]]:
    synthetic.generate_sequence(root, "A_r", duration_s=duration, seed=seed, clean_companion=True)
    out: dict[str, dict[str, object]] = {}
    for variant, stem in (("main", "A_r"), ("clean", "A_r.clean"), ("noise", "A_r.noise")):
        truth = synthetic.load_truth(root / f"{stem}.truth.npz")
        recording = read_sequence(root / f"{stem}.bag", IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
        config = GroundTruthConfig(gravity=truth.gravity)
        out[variant] = {
            "truth": truth,
            **{i: compute_ground_truth(recording.imus[i], recording.vicon, config) for i in IMUS},
        }
    return out


def _versus_truth(run: dict[str, dict[str, object]], variant: str, imu: str, kind: str):
    gt = run[variant][imu]
    assert isinstance(gt, GroundTruth)
    truth = delivered_truth(run[variant]["truth"], imu, gt.calibration, gt.windows, t=gt.t)
    return getattr(gt.biases, f"bias_{kind}") - getattr(truth, f"bias_{kind}")


def basic_rows() -> None:
    """``tests/test_independent_labels.py``'s twin figures: ours and gtsam's vs the truth.

    The noise-only twins A_w, A_r, A_c of 60 s (the test's fixture), known calibration; per
    IMU and sensor the range over axes and motions of our labels' RMS against the delivered
    truth, the analytic raw-edge floor and the ratio, and gtsam's batch smoother's ratio.
    """
    from helmetposer_data.groundtruth.calibration import Calibration
    from tests.support.gtsam_smoother import (
        rms_per_axis,
        shared_windows,
        smooth_biases,
        twin_settings,
    )
    from tests.test_independent_labels import DURATION_S, _labels

    cells: dict[tuple[str, str], list[np.ndarray]] = {}
    floors: dict[tuple[str, str], float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for sequence_id in ("A_w", "A_r", "A_c"):
            paths = synthetic.generate_sequence(
                Path(tmp),
                sequence_id,
                duration_s=DURATION_S,
                realism=synthetic.RealismConfig.basic(),
            )
            recording = read_sequence(paths.bag, IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
            truth = synthetic.load_truth(paths.truth)
            for imu in IMUS:
                calibration = Calibration.from_known(
                    truth[f"{imu}/R_HI"],
                    truth[f"{imu}/p_HI"],
                    float(truth[f"{imu}/clock_offset_s"]),
                )
                config = GroundTruthConfig(gravity=truth.gravity)
                ours = compute_ground_truth(
                    recording.imus[imu], recording.vicon, config, calibration
                )
                theirs = smooth_biases(
                    recording.imus[imu],
                    recording.vicon,
                    calibration.R_HI,
                    calibration.p_HI,
                    calibration.time_offset_s,
                    twin_settings(truth, imu),
                    first_window_at=float(ours.windows.t0[0]),
                )
                n = shared_windows(ours.windows.t0, ours.windows.t1, theirs)
                valid = ours.valid[:n] & theirs.valid[:n]
                true = delivered_truth(truth, imu, calibration, ours.windows, t=ours.t)
                floor = edge_floor(truth, imu)
                for kind in ("acc", "gyro"):
                    truth_k = getattr(true, f"bias_{kind}")[:n]
                    mine = rms_per_axis(_labels(ours, kind, n) - truth_k, valid)
                    smoother = rms_per_axis(_labels(theirs, kind, n) - truth_k, valid)
                    cells.setdefault((imu, kind), []).append(np.stack([mine, smoother]))
                    floors[(imu, kind)] = float(floor[kind])
    print(f"\nNoise-only twins A_w, A_r, A_c, {DURATION_S:.0f} s, known calibration\n")
    print("| IMU | sensor | ours vs truth | raw-edge floor | ours / floor | gtsam / floor |")
    print("| --- | --- | --- | ---: | --- | --- |")
    for (imu, kind), values in cells.items():
        v = np.stack(values)  # (motions, 2, 3)
        floor = floors[(imu, kind)]
        ours, smoother = v[:, 0], v[:, 1]
        print(
            f"| {imu} | {kind} | {ours.min():.4g}-{ours.max():.4g} | {floor:.4g} | "
            f"{ours.min() / floor:.3f}-{ours.max() / floor:.3f} | "
            f"{smoother.min() / floor:.3f}-{smoother.max() / floor:.3f} |"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--basic", action="store_true", help="test_independent_labels.py's noise-only twins"
    )
    args = parser.parse_args(argv)
    if args.basic:
        basic_rows()
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        run = _run(Path(tmp), args.duration, args.seed)
    print(f"Realistic twin A_r, {args.duration:.0f} s, seed {args.seed}\n")
    print("| IMU | sensor | vs truth / floor | floor | floor / raw-edge cap (x y z) |")
    print("| --- | --- | ---: | ---: | --- |")
    for imu in IMUS:
        main_gt, noise_gt = run["main"][imu], run["noise"][imu]
        assert isinstance(main_gt, GroundTruth) and isinstance(noise_gt, GroundTruth)
        valid = main_gt.valid & noise_gt.valid
        for kind in ("acc", "gyro"):
            floor = rms(_versus_truth(run, "noise", imu, kind), valid)
            pooled_floor = float(np.sqrt(np.mean(floor**2)))
            pooled = float(np.sqrt(np.mean(rms(_versus_truth(run, "main", imu, kind), valid) ** 2)))
            cap = edge_floor(run["noise"]["truth"], imu)[kind]
            shares = " ".join(f"{v:.2f}" for v in floor / cap)
            print(
                f"| {imu} | {kind} | {pooled / pooled_floor:.3f} | {pooled_floor:.4g} | {shares} |"
            )
    print("\n| IMU | vs clean companion / noise-only: acc | gyro |")
    print("| --- | ---: | ---: |")
    for imu in IMUS:
        acc, gyro = versus_clean(run["main"][imu], run["clean"][imu])
        acc_floor, gyro_floor = versus_clean(run["noise"][imu], run["clean"][imu])
        print(f"| {imu} | {acc / acc_floor:.3f} | {gyro / gyro_floor:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
