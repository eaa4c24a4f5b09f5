"""Score your own method: the same tables, protocols and reference rows as the baselines.

A predictor is either

- a Python callable ``predictor(windows: SequenceWindows) -> (K, 6) array``, called once per
  test sequence with that sequence's samples and windows, returning one correction per
  window (acc ``[m/s^2]`` then gyro ``[rad/s]``, the IMU's own frame; NaN = not predicted,
  which makes the row "n/a" where a scored window is missing); or
- a folder of prediction files, one per test sequence (the **file format**):

  - ``<sequence>.csv`` with a header and one row per window, columns ``t1`` (the window's end
    time on the prepared (Vicon) clock [s], as in ``SequenceWindows.t1``), ``bias_acc_x``,
    ``bias_acc_y``, ``bias_acc_z``, ``bias_gyro_x``, ``bias_gyro_y``, ``bias_gyro_z``; or
  - ``<sequence>.npz`` with keys ``t1 (K,)``, ``bias_acc (K, 3)``, ``bias_gyro (K, 3)``.

  Rows are matched to the prepared windows by ``t1`` (within a quarter window); windows
  without a row are not predicted.

What a callable sees depends on the **feed** it is scored under (it cannot read more):
``imu-only`` (deployable): no label; ``autoregressive``: the label of the sequence's first
valid window only (the rest NaN); ``teacher-forced`` (the paper's protocol): every label
(a prediction for window ``k`` must use labels ``< k`` only; that is not enforced). Its row
is scored on the same windows as every reference row (valid windows whose previous window
is valid), with Δα over 0.5-5 s, against the twin's truth where there is one, and compared
with the reference of its feed (:mod:`baselines.summary`).

``python -m baselines.evaluate --predictions DIR --root ROOT [--feed F] [--name N]
[--checkpoint-dir RUN ...]`` scores a folder (the trained baselines of ``--checkpoint-dir``
beside it). ``examples/score_your_own.py`` scores a small callable.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from baselines import references as refs
from baselines.checkpoints import BaselinePair
from baselines.config import FEEDS, DataConfig, Feed
from baselines.data import data_source, open_split
from baselines.evaluate import (
    EvaluationError,
    EvaluationResult,
    ReferenceFit,
    SplitLayouts,
    default_feeds,
    evaluate_sequence,
    rows_to_markdown,
    write_rows_csv,
)
from baselines.files import write_text
from helmetposer_data.config import GroundTruthConfig

if TYPE_CHECKING:  # pragma: no cover
    from helmetposer_data.cache import PreparedImu
    from helmetposer_data.dataset import NormalizationStats

__all__ = [
    "PREDICTION_COLUMNS",
    "Predictor",
    "ReferenceRows",
    "SequenceWindows",
    "load_predictions",
    "score_predictor",
    "write_predictions",
]

#: The columns of a prediction CSV, in order.
PREDICTION_COLUMNS = (
    "t1",
    "bias_acc_x",
    "bias_acc_y",
    "bias_acc_z",
    "bias_gyro_x",
    "bias_gyro_y",
    "bias_gyro_z",
)


@dataclass(frozen=True)
class SequenceWindows:
    """One test sequence as a predictor sees it (prepared samples, IMU frame).

    Attributes:
        sequence: Sequence id (``D_w``).
        imu: IMU name.
        t: ``(N,)`` sample times on the prepared (Vicon) clock [s].
        acc: ``(N, 3)`` specific force [m/s^2] as prepared (calibrated, not bias-corrected).
        gyro: ``(N, 3)`` angular rate [rad/s].
        start: ``(K,)`` first sample of each window; ``stop``: ``(K,)`` its last (inclusive;
            consecutive windows share it).
        stop: See ``start``.
        t0: ``(K,)`` window start times [s]; ``t1``: ``(K,)`` end times [s].
        t1: See ``t0``.
        label: ``(K, 6)`` ground-truth labels the feed allows (NaN elsewhere), None for
            ``imu-only``.
        feed: The feed scored.
        gravity: Gravity magnitude of the ground truth [m/s^2].
    """

    sequence: str
    imu: str
    t: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    start: np.ndarray
    stop: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    label: np.ndarray | None
    feed: Feed
    gravity: float


#: A callable predictor (module docstring).
Predictor = Callable[[SequenceWindows], np.ndarray]


@dataclass(frozen=True)
class ReferenceRows:
    """The training split's fit behind the reference rows (what a trained pair stores)."""

    stats: NormalizationStats
    kalman: refs.KalmanNoise
    linear: dict[str, refs.LinearModel]


def fit_references(data: DataConfig) -> tuple[ReferenceRows, NormalizationStats]:
    """Fit the reference rows on the training split of ``data`` (no network trained).

    Returns:
        The fit and the training statistics.
    """
    from baselines.train import fit_linear_rows

    train_set = open_split(data, "train")
    if train_set is None or train_set.stats is None:
        raise EvaluationError(f"protocol {data.protocol!r} under {data.root} has no training split")
    series = []
    for seq in train_set.sequence_ids:
        tensors = train_set.sequence_tensors(seq)
        series.append((tensors["bias"].double().numpy(), tensors["valid"].numpy()))
    kalman = refs.fit_random_walk(series)
    linear = fit_linear_rows(train_set, kalman)
    return ReferenceRows(train_set.stats, kalman, linear), train_set.stats


def _visible_labels(label: np.ndarray, valid: np.ndarray, feed: Feed) -> np.ndarray | None:
    if feed == "imu-only":
        return None
    out = np.where(valid[:, None], label, np.nan)
    if feed == "autoregressive":
        first = np.flatnonzero(valid)
        keep = np.full_like(out, np.nan)
        if len(first):
            keep[first[0]] = out[first[0]]
        return keep
    return out


def load_predictions(folder: str | Path, sequence: str, t1: np.ndarray) -> np.ndarray:
    """``(K, 6)`` the predictions of ``sequence`` from ``folder`` (module docstring format).

    Raises:
        EvaluationError: No file for the sequence, missing columns or keys, bad shapes.
    """
    folder = Path(folder)
    t1 = np.asarray(t1, float)
    csv_path, npz_path = folder / f"{sequence}.csv", folder / f"{sequence}.npz"
    if npz_path.is_file():
        with np.load(npz_path) as data:
            missing = {"t1", "bias_acc", "bias_gyro"} - set(data.files)
            if missing:
                raise EvaluationError(f"{npz_path} lacks the keys {sorted(missing)}")
            times = np.asarray(data["t1"], float).reshape(-1)
            values = np.hstack([np.asarray(data["bias_acc"]), np.asarray(data["bias_gyro"])])
    elif csv_path.is_file():
        with csv_path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            missing = set(PREDICTION_COLUMNS) - set(reader.fieldnames or [])
            if missing:
                raise EvaluationError(
                    f"{csv_path} lacks the columns {sorted(missing)}; the header must be "
                    f"{','.join(PREDICTION_COLUMNS)}"
                )
            table = np.asarray([[float(r[c]) for c in PREDICTION_COLUMNS] for r in reader])
        table = table.reshape(-1, len(PREDICTION_COLUMNS))
        times, values = table[:, 0], table[:, 1:]
    else:
        raise EvaluationError(
            f"no predictions for {sequence} in {folder}: write {csv_path.name} or "
            f"{npz_path.name} (format: baselines.scoring)"
        )
    if values.shape != (times.size, 6):
        raise EvaluationError(f"{sequence}: predictions must be (K, 6); got {values.shape}")
    out = np.full((t1.size, 6), np.nan)
    if not times.size or not t1.size:
        return out
    tolerance = 0.25 * float(np.median(np.diff(t1))) if t1.size > 1 else 0.1
    index = np.clip(np.searchsorted(times, t1), 1, max(1, times.size - 1))
    left = np.clip(index - 1, 0, times.size - 1)
    right = np.clip(index, 0, times.size - 1)
    nearest = np.where(np.abs(times[left] - t1) <= np.abs(times[right] - t1), left, right)
    hit = np.abs(times[nearest] - t1) <= tolerance
    out[hit] = values[nearest[hit]]
    return out


def write_predictions(
    folder: str | Path, sequence: str, t1: np.ndarray, values: np.ndarray
) -> Path:
    """Write one sequence's predictions as ``<sequence>.csv`` (the format above)."""
    from baselines.files import write_csv

    values = np.asarray(values, float)
    rows = [
        dict(zip(PREDICTION_COLUMNS, [float(t), *map(float, v)], strict=True))
        for t, v in zip(np.asarray(t1, float), values, strict=True)
    ]
    return write_csv(Path(folder) / f"{sequence}.csv", rows, list(PREDICTION_COLUMNS))


def _windows(sequence: str, imu: PreparedImu, feed: Feed) -> SequenceWindows:
    label = np.hstack([imu.bias_acc, imu.bias_gyro])
    valid = np.asarray(imu.valid, dtype=bool)
    w = imu.windows
    return SequenceWindows(
        sequence=sequence,
        imu=str(imu.name),
        t=np.asarray(imu.t, float),
        acc=np.asarray(imu.acc, float),
        gyro=np.asarray(imu.gyro, float),
        start=np.asarray(w.start),
        stop=np.asarray(w.stop),
        t0=np.asarray(w.t0, float),
        t1=np.asarray(w.t1, float),
        label=_visible_labels(label, valid, feed),
        feed=feed,
        gravity=float(imu.config.gravity),
    )


def score_predictor(
    predictor: Predictor | str | Path,
    root: str | Path,
    protocol: str = "paper",
    *,
    feed: Feed = "imu-only",
    name: str = "your method",
    imu: str | None = None,
    settings: GroundTruthConfig | None = None,
    pairs: Sequence[BaselinePair] = (),
    out: str | Path | None = None,
) -> EvaluationResult:
    """Score a predictor beside the reference rows (and trained baselines) on a protocol.

    Args:
        predictor: A callable (:data:`Predictor`) or a folder of prediction files.
        root: Dataset root (prepared, or prepared on the fly).
        protocol: Split preset (``paper``: test on D) or list spec.
        feed: What the predictor may read (module docstring); its row is tagged with it.
        name: The row name.
        imu: IMU (default: the protocol's).
        settings: Ground-truth settings of the prepared slot (default: the package's).
        pairs: Trained baseline pairs on the same protocol, shown beside (their training
            statistics then normalize the test split).
        out: Folder for ``score.md`` (the summary tables), ``score.csv`` and ``eval.md``.

    Returns:
        The evaluation; ``markdown`` holds the summary tables.

    Raises:
        EvaluationError: No test sequence, a bad prediction file or shape, an unknown feed.
    """
    from baselines.summary import summary_table

    if feed not in FEEDS:
        raise EvaluationError(f"feed {feed!r} is unknown; use one of {list(FEEDS)}")
    data = DataConfig(
        root=str(root), protocol=protocol, groundtruth=settings or GroundTruthConfig()
    )
    if imu is not None:
        data = DataConfig(root=str(root), protocol=protocol, imu=imu, groundtruth=data.groundtruth)
    fit: ReferenceFit
    if pairs:
        fit, stats = pairs[0], pairs[0].stats
    else:
        fit, stats = fit_references(data)
    dataset = open_split(data, "test", stats=stats)
    if dataset is None or not dataset.sequence_ids:
        raise EvaluationError(f"protocol {protocol!r} under {root} has no test sequence to score")
    runs = [(p, list(default_feeds(p))) for p in pairs]
    layouts = SplitLayouts(data, "test", stats)
    results = []
    for sequence in dataset.sequence_ids:
        prepared = dataset.sequence(sequence).imu(dataset.imu)
        if callable(predictor):
            values = np.asarray(predictor(_windows(sequence, prepared, feed)), float)
        else:
            values = load_predictions(predictor, sequence, prepared.windows.t1)
        results.append(
            evaluate_sequence(
                runs,
                dataset,
                sequence,
                references=fit,
                extra={name: (feed, values)},
                layouts=layouts,
            )
        )
    rows = [row for r in results for row in r.rows]
    source = data_source(dataset.root)
    subjects = ", ".join(sorted({s.split("_")[0] for s in dataset.sequence_ids}))
    partial = EvaluationResult(rows, results, "", source)
    table, records = summary_table(
        {name: partial}, source, subjects, selection="of the baselines selected on validation"
    )
    result = EvaluationResult(records, results, table, source)
    if out is not None:
        folder = Path(out)
        result.paths["md"] = write_text(folder / "score.md", table)
        result.paths["csv"] = write_rows_csv(rows, folder / "score.csv")
        result.paths["eval"] = write_text(folder / "eval.md", rows_to_markdown(rows, name) + "\n")
    return result
