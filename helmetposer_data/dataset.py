"""``HelmetPoserDataset``: the prepared sequences as a PyTorch dataset.

Three sample formats (every tensor is documented in ``docs/SCHEMA.md``):

- ``sample="lstm"``: histories of 32 consecutive windows, stride 16 (50 % overlap, paper
  Sec. III-C). Each step is one 0.5 s pre-integration window given as its last ``w`` IMU
  samples plus the previous window's bias; the target is each step's bias.
- ``sample="transformer"``: histories of 100 windows, no overlap.
- ``sample="window"``: one window with all its samples and its ground-truth pre-integration
  terms, in physical units, for metrics and for one's own models.

Histories never contain an invalid window (Vicon gap, solver failure): the window sequence
is cut into runs of valid windows and histories are taken inside each run. The last history
of a run ends on the run's last window, so every window of a run at least ``history`` long is
in some sample. Invalid windows are counted and reported in ``repr``.

Data loading: the arrays a sample needs are read from the HDF5 caches once, at construction,
and held in memory (about 0.15 MB per sequence for ``lstm``/``transformer``; 3 MB for
``window``). No h5py handle is kept, so the dataset pickles to DataLoader workers (fork or
spawn) and indexing costs a slice. ``benchmarks/bench_dataset.py`` measures this choice.

Example:
    >>> from helmetposer_data import HelmetPoserDataset  # doctest: +SKIP
    >>> train = HelmetPoserDataset(root, split="train")  # doctest: +SKIP
    >>> test = HelmetPoserDataset(root, split="test")  # uses train's statistics  # doctest: +SKIP
    >>> x, y = train[0]; x["imu"].shape, y.shape  # doctest: +SKIP
    (torch.Size([32, 10, 6]), torch.Size([32, 6]))
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from helmetposer_data import registry, splits
from helmetposer_data.cache import (
    DEFAULT_IMU_TOPICS,
    DEFAULT_VICON_TOPIC,
    CacheError,
    Moments,
    PreparedSequence,
    convert_bag,
    open_sequence,
    read_arrays,
    read_moments,
    stale_reason,
)
from helmetposer_data.groundtruth import GroundTruthConfig

__all__ = ["SAMPLE_DEFAULTS", "DatasetError", "HelmetPoserDataset", "NormalizationStats"]

logger = logging.getLogger(__name__)

#: sample format -> (history, stride) defaults (paper Sec. III-C).
SAMPLE_DEFAULTS: dict[str, tuple[int, int]] = {"lstm": (32, 16), "transformer": (100, 100)}
_SAMPLES = ("lstm", "transformer", "window")
#: Pre-integration terms at zero bias (Eq. 4-8) a window sample carries as ``preint_<name>``.
_PREINT_TERMS = (
    "alpha",
    "beta",
    "gamma_wxyz",
    "J_alpha_ba",
    "J_alpha_bg",
    "J_beta_ba",
    "J_beta_bg",
    "J_gamma_bg",
)
_TARGETS = {"both": slice(0, 6), "acc": slice(0, 3), "gyro": slice(3, 6)}
_LABELS = {
    "window": ("windows/biases/bias_acc", "windows/biases/bias_gyro"),
    "denoised": ("windows/bias_acc_denoised", "windows/bias_gyro_denoised"),
}
_MIN_STD = 1e-12


class DatasetError(ValueError):
    """Bad dataset arguments, or a sequence that is not available (the message says how)."""


@dataclass(frozen=True, eq=False)
class NormalizationStats:
    """Per-channel statistics used to normalise inputs: ``(x - mean) / std``.

    Channels are ``[acc_x, acc_y, acc_z, gyro_x, gyro_y, gyro_z]`` in m/s^2 and rad/s.

    Attributes:
        imu_mean: (6,) mean of the IMU samples inside valid windows.
        imu_std: (6,) their population standard deviation.
        bias_mean: (6,) mean of the label (acc bias, gyro bias) over valid windows.
        bias_std: (6,) its standard deviation.
        source: What they were computed on (IMU, label, sequence ids).
    """

    imu_mean: np.ndarray
    imu_std: np.ndarray
    bias_mean: np.ndarray
    bias_std: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        for name in ("imu_mean", "imu_std", "bias_mean", "bias_std"):
            value = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if value.shape != (6,) or not np.isfinite(value).all():
                raise DatasetError(f"NormalizationStats.{name} must be 6 finite numbers: {value}")
            if name.endswith("std"):
                value = np.where(value < _MIN_STD, 1.0, value)
            object.__setattr__(self, name, value)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, NormalizationStats):
            return NotImplemented
        names = ("imu_mean", "imu_std", "bias_mean", "bias_std")
        return all(np.array_equal(getattr(self, n), getattr(other, n)) for n in names)

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def from_moments(cls, imu: Moments, bias: Moments, source: str = "") -> NormalizationStats:
        """Statistics from combined :class:`~helmetposer_data.cache.Moments`."""
        return cls(imu.mean, imu.std, bias.mean, bias.std, source)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (lists of floats); :meth:`from_dict` inverts it."""
        return {
            "imu_mean": self.imu_mean.tolist(),
            "imu_std": self.imu_std.tolist(),
            "bias_mean": self.bias_mean.tolist(),
            "bias_std": self.bias_std.tolist(),
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> NormalizationStats:
        """Inverse of :meth:`to_dict`."""
        return cls(
            np.asarray(data["imu_mean"]),
            np.asarray(data["imu_std"]),
            np.asarray(data["bias_mean"]),
            np.asarray(data["bias_std"]),
            str(data.get("source", "")),
        )

    def normalize_imu(self, x: np.ndarray) -> np.ndarray:
        """``(x - imu_mean) / imu_std`` over the last axis (6 channels)."""
        return (x - self.imu_mean) / self.imu_std

    def normalize_bias(self, b: np.ndarray) -> np.ndarray:
        """``(b - bias_mean) / bias_std`` over the last axis (6 channels)."""
        return (b - self.bias_mean) / self.bias_std

    def denormalize_bias(self, b: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`normalize_bias`."""
        return b * self.bias_std + self.bias_mean


@dataclass(frozen=True)
class _SequenceArrays:
    """What the samples of one sequence are cut from (in memory)."""

    id: str
    imu: torch.Tensor  # (K, w, 6) float32, normalised when asked
    prev_bias: torch.Tensor  # (K, 6) float32, normalised when asked
    bias: torch.Tensor  # (K, 6) float32 physical
    target: torch.Tensor  # (K, 6 or 3) float32 physical: the chosen target channels
    window_index: torch.Tensor  # (K,) int64 0..K-1
    t: torch.Tensor  # (K,) float64 window end times
    valid: torch.Tensor  # (K,) bool
    window: dict[str, torch.Tensor] | None  # sample="window": full samples and GT terms
    bounds: list[tuple[int, int]]  # sample="window": [start, stop + 1) sample range per window


def _choice(value: str, allowed: Iterable[str], what: str) -> str:
    key = str(value).strip().lower()
    allowed = list(allowed)
    if key not in allowed:
        raise DatasetError(f"unknown {what} {value!r}; choose one of {allowed}")
    return key


def _valid_runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges of consecutive True values."""
    padded = np.concatenate([[False], valid.astype(bool), [False]])
    change = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(change[0::2].tolist(), change[1::2].tolist(), strict=True))


def _history_starts(run: tuple[int, int], history: int, stride: int) -> list[int]:
    """First windows of the histories inside one run; the last one ends on the run's end."""
    start, end = run
    if end - start < history:
        return []
    starts = list(range(start, end - history + 1, stride))
    if starts[-1] + history < end:
        starts.append(end - history)
    return starts


def _previous_valid_label(label: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Label of the latest valid window before each window (zeros when there is none)."""
    k = np.arange(label.shape[0])
    last = np.where(valid, k, -1)
    last = np.maximum.accumulate(last)
    prev_index = np.concatenate([[-1], last[:-1]])
    out = np.zeros_like(label)
    has = prev_index >= 0
    out[has] = label[prev_index[has]]
    return out


def _last_samples(samples: np.ndarray, stop: np.ndarray, w: int) -> np.ndarray:
    """(K, w, C): samples ``stop - w + 1 ... stop`` of every window."""
    idx = stop[:, None] - (w - 1) + np.arange(w)[None, :]
    return samples[idx]


class HelmetPoserDataset(Dataset):
    """The HelmetPoser sequences as LSTM / Transformer histories or single windows.

    Args:
        root: Dataset root (``ROOT/raw/A_w.bag``, ``ROOT/prepared/A_w.h5``); default
            :func:`helmetposer_data.download.default_root`.
        subjects: Subject letters to keep (``"A,B"`` or a list); None keeps all.
        motions: Motions to keep (``w``/``r``/``c`` or names).
        sequences: Sequence ids to keep (``["A_w", "D_r"]``).
        imu: ``"livox"`` or ``"vectornav"``; None: the protocol's IMU for ``split``, else Livox.
        split: ``"train"``, ``"val"``, ``"test"`` or None (the selected sequences, no protocol).
        protocol: A :mod:`helmetposer_data.splits` preset name, mapping or Protocol (default
            ``"paper"`` when ``split`` is given).
        sample: ``"lstm"``, ``"transformer"`` or ``"window"``.
        window_samples: ``w``: IMU samples per step (the last w of each window; paper: 10).
        history: Steps per sample (default 32 for lstm, 100 for transformer).
        stride: Steps between sample starts (default: half the history for lstm, 50 %
            overlap; the history for transformer, no overlap).
        target: ``"both"`` (6 channels), ``"acc"`` or ``"gyro"`` (3 channels).
        label: ``"window"`` (the paper's per-window bias, Eq. 10) or ``"denoised"`` (the
            denoised bias track).
        normalize: Normalise ``imu`` and ``prev_bias`` with the training statistics.
        stats: Use these statistics instead of computing them.
        config: Ground-truth settings (gravity, window length, scheme, ...) the prepared
            files must have been built with; files built otherwise are rebuilt. Default:
            ``GroundTruthConfig()``.
        transform: Callable applied to ``x`` (the dict) of every sample.
        target_transform: Callable applied to ``y``.
        download: Fetch missing raw bags through :func:`helmetposer_data.download.download`
            and prepare them.

    Raises:
        DatasetError: Unknown subject, motion, IMU, split, protocol or option, or a sequence
            that is neither prepared nor downloadable (the message names the command).
    """

    def __init__(
        self,
        root: str | os.PathLike[str] | None = None,
        *,
        subjects: str | Iterable[str] | None = None,
        motions: str | Iterable[str] | None = None,
        sequences: str | Iterable[str] | None = None,
        imu: str | None = None,
        split: str | None = None,
        protocol: str | splits.Protocol | Mapping[str, Any] | None = None,
        sample: str = "lstm",
        window_samples: int = 10,
        history: int | None = None,
        stride: int | None = None,
        target: str = "both",
        label: str = "window",
        normalize: bool = True,
        stats: NormalizationStats | Mapping[str, Any] | None = None,
        config: GroundTruthConfig | None = None,
        transform: Callable[[dict[str, torch.Tensor]], Any] | None = None,
        target_transform: Callable[[torch.Tensor], Any] | None = None,
        download: bool = False,
    ) -> None:
        self.root = self._resolve_root(root)
        self.sample = _choice(sample, _SAMPLES, "sample format")
        self.target = _choice(target, _TARGETS, "target")
        self.label = _choice(label, _LABELS, "label")
        self.history, self.stride = self._history_and_stride(history, stride)
        self.window_samples = self._check_positive(window_samples, "window_samples")
        self.normalize = bool(normalize)
        self.transform = transform
        self.target_transform = target_transform
        self.download = bool(download)
        self.split = None if split is None else self._parse(splits.parse_split, split)
        self.protocol = self._resolve_protocol(protocol)
        self.imu = self._resolve_imu(imu)
        self.sequence_ids = self._select(subjects, motions, sequences)
        self.config = GroundTruthConfig() if config is None else config
        if self.window_samples > self.config.window_samples + 1:
            raise DatasetError(
                f"window_samples={self.window_samples} exceeds the {self.config.window_samples + 1}"
                " samples of a pre-integration window"
            )
        self._paths = self._ensure_prepared(self.sequence_ids)
        self.stats = self._resolve_stats(stats)
        self._data = [self._load(seq_id) for seq_id in self.sequence_ids]
        self._index = self._build_index()
        if len(self._index) == 0:
            warnings.warn(
                f"HelmetPoserDataset: no {self.sample} sample of {self.history} valid windows "
                f"in {self.sequence_ids}; use a shorter history",
                stacklevel=2,
            )

    # ------------------------------------------------------------------ arguments

    @staticmethod
    def _parse(func: Callable[[Any], Any], value: Any) -> Any:
        try:
            return func(value)
        except (registry.RegistryError, splits.SplitError) as exc:
            raise DatasetError(str(exc)) from None

    @staticmethod
    def _check_positive(value: int, name: str) -> int:
        if int(value) != value or value < 1:
            raise DatasetError(f"{name} must be a positive integer, got {value!r}")
        return int(value)

    @staticmethod
    def _resolve_root(root: str | os.PathLike[str] | None) -> Path:
        if root is None:
            from helmetposer_data import download

            return Path(download.default_root()).expanduser()
        return Path(root).expanduser()

    def _history_and_stride(self, history: int | None, stride: int | None) -> tuple[int, int]:
        if self.sample == "window":
            if history is not None or stride is not None:
                raise DatasetError("history and stride apply to sample='lstm'/'transformer' only")
            return 1, 1
        default_history, default_stride = SAMPLE_DEFAULTS[self.sample]
        hist = self._check_positive(default_history if history is None else history, "history")
        if stride is None:
            stride = max(1, hist // 2) if self.sample == "lstm" else hist
            if history is None:
                stride = default_stride
        return hist, self._check_positive(stride, "stride")

    def _resolve_protocol(self, protocol: Any) -> splits.Protocol | None:
        if protocol is not None and self.split is None:
            raise DatasetError(
                f"protocol={protocol!r} given without split; pass split='train', 'val' or 'test'"
            )
        if self.split is None:
            return None
        return self._parse(splits.get_protocol, protocol)

    def _resolve_imu(self, imu: str | None) -> str:
        if imu is None:
            return self.protocol.imu_for(self.split) if self.protocol else "livox"
        return self._parse(registry.parse_imu, imu).name

    def _select(self, subjects: Any, motions: Any, sequences: Any) -> list[str]:
        try:
            chosen = [s.id for s in registry.select_sequences(subjects, motions, sequences)]
        except registry.RegistryError as exc:
            raise DatasetError(str(exc)) from None
        if self.protocol is None:
            return chosen
        in_split = [s for s in self.protocol.sequences(self.split) if s in chosen]
        if not in_split:
            raise DatasetError(
                f"split {self.split!r} of protocol {self.protocol.name!r} "
                f"({list(self.protocol.sequences(self.split))}) has no sequence among "
                f"subjects={subjects!r}, motions={motions!r}, sequences={sequences!r}"
            )
        return in_split

    # ------------------------------------------------------------------ preparation

    def _prepared_path(self, seq_id: str) -> Path:
        return self.root / "prepared" / f"{seq_id}.h5"

    def _raw_path(self, seq_id: str) -> Path:
        from helmetposer_data import download

        return Path(download.raw_bag_path(self.root, seq_id))

    def _stale(self, seq_id: str) -> str | None:
        return stale_reason(
            self._prepared_path(seq_id),
            bag_path=self._raw_path(seq_id),
            config=self.config,
            imu_topics=DEFAULT_IMU_TOPICS,
            vicon_topic=DEFAULT_VICON_TOPIC,
            calibration={},
        )

    def _ensure_prepared(self, ids: list[str]) -> dict[str, Path]:
        """Prepare (and with download=True fetch) what is missing or stale; paths by id."""
        stale = {s: r for s in ids if (r := self._stale(s)) is not None}
        missing_raw = [s for s in stale if not self._raw_path(s).is_file()]
        if missing_raw and self.download:
            from helmetposer_data import download

            try:
                download.download(self.root, missing_raw).raise_for_failures()
            except (download.DownloadError, registry.RegistryError) as exc:
                raise DatasetError(
                    f"download of {','.join(missing_raw)} into {self.root} failed: {exc}"
                ) from exc
            missing_raw = [s for s in missing_raw if not self._raw_path(s).is_file()]
        if missing_raw:
            raise DatasetError(self._missing_message(missing_raw, stale))
        for seq_id, reason in stale.items():
            logger.info("preparing %s (%s)", seq_id, reason)
            try:
                convert_bag(
                    self._raw_path(seq_id),
                    self._prepared_path(seq_id),
                    sequence_id=seq_id,
                    config=self.config,
                )
            except CacheError as exc:
                raise DatasetError(f"sequence {seq_id}: {exc}") from exc
        return {s: self._prepared_path(s) for s in ids}

    def _missing_message(self, missing: list[str], stale: Mapping[str, str]) -> str:
        names = ",".join(missing)
        stale_ones = [s for s in missing if self._prepared_path(s).exists()]
        detail = ""
        if stale_ones:
            detail = (
                f" ({', '.join(f'{s}: prepared file unusable, {stale[s]}' for s in stale_ones)})"
            )
        return (
            f"sequence(s) {names} not available under {self.root}: no raw bag in "
            f"{self.root / 'raw'} and no up-to-date prepared file in {self.root / 'prepared'}"
            f"{detail}. Get them with `python -m helmetposer_data.download --root {self.root} "
            f"--sequences {names}` (or `--from-dir DIR` to import bags you already have), or "
            "pass download=True"
        )

    # ------------------------------------------------------------------ statistics

    def _moments(self, ids: Iterable[str], imu: str) -> tuple[Moments, Moments]:
        label = f"bias_{self.label}"
        imu_m: Moments | None = None
        bias_m: Moments | None = None
        for seq_id in ids:
            moments = read_moments(self._prepared_path(seq_id), imu)
            imu_m = moments["imu"] if imu_m is None else imu_m.combine(moments["imu"])
            bias_m = moments[label] if bias_m is None else bias_m.combine(moments[label])
        if imu_m is None or bias_m is None or imu_m.count == 0 or bias_m.count == 0:
            raise DatasetError(f"no valid window in {list(ids)} ({imu}) to compute statistics")
        return imu_m, bias_m

    def _resolve_stats(self, stats: Any) -> NormalizationStats | None:
        if stats is not None:
            return (
                stats
                if isinstance(stats, NormalizationStats)
                else (NormalizationStats.from_dict(stats))
            )
        if self.split in (None, "train"):
            ids, imu = self.sequence_ids, self.imu
        else:
            ids, imu = list(self.protocol.train), self.protocol.train_imu
            if not ids:
                raise DatasetError(
                    f"protocol {self.protocol.name!r} has no training split to take normalisation"
                    " statistics from; pass stats="
                )
            try:
                self._ensure_prepared(ids)
            except DatasetError as exc:
                if not self.normalize:
                    return None
                raise DatasetError(
                    f"split {self.split!r} is normalised with the statistics of the training "
                    f"split, which is not available: {exc}. Alternatively pass "
                    "stats=<train dataset>.stats"
                ) from None
        imu_m, bias_m = self._moments(ids, imu)
        names = ",".join(ids) if len(ids) <= 6 else f"{ids[0]}..{ids[-1]}"
        where = "this dataset" if self.split is None else "training split"
        source = f"{where}: {imu}, label {self.label}, {len(ids)} sequences ({names})"
        return NormalizationStats.from_moments(imu_m, bias_m, source)

    # ------------------------------------------------------------------ loading

    def _load(self, seq_id: str) -> _SequenceArrays:
        path = self._paths[seq_id]
        names = ("acc", "gyro", "windows/stop", "windows/t1", "windows/valid", *_LABELS[self.label])
        if self.sample == "window":
            names += (
                "t",
                "windows/start",
                "windows/alpha_gt",
                "windows/beta_gt",
                "windows/gamma_gt_wxyz",
                *(f"windows/preint/{name}" for name in _PREINT_TERMS),
            )
        try:
            arrays = read_arrays(path, self.imu, names)
        except CacheError as exc:
            raise DatasetError(f"sequence {seq_id}: {exc}") from exc
        valid = arrays["windows/valid"].astype(bool)
        label = np.hstack([arrays[_LABELS[self.label][0]], arrays[_LABELS[self.label][1]]])
        prev = _previous_valid_label(label, valid)
        samples = np.hstack([arrays["acc"], arrays["gyro"]])
        imu = _last_samples(samples, arrays["windows/stop"].astype(np.int64), self.window_samples)
        if self.normalize and self.stats is not None:
            imu = self.stats.normalize_imu(imu)
            prev = self.stats.normalize_bias(prev)
        window = self._window_arrays(arrays) if self.sample == "window" else None
        bounds = []
        if window is not None:
            bounds = list(zip(window["start"].tolist(), (window["stop"] + 1).tolist(), strict=True))
        return _SequenceArrays(
            id=seq_id,
            imu=torch.from_numpy(imu.astype(np.float32)),
            prev_bias=torch.from_numpy(prev.astype(np.float32)),
            bias=torch.from_numpy(label.astype(np.float32)),
            target=torch.from_numpy(label[:, _TARGETS[self.target]].astype(np.float32)),
            window_index=torch.arange(valid.shape[0], dtype=torch.int64),
            t=torch.from_numpy(arrays["windows/t1"].astype(np.float64)),
            valid=torch.from_numpy(valid),
            window=window,
            bounds=bounds,
        )

    @staticmethod
    def _window_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
        keys = {
            "t": "t",
            "acc": "acc",
            "gyro": "gyro",
            "start": "windows/start",
            "stop": "windows/stop",
            "alpha_gt": "windows/alpha_gt",
            "beta_gt": "windows/beta_gt",
            "gamma_gt_wxyz": "windows/gamma_gt_wxyz",
            **{f"preint_{name}": f"windows/preint/{name}" for name in _PREINT_TERMS},
        }
        return {k: torch.from_numpy(np.ascontiguousarray(arrays[v])) for k, v in keys.items()}

    def _build_index(self) -> list[tuple[int, int]]:
        """``(sequence index, first window)`` of every sample."""
        rows: list[tuple[int, int]] = []
        for seq_index, data in enumerate(self._data):
            valid = data.valid.numpy()
            if self.sample == "window":
                rows += [(seq_index, int(k)) for k in np.flatnonzero(valid)]
                continue
            for run in _valid_runs(valid):
                rows += [(seq_index, k) for k in _history_starts(run, self.history, self.stride)]
        return rows

    # ------------------------------------------------------------------ access

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, index: int) -> tuple[Any, Any]:
        """Sample ``index`` as ``(x, y)`` (formats in the module docstring and docs/SCHEMA.md).

        Without transforms the tensors are views of the dataset's memory, like
        :class:`torch.utils.data.TensorDataset` (the DataLoader's collate copies them); do not
        modify them in place. Transforms receive copies.
        """
        try:
            seq_index, k = self._index[index]
        except IndexError:
            raise IndexError(f"sample {index} out of range for {len(self)} samples") from None
        data = self._data[seq_index]
        if self.sample == "window":
            x, y = self._window_sample(data, k)
        else:
            x, y = self._history_sample(data, k)
        if self.transform is not None:
            x = self.transform({key: value.clone() for key, value in x.items()})
        if self.target_transform is not None:
            y = self.target_transform(y.clone())
        return x, y

    def _history_sample(self, data: _SequenceArrays, k: int) -> tuple[dict, torch.Tensor]:
        end = k + self.history
        x = {
            "imu": data.imu[k:end],
            "prev_bias": data.prev_bias[k:end],
            "window_index": data.window_index[k:end],
            "t": data.t[k:end],
            "valid": data.valid[k:end],
        }
        return x, data.target[k:end]

    @staticmethod
    def _window_sample(data: _SequenceArrays, k: int) -> tuple[dict, torch.Tensor]:
        arrays = data.window
        assert arrays is not None
        start, end = data.bounds[k]
        x = {
            "acc": arrays["acc"][start:end],
            "gyro": arrays["gyro"][start:end],
            "t": arrays["t"][start:end],
            "alpha_gt": arrays["alpha_gt"][k],
            "beta_gt": arrays["beta_gt"][k],
            "gamma_gt_wxyz": arrays["gamma_gt_wxyz"][k],
            **{f"preint_{name}": arrays[f"preint_{name}"][k] for name in _PREINT_TERMS},
            "window_index": data.window_index[k],
        }
        return x, data.target[k]

    def locate(self, index: int) -> tuple[str, int]:
        """``(sequence id, first window index)`` of sample ``index``."""
        seq_index, k = self._index[index]
        return self._data[seq_index].id, k

    def sequence(self, seq_id: str) -> PreparedSequence:
        """The whole prepared sequence (every array of the cache, numpy).

        Raises:
            DatasetError: ``seq_id`` is not one of this dataset's sequences.
        """
        return open_sequence(self._paths[self._own_id(seq_id)], config=self.config)

    def sequence_tensors(self, seq_id: str) -> dict[str, torch.Tensor]:
        """One sequence in window order, invalid windows included, for stateful evaluation.

        Returns:
            ``imu`` (K,w,6) float32 and ``prev_bias`` (K,6) float32 (normalised like the
            samples), ``bias`` (K,6) float32 physical label (NaN possible where invalid),
            ``valid`` (K,) bool and ``t`` (K,) float64 window end times.
        """
        data = self._data[self.sequence_ids.index(self._own_id(seq_id))]
        return {
            "imu": data.imu.clone(),
            "prev_bias": data.prev_bias.clone(),
            "bias": data.bias.clone(),
            "valid": data.valid.clone(),
            "t": data.t.clone(),
        }

    def _own_id(self, seq_id: str) -> str:
        try:
            canonical = registry.parse_sequence(seq_id).id
        except registry.RegistryError as exc:
            raise DatasetError(str(exc)) from None
        if canonical not in self.sequence_ids:
            raise DatasetError(f"sequence {canonical} is not in this dataset ({self.sequence_ids})")
        return canonical

    @property
    def n_windows(self) -> int:
        """Windows of all sequences (valid and invalid)."""
        return sum(int(d.valid.numel()) for d in self._data)

    @property
    def n_invalid_windows(self) -> int:
        """Windows excluded because they are invalid (Vicon gap, solver failure)."""
        return sum(int((~d.valid).sum()) for d in self._data)

    @property
    def n_unused_windows(self) -> int:
        """Valid windows in no sample (in runs shorter than ``history``)."""
        if self.sample == "window":
            return 0
        unused = 0
        for d in self._data:
            unused += sum(e - s for s, e in _valid_runs(d.valid.numpy()) if e - s < self.history)
        return unused

    def __repr__(self) -> str:
        head = f"Dataset {type(self).__name__}"
        lines = [
            f"Number of samples: {len(self)}",
            f"Root location: {self.root}",
            f"Split: {self.split} (protocol {self.protocol.name})"
            if self.protocol
            else "Split: None (selected sequences)",
            f"IMU: {self.imu}",
            self._sample_line(),
            f"Sequences: {len(self.sequence_ids)} ({', '.join(self.sequence_ids)})",
            f"Windows: {self.n_windows - self.n_invalid_windows} valid / "
            f"{self.n_invalid_windows} invalid (excluded)"
            + (
                f", {self.n_unused_windows} valid in runs shorter than the history"
                if self.n_unused_windows
                else ""
            ),
            "Normalization: " + (self.stats.source if self.normalize and self.stats else "off"),
        ]
        if self.transform is not None:
            lines.append(f"Transform: {self.transform!r}")
        if self.target_transform is not None:
            lines.append(f"Target transform: {self.target_transform!r}")
        return "\n".join([head, *("    " + line for line in lines)])

    def _sample_line(self) -> str:
        base = f"Sample: {self.sample}, target {self.target}, label {self.label}"
        if self.sample == "window":
            return base
        return f"{base}, history {self.history}, stride {self.stride}, w {self.window_samples}"
