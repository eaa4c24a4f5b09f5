"""Benchmark of the prepare step and of HelmetPoserDataset against in-memory tensors.

Measures, on synthetic sequences (``helmetposer_data.synthetic``):

1. time to prepare N sequences of D seconds with ``prepare_root(workers=W)`` (into the slot
   of the default ground-truth settings, ``ROOT/prepared/<fingerprint>/``);
2. time to open the prepared dataset (all N sequences; with N = 30 also the paper's test
   split, whose statistics come from the 27 training files);
3. samples/s of ``HelmetPoserDataset`` (``sample="lstm"``, history 32 stride 16) against a
   baseline that indexes in-memory tensors holding the very same samples (the same fields,
   dtypes, shapes and values: checked before timing), side by side: single process
   (``ds[i]``) and DataLoader with 2 workers (batch 64). The two are timed in alternating
   rounds (``--rounds``, default 9) and the ratio of each round's pair is reported as median
   and min-max: on a shared box a single pair can be off by 20 % either way. The single
   process figures are process CPU time (``time.process_time``: what another process's load
   does not add); the DataLoader's are given per wall second and per CPU second of the main
   process and its workers (psutil), 8 epochs per round;
4. resident memory (psutil RSS) added by opening the dataset (lstm and preintegration kinds).

``--profile N`` instead splits the prepare path of the first N sequences into its phases,
each timed on its own in one process: bag sha256, bag read, ground truth per IMU, HDF5 write
(with fsync and rename), summary read.

Usage:
    python benchmarks/bench_dataset.py                       # full: 30 x 300 s (minutes)
    python benchmarks/bench_dataset.py --sequences 4 --duration 60   # quick
    python benchmarks/bench_dataset.py --root /tmp/hp_bench --skip-prepare  # reuse a root
    python benchmarks/bench_dataset.py --root /tmp/hp_bench --profile 3     # phase split

With ``--root`` the simulated bags are kept and reused by the next run (same duration!);
the prepare step is always timed with ``force=True`` and without the slot's surveys (a
first preparation: every bag surveyed and built) unless ``--skip-prepare``.

``--blas-threads N`` sets ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS``
before numpy loads (the prepare workers inherit them): on the shared 2-core box a threaded
BLAS wakes a second thread for every large product (a 60 000-row ``x @ R``, a long
``np.dot``), which then spins against the other worker; ``1`` measures what a
single-threaded BLAS per worker gives.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path


def _blas_threads_before_numpy(argv: list[str]) -> str:
    """Apply ``--blas-threads N`` now: BLAS reads its thread count when numpy is imported."""
    for i, arg in enumerate(argv):
        value = arg.split("=", 1)[1] if arg.startswith("--blas-threads=") else None
        if arg == "--blas-threads" and i + 1 < len(argv):
            value = argv[i + 1]
        if value is not None:
            for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
                os.environ[name] = value
            return value
    return os.environ.get("OPENBLAS_NUM_THREADS", "default")


BLAS_THREADS = _blas_threads_before_numpy(sys.argv)

import psutil  # noqa: E402 (imports after the BLAS thread setting)
import torch  # noqa: E402
from torch.utils.data import DataLoader, Dataset  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from helmetposer_data import registry  # noqa: E402
from helmetposer_data.config import GroundTruthConfig  # noqa: E402
from helmetposer_data.dataset import HelmetPoserDataset  # noqa: E402
from helmetposer_data.layout import DatasetRoot  # noqa: E402
from helmetposer_data.prepare import prepare_root  # noqa: E402
from helmetposer_data.synthetic import generate_dataset  # noqa: E402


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


def _check_same_samples(ds: Dataset, baseline: Dataset) -> None:
    """The baseline is a fair one: every sample has the same fields, dtypes and values."""
    for i in range(len(ds)):
        (x, y), (bx, by) = ds[i], baseline[i]
        same = list(x) == list(bx) and all(
            x[k].dtype == bx[k].dtype
            and x[k].is_contiguous() == bx[k].is_contiguous()
            and torch.equal(x[k], bx[k])
            for k in x
        )
        if not (same and y.dtype == by.dtype and torch.equal(y, by)):
            raise SystemExit(f"sample {i}: the in-memory baseline differs from the dataset")


def _rss_mb() -> float:
    gc.collect()
    return psutil.Process().memory_info().rss / 2**20


def _indexing_rate(ds: Dataset, min_seconds: float = 0.3) -> float:
    """Samples/s of ``ds[i]`` over all i, repeated for ``min_seconds`` of process CPU time."""
    n, started = 0, time.process_time()
    while True:
        for i in range(len(ds)):
            ds[i]
        n += len(ds)
        elapsed = time.process_time() - started
        if elapsed >= min_seconds:
            return n / elapsed


def _loader(ds: Dataset, workers: int) -> DataLoader:
    loader = DataLoader(
        ds, batch_size=64, shuffle=True, num_workers=workers, persistent_workers=workers > 0
    )
    for _ in loader:  # warm-up epoch: starts the workers
        pass
    return loader


def _cpu_seconds() -> float:
    """CPU time of this process and its children alive now (the loader's workers)."""
    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        with contextlib.suppress(psutil.Error):
            total += sum(child.cpu_times()[:2])
    return total


def _loader_rates(loader: DataLoader, epochs: int = 8) -> tuple[float, float]:
    """Samples per wall second and per CPU second (main + workers) of a warm loader."""
    wall, cpu = time.perf_counter(), _cpu_seconds()
    for _ in range(epochs):
        for _ in loader:
            pass
    n = epochs * len(loader.dataset)  # type: ignore[arg-type]
    return n / (time.perf_counter() - wall), n / (_cpu_seconds() - cpu)


def _side_by_side(
    rate: Callable[[object], tuple[float, ...]], ds: object, baseline: object, rounds: int
) -> list[tuple[float, float, list[float]]]:
    """Per figure ``rate`` returns: the median rates of ``ds`` and ``baseline`` timed in
    alternating rounds, and each round's ratio (which goes first alternates too)."""
    pairs = []
    for r in range(rounds):
        if r % 2:
            b, a = rate(baseline), rate(ds)
        else:
            a, b = rate(ds), rate(baseline)
        pairs.append((a, b))
    out = []
    for i in range(len(pairs[0][0])):
        mine, theirs = [a[i] for a, _ in pairs], [b[i] for _, b in pairs]
        ratios = [x / y for x, y in zip(mine, theirs, strict=True)]
        out.append((statistics.median(mine), statistics.median(theirs), ratios))
    return out


def _spread(ratios: list[float]) -> str:
    return (
        f"ratio median {statistics.median(ratios):.2f} (min {min(ratios):.2f}, max "
        f"{max(ratios):.2f}, {len(ratios)} alternating rounds)"
    )


def _generate(root: Path, ids: list[str], duration: float, workers: int) -> float:
    started = time.perf_counter()
    missing = [s for s in ids if not DatasetRoot(root).raw(s).exists()]
    if missing:  # bags of an earlier run with the same --root are reused
        generate_dataset(DatasetRoot(root), missing, duration_s=duration, workers=workers)
    return time.perf_counter() - started


def _prepare(root: Path, ids: list[str], duration: float, workers: int) -> dict[str, float]:
    generated = _generate(root, ids, duration, workers)
    # From scratch: without the slot's surveys (kept across runs otherwise) the timed prepare
    # surveys and builds every file, what a first preparation of the root does.
    survey_dir = DatasetRoot(root).survey(ids[0], GroundTruthConfig()).parent
    shutil.rmtree(survey_dir, ignore_errors=True)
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


def _profile(root: Path, ids: list[str]) -> None:
    """Time each phase of preparing ``ids`` on its own, in this process, then end to end."""
    from helmetposer_data import atomic
    from helmetposer_data.bag import read_sequence
    from helmetposer_data.cache import (
        DEFAULT_IMU_TOPICS,
        DEFAULT_VICON_TOPIC,
        convert_bag,
        key,
        read_summary,
    )
    from helmetposer_data.cache.schema import write_prepared
    from helmetposer_data.groundtruth import compute_ground_truth

    phases: dict[str, float] = {}

    def add(name: str, started: float) -> None:
        phases[name] = phases.get(name, 0.0) + time.perf_counter() - started

    settings, dataset_root = GroundTruthConfig(), DatasetRoot(root)
    end_to_end = 0.0
    with tempfile.TemporaryDirectory(prefix="hp_profile_") as tmp:
        for seq_id in ids:
            bag = dataset_root.raw(seq_id)
            key._DIGESTS.clear()  # hash from scratch
            started = time.perf_counter()
            key.bag_sha256(bag)
            add("bag sha256", started)
            started = time.perf_counter()
            recorded = read_sequence(bag, DEFAULT_IMU_TOPICS, DEFAULT_VICON_TOPIC)
            add("bag read", started)
            truths = {}
            for name, imu in recorded.imus.items():
                started = time.perf_counter()
                truths[name] = compute_ground_truth(imu, recorded.vicon, settings)
                add(f"ground truth {name}", started)
            started = time.perf_counter()
            with atomic.atomic_target(Path(tmp) / f"{seq_id}.h5") as target:
                write_prepared(target, {"sequence_id": seq_id}, recorded, truths)
            add("hdf5 write + fsync + rename", started)
            key._DIGESTS.clear()
            started = time.perf_counter()
            out = convert_bag(bag, Path(tmp) / f"{seq_id}.full.h5", settings=settings, force=True)
            read_summary(out)
            end_to_end += time.perf_counter() - started
            started = time.perf_counter()
            read_summary(out)
            add("summary read", started)
    n, total = len(ids), sum(phases.values())
    print(f"prepare phases, {n} sequences, one process, each phase alone (s per sequence):")
    for name, seconds in phases.items():
        print(f"  {name:30s} {seconds / n:6.3f} s  {seconds / total:6.1%}")
    print(f"  {'sum of the phases':30s} {total / n:6.3f} s")
    print(f"  {'convert_bag + summary, end to end':30s} {end_to_end / n:6.3f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=30, help="first N registry sequences")
    parser.add_argument("--duration", type=float, default=300.0, help="seconds per sequence")
    parser.add_argument("--workers", type=int, default=2, help="prepare processes")
    parser.add_argument("--root", type=Path, help="dataset root (default: a temporary dir)")
    parser.add_argument("--skip-prepare", action="store_true", help="reuse --root as is")
    parser.add_argument("--profile", type=int, metavar="N", help="phase split of N sequences")
    parser.add_argument(
        "--blas-threads", metavar="N", help="BLAS threads per process (set before numpy loads)"
    )
    parser.add_argument("--rounds", type=int, default=9, help="alternating rounds per ratio")
    args = parser.parse_args()

    ids = list(registry.SEQUENCES)[: args.sequences]
    tmp = None if args.root else tempfile.TemporaryDirectory(prefix="hp_bench_")
    root = args.root or Path(tmp.name)
    print(
        f"root {root}; {len(ids)} sequences x {args.duration:.0f} s; torch "
        f"{torch.__version__}; {psutil.cpu_count()} CPUs; BLAS threads {BLAS_THREADS}; load "
        f"average {os.getloadavg()[0]:.2f}"
    )
    if args.profile:
        profiled = ids[: args.profile]
        _generate(root, profiled, args.duration, args.workers)
        _profile(root, profiled)
        if tmp is not None:
            tmp.cleanup()
        return
    if not args.skip_prepare:
        times = _prepare(root, ids, args.duration, args.workers)
        print(f"generate (not the product): {times['generate_s']:.1f} s")
        print(
            f"prepare {len(ids)} sequences, {args.workers} workers: {times['prepare_s']:.1f} s "
            f"({times['prepare_s'] / len(ids):.2f} s/sequence)"
        )
    slot = DatasetRoot(root).slot_dir(GroundTruthConfig())
    size_mb = sum(p.stat().st_size for p in slot.glob("*.h5")) / 2**20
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
    t_window, windows = _open_time(root, sequences=ids, sample="preintegration")
    print(
        f"open {len(ids)} sequences (preintegration): {t_window:.2f} s; RSS "
        f"+{_rss_mb() - rss1:.0f} MiB; {len(windows)} samples"
    )
    del windows

    baseline = InMemoryTensors(ds)
    _check_same_samples(ds, baseline)
    ((r_ds, r_base, ratios),) = _side_by_side(
        lambda d: (_indexing_rate(d),),  # type: ignore[arg-type]
        ds,
        baseline,
        args.rounds,
    )
    print(
        f"single process (CPU time): dataset {r_ds:,.0f} samples/s, in-memory tensors "
        f"{r_base:,.0f} samples/s, {_spread(ratios)}"
    )
    loaders = _loader(ds, 2), _loader(baseline, 2)
    figures = _side_by_side(_loader_rates, *loaders, args.rounds)  # type: ignore[arg-type]
    for (l_ds, l_base, ratios), per in zip(figures, ("wall", "CPU"), strict=True):
        print(
            f"DataLoader 2 workers, batch 64 (per {per} second, main + workers): dataset "
            f"{l_ds:,.0f} samples/s, in-memory tensors {l_base:,.0f} samples/s, {_spread(ratios)}"
        )
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
