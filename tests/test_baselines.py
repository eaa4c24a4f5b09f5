"""Tests of the baselines package: models, training, inference, evaluation, tables, demo.

Numerics are checked against independent references: the positional encoding against its
formula, the LSTM against hand-written LSTM equations in numpy, Eq. 11 against numpy, the
stateful/autoregressive inference against plain step-by-step loops, the Delta-alpha rows
against ``helmetposer_data.metrics`` called directly. Training runs on the real
``HelmetPoserDataset`` over a small synthetic twin generated in a temporary folder.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines import data as bdata
from baselines.checkpoints import CheckpointError, load_checkpoint, load_pair
from baselines.evaluate import (
    ROW_DENOISED,
    ROW_NONE,
    ROW_ORACLE,
    ROW_PERSISTENCE,
    evaluate_pair,
)
from baselines.evaluate import main as evaluate_main
from baselines.inference import predict_sequence, valid_segments
from baselines.models import (
    LSTMBiasNet,
    ModelConfig,
    ModelError,
    SinusoidalPositionalEncoding,
    TransformerBiasNet,
    build_model,
)
from baselines.train import TrainConfig, TrainError, bias_loss, train
from baselines.train import main as train_main

TWIN_SEQUENCES = ["A_w", "B_r", "C_c", "D_w", "D_r"]
PROTOCOL = "train=A_w,B_r,C_c;val=D_w,D_r;test=D_w,D_r"
HISTORY = 12


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def twin_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic twin of five 40 s sequences, prepared once for the module."""
    from helmetposer_data import synthetic
    from helmetposer_data.dataset import HelmetPoserDataset

    root = tmp_path_factory.mktemp("twin")
    synthetic.generate_dataset(root / "raw", sequences=TWIN_SEQUENCES, duration_s=40)
    HelmetPoserDataset(root, sequences=TWIN_SEQUENCES, sample="window", normalize=False)
    return root


def tiny_config(root: Path, out: Path, model: str = "lstm", **kw: object) -> TrainConfig:
    values: dict = {
        "root": str(root), "out": str(out), "model": model, "protocol": PROTOCOL,
        "history": HISTORY, "epochs": 2, "batch_size": 4, "hidden_size": 16, "d_model": 16,
        "nhead": 2, "dim_feedforward": 32, "progress": False, "lr": 3e-3,
    }  # fmt: skip
    values.update(kw)
    return TrainConfig(**values)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def lstm_run(twin_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("lstm_run")
    train(tiny_config(twin_root, out, epochs=3))
    return out


@pytest.fixture(scope="module")
def transformer_run(twin_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("transformer_run")
    train(tiny_config(twin_root, out, model="transformer", epochs=2))
    return out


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
    config = ModelConfig(kind="lstm", window=3, hidden_size=5, num_layers=1)
    net = build_model(config).double()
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
    plain = build_model(ModelConfig(kind="lstm", window=2, hidden_size=4))
    residual = build_model(ModelConfig(kind="lstm", window=2, hidden_size=4, residual=True))
    residual.load_state_dict(plain.state_dict())
    imu, prev = torch.randn(2, 5, 2, 6), torch.randn(2, 5, 3)
    torch.testing.assert_close(residual(imu, prev), plain(imu, prev) + prev)


@pytest.mark.parametrize("causal_encoder", [True, False])
def test_transformer_never_sees_future_biases(causal_encoder: bool) -> None:
    torch.manual_seed(0)
    config = ModelConfig(kind="transformer", window=4, d_model=16, nhead=2,
                         dim_feedforward=32, transformer_dropout=0.0,
                         causal_encoder=causal_encoder)  # fmt: skip
    net = build_model(config).eval()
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


def test_transformer_decode_of_a_prefix_equals_the_full_forward() -> None:
    torch.manual_seed(2)
    net = build_model(ModelConfig(kind="transformer", window=4, d_model=16, nhead=2,
                                  dim_feedforward=32)).eval()  # fmt: skip
    imu, prev = torch.randn(1, 8, 4, 6), torch.randn(1, 8, 3)
    full = net(imu, prev)
    torch.testing.assert_close(net.decode(net.encode(imu), prev[:, :3]), full[:, :3])


def test_model_config_errors_say_what_to_fix() -> None:
    with pytest.raises(ModelError, match="divisible"):
        ModelConfig(kind="transformer", d_model=30, nhead=8)
    with pytest.raises(ModelError, match="lstm"):
        ModelConfig(kind="gru")  # type: ignore[arg-type]
    net = build_model(ModelConfig(window=10, hidden_size=8))
    with pytest.raises(ModelError, match="expected"):
        net(torch.zeros(1, 3, 5, 6), torch.zeros(1, 3, 3))
    assert ModelConfig.from_dict({**ModelConfig().to_dict(), "unknown": 1}) == ModelConfig()


def test_bias_loss_is_eq11() -> None:
    rng = np.random.default_rng(0)
    pred, target = rng.normal(size=(4, 7, 3)), rng.normal(size=(4, 7, 3))
    expected = np.mean(np.sum((pred - target) ** 2, axis=-1))
    got = bias_loss(torch.from_numpy(pred), torch.from_numpy(target)).item()
    assert got == pytest.approx(expected, rel=1e-12)


def test_valid_segments() -> None:
    valid = np.array([1, 1, 0, 1, 0, 0, 1, 1, 1], bool)
    assert valid_segments(valid) == [(0, 2), (3, 4), (6, 9)]
    assert valid_segments(np.zeros(3, bool)) == []


# --------------------------------------------------------------------------- data glue


def test_bias_scaler_uses_the_training_stats(twin_root: Path) -> None:
    config = bdata.DataConfig(root=str(twin_root), protocol=PROTOCOL, history=HISTORY)
    train_set = bdata.open_split(config, "train")
    scaler = bdata.BiasScaler.from_stats(train_set.stats)
    _, y = train_set[0]
    acc = scaler.normalize(y[..., :3], "acc").numpy()
    expected = (y[..., :3].numpy() - train_set.stats.bias_mean[:3]) / train_set.stats.bias_std[:3]
    np.testing.assert_allclose(acc, expected, rtol=1e-5, atol=1e-6)
    back = scaler.denormalize(scaler.normalize(y[..., 3:], "gyro"), "gyro")
    torch.testing.assert_close(back, y[..., 3:])
    with pytest.raises(bdata.BaselineDataError, match="std"):
        bdata.BiasScaler(np.zeros(6), np.zeros(6))


def test_protocol_helpers() -> None:
    spec = bdata.restrict_protocol("cross_imu", ["A_w", "B_r", "D_w", "D_c"])
    from helmetposer_data import splits

    protocol = splits.get_protocol(spec)
    assert protocol.train == ("A_w", "B_r")
    assert protocol.test == ("D_w", "D_c")
    assert (protocol.train_imu, protocol.test_imu) == ("livox", "vectornav")
    config = bdata.DataConfig(root="x", protocol=spec)
    assert bdata.split_imu(config, "test") == "vectornav"
    assert bdata.split_imu(config, "train") == "livox"
    with pytest.raises(bdata.BaselineDataError, match="--imu"):
        bdata.split_imu(bdata.DataConfig(root="x", protocol=spec, imu="vectornav"), "test")
    paper_on_vn = bdata.DataConfig(root="x", protocol="paper", imu="vectornav")
    assert bdata.split_imu(paper_on_vn, "test") == "vectornav"
    with pytest.raises(bdata.BaselineDataError, match="none of its train"):
        bdata.restrict_protocol("paper", ["D_w"])


def test_data_source_detects_the_synthetic_twin(twin_root: Path, tmp_path: Path) -> None:
    assert bdata.data_source(twin_root) == bdata.SYNTHETIC_LABEL
    real = tmp_path / "real"
    (real / "raw").mkdir(parents=True)
    (real / "raw" / "A_w.bag").write_bytes(b"")
    assert bdata.data_source(real) == bdata.REAL_LABEL
    assert bdata.available_sequences(real) == ["A_w"]


# --------------------------------------------------------------------------- training


def _losses_csv(out: Path) -> list[dict[str, float]]:
    with (out / "losses.csv").open() as handle:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def test_training_writes_checkpoints_curves_and_the_best_epoch(lstm_run: Path) -> None:
    rows = _losses_csv(lstm_run)
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    assert all(math.isfinite(r[k]) for r in rows for k in r)
    last = torch.load(lstm_run / "last.pt", weights_only=True)
    best = torch.load(lstm_run / "best.pt", weights_only=True)
    assert last["epoch"] == 3 and set(last["models"]) == {"acc", "gyro"}
    for target in ("acc", "gyro"):
        losses = [r[f"val_loss_{target}"] for r in rows]
        assert best["best"][target]["epoch"] == int(np.argmin(losses)) + 1
        assert best["best"][target]["val_loss"] == pytest.approx(min(losses))
    assert last["data"]["source"] == "synthetic twin"
    assert last["data"]["sequences"]["train"] == ["A_w", "B_r", "C_c"]
    if pytest.importorskip("matplotlib"):
        assert (lstm_run / "losses.png").stat().st_size > 0
    assert not list(lstm_run.glob("*.part"))


def test_best_validation_loss_recomputed_independently(lstm_run: Path) -> None:
    """Eq. 11 over the validation histories, re-aggregated in numpy from raw predictions."""
    pair = load_pair(lstm_run, "best")
    config = pair.data_config
    val = bdata.open_split(config, "val", stats=pair.stats)
    stats = val.stats
    for target, sl in (("acc", slice(0, 3)), ("gyro", slice(3, 6))):
        squared = []
        for i in range(len(val)):
            x, y = val[i]
            with torch.no_grad():
                pred = pair.models[target](x["imu"][None], x["prev_bias"][None, :, sl])[0]
            label = (y[:, sl].double().numpy() - stats.bias_mean[sl]) / stats.bias_std[sl]
            squared += list(np.sum((pred.double().numpy() - label) ** 2, axis=1))
        expected = pair.checkpoint["best"][target]["val_loss"]
        assert float(np.mean(squared)) == pytest.approx(expected, rel=1e-4)


def test_resume_continues_exactly_like_an_uninterrupted_run(
    twin_root: Path, tmp_path: Path
) -> None:
    for model in ("lstm", "transformer"):
        straight = tmp_path / f"{model}_straight"
        split = tmp_path / f"{model}_split"
        train(tiny_config(twin_root, straight, model, epochs=2, max_steps_per_epoch=3))
        train(tiny_config(twin_root, split, model, epochs=1, max_steps_per_epoch=3))
        train(tiny_config(twin_root, split, model, epochs=2, max_steps_per_epoch=3, resume=True))
        a = load_checkpoint(straight / "last.pt")
        b = load_checkpoint(split / "last.pt")
        assert b["epoch"] == 2 and len(b["history"]) == 2
        for target in ("acc", "gyro"):
            for key, value in a["models"][target].items():
                torch.testing.assert_close(b["models"][target][key], value, rtol=0, atol=0)
        assert [r["val_loss_acc"] for r in a["history"]] == [
            r["val_loss_acc"] for r in b["history"]
        ]


def test_resume_refuses_a_changed_architecture(twin_root: Path, tmp_path: Path) -> None:
    train(tiny_config(twin_root, tmp_path, epochs=1, max_steps_per_epoch=1))
    with pytest.raises(TrainError, match="hidden_size"):
        train(tiny_config(twin_root, tmp_path, epochs=2, hidden_size=8, resume=True))


def test_train_cli_quick(twin_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = train_main([
        "--root", str(twin_root), "--out", str(tmp_path), "--model", "lstm", "--protocol",
        PROTOCOL, "--history", str(HISTORY), "--quick", "--epochs", "1", "--no-progress",
    ])  # fmt: skip
    assert rc == 0
    payload = load_checkpoint(tmp_path / "best.pt")
    assert payload["train_config"]["quick"] is True
    assert payload["model_config"]["hidden_size"] == 32  # the quick override
    assert "trained lstm" in capsys.readouterr().out
    with pytest.warns(UserWarning, match="no lstm sample"):
        rc = train_main(["--root", str(twin_root), "--out", str(tmp_path / "x"), "--protocol",
                         "train=A_w;test=D_w", "--history", "500", "--no-progress"])  # fmt: skip
    assert rc == 2
    assert "shorter --history" in capsys.readouterr().err


def test_checkpoint_errors(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="train first"):
        load_pair(tmp_path)
    (tmp_path / "best.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="weights_only"):
        load_pair(tmp_path)


# --------------------------------------------------------------------------- inference


def _manual_lstm(net: LSTMBiasNet, imu: torch.Tensor, prev: torch.Tensor,
                 first: torch.Tensor | None) -> torch.Tensor:  # fmt: skip
    """Step by step; ``first`` given = autoregressive from that initial bias."""
    state, outputs = None, []
    step_prev = first
    for k in range(imu.shape[0]):
        if first is None:
            step_prev = prev[k]
        pred, state = net.forward_stateful(imu[k][None, None], step_prev[None, None], state)
        outputs.append(pred[0, 0])
        step_prev = pred[0, 0]
    return torch.stack(outputs)


def _manual_transformer(net: TransformerBiasNet, imu: torch.Tensor, prev: torch.Tensor,
                        first: torch.Tensor | None) -> torch.Tensor:  # fmt: skip
    """Blocks of HISTORY through the full forward; autoregressive re-runs the growing prefix."""
    outputs: list[torch.Tensor] = []
    for start in range(0, imu.shape[0], HISTORY):
        block = imu[start : start + HISTORY]
        if first is None:
            outputs += list(net(block[None], prev[start : start + HISTORY][None])[0])
            continue
        inputs = [first if not outputs else outputs[-1]]
        for k in range(block.shape[0]):
            pred = net(block[None, : k + 1], torch.stack(inputs)[None])[0, -1]
            outputs.append(pred)
            inputs.append(pred)
    return torch.stack(outputs)


@pytest.mark.parametrize("mode", ["teacher", "autoregressive"])
@pytest.mark.parametrize("which", ["lstm", "transformer"])
def test_predict_sequence_matches_step_by_step_loops(
    which: str, mode: str, lstm_run: Path, transformer_run: Path
) -> None:
    pair = load_pair(lstm_run if which == "lstm" else transformer_run)
    test_set = bdata.open_split(pair.data_config, "test", stats=pair.stats)
    tensors = test_set.sequence_tensors("D_w")
    tensors["valid"][30] = False  # a gap: teacher forcing restarts after it, AR runs through
    pred = predict_sequence(pair.models, tensors, pair.scaler, mode=mode, history=HISTORY)
    valid = tensors["valid"].numpy()
    assert np.isnan(pred["acc"][~valid]).all() and np.isfinite(pred["acc"][valid]).all()
    manual = _manual_lstm if which == "lstm" else _manual_transformer
    for target, sl in (("acc", slice(0, 3)), ("gyro", slice(3, 6))):
        net, mean, std = pair.models[target], pair.scaler.mean[sl], pair.scaler.std[sl]
        expected = np.full((len(valid), 3), np.nan)
        if mode == "teacher":
            for start, stop in valid_segments(valid):
                imu, prev = tensors["imu"][start:stop], tensors["prev_bias"][start:stop, sl]
                with torch.no_grad():
                    expected[start:stop] = manual(net, imu, prev, None).double().numpy()
        else:
            first_label = tensors["bias"][int(np.flatnonzero(valid)[0]), sl]
            with torch.no_grad():
                ref = manual(net, tensors["imu"], None, (first_label - mean) / std)
            expected[:] = ref.double().numpy()
        expected = expected * std.double().numpy() + mean.double().numpy()
        np.testing.assert_allclose(pred[target][valid], expected[valid], rtol=1e-4, atol=1e-6)


# --------------------------------------------------------------------------- evaluation


def test_evaluation_rows_agree_with_the_shared_metrics(lstm_run: Path, tmp_path: Path) -> None:
    from helmetposer_data.metrics import evaluate_correction, oracle_report

    pair = load_pair(lstm_run)
    result = evaluate_pair(pair, out=tmp_path, plots=True)
    rows = {(r["sequence"], r["row"]): r for r in result.rows}
    assert {s for s, _ in rows} == {"D_w", "D_r"}
    test_set = bdata.open_split(pair.data_config, "test", stats=pair.stats)
    for seq in ("D_w", "D_r"):
        imu = test_set.sequence(seq).imu("livox")
        assert rows[(seq, ROW_NONE)]["delta_alpha_reduction"] == pytest.approx(0.0, abs=1e-12)
        oracle = oracle_report(imu)
        assert rows[(seq, ROW_ORACLE)]["delta_alpha_reduction"] == pytest.approx(
            oracle.alpha_reduction, rel=1e-9
        )
        assert rows[(seq, ROW_ORACLE)]["loss_acc"] == pytest.approx(0.0, abs=1e-12)
        denoised = evaluate_correction(imu, imu.bias_acc_denoised, imu.bias_gyro_denoised)
        assert rows[(seq, ROW_DENOISED)]["delta_alpha_reduction"] == pytest.approx(
            denoised.alpha_reduction, rel=1e-9
        )
        # Persistence from the labels themselves: the previous valid window's bias.
        valid = imu.valid
        prev_acc, prev_gyro = np.zeros_like(imu.bias_acc), np.zeros_like(imu.bias_gyro)
        last = None
        for k in range(len(valid)):
            if last is not None:
                prev_acc[k], prev_gyro[k] = imu.bias_acc[last], imu.bias_gyro[last]
            if valid[k]:
                last = k
        persistence = evaluate_correction(imu, prev_acc, prev_gyro)
        assert rows[(seq, ROW_PERSISTENCE)]["delta_alpha_reduction"] == pytest.approx(
            persistence.alpha_reduction, rel=1e-5
        )
        # The network row: the shared metric applied to the network's predictions.
        tensors = test_set.sequence_tensors(seq)
        pred = predict_sequence(pair.models, tensors, pair.scaler, mode="teacher")
        use = valid & tensors["valid"].numpy()
        filled = {t: np.where(use[:, None], np.nan_to_num(p), 0.0) for t, p in pred.items()}
        network = evaluate_correction(imu, filled["acc"], filled["gyro"])
        assert rows[(seq, "lstm teacher-forced")]["delta_alpha_reduction"] == pytest.approx(
            network.alpha_reduction, rel=1e-9
        )
        label = (imu.bias_gyro[use] - pair.scaler.mean[3:].numpy()) / pair.scaler.std[3:].numpy()
        pred_n = (pred["gyro"][use] - pair.scaler.mean[3:].numpy()) / pair.scaler.std[3:].numpy()
        assert rows[(seq, "lstm teacher-forced")]["loss_gyro"] == pytest.approx(
            np.mean(np.sum((pred_n - label) ** 2, axis=1)), rel=1e-4
        )
        assert rows[(seq, "lstm autoregressive")]["n_windows"] == int(use.sum())
    assert (tmp_path / "eval.csv").is_file() and (tmp_path / "eval.md").is_file()
    assert "synthetic twin" in (tmp_path / "eval.md").read_text()
    if pytest.importorskip("matplotlib"):
        assert (tmp_path / "bias_D_w.png").is_file()
        assert (tmp_path / "delta_alpha_D_r.png").is_file()


def test_evaluate_cli(transformer_run: Path, tmp_path: Path,
                      capsys: pytest.CaptureFixture) -> None:  # fmt: skip
    rc = evaluate_main(["--checkpoint-dir", str(transformer_run), "--out", str(tmp_path),
                        "--sequences", "D_r", "--no-plots"])  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert "transformer teacher-forced" in text and "transformer autoregressive" in text
    with (tmp_path / "eval.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert {r["sequence"] for r in rows} == {"D_r"}
    assert len(rows) == 6
    assert evaluate_main(["--checkpoint-dir", str(tmp_path / "none")]) == 2


# --------------------------------------------------------------------------- tables, demo


def test_tables_quick_layout(twin_root: Path, tmp_path: Path) -> None:
    from baselines.tables import QUICK_SETTINGS, run_tables

    settings = QUICK_SETTINGS.__class__(
        **{**QUICK_SETTINGS.__dict__, "epochs": 1, "max_steps_per_epoch": 2,
           "max_history": HISTORY, "hidden_size": 8, "d_model": 8, "nhead": 2,
           "dim_feedforward": 16}
    )  # fmt: skip
    tables, md = run_tables(twin_root, tmp_path, settings, ["tb3", "tb4"])
    assert [t.label for t in tables] == ["tb3", "tb4"]
    text = md.read_text()
    assert "synthetic twin" in text and "Table 3" in text and "D1 (D_w)" in text
    tb3 = tables[0]
    assert tb3.header == ["Model", "D1 (D_w)", "D2 (D_r)"]
    assert len(tb3.rows) == 2 and all(" / " in cell for row in tb3.rows for cell in row[1:])
    assert any(r["row"] == "lstm teacher-forced" for r in tables[1].records)
    assert (tmp_path / "tables.csv").read_text().count("\n") > 4


def test_demo_end_to_end_on_a_prepared_twin(twin_root: Path, tmp_path: Path) -> None:
    from baselines.demo import DemoSettings, run_demo

    settings = DemoSettings(
        epochs=1, lstm_history=HISTORY, lstm_hidden=8, transformer_history=HISTORY,
        transformer_stride=HISTORY, d_model=8, nhead=2, dim_feedforward=16, progress=False,
    )  # fmt: skip
    result = run_demo(twin_root, tmp_path, settings)
    assert result.source == "synthetic twin"
    assert "D_w" in result.table and "lstm teacher-forced" in result.table
    assert "transformer autoregressive" in result.table
    assert (tmp_path / "demo.md").is_file() and (tmp_path / "demo.csv").is_file()
    assert set(result.evaluations) == {"lstm", "transformer"}


def test_tables_cli_on_present_data(twin_root: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture) -> None:  # fmt: skip
    from baselines.tables import main as tables_main

    rc = tables_main(["--root", str(twin_root), "--out", str(tmp_path), "--quick", "--tables",
                      "tb10,tb11", "--epochs", "1", "--max-steps-per-epoch", "1"])  # fmt: skip
    assert rc == 0
    text = capsys.readouterr().out
    assert "Table 10" in text and "Table 11" in text and "synthetic twin" in text
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "lstm_h6_cross_imu", "transformer_h6_cross_imu"
    ]  # fmt: skip
    records = list(csv.DictReader((tmp_path / "tables.csv").open()))
    assert {r["imu"] for r in records} == {"vectornav"}
    with pytest.raises(SystemExit):
        tables_main(["--root", str(twin_root), "--out", str(tmp_path), "--tables", "tb99"])
    assert "no table tb99; choose from tb3," in capsys.readouterr().err
