"""Checkpoints of a baseline pair (accelerometer and gyroscope networks).

A checkpoint holds only tensors and primitives, so it loads with
``torch.load(path, weights_only=True)`` (no pickled code runs). It is written to a temporary
name and renamed, so a crash never leaves a partial file. Layout (a dict):

- ``format`` (``"helmetposer-baselines"``), ``version`` (int)
- ``train_config`` / ``model_config`` / ``data_config``: dicts of primitives
- ``stats``: the training split's ``NormalizationStats.to_dict()`` (lists of floats)
- ``models``: ``{"acc": state_dict, "gyro": state_dict}``
- ``epoch``: epochs completed; ``history``: per-epoch loss rows; ``best``: per target
  ``{"epoch", "val_loss"}``
- ``optimizers``, ``rng`` (only in ``last.pt``, for resuming)
- ``data``: ``{"source": "synthetic twin" | "real HelmetPoser", "sequences": {split: [...]}}``
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from baselines.data import TARGETS, BiasScaler, DataConfig
from baselines.models import ModelConfig, build_model

__all__ = [
    "BEST_NAME",
    "FORMAT",
    "LAST_NAME",
    "VERSION",
    "BaselinePair",
    "CheckpointError",
    "load_checkpoint",
    "load_pair",
    "save_checkpoint",
    "to_primitive",
]

FORMAT = "helmetposer-baselines"
VERSION = 1
LAST_NAME = "last.pt"
BEST_NAME = "best.pt"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable or from an incompatible run."""


def to_primitive(value: Any) -> Any:
    """Turn numpy arrays/scalars, tuples and paths into lists, floats, ints and strings."""
    if isinstance(value, dict):
        return {str(k): to_primitive(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_primitive(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(handle)
    try:
        torch.save({"format": FORMAT, "version": VERSION, **payload}, tmp_name)
        os.chmod(tmp_name, 0o644)  # mkstemp creates 0600; checkpoints are shared results
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True`` and check its format.

    Raises:
        CheckpointError: The file is missing, not a baselines checkpoint, or of a newer version.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(
            f"no checkpoint at {path}; train first with `python -m baselines.train --out "
            f"{path.parent}`"
        )
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:
        raise CheckpointError(
            f"{path} could not be loaded with weights_only=True ({exc}); it is damaged or not "
            "a baselines checkpoint: retrain or delete it"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a helmetposer baselines checkpoint")
    if int(payload.get("version", 0)) > VERSION:
        raise CheckpointError(
            f"{path} has checkpoint version {payload['version']}, newer than this code's "
            f"{VERSION}: update the package"
        )
    return payload


@dataclass
class BaselinePair:
    """The two trained networks of one run, ready for inference.

    Attributes:
        models: ``{"acc": net, "gyro": net}`` in eval mode on ``device``.
        model_config: Architecture shared by both networks.
        data_config: The data the run trained on.
        scaler: Bias standardization of the training split.
        stats: The training split's normalization stats (a dict as saved).
        train_config: The run's training options (a dict).
        checkpoint: The payload it came from (without the tensors of ``models``).
        path: The checkpoint file.
    """

    models: dict[str, nn.Module]
    model_config: ModelConfig
    data_config: DataConfig
    scaler: BiasScaler
    stats: dict[str, Any]
    train_config: dict[str, Any]
    checkpoint: dict[str, Any]
    path: Path


def load_pair(
    checkpoint_dir: str | Path, which: str = "best", device: str | torch.device = "cpu"
) -> BaselinePair:
    """Rebuild both networks of a training run from ``checkpoint_dir/{best,last}.pt``.

    Args:
        checkpoint_dir: The ``--out`` folder of ``python -m baselines.train``.
        which: ``"best"`` (lowest validation loss per network) or ``"last"``.
        device: Where to put the networks.

    Raises:
        CheckpointError: The checkpoint is missing or does not match its own configuration.
    """
    if which not in ("best", "last"):
        raise CheckpointError(f"checkpoint {which!r} is unknown; use 'best' or 'last'")
    path = Path(checkpoint_dir) / (BEST_NAME if which == "best" else LAST_NAME)
    payload = load_checkpoint(path)
    model_config = ModelConfig.from_dict(payload["model_config"])
    models: dict[str, nn.Module] = {}
    for target in TARGETS:
        net = build_model(model_config)
        try:
            net.load_state_dict(payload["models"][target])
        except (KeyError, RuntimeError) as exc:
            raise CheckpointError(
                f"{path}: the {target} network's weights do not match its model_config ({exc})"
            ) from exc
        models[target] = net.to(device).eval()
    stats = payload["stats"]
    return BaselinePair(
        models=models,
        model_config=model_config,
        data_config=DataConfig.from_dict(payload["data_config"]),
        scaler=BiasScaler(stats["bias_mean"], stats["bias_std"]),
        stats=stats,
        train_config=payload["train_config"],
        checkpoint={k: v for k, v in payload.items() if k not in ("models", "optimizers")},
        path=path,
    )
