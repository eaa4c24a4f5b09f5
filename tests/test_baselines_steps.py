"""Tests of what the baselines' networks read besides the IMU window, and the linear rows.

The Kalman anchor, the context row and the linear reference rows are checked against
independent numpy computations: the filter's invariance to the normalization, plain loops
over the anchor recursion, running means and least squares computed directly.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines import data as bdata
from baselines import references as refs
from baselines import steps
from baselines.checkpoints import BaselinePair, load_pair
from baselines.config import BaselineConfigError, Feed, ModelConfig, RunConfig
from baselines.evaluate import (
    ROW_KALMAN,
    ROW_LINEAR_IMU,
    ROW_LINEAR_KALMAN,
    ROW_TRUE_EFFECTIVE,
    evaluate_pairs,
)
from baselines.inference import SequenceInputs, load_sequence_inputs, predict_sequence
from baselines.models import BiasNet, InputShape, build_model
from baselines.presets import IMU_ONLY_WEIGHT_DECAY, PAPER, demo_run, learning_run
from baselines.train import train

SEQUENCES = ["A_w", "B_r", "C_c", "D_w"]
PROTOCOL = "train=A_w,B_r;val=C_c;test=D_w"
HISTORY = 8


@pytest.fixture(scope="module")
def twin_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic twin of four 30 s sequences, prepared once for the module."""
    from helmetposer_data import synthetic
    from helmetposer_data.prepare import ensure_prepared

    root = tmp_path_factory.mktemp("twin")
    synthetic.generate_dataset(root / "raw", sequences=SEQUENCES, duration_s=30)
    ensure_prepared(root, SEQUENCES, workers=2)
    return root


def learning_config(root: Path, out: Path, feed: Feed = "teacher-forced") -> RunConfig:
    base = PAPER.with_kind("lstm", history=HISTORY).with_data(root=str(root), protocol=PROTOCOL)
    base = base.with_model(hidden_size=8).with_optim(epochs=2, batch_size=4, lr=3e-3)
    config = learning_run(base, feed)
    return replace(config, out=str(out), progress=False)


@pytest.fixture(scope="module")
def anchored_run(twin_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("anchored")
    train(learning_config(twin_root, out))
    return out


@pytest.fixture(scope="module")
def context_run(twin_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("context")
    train(learning_config(twin_root, out, "imu-only"))
    return out


# --------------------------------------------------------------------------- config


def test_learning_run_changes_only_the_inputs_it_names() -> None:
    tf = learning_run(PAPER, "teacher-forced")
    assert (tf.data.anchor, tf.data.context, tf.data.sample.input_window) == (
        "kalman",
        False,
        "pooled",
    )
    assert tf.model == PAPER.model and tf.optim == PAPER.optim
    # the window by kind (presets.POOLED_KINDS): the Transformer keeps the paper's
    transformer = learning_run(PAPER.with_kind("transformer"), "teacher-forced")
    assert transformer.data.sample.input_window == PAPER.data.sample.input_window == "last"
    assert demo_run("transformer").data.sample.input_window == "last"
    assert demo_run("transformer", "imu-only").data.sample.input_window == "pooled"
    only = learning_run(PAPER, "imu-only")
    assert only.data.context and only.model.linear_skip and only.data.anchor == "previous"
    assert only.optim.weight_decay == IMU_ONLY_WEIGHT_DECAY
    assert only.optim.lr == pytest.approx(PAPER.optim.lr / 2)
    assert only.data.step_rows == only.data.step_samples + 1 == 11
    assert demo_run("lstm", "imu-only").data.context
    assert "anchor kalman" in tf.data.describe() and "linear skip" in only.model.describe()
    assert RunConfig.from_dict(only.to_dict()) == only
    with pytest.raises(BaselineConfigError, match="anchor"):
        PAPER.with_data(anchor="median")


# --------------------------------------------------------------------------- anchor, context


def test_anchor_noise_makes_the_filter_unit_free() -> None:
    """Kalman over normalized labels with the rescaled noise = normalized physical Kalman."""
    from helmetposer_data.dataset import NormalizationStats

    rng = np.random.default_rng(2)
    label = np.cumsum(rng.normal(0, 0.01, (60, 6)), axis=0) + rng.normal(0, 0.05, (60, 6))
    valid = rng.random(60) > 0.1
    noise = refs.fit_random_walk([(label, valid)])
    mean, std = rng.normal(size=6), rng.uniform(0.1, 3.0, 6)
    stats = NormalizationStats(np.zeros(6), np.ones(6), mean, std)
    physical = refs.kalman_predict(label, valid, noise)
    scaled = steps.anchor_noise(replace(PAPER.data, anchor="kalman"), noise, stats)
    assert scaled is not None
    normalized = steps.anchor_track((label - mean) / std, valid, scaled)
    np.testing.assert_allclose(normalized, (physical - mean) / std, rtol=1e-10, atol=1e-12)
    assert steps.anchor_noise(PAPER.data, noise, stats) is None  # previous label
    imu_only = replace(PAPER.data, feed="imu-only", anchor="kalman")
    assert steps.anchor_noise(imu_only, noise, stats) is None  # no bias input


def test_context_rows_are_running_means() -> None:
    rng = np.random.default_rng(4)
    imu = rng.normal(size=(9, 3, 6))
    imu[4, 1, 2] = np.nan
    got = steps.context_rows(torch.from_numpy(imu))[:, 0].numpy()
    means = imu.mean(axis=1)
    for k in range(9):
        rows = [j for j in range(k + 1) if j != 4]
        if k == 4:
            assert np.isnan(got[k]).all()
        else:
            np.testing.assert_allclose(got[k], means[rows].mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(
        refs.running_mean(means)[[3, 5, 8]], got[[3, 5, 8]], rtol=1e-12, atol=1e-15
    )
    assert steps.with_context(torch.from_numpy(imu)).shape == (9, 4, 6)


def test_step_samples_carry_the_anchor_and_the_context(twin_root: Path) -> None:
    config = learning_config(twin_root, twin_root / "unused", "teacher-forced")
    config = config.with_data(context=True)
    train_set = bdata.open_split(config.data, "train")
    assert train_set is not None and train_set.stats is not None
    noise = refs.fit_random_walk(
        [
            (t["bias"].double().numpy(), t["valid"].numpy())
            for t in (train_set.sequence_tensors(s) for s in train_set.sequence_ids)
        ]
    )
    scaled = steps.anchor_noise(config.data, noise, train_set.stats)
    assert scaled is not None
    samples = steps.StepSamples(train_set, scaled, context=True)
    assert len(samples) == len(train_set)
    for index in (0, len(samples) - 1):
        x, y = samples[index]
        seq, first = train_set.locate(index)
        tensors = train_set.sequence_tensors(seq)
        physical = refs.kalman_predict(
            tensors["bias"].double().numpy(), tensors["valid"].numpy(), noise
        )
        windows = np.arange(first, first + HISTORY)
        expected = train_set.stats.normalize_bias(physical[windows])
        np.testing.assert_allclose(x["prev_bias"].numpy(), expected, rtol=1e-4, atol=1e-5)
        running = refs.running_mean(tensors["imu"].double().numpy().mean(axis=1))
        assert x["imu"].shape == (HISTORY, config.data.step_rows, 6)
        np.testing.assert_allclose(x["imu"][:, -1].numpy(), running[windows], rtol=1e-5)
        torch.testing.assert_close(y, tensors["bias"][windows])


def _toy_inputs(steps_: int = 30) -> SequenceInputs:
    torch.manual_seed(7)
    valid = np.ones(steps_, bool)
    valid[[0, 12]] = False
    label = torch.cumsum(0.1 * torch.randn(steps_, 6), dim=0).double()
    return SequenceInputs(torch.randn(steps_, 4, 6), label, valid, refs.scored_windows(valid))


def _toy_models() -> dict[str, BiasNet]:
    config = ModelConfig(kind="lstm", hidden_size=6, linear_skip=True)
    torch.manual_seed(3)
    return {t: build_model(config, InputShape(samples=4)).eval() for t in ("acc", "gyro")}


NOISE = refs.KalmanNoise(q=np.full(6, 0.02), r=np.full(6, 0.3))


def test_teacher_forced_kalman_anchor_is_the_bias_input() -> None:
    inputs, models = _toy_inputs(), _toy_models()
    pred = predict_sequence(
        models,
        inputs,
        feed="teacher-forced",
        history=HISTORY,
        anchor=NOISE,
    )
    anchors = torch.from_numpy(
        refs.kalman_predict(inputs.label.numpy(), inputs.valid, NOISE)
    ).float()
    net = models["acc"]
    for k in np.flatnonzero(inputs.scored):
        start = k
        while inputs.scored[start - 1] and k - (start - 1) < HISTORY:
            start -= 1
        with torch.no_grad():
            out = net(inputs.imu[None, start : k + 1], anchors[None, start : k + 1, :3])
        np.testing.assert_allclose(pred[k, :3], out[0, -1].numpy(), rtol=1e-5, atol=1e-6)


def test_autoregressive_anchor_filters_the_own_predictions() -> None:
    inputs, models = _toy_inputs(), _toy_models()
    pred = predict_sequence(
        models,
        inputs,
        feed="autoregressive",
        history=HISTORY,
        anchor=NOISE,
    )
    net, q, r = models["gyro"], 0.02, 0.3
    first = int(np.flatnonzero(inputs.valid)[0])
    x, p = inputs.label[first, 3:].float().clone(), r
    fed = torch.zeros(len(inputs.valid), 3)
    for k in range(first + 1, len(inputs.valid)):  # the IMU is finite throughout
        p = p + q
        fed[k] = x
        lo = max(first + 1, k - HISTORY + 1)
        with torch.no_grad():
            out = net(inputs.imu[None, lo : k + 1], fed[None, lo : k + 1])[0, -1]
        np.testing.assert_allclose(pred[k, 3:], out.numpy(), rtol=1e-5, atol=1e-6)
        gain = p / (p + r)
        x, p = x + gain * (out - x), (1 - gain) * p


def test_linear_skip_adds_a_linear_map_of_the_step_input() -> None:
    torch.manual_seed(0)
    shape = InputShape(samples=2)
    skip = build_model(ModelConfig(hidden_size=4, linear_skip=True), shape)
    plain = build_model(ModelConfig(hidden_size=4), shape)
    plain.load_state_dict({k: v for k, v in skip.state_dict().items() if "skip" not in k})
    imu, prev = torch.randn(2, 5, 2, 6), torch.randn(2, 5, 3)
    assert skip.skip is not None
    linear = skip.skip(torch.cat([imu.flatten(2), prev], dim=-1))
    torch.testing.assert_close(skip(imu, prev), plain(imu, prev) + linear)


def test_fit_linear_recovers_a_linear_map() -> None:
    rng = np.random.default_rng(1)
    weights = rng.normal(size=(5, 2))
    series = []
    for _ in range(3):
        x = rng.normal(size=(40, 4))
        y = x @ weights[:-1] + weights[-1]
        y[3] = np.nan  # left out
        series.append((x, y))
    model = refs.fit_linear(series, ridge=0.0)
    np.testing.assert_allclose(model.weights, weights, rtol=1e-9, atol=1e-12)
    back = refs.LinearModel.from_dict(model.to_dict())
    np.testing.assert_allclose(back.predict(series[0][0][:2]), series[0][1][:2], rtol=1e-9)
    with pytest.raises(refs.ReferenceRowError, match="unknowns"):
        refs.fit_linear([(np.ones((2, 4)), np.ones((2, 2)))])


# --------------------------------------------------------------------------- end to end


def test_learning_runs_train_and_evaluate(
    anchored_run: Path, context_run: Path, tmp_path: Path
) -> None:
    pair, only = load_pair(anchored_run), load_pair(context_run)
    assert pair.anchor_noise is not None and not pair.context
    assert only.anchor_noise is None and only.context and only.shape.samples == 11
    result = evaluate_pairs([pair, only], out=tmp_path, plots=False)
    rows = {r["row"]: r for r in result.rows}
    test_set = bdata.open_split(pair.run.data, "test", stats=pair.stats)
    assert test_set is not None
    imu = test_set.sequence("D_w").imu("livox")
    label = np.hstack([imu.bias_acc, imu.bias_gyro])
    samples = np.hstack([imu.acc, imu.gyro])
    bounds = zip(imu.windows.start, imu.windows.stop, strict=True)
    means = np.array([samples[a : b + 1].mean(axis=0) for a, b in bounds])
    features = np.hstack([means, refs.running_mean(means)])
    kalman = refs.kalman_predict(label, imu.valid, pair.kalman)
    scored = refs.scored_windows(imu.valid)
    expected = {
        ROW_LINEAR_KALMAN: kalman + pair.linear["teacher-forced"].predict(features),
        ROW_LINEAR_IMU: pair.stats.bias_mean + pair.linear["imu-only"].predict(features),
    }
    true = result.sequences[0].predictions[ROW_TRUE_EFFECTIVE]
    for row, prediction in expected.items():
        got = result.sequences[0].predictions[row]
        np.testing.assert_allclose(got[scored], prediction[scored], rtol=1e-9, atol=1e-12)
        rms = np.sqrt(np.mean((prediction[scored, :3] - true[scored, :3]) ** 2))
        assert rows[row]["rmse_true_acc"] == pytest.approx(rms, rel=1e-9)
    assert rows[ROW_KALMAN]["feed"] == rows[ROW_LINEAR_KALMAN]["feed"] == "teacher-forced"
    runs: tuple[tuple[Feed, BaselinePair], ...] = (("teacher-forced", pair), ("imu-only", only))
    for feed, which in runs:
        inputs = load_sequence_inputs(test_set, "D_w", context=which.context)
        normalized = predict_sequence(
            which.models, inputs, feed=feed, history=HISTORY, anchor=which.anchor_noise
        )
        physical = np.asarray(pair.stats.denormalize_bias(normalized))
        np.testing.assert_allclose(
            result.sequences[0].predictions[f"lstm {feed}"][scored], physical[scored], rtol=1e-9
        )
        assert np.isfinite(rows[f"lstm {feed}"]["rmse_true_gyro"])
    assert "RMS vs true error" in (tmp_path / "eval.md").read_text()
