"""Evaluate trained baseline pairs and the reference rows on the test sequences of a protocol.

Per test sequence and per row: the test loss (Eq. 11 on standardized targets, the unit of
training), the RMSE in physical units and the Delta-alpha reduction of Eq. 12 from
:mod:`helmetposer_data.metrics` (the shared per-window definition), aggregated over the
**scored windows** (valid windows whose previous window is valid; the same windows for every
row, see :mod:`baselines.references`).

Rows (each names the feed it belongs to; :data:`REFERENCE_ROWS`):

- ``no correction`` (any feed): reduction 0 by definition;
- ``hold first GT bias`` (autoregressive): what the autoregressive networks are given;
- ``training-mean constant`` (imu-only): the training split's mean label;
- ``static start`` (imu-only; the deployable reference of the autoregressive feed too): the
  mean gyro and the accelerometer's error along gravity over the recording's initial rest,
  detected from the IMU alone (``references.static_start``);
- ``persistence`` (teacher-forced): the previous window's label, handed to the network;
- ``causal Kalman`` (teacher-forced): a random-walk filter over past labels, noise fitted
  on the training split;
- ``denoised GT track (non-causal)``: the two-sided smoothed labels;
- ``true additive bias`` (twin only): the simulated bias averaged over each window;
- ``true effective error`` (twin only): the label of the noise-free sensor error (bias plus
  scale-factor, cross-axis and g-sensitivity terms times the true motion) in the frame the
  calibration delivers, weighted as Eq. 10 weights a window's samples
  (``references.true_labels``): what a perfect predictor of the labels' noise-free part
  removes;
- ``oracle`` (label-fitted, not a ceiling): each window's own label;
- ``linear model`` rows (teacher-forced: on top of the causal Kalman row; imu-only: on top
  of the training mean): a least-squares map of the window's mean IMU and its running mean,
  fitted on the training split (``references.LinearModel``): what a minimal learner gets;
- ``<model> <feed>``: a network under the ``teacher-forced``, ``autoregressive`` or
  ``imu-only`` feed (``baselines.inference``).

Beside Delta-alpha every row reports, on the twin, the RMS of its difference to the true
effective error (``rmse_true_acc``, ``rmse_true_gyro``): Delta-alpha is scored against the
Vicon-derived ground truth, whose window labels share boundary states with their neighbours
(lag-1 error correlation about -0.4), so the rows fed past labels get a head start on
Delta-alpha that this column does not give them.

In the helmet frame (cross-IMU protocols) every prediction is rotated back with
``R_HI^T`` before Delta-alpha, which is computed on the IMU's own samples.
``python -m baselines.evaluate`` is in :mod:`baselines.cli`.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch

from baselines import references as refs
from baselines.checkpoints import BaselinePair, load_pair
from baselines.config import FEEDS, DataConfig, Feed
from baselines.data import (
    SENSOR_SLICES,
    SENSORS,
    Split,
    data_source,
    open_split,
    window_mean_imu,
)
from baselines.files import write_csv, write_text
from baselines.horizons import horizon_columns, horizon_figures
from baselines.inference import SequenceInputs, load_sequence_inputs, predict_sequence
from baselines.options import USER_ERRORS, parse_feeds
from helmetposer_data import registry
from helmetposer_data.config import SampleSettings
from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.groundtruth.preintegration import Windows
from helmetposer_data.layout import DatasetRoot

if TYPE_CHECKING:  # pragma: no cover
    from helmetposer_data.cache import PreparedImu
    from helmetposer_data.dataset import HelmetPoserDataset, NormalizationStats
    from helmetposer_data.groundtruth.preintegration import Preintegrated
    from helmetposer_data.metrics import CorrectionReport
    from helmetposer_data.synthetic.truth import SyntheticTruth

__all__ = [
    "CSV_COLUMNS",
    "REFERENCE_ROWS",
    "ROW_DENOISED",
    "ROW_HOLD_FIRST",
    "ROW_KALMAN",
    "ROW_LINEAR_IMU",
    "ROW_LINEAR_KALMAN",
    "ROW_NONE",
    "ROW_ORACLE",
    "ROW_PERSISTENCE",
    "ROW_STATIC_START",
    "ROW_TRAIN_MEAN",
    "ROW_TRUE",
    "ROW_TRUE_EFFECTIVE",
    "EvaluationError",
    "EvaluationResult",
    "Record",
    "ReferenceFit",
    "SequenceEvaluation",
    "TwinTruth",
    "default_feeds",
    "evaluate_pairs",
    "evaluate_sequence",
    "rows_to_markdown",
    "true_window_bias",
    "twin_truth",
    "write_rows_csv",
]

ROW_NONE = "no correction"
ROW_HOLD_FIRST = "hold first GT bias"
ROW_TRAIN_MEAN = "training-mean constant"
ROW_PERSISTENCE = "persistence (b_k = b_k-1 GT)"
ROW_KALMAN = "causal Kalman over past GT labels"
ROW_DENOISED = "denoised GT track (non-causal)"
ROW_TRUE = "true additive bias (twin only)"
ROW_TRUE_EFFECTIVE = "true effective error (twin only: the honest ceiling)"
ROW_ORACLE = "oracle: per-window GT label (label-fitted, not a ceiling)"
ROW_LINEAR_IMU = "linear model on the IMU window, fitted on train"
ROW_LINEAR_KALMAN = "causal Kalman + linear model on the IMU window, fitted on train"
ROW_STATIC_START = "static start: mean IMU over the initial rest (IMU only)"
#: Reference row -> the feed it belongs to (or what it is).
REFERENCE_ROWS: dict[str, str] = {
    ROW_NONE: "any",
    ROW_HOLD_FIRST: "autoregressive",
    ROW_TRAIN_MEAN: "imu-only",
    ROW_LINEAR_IMU: "imu-only",
    ROW_STATIC_START: "imu-only",
    ROW_PERSISTENCE: "teacher-forced",
    ROW_KALMAN: "teacher-forced",
    ROW_LINEAR_KALMAN: "teacher-forced",
    ROW_DENOISED: "non-causal",
    ROW_TRUE: "twin only",
    ROW_TRUE_EFFECTIVE: "twin only",
    ROW_ORACLE: "label-fitted",
}

#: One row of results: column -> value.
Record = dict[str, str | int | float]

CSV_COLUMNS = (
    "sequence",
    "imu",
    "row",
    "feed",
    "kind",
    "seed",
    "selected_on",
    "loss_acc",
    "loss_gyro",
    "rmse_acc",
    "rmse_gyro",
    "rmse_true_acc",
    "rmse_true_gyro",
    "delta_alpha_before_m",
    "delta_alpha_after_m",
    "delta_alpha_reduction",
    "delta_beta_reduction",
    "delta_gamma_reduction",
    "n_windows",
    *horizon_columns(),
)


class EvaluationError(HelmetPoserError, RuntimeError):
    """The evaluation cannot run (no test sequences, pairs trained on different data...)."""


@dataclass
class SequenceEvaluation:
    """The evaluation of one test sequence.

    Attributes:
        sequence: Sequence id.
        imu: IMU evaluated.
        t: ``(K,)`` window end times [s].
        scored: ``(K,)`` windows scored.
        truth: ``(K, 6)`` the label in the IMU frame (physical).
        predictions: ``{row: (K, 6)}`` in the IMU frame (physical).
        reports: ``{row: CorrectionReport}`` from ``helmetposer_data.metrics``.
        rows: One record per row (:data:`CSV_COLUMNS`).
    """

    sequence: str
    imu: str
    t: np.ndarray
    scored: np.ndarray
    truth: np.ndarray
    predictions: dict[str, np.ndarray]
    reports: dict[str, CorrectionReport]
    rows: list[Record] = field(default_factory=list)


@dataclass
class EvaluationResult:
    """The evaluation of one or more pairs on every test sequence.

    Attributes:
        rows: All rows of all sequences (:data:`CSV_COLUMNS`).
        sequences: Per sequence details.
        markdown: The report as Markdown.
        source: ``"synthetic twin"`` or ``"real HelmetPoser"``.
        selected_on_test: Some checkpoint was selected on the test split.
        paths: Files written (``md``, ``csv``, plots).
    """

    rows: list[Record]
    sequences: list[SequenceEvaluation]
    markdown: str
    source: str
    selected_on_test: bool = False
    paths: dict[str, Path] = field(default_factory=dict)


def default_feeds(pair: BaselinePair) -> tuple[Feed, ...]:
    """The feeds a pair can run: with a bias input teacher-forced and autoregressive."""
    return ("teacher-forced", "autoregressive") if pair.shape.bias_input else ("imu-only",)


def _inverse_vicon_time(imu: PreparedImu) -> np.ndarray:
    """The IMU stamps the prepared times came from (inverse of ``Calibration.vicon_time``)."""
    cal = imu.calibration
    drift = 1e-6 * float(cal.clock_drift_ppm)
    reference = float(cal.clock_reference_s)
    return (np.asarray(imu.t, float) + cal.time_offset_s - drift * reference) / (1.0 - drift)


def _matched_truth(
    root: DatasetRoot, sequence_id: str, imu: PreparedImu
) -> tuple[SyntheticTruth, np.ndarray] | None:
    """The twin's truth file of a sequence and the truth sample of every prepared sample."""
    path = root.truth(sequence_id)
    if not path.is_file():
        return None
    from helmetposer_data import synthetic

    truth = synthetic.load_truth(path)
    name = imu.name
    keys = (f"{name}/t_stamp", f"{name}/t_true")
    if any(k not in truth for k in keys):
        return None
    tolerance = 0.4 / registry.parse_imu(name).rate_hz
    index = refs.match_stamps(_inverse_vicon_time(imu), truth[keys[0]], tolerance)
    if index is None:
        index = refs.match_stamps(np.asarray(imu.t, float), truth[keys[1]], tolerance)
    if index is None:
        return None
    return truth, index


def true_window_bias(
    root: DatasetRoot, sequence_id: str, imu: PreparedImu, kind: str = "bias"
) -> np.ndarray | None:
    """A simulated error per window, ``(K, 6)`` IMU frame; None if unknown.

    Reads the twin's truth file beside the bag (``DatasetRoot.truth``); the prepared samples
    are matched to the simulated ones by their stamps (within 0.4 sample periods), trying
    the IMU stamps first and the true (Vicon-clock) times second.

    Args:
        root: The dataset root.
        sequence_id: The sequence.
        imu: Its prepared IMU.
        kind: ``"bias"``: the additive bias (``{imu}/bias_acc``, ``bias_gyro``) averaged over
            each window; ``"effective"``: the label of the noise-free effective error in the
            frame the calibration delivers, weighted as Eq. 10 weights a window's samples
            (:func:`baselines.references.true_labels`, which is
            ``synthetic.labels.delivered_truth``).
    """
    twin = twin_truth(root, sequence_id, imu)
    if twin is None:
        return None
    return twin.bias if kind == "bias" else twin.labels


@dataclass(frozen=True)
class TwinTruth:
    """What the twin's truth file says about one prepared IMU.

    Attributes:
        bias: ``(K, 6)`` the additive bias averaged over each window (IMU frame).
        labels: ``(K, 6)`` the label of the noise-free effective error in the delivered
            frame, Eq. 10's weighting (:func:`baselines.references.true_labels`).
        motion: The pre-integration of the true motion in the delivered frame.
    """

    bias: np.ndarray | None
    labels: np.ndarray | None
    motion: Preintegrated | None


def twin_truth(root: DatasetRoot, sequence_id: str, imu: PreparedImu) -> TwinTruth | None:
    """The :class:`TwinTruth` of a sequence, or None without a truth file."""
    matched = _matched_truth(root, sequence_id, imu)
    if matched is None:
        return None
    truth, index = matched
    name = imu.name

    def pick(*keys: str) -> np.ndarray | None:
        if any(f"{name}/{k}" not in truth for k in keys):
            return None
        return np.hstack([np.asarray(truth[f"{name}/{k}"])[index] for k in keys])

    bias = pick("bias_acc", "bias_gyro")
    bias_w = None if bias is None else refs.window_means(bias, imu.windows.start, imu.windows.stop)
    needed = ("error_acc", "error_gyro", "t_true")
    if any(f"{name}/{k}" not in truth for k in needed):
        return TwinTruth(bias_w, None, None)
    # The prepared windows on the truth file's sample index (the matched samples).
    t_true = np.asarray(truth[f"{name}/t_true"], float)
    start, stop = index[np.asarray(imu.windows.start)], index[np.asarray(imu.windows.stop)]
    windows = Windows(start=start, stop=stop, t0=t_true[start], t1=t_true[stop])
    scheme = imu.config.scheme
    labels = refs.true_labels(truth, name, imu.calibration, windows, scheme=scheme)
    terms = refs.true_motion_terms(truth, name, imu.calibration, windows, scheme=scheme)
    return TwinTruth(bias_w, labels, terms)


def _reference_predictions(
    pair: ReferenceFit,
    dataset: HelmetPoserDataset,
    sequence_id: str,
    label: np.ndarray,
    valid: np.ndarray,
    imu: PreparedImu,
    twin: TwinTruth | None = None,
) -> dict[str, np.ndarray]:
    """Reference rows in the dataset's frame (physical units)."""
    n = label.shape[0]
    denoised = np.hstack([imu.bias_acc_denoised, imu.bias_gyro_denoised])
    mean = refs.training_mean(pair.stats.bias_mean, n)
    kalman = refs.kalman_predict(label, valid, pair.kalman)
    features = refs.window_features(window_mean_imu(dataset, sequence_id))
    out = {ROW_NONE: np.zeros((n, 6)), ROW_HOLD_FIRST: refs.hold_first(label, valid)}
    out[ROW_TRAIN_MEAN] = mean
    start = refs.static_start(imu.t, imu.acc, imu.gyro, imu.config.gravity)
    out[ROW_STATIC_START] = _to_sample_frame(dataset, sequence_id, np.tile(start, (n, 1)))
    if "imu-only" in pair.linear:
        out[ROW_LINEAR_IMU] = mean + pair.linear["imu-only"].predict(features)
    out[ROW_PERSISTENCE] = refs.persistence(label, valid)
    out[ROW_KALMAN] = kalman
    if "teacher-forced" in pair.linear:
        out[ROW_LINEAR_KALMAN] = kalman + pair.linear["teacher-forced"].predict(features)
    out[ROW_DENOISED] = _to_sample_frame(dataset, sequence_id, denoised)
    truths = (None, None) if twin is None else (twin.bias, twin.labels)
    for row, true in zip((ROW_TRUE, ROW_TRUE_EFFECTIVE), truths, strict=True):
        if true is not None:
            out[row] = _to_sample_frame(dataset, sequence_id, true)
    out[ROW_ORACLE] = label
    return out


def _imu_label(imu: PreparedImu, label: str) -> np.ndarray:
    """``(K, 6)`` the training label of the IMU (float64, IMU frame)."""
    if label == "denoised_track":
        return np.hstack([imu.bias_acc_denoised, imu.bias_gyro_denoised])
    return np.hstack([imu.bias_acc, imu.bias_gyro])


def _to_sample_frame(
    dataset: HelmetPoserDataset, sequence_id: str, values: np.ndarray
) -> np.ndarray:
    """IMU-frame bias values in the dataset's frame (``R_HI`` in the helmet frame)."""
    if dataset.sample.frame == "imu":
        return values
    rotation = dataset.sequence_tensors(sequence_id)["R_HI"].numpy()
    return np.hstack([values[:, :3] @ rotation.T, values[:, 3:] @ rotation.T])


def _loss_figures(
    pred: np.ndarray, label: np.ndarray, use: np.ndarray, stats: NormalizationStats
) -> dict[str, float]:
    out: dict[str, float] = {}
    error_n = stats.normalize_bias(pred) - stats.normalize_bias(label)
    for t in SENSORS:
        sl = SENSOR_SLICES[t]
        if not use.any():
            out[f"loss_{t}"] = out[f"rmse_{t}"] = math.nan
            continue
        out[f"loss_{t}"] = float(np.mean(np.sum(error_n[use, sl] ** 2, axis=1)))
        out[f"rmse_{t}"] = float(np.sqrt(np.mean((pred[use, sl] - label[use, sl]) ** 2)))
    return out


def _true_error_figures(
    pred: np.ndarray, true_error: np.ndarray | None, use: np.ndarray
) -> dict[str, float]:
    """RMS of ``pred - true_error`` per sensor over ``use`` (NaN without a twin's truth)."""
    out: dict[str, float] = {}
    for t in SENSORS:
        sl = SENSOR_SLICES[t]
        if true_error is None or not use.any():
            out[f"rmse_true_{t}"] = math.nan
            continue
        out[f"rmse_true_{t}"] = float(np.sqrt(np.mean((pred[use, sl] - true_error[use, sl]) ** 2)))
    return out


def _delta_figures(report: CorrectionReport, use: np.ndarray) -> dict[str, float]:
    from helmetposer_data.metrics import delta_alpha_reduction

    before, after = report.delta_alpha_before, report.delta_alpha_after
    mask = use & np.isfinite(before) & np.isfinite(after)
    return {
        "delta_alpha_before_m": float(before[mask].mean()) if mask.any() else math.nan,
        "delta_alpha_after_m": float(after[mask].mean()) if mask.any() else math.nan,
        "delta_alpha_reduction": delta_alpha_reduction(before, after, mask),
        "delta_beta_reduction": delta_alpha_reduction(
            report.delta_beta_before, report.delta_beta_after, mask
        ),
        "delta_gamma_reduction": delta_alpha_reduction(
            report.delta_gamma_before, report.delta_gamma_after, mask
        ),
    }


def _score_row(
    pred_s: np.ndarray,
    label: np.ndarray,
    scored: np.ndarray,
    imu: PreparedImu,
    dataset: HelmetPoserDataset,
    sequence_id: str,
    stats: NormalizationStats,
    true_error: np.ndarray | None = None,
    true_motion: Preintegrated | None = None,
) -> tuple[np.ndarray, CorrectionReport, dict[str, float]]:
    from helmetposer_data.groundtruth.preintegration import preintegrate
    from helmetposer_data.metrics import evaluate_correction

    complete = bool(np.isfinite(pred_s[scored]).all())
    pred_i = np.asarray(dataset.to_imu_frame(sequence_id, pred_s))
    filled = np.where(scored[:, None] & np.isfinite(pred_i), pred_i, 0.0)
    report = evaluate_correction(imu, filled[:, :3], filled[:, 3:])
    use = scored & np.asarray(report.valid, bool)
    figures = {
        **_loss_figures(pred_s, label, use, stats),
        **_true_error_figures(pred_s, true_error, use),
        **_delta_figures(report, use),
    }
    corrected = preintegrate(
        imu.t, imu.acc, imu.gyro, imu.windows, filled[:, :3], filled[:, 3:], imu.config.scheme
    )
    figures.update(horizon_figures(imu, corrected, use, true_motion))
    if not complete:  # a row that cannot predict every scored window is not comparable
        figures = dict.fromkeys(figures, math.nan)
    figures["n_windows"] = int(use.sum())
    return np.where(scored[:, None], pred_i, np.nan), report, figures


def _seed(pair: BaselinePair) -> int:
    return pair.run.optim.seed


class ReferenceFit(Protocol):
    """What the reference rows need from the training split (a ``BaselinePair`` has it)."""

    @property
    def stats(self) -> NormalizationStats:
        """The training split's normalization statistics (``bias_mean``)."""
        ...

    @property
    def kalman(self) -> refs.KalmanNoise:
        """The causal Kalman row's noise, fitted on the training labels."""
        ...

    @property
    def linear(self) -> dict[str, refs.LinearModel]:
        """The linear rows fitted on the training split, by feed."""
        ...


class SplitLayouts:
    """One split opened once per input layout (window kind, samples) of the pairs run on it.

    A pair reads the IMU window as it was trained to (``SampleSettings.input_window`` and
    ``input_samples``): an LSTM on the pooled window and a Transformer on the last w
    samples are evaluated together, each on its own inputs.
    """

    def __init__(self, config: DataConfig, split: Split, stats: NormalizationStats) -> None:
        self._config, self._split, self._stats = config, split, stats
        self._open: dict[tuple[str, int], HelmetPoserDataset] = {}

    def __call__(self, sample: SampleSettings) -> HelmetPoserDataset:
        """The split with ``sample``'s input layout (opened on first use)."""
        key = input_layout(sample)
        if key not in self._open:
            base = self._config.sample
            layout = replace(
                base, input_window=sample.input_window, input_samples=sample.input_samples
            )
            dataset = open_split(replace(self._config, sample=layout), self._split, self._stats)
            if dataset is None:
                raise EvaluationError(f"protocol {self._config.protocol!r}: no {self._split} split")
            self._open[key] = dataset
        return self._open[key]


def input_layout(sample: SampleSettings) -> tuple[str, int]:
    """``(input_window, input_samples)``: what a network reads of each window."""
    return sample.input_window, sample.input_samples


def evaluate_sequence(
    runs: Sequence[tuple[BaselinePair, Sequence[Feed]]],
    dataset: HelmetPoserDataset,
    sequence_id: str,
    *,
    device: str | torch.device = "cpu",
    references: ReferenceFit | None = None,
    extra: Mapping[str, tuple[str, np.ndarray]] | None = None,
    layouts: Callable[[SampleSettings], HelmetPoserDataset] | None = None,
) -> SequenceEvaluation:
    """Evaluate the reference rows, every ``(pair, feeds)`` and extra rows on one sequence.

    Args:
        runs: The pairs and the feeds to run each with (all trained on the same data).
        dataset: The test split, normalized with the pairs' training statistics (the
            reference rows' inputs).
        sequence_id: The sequence.
        device: Where to run the networks.
        references: What the reference rows are fitted with (default: the first pair).
        extra: More rows, ``name -> (feed, (K, 6) prediction)`` in the IMU frame, physical
            units (a scored predictor, :mod:`baselines.scoring`).
        layouts: The split in a pair's input layout (:class:`SplitLayouts`); None: every
            pair must read ``dataset``'s.

    Raises:
        EvaluationError: A pair's input layout is not ``dataset``'s and no ``layouts``.
    """
    if references is None:
        if not runs:
            raise EvaluationError("no pair and no reference fit to evaluate with")
        references = runs[0][0]
    first = references
    stats = first.stats
    inputs = load_sequence_inputs(dataset, sequence_id)
    with_context = load_sequence_inputs(dataset, sequence_id, context=True)
    imu = dataset.sequence(sequence_id).imu(dataset.imu)
    label = _to_sample_frame(dataset, sequence_id, _imu_label(imu, dataset.sample.label))
    twin = twin_truth(dataset.root, sequence_id, imu)
    predictions = _reference_predictions(
        first, dataset, sequence_id, label, inputs.valid, imu, twin
    )
    kinds = dict.fromkeys(predictions, "reference")
    feeds: dict[str, str] = dict(REFERENCE_ROWS)
    seeds: dict[str, int | str] = dict.fromkeys(predictions, "")
    selected: dict[str, str] = dict.fromkeys(predictions, "")
    own_inputs: dict[tuple[tuple[str, int], bool], SequenceInputs] = {
        (input_layout(dataset.sample), False): inputs,
        (input_layout(dataset.sample), True): with_context,
    }
    for pair, pair_feeds in runs:
        history = pair.run.data.sample.resolved_history
        layout = input_layout(pair.run.data.sample)
        if (layout, pair.context) not in own_inputs:
            if layouts is None:
                raise EvaluationError(
                    f"{pair.path}: trained on the {layout[0]} window (w={layout[1]}), the split "
                    f"holds the {input_layout(dataset.sample)[0]} window; pass layouts="
                    "SplitLayouts(...) so that it reads its own inputs"
                )
            own_inputs[(layout, pair.context)] = load_sequence_inputs(
                layouts(pair.run.data.sample), sequence_id, context=pair.context
            )
        for feed in pair_feeds:
            normalized = predict_sequence(
                pair.models,
                own_inputs[(layout, pair.context)],
                feed=feed,
                history=history,
                anchor=pair.anchor_noise,
                device=device,
            )
            name = f"{pair.label} {feed}"
            key = (
                name
                if (not runs or _seed(pair) == _seed(runs[0][0])) and name not in predictions
                else (f"{name} (seed {_seed(pair)})")
            )
            predictions[key] = np.asarray(stats.denormalize_bias(normalized))
            kinds[key], feeds[key], seeds[key], selected[key] = (
                "network",
                feed,
                _seed(pair),
                pair.selected_on,
            )
    for name, (extra_feed, extra_values) in (extra or {}).items():
        values = np.asarray(extra_values, float)
        if values.shape != label.shape:
            raise EvaluationError(
                f"{sequence_id}: the prediction of {name!r} has shape {values.shape}; expected "
                f"{label.shape} (one row per window, acc then gyro)"
            )
        predictions[name] = _to_sample_frame(dataset, sequence_id, values)
        kinds[name], feeds[name], seeds[name], selected[name] = "predictor", extra_feed, "", ""
    result = SequenceEvaluation(
        sequence_id,
        imu.name,
        np.asarray(imu.windows.t1, float),
        inputs.scored,
        np.asarray(dataset.to_imu_frame(sequence_id, label)),
        {},
        {},
    )
    for row, pred_s in predictions.items():
        pred_i, report, figures = _score_row(
            pred_s,
            label,
            inputs.scored,
            imu,
            dataset,
            sequence_id,
            stats,
            predictions.get(ROW_TRUE_EFFECTIVE),
            None if twin is None else twin.motion,
        )
        result.predictions[row] = pred_i
        result.reports[row] = report
        result.rows.append(
            {
                "sequence": sequence_id,
                "imu": imu.name,
                "row": row.split(" (seed ")[0],
                "feed": feeds[row],
                "kind": kinds[row],
                "seed": seeds[row],
                "selected_on": selected[row],
                **figures,
            }
        )
    return result


def _fmt(value: object, percent: bool = False) -> str:
    if isinstance(value, str):
        return value or "-"
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        return "n/a"
    if percent:
        return f"{100 * value:.2f}%"
    if isinstance(value, int):
        return str(value)
    return f"{value:.4g}"


def rows_to_markdown(rows: Sequence[Mapping[str, object]], title: str = "") -> str:
    """Rows of :func:`evaluate_sequence` as one Markdown table per sequence."""
    lines = [f"## {title}", ""] if title else []
    header = (
        "| row | feed | seed | loss acc | loss gyro | RMSE acc [m/s^2] | RMSE gyro [rad/s] | "
        "RMS vs true error acc / gyro | Δα before [m] | Δα after [m] | Δα reduction | "
        "Δγ reduction | windows |"
    )
    by_seq: dict[str, list[Mapping[str, object]]] = {}
    for row in rows:
        by_seq.setdefault(f"{row['sequence']} ({row['imu']})", []).append(row)
    for seq, seq_rows in by_seq.items():
        lines += [f"### {seq}", "", header, "|" + " --- |" * 13]
        for r in seq_rows:
            lines.append(
                f"| {r['row']} | {r['feed']} | {_fmt(r['seed'])} | {_fmt(r['loss_acc'])} | "
                f"{_fmt(r['loss_gyro'])} | {_fmt(r['rmse_acc'])} | {_fmt(r['rmse_gyro'])} | "
                f"{_fmt(r.get('rmse_true_acc'))} / {_fmt(r.get('rmse_true_gyro'))} | "
                f"{_fmt(r['delta_alpha_before_m'])} | {_fmt(r['delta_alpha_after_m'])} | "
                f"{_fmt(r['delta_alpha_reduction'], True)} | "
                f"{_fmt(r['delta_gamma_reduction'], True)} | {r['n_windows']} |"
            )
        lines.append("")
    return "\n".join(lines)


def write_rows_csv(rows: Sequence[Mapping[str, object]], path: str | Path) -> Path:
    """Write rows to CSV atomically (columns :data:`CSV_COLUMNS` plus any extra keys)."""
    columns = list(CSV_COLUMNS) + sorted({k for r in rows for k in r} - set(CSV_COLUMNS))
    return write_csv(path, rows, columns)


def _plot_sequence(result: SequenceEvaluation, out: Path) -> list[Path]:
    from baselines.plots import plot_bias, plot_delta_alpha

    network = [k for k in result.predictions if k not in REFERENCE_ROWS]

    def split(values: np.ndarray) -> dict[str, np.ndarray]:
        return {t: values[:, SENSOR_SLICES[t]] for t in SENSORS}

    masked_truth = np.where(result.scored[:, None], result.truth, np.nan)
    shown = [*network, ROW_KALMAN, ROW_DENOISED]
    paths = [
        plot_bias(
            result.t,
            split(masked_truth),
            {k: split(result.predictions[k]) for k in shown},
            out / f"bias_{result.sequence}.png",
            title=f"{result.sequence} ({result.imu}): ground-truth vs predicted bias",
            twin_truth=(
                split(result.predictions[ROW_TRUE_EFFECTIVE])
                if ROW_TRUE_EFFECTIVE in result.predictions
                else None
            ),
        ),
        plot_delta_alpha(
            result.t,
            {
                ROW_NONE: result.reports[ROW_NONE].delta_alpha_before,
                **{
                    k: result.reports[k].delta_alpha_after
                    for k in [*network, ROW_KALMAN, ROW_ORACLE, ROW_TRUE_EFFECTIVE]
                    if k in result.reports
                },
            },
            out / f"delta_alpha_{result.sequence}.png",
            valid=result.scored,
            title=f"{result.sequence} ({result.imu}): cumulative Δα over the scored windows",
        ),
    ]
    return [p for p in paths if p is not None]


def _check_same_data(pairs: Sequence[BaselinePair]) -> None:
    first = pairs[0]
    for pair in pairs[1:]:
        a, b = first.run.data, pair.run.data
        same = (a.protocol, a.imu, a.groundtruth, a.sample.label, a.sample.frame) == (
            b.protocol,
            b.imu,
            b.groundtruth,
            b.sample.label,
            b.sample.frame,
        ) and pair.stats == first.stats
        if not same:
            raise EvaluationError(
                f"{pair.path} and {first.path} were trained on different data (protocol, IMU, "
                "label, frame, ground truth or statistics); evaluate them separately"
            )


def evaluate_pairs(
    pairs: Sequence[BaselinePair],
    data: DataConfig | None = None,
    *,
    feeds: Iterable[Feed] | None = None,
    out: str | Path | None = None,
    sequences: Sequence[str] | None = None,
    plots: bool = True,
    device: str | torch.device = "cpu",
) -> EvaluationResult:
    """Evaluate pairs (one or more seeds, bias-input and imu-only) on a test split.

    Args:
        pairs: Trained pairs, all on the same data (protocol, label, frame, statistics).
        data: Root/protocol to evaluate on (default: the first pair's); the sample layout
            is each pair's own.
        feeds: Feeds to report (default: every feed each pair can run, see
            :func:`default_feeds`); feeds a pair cannot run are skipped for it.
        out: Folder for ``eval.md``, ``eval.csv`` and plots; None writes nothing.
        sequences: Restrict to these test sequences.
        plots: Write plots (when matplotlib is installed and ``out`` is given).
        device: Where to run the networks.

    Raises:
        EvaluationError: No pair, no test sequence, or pairs trained on different data.
    """
    if not pairs:
        raise EvaluationError("no trained pair to evaluate")
    _check_same_data(pairs)
    config = data or pairs[0].run.data
    wanted = tuple(FEEDS if feeds is None else feeds)
    runs = [(p, [f for f in default_feeds(p) if f in wanted]) for p in pairs]
    runs = [(p, f) for p, f in runs if f]
    if not runs:
        raise EvaluationError(f"none of the pairs can run the feeds {list(wanted)}")
    dataset = open_split(config, "test", stats=pairs[0].stats)
    if dataset is None or not dataset.sequence_ids:
        raise EvaluationError(
            f"protocol {config.protocol!r} under {config.root} has no test sequence to evaluate"
        )
    chosen = list(sequences) if sequences else list(dataset.sequence_ids)
    layouts = SplitLayouts(config, "test", pairs[0].stats)
    results = [evaluate_sequence(runs, dataset, s, device=device, layouts=layouts) for s in chosen]
    rows = [row for r in results for row in r.rows]
    source = data_source(dataset.root)
    selected_on_test = any(p.selected_on == "test" for p in pairs)
    models = ", ".join(sorted({p.label for p in pairs}))
    title = (
        f"{models} on {source} (protocol {config.protocol}, "
        f"{'SELECTED ON TEST, ' if selected_on_test else ''}"
        f"checkpoint {pairs[0].path.name}, {len({_seed(p) for p in pairs})} seed(s))"
    )
    markdown = rows_to_markdown(rows, title)
    paths: dict[str, Path] = {}
    if out is not None:
        folder = Path(out)
        paths["csv"] = write_rows_csv(rows, folder / "eval.csv")
        paths["md"] = write_text(folder / "eval.md", markdown + "\n")
        if plots:
            for r in results:
                paths.update({p.stem: p for p in _plot_sequence(r, folder)})
    return EvaluationResult(rows, results, markdown, source, selected_on_test, paths)


# --------------------------------------------------------------------------- command line


def evaluate_parser() -> argparse.ArgumentParser:
    """Options of ``python -m baselines.evaluate``."""
    p = argparse.ArgumentParser(
        prog="python -m baselines.evaluate",
        description="Test loss and Delta-alpha reduction (Eq. 12) of trained baseline pairs "
        "with every reference row, per test sequence.",
    )
    p.add_argument(
        "--checkpoint-dir",
        action="append",
        default=[],
        help="a --out folder of baselines.train; repeat it for several seeds or an "
        "imu-only pair trained on the same data",
    )
    p.add_argument(
        "--predictions",
        default=None,
        help="score your own method: a folder of per-sequence prediction files "
        "(<sequence>.csv or .npz, format in baselines.scoring); needs --root",
    )
    p.add_argument(
        "--feed",
        choices=list(FEEDS),
        default="imu-only",
        help="with --predictions: the feed the predictions were made under (imu-only)",
    )
    p.add_argument("--name", default="your method", help="with --predictions: the row name")
    p.add_argument("--root", default=None, help="dataset root (default: the training root)")
    p.add_argument("--protocol", default=None, help="split preset (default: the training one)")
    p.add_argument("--checkpoint", choices=["best", "last"], default="best")
    p.add_argument(
        "--feeds",
        type=parse_feeds,
        default=FEEDS,
        help="comma-separated feeds to report (default: all each pair can run)",
    )
    p.add_argument("--out", default=None, help="output folder (default FIRST_DIR/eval)")
    p.add_argument("--sequences", default=None, help="comma-separated test sequences")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    p.add_argument("--no-plots", dest="plots", action="store_false")
    return p


def evaluate_main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m baselines.evaluate``."""
    parser = evaluate_parser()
    args = parser.parse_args(argv)
    if args.predictions is not None:
        return _score_main(args)
    if not args.checkpoint_dir:
        parser.error("give --checkpoint-dir (trained baselines) or --predictions (your own)")
    out = Path(args.out) if args.out else Path(args.checkpoint_dir[0]) / "eval"
    try:
        pairs = [
            load_pair(d, which=args.checkpoint, device=args.device) for d in args.checkpoint_dir
        ]
        data = pairs[0].run.data
        changes = {"root": args.root, "protocol": args.protocol}
        data = replace(data, **{k: v for k, v in changes.items() if v is not None})
        result = evaluate_pairs(
            pairs,
            data,
            feeds=args.feeds,
            out=out,
            plots=args.plots,
            device=args.device,
            sequences=args.sequences.split(",") if args.sequences else None,
        )
    except USER_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(result.markdown)
    print(f"wrote {', '.join(str(p) for p in result.paths.values())}")
    return 0


def _score_main(args: argparse.Namespace) -> int:
    from baselines.scoring import score_predictor

    out = Path(args.out) if args.out else Path(args.predictions) / "score"
    try:
        pairs = [
            load_pair(d, which=args.checkpoint, device=args.device) for d in args.checkpoint_dir
        ]
        root = args.root or (pairs[0].run.data.root if pairs else None)
        if root is None:
            raise EvaluationError("--predictions needs --root (the dataset the predictions are of)")
        protocol = args.protocol or (pairs[0].run.data.protocol if pairs else "paper")
        result = score_predictor(
            Path(args.predictions),
            root,
            protocol,
            feed=args.feed,
            name=args.name,
            pairs=pairs,
            out=out,
        )
    except USER_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(result.markdown)
    print(f"wrote {', '.join(str(p) for p in result.paths.values())}")
    return 0


if __name__ == "__main__":
    sys.exit(evaluate_main())
