"""IMU-aided Vicon (``GroundTruthConfig.vicon_aiding``): real data and the twin.

For each setting of ``vicon_aiding`` (``none``: the Vicon low-passed on its own, pipeline
version 4; a number: the Vicon-vs-IMU differences of positions and rotations low-passed at
that many cycles per window; ``P,R``: positions and rotations apart, ``none`` for one of
them), every other setting at its default:

- ``--broad``: the six shared BROAD trials (gravity 9.81), per-window gyro label RMS and the
  denoised track's against the rest-phase gyro (``tests/support/broad.py``) [mrad/s], and
  the share of windows invalid for non-gap reasons; issue 14's right-hand column beside it.
- ``--euroc``: real EuRoC V1_02 (``tests/test_real_euroc_labels.py``'s reference and
  statistic), gyro [mrad/s] and acc [m/s^2], identity / estimated calibration; with the
  identity calibration also the median label minus the median reference per axis and the
  tilt decision.
- ``--twin``: realistic twins (``--sequences``, ``--duration``, ``--seed``), both IMUs, the
  recording and its noise-only variant, label RMS against the delivered truth
  (``synthetic.labels.delivered_truth``): gyro [mrad/s], acc [m/s^2].

- ``--leakage``: how much of a window's label weight lies outside the window at each
  setting (0.5 s windows, 50 Hz Vicon): the label responds to a rate error at time s through
  ``h(T - s) - h(-s)``, h the low-pass's step response on the Vicon's grid; the share of
  ``|h(T - s) - h(-s)|`` outside [0, T]. No setting gets below the Vicon sampling's own
  share (a step between two 50 Hz samples), printed as ``none``.

Usage:
    python benchmarks/bench_aiding.py --leakage
    python benchmarks/bench_aiding.py --broad --euroc --twin [--settings none 2 4 none,2 2,none]
        [--sequences A_w A_r A_c] [--duration 120] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_broad import rms_norm
from helmetposer_data import synthetic
from helmetposer_data.bag import read_sequence
from helmetposer_data.config import Aiding as Setting
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import compute_ground_truth
from helmetposer_data.groundtruth.calibration import Calibration
from helmetposer_data.groundtruth.screening import REASONS
from helmetposer_data.metrics import evaluate_correction, oracle_report
from helmetposer_data.synthetic.labels import delivered_truth

REPO = Path(__file__).resolve().parents[1]
BROAD = REPO.parent / "shared" / "data" / "broad"
#: Issue 14's right-hand column (no smoothing, no screening, main a2451b2), to 0.1 mrad/s.
COLUMN = {"03": 8.1, "07": 13.9, "10": 6.5, "15": 19.8, "24": 10.3, "32": 7.6}
IMUS = {"livox": "/livox/imu", "vectornav": "/vectorNAV/IMU"}
ACC_UNITS = {"livox": "g", "vectornav": "m/s^2"}


def _config(aiding: Setting, gravity: float) -> GroundTruthConfig:
    return GroundTruthConfig(gravity=gravity, vicon_aiding=aiding)


def _name(aiding: Setting) -> str:
    if isinstance(aiding, tuple):
        return ",".join("none" if v is None else f"{v:g}" for v in aiding)
    return "none" if aiding is None else f"{aiding:g}"


def broad(settings: list[Setting]) -> None:
    from tests.support.broad import BROAD_GRAVITY, load_broad

    print("BROAD: gyro label RMS / denoised RMS vs the rest bias [mrad/s], non-gap invalid [%]")
    print("trial column " + " ".join(f"{_name(s):>22}" for s in settings))
    for path in sorted(BROAD.glob("*.npz")):
        rec = load_broad(path)
        cells = []
        for aiding in settings:
            gt = compute_ground_truth(rec.imu, rec.vicon, _config(aiding, BROAD_GRAVITY))
            v = gt.valid
            non_gap = (gt.reasons != 0) & (gt.reasons != REASONS["vicon_gap"])
            label = 1e3 * rms_norm(gt.biases.bias_gyro[v] - rec.rest_bias_gyro)
            denoised = 1e3 * rms_norm(gt.bias_gyro_denoised[v] - rec.rest_bias_gyro)
            cells.append(f"{label:7.2f} / {denoised:5.2f} / {100 * non_gap.mean():4.1f}")
        print(f"{rec.trial:5} {COLUMN[rec.trial]:6.1f} " + " ".join(f"{c:>22}" for c in cells))


def euroc(settings: list[Setting]) -> None:
    from tests.test_groundtruth import _euroc_streams

    imu, vicon, state = _euroc_streams()
    t_ref = state[:, 0] * 1e-9
    print("\nEuRoC V1_02: gyro [mrad/s] / acc [m/s^2], identity | estimated calibration")
    for aiding in settings:
        cells = []
        for calibration in (Calibration.identity(), None):
            gt = compute_ground_truth(imu, vicon, _config(aiding, 9.81), calibration=calibration)
            ref = np.stack(
                [np.interp(gt.windows.t_mid, t_ref, state[:, c]) for c in range(11, 17)], 1
            )
            v = gt.valid
            gyro = 1e3 * rms_norm(gt.biases.bias_gyro[v] - ref[v, :3])
            acc = rms_norm(gt.biases.bias_acc[v] - ref[v, 3:])
            cells.append(f"{gyro:.3f} / {acc:.4f}")
            if calibration is not None:  # identity: the medians of docs/GROUNDTRUTH.md section 5
                diff = np.median(gt.biases.bias_gyro[v], 0) - np.median(ref[:, :3], 0)
                diff_acc = np.median(gt.biases.bias_acc[v], 0) - np.median(ref[:, 3:], 0)
                tilt = gt.report["world_tilt"]
                reference = evaluate_correction(gt, ref[:, 3:], ref[:, :3])
                oracle = oracle_report(gt)
                medians = (
                    f"  median minus reference gyro {np.array2string(diff, precision=6)} rad/s, "
                    f"acc {np.array2string(diff_acc, precision=4)} m/s^2; tilt applied "
                    f"{tilt.get('applied')} (1-sigma {tilt.get('std_deg', float('nan')):.3f} deg)"
                    f"; Delta-alpha before {oracle.alpha_before:.4f} m, EuRoC's biases "
                    f"{reference.alpha_after:.4f} m (-{100 * reference.alpha_reduction:.0f} %), "
                    f"the labels {oracle.alpha_after:.4f} m (-{100 * oracle.alpha_reduction:.0f} %)"
                )
        print(f"  vicon_aiding={_name(aiding):9} " + " | ".join(cells) + medians)


def twin(settings: list[Setting], sequences: list[str], duration: float, seed: int) -> None:
    print(
        f"\ntwin ({duration:.0f} s, seed {seed}): label RMS vs the delivered truth, "
        "gyro [mrad/s] / acc [m/s^2]"
    )
    print(f"{'recording':12} {'imu':9} " + " ".join(f"{_name(s):>16}" for s in settings))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for seq in sequences:
            synthetic.generate_sequence(
                root, seq, duration_s=duration, seed=seed, clean_companion=True
            )
            for stem in (seq, f"{seq}.noise"):
                truth = synthetic.load_truth(root / f"{stem}.truth.npz")
                rec = read_sequence(
                    root / f"{stem}.bag", IMUS, "/vicon/helmet", acc_units=ACC_UNITS
                )
                for imu in IMUS:
                    cells = []
                    for aiding in settings:
                        config = _config(aiding, truth.gravity)
                        gt = compute_ground_truth(rec.imus[imu], rec.vicon, config)
                        tr = delivered_truth(truth, imu, gt.calibration, gt.windows, t=gt.t)
                        v = gt.valid
                        gyro = 1e3 * rms_norm(gt.biases.bias_gyro[v] - tr.bias_gyro[v])
                        acc = rms_norm(gt.biases.bias_acc[v] - tr.bias_acc[v])
                        cells.append(f"{gyro:6.2f} / {acc:.4f}")
                    print(f"{stem:12} {imu:9} " + " ".join(f"{c:>16}" for c in cells), flush=True)


def leakage(settings: list[Setting], window_s: float = 0.5, vicon_hz: float = 50.0) -> None:
    from helmetposer_data.groundtruth.interpolation import lowpass

    t = np.arange(-10.0, 10.0, 1.0 / vicon_hz)
    s = np.arange(-2.0, 2.0 + window_s, 1e-3)
    inside = (s >= 0) & (s <= window_s)
    print(f"label weight outside its window ({window_s} s windows, {vicon_hz:.0f} Hz Vicon)")
    for aiding in settings:
        cycles = aiding[1] if isinstance(aiding, tuple) else aiding
        step = (t >= 0).astype(float)
        h = step if cycles is None else lowpass(t, step, cycles / window_s)[1]
        weight = np.abs(np.interp(window_s - s, t, h) - np.interp(-s, t, h))
        share = weight[~inside].sum() / weight.sum()
        cutoff = "" if cycles is None else f" ({cycles / window_s:.0f} Hz)"
        print(f"  {_name(cycles):5} cycles{cutoff:8} {100 * share:5.1f} %")


def _setting(text: str) -> Setting:
    def one(part: str) -> float | None:
        return None if part.lower() == "none" else float(part)

    if "," in text:
        position, rotation = text.split(",")
        return (one(position), one(rotation))
    return one(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--broad", action="store_true")
    parser.add_argument("--euroc", action="store_true")
    parser.add_argument("--twin", action="store_true")
    parser.add_argument("--leakage", action="store_true")
    parser.add_argument(
        "--settings",
        nargs="+",
        type=_setting,
        default=[None, (None, 4.0), (None, 2.0), (2.0, None), 1.5, 2.0, 3.0, 4.0],
    )
    parser.add_argument("--sequences", nargs="+", default=["A_w", "A_r", "A_c"])
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not (args.broad or args.euroc or args.twin or args.leakage):
        parser.error("choose at least one of --broad, --euroc, --twin, --leakage")
    if args.leakage:
        leakage(args.settings)
    if args.broad:
        broad(args.settings)
    if args.euroc:
        euroc(args.settings)
    if args.twin:
        twin(args.settings, args.sequences, args.duration, args.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
