"""The end-to-end demo: data, ground truth, both baselines, the Delta-alpha table, plots.

With no real bags under ``ROOT/raw`` it simulates a small synthetic twin (all ten subjects,
90 s per sequence instead of five minutes), prepares it (ground-truth biases, HDF5 cache),
trains small LSTM and Transformer baselines briefly on every subject but D (the paper
protocol),
evaluates both on D_w, D_r, D_c, prints the Delta-alpha reduction table and writes plots.
Pointed at a root holding the real HelmetPoser bags, the same command uses them (the paper
protocol restricted to the sequences present).

Usage::

    python -m baselines.demo       # ./helmetposer-demo; 89-109 s measured on 2 CPU cores
    python -m baselines.demo --root ~/helmetposer --out results/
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

from baselines.checkpoints import CheckpointError, load_pair
from baselines.data import (
    REAL_LABEL,
    SYNTHETIC_LABEL,
    BaselineDataError,
    available_sequences,
    data_source,
    restrict_protocol,
    user_errors,
)
from baselines.evaluate import REFERENCE_ROWS, EvaluationResult, evaluate_pair
from baselines.files import write_csv, write_text
from baselines.train import TrainConfig, TrainError, train

__all__ = ["DemoResult", "DemoSettings", "main", "prepare_demo_data", "run_demo", "summary_table"]

DEFAULT_ROOT = Path("helmetposer-demo")
TEST_SUBJECT = "D"


@dataclass(frozen=True)
class DemoSettings:
    """What the demo simulates and how long it trains.

    Attributes:
        subjects: Subjects of the synthetic twin (must include D, the test subject).
        duration_s: Length of each synthetic sequence [s].
        seed: Seed of the twin and of the training runs.
        epochs: Training epochs per model.
        batch_size: Batch size.
        lr: Adam learning rate.
        window: ``w``, IMU samples per step.
        lstm_history: LSTM history (steps).
        lstm_hidden: LSTM hidden size.
        transformer_history: Transformer history (steps).
        transformer_stride: Steps between Transformer samples (more samples from short data).
        d_model: Transformer width.
        nhead: Transformer heads.
        dim_feedforward: Transformer feed-forward width.
        residual: Networks predict the change from the previous bias (an option beyond the
            paper; on a short training run it starts from persistence instead of from zero).
        threads: torch CPU threads for training (1: these small networks gain nothing
            from more, and a machine shared with other jobs loses a lot).
        device: ``cpu`` or ``cuda``.
        progress: Show tqdm bars.
    """

    subjects: str = "A,B,C,D,E,F,G,H,I,J"
    duration_s: float = 90.0
    seed: int = 0
    epochs: int = 30
    batch_size: int = 16
    lr: float = 2e-3
    window: int = 10
    lstm_history: int = 32
    lstm_hidden: int = 64
    transformer_history: int = 50
    transformer_stride: int = 25
    d_model: int = 64
    nhead: int = 4
    dim_feedforward: int = 128
    residual: bool = True
    threads: int | None = 1
    device: str = "cpu"
    progress: bool = True

    def train_configs(self, root: Path, out: Path, protocol: str) -> dict[str, TrainConfig]:
        """The two training runs."""
        common = {
            "root": str(root), "protocol": protocol, "window": self.window,
            "epochs": self.epochs, "batch_size": self.batch_size, "lr": self.lr,
            "seed": self.seed, "device": self.device, "progress": self.progress,
            "residual": self.residual, "threads": self.threads,
        }  # fmt: skip
        return {
            "lstm": TrainConfig(
                out=str(out / "lstm"), model="lstm", history=self.lstm_history,
                hidden_size=self.lstm_hidden, **common,
            ),
            "transformer": TrainConfig(
                out=str(out / "transformer"), model="transformer",
                history=self.transformer_history, stride=self.transformer_stride,
                d_model=self.d_model, nhead=self.nhead, dim_feedforward=self.dim_feedforward,
                **common,
            ),
        }  # fmt: skip


@dataclass
class DemoResult:
    """What the demo produced.

    Attributes:
        source: ``"synthetic twin"`` or ``"real HelmetPoser"``.
        protocol: The protocol used.
        evaluations: Per model, the evaluation on the test sequences.
        table: The printed Markdown summary.
        paths: Files written.
        seconds: Per stage wall time.
    """

    source: str
    protocol: str
    evaluations: dict[str, EvaluationResult]
    table: str
    paths: dict[str, Path] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def prepare_demo_data(root: Path, settings: DemoSettings) -> tuple[str, list[str]]:
    """Make sure ``root`` holds data: the real bags if present, else a synthetic twin.

    Returns:
        The data source label and the available sequence ids.
    """
    raw = root / "raw"
    present = available_sequences(root)
    if present:
        return data_source(root), present
    if TEST_SUBJECT not in settings.subjects.replace(" ", "").split(","):
        raise BaselineDataError(
            f"the demo tests on subject {TEST_SUBJECT}; add it to --subjects ({settings.subjects})"
        )
    from helmetposer_data import synthetic

    _log(
        f"no bags under {raw}: simulating a synthetic twin (subjects {settings.subjects}, "
        f"{settings.duration_s:.0f} s per sequence)"
    )
    synthetic.generate_dataset(
        raw, subjects=settings.subjects, duration_s=settings.duration_s, seed=settings.seed
    )
    return SYNTHETIC_LABEL, available_sequences(root)


def _prepare_all(root: Path, sequences: Sequence[str]) -> None:
    """Prepare (ground truth + HDF5 cache) every sequence once, before training."""
    from helmetposer_data.dataset import HelmetPoserDataset

    HelmetPoserDataset(root, sequences=list(sequences), sample="window", normalize=False)


def _pct(value: float) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{100 * value:.1f}%"


def summary_table(evaluations: Mapping[str, EvaluationResult], source: str) -> tuple[str, list]:
    """The Delta-alpha reduction table: rows = corrections, columns = test sequences.

    Returns:
        The Markdown text and the records (for the CSV).
    """
    first = next(iter(evaluations.values()))
    sequences = list(dict.fromkeys(r["sequence"] for r in first.rows))
    ordered: list[tuple[str, dict[str, Any]]] = []
    for ref in REFERENCE_ROWS:
        ordered.append((ref, {r["sequence"]: r for r in first.rows if r["row"] == ref}))
    for result in evaluations.values():
        names = list(dict.fromkeys(r["row"] for r in result.rows if r["row"] not in REFERENCE_ROWS))
        for name in names:
            ordered.append((name, {r["sequence"]: r for r in result.rows if r["row"] == name}))
    none = ordered[0][1]
    lines = [
        f"Δα reduction (Eq. 12) on the held-out subject {TEST_SUBJECT}; data: **{source}**",
        "",
        "| correction | " + " | ".join(sequences) + " |",
        "|" + " --- |" * (len(sequences) + 1),
        "| Δα before correction [m] | "
        + " | ".join(f"{none[s]['delta_alpha_before_m']:.4f}" for s in sequences)
        + " |",
    ]
    records = []
    for name, by_seq in ordered:
        cells = [_pct(by_seq[s]["delta_alpha_reduction"]) if s in by_seq else "n/a"
                 for s in sequences]  # fmt: skip
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        records += [{"data": source, **r} for r in by_seq.values()]
    return "\n".join(lines) + "\n", records


def run_demo(
    root: str | Path = DEFAULT_ROOT,
    out: str | Path | None = None,
    settings: DemoSettings = DemoSettings(),
) -> DemoResult:
    """Run the whole demo; see the module docstring.

    Args:
        root: Dataset root (``ROOT/raw`` bags; a synthetic twin is simulated there if empty).
        out: Results folder (default ``ROOT/demo``).
        settings: Twin size and training options.
    """
    root = Path(root).expanduser()
    out = Path(out).expanduser() if out is not None else root / "demo"
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    source, present = prepare_demo_data(root, settings)
    seconds["data"] = time.perf_counter() - t0
    protocol = restrict_protocol("paper", present)
    _log(f"data: {source}, {len(present)} sequences; protocol: {protocol}")
    t1 = time.perf_counter()
    _prepare_all(root, present)
    seconds["prepare"] = time.perf_counter() - t1
    evaluations: dict[str, EvaluationResult] = {}
    paths: dict[str, Path] = {}
    for model, config in settings.train_configs(root, out, protocol).items():
        t2 = time.perf_counter()
        _log(f"training {model} ({config.epochs} epochs)")
        train(config)
        seconds[f"train_{model}"] = time.perf_counter() - t2
        t3 = time.perf_counter()
        pair = load_pair(config.out, "best", device=settings.device)
        evaluations[model] = evaluate_pair(pair, out=Path(config.out) / "eval",
                                           device=settings.device)  # fmt: skip
        paths.update({f"{model}_{k}": v for k, v in evaluations[model].paths.items()})
        seconds[f"evaluate_{model}"] = time.perf_counter() - t3
    table, records = summary_table(evaluations, source)
    seconds["total"] = time.perf_counter() - t0
    timing = ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items())
    text = f"# HelmetPoser baselines demo\n\n{table}\nProtocol: `{protocol}`. Time: {timing}.\n"
    paths["table_md"] = write_text(out / "demo.md", text)
    paths["table_csv"] = write_csv(out / "demo.csv", records)
    return DemoResult(source, protocol, evaluations, table, paths, seconds)


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``python -m baselines.demo``."""
    d = DemoSettings()
    p = argparse.ArgumentParser(
        prog="python -m baselines.demo",
        description="End-to-end demo: (synthetic) data, ground truth, LSTM and Transformer "
        "baselines, Δα table and plots. Uses the real bags when ROOT/raw has them.",
    )
    p.add_argument("--root", default=str(DEFAULT_ROOT), help=f"dataset root ({DEFAULT_ROOT})")
    p.add_argument("--out", default=None, help="results folder (default ROOT/demo)")
    p.add_argument("--subjects", default=d.subjects, help="subjects of the synthetic twin")
    p.add_argument("--duration", type=float, default=d.duration_s, help="seconds per sequence")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--device", choices=["cpu", "cuda"], default=d.device)
    p.add_argument(
        "--paper-head",
        dest="residual",
        action="store_false",
        help="plain output head as in the paper (default: residual head)",
    )
    p.add_argument("--no-progress", dest="progress", action="store_false")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m baselines.demo``."""
    args = build_parser().parse_args(argv)
    settings = replace(
        DemoSettings(), subjects=args.subjects, duration_s=args.duration, epochs=args.epochs,
        seed=args.seed, device=args.device, progress=args.progress, residual=args.residual,
    )  # fmt: skip
    try:
        result = run_demo(args.root, args.out, settings)
    except (BaselineDataError, TrainError, CheckpointError, *user_errors()) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(result.table)
    if result.source == REAL_LABEL:
        print("(real HelmetPoser data)")
    print("time: " + ", ".join(f"{k} {v:.0f} s" for k, v in result.seconds.items()))
    print("wrote " + ", ".join(str(p) for p in result.paths.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
