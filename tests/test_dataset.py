"""HelmetPoserDataset: sample format, values against the cache, splits, stats, workers, errors."""

from __future__ import annotations

import itertools
import pickle
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from _fixtures import PROTOCOL, build_root, copy_root
from torch.utils.data import DataLoader

from helmetposer_data import download, splits
from helmetposer_data.cache import CacheError, open_sequence
from helmetposer_data.dataset import DatasetError, HelmetPoserDataset, NormalizationStats
from helmetposer_data.download import DownloadSummary
from helmetposer_data.groundtruth import GroundTruthConfig


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root with raw/{A_w,B_r,D_w}.bag and prepared/*.h5 (read-only use)."""
    return build_root(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def train(synthetic_root: Path) -> HelmetPoserDataset:
    return HelmetPoserDataset(synthetic_root, split="train", protocol=PROTOCOL, history=8)


def _samples_covered_by_valid_windows(imu) -> np.ndarray:
    covered = np.zeros(imu.t.shape[0], bool)
    for k in np.flatnonzero(imu.valid):
        covered[imu.windows.start[k] : imu.windows.stop[k] + 1] = True
    return covered


def _reference_stats(root: Path, ids: list[str], imu_name: str) -> tuple[np.ndarray, ...]:
    """Mean/std of IMU samples in valid windows and of the labels, straight from the files."""
    samples, labels = [], []
    for seq_id in ids:
        imu = open_sequence(root / "prepared" / f"{seq_id}.h5").imu(imu_name)
        covered = _samples_covered_by_valid_windows(imu)
        samples.append(np.hstack([imu.acc, imu.gyro])[covered])
        labels.append(np.hstack([imu.bias_acc, imu.bias_gyro])[imu.valid])
    x, b = np.vstack(samples), np.vstack(labels)
    return x.mean(0), x.std(0), b.mean(0), b.std(0)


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
    gyro = HelmetPoserDataset(
        train.root, split="train", protocol=PROTOCOL, history=8, target="gyro", stats=train.stats
    )
    assert torch.equal(gyro[0][1], y[:, 3:])
    assert HelmetPoserDataset(train.root, sequences="A_w", history=8, target="acc")[0][1].shape == (
        T,
        3,
    )


def test_defaults_follow_the_paper(synthetic_root: Path) -> None:
    lstm = HelmetPoserDataset(synthetic_root, sequences="A_w")
    assert (lstm.history, lstm.stride, lstm.window_samples) == (32, 16, 10)
    with pytest.warns(UserWarning, match="no transformer sample of 100 valid windows"):
        transformer = HelmetPoserDataset(synthetic_root, sequences="A_w", sample="transformer")
    assert (transformer.history, transformer.stride, len(transformer)) == (100, 100, 0)
    short = HelmetPoserDataset(synthetic_root, sequences="A_w", sample="transformer", history=10)
    assert short.stride == 10
    starts = [short.locate(i)[1] for i in range(len(short))]
    assert all(b - a >= 10 or b == starts[-1] for a, b in itertools.pairwise(starts))


def test_window_sample_shapes_and_values(synthetic_root: Path) -> None:
    ds = HelmetPoserDataset(synthetic_root, sequences="D_w", sample="window", imu="vectornav")
    seq = open_sequence(synthetic_root / "prepared" / "D_w.h5").imu("vectornav")
    assert len(ds) == int(seq.valid.sum())
    x, y = ds[5]
    k = int(x["window_index"])
    n = GroundTruthConfig().window_samples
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
    from helmetposer_data.preintegration import make_windows, preintegrate

    ds = HelmetPoserDataset(synthetic_root, sequences="D_w", sample="window")
    x, _ = ds[3]
    t, acc, gyro = (x[k].numpy() for k in ("t", "acc", "gyro"))
    one = make_windows(t, window_samples=len(t) - 1)
    again = preintegrate(t, acc, gyro, one, scheme=ds.config.scheme)
    np.testing.assert_allclose(x["preint_alpha"].numpy(), again.alpha[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(x["preint_J_beta_ba"].numpy(), again.J_beta_ba[0], atol=1e-14)
    # the Jacobians correct the terms to first order in the bias (Eq. 10)
    ba, bg = np.array([0.02, -0.01, 0.03]), np.array([1e-3, -2e-3, 5e-4])
    biased = preintegrate(t, acc, gyro, one, bias_acc=ba, bias_gyro=bg, scheme=ds.config.scheme)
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


@pytest.mark.parametrize("label", ["window", "denoised"])
def test_history_values_are_the_cache_arrays(synthetic_root: Path, label: str) -> None:
    ds = HelmetPoserDataset(
        synthetic_root, split="train", protocol=PROTOCOL, history=8, label=label
    )
    s = ds.stats
    for i in (0, len(ds) // 2, len(ds) - 1):
        seq_id, k0 = ds.locate(i)
        imu = open_sequence(synthetic_root / "prepared" / f"{seq_id}.h5").imu("livox")
        if label == "window":
            lab = np.hstack([imu.bias_acc, imu.bias_gyro])
        else:
            lab = np.hstack([imu.bias_acc_denoised, imu.bias_gyro_denoised])
        samples = np.hstack([imu.acc, imu.gyro])
        x, y = ds[i]
        for j, k in enumerate(x["window_index"].tolist()):
            assert k == k0 + j and imu.valid[k]
            stop = imu.windows.stop[k]
            raw = samples[stop - 9 : stop + 1]
            np.testing.assert_allclose(
                x["imu"][j].numpy(), (raw - s.imu_mean) / s.imu_std, rtol=1e-5, atol=1e-5
            )
            np.testing.assert_allclose(y[j].numpy(), lab[k], rtol=1e-6, atol=1e-9)
            assert x["t"][j].item() == imu.windows.t1[k]
            prev_k = max(kk for kk in range(k) if imu.valid[kk]) if imu.valid[:k].any() else None
            prev = np.zeros(6) if prev_k is None else lab[prev_k]
            np.testing.assert_allclose(
                x["prev_bias"][j].numpy(), (prev - s.bias_mean) / s.bias_std, rtol=1e-5, atol=1e-5
            )


def test_normalize_false_gives_physical_units(synthetic_root: Path) -> None:
    ds = HelmetPoserDataset(synthetic_root, sequences="A_w", history=8, normalize=False)
    _, k0 = ds.locate(0)
    imu = open_sequence(synthetic_root / "prepared" / "A_w.h5").imu("livox")
    stop = imu.windows.stop[k0]
    expected = np.hstack([imu.acc, imu.gyro])[stop - 9 : stop + 1]
    np.testing.assert_allclose(ds[0][0]["imu"][0].numpy(), expected, rtol=1e-6)


def test_histories_never_contain_an_invalid_window(train: HelmetPoserDataset) -> None:
    total_invalid = 0
    for seq_id in train.sequence_ids:
        valid = open_sequence(train.root / "prepared" / f"{seq_id}.h5").imu("livox").valid
        total_invalid += int((~valid).sum())
        starts = [k for i in range(len(train)) for s, k in [train.locate(i)] if s == seq_id]
        covered = np.zeros(valid.shape[0], bool)
        for k in starts:
            assert valid[k : k + 8].all()
            covered[k : k + 8] = True
        # every valid window in a run of at least `history` windows is in some sample
        runs = np.split(np.arange(valid.size), np.flatnonzero(np.diff(valid.astype(int))) + 1)
        for run in runs:
            if valid[run[0]] and run.size >= 8:
                assert covered[run].all()
    assert total_invalid > 0, "the synthetic sequences should contain Vicon dropouts"
    assert train.n_invalid_windows == total_invalid
    assert f"{total_invalid} invalid (excluded)" in repr(train)


def test_sequence_tensors_are_in_window_order(train: HelmetPoserDataset) -> None:
    seq_id, k0 = train.locate(3)
    tensors = train.sequence_tensors(seq_id)
    prepared = train.sequence(seq_id).imu("livox")
    K = prepared.n_windows
    assert tensors["imu"].shape == (K, 10, 6) and tensors["prev_bias"].shape == (K, 6)
    assert tensors["bias"].shape == (K, 6) and tensors["valid"].shape == (K,)
    np.testing.assert_array_equal(tensors["valid"].numpy(), prepared.valid)
    x, y = train[3]
    assert torch.equal(tensors["imu"][k0 : k0 + 8], x["imu"])
    assert torch.equal(tensors["bias"][k0 : k0 + 8], y)
    with pytest.raises(DatasetError, match="not in this dataset"):
        train.sequence("D_w")


def test_transforms_receive_copies(synthetic_root: Path) -> None:
    def add_one_in_place(x: dict) -> dict:
        x["imu"].add_(1.0)
        return x

    plain = HelmetPoserDataset(synthetic_root, sequences="A_w", history=8)
    shifted = HelmetPoserDataset(
        synthetic_root,
        sequences="A_w",
        history=8,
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


# --------------------------------------------------------------------------- splits and stats


def test_statistics_come_from_the_training_split_only(
    synthetic_root: Path, train: HelmetPoserDataset
) -> None:
    imu_mean, imu_std, bias_mean, bias_std = _reference_stats(
        synthetic_root, ["A_w", "B_r"], "livox"
    )
    np.testing.assert_allclose(train.stats.imu_mean, imu_mean, rtol=1e-10)
    np.testing.assert_allclose(train.stats.imu_std, imu_std, rtol=1e-10)
    np.testing.assert_allclose(train.stats.bias_mean, bias_mean, rtol=1e-10)
    np.testing.assert_allclose(train.stats.bias_std, bias_std, rtol=1e-10)
    test = HelmetPoserDataset(synthetic_root, split="test", protocol=PROTOCOL, history=8)
    assert test.sequence_ids == ["D_w"] and test.stats == train.stats
    assert "training split" in repr(test)
    own = _reference_stats(synthetic_root, ["D_w"], "livox")
    assert not np.allclose(own[0], train.stats.imu_mean)
    assert NormalizationStats.from_dict(train.stats.to_dict()) == train.stats


def test_cross_imu_test_split_reads_vectornav_with_livox_statistics(
    synthetic_root: Path, train: HelmetPoserDataset
) -> None:
    protocol = splits.Protocol(
        "mine", ("A_w", "B_r"), ("D_w",), ("D_w",), "livox", "vectornav", "vectornav"
    )
    test = HelmetPoserDataset(synthetic_root, split="test", protocol=protocol, history=8)
    assert test.imu == "vectornav" and test.stats == train.stats
    assert (
        HelmetPoserDataset(
            synthetic_root, split="test", protocol=protocol, imu="livox", history=8
        ).imu
        == "livox"
    )


def test_selection_filters_combine_with_the_split(synthetic_root: Path) -> None:
    ds = HelmetPoserDataset(
        synthetic_root, split="train", protocol=PROTOCOL, motions="run", history=8
    )
    assert ds.sequence_ids == ["B_r"]
    assert HelmetPoserDataset(
        synthetic_root, subjects="A,D", motions="w", history=8
    ).sequence_ids == ["A_w", "D_w"]
    with pytest.raises(DatasetError, match="has no sequence among"):
        HelmetPoserDataset(synthetic_root, split="test", protocol=PROTOCOL, subjects="A")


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
    with h5py.File(root / "prepared" / "D_w.h5", "r+") as h5:
        h5.attrs["package_version"] = "0.0.1"
        old_build = h5.attrs["build_id"]
    ds = HelmetPoserDataset(root, sequences="D_w", history=8)
    attrs = ds.sequence("D_w").attrs
    assert attrs["build_id"] != old_build and attrs["package_version"] != "0.0.1"


def test_a_different_config_rebuilds_with_those_settings(
    synthetic_root: Path, tmp_path: Path
) -> None:
    root = copy_root(synthetic_root, tmp_path / "root")
    default = HelmetPoserDataset(root, sequences="D_w", sample="window")
    n_default = len(default.sequence("D_w").imu("livox").windows.start)
    halved = HelmetPoserDataset(
        root, sequences="D_w", sample="window", config=GroundTruthConfig(window_samples=50)
    )
    seq = halved.sequence("D_w")
    assert seq.imu("livox").config.window_samples == 50
    windows = seq.imu("livox").windows
    assert np.all(windows.stop - windows.start == 50)
    assert abs(len(windows.start) - 2 * n_default) <= 2
    # the first dataset's file was rebuilt under it: it refuses to read it, naming the fix
    with pytest.raises(CacheError, match="cache key mismatch"):
        default.sequence("D_w")
    # the default settings no longer match the rebuilt file: it is rebuilt again, not reused
    again = HelmetPoserDataset(root, sequences="D_w", sample="window")
    assert again.sequence("D_w").imu("livox").config.window_samples == 100


def test_missing_sequence_says_how_to_get_it(synthetic_root: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    with pytest.raises(DatasetError) as info:
        HelmetPoserDataset(empty, sequences="D_w")
    message = str(info.value)
    assert "D_w" in message and f"python -m helmetposer_data.download --root {empty}" in message
    assert "--sequences D_w" in message and "--from-dir" in message and "download=True" in message
    stale_only = tmp_path / "stale"
    (stale_only / "prepared").mkdir(parents=True)
    shutil.copy2(synthetic_root / "prepared" / "D_w.h5", stale_only / "prepared" / "D_w.h5")
    with h5py.File(stale_only / "prepared" / "D_w.h5", "r+") as h5:
        h5.attrs["schema_version"] = 0
    with pytest.raises(DatasetError, match="prepared file unusable, schema version 0"):
        HelmetPoserDataset(stale_only, sequences="D_w")
    only_test = tmp_path / "only_test"
    for sub, name in (("raw", "D_w.bag"), ("prepared", "D_w.h5")):
        (only_test / sub).mkdir(parents=True)
        shutil.copy2(synthetic_root / sub / name, only_test / sub / name)
    with pytest.raises(DatasetError, match=r"training split, which is not available.*A_w,B_r"):
        HelmetPoserDataset(only_test, split="test", protocol=PROTOCOL)
    raw_units = HelmetPoserDataset(only_test, split="test", protocol=PROTOCOL, normalize=False)
    assert raw_units.stats is None and "Normalization: off" in repr(raw_units)


def test_download_true_fetches_missing_bags(
    synthetic_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = []

    def fake_download(root, sequences, **kwargs):
        calls.append((Path(root), list(sequences)))
        for seq in sequences:
            (Path(root) / "raw").mkdir(parents=True, exist_ok=True)
            shutil.copy2(synthetic_root / "raw" / f"{seq}.bag", Path(root) / "raw" / f"{seq}.bag")
            # the prepared file too (unchanged bag: still fresh), to skip a conversion here
            (Path(root) / "prepared").mkdir(exist_ok=True)
            shutil.copy2(synthetic_root / "prepared" / f"{seq}.h5", Path(root) / "prepared")
        return DownloadSummary(Path(root))

    monkeypatch.setattr(download, "download", fake_download)
    monkeypatch.setenv("HELMETPOSER_ROOT", str(tmp_path / "fetched"))
    ds = HelmetPoserDataset(sequences="D_w", history=8, download=True)
    assert calls == [(tmp_path / "fetched", ["D_w"])]
    assert ds.root == tmp_path / "fetched" and len(ds) > 0


# --------------------------------------------------------------------------- errors and repr


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"subjects": "Z"}, "subjects are A-J"),
        ({"motions": "swim"}, "motions are"),
        ({"imu": "xsens"}, "IMUs are 'livox'"),
        ({"split": "dev"}, "splits are 'train', 'val' and 'test'"),
        ({"split": "test", "protocol": "nope"}, "presets are"),
        ({"protocol": "paper"}, "without split"),
        ({"sample": "gru"}, "unknown sample format 'gru'"),
        ({"target": "mag"}, "unknown target"),
        ({"label": "smooth"}, "unknown label"),
        ({"window_samples": 500}, "exceeds the 101 samples"),
        ({"sample": "window", "history": 4}, "history and stride apply"),
        ({"history": 0}, "history must be a positive integer"),
    ],
)
def test_clear_errors(synthetic_root: Path, kwargs: dict, match: str) -> None:
    with pytest.raises(DatasetError, match=match):
        HelmetPoserDataset(synthetic_root, **{"sequences": "A_w", **kwargs})


def test_repr_is_torchvision_like(train: HelmetPoserDataset) -> None:
    text = repr(train)
    assert text.startswith("Dataset HelmetPoserDataset\n")
    for part in (
        f"Number of samples: {len(train)}",
        f"Root location: {train.root}",
        "Split: train (protocol custom)",
        "IMU: livox",
        "Sample: lstm",
        "history 8, stride 4",
        "Sequences: 2 (A_w, B_r)",
        "valid /",
    ):
        assert part in text
