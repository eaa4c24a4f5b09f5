"""Twin runs shared by label tests and the benchmarks that print their figures (one copy each).

- :func:`realistic_run`: a realistic twin recording with its clean companion and noise-only
  variant, through the default pipeline (``tests/test_realistic_twin.py``,
  ``benchmarks/bench_realistic_floor.py``); :func:`versus_truth` its labels minus the
  delivered truth.
- :func:`compare_with_smoother`: one noise-only twin IMU at its known calibration, our labels
  and gtsam's batch smoother against the delivered truth (``tests/test_independent_labels.py``,
  ``bench_realistic_floor.py --basic``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from helmetposer_data import synthetic
from helmetposer_data.bag import AccUnit, RecordedSequence, read_sequence
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import GroundTruth, compute_ground_truth
from helmetposer_data.groundtruth.calibration import Calibration
from helmetposer_data.synthetic import SyntheticTruth
from helmetposer_data.synthetic.labels import DeliveredTruth, delivered_truth
from tests.support.gtsam_smoother import (
    SmootherResult,
    shared_windows,
    smooth_biases,
    twin_settings,
)
from tests.support.label_floor import edge_floor

IMUS = {"livox": "/livox/imu", "vectornav": "/vectorNAV/IMU"}
ACC_UNITS: dict[str, AccUnit] = {"livox": "g", "vectornav": "m/s^2"}
#: The variants of :func:`realistic_run` and the stems of their bags.
VARIANTS = {"main": "{seq}", "clean": "{seq}.clean", "noise": "{seq}.noise"}

Run = dict[str, dict[str, object]]


def realistic_run(root: Path, sequence_id: str, duration_s: float, seed: int = 0) -> Run:
    """``{variant: {"truth": SyntheticTruth, imu: GroundTruth}}`` of one realistic twin."""
    synthetic.generate_sequence(
        root, sequence_id, duration_s=duration_s, seed=seed, clean_companion=True
    )
    out: Run = {}
    for variant, stem in VARIANTS.items():
        name = stem.format(seq=sequence_id)
        truth = synthetic.load_truth(root / f"{name}.truth.npz")
        recording = read_sequence(root / f"{name}.bag", IMUS, "/vicon/helmet", acc_units=ACC_UNITS)
        config = GroundTruthConfig(gravity=truth.gravity)
        out[variant] = {
            "truth": truth,
            **{i: compute_ground_truth(recording.imus[i], recording.vicon, config) for i in IMUS},
        }
    return out


def versus_truth(run: Run, variant: str, imu: str, kind: str) -> np.ndarray:
    """(K,3) per-window labels of ``variant`` minus its delivered truth (``kind``: acc, gyro)."""
    gt = run[variant][imu]
    assert isinstance(gt, GroundTruth)
    truth = delivered_truth(run[variant]["truth"], imu, gt.calibration, gt.windows, t=gt.t)
    return np.asarray(getattr(gt.biases, f"bias_{kind}") - getattr(truth, f"bias_{kind}"))


def labels(source: GroundTruth | SmootherResult, kind: str, n: int) -> np.ndarray:
    """The first ``n`` per-window labels of either generator."""
    biases = source.biases if isinstance(source, GroundTruth) else source
    return np.asarray(getattr(biases, f"bias_{kind}"))[:n]


@dataclass(frozen=True)
class SmootherComparison:
    """Our labels and gtsam's smoother on the same windows, with the truth and the floor.

    Attributes:
        ours: Our ground truth (known calibration).
        theirs: gtsam's batch smoother.
        n: Windows the two share (the first ``n`` of ours).
        valid: (n,) windows valid in both.
        true: The delivered truth of our windows.
        floor: The analytic raw-edge floor per kind (``label_floor.edge_floor``).
    """

    ours: GroundTruth
    theirs: SmootherResult
    n: int
    valid: np.ndarray
    true: DeliveredTruth
    floor: dict[str, float]

    def errors(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """(n,3) ours minus the truth and gtsam's minus the truth, per window."""
        truth = getattr(self.true, f"bias_{kind}")[: self.n]
        return labels(self.ours, kind, self.n) - truth, labels(self.theirs, kind, self.n) - truth


def compare_with_smoother(
    recording: RecordedSequence, truth: SyntheticTruth, imu: str
) -> SmootherComparison:
    """One noise-only twin IMU at its known calibration: ours and gtsam's labels."""
    calibration = Calibration.from_known(
        truth[f"{imu}/R_HI"], truth[f"{imu}/p_HI"], float(truth[f"{imu}/clock_offset_s"])
    )
    ours = compute_ground_truth(
        recording.imus[imu], recording.vicon, GroundTruthConfig(gravity=truth.gravity), calibration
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
    return SmootherComparison(ours, theirs, n, valid, true, edge_floor(truth, imu))
