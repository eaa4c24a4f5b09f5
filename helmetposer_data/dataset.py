"""``HelmetPoserDataset``: the prepared sequences as a PyTorch dataset.

Three sample kinds (:class:`~helmetposer_data.config.SampleSettings`; every tensor is in
``docs/SCHEMA.md``):

- ``"lstm"``: histories of 32 consecutive windows, stride 16 (50 % overlap, paper Sec.
  III-C). Each step is one 0.5 s pre-integration window given as IMU samples (the last
  ``input_samples`` of the window by default) plus the previous window's bias label; the
  target is each step's bias.
- ``"transformer"``: histories of 100 windows, no overlap.
- ``"preintegration"``: one pre-integration window with all its samples and its
  ground-truth pre-integration terms, in physical units, for metrics and for one's own
  models (formerly ``"window"``).

Histories never contain an invalid window (Vicon gap, solver failure), and every step has a
valid previous window: the window sequence is cut into runs of valid windows, and histories
are taken inside each run starting at its **second** window. The first window of a run only
supplies the ``prev_bias`` of the second (issue 11): no step is fed a made-up previous bias
(zeros before the first window, or a label from before a gap), and none is a target without
a previous label. The last history of a run ends on the run's last window, so every window
of a run but its first is in some sample when the run has more than ``history`` windows.

The previous bias never contains the target or the future (issue 10 f). With
``label="per_window"`` a step's ``prev_bias`` is the Eq. 10 label of the window before it. With
``label="denoised_track"`` the target is the two-sided denoised track, whose value at window
``k - 1`` is a fit over labels of window ``k`` and later; ``prev_bias`` is instead the
**causal track** (:func:`helmetposer_data.causal.causal_track`): a robust exponentially
weighted mean of the Eq. 10 labels of windows ``0..k-1`` only, time constant the denoised
track's ``denoise_timescale_s``. Changing the labels of windows ``k`` and later (or the
denoised track anywhere) leaves step ``k``'s ``prev_bias`` bit for bit the same.

Frames: ``SampleSettings(frame="imu")`` (the paper) keeps each IMU's own axes;
``frame="helmet"`` rotates acc, gyro, ``prev_bias`` and the target into the helmet frame with
the sequence's calibration ``R_HI`` (``x_H = R_HI x_I``), so that Livox and VectorNav read
alike, and computes the normalisation statistics in that frame. Predictions go back to the
IMU frame with ``R_HI^T`` (:meth:`HelmetPoserDataset.to_imu_frame`).

Data loading: the arrays a sample needs are read from the prepared files once, at
construction, and held in memory (about 0.15 MB per sequence for ``lstm``/``transformer``
with the last 10 samples; 3 MB for ``preintegration``). No h5py handle is kept, so the dataset
pickles to DataLoader workers (fork or spawn) and indexing costs a slice. Preparation (and
download) is :func:`helmetposer_data.prepare.ensure_prepared`'s: the dataset reads and
(re)builds only the slot of its ground-truth ``settings``.

Example:
    >>> from helmetposer_data import HelmetPoserDataset  # doctest: +SKIP
    >>> train = HelmetPoserDataset(root, "train")  # doctest: +SKIP
    >>> test = HelmetPoserDataset(root, "test")  # uses train's statistics  # doctest: +SKIP
    >>> x, y = train[0]; x["imu"].shape, y.shape  # doctest: +SKIP
    (torch.Size([32, 10, 6]), torch.Size([32, 6]))
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import torch
from torch.utils.data import Dataset

from helmetposer_data import registry, splits
from helmetposer_data.cache import (
    CacheError,
    Moments,
    PreparedSequence,
    open_sequence,
    read_arrays,
    read_calibration,
    read_moments,
)
from helmetposer_data.causal import causal_timescale, causal_track, previous_estimates
from helmetposer_data.config import ConfigError, GroundTruthConfig, SampleSettings, sample_kind
from helmetposer_data.errors import HelmetPoserError
from helmetposer_data.layout import DatasetRoot
from helmetposer_data.prepare import PrepareError, ensure_prepared

__all__ = ["DatasetError", "HelmetPoserDataset", "NormalizationStats"]

#: Pre-integration terms at zero bias (Eq. 4-8) of a preintegration sample (``preint_<name>``).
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
#: ``SampleSettings.label`` -> the prepared file's (acc, gyro) label arrays (file names unchanged).
_LABELS = {
    "per_window": ("windows/biases/bias_acc", "windows/biases/bias_gyro"),
    "denoised_track": ("windows/bias_acc_denoised", "windows/bias_gyro_denoised"),
    "intrinsics_corrected": (
        "windows/corrected/biases/bias_acc",
        "windows/corrected/biases/bias_gyro",
    ),
}
#: ``SampleSettings.label`` -> the prepared file's label moments (file names unchanged).
_LABEL_MOMENTS = {
    "per_window": "bias_window",
    "denoised_track": "bias_denoised",
    "intrinsics_corrected": "bias_corrected",
}
#: The per-window (Eq. 10) labels: the causal previous bias of "denoised_track" is made of them.
_PER_WINDOW_LABELS = _LABELS["per_window"]
_MIN_STD = 1e-12

_ArrayT = TypeVar("_ArrayT", np.ndarray, torch.Tensor)
_Sample = tuple[dict[str, torch.Tensor], torch.Tensor]


class DatasetError(HelmetPoserError, ValueError):
    """Bad dataset arguments, or a sequence that is not available (the message says how)."""


def _like(values: np.ndarray, x: _ArrayT) -> _ArrayT:
    """``values`` as the kind of array ``x`` is (a tensor on ``x``'s device and dtype)."""
    if isinstance(x, torch.Tensor):
        return torch.as_tensor(values, dtype=x.dtype, device=x.device)
    return values


@dataclass(frozen=True, eq=False)
class NormalizationStats:
    """Per-channel statistics used to normalise inputs: ``(x - mean) / std``.

    Channels are ``[acc_x, acc_y, acc_z, gyro_x, gyro_y, gyro_z]`` in m/s^2 and rad/s, in
    the dataset's ``frame``.

    Attributes:
        imu_mean: (6,) mean of the IMU samples inside valid windows.
        imu_std: (6,) their population standard deviation.
        bias_mean: (6,) mean of the label (acc bias, gyro bias) over valid windows.
        bias_std: (6,) its standard deviation.
        source: What they were computed on (IMU, label, sequence ids).
        frame: ``"imu"`` or ``"helmet"``: the axes the statistics are in.
    """

    imu_mean: np.ndarray
    imu_std: np.ndarray
    bias_mean: np.ndarray
    bias_std: np.ndarray
    source: str = ""
    frame: str = "imu"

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
        same = all(np.array_equal(getattr(self, n), getattr(other, n)) for n in names)
        return same and self.frame == other.frame

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def from_moments(
        cls, imu: Moments, bias: Moments, source: str = "", frame: str = "imu"
    ) -> NormalizationStats:
        """Statistics from combined :class:`~helmetposer_data.cache.Moments`."""
        return cls(imu.mean, imu.std, bias.mean, bias.std, source, frame)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (lists of floats); :meth:`from_dict` inverts it."""
        return {
            "imu_mean": self.imu_mean.tolist(),
            "imu_std": self.imu_std.tolist(),
            "bias_mean": self.bias_mean.tolist(),
            "bias_std": self.bias_std.tolist(),
            "source": self.source,
            "frame": self.frame,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> NormalizationStats:
        """Inverse of :meth:`to_dict` (``frame`` defaults to ``"imu"``)."""

        def array(name: str) -> np.ndarray:
            return np.asarray(data[name], dtype=np.float64)

        return cls(
            array("imu_mean"),
            array("imu_std"),
            array("bias_mean"),
            array("bias_std"),
            str(data.get("source", "")),
            str(data.get("frame", "imu")),
        )

    def normalize_imu(self, x: _ArrayT) -> _ArrayT:
        """``(x - imu_mean) / imu_std`` over the last axis (6 channels); numpy or torch."""
        out: _ArrayT = (x - _like(self.imu_mean, x)) / _like(self.imu_std, x)
        return out

    def normalize_bias(self, b: _ArrayT, target: str = "both") -> _ArrayT:
        """``(b - bias_mean) / bias_std`` over the last axis; numpy or torch.

        Args:
            b: Bias values, last axis the channels of ``target``.
            target: ``"both"`` (6 channels), ``"acc"`` or ``"gyro"`` (3 channels).
        """
        channels = _TARGETS[target]
        out: _ArrayT = (b - _like(self.bias_mean[channels], b)) / _like(self.bias_std[channels], b)
        return out

    def denormalize_bias(self, b: _ArrayT, target: str = "both") -> _ArrayT:
        """Inverse of :meth:`normalize_bias`: physical units again."""
        channels = _TARGETS[target]
        out: _ArrayT = b * _like(self.bias_std[channels], b) + _like(self.bias_mean[channels], b)
        return out


@dataclass(frozen=True)
class _SequenceArrays:
    """What the samples of one sequence are cut from (in memory)."""

    id: str
    imu: torch.Tensor  # (K, w, 6) float32, normalised when asked, in the dataset's frame
    prev_bias: torch.Tensor  # (K, 6) float32, normalised when asked
    bias: torch.Tensor  # (K, 6) float32 physical, in the dataset's frame
    target: torch.Tensor  # (K, 6 or 3) float32 physical: the chosen target channels
    window_index: torch.Tensor  # (K,) int64 0..K-1
    t: torch.Tensor  # (K,) float64 window end times
    valid: torch.Tensor  # (K,) bool
    prev_valid: torch.Tensor  # (K,) bool: valid and the previous window valid too
    R_HI: np.ndarray
    window: dict[str, torch.Tensor] | None  # kind="preintegration": samples and GT terms
    bounds: list[tuple[int, int]]  # kind="preintegration": [start, stop + 1) per window


#: A history sample in ``__getitem__``'s table: the six history views of its sequence
#: (imu, prev_bias, window_index, t, valid, target) and its first window.
_HistoryRow = tuple[
    torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, int
]


def _history_views(
    tensors: tuple[torch.Tensor, ...], steps: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per tensor ``(K, ...)`` its view ``(K - steps + 1, steps, ...)``: row k = ``[k:k + steps]``.

    No copy (``unfold`` strides over the same memory); row ``k`` is contiguous and equal to
    the slice ``[k:k + steps]``, and costs one integer index instead of a slice.
    """
    out = []
    for x in tensors:
        if x.shape[0] < steps:  # too short for any history: no sample indexes it
            out.append(x[:0].unsqueeze(1))
        else:
            out.append(x.unfold(0, steps, 1).movedim(-1, 1))
    imu, prev_bias, window_index, t, valid, target = out
    return imu, prev_bias, window_index, t, valid, target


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


def _previous_labels(label: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Previous labels and the windows that may be sample steps.

    Returns:
        The label of the latest valid window before each window (zeros when there is none),
        and the mask of valid windows whose immediate predecessor is valid too: the only
        windows used as steps of a sample, so that their ``prev_bias`` is a real label.
    """
    k = np.arange(label.shape[0])
    last = np.maximum.accumulate(np.where(valid, k, -1))
    prev_index = np.concatenate([[-1], last[:-1]])
    prev = np.zeros_like(label)
    has = prev_index >= 0
    prev[has] = label[prev_index[has]]
    prev_valid = valid & has & (prev_index == k - 1)
    return prev, prev_valid


def _previous_bias(
    arrays: Mapping[str, np.ndarray], label: str, valid: np.ndarray, timescale_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """The ``prev_bias`` of every window (IMU frame) and the windows that may be steps.

    Labels per window (``"per_window"``, ``"intrinsics_corrected"``): the label of the latest
    valid window before each window. ``"denoised_track"``: the causal track of the Eq. 10
    labels after that window (windows
    ``0..k-1`` only; the two-sided denoised track would contain the target and the future).
    Zeros before the first valid window either way.
    """
    source = _PER_WINDOW_LABELS if label == "denoised_track" else _LABELS[label]
    labels = np.hstack([arrays[source[0]], arrays[source[1]]])
    prev, prev_valid = _previous_labels(labels, valid)
    if label == "denoised_track":
        track = causal_track(
            arrays["windows/t1"], labels, valid, timescale_s=causal_timescale(timescale_s)
        )
        causal = previous_estimates(track.estimate)
        prev = np.where(np.isfinite(causal), causal, 0.0)
    return prev, prev_valid


def _rotate_channels(x: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Rotate the acc (0:3) and gyro (3:6) channels of the last axis by ``rotation``."""
    out = np.empty_like(x)
    out[..., :3] = x[..., :3] @ rotation.T
    out[..., 3:] = x[..., 3:] @ rotation.T
    return out


def _block(rotation: np.ndarray) -> np.ndarray:
    """(6,6) block-diagonal ``diag(R, R)`` acting on [acc, gyro]."""
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = rotation
    return out


def _sample_settings(sample: SampleSettings | str) -> SampleSettings:
    if isinstance(sample, SampleSettings):
        return sample
    try:  # _sample_settings <- HelmetPoserDataset.__init__ <- the caller: stacklevel 3
        return SampleSettings(kind=sample_kind(sample, stacklevel=3))
    except ConfigError as exc:
        raise DatasetError(f"unknown sample kind {sample!r}: {exc}") from None


def _groundtruth_argument(
    groundtruth: GroundTruthConfig | None, settings: GroundTruthConfig | None
) -> GroundTruthConfig:
    """``groundtruth=``, or the deprecated ``settings=`` of earlier releases."""
    if settings is not None:
        if groundtruth is not None:
            raise DatasetError("pass groundtruth= only (settings= is its older name)")
        warnings.warn(
            "HelmetPoserDataset(settings=...) is now groundtruth=... (the ground-truth "
            "settings, beside sample= for the SampleSettings); settings= goes in the next release",
            DeprecationWarning,
            stacklevel=3,
        )
        groundtruth = settings
    return GroundTruthConfig() if groundtruth is None else groundtruth


def _check_sample(sample: SampleSettings, settings: GroundTruthConfig) -> None:
    n = settings.window_intervals
    if sample.label == "intrinsics_corrected" and not settings.corrected_labels:
        raise DatasetError(
            "label='intrinsics_corrected' reads the intrinsics-corrected labels, which only "
            "files built with GroundTruthConfig(intrinsics='estimate', corrected_labels=True) "
            "hold; pass those settings (they have their own prepared slot)"
        )
    if sample.kind == "preintegration":
        if sample.frame != "imu" or sample.input_window != "last":
            raise DatasetError(
                "frame and input_window apply to kind='lstm'/'transformer'; preintegration "
                "samples carry every sample of the window in the IMU frame, like their "
                "pre-integration terms"
            )
        return
    if sample.input_window == "last" and sample.input_samples > n + 1:
        raise DatasetError(
            f"input_samples={sample.input_samples} exceeds the {n + 1} samples of a "
            f"pre-integration window (window_intervals={n})"
        )
    if sample.input_window == "pooled" and n % sample.input_samples:
        raise DatasetError(
            f"input_window='pooled' splits the {n} samples after a window's first one into "
            f"input_samples={sample.input_samples} equal chunks: choose a divisor of {n}"
        )


def _input_samples(
    samples: np.ndarray, start: np.ndarray, stop: np.ndarray, sample: SampleSettings, n: int
) -> np.ndarray:
    """(K, w', 6) IMU input per window, as ``sample.input_window`` says."""
    w = sample.input_samples
    if sample.input_window == "last":
        return samples[stop[:, None] - (w - 1) + np.arange(w)[None, :]]
    if np.any(stop - start != n):
        raise DatasetError(f"input_window={sample.input_window!r} needs windows of {n} intervals")
    if sample.input_window == "all":
        return samples[start[:, None] + np.arange(n + 1)[None, :]]
    # pooled: the n samples after the boundary sample (shared with the previous window), so
    # every sample of the stream belongs to one window, averaged over w equal chunks
    chunks = samples[start[:, None] + 1 + np.arange(n)[None, :]]
    return np.asarray(chunks.reshape(len(start), w, n // w, samples.shape[1]).mean(axis=2))


class HelmetPoserDataset(Dataset[tuple[object, object]]):
    """The HelmetPoser sequences as LSTM / Transformer histories or single windows.

    Args:
        root: Dataset root (a path or a :class:`~helmetposer_data.layout.DatasetRoot`);
            None: :func:`helmetposer_data.layout.default_root`.
        split: ``"train"``, ``"val"``, ``"test"`` or None (the selected sequences, no protocol).
        protocol: A :mod:`helmetposer_data.splits` preset name, mapping or Protocol (default
            ``"paper"`` when ``split`` is given).
        imu: ``"livox"`` or ``"vectornav"``; None: the protocol's IMU for ``split``, else Livox.
        subjects: Subject letters to keep (``"A,B"`` or a list); None keeps all.
        motions: Motions to keep (``w``/``r``/``c`` or names).
        sequences: Sequence ids to keep (``["A_w", "D_r"]``).
        sample: :class:`~helmetposer_data.config.SampleSettings`, or its kind (``"lstm"``,
            ``"transformer"``, ``"preintegration"``) with the paper's other settings.
        groundtruth: Ground-truth settings (gravity, window length, ...) of the prepared
            files: the dataset reads and builds only their slot. Default
            ``GroundTruthConfig()``.
        settings: The older name of ``groundtruth`` (kept for one release, warns).
        stats: Use these statistics instead of computing them (same ``frame``).
        transform: Callable applied to ``x`` (the dict) of every sample.
        target_transform: Callable applied to ``y``.
        download: Fetch missing raw bags (:func:`helmetposer_data.download.download`) and
            prepare them.

    Raises:
        DatasetError: Unknown subject, motion, IMU, split, protocol or option, or a sequence
            that is neither prepared nor downloadable (the message names the command).
    """

    def __init__(
        self,
        root: str | os.PathLike[str] | DatasetRoot | None = None,
        split: str | None = None,
        *,
        protocol: str | splits.Protocol | Mapping[str, object] | None = None,
        imu: str | None = None,
        subjects: str | Iterable[str] | None = None,
        motions: str | Iterable[str] | None = None,
        sequences: str | Iterable[str] | None = None,
        sample: SampleSettings | str = "lstm",
        groundtruth: GroundTruthConfig | None = None,
        stats: NormalizationStats | Mapping[str, object] | None = None,
        transform: Callable[[dict[str, torch.Tensor]], object] | None = None,
        target_transform: Callable[[torch.Tensor], object] | None = None,
        download: bool = False,
        settings: GroundTruthConfig | None = None,
    ) -> None:
        self.root = root if isinstance(root, DatasetRoot) else DatasetRoot(root)
        self.sample = _sample_settings(sample)
        self.groundtruth = _groundtruth_argument(groundtruth, settings)
        _check_sample(self.sample, self.groundtruth)
        self._transform, self._target_transform = transform, target_transform
        self._plain = transform is None and target_transform is None
        self.download = bool(download)
        self.split = None if split is None else self._parse_split(split)
        self.protocol = self._resolve_protocol(protocol)
        self.imu = self._resolve_imu(imu)
        self.sequence_ids = self._select(subjects, motions, sequences)
        self._paths = self._prepared(self.sequence_ids)
        self.stats = self._resolve_stats(stats)
        self._data = [self._load(seq_id) for seq_id in self.sequence_ids]
        self._index = self._build_index()
        self._samples = self._sample_table()
        if len(self._index) == 0:
            warnings.warn(
                f"HelmetPoserDataset: no {self.sample.kind} sample: no run of "
                f"{self._history + 1} valid windows ({self._history} steps and the window "
                f"before them) in {self.sequence_ids}; use a shorter history",
                stacklevel=2,
            )

    # ------------------------------------------------------------------ arguments

    @property
    def transform(self) -> Callable[[dict[str, torch.Tensor]], object] | None:
        """Callable applied to ``x`` of every sample (settable, as in torchvision)."""
        return self._transform

    @transform.setter
    def transform(self, value: Callable[[dict[str, torch.Tensor]], object] | None) -> None:
        self._transform = value
        self._plain = value is None and self._target_transform is None

    @property
    def target_transform(self) -> Callable[[torch.Tensor], object] | None:
        """Callable applied to ``y`` of every sample (settable)."""
        return self._target_transform

    @target_transform.setter
    def target_transform(self, value: Callable[[torch.Tensor], object] | None) -> None:
        self._target_transform = value
        self._plain = self._transform is None and value is None

    @property
    def settings(self) -> GroundTruthConfig:
        """The older name of :attr:`groundtruth` (kept for one release)."""
        return self.groundtruth

    @property
    def _history(self) -> int:
        return self.sample.resolved_history

    @staticmethod
    def _parse_split(split: str) -> str:
        return splits.parse_split(split)

    def _resolve_protocol(
        self, protocol: str | splits.Protocol | Mapping[str, object] | None
    ) -> splits.Protocol | None:
        if protocol is not None and self.split is None:
            raise DatasetError(
                f"protocol={protocol!r} given without split; pass split='train', 'val' or 'test'"
            )
        if self.split is None:
            return None
        return splits.get_protocol(protocol)  # type: ignore[arg-type]

    def _resolve_imu(self, imu: str | None) -> str:
        if imu is None:
            if self.protocol is not None and self.split is not None:
                return self.protocol.imu_for(self.split)
            return registry.DEFAULT_IMU
        return registry.parse_imu(imu).name

    def _select(
        self,
        subjects: str | Iterable[str] | None,
        motions: str | Iterable[str] | None,
        sequences: str | Iterable[str] | None,
    ) -> list[str]:
        chosen = [s.id for s in registry.select_sequences(subjects, motions, sequences)]
        if self.protocol is None or self.split is None:
            return chosen
        in_split = [s for s in self.protocol.sequences(self.split) if s in chosen]
        if not in_split:
            raise DatasetError(
                f"split {self.split!r} of protocol {self.protocol.name!r} "
                f"({list(self.protocol.sequences(self.split))}) has no sequence among "
                f"subjects={subjects!r}, motions={motions!r}, sequences={sequences!r}"
            )
        return in_split

    def _prepared(self, ids: list[str]) -> dict[str, Path]:
        return dict(ensure_prepared(self.root, ids, self.groundtruth, download=self.download))

    # ------------------------------------------------------------------ statistics

    def _file_moments(self, path: Path, imu: str) -> tuple[Moments, Moments]:
        moments = read_moments(path, imu)
        imu_m, bias_m = moments["imu"], moments[_LABEL_MOMENTS[self.sample.label]]
        if self.sample.frame == "helmet":
            rotation = _block(read_calibration(path, imu).R_HI)
            imu_m, bias_m = imu_m.rotated(rotation), bias_m.rotated(rotation)
        return imu_m, bias_m

    def _moments(self, paths: Mapping[str, Path], imu: str) -> tuple[Moments, Moments]:
        imu_m: Moments | None = None
        bias_m: Moments | None = None
        for path in paths.values():
            file_imu, file_bias = self._file_moments(path, imu)
            imu_m = file_imu if imu_m is None else imu_m.combine(file_imu)
            bias_m = file_bias if bias_m is None else bias_m.combine(file_bias)
        if imu_m is None or bias_m is None or imu_m.count == 0 or bias_m.count == 0:
            raise DatasetError(f"no valid window in {list(paths)} ({imu}) to compute statistics")
        return imu_m, bias_m

    def _given_stats(self, stats: NormalizationStats | Mapping[str, object]) -> NormalizationStats:
        given = (
            stats if isinstance(stats, NormalizationStats) else NormalizationStats.from_dict(stats)
        )
        if given.frame != self.sample.frame:
            raise DatasetError(
                f"stats are in the {given.frame!r} frame but this dataset's samples are in the "
                f"{self.sample.frame!r} frame; compute them with the same SampleSettings.frame"
            )
        return given

    def _training_paths(self) -> tuple[dict[str, Path], str] | None:
        """Prepared files and IMU the statistics come from (None: unavailable, not needed)."""
        if self.split in (None, "train") or self.protocol is None:
            return dict(self._paths), self.imu
        ids = list(self.protocol.train)
        if not ids:
            raise DatasetError(
                f"protocol {self.protocol.name!r} has no training split to take normalisation "
                "statistics from; pass stats="
            )
        try:
            return self._prepared(ids), self.protocol.train_imu
        except (PrepareError, registry.RegistryError) as exc:
            if not self.sample.normalize:
                return None
            raise DatasetError(
                f"split {self.split!r} is normalised with the statistics of the training "
                f"split, which is not available: {exc}. Alternatively pass "
                "stats=<train dataset>.stats"
            ) from exc

    def _resolve_stats(
        self, stats: NormalizationStats | Mapping[str, object] | None
    ) -> NormalizationStats | None:
        if stats is not None:
            return self._given_stats(stats)
        found = self._training_paths()
        if found is None:
            return None
        paths, imu = found
        imu_m, bias_m = self._moments(paths, imu)
        ids = list(paths)
        names = ",".join(ids) if len(ids) <= 6 else f"{ids[0]}..{ids[-1]}"
        where = "this dataset" if self.split in (None, "train") else "training split"
        source = (
            f"{where}: {imu}, label {self.sample.label}, {self.sample.frame} frame, "
            f"{len(ids)} sequences ({names})"
        )
        return NormalizationStats.from_moments(imu_m, bias_m, source, self.sample.frame)

    # ------------------------------------------------------------------ loading

    def _array_names(self) -> tuple[str, ...]:
        names: tuple[str, ...] = (
            "acc",
            "gyro",
            "windows/start",
            "windows/stop",
            "windows/t1",
            "windows/valid",
            "calibration/R_HI",
            *_LABELS[self.sample.label],
        )
        if self.sample.label == "denoised_track":  # its prev_bias is made of the Eq. 10 labels
            names += _PER_WINDOW_LABELS
        if self.sample.kind == "preintegration":
            names += (
                "t",
                "windows/alpha_gt",
                "windows/beta_gt",
                "windows/gamma_gt_wxyz",
                *(f"windows/preint/{name}" for name in _PREINT_TERMS),
            )
        return names

    def _load(self, seq_id: str) -> _SequenceArrays:
        try:
            arrays = read_arrays(self._paths[seq_id], self.imu, self._array_names())
        except CacheError as exc:
            raise DatasetError(f"sequence {seq_id}: {exc}") from exc
        valid = arrays["windows/valid"].astype(bool)
        names = _LABELS[self.sample.label]
        label = np.hstack([arrays[names[0]], arrays[names[1]]])
        samples = np.hstack([arrays["acc"], arrays["gyro"]])
        rotation = np.asarray(arrays["calibration/R_HI"], dtype=np.float64)
        prev, prev_valid = _previous_bias(
            arrays, self.sample.label, valid, self.groundtruth.denoise_timescale_s
        )
        if self.sample.frame == "helmet":
            label, samples = _rotate_channels(label, rotation), _rotate_channels(samples, rotation)
            prev = _rotate_channels(prev, rotation)
        start = arrays["windows/start"].astype(np.int64)
        stop = arrays["windows/stop"].astype(np.int64)
        imu = _input_samples(samples, start, stop, self.sample, self.groundtruth.window_intervals)
        if self.sample.normalize and self.stats is not None:
            imu, prev = self.stats.normalize_imu(imu), self.stats.normalize_bias(prev)
        window = self._window_arrays(arrays) if self.sample.kind == "preintegration" else None
        bounds = list(zip(start.tolist(), (stop + 1).tolist(), strict=True)) if window else []
        return _SequenceArrays(
            id=seq_id,
            imu=torch.from_numpy(imu.astype(np.float32)),
            prev_bias=torch.from_numpy(prev.astype(np.float32)),
            bias=torch.from_numpy(label.astype(np.float32)),
            target=torch.from_numpy(label[:, _TARGETS[self.sample.target]].astype(np.float32)),
            window_index=torch.arange(valid.shape[0], dtype=torch.int64),
            t=torch.from_numpy(arrays["windows/t1"].astype(np.float64)),
            valid=torch.from_numpy(valid),
            prev_valid=torch.from_numpy(prev_valid),
            R_HI=rotation,
            window=window,
            bounds=bounds,
        )

    @staticmethod
    def _window_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
        keys = {
            "t": "t",
            "acc": "acc",
            "gyro": "gyro",
            "alpha_gt": "windows/alpha_gt",
            "beta_gt": "windows/beta_gt",
            "gamma_gt_wxyz": "windows/gamma_gt_wxyz",
            **{f"preint_{name}": f"windows/preint/{name}" for name in _PREINT_TERMS},
        }
        return {k: torch.from_numpy(np.ascontiguousarray(arrays[v])) for k, v in keys.items()}

    def _build_index(self) -> list[tuple[int, int]]:
        """``(sequence index, first window)`` of every sample."""
        rows: list[tuple[int, int]] = []
        history, stride = self.sample.resolved_history, self.sample.resolved_stride
        for seq_index, data in enumerate(self._data):
            if self.sample.kind == "preintegration":
                rows += [(seq_index, int(k)) for k in np.flatnonzero(data.valid.numpy())]
                continue
            for run in _valid_runs(data.prev_valid.numpy()):
                rows += [(seq_index, k) for k in _history_starts(run, history, stride)]
        return rows

    def _sample_table(self) -> list[_HistoryRow | Callable[[], _Sample]]:
        """What ``__getitem__`` indexes, resolved once, so that it stays a few lookups.

        Per history sample: its sequence's history views (:func:`_history_views`) and its
        first window, so that a sample is one integer index per field, like in-memory
        tensors. Per preintegration sample: a bound call.
        """
        if self.sample.kind == "preintegration":
            return [
                functools.partial(self._window_sample, self._data[s], k) for s, k in self._index
            ]
        steps = self._history
        views = [
            _history_views((d.imu, d.prev_bias, d.window_index, d.t, d.valid, d.target), steps)
            for d in self._data
        ]
        return [(*views[s], k) for s, k in self._index]

    # ------------------------------------------------------------------ access

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, index: int) -> tuple[object, object]:
        """Sample ``index`` as ``(x, y)`` (formats in the module docstring and docs/SCHEMA.md).

        Without transforms the tensors are views of the dataset's memory, like
        :class:`torch.utils.data.TensorDataset` (the DataLoader's collate copies them); do not
        modify them in place. Transforms receive copies.
        """
        try:
            sample = self._samples[index]
        except IndexError:
            raise IndexError(f"sample {index} out of range for {len(self)} samples") from None
        if callable(sample):
            x, y = sample()
        else:  # a history: one index per field (this is the data loader's hot path)
            imu, prev_bias, window_index, t, valid, target, k = sample
            x = {
                "imu": imu[k],
                "prev_bias": prev_bias[k],
                "window_index": window_index[k],
                "t": t[k],
                "valid": valid[k],
            }
            y = target[k]
        if self._plain:
            return x, y
        x_out: object = x
        y_out: object = y
        if self.transform is not None:
            x_out = self.transform({key: value.clone() for key, value in x.items()})
        if self.target_transform is not None:
            y_out = self.target_transform(y.clone())
        return x_out, y_out

    @staticmethod
    def _window_sample(
        data: _SequenceArrays, k: int
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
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
        """The whole prepared sequence (every array of the file, numpy, IMU frame).

        Raises:
            DatasetError: ``seq_id`` is not one of this dataset's sequences.
        """
        return open_sequence(self._paths[self._own_id(seq_id)], settings=self.groundtruth)

    def sequence_tensors(self, seq_id: str) -> dict[str, torch.Tensor]:
        """One sequence in window order, invalid windows included, for stateful evaluation.

        Returns:
            ``imu`` (K,w,6) float32 and ``prev_bias`` (K,6) float32 (normalised like the
            samples; ``prev_bias`` is the latest valid label before each window, or with
            ``label="denoised_track"`` the causal track after it, zeros before the first),
            ``bias`` (K,6) float32 physical label in the dataset's frame (NaN possible where
            invalid), ``valid`` (K,) bool, ``prev_valid`` (K,) bool (valid
            with a valid previous window: the windows samples use as steps), ``t`` (K,)
            float64 window end times, ``R_HI`` (3,3) float64 the calibration rotation.
        """
        data = self._data[self.sequence_ids.index(self._own_id(seq_id))]
        return {
            "imu": data.imu.clone(),
            "prev_bias": data.prev_bias.clone(),
            "bias": data.bias.clone(),
            "valid": data.valid.clone(),
            "prev_valid": data.prev_valid.clone(),
            "t": data.t.clone(),
            "R_HI": torch.from_numpy(data.R_HI.copy()),
        }

    def to_imu_frame(self, seq_id: str, values: _ArrayT) -> _ArrayT:
        """Bias values (last axis 6 or 3 channels) of ``seq_id`` back in its IMU's frame.

        In the ``helmet`` frame: ``b_I = R_HI^T b_H`` per 3-channel block; in the ``imu``
        frame the values are returned unchanged.
        """
        if self.sample.frame == "imu":
            return values
        rotation = self._data[self.sequence_ids.index(self._own_id(seq_id))].R_HI
        back = _like(rotation, values)
        if values.shape[-1] == 3:
            rotated: _ArrayT = values @ back
            return rotated
        if values.shape[-1] != 6:
            raise DatasetError(f"expected 3 or 6 channels, got shape {tuple(values.shape)}")
        parts = (values[..., :3] @ back, values[..., 3:] @ back)
        if isinstance(values, torch.Tensor):
            return torch.cat(parts, dim=-1)
        return np.concatenate(parts, axis=-1)

    def _own_id(self, seq_id: str) -> str:
        canonical = registry.parse_sequence(seq_id).id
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
        """Valid windows that are a step of no sample.

        The first window of every run (it only supplies the second's ``prev_bias``) and the
        windows of runs too short for a history.
        """
        if self.sample.kind == "preintegration":
            return 0
        used = [np.zeros(d.valid.numel(), bool) for d in self._data]
        for seq_index, k in self._index:
            used[seq_index][k : k + self._history] = True
        return sum(int((d.valid.numpy() & ~u).sum()) for d, u in zip(self._data, used, strict=True))

    def __repr__(self) -> str:
        head = f"Dataset {type(self).__name__}"
        split = (
            f"Split: {self.split} (protocol {self.protocol.name})"
            if self.protocol
            else "Split: None (selected sequences)"
        )
        unused = self.n_unused_windows
        lines = [
            f"Number of samples: {len(self)}",
            f"Root location: {self.root.path}",
            split,
            f"IMU: {self.imu}",
            self._sample_line(),
            f"Ground truth: {self.groundtruth.describe()} (slot {self.groundtruth.fingerprint()})",
            f"Sequences: {len(self.sequence_ids)} ({', '.join(self.sequence_ids)})",
            f"Windows: {self.n_windows - self.n_invalid_windows} valid / "
            f"{self.n_invalid_windows} invalid (excluded)"
            + (f", {unused} valid in no sample (first of a run, or short runs)" if unused else ""),
            "Normalization: "
            + (self.stats.source if self.sample.normalize and self.stats else "off"),
        ]
        if self.transform is not None:
            lines.append(f"Transform: {self.transform!r}")
        if self.target_transform is not None:
            lines.append(f"Target transform: {self.target_transform!r}")
        return "\n".join([head, *("    " + line for line in lines)])

    def _sample_line(self) -> str:
        s = self.sample
        base = f"Sample: {s.kind}, target {s.target}, label {s.label}"
        if s.kind == "preintegration":
            return base
        w = self.groundtruth.window_intervals + 1 if s.input_window == "all" else s.input_samples
        return (
            f"{base}, history {s.resolved_history}, stride {s.resolved_stride}, input "
            f"{s.input_window} {w} samples, {s.frame} frame"
        )
