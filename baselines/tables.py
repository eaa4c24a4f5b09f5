"""Regenerate the layout of the paper's Tables 3-11 (Section IV) by training and evaluating.

One training run per configuration, then the evaluation of its test split:

=========  ==========================================================================
paper      what
=========  ==========================================================================
tb3, tb4   LSTM (history 32) and Transformer (history 100), protocol ``paper``: test loss
           and Delta-alpha reduction on D1-D3 (``D_w``, ``D_r``, ``D_c``)
tb5        LSTM input-window sweep: history 20 / 10 / 6 steps, loss on D1-D3
tb6        Transformer sweep: history 32 / 20 / 10 / 6 steps, loss on D1-D3
tb8, tb9   cross-motion: train on one motion (``cross_motion:w|r|c``), loss on the others
tb10, tb11 cross-IMU: history 6, trained on the Livox, tested on the VectorNav: loss and
           Delta-alpha reduction on D1-D3
=========  ==========================================================================

(The paper's LaTeX labels skip ``tb7``.) The paper's "input window" of Tables 5-6 is the
number of steps of the history (32 steps = 16 s); ``w`` (IMU samples per step) stays 10.

Losses are Eq. 11 on standardized targets (see :data:`baselines.train.LOSS_UNIT`), shown as
``acc / gyro`` (the two networks). Every table says which data it ran on (``synthetic twin``
or ``real HelmetPoser``) and with which configuration.

Usage::

    python -m baselines.tables --root ~/helmetposer --out tables/          # full (slow)
    python -m baselines.tables --root /tmp/twin --quick --out tables/      # small run

``--quick`` generates a small synthetic twin under ``--root`` when it holds no data, trains
tiny networks for a few epochs and limits the presets to the sequences present.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from baselines.checkpoints import load_pair
from baselines.data import (
    BaselineDataError,
    available_sequences,
    data_source,
    restrict_protocol,
    user_errors,
)
from baselines.evaluate import (
    REFERENCE_ROWS,
    EvaluationResult,
    evaluate_pair,
)
from baselines.files import write_csv, write_text
from baselines.train import LOSS_UNIT, TrainConfig, TrainError, train

__all__ = [
    "EXPERIMENTS",
    "QUICK_SETTINGS",
    "Experiment",
    "Table",
    "TableSettings",
    "build_tables",
    "ensure_quick_twin",
    "main",
    "plan",
    "run_tables",
]

PAPER_TEST = ("D_w", "D_r", "D_c")
PAPER_TEST_NAMES = {"D_w": "D1 (D_w)", "D_r": "D2 (D_r)", "D_c": "D3 (D_c)"}
MOTION_NAMES = {"w": "Walk", "r": "Run", "c": "Stair"}


@dataclass(frozen=True)
class Experiment:
    """One training run of the tables.

    Attributes:
        key: Folder name under ``OUT/runs``.
        model: ``"lstm"`` or ``"transformer"``.
        history: Steps per sample.
        protocol: Split preset.
        tables: Which tables use it.
    """

    key: str
    model: str
    history: int
    protocol: str
    tables: tuple[str, ...]


def _experiments() -> list[Experiment]:
    runs = [
        Experiment("lstm_h32_paper", "lstm", 32, "paper", ("tb3", "tb4")),
        Experiment("transformer_h100_paper", "transformer", 100, "paper", ("tb3", "tb4")),
    ]
    runs += [Experiment(f"lstm_h{h}_paper", "lstm", h, "paper", ("tb5",)) for h in (20, 10, 6)]
    runs += [
        Experiment(f"transformer_h{h}_paper", "transformer", h, "paper", ("tb6",))
        for h in (32, 20, 10, 6)
    ]
    for model, history, table in (("lstm", 32, "tb8"), ("transformer", 100, "tb9")):
        runs += [
            Experiment(f"{model}_h{history}_cross_motion_{m}", model, history,
                       f"cross_motion:{m}", (table,))
            for m in MOTION_NAMES
        ]  # fmt: skip
    runs += [
        Experiment(f"{model}_h6_cross_imu", model, 6, "cross_imu", ("tb10", "tb11"))
        for model in ("lstm", "transformer")
    ]
    return runs


#: All runs behind Tables 3-11.
EXPERIMENTS: list[Experiment] = _experiments()


@dataclass(frozen=True)
class TableSettings:
    """Training options shared by every run, and the quick-run data set-up.

    Attributes:
        epochs: Epochs per run.
        batch_size: Batch size.
        lr: Learning rate.
        window: ``w``, IMU samples per step.
        seed: Seed of every run.
        hidden_size: LSTM hidden size.
        d_model: Transformer width.
        nhead: Transformer heads.
        dim_feedforward: Transformer feed-forward width.
        max_steps_per_epoch: Cap on batches per epoch (``None``: all).
        max_history: Cap on the history length (quick runs on short sequences).
        device: ``cpu`` or ``cuda``.
        threads: torch CPU threads per run (``None``: torch's default).
        residual: Residual output heads (not in the paper; see ``ModelConfig.residual``).
        restrict: Limit the presets to the sequences present under the root.
        quick_subjects: Subjects the quick twin simulates (D is the test subject).
        quick_duration_s: Length of each quick twin sequence.
    """

    epochs: int = 200
    batch_size: int = 32
    lr: float = 1e-3
    window: int = 10
    seed: int = 0
    hidden_size: int = 256
    d_model: int = 512
    nhead: int = 8
    dim_feedforward: int = 2048
    max_steps_per_epoch: int | None = None
    max_history: int | None = None
    device: str = "cpu"
    threads: int | None = None
    residual: bool = False
    restrict: bool = False
    quick_subjects: str = "A,B,C,D"
    quick_duration_s: float = 60.0

    def describe(self) -> str:
        """One line for the table captions."""
        cap = f", history capped at {self.max_history}" if self.max_history else ""
        steps = (
            f", at most {self.max_steps_per_epoch} batches/epoch"
            if self.max_steps_per_epoch
            else ""
        )
        head = "residual heads (not in the paper)" if self.residual else "paper heads"
        return (
            f"{head}, w={self.window}, epochs={self.epochs}, batch {self.batch_size}, "
            f"lr {self.lr}, seed {self.seed}, LSTM hidden {self.hidden_size} (2 layers), "
            f"Transformer d_model {self.d_model} / {self.nhead} heads / FF {self.dim_feedforward} "
            f"(2+2 layers){cap}{steps}"
        )


QUICK_SETTINGS = TableSettings(
    epochs=20,
    batch_size=16,
    hidden_size=32,
    d_model=32,
    nhead=4,
    dim_feedforward=64,
    max_steps_per_epoch=20,
    max_history=40,
    threads=1,
    restrict=True,
)


@dataclass
class Table:
    """One regenerated table.

    Attributes:
        label: The paper's LaTeX label (``tb3`` ...).
        title: The paper's caption.
        header: Column names.
        rows: Cells (strings), one list per row.
        records: Machine-readable records for the CSV.
        caption: Data source and configuration.
    """

    label: str
    title: str
    header: list[str]
    rows: list[list[str]]
    records: list[dict[str, Any]] = field(default_factory=list)
    caption: str = ""

    def markdown(self) -> str:
        """The table as Markdown with its caption."""
        lines = [f"### Table {self.label[2:]} ({self.label}): {self.title}", "", self.caption, ""]
        lines.append("| " + " | ".join(self.header) + " |")
        lines.append("|" + " --- |" * len(self.header))
        lines += ["| " + " | ".join(row) + " |" for row in self.rows]
        return "\n".join(lines) + "\n"


def plan(
    tables: Sequence[str] | None = None, settings: TableSettings = TableSettings()
) -> list[Experiment]:
    """The experiments needed for ``tables`` (all by default), histories capped per settings."""
    wanted = set(tables or [t for e in EXPERIMENTS for t in e.tables])
    chosen = [e for e in EXPERIMENTS if wanted & set(e.tables)]
    if settings.max_history:
        chosen = [replace(e, history=min(e.history, settings.max_history)) for e in chosen]
    return chosen


def _train_config(exp: Experiment, root: Path, out: Path, s: TableSettings,
                  protocol: str) -> TrainConfig:  # fmt: skip
    return TrainConfig(
        root=str(root), out=str(out), model=exp.model, protocol=protocol, window=s.window,
        history=exp.history, epochs=s.epochs, batch_size=s.batch_size, lr=s.lr, seed=s.seed,
        device=s.device, max_steps_per_epoch=s.max_steps_per_epoch, progress=False,
        hidden_size=s.hidden_size, d_model=s.d_model, nhead=s.nhead,
        dim_feedforward=s.dim_feedforward, resume=True, threads=s.threads,
        residual=s.residual,
    )  # fmt: skip


def run_experiment(
    exp: Experiment, root: Path, out: Path, settings: TableSettings
) -> EvaluationResult:
    """Train (or resume) one experiment and evaluate its best checkpoint on its test split."""
    protocol = exp.protocol
    if settings.restrict:
        protocol = restrict_protocol(protocol, available_sequences(root))
    run_dir = out / "runs" / exp.key
    train(_train_config(exp, root, run_dir, settings, protocol))
    pair = load_pair(run_dir, "best", device=settings.device)
    return evaluate_pair(pair, out=run_dir / "eval", plots=False, device=settings.device)


def _cell(value: float, percent: bool = False) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{100 * value:.2f}%" if percent else f"{value:.3f}"


def _rows_of(result: EvaluationResult, row_name: str) -> dict[str, Mapping[str, Any]]:
    return {r["sequence"]: r for r in result.rows if r["row"] == row_name}


def _network_row(exp: Experiment, mode: str = "teacher-forced") -> str:
    return f"{exp.model} {mode}"


def _loss_pair(row: Mapping[str, Any] | None) -> str:
    if row is None:
        return "n/a"
    return f"{_cell(row['loss_acc'])} / {_cell(row['loss_gyro'])}"


def _record(table: str, exp: Experiment, result: EvaluationResult, row: Mapping[str, Any],
            **extra: Any) -> dict[str, Any]:  # fmt: skip
    return {
        "table": table, "experiment": exp.key, "model": exp.model, "history": exp.history,
        "protocol": exp.protocol, "data": result.source, **dict(row), **extra,
    }  # fmt: skip


def _by_table(results: Mapping[Experiment, EvaluationResult], label: str) -> list[Experiment]:
    return [e for e in results if label in e.tables]


def _test_columns(results: Mapping[Experiment, EvaluationResult],
                  exps: Sequence[Experiment]) -> list[str]:  # fmt: skip
    seen = {r["sequence"] for e in exps for r in results[e].rows}
    return [s for s in PAPER_TEST if s in seen] + sorted(seen - set(PAPER_TEST))


def _loss_table(label: str, title: str, first: str, results: Mapping[Experiment, Any],
                row_label: Any) -> Table:  # fmt: skip
    exps = _by_table(results, label)
    columns = _test_columns(results, exps)
    table = Table(label, title, [first, *(PAPER_TEST_NAMES.get(c, c) for c in columns)], [])
    for exp in exps:
        rows = _rows_of(results[exp], _network_row(exp))
        table.rows.append([row_label(exp), *(_loss_pair(rows.get(c)) for c in columns)])
        table.records += [_record(label, exp, results[exp], r) for r in rows.values()]
    return table


def _reduction_table(label: str, title: str, results: Mapping[Experiment, Any]) -> Table:
    exps = _by_table(results, label)
    columns = _test_columns(results, exps)
    table = Table(label, title, ["Model", *(PAPER_TEST_NAMES.get(c, c) for c in columns)], [])
    for exp in exps:
        for mode in ("teacher-forced", "autoregressive"):
            rows = _rows_of(results[exp], _network_row(exp, mode))
            name = f"{exp.model.upper() if exp.model == 'lstm' else 'Transformer'} ({mode})"
            table.rows.append(
                [name, *(_cell(rows[c]["delta_alpha_reduction"], True) if c in rows else "n/a"
                         for c in columns)]
            )  # fmt: skip
            table.records += [_record(label, exp, results[exp], r) for r in rows.values()]
    if exps:
        reference = results[exps[0]]
        for ref in REFERENCE_ROWS:
            rows = _rows_of(reference, ref)
            table.rows.append(
                [f"reference: {ref}",
                 *(_cell(rows[c]["delta_alpha_reduction"], True) if c in rows else "n/a"
                   for c in columns)]
            )  # fmt: skip
            table.records += [_record(label, exps[0], reference, r, reference=True)
                              for r in rows.values()]  # fmt: skip
        no_corr = _rows_of(reference, REFERENCE_ROWS[0])
        table.rows.append(
            ["Δα before correction [m]",
             *(_cell(no_corr[c]["delta_alpha_before_m"]) if c in no_corr else "n/a"
               for c in columns)]
        )  # fmt: skip
    return table


def _cross_motion_table(label: str, title: str, results: Mapping[Experiment, Any]) -> Table:
    table = Table(label, title, ["Training Movement", "Test Movement A", "Test Movement B"], [])
    for exp in _by_table(results, label):
        motion = exp.protocol.split(":")[1][0]
        rows = _rows_of(results[exp], _network_row(exp))
        cells = []
        for other in (m for m in MOTION_NAMES if m != motion):
            picked = [r for s, r in rows.items() if s.endswith(f"_{other}")]
            if picked:
                loss = {
                    t: sum(r[f"loss_{t}"] for r in picked) / len(picked) for t in ("acc", "gyro")
                }
                cells.append(
                    f"{_cell(loss['acc'])} / {_cell(loss['gyro'])} ({MOTION_NAMES[other]})"
                )
            else:
                cells.append(f"n/a ({MOTION_NAMES[other]})")
        table.rows.append([MOTION_NAMES[motion], *cells])
        table.records += [_record(label, exp, results[exp], r) for r in rows.values()]
    return table


def build_tables(
    results: Mapping[Experiment, EvaluationResult], settings: TableSettings, source: str
) -> list[Table]:
    """Arrange evaluated experiments in the paper's table layouts."""
    model_name = {"lstm": "LSTM", "transformer": "Transformer"}
    tables = [
        _loss_table("tb3", "Original Model Loss Value", "Model", results,
                    lambda e: f"{model_name[e.model]} (history {e.history})"),
        _reduction_table("tb4", "Models' Performance Metric (Δα reduction, Eq. 12)", results),
        _loss_table("tb5", "LSTM's Loss Across Different Input Window", "Input Window", results,
                    lambda e: str(e.history)),
        _loss_table("tb6", "Transformer's Loss Across Different Input Window", "Input Window",
                    results, lambda e: str(e.history)),
        _cross_motion_table("tb8", "LSTM Loss Value Across Different Movements", results),
        _cross_motion_table("tb9", "Transformer Loss Value Across Different Movements",
                            results),
        _loss_table("tb10", "Models' Loss On VectorNav IMU", "Model", results,
                    lambda e: model_name[e.model]),
        _reduction_table("tb11", "Δα Reduction On VectorNav IMU", results),
    ]  # fmt: skip
    kept = [t for t in tables if t.rows]
    for table in kept:
        protocols = sorted({e.protocol for e in _by_table(results, table.label)})
        table.caption = (
            f"Data: **{source}**. Protocol(s): {', '.join(protocols)}. Configuration: "
            f"{settings.describe()}. Loss cells are `acc / gyro`: {LOSS_UNIT}."
        )
    return kept


def _write_csv(path: Path, tables: Sequence[Table]) -> Path:
    return write_csv(path, [r for t in tables for r in t.records])


def ensure_quick_twin(root: Path, settings: TableSettings) -> list[str]:
    """Generate the quick synthetic twin under ``root/raw`` unless data is already there."""
    present = available_sequences(root)
    if present:
        return present
    from helmetposer_data import synthetic

    print(
        f"no data under {root}: generating a synthetic twin (subjects "
        f"{settings.quick_subjects}, {settings.quick_duration_s:.0f} s per sequence)",
        file=sys.stderr,
    )
    synthetic.generate_dataset(
        root / "raw", subjects=settings.quick_subjects, duration_s=settings.quick_duration_s,
        seed=settings.seed,
    )  # fmt: skip
    return available_sequences(root)


def run_tables(
    root: str | Path,
    out: str | Path,
    settings: TableSettings = TableSettings(),
    tables: Sequence[str] | None = None,
) -> tuple[list[Table], Path]:
    """Run the experiments of ``tables`` and write ``tables.md`` and ``tables.csv`` to ``out``.

    Returns:
        The tables and the Markdown file.
    """
    root, out = Path(root).expanduser(), Path(out).expanduser()
    results: dict[Experiment, EvaluationResult] = {}
    started = time.perf_counter()
    for exp in plan(tables, settings):
        print(f"[{time.perf_counter() - started:6.1f} s] {exp.key}", file=sys.stderr)
        results[exp] = run_experiment(exp, root, out, settings)
    source = data_source(root)
    built = build_tables(results, settings, source)
    seconds = time.perf_counter() - started
    header = (
        f"# HelmetPoser baselines: the paper's Tables 3-11 regenerated\n\n"
        f"Data: **{source}** under `{root}`; {len(results)} training runs in {seconds:.0f} s.\n"
    )
    md = write_text(out / "tables.md", header + "\n" + "\n".join(t.markdown() for t in built))
    _write_csv(out / "tables.csv", built)
    return built, md


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``python -m baselines.tables``."""
    p = argparse.ArgumentParser(
        prog="python -m baselines.tables",
        description="Train and evaluate the runs behind the paper's Tables 3-11; write them "
        "as Markdown and CSV.",
    )
    p.add_argument("--root", required=True, help="dataset root")
    p.add_argument("--out", required=True, help="output folder (runs/, tables.md, tables.csv)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="small run: tiny networks, few epochs; generates a short synthetic twin "
        "when the root is empty and limits the presets to the sequences present",
    )
    p.add_argument(
        "--tables",
        default=None,
        help="comma-separated labels (tb3,tb4,tb5,tb6,tb8,tb9,tb10,tb11); default all",
    )
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--max-steps-per-epoch", type=int, default=None)
    p.add_argument("--device", choices=["cpu", "cuda"], default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument(
        "--residual",
        action="store_true",
        help="residual output heads (predict the change from the previous bias)",
    )
    p.add_argument(
        "--restrict-to-available",
        action="store_true",
        help="limit the presets to the sequences present under the root",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m baselines.tables``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    wanted = [t.strip().lower() for t in args.tables.split(",")] if args.tables else None
    known = sorted({t for e in EXPERIMENTS for t in e.tables}, key=lambda t: int(t[2:]))
    unknown = [t for t in wanted or [] if t not in known]
    if unknown:
        parser.error(f"--tables: no table {','.join(unknown)}; choose from {','.join(known)}")
    settings = QUICK_SETTINGS if args.quick else TableSettings()
    overrides = {
        k: v
        for k, v in {
            "epochs": args.epochs, "batch_size": args.batch_size, "device": args.device,
            "max_steps_per_epoch": args.max_steps_per_epoch, "seed": args.seed,
        }.items()
        if v is not None
    }  # fmt: skip
    if args.restrict_to_available:
        overrides["restrict"] = True
    if args.residual:
        overrides["residual"] = True
    settings = replace(settings, **overrides)
    root = Path(args.root).expanduser()
    if args.quick:
        ensure_quick_twin(root, settings)
    try:
        built, md = run_tables(root, args.out, settings, wanted)
    except (TrainError, BaselineDataError, *user_errors()) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(t.markdown() for t in built))
    print(f"wrote {md} and {md.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
