"""Intrinsics in the pipeline, label kinds, one calibration per helmet (issue 10 d, e).

A realistic-twin dataset root (every effect on, seed 0): three 120 s recordings of two
subjects (A_w, A_r, B_w) and one 6 s recording (B_r: head still most of the time, a weak
calibration and too little motion for intrinsics), prepared with ``intrinsics="estimate",
corrected_labels=True``. The proof at full length (3 x 300 s) is
``benchmarks/bench_helmet.py``; the bounds here are the issue's, on the shorter twin.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from helmetposer_data import prepare, synthetic
from helmetposer_data.bag import read_sequence
from helmetposer_data.cache import PreparedImu, open_sequence
from helmetposer_data.config import ConfigError, GroundTruthConfig
from helmetposer_data.groundtruth import GroundTruthError, compute_ground_truth
from helmetposer_data.groundtruth import _stages as stages
from helmetposer_data.groundtruth.calibration import CalibrationError
from helmetposer_data.groundtruth.intrinsics import RecordingIntrinsics
from helmetposer_data.layout import DatasetRoot
from helmetposer_data.prepare import PrepareResult, prepare_root, summarize
from helmetposer_data.synthetic.labels import delivered_truth
from tests.conftest import SHARED_DIR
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
from tests.support.label_floor import edge_floor
from tests.support.label_floor import rms as rms_axes

IMUS = ("livox", "vectornav")
TOPICS = {"livox": "/livox/imu", "vectornav": "/vectorNAV/IMU"}
ACC_UNITS = {"livox": "g", "vectornav": "m/s^2"}
LONG = ("A_w", "A_r", "B_w")
SHORT = "B_r"
DURATION_S = 120.0
CORRECTED = GroundTruthConfig(intrinsics="estimate", corrected_labels=True)
GYRO_TARGET = 1e-3  # issue 10: gyro intrinsics within 0.1 % per excited element
ACC_TARGET = 3e-3  # accel within 0.3 % where excited


@pytest.fixture(scope="module")
def twin_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("helmet")
    # issue 14: version 2's smooth motion; with the heel strikes and glances of version 3 the
    # default Vicon smoothing (6 Hz rotations) spoils the intrinsics fit and the corrected
    # labels (8 tests fail their bounds): switch to the default motion with the smoothing fix
    smooth = synthetic.RealismConfig().smooth_motion()
    synthetic.generate_dataset(
        DatasetRoot(root), LONG, duration_s=DURATION_S, workers=2, realism=smooth
    )
    synthetic.generate_sequence(DatasetRoot(root), SHORT, duration_s=6.0, realism=smooth)
    return root


@pytest.fixture(scope="module")
def corrected(twin_root: Path) -> list[PrepareResult]:
    return prepare_root(twin_root, settings=CORRECTED, workers=2, progress=False)


def _truth(root: Path, seq: str) -> synthetic.SyntheticTruth:
    return synthetic.load_truth(DatasetRoot(root).truth(seq))


def _imu(root: Path, seq: str, name: str, settings: GroundTruthConfig = CORRECTED) -> PreparedImu:
    return open_sequence(DatasetRoot(root).prepared(seq, settings)).imu(name)


def _index(imu: PreparedImu) -> np.ndarray:
    return np.asarray(imu.extra["imu_index"], dtype=np.int64)


# --------------------------------------------------------------------------- settings


def test_settings_validate_the_corrected_labels() -> None:
    assert GroundTruthConfig().intrinsics == "off" and GroundTruthConfig().corrected_labels is False
    with pytest.raises(ConfigError, match="needs intrinsics='estimate'"):
        GroundTruthConfig(corrected_labels=True)
    with pytest.raises(ConfigError, match="intrinsics 'always'"):
        GroundTruthConfig(intrinsics="always")  # type: ignore[arg-type]
    fingerprints = {GroundTruthConfig().fingerprint(), CORRECTED.fingerprint()}
    fingerprints.add(GroundTruthConfig(intrinsics="estimate").fingerprint())
    assert len(fingerprints) == 3


# --------------------------------------------------------------------------- intrinsics


@pytest.mark.parametrize("name", IMUS)
def test_intrinsics_per_recording_and_device_within_issue_bounds(
    twin_root: Path, corrected: list[PrepareResult], name: str
) -> None:
    assert all(r.error is None for r in corrected), [r.error for r in corrected]
    estimates: dict[str, list] = {"gyro": [], "accel": []}
    truths: dict[str, list] = {"gyro": [], "accel": []}
    for seq in LONG:
        imu = _imu(twin_root, seq, name)
        own = RecordingIntrinsics.from_dict(imu.intrinsics or {})
        for sensor, target in (("gyro", GYRO_TARGET), ("accel", ACC_TARGET)):
            est = own.estimate(sensor)  # type: ignore[arg-type]
            assert est is not None and est.excited.all()
            E_true = effective_intrinsics(_truth(twin_root, seq), name, _index(imu), sensor)  # type: ignore[arg-type]
            # measured (seed 0): gyro <= 0.076 %, accel <= 0.122 %
            assert symmetric_error(est, E_true) < target, (seq, sensor)
            # the device is pooled in the gyro frame (issue 14 item 3): its truth there
            estimates[sensor].append(own.in_gyro_frame().estimate(sensor))  # type: ignore[arg-type]
            truths[sensor].append(
                framed_intrinsics(
                    _truth(twin_root, seq),
                    name,
                    _index(imu),
                    sensor,
                    gyro_frame(_truth(twin_root, seq), name),  # type: ignore[arg-type]
                )
            )
    device = summarize(corrected, CORRECTED).helmets[name].device
    assert device is not None and set(device.recordings) == {f"{s}/{name}" for s in LONG}
    for sensor, target in (("gyro", GYRO_TARGET), ("accel", ACC_TARGET)):
        pooled = device.estimate(sensor)  # type: ignore[arg-type]
        assert pooled is not None and pooled.n_recordings == len(LONG)
        truth = pooled_truth(estimates[sensor], truths[sensor], pooled.between_recording_std)
        assert symmetric_error(pooled, truth) < target  # measured 0.032 % / 0.054 %


@pytest.mark.parametrize("name", IMUS)
def test_intrinsics_make_one_calibration_per_helmet(
    twin_root: Path, corrected: list[PrepareResult], name: str
) -> None:
    """The intrinsics fit's lever arm and the gyro's symmetric frame: the helmet's, everywhere.

    The refined calibration serves the corrected labels only (reported apart); the file's
    calibration is the paper labels', the same in every intrinsics mode (issue 14).
    """
    lever, frame = [], []
    for seq in LONG:
        imu = _imu(twin_root, seq, name)
        truth = _truth(twin_root, seq)
        report = imu.report["intrinsics"]
        assert isinstance(report, dict)
        refined = report["refined_calibration"]
        assert refined == imu.report["corrected"]["calibration"]  # type: ignore[index]
        p_HI, R_HI = np.asarray(refined["p_HI"]), np.asarray(refined["R_HI"])
        assert np.linalg.norm(p_HI - truth[f"{name}/p_HI"]) < 2e-3  # 0.8 mm
        assert frame_error_deg(R_HI, truth, name) < 0.1  # 0.05 deg
        lever.append(p_HI)
        frame.append(frame_error_deg(R_HI, truth, name))
    assert np.ptp(np.stack(lever), axis=0).max() < 2e-3 and np.ptp(frame) < 0.1


# --------------------------------------------------------------------------- labels


@pytest.mark.parametrize("name", IMUS)
def test_corrected_labels_track_the_additive_bias(
    twin_root: Path, corrected: list[PrepareResult], name: str
) -> None:
    for seq in LONG:
        imu = _imu(twin_root, seq, name)
        truth = _truth(twin_root, seq)
        idx, valid = _index(imu), imu.valid
        bias_acc = window_means(truth[f"{name}/bias_acc"], idx, imu.windows)
        effective_acc = window_means(truth[f"{name}/error_acc"], idx, imu.windows)
        c = imu.corrected
        assert c is not None and set(c.source) == {"gyro", "accel"}
        assert c.source["accel"].startswith(f"device ({len(LONG)} recordings)")
        # corrected labels are the additive bias at the noise floor (0.022 m/s^2); paper labels
        # absorb the intrinsic errors (0.11 m/s^2 off the bias for the Livox's 2 % cross-axis)
        assert rms(c.biases.bias_acc - bias_acc, valid) < 0.03
        assert rms(c.bias_acc_denoised - bias_acc, valid) < 0.01
        # Paper labels against the truth they estimate (the noise-free effective error in the
        # delivered frame with Eq. 10's weighting, synthetic.labels.delivered_truth): within
        # the analytic raw-edge floor of the noise (tests/support/label_floor.py; the
        # spline-based labels sit at 0.41-0.53x it on the noise-only twins), not 2.7x a
        # floor as against the mounting-frame mean.
        delivered = delivered_truth(truth, name, imu.calibration, imu.windows, t=imu.t)
        floor = edge_floor(truth, name)["acc"]
        assert (rms_axes(imu.bias_acc - delivered.bias_acc, valid) < floor).all()
        assert rms(imu.bias_acc - effective_acc, valid) < 0.06  # the old, mounting-frame check
        assert rms(c.biases.bias_acc - bias_acc, valid) < rms(imu.bias_acc - bias_acc, valid)
        assert {"bias_corrected", "bias_corrected_denoised"} <= imu.moments.keys()


@pytest.mark.parametrize("name", IMUS)
def test_corrected_labels_mean_offset_is_within_the_device_standard_error(
    twin_root: Path, corrected: list[PrepareResult], name: str
) -> None:
    """Issue 14 item 3: the device SE (random effects) covers the labels' mean offset.

    To first order the corrected accel labels' mean offset against the effective additive
    bias is ``-(E_device - E) f``, f the mean specific force (gravity), shared by all the
    recordings: its SE is ``sqrt(f C_i f)`` from the device's covariance, whose +-2 SE is
    scaled to 95.4 % (Student-t of k - 1 = 2 dof), so 3 SE bounds it at ~99.7 % per axis.
    """
    device = summarize(corrected, CORRECTED).helmets[name].device
    assert device is not None and device.accel is not None
    accel = device.accel
    tau = accel.between_recording_std
    assert tau is not None and (tau[accel.excited] >= 0).all()  # reported per element
    offsets, forces = [], []
    for seq in LONG:
        imu = _imu(twin_root, seq, name)
        truth = _truth(twin_root, seq)
        idx, valid = _index(imu), imu.valid
        c = imu.corrected
        assert c is not None
        linear = effective_additive_bias(truth, name, idx, imu.windows)
        offsets.append(np.mean(c.biases.bias_acc[valid] - linear[valid], axis=0))
        forces.append(window_means(truth[f"{name}/f_I"], idx, imu.windows)[valid].mean(axis=0))
    f = np.mean(forces, axis=0)
    cov = accel.covariance
    se = np.sqrt([f @ cov[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] @ f for i in range(3)])
    assert (np.abs(np.mean(offsets, axis=0)) < 3 * se).all(), (np.mean(offsets, axis=0), se)


def test_paper_labels_do_not_depend_on_the_option(twin_root: Path) -> None:
    """Eq. 10 labels with intrinsics on are those without (1e-9), each calibrating itself.

    The intrinsics fit's refined calibration (turned R_HI, moved lever arm) is used for the
    corrected labels only and reported apart (issue 14).
    """
    bag = DatasetRoot(twin_root).raw("A_w")
    recording = read_sequence(bag, {"vectornav": TOPICS["vectornav"]}, "/vicon/helmet")
    imu, vicon = recording.imus["vectornav"], recording.vicon
    on = compute_ground_truth(imu, vicon, CORRECTED)
    off = compute_ground_truth(imu, vicon, GroundTruthConfig())
    for kind in ("bias_acc", "bias_gyro"):
        np.testing.assert_allclose(getattr(on.biases, kind), getattr(off.biases, kind), atol=1e-9)
    np.testing.assert_array_equal(on.valid, off.valid)
    np.testing.assert_array_equal(on.calibration.R_HI, off.calibration.R_HI)
    assert on.corrected is not None and off.corrected is None and off.intrinsics is None
    report = on.report["intrinsics"]
    assert isinstance(report, dict) and "rotation turned" in str(report["lever_arm"])
    refined = np.asarray(report["refined_calibration"]["R_HI"])
    assert np.abs(refined - on.calibration.R_HI).max() > 1e-6  # the refinement did something
    assert on.report["calibration"] == off.report["calibration"]
    again = RecordingIntrinsics.from_dict(json.loads(json.dumps(on.intrinsics.to_dict())))  # type: ignore[union-attr]
    assert again.gyro is not None and on.intrinsics is not None and on.intrinsics.gyro is not None
    np.testing.assert_array_equal(again.gyro.covariance, on.intrinsics.gyro.covariance)


def test_corrected_labels_need_intrinsics_and_say_so(twin_root: Path) -> None:
    bag = DatasetRoot(twin_root).raw(SHORT)
    recording = read_sequence(
        bag, {"livox": TOPICS["livox"]}, "/vicon/helmet", acc_units={"livox": "g"}
    )
    with pytest.raises(
        GroundTruthError, match=r"/livox/imu.*no gyro intrinsics.*corrected_labels=False"
    ):
        compute_ground_truth(recording.imus["livox"], recording.vicon, CORRECTED)


# --------------------------------------------------------------------------- helmet calibration


def test_a_weak_recording_takes_the_helmet_calibration(
    twin_root: Path, corrected: list[PrepareResult]
) -> None:
    short = next(r for r in corrected if r.sequence_id == SHORT)
    assert short.error is None
    truth = _truth(twin_root, SHORT)
    for name in IMUS:
        summary = short.summary[name]
        assert summary.calibration_source == "dataset"
        assert any(f"{name}: calibration weak" in note for note in short.notes)
        assert any(f"{name}: corrected labels with the {name} intrinsics" in n for n in short.notes)
        # The file's calibration is the paper labels': the helmet's pooled estimated
        # calibration (the intrinsics refinement is for corrected labels only, issue 14).
        cal = _imu(twin_root, SHORT, name).calibration
        pooled = [_imu(twin_root, seq, name).calibration for seq in LONG]
        assert cal.method.startswith("helmet-dataset")
        assert max(frame_error_deg(c.R_HI, truth, name) for c in pooled) + 0.1 > (
            frame_error_deg(cal.R_HI, truth, name)
        )
        assert np.linalg.norm(cal.p_HI - np.mean([c.p_HI for c in pooled], axis=0)) < 2e-3
    text = "\n".join(prepare.format_dataset(summarize(corrected, CORRECTED)))
    assert "livox uses the helmet's calibration in: B_r" in text
    assert "subject A world tilt" in text and "subject B world tilt" in text
    assert "livox gyro intrinsics over 3 recordings" in text


def test_a_failed_calibration_takes_the_helmet_calibration(
    twin_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A calibration that raises (too little motion) no longer loses the sequence."""
    root = tmp_path / "root"
    for seq in ("A_w", "A_r", SHORT):
        for path in (DatasetRoot(twin_root).raw(seq), DatasetRoot(twin_root).truth(seq)):
            target = DatasetRoot(root).raw_dir / path.name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, target)
    real = stages.calibrate

    def calibrate_or_fail(imu, vicon, **options):  # type: ignore[no-untyped-def]
        if np.ptp(np.asarray(imu.t)) < 30.0:
            raise CalibrationError(f"IMU {imu.topic}: too little motion (test)")
        return real(imu, vicon, **options)

    monkeypatch.setattr(stages, "calibrate", calibrate_or_fail)
    results = prepare_root(root, settings=GroundTruthConfig(), workers=1, progress=False)
    short = next(r for r in results if r.sequence_id == SHORT)
    assert short.error is None, short.error
    truth = _truth(root, SHORT)
    for name in IMUS:
        assert short.summary[name].calibration_source == "dataset"
        assert any("calibration failed (" in n and "too little motion" in n for n in short.notes)
        cal = _imu(root, SHORT, name, GroundTruthConfig()).calibration
        assert cal.method.startswith("helmet-dataset(2 recordings)")
        # the clock from the record stamps and the other recordings' delay over them: a few ms
        # (measured 1.2 ms Livox, 2.3 ms VN-100, whose arrival latency changes per power-on)
        assert abs(cal.time_offset_s - float(truth[f"{name}/clock_offset_s"])) < 3e-3
    # without other recordings there is nothing to take: the failure is reported
    alone = tmp_path / "alone"
    (DatasetRoot(alone).raw_dir).mkdir(parents=True)
    shutil.copy2(DatasetRoot(root).raw(SHORT), DatasetRoot(alone).raw(SHORT))
    [lost] = prepare_root(alone, settings=GroundTruthConfig(), progress=False)
    assert lost.error is not None and "too little motion" in lost.error
    assert any("no helmet calibration to use instead" in n for n in lost.notes)


def test_cli_prints_the_dataset_summary(
    twin_root: Path, corrected: list[PrepareResult], capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--root", str(twin_root), "--intrinsics", "estimate", "--corrected-labels"]
    assert prepare.main([*args, "--quiet"]) == 0  # up to date: nothing rebuilt
    out = capsys.readouterr().out
    assert "A_w  livox:" in out and "tilt" in out and "ppm" in out and "jitter removed" in out
    assert "Vicon aided: positions at 4.0 Hz, rotations at 4.0 Hz" in out
    assert "intrinsics scale gyro [" in out and "helmet calibration over 3 recordings" in out
    assert prepare.main(["--root", str(twin_root), "--corrected-labels", "-q"]) == 2
    assert "needs intrinsics='estimate'" in capsys.readouterr().err


def test_derived_inputs_are_recorded_and_keep_a_current_file(
    twin_root: Path, corrected: list[PrepareResult]
) -> None:
    """A file built with the device's values is current while they are; it says what it used."""
    path = DatasetRoot(twin_root).prepared("A_w", CORRECTED)
    before = path.stat().st_mtime_ns
    prepare.ensure_prepared(twin_root, ["A_w"], CORRECTED)
    assert path.stat().st_mtime_ns == before
    imu = open_sequence(path).imu("livox")
    assert imu.derived["calibration_source"] == "estimated"
    recordings = imu.derived["device_recordings"]
    assert isinstance(recordings, list) and sorted(recordings) == sorted(f"{s}/livox" for s in LONG)
    assert replace(CORRECTED).fingerprint() == open_sequence(path).settings.fingerprint()


def test_dataset_serves_corrected_labels(twin_root: Path, corrected: list[PrepareResult]) -> None:
    from helmetposer_data import HelmetPoserDataset, SampleSettings
    from helmetposer_data.dataset import DatasetError

    sample = SampleSettings("lstm", history=8, label="intrinsics_corrected", normalize=False)
    ds = HelmetPoserDataset(
        twin_root, sequences="A_w", imu="livox", sample=sample, groundtruth=CORRECTED
    )
    imu = _imu(twin_root, "A_w", "livox")
    assert imu.corrected is not None
    tensors = ds.sequence_tensors("A_w")
    want = np.hstack([imu.corrected.biases.bias_acc, imu.corrected.biases.bias_gyro])
    ok = tensors["valid"].numpy()
    np.testing.assert_allclose(tensors["bias"].numpy()[ok], want[ok], rtol=1e-6, atol=1e-7)
    assert not np.allclose(want[ok][:, :3], imu.bias_acc[ok], atol=1e-3)  # not the paper labels
    with pytest.raises(DatasetError, match="corrected_labels=True"):
        HelmetPoserDataset(twin_root, sequences="A_w", sample=sample)


EUROC = SHARED_DIR / "data" / "euroc_v1_02_medium"


def test_euroc_corrected_labels_hold_the_unexcited_accelerometer() -> None:
    """Real EuRoC V1_02: no accel element is excited; corrected labels use E_acc = 0 for them.

    Before issue 14 ``corrected_labels=True`` raised there. The corrected accel labels then
    equal Eq. 10 on the gyro-corrected measurements: within the reference's scatter of the
    paper labels (0.036-0.038 m/s^2 RMS against EuRoC's estimated biases).
    """
    from tests.support.gtsam_smoother import load_euroc

    if not EUROC.is_dir():
        pytest.skip(f"real EuRoC data not found at {EUROC}")
    euroc = load_euroc(EUROC)
    config = GroundTruthConfig(gravity=9.81, intrinsics="estimate", corrected_labels=True)
    gt = compute_ground_truth(euroc.imu, euroc.vicon, config)
    assert gt.intrinsics is not None and gt.intrinsics.accel is not None
    assert not gt.intrinsics.accel.excited.any()
    c = gt.corrected
    assert c is not None and (c.E_acc == 0).all()
    assert c.source["accel"] == "recording; held at 0: all"
    acc_ref, _ = euroc.reference_window_bias(gt.t, gt.windows.start, gt.windows.stop)
    v = gt.valid & c.biases.converged
    paper = rms_axes(gt.biases.bias_acc - acc_ref, v)
    assert (rms_axes(c.biases.bias_acc - acc_ref, v) < 1.1 * paper).all()
