"""The ground truth on real motion capture: the six BROAD trials with default settings.

Per trial (``../shared/data/broad``, read as HelmetPoser streams by ``tests.support.broad``,
gravity 9.81): rejected or not, the share of windows invalid by reason (the non-gap reasons
together), the RMS over the valid windows of the per-window gyro label's error norm against
the rest-phase gyro bias (the independent reference of SOURCE.md), the same for the denoised
track, the Vicon cut-offs the ``"auto"`` smoothing chose and the time of the pipeline.

Usage:
    python benchmarks/bench_broad.py [--set key=value ...]   (e.g. --set vicon_smoothing_hz=None)

Issue 14's right-hand column (no smoothing, no screening; main a2451b2 had no aiding) is
``--set vicon_aiding=None --set vicon_smoothing_hz=None --set screen_windows=False``.
"""

from __future__ import annotations

import argparse
import ast
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import GroundTruthError, compute_ground_truth
from helmetposer_data.groundtruth.screening import REASONS
from tests.conftest import SHARED_DIR
from tests.support.broad import BROAD_GRAVITY, load_broad

NAMES = {code: name for name, code in REASONS.items()}


def rms_norm(diff: np.ndarray) -> float:
    """RMS of the per-window error norm [same unit]."""
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


def row(path: Path, config: GroundTruthConfig) -> str:
    """One table row for one trial."""
    rec = load_broad(path)
    t0 = time.perf_counter()
    try:
        gt = compute_ground_truth(rec.imu, rec.vicon, config)
    except GroundTruthError as exc:
        return f"| {rec.name} | rejected: {str(exc)[:90]} | | | | | |"
    seconds = time.perf_counter() - t0
    k = gt.valid.size
    counts = {NAMES[c]: int((gt.reasons == c).sum()) for c in np.unique(gt.reasons) if c}
    non_gap = sum(v for name, v in counts.items() if name != "vicon_gap")
    reasons = ", ".join(f"{name} {100 * v / k:.1f} %" for name, v in counts.items()) or "none"
    label = 1e3 * rms_norm(gt.biases.bias_gyro[gt.valid] - rec.rest_bias_gyro)
    denoised = 1e3 * rms_norm(gt.bias_gyro_denoised[gt.valid] - rec.rest_bias_gyro)
    cut = gt.report.get("vicon_smoothing_hz", "")
    aiding = gt.report.get("vicon_aiding", {})
    for kind in ("positions", "rotations"):
        done = aiding.get(kind, {}) if isinstance(aiding, dict) else {}
        if done.get("applied"):
            cut = f"{cut}, {kind} aided at {done['cutoff_hz']:.1f}"
    return (
        f"| {rec.name} | kept | {reasons} | {100 * non_gap / k:.1f} % of {k} | {label:.2f} | "
        f"{denoised:.2f} | {cut} | {seconds:.2f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--set", action="append", default=[], help="GroundTruthConfig key=value")
    args = parser.parse_args()
    overrides = {k: ast.literal_eval(v) for k, v in (item.split("=", 1) for item in args.set)}
    config = GroundTruthConfig(gravity=BROAD_GRAVITY, **overrides)
    folder = SHARED_DIR / "data" / "broad"
    files = sorted(folder.glob("*.npz"))
    if not files:
        sys.exit(f"no BROAD trials at {folder} (only CI and dev machines have ../shared)")
    print(f"BROAD, settings: {config.describe()}")
    print()
    print(
        "| trial | result | invalid windows by reason | non-gap invalid | gyro label RMS vs "
        "rest bias [mrad/s] | denoised [mrad/s] | Vicon cut-offs [Hz] | time [s] |"
    )
    print("| --- | --- | --- | ---: | ---: | ---: | --- | ---: |")
    for path in files:
        print(row(path, config))


if __name__ == "__main__":
    main()
