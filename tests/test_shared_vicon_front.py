"""The Vicon's part of the pipeline computed once per recording: the same results, less work.

``groundtruth.vicon_front`` (the Vicon re-timed, screened, its fixed fits and the remembered
``"auto"`` fits) is shared by the IMUs of a recording in prepare. What must hold (refactoring
invariants, not accuracy: the labels' accuracy is checked against the twin's truth and gtsam
elsewhere): every output of ``compute_ground_truth`` and ``SurveyedRecording`` is bit for bit
the one computed without sharing, on the realistic twin (Vicon jumps and glitches, so the
screen's candidate intervals and the IMU confirmation are exercised) in the paper and the
corrected mode; a front made from another stream or other settings is not used; and the
shared front does the Vicon fits once, not once per IMU.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest

from helmetposer_data import so3, synthetic
from helmetposer_data.bag import RecordedSequence, read_sequence
from helmetposer_data.cache import DEFAULT_IMU_TOPICS, DEFAULT_VICON_TOPIC
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth import (
    GroundTruth,
    SurveyedRecording,
    _stages,
    compute_ground_truth,
    vicon_front,
)
from helmetposer_data.layout import DatasetRoot
from tests.support.same import assert_same

CONFIGS = [GroundTruthConfig(), GroundTruthConfig(intrinsics="estimate", corrected_labels=True)]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> RecordedSequence:
    root = DatasetRoot(tmp_path_factory.mktemp("shared_front"))
    synthetic.generate_dataset(root, ["A_r"], duration_s=40.0, workers=1)
    return read_sequence(root.raw("A_r"), DEFAULT_IMU_TOPICS, DEFAULT_VICON_TOPIC)


def _assert_same_truth(a: GroundTruth, b: GroundTruth) -> None:
    for f in dataclasses.fields(a):
        if f.name != "intrinsics":  # compared through the report (to_dict)
            assert_same(getattr(a, f.name), getattr(b, f.name), f.name)


@pytest.mark.parametrize("config", CONFIGS, ids=["paper", "corrected"])
def test_a_shared_front_gives_every_output_bit_for_bit(
    recorded: RecordedSequence, config: GroundTruthConfig
) -> None:
    shared = vicon_front(recorded.vicon, config)
    assert shared is not None and shared.screen is not None
    assert shared.screen.intervals.size, "the realistic twin has Vicon jumps to screen"
    for imu in recorded.imus.values():
        alone = compute_ground_truth(imu, recorded.vicon, config)
        _assert_same_truth(
            compute_ground_truth(imu, recorded.vicon, config, vicon_front=shared), alone
        )
        surveyed = SurveyedRecording(imu, recorded.vicon, config, vicon_front=shared)
        unshared = SurveyedRecording(imu, recorded.vicon, config)
        assert surveyed.survey.calibration is not None
        assert surveyed.survey.calibration.to_dict() == unshared.survey.calibration.to_dict()
        _assert_same_truth(surveyed.ground_truth(), alone)


def test_a_front_of_another_stream_or_other_settings_is_not_used(
    recorded: RecordedSequence,
) -> None:
    config = CONFIGS[0]
    imu = next(iter(recorded.imus.values()))
    vicon = recorded.vicon
    moved = replace(vicon, p=vicon.p + np.array([0.01, 0.0, 0.0]))
    other = vicon_front(moved, config)
    expected = compute_ground_truth(imu, vicon, config)
    _assert_same_truth(compute_ground_truth(imu, vicon, config, vicon_front=other), expected)
    loose = replace(config, max_gap_s=2 * config.max_gap_s)
    front = vicon_front(vicon, loose)
    _assert_same_truth(compute_ground_truth(imu, vicon, config, vicon_front=front), expected)


def _count_fits(monkeypatch: pytest.MonkeyPatch) -> list[object]:
    """The smoothing argument of every ``fit_vicon`` call the stages make from now on."""
    calls: list[object] = []
    fit = _stages.fit_vicon

    def counting(*args: object, **kwargs: object) -> object:
        calls.append(kwargs.get("smoothing"))
        return fit(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(_stages, "fit_vicon", counting)
    return calls


def test_the_shared_front_fits_the_vicon_once_per_recording(
    recorded: RecordedSequence, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = CONFIGS[0]
    calls = _count_fits(monkeypatch)
    counts = []
    for shared in (False, True):
        calls.clear()
        front = vicon_front(recorded.vicon, config) if shared else None
        for imu in recorded.imus.values():
            compute_ground_truth(imu, recorded.vicon, config, vicon_front=front)
        counts.append(len(calls))
    n_imus = len(recorded.imus)
    # Without sharing every IMU fits the screen's and the calibration's Vicon and the fit of
    # its IMU-aided Vicon (positions and rotations aided: no "auto" fit is needed); shared,
    # the first two once and the aided fit once per IMU (it holds that IMU's measurements).
    assert counts[0] == 3 * n_imus
    assert counts[1] == 2 + n_imus


def test_the_auto_fit_is_shared_where_a_kind_is_left_unaided(
    recorded: RecordedSequence, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = replace(CONFIGS[0], vicon_aiding=(None, 2.0))  # positions at the "auto" cut-off
    calls = _count_fits(monkeypatch)
    front = vicon_front(recorded.vicon, config)
    for imu in recorded.imus.values():
        gt = compute_ground_truth(imu, recorded.vicon, config, vicon_front=front)
        assert gt.report["vicon_smoothing_hz"][1] is None  # the rotations aided
        assert gt.report["vicon_smoothing_hz"][0] is not None  # the positions' "auto"
    # Screen and calibration fits, the "auto" fit once (both IMUs confirm the same
    # intervals), the aided fit once per IMU.
    assert len(calls) == 3 + len(recorded.imus)


def test_the_fused_exponential_and_right_jacobian_are_the_separate_ones() -> None:
    rng = np.random.default_rng(3)
    scales = np.array([0.0, 1e-8, 1e-4, 5e-3, 0.5, 3.0])
    phi = rng.normal(size=(len(scales), 50, 3)) * scales[:, None, None]
    R, Jr = so3.exp_and_right_jacobian(phi)
    np.testing.assert_array_equal(R, so3.exp(phi))
    np.testing.assert_array_equal(Jr, so3.right_jacobian(phi))
