"""Benchmark of the prepare step and of HelmetPoserDataset against in-memory tensors.

Measures, on synthetic sequences (``helmetposer_data.synthetic``):

1. time to prepare N sequences of D seconds with ``prepare_root(workers=W)``;
2. time to open the prepared dataset (all N sequences; with N = 30 also the paper's test
   split, whose statistics come from the 27 training files);
3. samples/s of ``HelmetPoserDataset`` (``sample="lstm"``, history 32 stride 16) against a
   baseline that indexes in-memory tensors holding the very same samples, side by side:
   single process (``ds[i]``) and DataLoader with 2 workers (batch 64);
4. resident memory (psutil RSS) added by opening the dataset (lstm and window formats).

Usage:
    python benchmarks/bench_dataset.py                       # full: 30 x 300 s (minutes)
    python benchmarks/bench_dataset.py --sequences 4 --duration 60   # quick
    python benchmarks/bench_dataset.py --root /tmp/hp_bench --skip-prepare  # reuse a root

With ``--root`` the simulated bags are kept and reused by the next run (same duration!);
the prepare step is always timed with ``force=True`` unless ``--skip-prepare``.
"""

from __future__ import annotations

import argparse
import gc
import sys
import tempfile
import time
from pathlib import Path

import psutil
import torch
from torch.utils.data import DataLoader, Dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from helmetposer_data import registry
from helmetposer_data.dataset import HelmetPoserDataset
from helmetposer_data.prepare import prepare_root
from helmetposer_data.synthetic import generate_dataset


class InMemoryTensors(Dataset):
    """Baseline: the same samples pre-stacked into tensors, indexed directly."""

    def __init__(self, ds: HelmetPoserDataset) -> None:
        xs, ys = zip(*(ds[i] for i in range(len(ds))), strict=True)
        self.x = {k: torch.stack([x[k] for x in xs]) for k in xs[0]}
        self.y = torch.stack(list(ys))

    def __len__(self) -> int:
        return int(self.y.shape[0])

    def __getitem__(self, i: int) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        return {k: v[i] for k, v in self.x.items()}, self.y[i]


def _rss_mb() -> float:
    gc.collect()
    return psutil.Process().memory_info().rss / 2**20


def _indexing_rate(ds: Dataset, min_seconds: float = 1.0) -> float:
    n, started = 0, time.perf_counter()
    while True:
        for i in range(len(ds)):
            ds[i]
        n += len(ds)
        elapsed = time.perf_counter() - started
        if elapsed >= min_seconds:
            return n / elapsed


def _loader_rate(ds: Dataset, workers: int, epochs: int = 3) -> float:
    loader = DataLoader(
        ds, batch_size=64, shuffle=True, num_workers=workers, persistent_workers=workers > 0
    )
    for _ in loader:  # warm-up epoch: starts the workers
        pass
    started = time.perf_counter()
    for _ in range(epochs):
        for _ in loader:
            pass
    return epochs * len(ds) / (time.perf_counter() - started)


def _prepare(root: Path, ids: list[str], duration: float, workers: int) -> dict[str, float]:
    started = time.perf_counter()
    missing = [s for s in ids if not (root / "raw" / f"{s}.bag").exists()]
    if missing:  # bags of an earlier run with the same --root are reused
        generate_dataset(root / "raw", missing, duration_s=duration, workers=workers)
    generated = time.perf_counter() - started
    started = time.perf_counter()
    results = prepare_root(root, ids, workers=workers, force=True, progress=True)
    prepared = time.perf_counter() - started
    failed = [r for r in results if r.error]
    if failed:
        raise SystemExit(f"prepare failed: {[(r.sequence_id, r.error) for r in failed]}")
    return {"generate_s": generated, "prepare_s": prepared}


def _open_time(root: Path, **kwargs: object) -> tuple[float, HelmetPoserDataset]:
    started = time.perf_counter()
    ds = HelmetPoserDataset(root, **kwargs)
    return time.perf_counter() - started, ds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=30, help="first N registry sequences")
    parser.add_argument("--duration", type=float, default=300.0, help="seconds per sequence")
    parser.add_argument("--workers", type=int, default=2, help="prepare processes")
    parser.add_argument("--root", type=Path, help="dataset root (default: a temporary dir)")
    parser.add_argument("--skip-prepare", action="store_true", help="reuse --root as is")
    args = parser.parse_args()

    ids = list(registry.SEQUENCES)[: args.sequences]
    tmp = None if args.root else tempfile.TemporaryDirectory(prefix="hp_bench_")
    root = args.root or Path(tmp.name)
    print(
        f"root {root}; {len(ids)} sequences x {args.duration:.0f} s; torch "
        f"{torch.__version__}; {psutil.cpu_count()} CPUs"
    )
    if not args.skip_prepare:
        times = _prepare(root, ids, args.duration, args.workers)
        print(f"generate (not the product): {times['generate_s']:.1f} s")
        print(
            f"prepare {len(ids)} sequences, {args.workers} workers: {times['prepare_s']:.1f} s "
            f"({times['prepare_s'] / len(ids):.2f} s/sequence)"
        )
    size_mb = sum(p.stat().st_size for p in (root / "prepared").glob("*.h5")) / 2**20
    print(f"prepared files: {size_mb:.0f} MiB ({size_mb / len(ids):.1f} MiB/sequence)")

    rss0 = _rss_mb()
    t_open, ds = _open_time(root, sequences=ids)
    rss_lstm = _rss_mb() - rss0
    t_again, _ = _open_time(root, sequences=ids)
    print(
        f"open {len(ids)} sequences (lstm): first {t_open:.2f} s, again {t_again:.2f} s; "
        f"RSS +{rss_lstm:.0f} MiB; {len(ds)} samples"
    )
    if len(ids) == 30:
        t_test, test = _open_time(root, split="test")
        print(
            f"open paper test split (stats from 27 train files): {t_test:.2f} s, "
            f"{len(test)} samples"
        )
    rss1 = _rss_mb()
    t_window, windows = _open_time(root, sequences=ids, sample="window")
    print(
        f"open {len(ids)} sequences (window): {t_window:.2f} s; RSS "
        f"+{_rss_mb() - rss1:.0f} MiB; {len(windows)} samples"
    )
    del windows

    baseline = InMemoryTensors(ds)
    r_ds, r_base = _indexing_rate(ds), _indexing_rate(baseline)
    print(
        f"single process: dataset {r_ds:,.0f} samples/s, in-memory tensors {r_base:,.0f} "
        f"samples/s, ratio {r_ds / r_base:.2f}"
    )
    l_ds, l_base = _loader_rate(ds, 2), _loader_rate(baseline, 2)
    print(
        f"DataLoader 2 workers, batch 64: dataset {l_ds:,.0f} samples/s, in-memory tensors "
        f"{l_base:,.0f} samples/s, ratio {l_ds / l_base:.2f}"
    )
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
