"""Issue 14 item 2, measured and not adopted: other Vicon smoothings for the labels.

The figures of docs/GROUNDTRUTH.md "Issue 14 item 2: separate smoothing for the accel labels'
attitude? (measured, not adopted)" come from this script. It is an experiment, not a
feature: it patches two private stages of the pipeline (``_stages.samples_of`` and
``_stages.vicon_deltas``) so that alpha and beta (the accel labels) come from a second Vicon
fit with their own (position, attitude) cut-offs while gamma (the gyro labels) keeps the
``"auto"`` fit, and it replaces ``interpolation.adaptive_cutoffs`` for the fixed rotation
cut-offs. If a refactor renames those stages this script fails loudly (AttributeError).
Every run sets ``vicon_aiding=None`` (pipeline version 4): the experiment predates the
IMU-aided rotations and studies the plain rotation low-pass they replaced.

Parts (each prints one table):

- ``--euroc``: real EuRoC V1_02 (the cropped copy of tests/support), acc per-window RMS of the
  label error norm against the state estimate at the window middles, identity / estimated
  calibration [m/s^2], positions x attitude cut-offs, tilt off; and the default tilt row.
- ``--twin``: the realistic twin (transients, Livox, 120 s, seed 0), accel label RMS against
  the truth's effective error with the attitude low-passed at min("auto", X) Hz.
- ``--broad``: the six shared BROAD trials, gyro label RMS vs the rest bias [mrad/s], with
  fixed rotation cut-offs (positions "auto"), no rotation smoothing and "auto".
- ``--broad-03``: trial 03 with and without smoothing and screening.

Usage:
    python benchmarks/explore_attitude_smoothing.py --euroc --twin --broad --broad-03
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_twin_motion

from helmetposer_data import synthetic
from helmetposer_data.config import GroundTruthConfig, Smoothing
from helmetposer_data.groundtruth import _stages, compute_ground_truth, pipeline
from helmetposer_data.groundtruth import interpolation as interp
from helmetposer_data.groundtruth.calibration import Calibration
from tests.conftest import SHARED_DIR
from tests.support.broad import BROAD_GRAVITY, load_broad
from tests.test_groundtruth import _euroc_streams

Cutoffs = tuple[float | None, float | None]
#: ("auto" cut-offs of the samples' fit) -> smoothing of the accel labels' second fit.
AttitudeRule = Callable[[float | None, float | None], Smoothing]


def _rms(diff: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(diff**2, axis=1))))


@contextmanager
def accel_labels_from(rule: AttitudeRule | None) -> Iterator[None]:
    """Alpha/beta from a second Vicon fit chosen by ``rule`` (None: the pipeline as is)."""
    if rule is None:
        yield
        return
    original_samples, original_deltas = _stages.samples_of, _stages.vicon_deltas
    second: dict[int, object] = {}

    def samples_of(front, calibration, config):  # type: ignore[no-untyped-def]
        samples = original_samples(front, calibration, config)
        spline = interp.fit_vicon(
            front.vicon_rt, max_gap_s=config.max_gap_s, smoothing=rule(*samples.smoothing)
        )
        track = interp.transform_track(
            spline.evaluate(samples.t), calibration.R_HI, calibration.p_HI
        )
        second[id(samples.track)] = track
        return samples

    def vicon_deltas(track, windows, gravity=9.81, *, gravity_w=None):  # type: ignore[no-untyped-def]
        deltas = original_deltas(track, windows, gravity, gravity_w=gravity_w)
        other = second.get(id(track))
        if other is None:
            return deltas
        alt = original_deltas(other, windows, gravity, gravity_w=gravity_w)
        return replace(deltas, alpha=alt.alpha, beta=alt.beta, valid=deltas.valid & alt.valid)

    _stages.samples_of = pipeline.samples_of = samples_of  # type: ignore[attr-defined]
    _stages.vicon_deltas = vicon_deltas
    try:
        yield
    finally:
        _stages.samples_of = pipeline.samples_of = original_samples  # type: ignore[attr-defined]
        _stages.vicon_deltas = original_deltas
        second.clear()


@contextmanager
def rotation_cutoff(hz: float | None) -> Iterator[None]:
    """``"auto"`` positions with a fixed rotation cut-off (None: no rotation smoothing)."""
    original = interp.adaptive_cutoffs

    def fixed(*args, **kwargs):  # type: ignore[no-untyped-def]
        return original(*args, **kwargs)[0], hz

    interp.adaptive_cutoffs = fixed
    try:
        yield
    finally:
        interp.adaptive_cutoffs = original


def euroc_acc(config: GroundTruthConfig) -> str:
    """EuRoC acc per-window RMS, identity / estimated calibration."""
    imu, vicon, state = _euroc_streams()
    t_ref = state[:, 0] * 1e-9
    out = []
    for calibration in (Calibration.identity(), None):
        gt = compute_ground_truth(imu, vicon, config, calibration=calibration)
        ref = np.stack([np.interp(gt.windows.t_mid, t_ref, state[:, c]) for c in range(14, 17)], 1)
        v = gt.valid
        out.append(f"{_rms(gt.biases.bias_acc[v] - ref[v]):.4f}")
    return " / ".join(out)


def euroc_table() -> None:
    attitudes: list[float | None] = [None, 8.0, 6.0, 5.0, 4.0, 3.0, 2.0]
    print("\n## EuRoC V1_02: acc per-window RMS, identity / estimated calibration [m/s^2]\n")
    head = " | ".join("none" if a is None else f"{a:g} Hz" for a in attitudes)
    print(f"| positions \\ attitude (accel labels only) | {head} |")
    print("| --- |" + " --- |" * len(attitudes))
    rows: list[tuple[str, str | None, bool]] = [
        ('"auto", tilt off', "auto", False),
        ("none, tilt off", None, False),
        ('"auto", default tilt', "auto", True),
    ]
    for label, positions, tilt in rows:
        config = GroundTruthConfig(vicon_aiding=None, gravity=9.81, estimate_tilt=tilt)
        cells = []
        for attitude in attitudes:

            def rule(
                p: float | None,
                r: float | None,
                a: float | None = attitude,
                auto: bool = positions == "auto",
            ) -> Smoothing:
                return (p if auto else None, a)

            with accel_labels_from(rule):
                cells.append(euroc_acc(config))
        print(f"| {label} | " + " | ".join(cells) + " |")


def twin_table(seed: int, duration: float) -> None:
    print("\n## Twin (transients, Livox): accel label RMS vs the truth [m/s^2]\n")
    seqs = ("A_w", "A_r", "A_c")
    print("| attitude for the accel labels | " + " | ".join(seqs) + " |")
    print("| --- |" + " ---: |" * len(seqs))
    with tempfile.TemporaryDirectory() as tmp:
        data = {}
        for seq in seqs:
            paths = synthetic.generate_sequence(
                Path(tmp) / seq,
                seq,
                duration_s=duration,
                seed=seed,
                realism=bench_twin_motion.MOTIONS["transients"],
            )
            data[seq] = (paths.bag, synthetic.load_truth(paths.truth))
        for label, cap in (
            ('"auto" (today)', None),
            ("min(auto, 8 Hz)", 8.0),
            ("min(auto, 6 Hz)", 6.0),
            ("min(auto, 4 Hz)", 4.0),
        ):

            def rule(p: float | None, r: float | None, c: float | None = cap) -> Smoothing:
                assert c is not None
                return (p, c if r is None else min(r, c))

            cells = []
            with accel_labels_from(None if cap is None else rule):
                for seq in seqs:
                    bag, truth = data[seq]
                    config = GroundTruthConfig(vicon_aiding=None, gravity=truth.gravity)
                    row = bench_twin_motion.run_one(bag, truth, "livox", config)
                    cells.append(f"{row.acc_rms:.4f}")
            print(f"| {label} | " + " | ".join(cells) + " |")


def broad_gyro(config: GroundTruthConfig, names: tuple[str, ...] = ()) -> dict[str, float]:
    """Gyro label RMS vs the rest bias [mrad/s] per shared BROAD trial."""
    out = {}
    for path in sorted((SHARED_DIR / "data" / "broad").glob("*.npz")):
        if names and path.name[:2] not in names:
            continue
        rec = load_broad(path)
        gt = compute_ground_truth(rec.imu, rec.vicon, config)
        v = gt.valid
        out[path.name[:2]] = 1e3 * _rms(gt.biases.bias_gyro[v] - rec.rest_bias_gyro)
    return out


def broad_table() -> None:
    config = GroundTruthConfig(vicon_aiding=None, gravity=BROAD_GRAVITY)
    print('\n## BROAD: gyro label RMS vs the rest bias [mrad/s], positions "auto"\n')
    rows: list[tuple[str, dict[str, float]]] = []
    for hz in (12.0, 16.0, 18.0, 20.0, 24.0, None):
        with rotation_cutoff(hz):
            rows.append(
                ("no rotation smoothing" if hz is None else f"{hz:g} Hz", broad_gyro(config))
            )
    rows.append(('"auto"', broad_gyro(config)))
    trials = list(rows[0][1])
    print("| rotations | " + " | ".join(trials) + " |")
    print("| --- |" + " ---: |" * len(trials))
    for label, values in rows:
        print(f"| {label} | " + " | ".join(f"{values[t]:.2f}" for t in trials) + " |")


def broad_03_table() -> None:
    print("\n## BROAD 03: gyro label RMS vs the rest bias [mrad/s]\n")
    print("| smoothing | screening | 03 |")
    print("| --- | --- | ---: |")
    smoothings: tuple[Smoothing, ...] = ("auto", None)
    for smoothing in smoothings:
        for screen in (True, False):
            config = GroundTruthConfig(
                vicon_aiding=None,
                gravity=BROAD_GRAVITY,
                vicon_smoothing_hz=smoothing,
                screen_windows=screen,
            )
            value = broad_gyro(config, ("03",))["03"]
            print(f"| {smoothing!r} | {screen} | {value:.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--euroc", action="store_true")
    parser.add_argument("--twin", action="store_true")
    parser.add_argument("--broad", action="store_true")
    parser.add_argument("--broad-03", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=120.0)
    args = parser.parse_args()
    if not (args.euroc or args.twin or args.broad or args.broad_03):
        parser.error("name at least one of --euroc --twin --broad --broad-03")
    if args.euroc:
        euroc_table()
    if args.twin:
        twin_table(args.seed, args.duration)
    if args.broad:
        broad_table()
    if args.broad_03:
        broad_03_table()


if __name__ == "__main__":
    main()
