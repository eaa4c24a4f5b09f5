"""Regenerate the layout of the paper's Tables 3-11 (Section IV) by training and evaluating.

For each configuration, every seed trains a network pair with a bias input (selected on its
teacher-forced validation loss; evaluated teacher-forced and autoregressive) and an
``imu-only`` pair; all are evaluated on the test split with the reference rows
(:mod:`baselines.evaluate`). Network cells are ``mean ± std`` over the seeds.

=========  ==========================================================================
paper      what
=========  ==========================================================================
tb3, tb4   LSTM (history 32) and Transformer (history 100), protocol ``paper``: test loss
           and Delta-alpha reduction on D1-D3 (``D_w``, ``D_r``, ``D_c``)
tb5        LSTM input-window sweep: history 20 / 10 / 6 steps, loss on D1-D3
tb6        Transformer sweep: history 32 / 20 / 10 / 6 steps, loss on D1-D3
tb8, tb9   cross-motion: train on one motion (``cross_motion:w|r|c``), loss on the others
tb10, tb11 cross-IMU: history 6, trained on the Livox, tested on the VectorNav (helmet
           frame): loss and Delta-alpha reduction on D1-D3
=========  ==========================================================================

(The paper's LaTeX labels skip ``tb7``.) The paper's "input window" of Tables 5-6 is the
number of steps of the history (32 steps = 16 s); ``w`` (IMU samples per step) stays 10.
Every table carries the reference rows of its protocol, says which data it ran on
(``synthetic twin`` or ``real HelmetPoser``), with which configuration, and on what the
checkpoints were selected (``selected on test`` for ``paper_as_published``). The runs use
:func:`baselines.config.learning_run`'s inputs (``TablePlan.base`` for the pairs with a bias
input, ``TablePlan.imu_only`` for the imu-only pairs).
``python -m baselines.tables`` is in :mod:`baselines.cli`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from baselines.checkpoints import BaselinePair, load_pair
from baselines.config import FEEDS, Feed, ModelKind, RunConfig, training_feeds
from baselines.data import available_sequences, data_source, restrict_protocol
from baselines.evaluate import ROW_NONE, EvaluationResult, Record, evaluate_pairs
from baselines.files import write_csv, write_text
from baselines.options import (
    USER_ERRORS,
    add_groundtruth_options,
    add_input_options,
    add_model_options,
    add_optim_options,
    overrides,
    parse_feeds,
)
from baselines.presets import PAPER, QUICK, TwinSpec, learning_run, learning_window, paper_setup
from baselines.train import LOSS_UNIT, train

__all__ = [
    "EXPERIMENTS",
    "FULL_PLAN",
    "QUICK_PLAN",
    "Experiment",
    "Table",
    "TablePlan",
    "build_tables",
    "ensure_twin",
    "plan",
    "run_experiment",
    "run_tables",
]

PAPER_TEST = ("D_w", "D_r", "D_c")
PAPER_TEST_NAMES = {"D_w": "D1 (D_w)", "D_r": "D2 (D_r)", "D_c": "D3 (D_c)"}
MOTION_NAMES = {"w": "Walk", "r": "Run", "c": "Stair"}
MODEL_NAMES = {"lstm": "LSTM", "transformer": "Transformer"}


@dataclass(frozen=True)
class Experiment:
    """One configuration of the tables (trained once per seed and bias-input group).

    Attributes:
        key: Folder name under ``OUT/runs``.
        model: ``"lstm"`` or ``"transformer"``.
        history: Steps per sample.
        protocol: Split preset.
        tables: Which tables use it.
    """

    key: str
    model: ModelKind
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
    pairs: tuple[tuple[ModelKind, int, str], ...] = (
        ("lstm", 32, "tb8"),
        ("transformer", 100, "tb9"),
    )
    for model, history, table in pairs:
        runs += [
            Experiment(
                f"{model}_h{history}_cross_motion_{m}",
                model,
                history,
                f"cross_motion:{m}",
                (table,),
            )
            for m in MOTION_NAMES
        ]
    kinds: tuple[ModelKind, ...] = ("lstm", "transformer")
    runs += [
        Experiment(f"{model}_h6_cross_imu", model, 6, "cross_imu", ("tb10", "tb11"))
        for model in kinds
    ]
    return runs


#: All configurations behind Tables 3-11.
EXPERIMENTS: list[Experiment] = _experiments()


@dataclass(frozen=True)
class TablePlan:
    """How the tables are run: the one run configuration plus what only the tables need.

    Attributes:
        base: The run configuration every experiment derives from (model kind, history,
            protocol, feed and seed are set per run).
        seeds: Seeds per configuration (mean ± std in the cells).
        feeds: Feeds reported (``imu-only`` trains its own pairs).
        max_history: Cap on the history length (quick runs on short sequences).
        restrict: Limit the presets to the sequences present under the root.
        twin: Simulate this twin when the root holds no data (None: never).
        as_published: Use ``paper_as_published`` (validation = test) wherever an
            experiment uses ``paper``; the tables then say "selected on test".
        imu_only: The run configuration of the ``imu-only`` pairs (None: ``base``).
        paper_rows: Also train Tables 3-4's models as in the paper
            (:func:`baselines.presets.paper_setup`: plain head, previous label, last
            ``w = 10`` samples), reported beside the improved variants.
        window_by_kind: Give each experiment's model kind its own input window
            (:func:`baselines.presets.learning_window`: pooled for the LSTM, the paper's
            last ``w`` for the Transformer); False keeps ``base``'s for every kind (an
            explicit ``--input-window``).
    """

    base: RunConfig = field(default_factory=lambda: _learning(PAPER, "teacher-forced"))
    seeds: int = 3
    feeds: tuple[Feed, ...] = FEEDS
    max_history: int | None = None
    restrict: bool = False
    twin: TwinSpec | None = None
    as_published: bool = False
    imu_only: RunConfig | None = field(default_factory=lambda: _learning(PAPER, "imu-only"))
    paper_rows: bool = True
    window_by_kind: bool = True

    def run_base(self, feed: Feed) -> RunConfig:
        """The configuration the runs of ``feed`` derive from."""
        if feed == "imu-only" and self.imu_only is not None:
            return self.imu_only
        return self.base

    def kind_run(
        self, config: RunConfig, kind: ModelKind, feed: Feed, history: int | None = None
    ) -> RunConfig:
        """``config`` for one model kind: ``with_kind``, then the kind's window if by kind."""
        run = config.with_kind(kind, history=history)
        return learning_window(run, feed) if self.window_by_kind else run

    def describe(self) -> str:
        """One line for the table captions."""
        cap = f", history capped at {self.max_history}" if self.max_history else ""
        data = self.base.data
        inputs = f"{data.sample.input_window} window (w={data.sample.input_samples})"
        if self.window_by_kind and "teacher-forced" in training_feeds(self.feeds):
            kinds: tuple[ModelKind, ...] = ("lstm", "transformer")
            runs = {kind: self.kind_run(self.base, kind, "teacher-forced") for kind in kinds}
            windows = [f"{kind} {run.data.sample.input_window}" for kind, run in runs.items()]
            inputs = f"{' / '.join(windows)} window (w={data.sample.input_samples})"
        if self.imu_only is not None and "imu-only" in self.feeds:
            only = self.imu_only
            extra = " + running-mean context" if only.data.context else ""
            skip = ", linear skip" if only.model.linear_skip else ""
            inputs += (
                f"; imu-only pairs: {only.data.sample.input_window} window{extra}{skip}, "
                f"weight decay {only.optim.weight_decay}, lr {only.optim.lr}"
            )
        return (
            f"{self.base.model.describe(both_kinds=True)}; {self.base.optim.describe()}; "
            f"anchor {data.anchor}, {inputs}; {self.seeds} seed(s){cap}; "
            f"feeds {', '.join(self.feeds)}"
        )


def _learning(config: RunConfig, feed: Feed) -> RunConfig:
    return learning_run(replace(config, progress=False, resume=True, plots=False), feed)


#: The full tables: the paper's networks and epochs with :func:`learning_run`'s inputs, 3 seeds.
FULL_PLAN = TablePlan()

#: ``--quick``: tiny networks for 12 short epochs, 3 seeds (issue 15: >= 3), a 4-subject 60 s twin.
_QUICK_BASE = replace(
    QUICK, optim=replace(QUICK.optim, epochs=12, max_steps_per_epoch=20, threads=1)
)
QUICK_PLAN = replace(
    FULL_PLAN,
    base=_learning(_QUICK_BASE, "teacher-forced"),
    imu_only=_learning(_QUICK_BASE, "imu-only"),
    seeds=3,
    max_history=40,
    restrict=True,
    twin=TwinSpec(subjects="A,B,C,D", duration_s=60.0),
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
        caption: Data source, configuration, selection.
    """

    label: str
    title: str
    header: list[str]
    rows: list[list[str]]
    records: list[Record] = field(default_factory=list)
    caption: str = ""

    def markdown(self) -> str:
        """The table as Markdown with its caption."""
        lines = [f"### Table {self.label[2:]} ({self.label}): {self.title}", "", self.caption, ""]
        lines.append("| " + " | ".join(self.header) + " |")
        lines.append("|" + " --- |" * len(self.header))
        lines += ["| " + " | ".join(row) + " |" for row in self.rows]
        return "\n".join(lines) + "\n"


def plan(tables: Sequence[str] | None = None, settings: TablePlan = FULL_PLAN) -> list[Experiment]:
    """The experiments needed for ``tables`` (all by default), histories capped per plan."""
    wanted = set(tables or [t for e in EXPERIMENTS for t in e.tables])
    chosen = [e for e in EXPERIMENTS if wanted & set(e.tables)]
    if settings.max_history:
        chosen = [replace(e, history=min(e.history, settings.max_history)) for e in chosen]
    if settings.as_published:
        chosen = [
            replace(e, protocol="paper_as_published") if e.protocol == "paper" else e
            for e in chosen
        ]
    return chosen


def run_experiment(exp: Experiment, root: Path, out: Path, settings: TablePlan) -> EvaluationResult:
    """Train (or resume) every seed and group of one experiment and evaluate them together."""
    protocol = exp.protocol
    base = settings.base
    if settings.restrict:
        present = available_sequences(root, base.data.groundtruth)
        protocol = restrict_protocol(protocol, present)
    pairs: list[BaselinePair] = []
    groups: list[tuple[str, Feed, RunConfig]] = [
        (feed, feed, settings.kind_run(settings.run_base(feed), exp.model, feed, exp.history))
        for feed in training_feeds(settings.feeds)
    ]
    with_bias = "teacher-forced" in training_feeds(settings.feeds)
    if settings.paper_rows and with_bias and {"tb3", "tb4"} & set(exp.tables):
        paper = paper_setup(settings.base.with_kind(exp.model, history=exp.history))
        groups.append(("paper", "teacher-forced", paper))
    for name, feed, base in groups:
        for seed in range(settings.seeds):
            run_dir = out / "runs" / exp.key / f"{name}_s{seed}"
            config = replace(
                base.with_data(root=str(root), protocol=protocol, feed=feed).with_optim(
                    seed=base.optim.seed + seed
                ),
                out=str(run_dir),
            )
            train(config)
            pairs.append(load_pair(run_dir, "best", device=base.optim.device))
    device = base.optim.device
    return evaluate_pairs(
        pairs,
        feeds=settings.feeds,
        out=out / "runs" / exp.key / "eval",
        plots=False,
        device=device if device != "auto" else "cpu",
    )


# --------------------------------------------------------------------------- aggregation


@dataclass(frozen=True)
class _Summary:
    mean: float
    std: float
    n: int

    def cell(self, percent: bool = False) -> str:
        if not math.isfinite(self.mean):
            return "n/a"
        scale, digits, unit = (100.0, 1, " %") if percent else (1.0, 3, "")
        text = f"{scale * self.mean:.{digits}f}"
        if self.n > 1:
            text += f" ± {scale * self.std:.{digits}f}"
        return text + unit


def _summary(result: EvaluationResult, row: str, sequences: Sequence[str], metric: str) -> _Summary:
    """Mean over ``sequences`` per seed, then mean ± std over seeds."""
    per_seed: dict[str, list[float]] = {}
    for r in result.rows:
        if r["row"] == row and r["sequence"] in sequences:
            per_seed.setdefault(str(r["seed"]), []).append(float(r[metric]))
    values = [sum(v) / len(v) for v in per_seed.values() if len(v) == len(sequences)]
    if not values:
        return _Summary(math.nan, math.nan, 0)
    mean = sum(values) / len(values)
    std = (
        math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))
        if len(values) > 1
        else 0.0
    )
    return _Summary(mean, std, len(values))


def _row_names(result: EvaluationResult) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """(network rows, reference rows) as ``(row, feed)`` in first-seen order."""
    seen: dict[tuple[str, str], str] = {}
    for r in result.rows:
        seen.setdefault((str(r["row"]), str(r["feed"])), str(r["kind"]))
    network = [k for k, kind in seen.items() if kind == "network"]
    reference = [k for k, kind in seen.items() if kind == "reference"]
    return network, reference


def _loss_cell(result: EvaluationResult, row: str, sequences: Sequence[str]) -> str:
    acc = _summary(result, row, sequences, "loss_acc").cell()
    gyro = _summary(result, row, sequences, "loss_gyro").cell()
    return f"{acc} / {gyro}"


def _reduction_cell(result: EvaluationResult, row: str, sequences: Sequence[str]) -> str:
    return _summary(result, row, sequences, "delta_alpha_reduction").cell(percent=True)


def _record(table: str, exp: Experiment, result: EvaluationResult, row: Record) -> Record:
    extra: Record = {
        "table": table,
        "experiment": exp.key,
        "model": exp.model,
        "history": exp.history,
        "protocol": exp.protocol,
        "data": result.source,
    }
    return {**extra, **row}


def _by_table(results: Mapping[Experiment, EvaluationResult], label: str) -> list[Experiment]:
    return [e for e in results if label in e.tables]


def _test_columns(
    results: Mapping[Experiment, EvaluationResult], exps: Sequence[Experiment]
) -> list[str]:
    seen = {str(r["sequence"]) for e in exps for r in results[e].rows}
    return [s for s in PAPER_TEST if s in seen] + sorted(seen - set(PAPER_TEST))


Cell = Callable[[EvaluationResult, str, Sequence[str]], str]


def _per_sequence_table(
    label: str,
    title: str,
    first: str,
    cell: Cell,
    results: Mapping[Experiment, EvaluationResult],
    name: Callable[[Experiment], str],
) -> Table:
    exps = _by_table(results, label)
    columns = _test_columns(results, exps)
    table = Table(label, title, [first, *(PAPER_TEST_NAMES.get(c, c) for c in columns)], [])
    for exp in exps:
        network, _ = _row_names(results[exp])
        for row, feed in network:
            paper = " as in the paper" if "as in the paper" in row else ""
            table.rows.append(
                [f"{name(exp)}{paper} [{feed}]", *(cell(results[exp], row, [c]) for c in columns)]
            )
        table.records += [_record(label, exp, results[exp], r) for r in results[exp].rows]
    if exps:
        reference = results[exps[0]]
        _, refs = _row_names(reference)
        for row, feed in refs:
            table.rows.append(
                [f"reference: {row} [{feed}]", *(cell(reference, row, [c]) for c in columns)]
            )
        before = [_summary(reference, ROW_NONE, [c], "delta_alpha_before_m") for c in columns]
        table.rows.append(["Δα before correction [m]", *(f"{s.mean:.4f}" for s in before)])
    return table


def _cross_motion_table(
    label: str, title: str, results: Mapping[Experiment, EvaluationResult]
) -> Table:
    table = Table(label, title, ["Training Movement", "Test Movement A", "Test Movement B"], [])
    for exp in _by_table(results, label):
        result = results[exp]
        motion = exp.protocol.split(":")[1][0]
        tested = sorted({str(r["sequence"]) for r in result.rows})
        network, refs = _row_names(result)
        for prefix, (row, feed) in [("", n) for n in network] + [("reference: ", r) for r in refs]:
            cells = []
            for other in (m for m in MOTION_NAMES if m != motion):
                seqs = [s for s in tested if s.endswith(f"_{other}")]
                value = _loss_cell(result, row, seqs) if seqs else "n/a"
                cells.append(f"{value} ({MOTION_NAMES[other]})")
            table.rows.append([f"{MOTION_NAMES[motion]}: {prefix}{row} [{feed}]", *cells])
        table.records += [_record(label, exp, result, r) for r in result.rows]
    return table


def build_tables(
    results: Mapping[Experiment, EvaluationResult], settings: TablePlan, source: str
) -> list[Table]:
    """Arrange evaluated experiments in the paper's table layouts."""

    def model(e: Experiment) -> str:
        return f"{MODEL_NAMES[e.model]} (history {e.history})"

    def history(e: Experiment) -> str:
        return str(e.history)

    loss, reduction = _loss_cell, _reduction_cell
    tables = [
        _per_sequence_table("tb3", "Original Model Loss Value", "Model", loss, results, model),
        _per_sequence_table(
            "tb4",
            "Models' Performance Metric (Δα reduction, Eq. 12)",
            "Model",
            reduction,
            results,
            model,
        ),
        _per_sequence_table(
            "tb5",
            "LSTM's Loss Across Different Input Window",
            "Input Window",
            loss,
            results,
            history,
        ),
        _per_sequence_table(
            "tb6",
            "Transformer's Loss Across Different Input Window",
            "Input Window",
            loss,
            results,
            history,
        ),
        _cross_motion_table("tb8", "LSTM Loss Value Across Different Movements", results),
        _cross_motion_table("tb9", "Transformer Loss Value Across Different Movements", results),
        _per_sequence_table("tb10", "Models' Loss On VectorNav IMU", "Model", loss, results, model),
        _per_sequence_table(
            "tb11", "Δα Reduction On VectorNav IMU", "Model", reduction, results, model
        ),
    ]
    kept = [t for t in tables if t.rows]
    for table in kept:
        exps = _by_table(results, table.label)
        protocols = sorted({e.protocol for e in exps})
        on_test = any(results[e].selected_on_test for e in exps)
        selection = (
            "**Checkpoints selected on test** (validation = test, as the paper did)"
            if on_test
            else "Checkpoints selected on the validation split (a held-out training subject, "
            "disjoint from test)"
        )
        table.caption = (
            f"Data: **{source}**. Protocol(s): {', '.join(protocols)}. {selection}. "
            f"Configuration: {settings.describe()}. Autoregressive rows run the teacher-forced "
            "pair, selected on its teacher-forced validation loss. Loss cells are "
            f"`acc / gyro`: {LOSS_UNIT}. Reference rows: see docs/BASELINES.md."
        )
    return kept


def ensure_twin(root: Path, twin: TwinSpec) -> list[str]:
    """Simulate ``twin`` under ``root`` unless recordings are already there."""
    present = available_sequences(root)
    if present:
        return present
    from helmetposer_data import synthetic
    from helmetposer_data.layout import DatasetRoot

    print(
        f"no data under {root}: generating a synthetic twin (subjects {twin.subjects}, "
        f"{twin.duration_s:.0f} s per sequence)",
        file=sys.stderr,
    )
    synthetic.generate_dataset(
        DatasetRoot(root).raw_dir,
        subjects=twin.subjects,
        duration_s=twin.duration_s,
        seed=twin.seed,
    )
    return available_sequences(root)


def run_tables(
    root: str | Path,
    out: str | Path,
    settings: TablePlan = FULL_PLAN,
    tables: Sequence[str] | None = None,
) -> tuple[list[Table], Path]:
    """Run the experiments of ``tables`` and write ``tables.md`` and ``tables.csv`` to ``out``.

    Returns:
        The tables and the Markdown file.
    """
    root, out = Path(root).expanduser(), Path(out).expanduser()
    if settings.twin is not None:
        ensure_twin(root, settings.twin)
    results: dict[Experiment, EvaluationResult] = {}
    started = time.perf_counter()
    for exp in plan(tables, settings):
        print(f"[{time.perf_counter() - started:6.1f} s] {exp.key}", file=sys.stderr)
        results[exp] = run_experiment(exp, root, out, settings)
    source = data_source(root)
    built = build_tables(results, settings, source)
    seconds = time.perf_counter() - started
    on_test = [e.key for e, r in results.items() if r.selected_on_test]
    warning = f"\n**Selected on test:** {', '.join(on_test)}.\n" if on_test else ""
    header = (
        f"# HelmetPoser baselines: the paper's Tables 3-11 regenerated\n\n"
        f"Data: **{source}** under `{root}`; {len(results)} configurations x "
        f"{settings.seeds} seed(s) in {seconds:.0f} s.\n{warning}"
    )
    md = write_text(out / "tables.md", header + "\n" + "\n".join(t.markdown() for t in built))
    write_csv(out / "tables.csv", [r for t in built for r in t.records])
    return built, md


def known_tables() -> list[str]:
    """Every table label, in order."""
    return sorted({t for e in EXPERIMENTS for t in e.tables}, key=lambda t: int(t[2:]))


# --------------------------------------------------------------------------- command line


def tables_parser() -> argparse.ArgumentParser:
    """Options of ``python -m baselines.tables``."""
    p = argparse.ArgumentParser(
        prog="python -m baselines.tables",
        description="Train and evaluate the runs behind the paper's Tables 3-11 (with the "
        "reference rows and several seeds); write them as Markdown and CSV.",
    )
    p.add_argument("--root", required=True, help="dataset root")
    p.add_argument("--out", required=True, help="output folder (runs/, tables.md, tables.csv)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="small run: tiny networks, 12 short epochs, 3 seeds; simulates a "
        "4-subject twin when the root is empty; presets limited to the sequences "
        "present",
    )
    p.add_argument(
        "--tables",
        default=None,
        help=f"comma-separated labels ({','.join(known_tables())}); default all",
    )
    p.add_argument(
        "--seeds", type=int, default=None, help="seeds per configuration (3, also with --quick)"
    )
    p.add_argument("--feeds", type=parse_feeds, default=None, help="feeds reported (all three)")
    p.add_argument(
        "--as-published",
        action="store_true",
        help="use paper_as_published (validation = test) instead of paper",
    )
    p.add_argument(
        "--restrict-to-available",
        action="store_true",
        help="limit the presets to the sequences present under the root",
    )
    add_input_options(p)
    add_groundtruth_options(p)
    add_model_options(p)
    add_optim_options(p)
    return p


def tables_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m baselines.tables``."""
    from pathlib import Path

    parser = tables_parser()
    args = parser.parse_args(argv)
    wanted = [t.strip().lower() for t in args.tables.split(",")] if args.tables else None
    unknown = [t for t in wanted or [] if t not in known_tables()]
    if unknown:
        parser.error(
            f"--tables: no table {','.join(unknown)}; choose from {','.join(known_tables())}"
        )
    plan = QUICK_PLAN if args.quick else FULL_PLAN
    try:
        changes: dict[str, object] = {
            "base": overrides(plan.base, args),
            "imu_only": overrides(plan.run_base("imu-only"), args),
        }
        if args.seeds is not None:
            changes["seeds"] = args.seeds
        if args.feeds is not None:
            changes["feeds"] = args.feeds
        if args.as_published:
            changes["as_published"] = True
        if args.restrict_to_available:
            changes["restrict"] = True
        if args.input_window is not None:
            changes["window_by_kind"] = False
        plan = replace(plan, **changes)  # type: ignore[arg-type]
        built, md = run_tables(Path(args.root), Path(args.out), plan, wanted)
    except USER_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(t.markdown() for t in built))
    print(f"wrote {md} and {md.with_suffix('.csv')}")
    return 0


if __name__ == "__main__":
    sys.exit(tables_main())
