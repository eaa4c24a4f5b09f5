"""HelmetPoserDataset: sample format, values against the files, splits, stats, frames, workers."""

from __future__ import annotations

import itertools
import pickle
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from helmetposer_data import download, splits
from helmetposer_data.cache import open_sequence
from helmetposer_data.causal import causal_timescale, causal_track
from helmetposer_data.config import ConfigError, GroundTruthConfig, SampleSettings
from helmetposer_data.dataset import DatasetError, HelmetPoserDataset, NormalizationStats
from helmetposer_data.download import DownloadSummary
from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.layout import DatasetRoot
from helmetposer_data.prepare import PrepareError
from helmetposer_data.registry import RegistryError
from helmetposer_data.splits import SplitError
from tests.support.fixtures import PROTOCOL, build_root, copy_root, prepared, raw

LSTM8 = SampleSettings("lstm", history=8)


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root with raw/{A_w,B_r,D_w}.bag and the default slot (read-only use)."""
    return build_root(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def train(synthetic_root: Path) -> HelmetPoserDataset:
    return HelmetPoserDataset(synthetic_root, "train", protocol=PROTOCOL, sample=LSTM8)


def _imu(root: Path, seq_id: str, name: str = "livox"):
    return open_sequence(prepared(root, seq_id)).imu(name)


def _samples_covered_by_valid_windows(imu) -> np.ndarray:
    covered = np.zeros(imu.t.shape[0], bool)
    for k in np.flatnonzero(imu.valid):
        covered[imu.windows.start[k] : imu.windows.stop[k] + 1] = True
    return covered


def _block(rotation: np.ndarray) -> np.ndarray:
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = rotation
    return out


def _reference_stats(
    root: Path, ids: list[str], imu_name: str, frame: str = "imu"
) -> tuple[np.ndarray, ...]:
    """Mean/std of IMU samples in valid windows and of the labels, straight from the files."""
    samples, labels = [], []
    for seq_id in ids:
        imu = _imu(root, seq_id, imu_name)
        rot = _block(imu.calibration.R_HI) if frame == "helmet" else np.eye(6)
        covered = _samples_covered_by_valid_windows(imu)
        samples.append(np.hstack([imu.acc, imu.gyro])[covered] @ rot.T)
        labels.append(np.hstack([imu.bias_acc, imu.bias_gyro])[imu.valid] @ rot.T)
    x, b = np.vstack(samples), np.vstack(labels)
    return x.mean(0), x.std(0), b.mean(0), b.std(0)


def _run_starts(valid: np.ndarray) -> set[int]:
    """First window of every run of valid windows."""
    return {k for k in np.flatnonzero(valid) if k == 0 or not valid[k - 1]}


# --------------------------------------------------------------------------- format


def test_history_sample_shapes_and_dtypes(train: HelmetPoserDataset) -> None:
    assert len(train) > 0
    x, y = train[0]
    T, w = 8, 10
    assert x["imu"].shape == (T, w, 6) and x["imu"].dtype == torch.float32
    assert x["prev_bias"].shape == (T, 6) and x["prev_bias"].dtype == torch.float32
    assert x["window_index"].shape == (T,) and x["window_index"].dtype == torch.int64
    assert x["t"].shape == (T,) and x["t"].dtype == torch.float64
    assert x["valid"].shape == (T,) and x["valid"].dtype == torch.bool and bool(x["valid"].all())
    assert y.shape == (T, 6) and y.dtype == torch.float32
    gyro_only = SampleSettings("lstm", history=8, target="gyro")
    gyro = HelmetPoserDataset(
        train.root, "train", protocol=PROTOCOL, sample=gyro_only, stats=train.stats
    )
    assert torch.equal(gyro[0][1], y[:, 3:])
    acc_only = SampleSettings("lstm", history=8, target="acc")
    assert HelmetPoserDataset(train.root, sequences="A_w", sample=acc_only)[0][1].shape == (T, 3)


@pytest.mark.filterwarnings("ignore:HelmetPoserDataset. no lstm sample")
def test_defaults_follow_the_paper(synthetic_root: Path) -> None:
    lstm = HelmetPoserDataset(synthetic_root, sequences="A_w")
    assert lstm.sample == SampleSettings("lstm")
    assert lstm.groundtruth == GroundTruthConfig() == lstm.settings
    with pytest.warns(DeprecationWarning, match="groundtruth="):
        old = HelmetPoserDataset(synthetic_root, sequences="A_w", settings=GroundTruthConfig())
    assert old.groundtruth == GroundTruthConfig()
    s = lstm.sample
    assert (s.resolved_history, s.resolved_stride, s.input_samples) == (32, 16, 10)
    assert isinstance(lstm.root, DatasetRoot) and lstm.root.path == synthetic_root
    with pytest.warns(UserWarning, match="no transformer sample: no run of 101 valid windows"):
        transformer = HelmetPoserDataset(synthetic_root, sequences="A_w", sample="transformer")
    t = transformer.sample
    assert (t.resolved_history, t.resolved_stride, len(transformer)) == (100, 100, 0)
    short = HelmetPoserDataset(
        synthetic_root, sequences="A_w", sample=SampleSettings("transformer", history=10)
    )
    assert short.sample.resolved_stride == 10
    starts = [short.locate(i)[1] for i in range(len(short))]
    steps = short.sequence_tensors("A_w")["prev_valid"].numpy()
    run_end = {k: k + int(np.argmin(np.append(steps[k:], False))) for k in starts}
    for a, b in itertools.pairwise(starts):
        # no overlap, except the last history of a run, which ends on the run's last window
        assert b - a >= 10 or b + 10 == run_end[b], (a, b, run_end[b])


def test_window_sample_shapes_and_values(synthetic_root: Path) -> None:
    ds = HelmetPoserDataset(
        synthetic_root, sequences="D_w", sample="preintegration", imu="vectornav"
    )
    seq = _imu(synthetic_root, "D_w", "vectornav")
    assert len(ds) == int(seq.valid.sum())
    x, y = ds[5]
    k = int(x["window_index"])
    n = GroundTruthConfig().window_intervals
    assert x["acc"].shape == (n + 1, 3) and x["acc"].dtype == torch.float64
    assert x["gyro"].shape == (n + 1, 3) and x["t"].shape == (n + 1,)
    assert x["alpha_gt"].shape == (3,) and x["gamma_gt_wxyz"].shape == (4,)
    start, stop = seq.windows.start[k], seq.windows.stop[k]
    np.testing.assert_array_equal(x["acc"].numpy(), seq.acc[start : stop + 1])
    np.testing.assert_array_equal(x["t"].numpy(), seq.t[start : stop + 1])
    np.testing.assert_array_equal(x["beta_gt"].numpy(), seq.beta_gt[k])
    np.testing.assert_allclose(y.numpy(), np.hstack([seq.bias_acc[k], seq.bias_gyro[k]]), rtol=1e-6)
    assert y.dtype == torch.float32 and seq.valid[k]


def test_window_sample_preintegration_terms(synthetic_root: Path) -> None:
    from helmetposer_data.groundtruth.preintegration import make_windows, preintegrate

    ds = HelmetPoserDataset(synthetic_root, sequences="D_w", sample="preintegration")
    x, _ = ds[3]
    t, acc, gyro = (x[k].numpy() for k in ("t", "acc", "gyro"))
    one = make_windows(t, window_intervals=len(t) - 1)
    scheme = ds.groundtruth.scheme
    again = preintegrate(t, acc, gyro, one, scheme=scheme)
    np.testing.assert_allclose(x["preint_alpha"].numpy(), again.alpha[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(x["preint_J_beta_ba"].numpy(), again.J_beta_ba[0], atol=1e-14)
    # the Jacobians correct the terms to first order in the bias (Eq. 10)
    ba, bg = np.array([0.02, -0.01, 0.03]), np.array([1e-3, -2e-3, 5e-4])
    biased = preintegrate(t, acc, gyro, one, bias_acc=ba, bias_gyro=bg, scheme=scheme)
    first_order = (
        x["preint_alpha"].numpy()
        + x["preint_J_alpha_ba"].numpy() @ ba
        + x["preint_J_alpha_bg"].numpy() @ bg
    )
    correction = np.linalg.norm(biased.alpha[0] - x["preint_alpha"].numpy())
    assert correction > 1e-3  # the bias moves alpha by millimetres ...
    assert np.linalg.norm(first_order - biased.alpha[0]) < 0.01 * correction  # ... to 1st order
    assert x["preint_gamma_wxyz"].shape == (4,) and x["preint_J_gamma_bg"].shape == (3, 3)


# --------------------------------------------------------------------------- values


@pytest.mark.parametrize("label", ["per_window", "denoised_track"])
def test_history_values_are_the_file_arrays(synthetic_root: Path, label: str) -> None:
    sample = SampleSettings("lstm", history=8, label=label)  # type: ignore[arg-type]
    ds = HelmetPoserDataset(synthetic_root, "train", protocol=PROTOCOL, sample=sample)
    s = ds.stats
    assert s is not None
    for i in (0, len(ds) // 2, len(ds) - 1):
        seq_id, k0 = ds.locate(i)
        imu = _imu(synthetic_root, seq_id)
        window_labels = np.hstack([imu.bias_acc, imu.bias_gyro])
        if label == "per_window":
            lab = prev_source = window_labels
        else:
            lab = np.hstack([imu.bias_acc_denoised, imu.bias_gyro_denoised])
            # issue 10 f: the previous bias is the causal track of the Eq. 10 labels, never
            # the two-sided denoised track (which contains the target and the future)
            timescale = causal_timescale(ds.groundtruth.denoise_timescale_s)
            prev_source = causal_track(
                imu.windows.t1, window_labels, imu.valid, timescale_s=timescale
            ).estimate
        samples = np.hstack([imu.acc, imu.gyro])
        x, y = ds[i]
        for j, k in enumerate(x["window_index"].tolist()):
            assert k == k0 + j and imu.valid[k]
            stop = imu.windows.stop[k]
            raw_samples = samples[stop - 9 : stop + 1]
            np.testing.assert_allclose(
                x["imu"][j].numpy(), (raw_samples - s.imu_mean) / s.imu_std, rtol=1e-5, atol=1e-5
            )
            np.testing.assert_allclose(y[j].numpy(), lab[k], rtol=1e-6, atol=1e-9)
            assert x["t"][j].item() == imu.windows.t1[k]
            # issue 11: every step's previous bias is the real label of the window before it
            assert k >= 1 and imu.valid[k - 1]
            np.testing.assert_allclose(
                x["prev_bias"][j].numpy(),
                (prev_source[k - 1] - s.bias_mean) / s.bias_std,
                rtol=1e-5,
                atol=1e-5,
            )


def test_normalize_false_gives_physical_units(synthetic_root: Path) -> None:
    physical = SampleSettings("lstm", history=8, normalize=False)
    ds = HelmetPoserDataset(synthetic_root, sequences="A_w", sample=physical)
    _, k0 = ds.locate(0)
    imu = _imu(synthetic_root, "A_w")
    stop = imu.windows.stop[k0]
    expected = np.hstack([imu.acc, imu.gyro])[stop - 9 : stop + 1]
    np.testing.assert_allclose(ds[0][0]["imu"][0].numpy(), expected, rtol=1e-6)
    lab = np.hstack([imu.bias_acc, imu.bias_gyro])
    np.testing.assert_allclose(ds[0][0]["prev_bias"][0].numpy(), lab[k0 - 1], rtol=1e-6)


def test_histories_never_contain_an_invalid_window(train: HelmetPoserDataset) -> None:
    total_invalid = 0
    for seq_id in train.sequence_ids:
        valid = _imu(train.root.path, seq_id).valid
        total_invalid += int((~valid).sum())
        starts = [k for i in range(len(train)) for s, k in [train.locate(i)] if s == seq_id]
        covered = np.zeros(valid.shape[0], bool)
        for k in starts:
            assert valid[k - 1 : k + 8].all()  # the steps and the window before the first
            covered[k : k + 8] = True
        # the first window of a run only supplies prev_bias: never a step (issue 11) ...
        assert not covered[list(_run_starts(valid))].any()
        # ... and every other valid window of a run longer than the history is in a sample
        runs = np.split(np.arange(valid.size), np.flatnonzero(np.diff(valid.astype(int))) + 1)
        for run in runs:
            if valid[run[0]] and run.size > 8:
                assert covered[run[1:]].all()
    assert total_invalid > 0, "the synthetic sequences should contain Vicon dropouts"
    assert train.n_invalid_windows == total_invalid
    assert f"{total_invalid} invalid (excluded)" in repr(train)


def test_no_step_gets_a_made_up_previous_bias(synthetic_root: Path) -> None:
    """Issue 11: no zeros before window 0, no label from before a gap."""
    physical = SampleSettings("lstm", history=4, stride=1, normalize=False)
    ds = HelmetPoserDataset(synthetic_root, sequences=["A_w", "B_r", "D_w"], sample=physical)
    starts = {ds.locate(i) for i in range(len(ds))}
    for i in range(len(ds)):
        seq_id, k0 = ds.locate(i)
        x, _ = ds[i]
        assert k0 >= 1
        assert not (x["prev_bias"] == 0).all(dim=-1).any()
        tensors = ds.sequence_tensors(seq_id)
        ks = x["window_index"]
        assert tensors["prev_valid"][ks].all() and tensors["valid"][ks - 1].all()
        torch.testing.assert_close(x["prev_bias"], tensors["bias"][ks - 1])
    for seq_id in ds.sequence_ids:
        valid = ds.sequence_tensors(seq_id)["valid"].numpy()
        for first in _run_starts(valid):
            assert (seq_id, first) not in starts  # the run's first window only gives prev_bias
            if valid[first : first + 5].all():
                assert (seq_id, first + 1) in starts  # histories start at the second window
    assert ds.n_unused_windows >= len(ds.sequence_ids)  # at least each first window


def test_sequence_tensors_are_in_window_order(train: HelmetPoserDataset) -> None:
    seq_id, k0 = train.locate(3)
    tensors = train.sequence_tensors(seq_id)
    seq = train.sequence(seq_id).imu("livox")
    K = seq.n_windows
    assert tensors["imu"].shape == (K, 10, 6) and tensors["prev_bias"].shape == (K, 6)
    assert tensors["bias"].shape == (K, 6) and tensors["valid"].shape == (K,)
    np.testing.assert_array_equal(tensors["valid"].numpy(), seq.valid)
    prev_valid = seq.valid & np.concatenate([[False], seq.valid[:-1]])
    np.testing.assert_array_equal(tensors["prev_valid"].numpy(), prev_valid)
    np.testing.assert_array_equal(tensors["R_HI"].numpy(), seq.calibration.R_HI)
    x, y = train[3]
    assert torch.equal(tensors["imu"][k0 : k0 + 8], x["imu"])
    assert torch.equal(tensors["bias"][k0 : k0 + 8], y)
    with pytest.raises(DatasetError, match="not in this dataset"):
        train.sequence("D_w")


def test_transforms_receive_copies(synthetic_root: Path) -> None:
    def add_one_in_place(x: dict) -> dict:
        x["imu"].add_(1.0)
        return x

    plain = HelmetPoserDataset(synthetic_root, sequences="A_w", sample=LSTM8)
    shifted = HelmetPoserDataset(
        synthetic_root,
        sequences="A_w",
        sample=LSTM8,
        transform=add_one_in_place,
        target_transform=lambda y: 2 * y,
    )
    first, again = shifted[0], shifted[0]
    assert torch.allclose(first[0]["imu"], plain[0][0]["imu"] + 1.0)
    assert torch.equal(first[0]["imu"], again[0]["imu"])  # the dataset itself is unchanged
    assert torch.equal(first[1], 2 * plain[0][1])
    assert "Transform:" in repr(shifted)
    with pytest.raises(IndexError, match="out of range"):
        plain[len(plain)]


# --------------------------------------------------------------------------- input windows


def test_all_and_pooled_input_windows(synthetic_root: Path) -> None:
    n = GroundTruthConfig().window_intervals
    imu = _imu(synthetic_root, "A_w")
    samples = np.hstack([imu.acc, imu.gyro])
    every = HelmetPoserDataset(
        synthetic_root,
        sequences="A_w",
        sample=SampleSettings("lstm", history=8, input_window="all", normalize=False),
    )
    pooled = HelmetPoserDataset(
        synthetic_root,
        sequences="A_w",
        sample=SampleSettings("lstm", history=8, input_window="pooled", normalize=False),
    )
    x_all, _ = every[2]
    x_pool, _ = pooled[2]
    assert x_all["imu"].shape == (8, n + 1, 6) and x_pool["imu"].shape == (8, 10, 6)
    for j, k in enumerate(x_all["window_index"].tolist()):
        start, stop = imu.windows.start[k], imu.windows.stop[k]
        np.testing.assert_allclose(x_all["imu"][j].numpy(), samples[start : stop + 1], rtol=1e-6)
        direct = samples[start + 1 : stop + 1].reshape(10, n // 10, 6).mean(axis=1)
        np.testing.assert_allclose(x_pool["imu"][j].numpy(), direct, rtol=1e-5, atol=1e-6)
    assert "input all 101 samples" in repr(every) and "input pooled 10 samples" in repr(pooled)


# --------------------------------------------------------------------------- frames


def test_helmet_frame_rotates_back_to_the_imu_frame(synthetic_root: Path) -> None:
    kw = {"sequences": ["A_w", "B_r"], "imu": "vectornav"}
    imu_frame = HelmetPoserDataset(
        synthetic_root, **kw, sample=SampleSettings("lstm", history=8, normalize=False)
    )
    helmet = HelmetPoserDataset(
        synthetic_root,
        **kw,
        sample=SampleSettings("lstm", history=8, normalize=False, frame="helmet"),
    )
    assert len(helmet) == len(imu_frame) > 0
    for i in (0, len(helmet) - 1):
        seq_id, _ = helmet.locate(i)
        R = torch.as_tensor(_imu(synthetic_root, seq_id, "vectornav").calibration.R_HI)
        (xh, yh), (xi, yi) = helmet[i], imu_frame[i]
        back = torch.cat([xh["imu"][..., :3].double() @ R, xh["imu"][..., 3:].double() @ R], -1)
        torch.testing.assert_close(back.float(), xi["imu"], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(helmet.to_imu_frame(seq_id, yh), yi, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(
            helmet.to_imu_frame(seq_id, xh["prev_bias"]), xi["prev_bias"], rtol=1e-5, atol=1e-6
        )
        gyro_back = helmet.to_imu_frame(seq_id, yh[:, 3:].numpy())
        np.testing.assert_allclose(gyro_back, yi[:, 3:].numpy(), rtol=1e-5, atol=1e-6)
        assert not torch.allclose(xh["imu"], xi["imu"])  # a real rotation
    y_imu = imu_frame[0][1]
    assert imu_frame.to_imu_frame("A_w", y_imu) is y_imu  # the imu frame: unchanged


def test_helmet_frame_statistics_are_computed_in_that_frame(synthetic_root: Path) -> None:
    helmet = HelmetPoserDataset(
        synthetic_root, "train", protocol=PROTOCOL, sample=SampleSettings("lstm", frame="helmet")
    )
    stats = helmet.stats
    assert stats is not None and stats.frame == "helmet" and "helmet frame" in stats.source
    ref = _reference_stats(synthetic_root, ["A_w", "B_r"], "livox", frame="helmet")
    for value, expected in zip(
        (stats.imu_mean, stats.imu_std, stats.bias_mean, stats.bias_std), ref, strict=True
    ):
        np.testing.assert_allclose(value, expected, rtol=1e-9, atol=1e-12)
    with pytest.raises(DatasetError, match="'helmet' frame but this dataset's samples are in"):
        HelmetPoserDataset(synthetic_root, sequences="D_w", stats=stats)


# --------------------------------------------------------------------------- splits and stats


def test_statistics_come_from_the_training_split_only(
    synthetic_root: Path, train: HelmetPoserDataset
) -> None:
    imu_mean, imu_std, bias_mean, bias_std = _reference_stats(
        synthetic_root, ["A_w", "B_r"], "livox"
    )
    assert train.stats is not None
    np.testing.assert_allclose(train.stats.imu_mean, imu_mean, rtol=1e-10)
    np.testing.assert_allclose(train.stats.imu_std, imu_std, rtol=1e-10)
    np.testing.assert_allclose(train.stats.bias_mean, bias_mean, rtol=1e-10)
    np.testing.assert_allclose(train.stats.bias_std, bias_std, rtol=1e-10)
    test = HelmetPoserDataset(synthetic_root, "test", protocol=PROTOCOL, sample=LSTM8)
    assert test.sequence_ids == ["D_w"] and test.stats == train.stats
    assert "training split" in repr(test)
    own = _reference_stats(synthetic_root, ["D_w"], "livox")
    assert not np.allclose(own[0], train.stats.imu_mean)
    assert NormalizationStats.from_dict(train.stats.to_dict()) == train.stats


def test_bias_normalisation_round_trips_numpy_and_torch(train: HelmetPoserDataset) -> None:
    stats = train.stats
    assert stats is not None
    b = np.array([[0.1, -0.2, 0.3, 1e-3, -2e-3, 3e-3]])
    z = stats.normalize_bias(b)
    np.testing.assert_allclose(z, (b - stats.bias_mean) / stats.bias_std)
    np.testing.assert_allclose(stats.denormalize_bias(z), b)
    gyro = torch.tensor(b[:, 3:], dtype=torch.float32)
    z_gyro = stats.normalize_bias(gyro, target="gyro")
    assert isinstance(z_gyro, torch.Tensor) and z_gyro.dtype == torch.float32
    np.testing.assert_allclose(z_gyro.numpy(), z[:, 3:], rtol=1e-5)
    torch.testing.assert_close(stats.denormalize_bias(z_gyro, target="gyro"), gyro)


def test_cross_imu_test_split_reads_vectornav_with_livox_statistics(
    synthetic_root: Path, train: HelmetPoserDataset
) -> None:
    protocol = splits.Protocol(
        "mine", ("A_w", "B_r"), ("D_w",), ("D_w",), "livox", "vectornav", "vectornav"
    )
    test = HelmetPoserDataset(synthetic_root, "test", protocol=protocol, sample=LSTM8)
    assert test.imu == "vectornav" and test.stats == train.stats
    livox = HelmetPoserDataset(synthetic_root, "test", protocol=protocol, imu="livox", sample=LSTM8)
    assert livox.imu == "livox"


def test_selection_filters_combine_with_the_split(synthetic_root: Path) -> None:
    ds = HelmetPoserDataset(synthetic_root, "train", protocol=PROTOCOL, motions="run", sample=LSTM8)
    assert ds.sequence_ids == ["B_r"]
    both = HelmetPoserDataset(synthetic_root, subjects="A,D", motions="w", sample=LSTM8)
    assert both.sequence_ids == ["A_w", "D_w"]
    with pytest.raises(DatasetError, match="has no sequence among"):
        HelmetPoserDataset(synthetic_root, "test", protocol=PROTOCOL, subjects="A")


# --------------------------------------------------------------------------- workers


def test_dataloader_with_two_workers_equals_one_process(train: HelmetPoserDataset) -> None:
    single = list(DataLoader(train, batch_size=4, num_workers=0))
    multi = list(DataLoader(train, batch_size=4, num_workers=2))
    assert len(single) == len(multi) > 1
    for (xa, ya), (xb, yb) in zip(single, multi, strict=True):
        assert torch.equal(ya, yb)
        assert xa.keys() == xb.keys() and all(torch.equal(xa[k], xb[k]) for k in xa)
    clone = pickle.loads(pickle.dumps(train))
    assert torch.equal(clone[2][0]["imu"], train[2][0]["imu"])


# --------------------------------------------------------------------------- preparation


def test_a_stale_prepared_file_is_rebuilt(synthetic_root: Path, tmp_path: Path) -> None:
    root = copy_root(synthetic_root, tmp_path / "root")
    with h5py.File(prepared(root, "D_w"), "r+") as h5:
        h5.attrs["package_version"] = "0.0.1"
        old_build = h5.attrs["build_id"]
    ds = HelmetPoserDataset(root, sequences="D_w", sample=LSTM8)
    attrs = ds.sequence("D_w").attrs
    assert attrs["build_id"] != old_build and attrs["package_version"] != "0.0.1"


def test_other_settings_build_their_own_slot(synthetic_root: Path, tmp_path: Path) -> None:
    root = copy_root(synthetic_root, tmp_path / "root")
    default = HelmetPoserDataset(root, sequences="D_w", sample="preintegration")
    n_default = len(default.sequence("D_w").imu("livox").windows.start)
    default_bytes = prepared(root, "D_w").read_bytes()
    halved = HelmetPoserDataset(
        root,
        sequences="D_w",
        sample="preintegration",
        groundtruth=GroundTruthConfig(window_intervals=50),
    )
    seq = halved.sequence("D_w")
    assert seq.imu("livox").config.window_intervals == 50
    assert seq.path == prepared(root, "D_w", GroundTruthConfig(window_intervals=50))
    windows = seq.imu("livox").windows
    assert np.all(windows.stop - windows.start == 50)
    assert abs(len(windows.start) - 2 * n_default) <= 2
    # the first dataset's file is untouched: it still reads it
    assert prepared(root, "D_w").read_bytes() == default_bytes
    assert default.sequence("D_w").imu("livox").config.window_intervals == 100
    assert "window_intervals=50" in repr(halved)


def test_missing_sequence_says_how_to_get_it(synthetic_root: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    with pytest.raises(PrepareError) as info:
        HelmetPoserDataset(empty, sequences="D_w")
    message = str(info.value)
    assert "D_w" in message and f"python -m helmetposer_data.download --root {empty}" in message
    assert "--sequences D_w" in message and "--from-dir" in message and "download=True" in message
    stale_only = tmp_path / "stale"
    DatasetRoot(stale_only).ensure_slot(GroundTruthConfig())
    shutil.copy2(prepared(synthetic_root, "D_w"), prepared(stale_only, "D_w"))
    with h5py.File(prepared(stale_only, "D_w"), "r+") as h5:
        h5.attrs["schema_version"] = 0
    with pytest.raises(PrepareError, match="prepared file unusable, schema version 0"):
        HelmetPoserDataset(stale_only, sequences="D_w")
    only_test = copy_root(synthetic_root, tmp_path / "only_test")
    for seq in ("A_w", "B_r"):
        raw(only_test, seq).unlink()
        prepared(only_test, seq).unlink()
    with pytest.raises(DatasetError, match=r"training split, which is not available.*A_w,B_r"):
        HelmetPoserDataset(only_test, "test", protocol=PROTOCOL)
    physical = SampleSettings("lstm", normalize=False)
    raw_units = HelmetPoserDataset(only_test, "test", protocol=PROTOCOL, sample=physical)
    assert raw_units.stats is None and "Normalization: off" in repr(raw_units)


def test_download_true_fetches_missing_bags(
    synthetic_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = []

    def fake_download(root, sequences, **kwargs):
        calls.append((Path(root), list(sequences)))
        for seq in sequences:
            raw(Path(root), seq).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(raw(synthetic_root, seq), raw(Path(root), seq))
            # the prepared file too (unchanged bag: still fresh), to skip a conversion here
            DatasetRoot(Path(root)).ensure_slot(GroundTruthConfig())
            shutil.copy2(prepared(synthetic_root, seq), prepared(Path(root), seq))
        return DownloadSummary(Path(root))

    monkeypatch.setattr(download, "download", fake_download)
    monkeypatch.setenv("HELMETPOSER_ROOT", str(tmp_path / "fetched"))
    ds = HelmetPoserDataset(sequences="D_w", sample=LSTM8, download=True)
    assert calls == [(tmp_path / "fetched", ["D_w"])]
    assert ds.root.path == tmp_path / "fetched" and len(ds) > 0


# --------------------------------------------------------------------------- errors and repr


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"subjects": "Z"}, RegistryError, "subjects are A-J"),
        ({"motions": "swim"}, RegistryError, "motions are"),
        ({"imu": "xsens"}, RegistryError, "IMUs are 'livox'"),
        ({"split": "dev"}, SplitError, "splits are 'train', 'val' and 'test'"),
        ({"split": "test", "protocol": "nope"}, SplitError, "presets are"),
        ({"protocol": "paper"}, DatasetError, "without split"),
        ({"sample": "gru"}, DatasetError, "unknown sample kind 'gru'"),
        ({"sample": SampleSettings(input_samples=500)}, DatasetError, "exceeds the 101 samples"),
        (
            {"sample": SampleSettings(input_window="pooled", input_samples=7)},
            DatasetError,
            "divisor of 100",
        ),
        (
            {"sample": SampleSettings("preintegration", frame="helmet")},
            DatasetError,
            "frame and input_window apply",
        ),
    ],
)
def test_clear_errors(synthetic_root: Path, kwargs: dict, error: type, match: str) -> None:
    """Each error keeps its own class (no re-wrap), all under the package's one root."""
    with pytest.raises(error, match=match) as info:
        HelmetPoserDataset(synthetic_root, **{"sequences": "A_w", **kwargs})
    assert isinstance(info.value, HelmetPoserError)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"target": "mag"}, "target 'mag' is not one of"),
        ({"label": "smooth"}, "label 'smooth' is not one of"),
        ({"kind": "preintegration", "history": 4}, "history applies to kind='lstm'"),
        ({"history": 0}, "history must be a positive integer"),
    ],
)
def test_sample_settings_refuse_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        SampleSettings(**kwargs)


def test_repr_is_torchvision_like(train: HelmetPoserDataset) -> None:
    text = repr(train)
    assert text.startswith("Dataset HelmetPoserDataset\n")
    for part in (
        f"Number of samples: {len(train)}",
        f"Root location: {train.root.path}",
        "Split: train (protocol custom)",
        "IMU: livox",
        "Sample: lstm",
        "history 8, stride 4",
        "input last 10 samples, imu frame",
        f"Ground truth: defaults (slot {GroundTruthConfig().fingerprint()})",
        "Sequences: 2 (A_w, B_r)",
        "valid /",
    ):
        assert part in text


def test_a_transform_set_after_construction_applies(synthetic_root: Path) -> None:
    ds = HelmetPoserDataset(synthetic_root, sequences="A_w")
    plain_x, plain_y = ds[0]
    ds.transform = lambda x: {"n": x["imu"].shape[0]}
    ds.target_transform = lambda y: y.sum()
    x, y = ds[0]
    assert x == {"n": plain_x["imu"].shape[0]} and torch.isclose(y, plain_y.sum())
    ds.transform = ds.target_transform = None
    assert torch.equal(ds[0][0]["imu"], plain_x["imu"])
