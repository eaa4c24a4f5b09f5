"""Reproduce the baselines' design choices on the validation subject C (never on D).

Issue 15, item 3: the choices of :func:`baselines.presets.learning_run` (the Kalman anchor,
the pooled window, the running-mean context row, the linear skip, weight decay and the
imu-only learning rate) are made here by one-at-a-time ablations from the current choice,
scored on subject C (the ``paper`` protocol's validation split). Subject D is neither
simulated nor read: the runs train on A, B, E, stop early on C and are evaluated on C.

CPU-cheap on purpose (a tiny twin: four subjects of 60 s; QUICK-sized LSTM, a few epochs;
one seed unless ``--seeds``): the figures say which way a choice goes and by how much, not
the final numbers. The score of a variant is its network row on C_w / C_r / C_c, feed
teacher-forced for the variants with a bias input and imu-only for the others: RMS to the
twin's true effective error (delivered frame, Eq. 10 weighting) per sensor, and the Eq. 12
Delta-alpha reduction against the true motion, means over the three sequences.

Usage::

    python -m benchmarks.select_baselines [--root DIR] [--seeds N] [--epochs N]
    python -m benchmarks.select_baselines --size demo --kind lstm|transformer --seeds 3 \
        --variants "TF last,TF pooled"   # one choice at the demo's size
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from baselines.checkpoints import load_pair
from baselines.config import RunConfig
from baselines.data import available_sequences
from baselines.evaluate import evaluate_pairs
from baselines.presets import IMU_ONLY_WEIGHT_DECAY, QUICK, demo_base, learning_run
from baselines.train import train

SUBJECTS = "A,B,C,E"
#: ``--size demo``: every subject but D, as the demo's ``paper`` protocol trains on.
DEMO_SUBJECTS = "A,B,C,E,F,G,H,I,J"
MOTIONS = ("w", "r", "c")
VALIDATION = ",".join(f"C_{m}" for m in MOTIONS)


def protocol(subjects: str) -> str:
    """Train on ``subjects`` but C; stop early on C; evaluate on C. No D anywhere."""
    train = ",".join(f"{s}_{m}" for s in subjects.split(",") if s != "C" for m in MOTIONS)
    return f"name=select;train={train};val={VALIDATION};test={VALIDATION}"


PROTOCOL = protocol(SUBJECTS)

Variant = tuple[str, str, Callable[[RunConfig], RunConfig]]


def _base(epochs: int, size: str = "quick", kind: str = "lstm") -> RunConfig:
    """QUICK-sized (``epochs``, at most 40 batches each) or the demo's sizes and epochs."""
    if size == "demo":
        return demo_base(kind)  # type: ignore[arg-type]
    return replace(
        QUICK, optim=replace(QUICK.optim, epochs=epochs, max_steps_per_epoch=40, threads=1)
    ).with_kind(kind)  # type: ignore[arg-type]


def variants() -> list[Variant]:
    """``(name, feed, config -> config)``: the current choice first, then one change each."""
    tf, io = "teacher-forced", "imu-only"

    def tf_run(c: RunConfig) -> RunConfig:
        return learning_run(c, tf)

    def io_run(c: RunConfig) -> RunConfig:
        return learning_run(c, io)

    def window(c: RunConfig, name: str) -> RunConfig:
        run = tf_run(c)
        return run.with_data(sample=replace(run.data.sample, input_window=name, input_samples=10))

    return [
        ("TF current: kalman anchor, learning_run's window", tf, tf_run),
        ("TF anchor previous (paper)", tf, lambda c: tf_run(c).with_data(anchor="previous")),
        ("TF last w=10 samples (paper)", tf, lambda c: window(c, "last")),
        ("TF pooled window", tf, lambda c: window(c, "pooled")),
        ("IO current: pooled, context, skip, wd, lr/2", io, io_run),
        ("IO no context row", io, lambda c: io_run(c).with_data(context=False)),
        ("IO no linear skip", io, lambda c: io_run(c).with_model(linear_skip=False)),
        ("IO weight decay 0", io, lambda c: io_run(c).with_optim(weight_decay=0.0)),
        (
            f"IO weight decay {10 * IMU_ONLY_WEIGHT_DECAY:g}",
            io,
            lambda c: io_run(c).with_optim(weight_decay=10 * IMU_ONLY_WEIGHT_DECAY),
        ),
        ("IO full lr", io, lambda c: io_run(c).with_optim(lr=c.optim.lr)),
    ]


def ensure_twin(root: Path, duration_s: float, subjects: str = SUBJECTS) -> None:
    """Simulate and prepare the twin of ``subjects`` (never D) once."""
    from helmetposer_data import synthetic
    from helmetposer_data.prepare import ensure_prepared

    if not available_sequences(root):
        synthetic.generate_dataset(root / "raw", subjects=subjects, duration_s=duration_s, seed=0)
    present = available_sequences(root)
    assert not any(s.startswith("D_") for s in present), "the selection never reads D"
    ensure_prepared(root, present, QUICK.data.groundtruth, workers=2)


def score(
    root: Path,
    out: Path,
    name: str,
    feed: str,
    config: RunConfig,
    seed: int,
    spec: str = PROTOCOL,
) -> dict:
    """Train one variant (early stopping on C) and score its network on C."""
    slug = "".join(c if c.isalnum() else "_" for c in name.lower())[:40]
    run_dir = out / f"{config.model.kind}_{slug}_s{seed}"
    run = replace(
        config.with_data(root=str(root), protocol=spec, feed=feed).with_optim(
            seed=config.optim.seed + seed
        ),
        out=str(run_dir),
        progress=False,
    )
    train(run)
    pair = load_pair(run_dir, "best", device="cpu")
    result = evaluate_pairs([pair], feeds=(feed,), plots=False)
    rows = [r for r in result.rows if r["kind"] not in ("", "reference") and r["feed"] == feed]
    rows = [r for r in rows if str(r["kind"]) in ("lstm", "transformer")] or rows
    refs = {
        "teacher-forced": "causal Kalman + linear model on the IMU window, fitted on train",
        "imu-only": "static start: mean IMU over the initial rest (IMU only)",
    }
    ref_rows = [r for r in result.rows if r["row"] == refs[feed]]

    def mean(rs: list, key: str) -> float:
        return float(np.nanmean([float(r[key]) for r in rs])) if rs else float("nan")

    return {
        "acc": mean(rows, "rmse_true_acc"),
        "gyro": mean(rows, "rmse_true_gyro"),
        "da": mean(rows, "delta_alpha_true_reduction_0.5s"),
        "ref_acc": mean(ref_rows, "rmse_true_acc"),
        "ref_gyro": mean(ref_rows, "rmse_true_gyro"),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.select_baselines")
    p.add_argument("--root", default="/tmp/helmetposer_select", help="tiny twin root")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--duration", type=float, default=None, help="60 s (quick), 90 s (demo)")
    p.add_argument(
        "--size",
        choices=("quick", "demo"),
        default="quick",
        help="quick: QUICK-sized networks on subjects A, B, C, E; demo: the demo's sizes and "
        "epochs (--epochs ignored) on every subject but D",
    )
    p.add_argument("--kind", choices=("lstm", "transformer"), default="lstm")
    p.add_argument(
        "--variants", default="", help="only variants whose name contains one of these (a,b)"
    )
    args = p.parse_args(argv)
    root = Path(args.root)
    started = time.perf_counter()
    subjects = DEMO_SUBJECTS if args.size == "demo" else SUBJECTS
    duration = args.duration or (90.0 if args.size == "demo" else 60.0)
    spec = protocol(subjects)
    ensure_twin(root, duration, subjects)
    base = _base(args.epochs, args.size, args.kind)
    wanted = [w for w in args.variants.split(",") if w]
    chosen = [v for v in variants() if not wanted or any(w in v[0] for w in wanted)]
    size = base.model.hidden_size if args.kind == "lstm" else base.model.d_model
    lines = [
        f"Selection on validation subject C (protocol {spec}); {args.kind} {size} hidden, "
        f"{base.optim.epochs} epochs, {args.seeds} seed(s); twin {subjects}, {duration:g} s.",
        "",
        "| variant | RMS true acc [m/s^2] | RMS true gyro [mrad/s] | Δα_true 0.5 s | "
        "reference acc / gyro |",
        "|---|---|---|---|---|",
    ]
    for name, feed, make in chosen:
        scores = [
            score(root, root / "select", name, feed, make(base), s, spec) for s in range(args.seeds)
        ]

        def cell(key: str, scale: float = 1.0, scores: list = scores) -> str:
            v = np.array([s[key] for s in scores]) * scale
            return f"{v.mean():.4g}" + (f" ± {v.std(ddof=1):.2g}" if len(v) > 1 else "")

        lines.append(
            f"| {name} | {cell('acc')} | {cell('gyro', 1e3)} | {cell('da', 100)} % | "
            f"{cell('ref_acc')} / {cell('ref_gyro', 1e3)} |"
        )
        print(lines[-1], file=sys.stderr, flush=True)
    lines.append("")
    lines.append(f"time {time.perf_counter() - started:.0f} s")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
