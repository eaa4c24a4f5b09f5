"""Evaluate a trained baseline pair on the test sequences of a protocol.

Per test sequence and per row, the test loss (Eq. 11 on standardized targets, the unit of
training) and the Delta-alpha reduction of Eq. 12 from :mod:`helmetposer_data.metrics` (the
shared definition). Rows:

- ``no correction``: the raw IMU (reduction 0 by definition);
- ``persistence``: ``b_k = b_{k-1}``, the previous window's ground-truth bias, i.e. the
  previous-bias input the network gets for free;
- ``denoised GT``: the denoised ground-truth bias track used as the prediction (the floor set
  by label noise);
- ``oracle``: the per-window ground-truth bias itself (the labels);
- ``<model> teacher-forced``: the network with the ground-truth previous bias (paper);
- ``<model> autoregressive``: the network fed its own previous prediction.

Usage::

    python -m baselines.evaluate --checkpoint-dir runs/lstm --root ~/helmetposer

Writes ``eval.md``, ``eval.csv`` and (with matplotlib) ``bias_<seq>.png`` and
``delta_alpha_<seq>.png`` to ``--out`` (default ``<checkpoint-dir>/eval``).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from baselines.checkpoints import BaselinePair, CheckpointError, load_pair
from baselines.data import (
    TARGET_SLICES,
    TARGETS,
    DataConfig,
    data_source,
    open_split,
    user_errors,
)
from baselines.files import write_csv, write_text
from baselines.inference import MODES, predict_sequence

__all__ = [
    "CSV_COLUMNS",
    "EvaluationError",
    "EvaluationResult",
    "SequenceEvaluation",
    "evaluate_checkpoint",
    "evaluate_pair",
    "evaluate_sequence",
    "main",
    "reference_predictions",
    "rows_to_markdown",
    "write_rows_csv",
]

ROW_NONE = "no correction"
ROW_PERSISTENCE = "persistence (b_k = b_k-1 GT)"
ROW_DENOISED = "denoised GT track"
ROW_ORACLE = "oracle (GT per-window bias)"
REFERENCE_ROWS = (ROW_NONE, ROW_PERSISTENCE, ROW_DENOISED, ROW_ORACLE)
MODE_LABELS = {"teacher": "teacher-forced", "autoregressive": "autoregressive"}

CSV_COLUMNS = (
    "sequence",
    "imu",
    "row",
    "loss_acc",
    "loss_gyro",
    "rmse_acc",
    "rmse_gyro",
    "delta_alpha_before_m",
    "delta_alpha_after_m",
    "delta_alpha_reduction",
    "delta_beta_reduction",
    "delta_gamma_reduction",
    "n_windows",
)


class EvaluationError(RuntimeError):
    """The evaluation cannot run (no test sequences, mismatched sequence tensors...)."""


@dataclass
class SequenceEvaluation:
    """The evaluation of one test sequence.

    Attributes:
        sequence: Sequence id.
        imu: IMU evaluated.
        t: ``(K,)`` window end times [s].
        valid: ``(K,)`` windows counted.
        truth: ``{"acc": (K,3), "gyro": (K,3)}`` the label the network was trained on.
        predictions: ``{row: {"acc": (K,3), "gyro": (K,3)}}`` physical units.
        reports: ``{row: CorrectionReport}`` from ``helmetposer_data.metrics``.
        rows: One dict per row with the :data:`CSV_COLUMNS`.
    """

    sequence: str
    imu: str
    t: np.ndarray
    valid: np.ndarray
    truth: dict[str, np.ndarray]
    predictions: dict[str, dict[str, np.ndarray]]
    reports: dict[str, Any]
    rows: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class EvaluationResult:
    """The evaluation of a checkpoint on every test sequence.

    Attributes:
        rows: All rows of all sequences (:data:`CSV_COLUMNS`).
        sequences: Per sequence details.
        markdown: The report as Markdown.
        source: ``"synthetic twin"`` or ``"real HelmetPoser"``.
        paths: Files written (``md``, ``csv``, plots).
    """

    rows: list[dict[str, Any]]
    sequences: list[SequenceEvaluation]
    markdown: str
    source: str
    paths: dict[str, Path] = field(default_factory=dict)


def _label_arrays(imu: Any, label: str) -> dict[str, np.ndarray]:
    if label == "denoised":
        return {
            "acc": np.asarray(imu.bias_acc_denoised),
            "gyro": np.asarray(imu.bias_gyro_denoised),
        }
    return {"acc": np.asarray(imu.bias_acc), "gyro": np.asarray(imu.bias_gyro)}


def reference_predictions(imu: Any, tensors: Mapping[str, Any], pair: BaselinePair) -> dict:
    """The reference rows' bias predictions ``{row: {"acc", "gyro"}}`` for one sequence.

    Args:
        imu: The sequence's ``PreparedImu``.
        tensors: Its ``sequence_tensors`` (the persistence row de-normalizes ``prev_bias``).
        pair: The trained pair (for the bias standardization).
    """
    prev = torch.as_tensor(tensors["prev_bias"], dtype=torch.float32)
    persistence = {
        t: pair.scaler.denormalize(prev[:, TARGET_SLICES[t]], t).double().numpy() for t in TARGETS
    }
    n_windows = len(imu.valid)
    return {
        ROW_NONE: {t: np.zeros((n_windows, 3)) for t in TARGETS},
        ROW_PERSISTENCE: persistence,
        ROW_DENOISED: _label_arrays(imu, "denoised"),
        ROW_ORACLE: _label_arrays(imu, "window"),
    }


def _loss_figures(
    pred: Mapping[str, np.ndarray],
    truth: Mapping[str, np.ndarray],
    valid: np.ndarray,
    pair: BaselinePair,
) -> dict[str, float]:
    out: dict[str, float] = {}
    for t in TARGETS:
        sl = TARGET_SLICES[t]
        err = np.asarray(pred[t], float)[valid] - np.asarray(truth[t], float)[valid]
        std = pair.scaler.std[sl].double().numpy()
        out[f"loss_{t}"] = (
            float(np.mean(np.sum((err / std) ** 2, axis=1))) if len(err) else math.nan
        )
        out[f"rmse_{t}"] = float(np.sqrt(np.mean(err**2))) if len(err) else math.nan
    return out


def evaluate_sequence(
    pair: BaselinePair,
    dataset: Any,
    sequence_id: str,
    *,
    modes: Iterable[str] = MODES,
    device: str | torch.device = "cpu",
) -> SequenceEvaluation:
    """Evaluate ``pair`` and the reference rows on one sequence of ``dataset``.

    Args:
        pair: The trained networks.
        dataset: A ``HelmetPoserDataset`` normalized with the pair's training stats.
        sequence_id: The sequence.
        modes: Inference modes to report (``"teacher"``, ``"autoregressive"``).
        device: Where to run the networks.

    Raises:
        EvaluationError: The sequence tensors and the prepared windows disagree.
    """
    from helmetposer_data.metrics import evaluate_correction

    prepared = dataset.sequence(sequence_id)
    imu = prepared.imu(str(dataset.imu))
    tensors = dataset.sequence_tensors(sequence_id)
    n_windows = len(imu.valid)
    if tuple(tensors["imu"].shape[:1]) != (n_windows,):
        raise EvaluationError(
            f"{sequence_id}: sequence_tensors has {tensors['imu'].shape[0]} windows but the "
            f"prepared file has {n_windows}; the dataset and cache disagree: re-prepare"
        )
    valid = np.asarray(imu.valid, bool) & np.asarray(torch.as_tensor(tensors["valid"]), bool)
    truth = _label_arrays(imu, pair.data_config.label)
    predictions = reference_predictions(imu, tensors, pair)
    model_name = pair.model_config.kind
    for mode in modes:
        pred = predict_sequence(
            pair.models,
            tensors,
            pair.scaler,
            mode=mode,  # type: ignore[arg-type]
            history=pair.data_config.history,
            device=device,
        )
        predictions[f"{model_name} {MODE_LABELS[mode]}"] = pred
    reports = {}
    rows = []
    for row_name, pred in predictions.items():
        filled = {t: np.where(valid[:, None], np.nan_to_num(pred[t]), 0.0) for t in TARGETS}
        report = evaluate_correction(imu, filled["acc"], filled["gyro"])
        reports[row_name] = report
        rows.append(
            {
                "sequence": sequence_id,
                "imu": imu.name,
                "row": row_name,
                **_loss_figures(pred, truth, valid & report.valid, pair),
                "delta_alpha_before_m": report.alpha_before,
                "delta_alpha_after_m": report.alpha_after,
                "delta_alpha_reduction": report.alpha_reduction,
                "delta_beta_reduction": report.beta_reduction,
                "delta_gamma_reduction": report.gamma_reduction,
                "n_windows": int(report.valid.sum()),
            }
        )
    t_end = np.asarray(imu.windows.t1, float)
    return SequenceEvaluation(
        sequence_id, imu.name, t_end, valid, truth, predictions, reports, rows
    )


def _fmt(value: Any, percent: bool = False) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if percent:
        return f"{100 * value:.2f}%"
    if isinstance(value, int):
        return str(value)
    return f"{value:.4g}"


def rows_to_markdown(rows: Sequence[Mapping[str, Any]], title: str = "") -> str:
    """Rows of :func:`evaluate_sequence` as one Markdown table per sequence."""
    lines = [f"## {title}", ""] if title else []
    header = (
        "| row | loss acc | loss gyro | RMSE acc [m/s^2] | RMSE gyro [rad/s] | "
        "Δα before [m] | Δα after [m] | Δα reduction | Δγ reduction | windows |"
    )
    by_seq: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        by_seq.setdefault(f"{row['sequence']} ({row['imu']})", []).append(row)
    for seq, seq_rows in by_seq.items():
        lines += [f"### {seq}", "", header, "|" + " --- |" * 10]
        for r in seq_rows:
            lines.append(
                f"| {r['row']} | {_fmt(r['loss_acc'])} | {_fmt(r['loss_gyro'])} | "
                f"{_fmt(r['rmse_acc'])} | {_fmt(r['rmse_gyro'])} | "
                f"{_fmt(r['delta_alpha_before_m'])} | {_fmt(r['delta_alpha_after_m'])} | "
                f"{_fmt(r['delta_alpha_reduction'], True)} | "
                f"{_fmt(r['delta_gamma_reduction'], True)} | {r['n_windows']} |"
            )
        lines.append("")
    return "\n".join(lines)


def write_rows_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Write rows to CSV atomically (columns :data:`CSV_COLUMNS` plus any extra keys)."""
    columns = list(CSV_COLUMNS) + sorted({k for r in rows for k in r} - set(CSV_COLUMNS))
    return write_csv(path, rows, columns)


def _stats_object(stats: Mapping[str, Any]) -> Any:
    from helmetposer_data.dataset import NormalizationStats

    return NormalizationStats.from_dict(dict(stats))


def _plot_sequence(result: SequenceEvaluation, out: Path, model: str) -> list[Path]:
    from baselines.plots import plot_bias, plot_delta_alpha

    network_rows = {k: v for k, v in result.predictions.items() if k.startswith(model)}
    bias_rows = {**network_rows, ROW_DENOISED: result.predictions[ROW_DENOISED]}
    masked_truth = {t: np.where(result.valid[:, None], v, np.nan) for t, v in result.truth.items()}
    paths = [
        plot_bias(
            result.t,
            masked_truth,
            bias_rows,
            out / f"bias_{result.sequence}.png",
            title=f"{result.sequence} ({result.imu}): ground-truth vs predicted bias",
        ),
        plot_delta_alpha(
            result.t,
            {
                ROW_NONE: result.reports[ROW_NONE].delta_alpha_before,
                **{k: result.reports[k].delta_alpha_after for k in network_rows},
                ROW_ORACLE: result.reports[ROW_ORACLE].delta_alpha_after,
            },
            out / f"delta_alpha_{result.sequence}.png",
            valid=result.valid,
            title=f"{result.sequence} ({result.imu}): Δα per window",
        ),
    ]
    return [p for p in paths if p is not None]


def evaluate_pair(
    pair: BaselinePair,
    data_config: DataConfig | None = None,
    *,
    out: str | Path | None = None,
    sequences: Sequence[str] | None = None,
    modes: Iterable[str] = MODES,
    plots: bool = True,
    device: str | torch.device = "cpu",
) -> EvaluationResult:
    """Evaluate a pair on the test split of ``data_config`` (default: the one it trained on).

    Args:
        pair: The trained networks.
        data_config: Root/protocol to evaluate on; the window and history must match training.
        out: Folder for ``eval.md``, ``eval.csv`` and plots; ``None`` writes nothing.
        sequences: Restrict to these test sequences.
        modes: Inference modes.
        plots: Write plots (when matplotlib is installed and ``out`` is given).
        device: Where to run the networks.

    Raises:
        EvaluationError: The protocol has no test sequences.
    """
    config = data_config or pair.data_config
    dataset = open_split(config, "test", stats=_stats_object(pair.stats))
    if dataset is None or not list(dataset.sequence_ids):
        raise EvaluationError(
            f"protocol {config.protocol!r} under {config.root} has no test sequence to evaluate"
        )
    chosen = list(sequences) if sequences else list(dataset.sequence_ids)
    results = [evaluate_sequence(pair, dataset, s, modes=modes, device=device) for s in chosen]
    rows = [row for r in results for row in r.rows]
    source = data_source(config.root)
    title = (
        f"{pair.model_config.kind} on {source} (protocol {config.protocol}, w={config.window}, "
        f"history {config.history}, checkpoint {pair.path.name})"
    )
    markdown = rows_to_markdown(rows, title)
    paths: dict[str, Path] = {}
    if out is not None:
        out = Path(out)
        paths["csv"] = write_rows_csv(rows, out / "eval.csv")
        paths["md"] = write_text(out / "eval.md", markdown + "\n")
        if plots:
            for r in results:
                for p in _plot_sequence(r, out, pair.model_config.kind):
                    paths[p.stem] = p
    return EvaluationResult(rows, results, markdown, source, paths)


def evaluate_checkpoint(
    checkpoint_dir: str | Path,
    *,
    root: str | Path | None = None,
    protocol: str | None = None,
    which: str = "best",
    out: str | Path | None = None,
    plots: bool = True,
    device: str = "cpu",
    sequences: Sequence[str] | None = None,
) -> EvaluationResult:
    """Load ``checkpoint_dir/{best,last}.pt`` and evaluate it (see :func:`evaluate_pair`)."""
    pair = load_pair(checkpoint_dir, which=which, device=device)
    config = pair.data_config
    if root is not None:
        config = replace(config, root=str(root))
    if protocol is not None:
        config = replace(config, protocol=protocol)
    return evaluate_pair(pair, config, out=out, sequences=sequences, plots=plots, device=device)


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``python -m baselines.evaluate``."""
    p = argparse.ArgumentParser(
        prog="python -m baselines.evaluate",
        description="Test loss and Delta-alpha reduction (Eq. 12) of a trained baseline pair, "
        "with reference rows (no correction, persistence, denoised GT, oracle).",
    )
    p.add_argument("--checkpoint-dir", required=True, help="the --out folder of baselines.train")
    p.add_argument("--root", default=None, help="dataset root (default: the training root)")
    p.add_argument("--protocol", default=None, help="split preset (default: the training one)")
    p.add_argument("--checkpoint", choices=["best", "last"], default="best")
    p.add_argument("--out", default=None, help="output folder (default CHECKPOINT_DIR/eval)")
    p.add_argument("--sequences", default=None, help="comma-separated test sequences")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    p.add_argument("--no-plots", dest="plots", action="store_false")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m baselines.evaluate``."""
    args = build_parser().parse_args(argv)
    out = Path(args.out) if args.out else Path(args.checkpoint_dir) / "eval"
    try:
        result = evaluate_checkpoint(
            args.checkpoint_dir,
            root=args.root,
            protocol=args.protocol,
            which=args.checkpoint,
            out=out,
            plots=args.plots,
            device=args.device,
            sequences=args.sequences.split(",") if args.sequences else None,
        )
    except (CheckpointError, EvaluationError, *user_errors()) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(result.markdown)
    print(f"wrote {', '.join(str(p) for p in result.paths.values())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
