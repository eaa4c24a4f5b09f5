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
from helmetposer_data.groundtruth import GroundTruth
from tests.support.effects import versus_clean
from tests.support.label_floor import edge_floor, rms
from tests.support.twin_labels import (
    ACC_UNITS,
    IMUS,
    compare_with_smoother,
    realistic_run,
    versus_truth,
)


def basic_rows() -> None:
    """``tests/test_independent_labels.py``'s twin figures: ours and gtsam's vs the truth.

    The noise-only twins A_w, A_r, A_c of 60 s (the test's fixture), known calibration; per
    IMU and sensor the range over axes and motions of our labels' RMS against the delivered
    truth, the analytic raw-edge floor and the ratio, and gtsam's batch smoother's ratio.
    """
    from tests.support.gtsam_smoother import rms_per_axis
    from tests.test_independent_labels import DURATION_S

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
                both = compare_with_smoother(recording, truth, imu)
                for kind in ("acc", "gyro"):
                    mine, smoother = (rms_per_axis(e, both.valid) for e in both.errors(kind))
                    cells.setdefault((imu, kind), []).append(np.stack([mine, smoother]))
                    floors[(imu, kind)] = float(both.floor[kind])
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
        run = realistic_run(Path(tmp), "A_r", args.duration, args.seed)
    print(f"Realistic twin A_r, {args.duration:.0f} s, seed {args.seed}\n")
    print("| IMU | sensor | vs truth / floor | floor | floor / raw-edge cap (x y z) |")
    print("| --- | --- | ---: | ---: | --- |")
    for imu in IMUS:
        main_gt, noise_gt = run["main"][imu], run["noise"][imu]
        assert isinstance(main_gt, GroundTruth) and isinstance(noise_gt, GroundTruth)
        valid = main_gt.valid & noise_gt.valid
        for kind in ("acc", "gyro"):
            floor = rms(versus_truth(run, "noise", imu, kind), valid)
            pooled_floor = float(np.sqrt(np.mean(floor**2)))
            pooled = float(np.sqrt(np.mean(rms(versus_truth(run, "main", imu, kind), valid) ** 2)))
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
