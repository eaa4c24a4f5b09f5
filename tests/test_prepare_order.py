"""Reproducible preparation (issue 14 item 5): any order or subset of preparation, same files.

Five 40 s twin recordings (A_w, B_w, C_w, D_w, E_w, seed 0): C_w's own calibration is weak
(lever-arm standard error 11.3 mm > 10 mm), so it takes the helmet's calibration over the four
others. Before prepare surveyed the whole root, C_w prepared alone kept its own weak calibration
and a later full ``prepare`` kept that file: per-window accel labels 0.136 m/s^2 and gyro labels
8.6 mrad/s apart from a preparation of all five at once (measured on the commit before this
test). The label arrays must now agree to 1e-9 whatever the order (the same computation: only
BLAS threading may differ).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest

from helmetposer_data import synthetic
from helmetposer_data.cache import open_sequence
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.layout import DatasetRoot
from helmetposer_data.prepare import PrepareError, ensure_prepared, prepare_root
from tests.conftest import SMOOTH_WALK_IDS

IDS = ("A_w", "B_w", "C_w", "D_w", "E_w")
WEAK = "C_w"
REST = tuple(s for s in IDS if s != WEAK)
SETTINGS = GroundTruthConfig()
TOLERANCE = 1e-9
LABELS = ("bias_acc", "bias_gyro", "bias_acc_denoised", "bias_gyro_denoised", "alpha_gt")


@pytest.fixture(scope="module")
def bags(smooth_walk_bags: DatasetRoot) -> DatasetRoot:
    """The session's smooth-motion walks (tests/conftest.py): C_w's lever arm is weak there."""
    assert set(IDS) <= set(SMOOTH_WALK_IDS)
    return smooth_walk_bags


def _root(bags: DatasetRoot, dest: Path, ids: Iterable[str]) -> DatasetRoot:
    root = DatasetRoot(dest)
    root.raw_dir.mkdir(parents=True, exist_ok=True)
    for seq in ids:
        shutil.copy2(bags.raw(seq), root.raw(seq))
    return root


@pytest.fixture(scope="module")
def at_once(bags: DatasetRoot, tmp_path_factory: pytest.TempPathFactory) -> DatasetRoot:
    root = _root(bags, tmp_path_factory.mktemp("at_once"), IDS)
    results = prepare_root(root, settings=SETTINGS, workers=2, progress=False)
    assert all(r.error is None for r in results), [r.error for r in results]
    weak = next(r for r in results if r.sequence_id == WEAK)
    assert any("used the helmet's rotation and lever arm of 4 recordings" in n for n in weak.notes)
    return root


def _max_difference(a: DatasetRoot, b: DatasetRoot, seq: str) -> float:
    """Largest difference of the label arrays (and calibration) of one sequence's files."""
    first, second = (
        open_sequence(a.prepared(seq, SETTINGS)),
        open_sequence(b.prepared(seq, SETTINGS)),
    )
    worst = 0.0
    for name, imu in first.imus.items():
        other = second.imu(name)
        np.testing.assert_array_equal(imu.valid, other.valid)
        pairs = [(getattr(imu, k), getattr(other, k)) for k in LABELS]
        pairs.append((imu.calibration.R_HI, other.calibration.R_HI))
        pairs.append((imu.calibration.p_HI, other.calibration.p_HI))
        for x, y in pairs:
            worst = max(worst, float(np.nanmax(np.abs(np.asarray(x) - np.asarray(y)))))
    return worst


def _build_ids(root: DatasetRoot) -> dict[str, str]:
    return _build_ids_of(root, IDS)


@pytest.mark.parametrize("first", [(WEAK,), REST], ids=["weak_first", "rest_first"])
def test_any_order_of_preparation_gives_the_same_files(
    bags: DatasetRoot, at_once: DatasetRoot, tmp_path: Path, first: tuple[str, ...]
) -> None:
    root = _root(bags, tmp_path / "root", IDS)
    assert all(
        r.error is None for r in prepare_root(root, first, settings=SETTINGS, progress=False)
    )
    built_first = _build_ids_of(root, first)
    results = prepare_root(root, settings=SETTINGS, workers=2, progress=False)
    assert all(r.error is None for r in results)
    assert not any("rebuilt" in n for r in results for n in r.notes)
    after = _build_ids(root)
    assert all(after[s] == built_first[s] for s in first)  # the first files were right already
    for seq in IDS:
        assert _max_difference(root, at_once, seq) <= TOLERANCE, seq
    # a subset first: the weak recording already takes the helmet's calibration of the root
    weak = open_sequence(root.prepared(WEAK, SETTINGS)).imu("livox")
    assert weak.derived["calibration_source"] == "dataset"
    recordings = weak.derived["recordings"]
    assert isinstance(recordings, list) and sorted(r.split("@")[0] for r in recordings) == list(IDS)


def test_a_recording_added_later_makes_the_dependent_file_stale(
    bags: DatasetRoot, at_once: DatasetRoot, tmp_path: Path
) -> None:
    root = _root(bags, tmp_path / "root", IDS[:4])  # E_w comes later
    assert all(r.error is None for r in prepare_root(root, settings=SETTINGS, progress=False))
    before = _build_ids_of(root, IDS[:4])
    assert _max_difference(root, at_once, WEAK) > 1e-6  # the helmet of three recordings
    shutil.copy2(bags.raw("E_w"), root.raw("E_w"))
    results = {r.sequence_id: r for r in prepare_root(root, settings=SETTINGS, progress=False)}
    rebuilt = [n for n in results[WEAK].notes if n.startswith("rebuilt:")]
    assert len(rebuilt) == 1 and "other inputs from the dataset's recordings" in rebuilt[0]
    assert "+E_w@" in rebuilt[0], rebuilt  # says which recording changed the inputs
    after = _build_ids(root)
    # the recordings on their own calibration do not depend on the others: kept
    assert all(after[s] == before[s] for s in ("A_w", "B_w", "D_w"))
    assert after[WEAK] != before[WEAK]
    assert not any(
        n.startswith("rebuilt:") for s in ("A_w", "B_w", "D_w") for n in results[s].notes
    )
    for seq in IDS:
        assert _max_difference(root, at_once, seq) <= TOLERANCE, seq


def test_the_dataset_rebuilds_or_refuses_a_stale_file(
    bags: DatasetRoot, at_once: DatasetRoot, tmp_path: Path
) -> None:
    root = _root(bags, tmp_path / "root", IDS[:4])
    assert all(r.error is None for r in prepare_root(root, settings=SETTINGS, progress=False))
    weak_file = root.prepared(WEAK, SETTINGS)
    shutil.copy2(bags.raw("E_w"), root.raw("E_w"))
    paths = ensure_prepared(root, [WEAK], SETTINGS)  # what HelmetPoserDataset calls
    assert paths[WEAK] == weak_file
    assert _max_difference(root, at_once, WEAK) <= TOLERANCE
    built = _build_ids_of(root, [WEAK])
    # removing a raw bag after preparing changes nothing: its survey stays in the slot
    root.raw("E_w").unlink()
    assert ensure_prepared(root, [WEAK], SETTINGS)[WEAK] == weak_file
    assert _build_ids_of(root, [WEAK]) == built
    # stale again (a sixth recording) but its own bag is gone: refused, never used silently
    synthetic.generate_sequence(root, "F_w", duration_s=40.0)
    root.raw(WEAK).unlink()
    with pytest.raises(PrepareError, match=r"C_w: prepared file unusable.*other inputs"):
        ensure_prepared(root, [WEAK], SETTINGS)


def _build_ids_of(root: DatasetRoot, ids: Iterable[str]) -> dict[str, str]:
    return {s: str(open_sequence(root.prepared(s, SETTINGS)).attrs["build_id"]) for s in ids}
