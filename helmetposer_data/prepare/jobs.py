"""The jobs of preparing: one bag to one file in a worker process, its result, the pool.

Internal to :mod:`helmetposer_data.prepare` (its public names are re-exported by
:mod:`~helmetposer_data.prepare.run`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from helmetposer_data import registry
from helmetposer_data.cache import (
    DEFAULT_IMU_TOPICS,
    DEFAULT_VICON_TOPIC,
    CacheError,
    DerivedInputs,
    ImuSummary,
    convert_bag,
    read_summary,
    resolve_acc_units,
    stale_reason,
)
from helmetposer_data.cache.build import ReadBag
from helmetposer_data.cache.key import derived_digest
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.layout import DatasetRoot

__all__ = [
    "Job",
    "PrepareError",
    "PrepareResult",
    "RootLike",
    "as_root",
    "is_stale",
    "rebuild_note",
    "run_job",
    "run_jobs",
    "run_parallel",
    "stale_reason_of",
]

_T = TypeVar("_T")
_R = TypeVar("_R")

#: A dataset root given as a path, a :class:`DatasetRoot`, or None (the default root).
RootLike = str | os.PathLike[str] | DatasetRoot | None


class PrepareError(HelmetPoserError, RuntimeError):
    """Sequences cannot be prepared: no raw bag, a failed download or conversion.

    The message names the sequences and the command that fixes it.
    """


@dataclass(frozen=True)
class PrepareResult:
    """Outcome of preparing one sequence.

    Attributes:
        sequence_id: The sequence.
        path: The prepared file (``None`` when it failed).
        seconds: Wall time (close to 0 when the file was up to date).
        summary: Per IMU: windows, invalid windows by reason, calibration, tilt, clock and
            intrinsics figures (:class:`~helmetposer_data.cache.ImuSummary`).
        error: The error message when it failed, else ``None``.
        notes: What the dataset-wide inputs did (``"livox: calibration weak (...); used the
            helmet's ..."``), why a file was rebuilt, or why a failed calibration could not
            be rescued.
        calibration_failures: IMU name -> why its own calibration failed (the survey).
        intrinsics_failures: IMU name -> why its own intrinsics are missing when corrected
            labels need them (the survey).
    """

    sequence_id: str
    path: Path | None
    seconds: float
    summary: dict[str, ImuSummary]
    error: str | None = None
    notes: tuple[str, ...] = ()
    calibration_failures: dict[str, str] = field(default_factory=dict)
    intrinsics_failures: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Job:
    """One bag to convert into one file (what a worker process receives).

    Attributes:
        bag: The raw bag. out: The file to write. sequence_id: Id stored in the file.
        settings: Ground-truth settings. force: Rebuild an up-to-date file.
        imu_topics: IMU name -> topic (default: the HelmetPoser IMUs).
        vicon_topic: Helmet pose topic. acc_units: IMU name -> unit in the bag.
        derived: IMU name -> what prepare derived for it from the root's recordings (None:
            a bag on its own, estimated by the conversion).
    """

    bag: Path
    out: Path
    sequence_id: str | None
    settings: GroundTruthConfig | None
    force: bool
    imu_topics: Mapping[str, str] | None = None
    vicon_topic: str = DEFAULT_VICON_TOPIC
    acc_units: Mapping[str, str] | None = None
    derived: Mapping[str, DerivedInputs] | None = None

    @property
    def topics(self) -> dict[str, str]:
        """IMU name -> topic, the defaults resolved."""
        return dict(DEFAULT_IMU_TOPICS if self.imu_topics is None else self.imu_topics)


def as_root(root: RootLike) -> DatasetRoot:
    """``root`` as a :class:`DatasetRoot` (None: the default root)."""
    return root if isinstance(root, DatasetRoot) else DatasetRoot(root)


def run_job(job: Job, read: ReadBag | None = None) -> PrepareResult:
    """Convert and summarise one bag; errors are returned, not raised, so a batch goes on.

    ``read``: the bag already read and surveyed (prepare's single pass, the same file).
    """
    started = time.perf_counter()
    name = job.sequence_id or registry.sequence_id_for_path(job.bag)
    try:
        path = convert_bag(
            job.bag,
            job.out,
            sequence_id=job.sequence_id,
            imu_topics=job.imu_topics,
            vicon_topic=job.vicon_topic,
            settings=job.settings,
            acc_units=job.acc_units,
            force=job.force,
            derived=job.derived,
            read=read,
        )
        summary = read_summary(path)
    except (ValueError, RuntimeError, OSError) as exc:
        return PrepareResult(name, None, time.perf_counter() - started, {}, f"{exc}")
    return PrepareResult(name, path, time.perf_counter() - started, summary, None, _notes(summary))


def _notes(summary: Mapping[str, ImuSummary]) -> tuple[str, ...]:
    notes: list[str] = []
    for imu, s in summary.items():
        found = s.derived.get("notes", [])
        notes.extend(f"{imu}: {n}" for n in (found if isinstance(found, list) else []))
    return tuple(notes)


def _one_blas_thread() -> None:
    """Worker initializer: one BLAS thread per worker process.

    The workers already use every core; BLAS's own threads would only contend with them (the
    threads spin while waiting: 30 x 300 s took 33.6 s with them, 22.6 s without, measured by
    ``benchmarks/bench_dataset.py --blas-threads``).
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")


def _import_pipeline() -> None:
    """Import the heavy modules once in the parent, so forked workers share them.

    ``helmetposer_data.groundtruth`` loads its stages lazily, so the stages themselves are
    imported here (with them scipy.signal, about 1 s of a worker's start-up); the parent
    imports them anyway when it plans, so this moves the cost out of every worker.
    """
    import rosbags.serde
    import rosbags.typesys  # noqa: F401

    import helmetposer_data.bag
    import helmetposer_data.cache.build
    import helmetposer_data.groundtruth._model
    import helmetposer_data.groundtruth.pipeline
    import helmetposer_data.prepare.helmet  # noqa: F401


def run_parallel(
    function: Callable[[_T], _R],
    items: Sequence[_T],
    workers: int,
    progress: bool,
    desc: str = "prepare",
    cost: Callable[[_T], float] | None = None,
) -> list[_R]:
    """``function`` over ``items`` in ``workers`` processes (1: in this one); input order.

    ``function`` must be a module-level function (it is sent to the workers by name).
    ``cost``: an estimate of each item's time; the workers take the costliest first (the
    longest jobs first, so no worker is left with a long one at the end). The results are
    in input order either way.
    """
    from tqdm import tqdm

    results: dict[int, _R] = {}
    bar = tqdm(total=len(items), desc=desc, unit="seq", disable=not progress or not items)
    try:
        if workers <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                results[i] = function(item)
                bar.update()
        else:
            _import_pipeline()
            with ProcessPoolExecutor(
                max_workers=min(workers, len(items)), initializer=_one_blas_thread
            ) as pool:
                futures = {pool.submit(function, items[i]): i for i in _order(items, cost)}
                for future in as_completed(futures):
                    results[futures[future]] = future.result()
                    bar.update()
    finally:
        bar.close()
    return [results[i] for i in range(len(items))]


def _order(items: Sequence[_T], cost: Callable[[_T], float] | None) -> list[int]:
    """Indices of ``items``, costliest first (ties and no ``cost``: input order)."""
    if cost is None:
        return list(range(len(items)))
    costs = [cost(item) for item in items]
    return sorted(range(len(items)), key=lambda i: -costs[i])


def bag_size(path: Path) -> float:
    """Bytes of a bag file or ROS2 bag folder (0 when absent): the cost of preparing it."""
    try:
        if path.is_dir():
            return float(sum(p.stat().st_size for p in path.rglob("*") if p.is_file()))
        return float(path.stat().st_size)
    except OSError:
        return 0.0


def _job_cost(job: Job) -> float:
    return bag_size(job.bag)


def run_jobs(jobs: Sequence[Job], workers: int, progress: bool) -> list[PrepareResult]:
    """Run jobs in ``workers`` processes (1: in this one) with a tqdm bar; input order.

    The largest bags go first (:func:`run_parallel`'s ``cost``).
    """
    return run_parallel(run_job, jobs, workers, progress, cost=_job_cost)


def stale_reason_of(job: Job) -> str | None:
    """Why the job's file must be (re)built (what ``convert_bag`` would decide), or None."""
    if job.force:
        return "--force"
    derived = None
    if job.derived is not None:
        derived = derived_digest({name: d.key_parts() for name, d in job.derived.items()})
    return stale_reason(
        job.out,
        bag_path=job.bag,
        settings=job.settings or GroundTruthConfig(),
        imu_topics=job.topics,
        vicon_topic=job.vicon_topic,
        calibration={},
        acc_units=resolve_acc_units(job.topics, job.acc_units),
        derived=derived,
    )


def is_stale(job: Job) -> bool:
    """The job's file must be (re)built (what ``convert_bag`` would decide)."""
    return stale_reason_of(job) is not None


def _inputs_change(path: Path, derived: Mapping[str, DerivedInputs]) -> str:
    """What changed in the dataset-wide inputs of the file at ``path`` ("" when unknown)."""
    try:
        before = {imu: s.derived for imu, s in read_summary(path).items()}
    except CacheError:
        return ""
    parts = []
    for imu, inputs in derived.items():
        old, new = before.get(imu, {}), inputs.record()
        old_source = str(old.get("calibration_source", "estimated"))
        if old_source != new["calibration_source"]:
            parts.append(f"{imu}: calibration {old_source} -> {new['calibration_source']}")
        found = old.get("recordings", [])
        was = {str(r) for r in found} if isinstance(found, list) else set()
        now = {str(r) for r in inputs.recordings}
        changed = [f"+{r}" for r in sorted(now - was)] + [f"-{r}" for r in sorted(was - now)]
        if changed:
            parts.append(f"{imu}: inputs from recordings {' '.join(changed)}")
    return "; ".join(parts)


def rebuild_note(job: Job, reason: str | None) -> str:
    """The note of a rebuild (empty for a new file, none, or ``--force``)."""
    if reason is None or not job.out.exists() or reason == "--force":
        return ""
    detail = _inputs_change(job.out, job.derived or {}) if "other inputs" in reason else ""
    return f"rebuilt: {reason}" + (f" ({detail})" if detail else "")
