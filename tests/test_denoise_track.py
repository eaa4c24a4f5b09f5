"""Issue 10 f: the previous-bias input contains neither the target nor the future.

``helmetposer_data.causal``: the causal track (exact exponential weights, gaps, robustness,
step response, prefix invariance), and ``HelmetPoserDataset``: perturbing the labels of
windows ``>= k`` (and the denoised track recomputed from them) leaves every ``prev_bias`` of
windows ``<= k`` bit for bit the same, for both label kinds and both frames.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from helmetposer_data.causal import (
    HUBER_K,
    WARMUP_LABELS,
    CausalError,
    causal_timescale,
    causal_track,
    previous_estimates,
)
from helmetposer_data.config import GroundTruthConfig, SampleSettings
from helmetposer_data.dataset import HelmetPoserDataset
from helmetposer_data.groundtruth.biases import denoise_biases
from helmetposer_data.layout import DatasetRoot
from tests.support.fixtures import build_root, prepared

DT = 0.5  # window length [s]
T = 10.0  # time constant [s]


def _grid(n: int) -> np.ndarray:
    return DT * np.arange(n, dtype=float)


def _noisy(n: int, columns: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, columns))


# --------------------------------------------------------------------------- causal track


def test_plain_track_is_the_exponentially_weighted_mean_over_usable_windows() -> None:
    rng = np.random.default_rng(0)
    n = 200
    t = np.cumsum(rng.uniform(0.4, 0.6, n))
    t[120:] += 30.0  # a 30 s hole in time as well
    y = rng.normal(size=(n, 2))
    valid = rng.uniform(size=n) > 0.1
    y[5, 1] = np.nan  # one column unusable at one window
    track = causal_track(t, y, valid, timescale_s=T, huber_k=math.inf)
    usable = valid[:, None] & np.isfinite(y)
    for k in (0, 3, 5, 60, 119, 120, 121, n - 1):
        for c in range(2):
            rows = np.flatnonzero(usable[: k + 1, c])
            w = np.exp(-(t[rows[-1]] - t[rows]) / T)
            expected = np.sum(w * y[rows, c]) / np.sum(w)
            assert track.estimate[k, c] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # the first label is taken as it is; a constant series stays exactly constant
    first = int(np.flatnonzero(valid)[0])
    assert np.isnan(track.estimate[:first]).all() and track.estimate[first, 0] == y[first, 0]
    const = causal_track(t, np.full((n, 1), 0.25), valid, timescale_s=T)
    assert np.all(const.estimate[first:] == 0.25)


def test_estimates_depend_on_earlier_windows_only_bit_for_bit() -> None:
    rng = np.random.default_rng(1)
    n = 300
    t, y = _grid(n), _noisy(n, 6, 2)
    y[rng.uniform(size=n) < 0.03] *= 40.0  # outliers exercise the Huber branch
    valid = rng.uniform(size=n) > 0.05
    base = causal_track(t, y, valid, timescale_s=T)
    for cut in (1, 7, 150, 299):
        y2, valid2 = y.copy(), valid.copy()
        y2[cut:] = rng.normal(5.0, 3.0, size=y2[cut:].shape)
        valid2[cut:] = rng.uniform(size=n - cut) > 0.5
        other = causal_track(t, y2, valid2, timescale_s=T)
        for name in ("estimate", "scale", "weight"):
            np.testing.assert_array_equal(getattr(other, name)[:cut], getattr(base, name)[:cut])
        # ... and the perturbation does reach the later estimates (the check can fail)
        assert not np.array_equal(other.estimate[cut:], base.estimate[cut:])
    prev = previous_estimates(base.estimate)
    assert np.isnan(prev[0]).all() and np.array_equal(prev[1:], base.estimate[:-1])


def _huber_recursion(t: np.ndarray, y: np.ndarray, timescale: float) -> np.ndarray:
    """The causal robust mean of one column, step by step (docstring of helmetposer_data.causal)."""
    out = np.empty_like(y)
    mean, total, square, square_total = y[0], 1.0, 0.0, 0.0
    out[0] = mean
    for k in range(1, y.size):
        decay = math.exp(-(t[k] - t[k - 1]) / timescale)
        r = y[k] - mean
        limit = HUBER_K * math.sqrt(square)
        robust = k >= WARMUP_LABELS and limit > 0.0
        h = limit / abs(r) if robust and abs(r) > limit else 1.0
        total = decay * total + h
        mean = mean + h * r / total
        square_total = decay * square_total + 1.0
        square = square + ((min(r * r, limit * limit) if robust else r * r) - square) / square_total
        out[k] = mean
    return out


def test_noise_free_step_response_is_the_exponential() -> None:
    n, k0, size = 1400, 1000, 1.0  # 500 s before the step: the weight sum is at its limit
    t = _grid(n)
    y = np.where(np.arange(n) >= k0, size, 0.0)[:, None]
    after = t[k0:] - t[k0]
    valid = np.ones(n, bool)
    plain = causal_track(t, y, valid, timescale_s=T, huber_k=math.inf).estimate[:, 0]
    m = np.arange(n - k0)
    np.testing.assert_allclose(plain[k0:], size * (1 - math.exp(-DT / T) ** (m + 1)), rtol=1e-9)
    robust = causal_track(t, y, valid, timescale_s=T).estimate[:, 0]
    # The robust response has no closed form: its reference is the module docstring's
    # recursion written out here (exponential weights, Huber weight h = min(1, k s / |r|)
    # once the innovation RMS s exists, s updated with clipped squares).
    np.testing.assert_allclose(robust, _huber_recursion(t, y[:, 0], T), rtol=0, atol=1e-12)
    rises = []
    for est in (plain, robust):
        assert np.all(est[:k0] == 0.0) and np.all(np.diff(est) >= 0) and est.max() <= size
        rises.append(np.interp(0.9, est[k0:], after) - np.interp(0.1, est[k0:], after))
    assert rises[0] == pytest.approx(T * math.log(9.0), abs=0.05)
    # the robust rise is the written-out recursion's (checked above), about that of the plain
    # one: before the step the innovation RMS is 0, so the first post-step label gets full
    # weight; the Huber clip shapes the rest
    assert abs(rises[1] - rises[0]) < 0.1 * rises[0]


def test_outliers_have_bounded_influence_and_a_lasting_step_is_followed() -> None:
    n, k0 = 400, 200
    t, noise = _grid(n), 0.1 * _noisy(n, 1, 3)
    outlier = noise.copy()
    outlier[k0] += 10.0  # one window 100 sigma off
    valid = np.ones(n, bool)
    clean = causal_track(t, noise, valid, timescale_s=T).estimate[:, 0]
    robust = causal_track(t, outlier, valid, timescale_s=T).estimate[:, 0]
    plain = causal_track(t, outlier, valid, timescale_s=T, huber_k=math.inf).estimate[:, 0]
    assert abs(robust[k0] - clean[k0]) < 0.05  # at most c s times the gain (0.025 sigma each)
    assert abs(plain[k0] - clean[k0]) > 0.4  # 10 / W, W about 20.5
    step = noise.copy()
    step[k0:] += 2.0  # 20 sigma, for good
    followed = causal_track(t, step, valid, timescale_s=T).estimate[:, 0]
    late = t >= t[k0] + 4 * T
    assert np.abs(followed[late] - 2.0 - clean[late]).max() < 0.1


def test_a_long_gap_forgets_the_old_level() -> None:
    t = np.concatenate([_grid(100), 1000.0 + _grid(5)])
    y = np.concatenate([np.zeros(100), np.ones(5)])[:, None]
    est = causal_track(t, y, np.ones(t.size, bool), timescale_s=T).estimate[:, 0]
    assert est[100] == pytest.approx(1.0, abs=1e-30) and est[99] == 0.0


def test_bad_arguments_are_named() -> None:
    t, y, valid = _grid(10), np.zeros((10, 3)), np.ones(10, bool)
    with pytest.raises(CausalError, match="labels \\(K,C\\)"):
        causal_track(t, y[:, 0], valid, timescale_s=T)
    with pytest.raises(CausalError, match="timescale_s must be a positive"):
        causal_track(t, y, valid, timescale_s=0.0)
    with pytest.raises(CausalError, match="in order"):
        causal_track(t[::-1], y, valid, timescale_s=T)
    assert causal_timescale(GroundTruthConfig().denoise_timescale_s) == 10.0


# --------------------------------------------------------------------------- dataset


@pytest.fixture(scope="module")
def shared_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_root(tmp_path_factory.getbasetemp())


def _root_with(shared_root: Path, dest: Path, seq_id: str) -> Path:
    """A root holding only the prepared file of ``seq_id`` (no bag: used as it is)."""
    DatasetRoot(dest).ensure_slot(GroundTruthConfig())
    shutil.copy2(prepared(shared_root, seq_id), prepared(dest, seq_id))
    return dest


def _perturb_from(path: Path, imu: str, cut: int, seed: int) -> None:
    """Labels of windows >= cut replaced; the denoised track recomputed from the new labels."""
    rng = np.random.default_rng(seed)
    with h5py.File(path, "r+") as h5:
        windows = h5[f"imu/{imu}/windows"]
        labels = []
        for name, size in (("bias_acc", 0.3), ("bias_gyro", 0.03)):
            data = windows[f"biases/{name}"]
            values = data[()]
            values[cut:] += rng.normal(size, size, size=values[cut:].shape)
            data[...] = values
            labels.append(values)
        t_mid = 0.5 * (windows["t0"][()] + windows["t1"][()])
        denoised = denoise_biases(t_mid, np.hstack(labels), windows["valid"][()])
        windows["bias_acc_denoised"][...] = denoised[:, :3]
        windows["bias_gyro_denoised"][...] = denoised[:, 3:]


def _prev_bias(ds: HelmetPoserDataset, index: int) -> torch.Tensor:
    x = ds[index][0]
    assert isinstance(x, dict)
    value = x["prev_bias"]
    assert isinstance(value, torch.Tensor)
    return value


@pytest.mark.parametrize("frame", ["imu", "helmet"])
@pytest.mark.parametrize("label", ["per_window", "denoised_track"])
def test_prev_bias_holds_neither_the_target_nor_the_future(
    shared_root: Path, tmp_path: Path, label: str, frame: str
) -> None:
    seq_id, imu = "D_w", "livox"
    sample = SampleSettings("lstm", history=8, stride=1, label=label, frame=frame)  # type: ignore[arg-type]
    base_root = _root_with(shared_root, tmp_path / "base", seq_id)
    base = HelmetPoserDataset(base_root, sequences=seq_id, sample=sample)
    before = base.sequence_tensors(seq_id)
    prev_valid = before["prev_valid"].numpy()
    steps = np.flatnonzero(prev_valid)
    for n, cut in enumerate((int(steps[10]), int(steps[len(steps) // 2]), int(steps[-5]))):
        root = _root_with(shared_root, tmp_path / f"cut{cut}", seq_id)
        _perturb_from(prepared(root, seq_id), imu, cut, seed=n)
        ds = HelmetPoserDataset(root, sequences=seq_id, sample=sample, stats=base.stats)
        after = ds.sequence_tensors(seq_id)
        # window cut's own prev_bias and every earlier one: bit for bit the same
        assert torch.equal(after["prev_bias"][: cut + 1], before["prev_bias"][: cut + 1])
        # the targets from cut on did change, and the next prev_bias with them (can fail)
        assert not torch.equal(after["bias"][cut:], before["bias"][cut:])
        assert not torch.equal(after["prev_bias"][cut + 1 :], before["prev_bias"][cut + 1 :])
        # the same through the samples: every step at or before the cut
        assert len(ds) == len(base)
        for i in range(len(ds)):
            k0 = ds.locate(i)[1]
            if k0 > cut:
                break
            upto = cut - k0 + 1
            assert torch.equal(_prev_bias(ds, i)[:upto], _prev_bias(base, i)[:upto])


def test_denoised_prev_bias_is_not_the_two_sided_track(shared_root: Path) -> None:
    """What changed (issue 10 f): the old input was the denoised track of window k-1."""
    sample = SampleSettings("lstm", history=8, label="denoised_track", normalize=False)
    ds = HelmetPoserDataset(shared_root, sequences="A_w", sample=sample)
    tensors = ds.sequence_tensors("A_w")
    ok = tensors["prev_valid"].numpy()
    ks = np.flatnonzero(ok)
    two_sided = tensors["bias"].numpy()[ks - 1]  # the target track, one window back
    causal = tensors["prev_bias"].numpy()[ks]
    assert not np.allclose(causal, two_sided, rtol=0, atol=1e-6)
    # ... but both estimate the same slow bias: within the labels' scatter of each other
    seq = ds.sequence("A_w").imu("livox")
    scatter = np.std(np.hstack([seq.bias_acc, seq.bias_gyro])[seq.valid], axis=0)
    assert np.all(np.sqrt(np.mean((causal - two_sided) ** 2, axis=0)) < scatter)
