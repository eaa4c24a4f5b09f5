r"""Command line: convert raw bags into the HDF5 cache (``python -m helmetposer_data.prepare``).

Two forms:

- ``--root DIR [--sequences A_w,B_r ...] [--workers N] [--force]``: every raw bag found
  under ``DIR/raw`` (HelmetPoser ids only) becomes ``DIR/prepared/<id>.h5``, in parallel
  across processes with a progress bar.
- ``--bag FILE --out FILE [--imu-topic NAME=/topic ...] [--vicon-topic /topic]``: one bag,
  for instance your own helmet recording with other topic names.

Both print a summary per sequence: windows, invalid windows and calibration figures.
Up-to-date files are kept (their cache key matches); ``--force`` rebuilds them.

Example:
    python -m helmetposer_data.prepare --root ~/.cache/helmetposer --workers 2
    python -m helmetposer_data.prepare --bag walk.bag --out walk.h5 \
        --imu-topic livox=/my/imu --vicon-topic /mocap/helmet/pose
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from helmetposer_data import registry
from helmetposer_data.cache import (
    DEFAULT_IMU_TOPICS,
    DEFAULT_VICON_TOPIC,
    convert_bag,
    open_sequence,
)
from helmetposer_data.groundtruth import GroundTruthConfig

__all__ = [
    "PrepareResult",
    "find_raw_sequences",
    "main",
    "prepare_bag",
    "prepare_root",
    "prepared_path",
    "summarize",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PrepareResult:
    """Outcome of preparing one sequence.

    Attributes:
        sequence_id: The sequence.
        path: The HDF5 file (``None`` when it failed).
        seconds: Wall time of the call (close to 0 when the file was up to date).
        summary: Per IMU: windows, invalid, calibration figures (see :func:`summarize`).
        error: The error message when it failed, else ``None``.
    """

    sequence_id: str
    path: Path | None
    seconds: float
    summary: dict[str, dict[str, Any]]
    error: str | None = None


def prepared_path(root: str | os.PathLike[str], sequence_id: str) -> Path:
    """``ROOT/prepared/<id>.h5``."""
    return Path(root).expanduser() / "prepared" / f"{sequence_id}.h5"


def _raw_bag_path(root: str | os.PathLike[str], sequence_id: str) -> Path:
    from helmetposer_data import download

    return Path(download.raw_bag_path(root, sequence_id))


def find_raw_sequences(root: str | os.PathLike[str]) -> list[str]:
    """Ids of the HelmetPoser sequences whose raw bag exists under ``ROOT/raw``."""
    return [s for s in registry.SEQUENCES if _raw_bag_path(root, s).exists()]


def summarize(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Windows, invalid windows, calibration figures and mean biases per IMU of a file.

    Keys per IMU: ``windows``, ``invalid``, ``rotation_residual_deg``, ``time_offset_ms``,
    ``lever_arm_cm`` (norm of ``p_HI``), ``quality``, ``mean_bias_acc``, ``mean_bias_gyro``.
    """
    seq = open_sequence(path)
    out: dict[str, dict[str, Any]] = {}
    for name, imu in seq.imus.items():
        cal = imu.calibration
        valid = imu.valid
        out[name] = {
            "windows": imu.n_windows,
            "invalid": imu.n_invalid,
            "rotation_residual_deg": float(np.degrees(cal.rotation_residual_rad)),
            "time_offset_ms": 1e3 * float(cal.time_offset_s),
            "lever_arm_cm": 100.0 * float(np.linalg.norm(cal.p_HI)),
            "quality": float(cal.quality),
            "mean_bias_acc": imu.bias_acc[valid].mean(axis=0).tolist() if valid.any() else None,
            "mean_bias_gyro": imu.bias_gyro[valid].mean(axis=0).tolist() if valid.any() else None,
        }
    return out


def _format_summary(sequence_id: str, summary: Mapping[str, Mapping[str, Any]]) -> str:
    parts = []
    for name, s in summary.items():
        parts.append(
            f"{name}: {s['windows']} windows, {s['invalid']} invalid, "
            f"gyro-vs-Vicon rate angle RMS {s['rotation_residual_deg']:.2f} deg, "
            f"offset {s['time_offset_ms']:+.1f} ms, lever arm {s['lever_arm_cm']:.1f} cm, "
            f"quality {s['quality']:.3f}"
        )
    return f"{sequence_id}  " + " | ".join(parts)


def prepare_bag(
    bag_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    *,
    sequence_id: str | None = None,
    imu_topics: Mapping[str, str] | None = None,
    vicon_topic: str = DEFAULT_VICON_TOPIC,
    config: GroundTruthConfig | None = None,
    acc_units: Mapping[str, str] | None = None,
    force: bool = False,
) -> PrepareResult:
    """Convert one bag (see :func:`~helmetposer_data.cache.convert_bag`) and summarise it.

    Errors are caught and returned in :attr:`PrepareResult.error` so a batch goes on.
    """
    started = time.perf_counter()
    name = sequence_id or _default_id(Path(bag_path))
    try:
        path = convert_bag(
            bag_path,
            out_path,
            sequence_id=sequence_id,
            imu_topics=imu_topics,
            vicon_topic=vicon_topic,
            config=config,
            acc_units=acc_units,
            force=force,
        )
        summary = summarize(path)
    except (ValueError, RuntimeError, OSError) as exc:
        return PrepareResult(name, None, time.perf_counter() - started, {}, f"{exc}")
    return PrepareResult(name, path, time.perf_counter() - started, summary)


def _default_id(bag_path: Path) -> str:
    try:
        return registry.parse_sequence(bag_path.stem).id
    except registry.RegistryError:
        return bag_path.stem


def _prepare_job(args: tuple[str, str, GroundTruthConfig | None, bool]) -> PrepareResult:
    root, sequence_id, config, force = args
    return prepare_bag(
        _raw_bag_path(root, sequence_id),
        prepared_path(root, sequence_id),
        sequence_id=sequence_id,
        config=config,
        force=force,
    )


def _selected(root: Path, sequences: Iterable[str] | str | None) -> list[str]:
    found = find_raw_sequences(root)
    if sequences is None:
        if not found:
            hint = ""
            if any(root.glob("*.bag")):
                hint = f"; {root} holds bags itself: give the folder above raw/, {root.parent}"
            raise FileNotFoundError(
                f"no raw bag under {root / 'raw'}; get them with `python -m "
                f"helmetposer_data.download --root {root}` (or --from-dir DIR){hint}"
            )
        return found
    wanted = [s.id for s in registry.select_sequences(sequences=sequences)]
    missing = [s for s in wanted if s not in found]
    if missing:
        names = ",".join(missing)
        raise FileNotFoundError(
            f"no raw bag for {names} under {root / 'raw'}; get them with `python -m "
            f"helmetposer_data.download --root {root} --sequences {names}` (or --from-dir DIR)"
        )
    return wanted


def prepare_root(
    root: str | os.PathLike[str],
    sequences: Iterable[str] | str | None = None,
    *,
    workers: int = 1,
    force: bool = False,
    config: GroundTruthConfig | None = None,
    progress: bool = True,
) -> list[PrepareResult]:
    """Prepare raw bags under ``ROOT/raw`` into ``ROOT/prepared`` in parallel processes.

    Args:
        root: Dataset root.
        sequences: Ids to prepare; None: every raw bag found.
        workers: Processes (1: in this process).
        force: Rebuild up-to-date files too.
        config: Ground-truth settings (default :class:`GroundTruthConfig`).
        progress: Show a tqdm progress bar.

    Returns:
        One result per sequence, registry order.

    Raises:
        FileNotFoundError: No raw bag, or none for a requested id (the message says how
            to download them).
        helmetposer_data.registry.RegistryError: An unknown sequence id.
    """
    from tqdm import tqdm

    root = Path(root).expanduser()
    ids = _selected(root, sequences)
    jobs = [(str(root), s, config, force) for s in ids]
    bar = tqdm(total=len(jobs), desc="prepare", unit="seq", disable=not progress)
    results: dict[str, PrepareResult] = {}
    try:
        if workers <= 1 or len(jobs) == 1:
            for job in jobs:
                results[job[1]] = _prepare_job(job)
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
                futures = {pool.submit(_prepare_job, job): job[1] for job in jobs}
                for future in as_completed(futures):
                    results[futures[future]] = future.result()
                    bar.set_postfix_str(futures[future])
                    bar.update()
    finally:
        bar.close()
    return [results[s] for s in ids]


def _parse_pairs(values: Sequence[str] | None, option: str, example: str) -> dict[str, str]:
    pairs: dict[str, str] = {}
    for value in values or ():
        name, sep, item = value.partition("=")
        if not sep or not name.strip() or not item.strip():
            raise argparse.ArgumentTypeError(
                f"{option} {value!r}: write NAME=VALUE, e.g. {example}"
            )
        pairs[name.strip()] = item.strip()
    return pairs


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m helmetposer_data.prepare",
        description="Convert HelmetPoser bags (or your own recording) into the HDF5 cache.",
    )
    batch = parser.add_argument_group("a dataset root")
    batch.add_argument("--root", type=Path, help="dataset root holding raw/ (writes prepared/)")
    batch.add_argument(
        "--sequences", nargs="+", help="ids such as A_w,D_r or A_w D_r (default: all found)"
    )
    batch.add_argument(
        "--workers",
        type=int,
        default=max(1, min(4, os.cpu_count() or 1)),
        help="parallel processes (default: min(4, CPUs))",
    )
    single = parser.add_argument_group("one bag")
    single.add_argument("--bag", type=Path, help="a bag to convert")
    single.add_argument("--out", type=Path, help="the .h5 file to write")
    single.add_argument("--sequence-id", help="id stored in the file (default: the bag's stem)")
    single.add_argument(
        "--imu-topic",
        action="append",
        metavar="NAME=/TOPIC",
        help="IMU name and topic; repeat per IMU (default: livox and vectornav)",
    )
    single.add_argument(
        "--acc-unit",
        action="append",
        metavar="NAME=UNIT",
        help="unit of an IMU's acceleration in the bag: g, m/s^2 or auto (default: auto, "
        "except the HelmetPoser IMUs on their own topics)",
    )
    single.add_argument(
        "--vicon-topic",
        default=DEFAULT_VICON_TOPIC,
        help=f"helmet pose topic (default {DEFAULT_VICON_TOPIC})",
    )
    settings = parser.add_argument_group("settings")
    settings.add_argument("--gravity", type=float, help="gravity magnitude [m/s^2]")
    settings.add_argument("--window-samples", type=int, help="IMU intervals per window")
    settings.add_argument("--force", action="store_true", help="rebuild up-to-date files")
    settings.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    settings.add_argument("-v", "--verbose", action="store_true", help="log each step")
    return parser


def _config_from_args(args: argparse.Namespace) -> GroundTruthConfig | None:
    overrides: dict[str, Any] = {}
    if args.gravity is not None:
        overrides["gravity"] = args.gravity
    if args.window_samples is not None:
        overrides["window_samples"] = args.window_samples
    return GroundTruthConfig(**overrides) if overrides else None


def _report(results: Sequence[PrepareResult]) -> int:
    failed = 0
    for result in results:
        if result.error:
            failed += 1
            print(f"{result.sequence_id}  FAILED: {result.error}", file=sys.stderr)
        else:
            print(_format_summary(result.sequence_id, result.summary))
    windows = sum(s["windows"] for r in results for s in r.summary.values())
    invalid = sum(s["invalid"] for r in results for s in r.summary.values())
    print(
        f"prepared {len(results) - failed}/{len(results)} sequences: {windows} windows "
        f"({invalid} invalid) over all IMUs"
    )
    return 1 if failed else 0


def _run(args: argparse.Namespace) -> list[PrepareResult]:
    config = _config_from_args(args)
    if args.bag is None:
        return prepare_root(
            args.root,
            args.sequences,
            workers=args.workers,
            force=args.force,
            config=config,
            progress=not args.quiet,
        )
    topics = _parse_pairs(args.imu_topic, "--imu-topic", "livox=/my/imu") or DEFAULT_IMU_TOPICS
    units = _parse_pairs(args.acc_unit, "--acc-unit", "livox=g") or None
    result = prepare_bag(
        args.bag,
        args.out,
        sequence_id=args.sequence_id,
        imu_topics=topics,
        vicon_topic=args.vicon_topic,
        config=config,
        acc_units=units,
        force=args.force,
    )
    return [result]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0: all prepared, 1: a failure)."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if (args.root is None) == (args.bag is None):
        parser.error("give either --root DIR or --bag FILE --out FILE")
    if args.bag is not None and args.out is None:
        parser.error("--bag needs --out FILE (the .h5 to write)")
    if args.root is not None and (args.out or args.imu_topic or args.sequence_id or args.acc_unit):
        parser.error("--out/--imu-topic/--acc-unit/--sequence-id go with --bag, not --root")
    try:
        results = _run(args)
    except (argparse.ArgumentTypeError, registry.RegistryError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2  # bad usage, like the other command-line tools
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return _report(results)


if __name__ == "__main__":
    raise SystemExit(main())
