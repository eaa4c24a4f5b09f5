"""Tests of the baselines package: config, models, references, inference, training, evaluation.

Numerics are checked against independent references: the positional encoding against its
formula, the LSTM against hand-written LSTM equations in numpy, Eq. 11 against numpy, the
Kalman reference against a hand-written scalar recursion, the sliding-history and
autoregressive inference against plain step-by-step loops, the Delta-alpha rows against
``helmetposer_data.metrics`` called directly. Training runs on the real ``HelmetPoserDataset``
over a small synthetic twin generated in a temporary folder.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np
import pytest
import torch

from baselines import data as bdata
from baselines import references as refs
from baselines.checkpoints import CheckpointError, load_checkpoint, load_pair
from baselines.config import (
    ModelConfig,
    ModelKind,
    RunConfig,
)
from baselines.evaluate import (
    REFERENCE_ROWS,
    ROW_DENOISED,
    ROW_HOLD_FIRST,
    ROW_KALMAN,
    ROW_NONE,
    ROW_ORACLE,
    ROW_PERSISTENCE,
    ROW_TRAIN_MEAN,
    ROW_TRUE,
    evaluate_main,
    evaluate_pairs,
)
from baselines.inference import (
    SequenceInputs,
    load_sequence_inputs,
    predict_sequence,
    sliding_starts,
)
from baselines.models import (
    InputShape,
    LSTMBiasNet,
    build_model,
)
from baselines.presets import PAPER
from baselines.train import TrainError, feed_loss, train, train_main
from helmetposer_data.config import (
    GroundTruthConfig,
)

#: matplotlib is optional: without it no plots are written (and none are checked).
HAS_MATPLOTLIB = importlib.util.find_spec("matplotlib") is not None

if TYPE_CHECKING:
    from helmetposer_data.cache import PreparedImu
    from helmetposer_data.metrics import LabelledWindows

TWIN_SEQUENCES = ["A_w", "B_r", "C_c", "D_w", "D_r"]
KINDS: tuple[ModelKind, ...] = ("lstm", "transformer")
PROTOCOL = "train=A_w,B_r;val=C_c;test=D_w,D_r"
HISTORY = 12


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def twin_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic twin of five 40 s sequences, prepared once for the module."""
    from helmetposer_data import synthetic
    from helmetposer_data.prepare import ensure_prepared

    root = tmp_path_factory.mktemp("twin")
    synthetic.generate_dataset(root / "raw", sequences=TWIN_SEQUENCES, duration_s=40)
    ensure_prepared(root, TWIN_SEQUENCES, workers=2)
    return root


def tiny_config(root: Path, out: Path, model: str = "lstm", **optim: object) -> RunConfig:
    base = PAPER.with_kind(model, history=HISTORY)  # type: ignore[arg-type]
    config = base.with_data(root=str(root), protocol=PROTOCOL)
    config = config.with_model(hidden_size=16, d_model=16, nhead=2, dim_feedforward=32)
    config = config.with_optim(**{"epochs": 2, "batch_size": 4, "lr": 3e-3, **optim})
    return replace(config, out=str(out), progress=False)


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


@pytest.fixture(scope="module")
def imu_only_run(twin_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("imu_only_run")
    train(replace(tiny_config(twin_root, out).with_data(feed="imu-only"), out=str(out)))
    return out


# --------------------------------------------------------------------------- data glue


def test_protocol_helpers() -> None:
    spec = bdata.restrict_protocol("cross_imu", ["A_w", "B_r", "C_w", "D_w", "D_c"])
    from helmetposer_data import splits

    protocol = splits.get_protocol(spec)
    assert protocol.train == ("A_w", "B_r") and protocol.val == ("C_w",)
    assert protocol.test == ("D_w", "D_c")
    assert (protocol.train_imu, protocol.val_imu, protocol.test_imu) == (
        "livox",
        "vectornav",
        "vectornav",
    )
    config = PAPER.data.__class__(root="x", protocol=spec)
    assert bdata.split_imu(config, "test") == "vectornav"
    assert bdata.split_imu(config, "train") == "livox"
    assert bdata.sample_settings(config).frame == "helmet"
    with pytest.raises(bdata.BaselineDataError, match="--imu"):
        bdata.split_imu(replace(config, imu="vectornav"), "test")
    paper_on_vn = replace(config, protocol="paper", imu="vectornav")
    assert bdata.split_imu(paper_on_vn, "train") == "vectornav"
    assert bdata.sample_settings(paper_on_vn).frame == "imu"
    with pytest.raises(bdata.BaselineDataError, match="none of its train"):
        bdata.restrict_protocol("paper", ["D_w"])
    without_val = splits.get_protocol(bdata.restrict_protocol("paper", ["A_w", "D_w"]))
    assert without_val.val == () and not without_val.selected_on_test


def test_data_source_detects_the_synthetic_twin(twin_root: Path, tmp_path: Path) -> None:
    assert bdata.data_source(twin_root) == bdata.SYNTHETIC_LABEL
    real = tmp_path / "real"
    (real / "raw").mkdir(parents=True)
    (real / "raw" / "A_w.bag").write_bytes(b"")
    assert bdata.data_source(real) == bdata.REAL_LABEL
    assert bdata.available_sequences(real) == ["A_w"]
    assert bdata.available_sequences(twin_root) == TWIN_SEQUENCES


# --------------------------------------------------------------------------- training


def _losses_csv(out: Path) -> list[dict[str, float]]:
    with (out / "losses.csv").open() as handle:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def test_training_writes_checkpoints_curves_and_the_best_epoch(lstm_run: Path) -> None:
    rows = _losses_csv(lstm_run)
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    assert all(math.isfinite(r[k]) for r in rows for k in r)
    last = load_checkpoint(lstm_run / "last.pt")
    best = load_checkpoint(lstm_run / "best.pt")
    assert last["epoch"] == 3 and set(cast(dict[str, object], last["models"])) == {"acc", "gyro"}
    for target in ("acc", "gyro"):
        losses = [r[f"val_loss_{target}"] for r in rows]
        assert best["best"][target]["epoch"] == int(np.argmin(losses)) + 1  # type: ignore[index]
        assert best["best"][target]["val_loss"] == pytest.approx(min(losses))  # type: ignore[index]
    data = last["data"]
    assert data["source"] == "synthetic twin"  # type: ignore[index]
    assert data["sequences"] == {"train": ["A_w", "B_r"], "val": ["C_c"]}  # type: ignore[index]
    assert best["selected_on"] == "validation"
    assert RunConfig.from_dict(best["run_config"]).data.groundtruth == GroundTruthConfig()  # type: ignore[arg-type]
    if HAS_MATPLOTLIB:  # the plots are optional (extra "plots"); the asserts above ran
        assert (lstm_run / "losses.png").stat().st_size > 0
    assert not list(lstm_run.glob(".*tmp"))


def _manual_sliding(
    net: torch.nn.Module,
    inputs: SequenceInputs,
    history: int,
    bias: bool,
    sl: slice,
    extent: np.ndarray | None = None,
) -> np.ndarray:
    """Each window of ``extent`` (default the scored ones): a fresh forward over its own
    history inside its run of ``extent`` windows, the last output."""
    extent = inputs.scored if extent is None else extent
    out = np.full((len(extent), 3), np.nan)
    for k in np.flatnonzero(extent):
        start = k
        while start - 1 >= 0 and extent[start - 1] and k - (start - 1) < history:
            start -= 1
        imu = inputs.imu[start : k + 1][None]
        prev = inputs.label[start - 1 : k, sl][None].float() if bias else None
        with torch.no_grad():
            out[k] = net(imu, prev)[0, -1].double().numpy()
    return out


def test_best_validation_loss_recomputed_independently(lstm_run: Path) -> None:
    """Eq. 11 over the validation sequence's scored windows, from step-by-step predictions."""
    pair = load_pair(lstm_run, "best")
    val = bdata.open_split(pair.run.data, "val", stats=pair.stats)
    assert val is not None
    inputs = load_sequence_inputs(val, "C_c")
    for target, sl in (("acc", slice(0, 3)), ("gyro", slice(3, 6))):
        pred = _manual_sliding(pair.models[target], inputs, HISTORY, True, sl)
        label = inputs.label[:, sl].double().numpy()
        use = inputs.scored
        expected = float(np.mean(np.sum((pred[use] - label[use]) ** 2, axis=1)))
        saved = pair.checkpoint["best"][target]["val_loss"]  # type: ignore[index]
        assert saved == pytest.approx(expected, rel=1e-4)
    again = feed_loss(pair.models, [inputs], feed="teacher-forced", history=HISTORY)
    assert again["acc"] == pytest.approx(pair.checkpoint["best"]["acc"]["val_loss"], rel=1e-5)  # type: ignore[index]


def test_groundtruth_settings_reach_training(twin_root: Path, tmp_path: Path) -> None:
    from helmetposer_data.layout import DatasetRoot

    settings = GroundTruthConfig(window_intervals=50)
    config = tiny_config(twin_root, tmp_path / "run", epochs=1, max_steps_per_epoch=2)
    config = replace(config.with_data(groundtruth=settings, protocol="train=A_w;val=C_c;test=D_w"))
    train(config)
    root = DatasetRoot(twin_root)
    assert {"A_w", "C_c"} <= set(
        next(s for s in root.slots() if s.fingerprint == settings.fingerprint()).sequences
    )
    pair = load_pair(tmp_path / "run")
    assert pair.run.data.groundtruth == settings
    manifest = json.loads((tmp_path / "run" / "run.json").read_text())
    assert manifest["run_config"]["data"]["groundtruth"]["window_intervals"] == 50
    default = root.prepared("A_w", GroundTruthConfig())
    assert default.is_file() and default != root.prepared("A_w", settings)


def test_resume_continues_exactly_like_an_uninterrupted_run(
    twin_root: Path, tmp_path: Path
) -> None:
    for model in ("lstm", "transformer"):
        straight = tmp_path / f"{model}_straight"
        split = tmp_path / f"{model}_split"
        train(tiny_config(twin_root, straight, model, epochs=2, max_steps_per_epoch=3))
        train(tiny_config(twin_root, split, model, epochs=1, max_steps_per_epoch=3))
        train(
            replace(
                tiny_config(twin_root, split, model, epochs=2, max_steps_per_epoch=3), resume=True
            )
        )
        a = load_checkpoint(straight / "last.pt")
        b = load_checkpoint(split / "last.pt")
        assert b["epoch"] == 2 and len(b["history"]) == 2  # type: ignore[arg-type]
        for target in ("acc", "gyro"):
            for key, value in a["models"][target].items():  # type: ignore[index]
                torch.testing.assert_close(b["models"][target][key], value, rtol=0, atol=0)  # type: ignore[index]
        assert [r["val_loss_acc"] for r in a["history"]] == [  # type: ignore[attr-defined]
            r["val_loss_acc"]
            for r in b["history"]  # type: ignore[attr-defined]
        ]


def test_resume_refuses_a_changed_architecture(twin_root: Path, tmp_path: Path) -> None:
    train(tiny_config(twin_root, tmp_path, epochs=1, max_steps_per_epoch=1))
    changed = replace(
        tiny_config(twin_root, tmp_path, epochs=2).with_model(hidden_size=8), resume=True
    )
    with pytest.raises(TrainError, match="hidden_size"):
        train(changed)


def test_train_cli_quick(twin_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = train_main(
        [
            "--root",
            str(twin_root),
            "--out",
            str(tmp_path),
            "--model",
            "lstm",
            "--protocol",
            PROTOCOL,
            "--history",
            str(HISTORY),
            "--quick",
            "--epochs",
            "1",
            "--no-progress",
            "--window-intervals",
            "100",
            "--input-window",
            "pooled",
        ]
    )
    assert rc == 0
    payload = load_checkpoint(tmp_path / "best.pt")
    run = RunConfig.from_dict(payload["run_config"])  # type: ignore[arg-type]
    assert run.model.hidden_size == 32  # the quick preset
    assert run.data.sample.input_window == "pooled" and run.optim.epochs == 1
    assert "trained lstm" in capsys.readouterr().out
    with pytest.warns(UserWarning, match="no lstm sample"):
        rc = train_main(
            [
                "--root",
                str(twin_root),
                "--out",
                str(tmp_path / "x"),
                "--protocol",
                "train=A_w;test=D_w",
                "--history",
                "500",
                "--no-progress",
            ]
        )
    assert rc == 2
    assert "shorter --history" in capsys.readouterr().err


def test_checkpoint_errors(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="train first"):
        load_pair(tmp_path)
    (tmp_path / "best.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="weights_only"):
        load_pair(tmp_path)


# --------------------------------------------------------------------------- inference


def test_sliding_starts() -> None:
    scored = np.array([0, 1, 1, 1, 1, 0, 1, 1], bool)
    np.testing.assert_array_equal(sliding_starts(scored, 3), [-1, 1, 1, 1, 2, -1, 6, 6])


def _manual_autoregressive(
    net: torch.nn.Module, inputs: SequenceInputs, history: int, sl: slice
) -> np.ndarray:
    """The label of the first valid window, then own predictions; fresh history each step."""
    first = int(np.flatnonzero(inputs.valid)[0])
    steps = len(inputs.valid)
    fed = torch.zeros(steps, 3)
    out = np.full((steps, 3), np.nan)
    carried = inputs.label[first, sl].float()
    for k in range(first + 1, steps):
        fed[k] = carried
        lo = max(first + 1, k - history + 1)
        with torch.no_grad():
            carried = net(inputs.imu[None, lo : k + 1], fed[None, lo : k + 1])[0, -1]
        out[k] = carried.double().numpy()
    return out


@pytest.mark.parametrize("feed", ["teacher-forced", "autoregressive"])
@pytest.mark.parametrize("which", ["lstm", "transformer"])
def test_predict_sequence_matches_step_by_step_loops(
    which: str, feed: str, lstm_run: Path, transformer_run: Path
) -> None:
    pair = load_pair(lstm_run if which == "lstm" else transformer_run)
    test_set = bdata.open_split(pair.run.data, "test", stats=pair.stats)
    assert test_set is not None
    inputs = load_sequence_inputs(test_set, "D_w")
    valid = inputs.valid.copy()
    valid[30] = False  # a gap: teacher forcing restarts after it, AR runs through
    inputs = replace(inputs, valid=valid, scored=refs.scored_windows(valid))
    pred = predict_sequence(pair.models, inputs, feed=feed, history=HISTORY)  # type: ignore[arg-type]
    assert np.isnan(pred[30]).all() == (feed == "teacher-forced")
    assert np.isfinite(pred[inputs.scored]).all()
    for target, sl in (("acc", slice(0, 3)), ("gyro", slice(3, 6))):
        net = pair.models[target]
        if feed == "teacher-forced":
            expected = _manual_sliding(net, inputs, HISTORY, True, sl)
            assert np.isnan(pred[~inputs.scored, sl]).all()
        else:
            expected = _manual_autoregressive(net, inputs, HISTORY, sl)
        use = inputs.scored
        np.testing.assert_allclose(pred[use, sl], expected[use], rtol=1e-4, atol=1e-5)
    if which == "lstm" and feed == "autoregressive":
        # Within the first history the sliding chain equals one stateful step-by-step pass.
        first = int(np.flatnonzero(inputs.valid)[0])
        net = pair.models["acc"]
        assert isinstance(net, LSTMBiasNet)
        state, prev, stateful = None, inputs.label[first, :3].float()[None, None], []
        for k in range(first + 1, first + 1 + HISTORY):
            with torch.no_grad():
                out, state = net.forward_stateful(inputs.imu[None, k : k + 1], prev, state)
            stateful.append(out[0, 0].double().numpy())
            prev = out
        np.testing.assert_allclose(
            pred[first + 1 : first + 1 + HISTORY, :3], stateful, rtol=1e-4, atol=1e-5
        )


@pytest.mark.parametrize(
    ("kind", "causal"), [("lstm", True), ("transformer", True), ("transformer", False)]
)
def test_sliding_histories_of_untrained_networks(kind: ModelKind, causal: bool) -> None:
    """The batched sliding histories (with the causal prefix pass) equal one pass per window."""
    torch.manual_seed(5)
    config = ModelConfig(
        kind=kind,
        hidden_size=8,
        d_model=8,
        nhead=2,
        dim_feedforward=16,
        dropout=0.0,
        causal_encoder=causal,
    )
    models = {t: build_model(config, InputShape(samples=3)).eval() for t in ("acc", "gyro")}
    valid = np.ones(40, bool)
    valid[[0, 17, 18]] = False
    inputs = SequenceInputs(
        torch.randn(40, 3, 6), torch.randn(40, 6).double(), valid, refs.scored_windows(valid)
    )
    pred = predict_sequence(models, inputs, feed="teacher-forced", history=6)
    expected = _manual_sliding(models["gyro"], inputs, 6, True, slice(3, 6))
    np.testing.assert_allclose(
        pred[inputs.scored, 3:], expected[inputs.scored], rtol=1e-5, atol=1e-6
    )
    assert np.isnan(pred[~inputs.scored]).all()


def test_imu_only_prediction(imu_only_run: Path) -> None:
    pair = load_pair(imu_only_run)
    assert not pair.shape.bias_input and pair.run.data.feed == "imu-only"
    test_set = bdata.open_split(pair.run.data, "test", stats=pair.stats)
    assert test_set is not None
    inputs = load_sequence_inputs(test_set, "D_r")
    pred = predict_sequence(pair.models, inputs, feed="imu-only", history=HISTORY)
    # deployable: histories run through Vicon gaps (runs of finite IMU windows), every
    # window with a finite IMU input is predicted, whatever the ground truth's validity
    finite = np.asarray(inputs.finite, bool)
    expected = _manual_sliding(pair.models["gyro"], inputs, HISTORY, False, slice(3, 6), finite)
    np.testing.assert_allclose(pred[finite, 3:], expected[finite], rtol=1e-4, atol=1e-5)
    assert np.isfinite(pred[finite]).all()
    assert (finite & ~inputs.scored).any()  # the sequence has windows the labels do not cover
    blind = replace(inputs, valid=np.zeros_like(inputs.valid), scored=np.zeros_like(finite))
    again = predict_sequence(pair.models, blind, feed="imu-only", history=HISTORY)
    np.testing.assert_allclose(again[finite], pred[finite], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="without a bias input"):
        predict_sequence(pair.models, inputs, feed="teacher-forced", history=HISTORY)


# --------------------------------------------------------------------------- evaluation


def test_evaluation_rows_agree_with_the_shared_metrics(
    lstm_run: Path, imu_only_run: Path, tmp_path: Path
) -> None:
    from helmetposer_data.metrics import delta_alpha_reduction, evaluate_correction

    pair, imu_pair = load_pair(lstm_run), load_pair(imu_only_run)
    result = evaluate_pairs([pair, imu_pair], out=tmp_path, plots=True)
    rows = {(r["sequence"], r["row"]): r for r in result.rows}
    assert {s for s, _ in rows} == {"D_w", "D_r"}
    assert rows[("D_w", ROW_HOLD_FIRST)]["feed"] == "autoregressive"
    assert rows[("D_w", ROW_TRAIN_MEAN)]["feed"] == "imu-only"
    assert rows[("D_w", ROW_KALMAN)]["feed"] == "teacher-forced"
    test_set = bdata.open_split(pair.run.data, "test", stats=pair.stats)
    assert test_set is not None
    for seq in ("D_w", "D_r"):
        imu = test_set.sequence(seq).imu("livox")
        scored = refs.scored_windows(imu.valid)
        label = np.hstack([imu.bias_acc, imu.bias_gyro])

        def reduction(
            pred: np.ndarray, imu: PreparedImu = imu, scored: np.ndarray = scored
        ) -> float:
            filled = np.where(scored[:, None], np.nan_to_num(pred), 0.0)
            report = evaluate_correction(cast("LabelledWindows", imu), filled[:, :3], filled[:, 3:])
            return delta_alpha_reduction(
                report.delta_alpha_before, report.delta_alpha_after, scored & report.valid
            )

        assert rows[(seq, ROW_NONE)]["delta_alpha_reduction"] == pytest.approx(0.0, abs=1e-12)
        assert rows[(seq, ROW_ORACLE)]["delta_alpha_reduction"] == pytest.approx(
            reduction(label), rel=1e-9
        )
        assert rows[(seq, ROW_ORACLE)]["loss_acc"] == pytest.approx(0.0, abs=1e-12)
        denoised = np.hstack([imu.bias_acc_denoised, imu.bias_gyro_denoised])
        assert rows[(seq, ROW_DENOISED)]["delta_alpha_reduction"] == pytest.approx(
            reduction(denoised), rel=1e-9
        )
        # Persistence and hold-first straight from the labels.
        prev = np.full_like(label, np.nan)
        last = None
        for k in range(len(label)):
            if last is not None:
                prev[k] = label[last]
            if imu.valid[k]:
                last = k
        assert rows[(seq, ROW_PERSISTENCE)]["delta_alpha_reduction"] == pytest.approx(
            reduction(prev), rel=1e-9
        )
        first = int(np.flatnonzero(imu.valid)[0])
        held = np.tile(label[first], (len(label), 1))
        assert rows[(seq, ROW_HOLD_FIRST)]["delta_alpha_reduction"] == pytest.approx(
            reduction(held), rel=1e-9
        )
        mean = np.tile(pair.stats.bias_mean, (len(label), 1))
        assert rows[(seq, ROW_TRAIN_MEAN)]["delta_alpha_reduction"] == pytest.approx(
            reduction(mean), rel=1e-9
        )
        kalman = refs.kalman_predict(label, imu.valid, pair.kalman)
        assert rows[(seq, ROW_KALMAN)]["delta_alpha_reduction"] == pytest.approx(
            reduction(kalman), rel=1e-9
        )
        assert np.isfinite(rows[(seq, ROW_TRUE)]["delta_alpha_reduction"])
        # The network rows: the shared metric applied to the network's predictions.
        inputs = load_sequence_inputs(test_set, seq)
        for feed, which in (
            ("teacher-forced", pair),
            ("autoregressive", pair),
            ("imu-only", imu_pair),
        ):
            normalized = predict_sequence(which.models, inputs, feed=feed, history=HISTORY)  # type: ignore[arg-type]
            physical = pair.stats.denormalize_bias(normalized)
            row = rows[(seq, f"lstm {feed}")]
            assert row["delta_alpha_reduction"] == pytest.approx(reduction(physical), rel=1e-9)
            assert row["n_windows"] == int(scored.sum())
            loss = np.mean(
                np.sum(
                    (normalized[scored, 3:] - pair.stats.normalize_bias(label)[scored, 3:]) ** 2,
                    axis=1,
                )
            )
            assert row["loss_gyro"] == pytest.approx(loss, rel=1e-4)
    assert (tmp_path / "eval.csv").is_file() and (tmp_path / "eval.md").is_file()
    assert "synthetic twin" in (tmp_path / "eval.md").read_text()
    if HAS_MATPLOTLIB:  # the plots are optional (extra "plots"); the asserts above ran
        assert (tmp_path / "bias_D_w.png").is_file()
        assert (tmp_path / "delta_alpha_D_r.png").is_file()


def test_helmet_frame_predictions_go_back_to_the_imu_frame(twin_root: Path, tmp_path: Path) -> None:
    """Cross-IMU: trained on the Livox, tested on the VectorNav in the helmet frame."""
    config = tiny_config(twin_root, tmp_path, epochs=1, max_steps_per_epoch=2)
    config = config.with_data(
        protocol="train=A_w,B_r;val=C_c;test=D_w;train_imu=livox;"
        "val_imu=vectornav;test_imu=vectornav"
    )
    train(replace(config, out=str(tmp_path)))
    pair = load_pair(tmp_path)
    assert pair.stats.frame == "helmet"
    result = evaluate_pairs([pair], plots=False)
    rows = {r["row"]: r for r in result.rows}
    assert {r["imu"] for r in result.rows} == {"vectornav"}
    # The oracle corrected in the helmet frame and rotated back equals the IMU-frame oracle.
    from helmetposer_data.metrics import delta_alpha_reduction, evaluate_correction

    test_set = bdata.open_split(pair.run.data, "test", stats=pair.stats)
    assert test_set is not None
    imu = test_set.sequence("D_w").imu("vectornav")
    scored = refs.scored_windows(imu.valid)
    filled = np.where(scored[:, None], np.hstack([imu.bias_acc, imu.bias_gyro]), 0.0)
    report = evaluate_correction(cast("LabelledWindows", imu), filled[:, :3], filled[:, 3:])
    expected = delta_alpha_reduction(
        report.delta_alpha_before, report.delta_alpha_after, scored & report.valid
    )
    assert rows[ROW_ORACLE]["delta_alpha_reduction"] == pytest.approx(expected, rel=1e-6)


def test_evaluate_cli(transformer_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = evaluate_main(
        [
            "--checkpoint-dir",
            str(transformer_run),
            "--out",
            str(tmp_path),
            "--sequences",
            "D_r",
            "--no-plots",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "transformer teacher-forced" in text and "transformer autoregressive" in text
    with (tmp_path / "eval.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert {r["sequence"] for r in rows} == {"D_r"}
    assert len(rows) == len(REFERENCE_ROWS) + 2  # every reference row + 2 feeds
    assert evaluate_main(["--checkpoint-dir", str(tmp_path / "none")]) == 2


# --------------------------------------------------------------------------- tables, demo


def _tiny(config: RunConfig) -> RunConfig:
    small = config.with_model(hidden_size=8, d_model=8, nhead=2, dim_feedforward=16)
    return small.with_optim(epochs=1, max_steps_per_epoch=2)


def _tiny_plan_base() -> RunConfig:
    from baselines.tables import QUICK_PLAN

    return _tiny(QUICK_PLAN.base)


def test_tables_quick_layout(twin_root: Path, tmp_path: Path) -> None:
    from baselines.tables import QUICK_PLAN, run_tables

    assert QUICK_PLAN.imu_only is not None
    plan = replace(
        QUICK_PLAN,
        base=_tiny_plan_base(),
        imu_only=_tiny(QUICK_PLAN.imu_only),
        max_history=HISTORY,
        twin=None,
        seeds=2,  # the layout with a spread; --quick itself runs 3
    )
    assert QUICK_PLAN.seeds >= 3
    tables, md = run_tables(twin_root, tmp_path, plan, ["tb3", "tb4"])
    assert [t.label for t in tables] == ["tb3", "tb4"]
    text = md.read_text()
    assert "synthetic twin" in text and "Table 3" in text and "D1 (D_w)" in text
    assert "selected on the validation split" in text
    tb3, tb4 = tables
    assert tb3.header == ["Model", "D1 (D_w)", "D2 (D_r)"]
    names = [row[0] for row in tb3.rows]
    assert "LSTM (history 12) [teacher-forced]" in names
    assert "LSTM (history 12) as in the paper [teacher-forced]" in names  # issue 15
    assert "Transformer (history 12) as in the paper [autoregressive]" in names
    assert "Transformer (history 12) [imu-only]" in names
    assert f"reference: {ROW_KALMAN} [teacher-forced]" in names  # references in loss tables
    lstm_tf = tb3.rows[names.index("LSTM (history 12) [teacher-forced]")]
    assert all(cell.count("±") == 2 and " / " in cell for cell in lstm_tf[1:])  # 2 seeds
    reductions = {row[0]: row for row in tb4.rows}
    assert f"reference: {ROW_HOLD_FIRST} [autoregressive]" in reductions
    assert "%" in reductions["LSTM (history 12) [autoregressive]"][1]
    seeds = {r["seed"] for r in tb4.records if r["kind"] == "network"}
    assert seeds == {0, 1}
    assert (tmp_path / "tables.csv").read_text().count("\n") > 20
    # each kind trained with its own window (presets.POOLED_KINDS), as the caption says
    windows = {}
    for best in (tmp_path / "runs").glob("*_paper/teacher-forced_s0/best.pt"):
        run = RunConfig.from_dict(load_checkpoint(best)["run_config"])  # type: ignore[arg-type]
        windows[run.model.kind] = run.data.sample.input_window
    assert windows == {"lstm": "pooled", "transformer": "last"}
    assert "lstm pooled / transformer last window" in text


def test_tables_say_selected_on_test_for_the_published_protocol(
    twin_root: Path, tmp_path: Path
) -> None:
    from baselines.tables import QUICK_PLAN, run_tables

    plan = replace(
        QUICK_PLAN,
        base=_tiny_plan_base(),
        max_history=HISTORY,
        twin=None,
        seeds=1,
        feeds=("teacher-forced",),
        as_published=True,
    )
    tables, md = run_tables(twin_root, tmp_path, plan, ["tb5"])
    assert "selected on test" in tables[0].caption and "Selected on test" in md.read_text()


def test_demo_end_to_end_on_a_prepared_twin(twin_root: Path, tmp_path: Path) -> None:
    from baselines.demo import DemoPlan, run_demo

    runs = {
        kind: replace(
            tiny_config(
                twin_root,
                tmp_path,
                kind,
                epochs=1,
                max_steps_per_epoch=2,
            ),
            out=None,
        )
        for kind in KINDS
    }
    result = run_demo(twin_root, tmp_path, DemoPlan(runs=runs))
    assert result.source == "synthetic twin"
    table = result.table
    for row in (ROW_HOLD_FIRST, ROW_KALMAN, ROW_TRUE, ROW_PERSISTENCE, ROW_ORACLE):
        assert row in table
    assert "lstm teacher-forced" in table and "transformer autoregressive" in table
    assert "lstm imu-only" in table and "selected on validation" in table
    assert (tmp_path / "demo.md").is_file() and (tmp_path / "demo.csv").is_file()
    assert set(result.evaluations) == {"lstm", "transformer"}


def test_tables_cli_on_present_data(
    twin_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from baselines.tables import tables_main

    rc = tables_main(
        [
            "--root",
            str(twin_root),
            "--out",
            str(tmp_path),
            "--quick",
            "--tables",
            "tb10,tb11",
            "--epochs",
            "1",
            "--max-steps-per-epoch",
            "1",
            "--seeds",
            "1",
            "--feeds",
            "teacher-forced",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "Table 10" in text and "Table 11" in text and "synthetic twin" in text
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "lstm_h6_cross_imu",
        "transformer_h6_cross_imu",
    ]
    records = list(csv.DictReader((tmp_path / "tables.csv").open()))
    assert {r["imu"] for r in records} == {"vectornav"}
    with pytest.raises(SystemExit):
        tables_main(["--root", str(twin_root), "--out", str(tmp_path), "--tables", "tb99"])
    assert "no table tb99; choose from tb3," in capsys.readouterr().err


def test_pairs_with_other_input_windows_are_each_evaluated_on_their_own_inputs(
    twin_root: Path, lstm_run: Path, tmp_path: Path
) -> None:
    """A pooled-window pair scores the same alone as beside a last-window pair (and in front).

    Before, every pair of one evaluation read the first pair's input layout: the demo's
    paper-setup pairs (last w = 10) were scored on the pooled window of the pair before them.
    """
    from baselines.checkpoints import BaselinePair
    from baselines.evaluate import (
        EvaluationError,
        EvaluationResult,
        SplitLayouts,
        evaluate_sequence,
    )

    pooled_out = tmp_path / "pooled"
    sample = replace(PAPER.data.sample, input_window="pooled")
    train(replace(tiny_config(twin_root, pooled_out, epochs=2).with_data(sample=sample)))
    last = load_pair(lstm_run, "best")
    pooled = load_pair(pooled_out, "best")
    assert last.run.data.sample.input_window == "last" and last.stats == pooled.stats

    def network_rows(result: EvaluationResult, pair: BaselinePair) -> dict[tuple[str, str], float]:
        name = f"{pair.label} teacher-forced"
        return {
            (str(r["sequence"]), str(r["row"])): float(r["delta_alpha_reduction"])
            for r in result.rows
            if str(r["row"]).startswith(name)
        }

    feeds = ("teacher-forced",)
    alone = network_rows(evaluate_pairs([pooled], feeds=feeds, plots=False), pooled)
    behind = network_rows(evaluate_pairs([last, pooled], feeds=feeds, plots=False), pooled)
    assert alone and alone == behind
    # without the layouts a mismatched pair is refused, not scored on the wrong inputs
    layouts = SplitLayouts(last.run.data, "test", last.stats)
    dataset = layouts(last.run.data.sample)
    sequence = dataset.sequence_ids[0]
    with pytest.raises(EvaluationError, match="pooled window"):
        evaluate_sequence([(pooled, ["teacher-forced"])], dataset, sequence)
    own = load_sequence_inputs(layouts(pooled.run.data.sample), sequence)
    assert not torch.equal(own.imu, load_sequence_inputs(dataset, sequence).imu)
