"""Unit tests of the baselines package without a dataset: config, models, references.

Numerics are checked against independent references: the positional encoding against its
formula, the LSTM against hand-written LSTM equations in numpy, Eq. 11 against numpy, the
Kalman reference against a hand-written scalar recursion (split from test_baselines.py).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
import torch

from baselines import references as refs
from baselines.config import (
    BaselineConfigError,
    ModelConfig,
    ModelKind,
    RunConfig,
    load_groundtruth_config,
    training_feeds,
)
from baselines.models import (
    InputShape,
    LSTMBiasNet,
    ModelError,
    SinusoidalPositionalEncoding,
    build_model,
)
from baselines.plots import matplotlib_available
from baselines.presets import PAPER, QUICK, demo_run
from baselines.train import bias_loss
from helmetposer_data.config import (
    ConfigError,
    GroundTruthConfig,
    SampleSettings,
    read_settings_file,
)

if TYPE_CHECKING:
    pass

TWIN_SEQUENCES = ["A_w", "B_r", "C_c", "D_w", "D_r"]
KINDS: tuple[ModelKind, ...] = ("lstm", "transformer")
PROTOCOL = "train=A_w,B_r;val=C_c;test=D_w,D_r"
HISTORY = 12


# --------------------------------------------------------------------------- config


def test_presets_derive_from_one_default() -> None:
    assert QUICK.data == PAPER.data
    assert QUICK.model == replace(
        PAPER.model, hidden_size=32, d_model=32, nhead=4, dim_feedforward=64
    )
    assert QUICK.optim == replace(PAPER.optim, epochs=2, batch_size=16, max_steps_per_epoch=25)
    demo = demo_run("transformer")
    assert demo.data.groundtruth == PAPER.data.groundtruth and demo.model.head == "residual"
    assert (demo.data.sample.resolved_history, demo.data.sample.resolved_stride) == (50, 25)
    assert PAPER.model.head == "residual"


def test_run_config_round_trip_and_errors(tmp_path: Path) -> None:
    gt = GroundTruthConfig(gravity=9.81, window_intervals=50, vicon_smoothing_hz=(5.0, None))
    config = PAPER.with_kind("transformer", history=20).with_data(
        groundtruth=gt, feed="imu-only", sample=SampleSettings("transformer", input_window="all")
    )
    back = RunConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert back == config and back.data.groundtruth.vicon_smoothing_hz == (5.0, None)
    assert config.data.step_samples == 51 and not config.data.bias_input
    with pytest.raises(BaselineConfigError, match="with_kind"):
        replace(PAPER, model=replace(PAPER.model, kind="transformer"))
    with pytest.raises(BaselineConfigError, match="unknown ModelConfig keys"):
        RunConfig.from_dict({**PAPER.to_dict(), "model": {"width": 3}})
    with pytest.raises(BaselineConfigError, match="divisible"):
        ModelConfig(kind="transformer", d_model=30, nhead=8)
    with pytest.raises(BaselineConfigError, match="feed"):
        PAPER.with_data(feed="peek")
    with pytest.raises(BaselineConfigError, match="two-sided"):
        PAPER.with_data(sample=SampleSettings("lstm", label="denoised_track"))
    assert PAPER.with_data(sample=SampleSettings("lstm", label="denoised_track"), feed="imu-only")
    assert training_feeds(["autoregressive", "imu-only"]) == ["teacher-forced", "imu-only"]
    plain = tmp_path / "gt.json"
    plain.write_text(json.dumps(gt.to_dict()))
    slot = tmp_path / "settings.json"
    slot.write_text(json.dumps({"fingerprint": gt.fingerprint(), "settings": gt.to_dict()}))
    assert read_settings_file(plain) == gt == read_settings_file(slot)
    with pytest.raises(ConfigError, match=r"missing\.json: cannot read the settings file"):
        read_settings_file(tmp_path / "missing.json")
    with pytest.warns(DeprecationWarning, match="read_settings_file"):
        assert load_groundtruth_config(plain) == gt
    plain.write_text(json.dumps({**gt.to_dict(), "gravty": 9.8}))
    with pytest.raises(ConfigError, match=r"gt.json: .*gravty.*another version"):
        read_settings_file(plain)


# --------------------------------------------------------------------------- models


def test_positional_encoding_matches_the_formula() -> None:
    d_model, max_len = 6, 7
    pe = SinusoidalPositionalEncoding(d_model, max_len)
    out = pe(torch.zeros(1, max_len, d_model))[0].double().numpy()
    expected = np.zeros((max_len, d_model))
    for pos in range(max_len):
        for i in range(0, d_model, 2):
            angle = pos / 10000 ** (i / d_model)
            expected[pos, i] = math.sin(angle)
            expected[pos, i + 1] = math.cos(angle)
    np.testing.assert_allclose(out, expected, atol=1e-6)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def test_lstm_matches_hand_written_equations_with_carried_state() -> None:
    torch.manual_seed(0)
    config = ModelConfig(kind="lstm", hidden_size=5, num_layers=1, head="plain")
    net = build_model(config, InputShape(samples=3)).double()
    assert isinstance(net, LSTMBiasNet)
    imu = torch.randn(1, 4, 3, 6, dtype=torch.float64)
    prev = torch.randn(1, 4, 3, dtype=torch.float64)
    # Two calls with the state handed over must equal one pass over the 4 steps.
    first, state = net.forward_stateful(imu[:, :2], prev[:, :2])
    second, _ = net.forward_stateful(imu[:, 2:], prev[:, 2:], state)
    got = torch.cat([first, second], dim=1)[0].detach().numpy()

    p = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    h, c = np.zeros(5), np.zeros(5)
    expected = []
    for k in range(4):
        x = np.concatenate([imu[0, k].numpy().reshape(-1), prev[0, k].numpy()])
        gates = p["lstm.weight_ih_l0"] @ x + p["lstm.bias_ih_l0"]
        gates += p["lstm.weight_hh_l0"] @ h + p["lstm.bias_hh_l0"]
        i, f, g, o = np.split(gates, 4)
        c = _sigmoid(f) * c + _sigmoid(i) * np.tanh(g)
        h = _sigmoid(o) * np.tanh(c)
        expected.append(p["head.weight"] @ h + p["head.bias"])
    np.testing.assert_allclose(got, np.array(expected), rtol=1e-10, atol=1e-12)


def test_residual_head_adds_the_previous_bias() -> None:
    torch.manual_seed(1)
    shape = InputShape(samples=2)
    plain = build_model(ModelConfig(kind="lstm", hidden_size=4, head="plain"), shape)
    residual = build_model(ModelConfig(kind="lstm", hidden_size=4, head="residual"), shape)
    residual.load_state_dict(plain.state_dict())
    imu, prev = torch.randn(2, 5, 2, 6), torch.randn(2, 5, 3)
    torch.testing.assert_close(residual(imu, prev), plain(imu, prev) + prev)


@pytest.mark.parametrize("kind", ["lstm", "transformer"])
def test_imu_only_networks_read_no_bias(kind: ModelKind) -> None:
    torch.manual_seed(3)
    config = ModelConfig(
        kind=kind,
        hidden_size=4,
        d_model=8,
        nhead=2,
        dim_feedforward=16,
        dropout=0.0,
    )
    net = build_model(config, InputShape(samples=2, bias_input=False)).eval()
    imu = torch.randn(2, 5, 2, 6)
    out = net(imu)
    torch.testing.assert_close(net(imu, torch.randn(2, 5, 3)), out)  # ignored if given
    assert not net.residual and out.shape == (2, 5, 3)
    if kind == "lstm":
        assert net.lstm.input_size == 12  # type: ignore[union-attr]


@pytest.mark.parametrize("causal_encoder", [True, False])
def test_transformer_never_sees_future_biases(causal_encoder: bool) -> None:
    torch.manual_seed(0)
    config = ModelConfig(
        kind="transformer",
        d_model=16,
        nhead=2,
        dim_feedforward=32,
        dropout=0.0,
        causal_encoder=causal_encoder,
        head="plain",
    )
    net = build_model(config, InputShape(samples=4)).eval()
    imu, prev = torch.randn(2, 9, 4, 6), torch.randn(2, 9, 3)
    base = net(imu, prev)
    later_bias = prev.clone()
    later_bias[:, 5:] += 3.0
    changed = net(imu, later_bias)
    torch.testing.assert_close(changed[:, :5], base[:, :5])
    assert (changed[:, 5:] - base[:, 5:]).abs().max() > 1e-3
    later_imu = imu.clone()
    later_imu[:, 5:] += 3.0
    moved = (net(later_imu, prev)[:, :5] - base[:, :5]).abs().max().item()
    if causal_encoder:
        assert moved < 1e-5
    else:
        assert moved > 1e-4  # the encoder attends to every window of the history


def test_model_input_errors_say_what_to_fix() -> None:
    net = build_model(ModelConfig(hidden_size=8), InputShape(samples=10))
    with pytest.raises(ModelError, match="expected"):
        net(torch.zeros(1, 3, 5, 6), torch.zeros(1, 3, 3))
    with pytest.raises(ModelError, match="prev_bias"):
        net(torch.zeros(1, 3, 10, 6))
    assert InputShape.from_dict(InputShape(7, False).to_dict()) == InputShape(7, False)


def test_bias_loss_is_eq11() -> None:
    rng = np.random.default_rng(0)
    pred, target = rng.normal(size=(4, 7, 3)), rng.normal(size=(4, 7, 3))
    expected = np.mean(np.sum((pred - target) ** 2, axis=-1))
    got = bias_loss(torch.from_numpy(pred), torch.from_numpy(target)).item()
    assert got == pytest.approx(expected, rel=1e-12)


# --------------------------------------------------------------------------- references


def test_simple_references_on_a_constructed_series() -> None:
    label = np.array([[9.0], [1.0], [2.0], [5.0], [4.0], [7.0]])
    valid = np.array([False, True, True, False, True, True])
    np.testing.assert_array_equal(refs.scored_windows(valid), [0, 0, 1, 0, 0, 1])
    np.testing.assert_array_equal(
        refs.persistence(label, valid)[:, 0], [np.nan, np.nan, 1.0, 2.0, 2.0, 4.0]
    )
    np.testing.assert_array_equal(
        refs.hold_first(label, valid)[:, 0], [np.nan, np.nan, 1.0, 1.0, 1.0, 1.0]
    )
    np.testing.assert_array_equal(refs.training_mean(np.array([1.0, 2.0]), 2), [[1, 2], [1, 2]])
    values = np.arange(12.0).reshape(6, 2)
    means = refs.window_means(values, np.array([0, 2]), np.array([2, 5]))
    np.testing.assert_allclose(means, [values[0:3].mean(0), values[2:6].mean(0)])
    stamps = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(refs.match_stamps(np.array([0.9, 2.1]), stamps, 0.2), [1, 2])
    assert refs.match_stamps(np.array([1.5]), stamps, 0.2) is None


def test_kalman_filter_equals_a_hand_computed_scalar_recursion() -> None:
    z = [1.0, 1.5, 0.5, 2.0, 2.5]
    valid = np.array([True, True, False, True, True])
    q, r = 0.2, 0.5
    got = refs.kalman_predict(
        np.array(z)[:, None], valid, refs.KalmanNoise(np.array([q]), np.array([r]))
    )[:, 0]
    # By hand: start at z0 with P = r; predict P += q; update with the gain P / (P + r).
    x, p = 1.0, 0.5
    p += q  # 0.7, predict k=1
    assert got[1] == pytest.approx(x)
    gain = p / (p + r)  # 0.7 / 1.2
    x, p = x + gain * (1.5 - x), (1 - gain) * p
    p += q  # k=2: missing measurement
    assert got[2] == pytest.approx(x)
    p += q  # k=3
    assert got[3] == pytest.approx(x)
    gain = p / (p + r)
    x, p = x + gain * (2.0 - x), (1 - gain) * p
    assert got[4] == pytest.approx(x)
    assert math.isnan(got[0])
    # r = 0 is persistence.
    zero = refs.kalman_predict(
        np.array(z)[:, None], np.ones(5, bool), refs.KalmanNoise(np.array([q]), np.array([0.0]))
    )
    np.testing.assert_allclose(zero[1:, 0], z[:-1])


def test_random_walk_noise_fit_recovers_the_simulated_noise() -> None:
    rng = np.random.default_rng(4)
    q, r = np.array([0.04, 1e-4]), np.array([0.25, 4e-4])
    series = []
    for _ in range(20):
        x = np.cumsum(rng.normal(size=(2000, 2)) * np.sqrt(q), axis=0)
        z = x + rng.normal(size=x.shape) * np.sqrt(r)
        valid = rng.random(2000) > 0.02
        series.append((z, valid))
    noise = refs.fit_random_walk(series)
    np.testing.assert_allclose(noise.q, q, rtol=0.15)
    np.testing.assert_allclose(noise.r, r, rtol=0.1)
    with pytest.raises(refs.ReferenceRowError, match="consecutive"):
        refs.fit_random_walk([(np.ones((3, 1)), np.array([True, False, True]))])


@pytest.mark.skipif(not matplotlib_available(), reason="matplotlib not installed")
def test_plot_legends_cover_no_panel(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from baselines import plots

    figures: list = []

    def keep(fig: object, path: Path) -> Path:
        fig.canvas.draw()  # type: ignore[attr-defined]
        renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        legend = fig.legends[0].get_window_extent(renderer)  # type: ignore[attr-defined]
        panels = [ax.get_window_extent(renderer) for ax in fig.axes]  # type: ignore[attr-defined]
        figures.append((legend, panels, [ax.get_lines() for ax in fig.axes]))  # type: ignore[attr-defined]
        return path

    monkeypatch.setattr(plots, "_save", keep)
    k = 40
    t = np.arange(k) * 0.5
    series = {"acc": np.zeros((k, 3)), "gyro": np.zeros((k, 3))}
    rows = {f"row {i}": series for i in range(5)}
    plots.plot_bias(t, series, rows, tmp_path / "b.png", twin_truth=series)
    values = {f"row {i}": np.full(k, 0.01 * (i + 1)) for i in range(6)}
    plots.plot_delta_alpha(t, values, tmp_path / "d.png")
    assert len(figures) == 2
    for legend, panels, _ in figures:
        assert all(not legend.overlaps(p) for p in panels)
    # the twin's truth is drawn in every bias panel; the Δα lines are running sums
    assert all(any(line.get_linestyle() == "--" for line in lines) for lines in figures[0][2])
    last = {line.get_label(): line.get_ydata()[-1] for line in figures[1][2][0]}
    assert np.isclose(last["row 0"], 0.01 * k) and np.isclose(last["row 5"], 0.06 * k)


def test_selection_protocols_validate_on_c_and_never_name_d() -> None:
    """benchmarks/select_baselines.py: both sizes train without C and D, validate on C."""
    from baselines.presets import demo_base
    from benchmarks.select_baselines import DEMO_SUBJECTS, SUBJECTS, _base, protocol

    for subjects in (SUBJECTS, DEMO_SUBJECTS):
        fields = dict(part.split("=", 1) for part in protocol(subjects).split(";"))
        train = fields["train"].split(",")
        assert "D_" not in protocol(subjects)
        assert not any(s.startswith("C_") for s in train)
        assert {s[0] for s in train} == set(subjects.replace(",", "")) - {"C"}
        assert fields["val"] == fields["test"] == "C_w,C_r,C_c"
    assert _base(6, "demo", "transformer") == demo_base("transformer")
    assert _base(6).optim.epochs == 6 and _base(6).model.hidden_size == QUICK.model.hidden_size
