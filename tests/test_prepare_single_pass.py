"""Prepare's single pass: each bag read once, surveyed and built; the same files as two passes.

Before this pass, prepare surveyed every raw bag (read + calibration) and then built each file
(read + the whole pipeline again): 30 x 300 s took 40.5 s. Now a bag without a survey is
surveyed and, when its file can depend on no other recording, built from the same read and
re-timed streams (``groundtruth.SurveyedRecording``). What must hold, checked here against the
code paths it replaces (refactoring invariants, not accuracy: the labels' accuracy is checked
against the twin's truth and gtsam elsewhere):

- ``SurveyedRecording(...).survey`` is ``survey_recording``'s survey and its
  ``ground_truth(survey.calibration, intrinsics=survey.intrinsics)`` is
  ``compute_ground_truth`` estimating its own: bit for bit;
- a root prepared in one pass ends in byte-identical label arrays and attributes to a root
  surveyed first and built after (the two-pass order), the weak recording included (it takes
  the helmet's calibration and is built after the plan), and the surveys are equal;
- the single pass reads each bag once, plus once more for the weak recording.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest

from helmetposer_data import bag as bag_module
from helmetposer_data.bag import read_sequence
from helmetposer_data.cache import DEFAULT_IMU_TOPICS, DEFAULT_VICON_TOPIC
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import SurveyedRecording, compute_ground_truth, survey_recording
from helmetposer_data.groundtruth.records import ImuLabels
from helmetposer_data.layout import DatasetRoot
from helmetposer_data.prepare import prepare_root
from helmetposer_data.prepare.survey import surveys_of
from tests.conftest import SMOOTH_WALK_IDS
from tests.support.same import assert_same

IDS = ("A_w", "B_w", "C_w", "D_w")
WEAK = "C_w"  # smooth motion: lever-arm standard error above the weak limit (test_prepare_order)
SETTINGS = GroundTruthConfig()
#: Root attributes that name the build, not its content.
_BUILD_ATTRS = {"build_id", "created", "source_bag_path", "source_bag_mtime_ns"}
#: What a GroundTruth holds, but its settings and report (compared apart).
_TRUTH = (
    *(f.name for f in dataclasses.fields(ImuLabels) if f.name != "config"),
    "reasons",
    "imu_index",
    "gravity_w",
    "corrected",
)


@pytest.fixture(scope="module")
def bags(smooth_walk_bags: DatasetRoot) -> DatasetRoot:
    """The session's smooth-motion walks (tests/conftest.py); IDS of them are prepared."""
    assert set(IDS) <= set(SMOOTH_WALK_IDS)
    return smooth_walk_bags


def _copy(bags: DatasetRoot, dest: Path) -> DatasetRoot:
    root = DatasetRoot(dest)
    root.raw_dir.mkdir(parents=True)
    for seq in IDS:
        shutil.copy2(bags.raw(seq), root.raw(seq))
    return root


@pytest.mark.parametrize(
    "config",
    [SETTINGS, GroundTruthConfig(intrinsics="estimate", corrected_labels=True)],
    ids=["paper", "corrected"],
)
def test_the_surveyed_recording_gives_the_survey_and_the_labels_bit_for_bit(
    bags: DatasetRoot, config: GroundTruthConfig
) -> None:
    recorded = read_sequence(bags.raw("A_w"), DEFAULT_IMU_TOPICS, DEFAULT_VICON_TOPIC)
    for imu in recorded.imus.values():
        alone = survey_recording(imu, recorded.vicon, config)
        surveyed = SurveyedRecording(imu, recorded.vicon, config)
        found = surveyed.survey
        assert found.calibration is not None and alone.calibration is not None
        assert found.calibration.to_dict() == alone.calibration.to_dict()
        assert (found.clock_prior_s, found.error, found.lever_arm) == (
            alone.clock_prior_s,
            alone.error,
            alone.lever_arm,
        )
        if config.intrinsics == "estimate":
            assert found.intrinsics is not None and alone.intrinsics is not None
            assert found.intrinsics.to_dict() == alone.intrinsics.to_dict()
        own = compute_ground_truth(imu, recorded.vicon, config)
        given = surveyed.ground_truth(found.calibration, intrinsics=found.intrinsics)
        # without inputs: the survey's calibration, intrinsics and confirmed front reused
        reused = surveyed.ground_truth()
        for result in (given, reused):
            for name in _TRUTH:
                assert_same(getattr(result, name), getattr(own, name), name)
            assert json.dumps(result.report, sort_keys=True, default=str) == json.dumps(
                own.report, sort_keys=True, default=str
            )
        assert (own.corrected is not None) == config.corrected_labels


@pytest.fixture
def reads(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """The bags ``read_sequence`` reads in this process (prepare with one worker)."""
    seen: list[str] = []

    def counting(path: object, *args: object, **kwargs: object) -> object:
        seen.append(Path(str(path)).stem)
        return read_sequence(path, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(bag_module, "read_sequence", counting)
    yield seen


def _walk(root: DatasetRoot, seq: str) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """Every dataset and attribute of a prepared file (the root's path written ROOT)."""
    arrays: dict[str, np.ndarray] = {}
    attrs: dict[str, object] = {}
    path = root.prepared(seq, SETTINGS)

    def value(v: object) -> object:
        return v.replace(str(root.path), "ROOT") if isinstance(v, str) else v

    with h5py.File(path, "r") as f:

        def visit(name: str, obj: object) -> None:
            if isinstance(obj, h5py.Dataset):
                arrays[name] = obj[()]
            if isinstance(obj, (h5py.Dataset, h5py.Group)):
                attrs.update({f"{name}@{k}": value(v) for k, v in obj.attrs.items()})

        f.visititems(visit)
        attrs.update({f"@{k}": value(v) for k, v in f.attrs.items() if k not in _BUILD_ATTRS})
    return arrays, attrs


def test_one_pass_builds_the_files_of_two_passes_reading_each_bag_once(
    bags: DatasetRoot, tmp_path: Path, reads: list[str]
) -> None:
    two = _copy(bags, tmp_path / "two_passes")
    surveys_of(two, SETTINGS)  # the order before the single pass: survey all, then build
    assert all(r.error is None for r in prepare_root(two, settings=SETTINGS, progress=False))
    assert sorted(reads) == sorted(2 * IDS)
    reads.clear()

    one = _copy(bags, tmp_path / "one_pass")
    results = {r.sequence_id: r for r in prepare_root(one, settings=SETTINGS, progress=False)}
    assert all(r.error is None for r in results.values())
    assert sorted(reads) == sorted((*IDS, WEAK))  # the weak one again, after the plan
    weak = results[WEAK].summary["livox"]
    assert weak.calibration_source == "dataset"
    for seq in IDS:
        assert (
            json.loads(one.survey(seq, SETTINGS).read_text())["imus"]
            == json.loads(two.survey(seq, SETTINGS).read_text())["imus"]
        )
        arrays, attrs = _walk(one, seq)
        arrays_two, attrs_two = _walk(two, seq)
        assert arrays.keys() == arrays_two.keys()
        for name, value in arrays.items():
            np.testing.assert_array_equal(value, arrays_two[name], err_msg=f"{seq}: {name}")
        assert attrs.keys() == attrs_two.keys()
        for name, value in attrs.items():
            assert np.array_equal(value, attrs_two[name]), f"{seq}: {name}"
