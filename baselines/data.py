"""Glue between :class:`helmetposer_data.dataset.HelmetPoserDataset` and the baselines.

The dataset delivers, per history sample, the normalized IMU windows ``x["imu"] (T, w, 6)``,
the normalized previous bias ``x["prev_bias"] (T, 6)`` and the bias label ``y (T, 6)`` in
physical units (acc m/s^2, gyro rad/s). The baselines train one network per sensor
(``"acc"``: components 0-2, ``"gyro"``: components 3-5) on targets standardized with the
training split's bias statistics; :class:`BiasScaler` does that standardization.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "REAL_LABEL",
    "SYNTHETIC_LABEL",
    "TARGETS",
    "TARGET_SLICES",
    "BaselineDataError",
    "BiasScaler",
    "DataConfig",
    "available_sequences",
    "data_source",
    "open_split",
    "restrict_protocol",
    "split_imu",
    "user_errors",
]

#: The two networks and the bias components each predicts.
TARGETS: tuple[str, str] = ("acc", "gyro")
TARGET_SLICES: dict[str, slice] = {"acc": slice(0, 3), "gyro": slice(3, 6)}

SYNTHETIC_LABEL = "synthetic twin"
REAL_LABEL = "real HelmetPoser"

Split = Literal["train", "val", "test"]


class BaselineDataError(ValueError):
    """The dataset cannot feed the baselines as configured (missing split, bad stats...)."""


@dataclass(frozen=True)
class DataConfig:
    """Which data a baseline trains or evaluates on.

    Attributes:
        root: Dataset root (``ROOT/prepared/*.h5``, ``ROOT/raw/*.bag``).
        protocol: Split preset or spec understood by ``helmetposer_data.splits``.
        imu: IMU of every split (``livox`` or ``vectornav``); ``None`` = the protocol's IMU
            of each split (Livox for the paper presets). A protocol whose splits use different
            IMUs (``cross_imu``) always decides itself; ``imu`` must then be its training IMU.
        sample: ``"lstm"`` or ``"transformer"`` history layout.
        window: ``w``, IMU samples per step.
        history: Steps per training sample (LSTM 32, Transformer 100 in the paper).
        stride: Steps between consecutive training samples; ``None`` = the dataset's default
            (history/2 for the LSTM, history for the Transformer).
        label: ``"window"`` (the paper's per-window ground truth) or ``"denoised"``.
    """

    root: str
    protocol: str = "paper"
    imu: str | None = None
    sample: Literal["lstm", "transformer"] = "lstm"
    window: int = 10
    history: int = 32
    stride: int | None = None
    label: Literal["window", "denoised"] = "window"

    def to_dict(self) -> dict[str, Any]:
        """Primitives only."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DataConfig:
        """Rebuild from :meth:`to_dict` output, ignoring unknown keys."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def open_split(config: DataConfig, split: Split, stats: Any = None) -> Any:
    """Open one split of the configured protocol as a ``HelmetPoserDataset``.

    Args:
        config: The data configuration.
        split: ``"train"``, ``"val"`` or ``"test"``.
        stats: Normalization statistics to use (those of the training split); ``None`` lets
            the dataset compute them from the protocol's training split.

    Returns:
        The dataset, or ``None`` when the protocol's split holds no sequence.
    """
    from helmetposer_data.dataset import HelmetPoserDataset

    imu = split_imu(config, split)
    if split != "train" and not _protocol(config).sequences(split):
        return None
    return HelmetPoserDataset(
        config.root,
        imu=imu,
        split=split,
        protocol=config.protocol,
        sample=config.sample,
        window_samples=config.window,
        history=config.history,
        stride=config.stride,
        target="both",
        label=config.label,
        normalize=True,
        stats=stats,
    )


def _protocol(config: DataConfig) -> Any:
    from helmetposer_data import splits

    try:
        return splits.get_protocol(config.protocol)
    except splits.SplitError as exc:
        raise BaselineDataError(str(exc)) from None


def split_imu(config: DataConfig, split: Split) -> str:
    """The IMU that ``split`` reads under ``config`` (see :attr:`DataConfig.imu`).

    Raises:
        BaselineDataError: ``config.imu`` contradicts a protocol that switches IMUs.
    """
    from helmetposer_data import registry

    protocol = _protocol(config)
    wanted = None if config.imu is None else registry.parse_imu(config.imu).name
    imus = {protocol.imu_for(s) for s in ("train", "val", "test")}
    if len(imus) == 1:
        return wanted or protocol.imu_for(split)
    if wanted is not None and wanted != protocol.train_imu:
        raise BaselineDataError(
            f"protocol {protocol.name!r} trains on {protocol.train_imu} and tests on "
            f"{protocol.test_imu}, but --imu {wanted} was given; drop --imu or use "
            f"--imu {protocol.train_imu}"
        )
    return protocol.imu_for(split)


def user_errors() -> tuple[type[Exception], ...]:
    """Exceptions that mean bad input or missing data: the CLIs print them, no traceback."""
    from helmetposer_data.cache import CacheError
    from helmetposer_data.dataset import DatasetError
    from helmetposer_data.registry import RegistryError
    from helmetposer_data.splits import SplitError

    return (BaselineDataError, DatasetError, SplitError, RegistryError, CacheError)


def available_sequences(root: str | Path) -> list[str]:
    """Registry ids (registry order) with a raw bag or a prepared file under ``root``."""
    from helmetposer_data import registry

    root = Path(root).expanduser()
    return [
        seq_id
        for seq_id in registry.SEQUENCES
        if (root / "raw" / f"{seq_id}.bag").is_file()
        or (root / "prepared" / f"{seq_id}.h5").is_file()
    ]


def restrict_protocol(spec: str, available: list[str]) -> str:
    """The protocol ``spec`` limited to the ``available`` sequences, as a list spec string.

    Lets the presets run on a partial dataset (a small synthetic twin, a partial download):
    each split keeps only its sequences that exist; the IMUs of the splits are kept.

    Raises:
        BaselineDataError: The training or test split would be empty.
    """
    from helmetposer_data import splits

    try:
        protocol = splits.get_protocol(spec)
    except splits.SplitError as exc:
        raise BaselineDataError(str(exc)) from None
    have = set(available)
    kept = {name: [s for s in protocol.sequences(name) if s in have] for name in splits.SPLITS}
    for name in ("train", "test"):
        if not kept[name]:
            raise BaselineDataError(
                f"protocol {protocol.name!r}: none of its {name} sequences "
                f"{list(protocol.sequences(name))} is available (have {sorted(have)}); "
                "download or generate them first"
            )
    parts = [f"name={protocol.name}"]
    parts += [f"{name}={','.join(kept[name])}" for name in splits.SPLITS if kept[name]]
    parts += [f"{name}_imu={protocol.imu_for(name)}" for name in splits.SPLITS]
    return ";".join(parts)


class BiasScaler:
    """Standardizes bias labels with the training split's bias mean and std (per component).

    Args:
        bias_mean: ``(6,)`` mean of [acc bias, gyro bias] over the training windows.
        bias_std: ``(6,)`` standard deviation, same layout.
    """

    def __init__(self, bias_mean: Any, bias_std: Any) -> None:
        mean = torch.as_tensor(np.asarray(bias_mean, dtype=np.float64), dtype=torch.float32)
        std = torch.as_tensor(np.asarray(bias_std, dtype=np.float64), dtype=torch.float32)
        if mean.shape != (6,) or std.shape != (6,):
            raise BaselineDataError(
                f"bias stats must have 6 components (acc xyz, gyro xyz); got mean "
                f"{tuple(mean.shape)} and std {tuple(std.shape)}"
            )
        if not torch.all(torch.isfinite(std)) or torch.any(std <= 0):
            raise BaselineDataError(
                f"bias std {std.tolist()} has a zero or non-finite component; the training split "
                "is too small or constant: add sequences to it"
            )
        self.mean = mean
        self.std = std

    @classmethod
    def from_stats(cls, stats: Any) -> BiasScaler:
        """Build from a ``NormalizationStats`` (``bias_mean``, ``bias_std``)."""
        return cls(stats.bias_mean, stats.bias_std)

    def normalize(self, bias: Tensor, target: str) -> Tensor:
        """Physical ``(..., 3)`` bias of ``target`` to standardized units."""
        sl = TARGET_SLICES[target]
        return (bias - self.mean[sl].to(bias.device)) / self.std[sl].to(bias.device)

    def denormalize(self, bias: Tensor, target: str) -> Tensor:
        """Standardized ``(..., 3)`` bias of ``target`` back to physical units."""
        sl = TARGET_SLICES[target]
        return bias * self.std[sl].to(bias.device) + self.mean[sl].to(bias.device)


def data_source(root: str | Path) -> str:
    """Say whether ``root`` holds the synthetic twin or the real recordings.

    A prepared file whose source bag has a ``<id>.truth.npz`` beside it (written by
    :mod:`helmetposer_data.synthetic`), or such a truth file in ``ROOT/raw``, marks the
    synthetic twin; anything else counts as real data.

    Returns:
        :data:`SYNTHETIC_LABEL` or :data:`REAL_LABEL`.
    """
    root = Path(root).expanduser()
    for prepared in sorted((root / "prepared").glob("*.h5")):
        bag = _source_bag(prepared)
        if bag is not None and _truth_beside(bag).is_file():
            return SYNTHETIC_LABEL
    if any((root / "raw").glob("*.truth.npz")):
        return SYNTHETIC_LABEL
    return REAL_LABEL


def _truth_beside(bag: Path) -> Path:
    return bag.with_name(f"{bag.stem}.truth.npz")


def _source_bag(prepared: Path) -> Path | None:
    import h5py

    try:
        with h5py.File(prepared, "r") as handle:
            value = handle.attrs.get("source_bag_path")
    except OSError:
        return None
    if isinstance(value, bytes):
        value = value.decode()
    return Path(str(value)) if value else None
