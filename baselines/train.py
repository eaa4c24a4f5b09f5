"""Train a baseline pair: one network for the accelerometer bias, one for the gyroscope bias.

Both networks see the same batches; each has its own optimizer and its own MSE loss (Eq. 11,
``mean_k ||b_k - b_hat_k||^2`` over the 3 components), computed on bias targets standardized
with the training split's bias mean and std: the reported losses are dimensionless (squared
standard deviations, summed over x, y, z).

Usage::

    python -m baselines.train --root ~/helmetposer --model lstm --imu livox --protocol paper \
        --window 10 --history 32 --epochs 200 --batch-size 32 --lr 1e-3 --seed 0 --out runs/lstm

Multi-process (DistributedDataParallel; gloo on CPU, NCCL on CUDA)::

    torchrun --nproc-per-node 2 -m baselines.train --root R --model lstm --out runs/ddp

Outputs in ``--out``: ``last.pt`` (resume point), ``best.pt`` (each network at its lowest
validation loss), ``losses.csv`` and, when matplotlib is installed, ``losses.png``.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import random
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from baselines.checkpoints import (
    BEST_NAME,
    LAST_NAME,
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
    to_primitive,
)
from baselines.data import (
    TARGET_SLICES,
    TARGETS,
    BiasScaler,
    DataConfig,
    data_source,
    open_split,
    user_errors,
)
from baselines.files import write_csv
from baselines.models import ModelConfig, build_model

__all__ = [
    "LOSS_UNIT",
    "QUICK_OVERRIDES",
    "TrainConfig",
    "TrainResult",
    "bias_loss",
    "build_parser",
    "config_from_args",
    "main",
    "seed_everything",
    "train",
    "train_step",
]

#: What the reported losses are.
LOSS_UNIT = (
    "Eq. 11 MSE, mean over steps of the squared error norm over x,y,z, on bias targets "
    "standardized with the training split's bias mean/std (dimensionless)"
)

#: Default history per model (paper: LSTM 32 steps with 50% overlap, Transformer 100).
DEFAULT_HISTORY = {"lstm": 32, "transformer": 100}

#: What ``--quick`` changes unless the option is given explicitly: a tiny model, few steps.
QUICK_OVERRIDES: dict[str, Any] = {
    "epochs": 2,
    "batch_size": 16,
    "hidden_size": 32,
    "d_model": 32,
    "nhead": 4,
    "dim_feedforward": 64,
    "max_steps_per_epoch": 25,
}

LOSS_COLUMNS = (
    "epoch",
    "train_loss_acc",
    "train_loss_gyro",
    "val_loss_acc",
    "val_loss_gyro",
    "lr",
    "epoch_seconds",
)


class TrainError(RuntimeError):
    """Training cannot start or continue as configured."""


@dataclass
class TrainConfig:
    """All options of one training run (stored in the checkpoints).

    Attributes:
        root: Dataset root.
        out: Output folder for checkpoints and loss curves.
        model: ``"lstm"`` or ``"transformer"``.
        imu: IMU of every split; ``None`` = the protocol's (Livox for the paper presets).
        protocol: Split preset (``helmetposer_data.splits``).
        window: ``w``, IMU samples per step.
        history: Steps per sample; ``None`` = paper default (LSTM 32, Transformer 100).
        stride: Steps between samples; ``None`` = dataset default.
        label: ``"window"`` (paper) or ``"denoised"`` bias labels.
        epochs: Total epochs (a resumed run continues up to this number).
        batch_size: Samples per batch (per process under DDP).
        lr: Adam learning rate.
        weight_decay: Adam weight decay.
        grad_clip: Max gradient norm per network; ``0`` disables clipping.
        seed: Seed for torch, numpy, python and the data order.
        device: ``"cpu"``, ``"cuda"`` or ``"auto"``.
        num_workers: DataLoader workers.
        threads: torch CPU threads for this run (``None``: torch's default); restored after.
        max_steps_per_epoch: Stop an epoch after this many batches (``None``: all).
        resume: Continue from ``out/last.pt`` when it exists.
        progress: Show tqdm progress bars.
        hidden_size: LSTM hidden size.
        num_layers: LSTM layers.
        d_model: Transformer width.
        nhead: Transformer heads.
        num_encoder_layers: Transformer encoder layers.
        num_decoder_layers: Transformer decoder layers.
        dim_feedforward: Transformer feed-forward width.
        dropout: Dropout (LSTM between layers; Transformer everywhere).
        causal_encoder: Transformer predicts from IMU windows up to the current step only.
        residual: Networks predict the change from the previous bias (not in the paper).
        quick: ``--quick`` was given (already applied to the fields above).
    """

    root: str
    out: str
    model: str = "lstm"
    imu: str | None = None
    protocol: str = "paper"
    window: int = 10
    history: int | None = None
    stride: int | None = None
    label: str = "window"
    epochs: int = 200
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    seed: int = 0
    device: str = "cpu"
    num_workers: int = 0
    threads: int | None = None
    max_steps_per_epoch: int | None = None
    resume: bool = False
    progress: bool = True
    hidden_size: int = 256
    num_layers: int = 2
    d_model: int = 512
    nhead: int = 8
    num_encoder_layers: int = 2
    num_decoder_layers: int = 2
    dim_feedforward: int = 2048
    dropout: float | None = None
    causal_encoder: bool = True
    residual: bool = False
    quick: bool = False

    def resolved_history(self) -> int:
        """The history length in steps (paper default per model when not set)."""
        return self.history if self.history is not None else DEFAULT_HISTORY[self.model]

    def model_config(self) -> ModelConfig:
        """The architecture both networks use."""
        dropout = self.dropout
        return ModelConfig(
            kind=self.model,  # type: ignore[arg-type]
            window=self.window,
            out_dim=3,
            hidden_size=self.hidden_size,
            num_layers=self.num_layers,
            lstm_dropout=0.0 if dropout is None else dropout,
            d_model=self.d_model,
            nhead=self.nhead,
            num_encoder_layers=self.num_encoder_layers,
            num_decoder_layers=self.num_decoder_layers,
            dim_feedforward=self.dim_feedforward,
            transformer_dropout=0.1 if dropout is None else dropout,
            max_len=max(1024, self.resolved_history()),
            residual=self.residual,
            causal_encoder=self.causal_encoder,
        )

    def data_config(self) -> DataConfig:
        """The data both networks train on."""
        return DataConfig(
            root=str(self.root),
            protocol=self.protocol,
            imu=self.imu,
            sample=self.model,  # type: ignore[arg-type]
            window=self.window,
            history=self.resolved_history(),
            stride=self.stride,
            label=self.label,  # type: ignore[arg-type]
        )

    def to_dict(self) -> dict[str, Any]:
        """Primitives only."""
        return to_primitive(asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Rebuild from :meth:`to_dict` output, ignoring unknown keys."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


@dataclass
class TrainResult:
    """What a run produced.

    Attributes:
        out: The output folder.
        last: ``last.pt``.
        best: ``best.pt``.
        history: One dict per epoch (columns of ``losses.csv``).
        best_epochs: Per target, the epoch of the lowest validation loss.
        best_val_loss: Per target, that loss.
        seconds: Wall time of the run.
    """

    out: Path
    last: Path
    best: Path
    history: list[dict[str, float]]
    best_epochs: dict[str, int]
    best_val_loss: dict[str, float]
    seconds: float = 0.0


def bias_loss(pred: Tensor, target: Tensor) -> Tensor:
    """Eq. 11: the mean over steps of ``||b - b_hat||^2`` (summed over the components)."""
    return (pred - target).pow(2).sum(dim=-1).mean()


def seed_everything(seed: int) -> torch.Generator:
    """Seed python, numpy and torch; return the generator that orders the training data."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    generator = torch.Generator()
    generator.manual_seed(seed)
    return generator


def _seed_worker(worker_id: int) -> None:
    # torch seeds each worker from the loader generator; numpy and python follow it.
    worker_seed = torch.initial_seed() % 2**32
    np.random.seed(worker_seed)
    random.seed(worker_seed)


@dataclass
class _Dist:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def _init_distributed(device_kind: str) -> _Dist:
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return _Dist()
    import torch.distributed as dist

    backend = "nccl" if device_kind == "cuda" else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    info = _Dist(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))
    if device_kind == "cpu":
        # The processes share the machine's cores; oversubscribing them is slower.
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // world_size))
    return info


def _resolve_device(name: str, dist_info: _Dist) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise TrainError("--device cuda was given but torch sees no CUDA device; use cpu")
        torch.cuda.set_device(dist_info.local_rank)
        return torch.device("cuda", dist_info.local_rank)
    if name != "cpu":
        raise TrainError(f"--device {name!r} is unknown; use cpu, cuda or auto")
    return torch.device("cpu")


def _make_loader(
    dataset: Dataset,
    config: TrainConfig,
    *,
    shuffle: bool,
    generator: torch.Generator | None,
    dist_info: _Dist,
    device: torch.device,
) -> DataLoader:
    sampler = None
    if shuffle and dist_info.enabled:
        from torch.utils.data.distributed import DistributedSampler

        sampler = DistributedSampler(
            dataset,
            num_replicas=dist_info.world_size,
            rank=dist_info.rank,
            shuffle=True,
            seed=config.seed,
        )
    return DataLoader(
        dataset,
        batch_size=config.batch_size,
        shuffle=shuffle and sampler is None,
        sampler=sampler,
        generator=generator if sampler is None else None,
        num_workers=config.num_workers,
        worker_init_fn=_seed_worker if config.num_workers else None,
        pin_memory=device.type == "cuda",
        drop_last=False,
    )


def _unwrap(net: nn.Module) -> nn.Module:
    return net.module if hasattr(net, "module") else net


def _batch_inputs(
    batch: tuple[dict[str, Tensor], Tensor], scaler: BiasScaler, device: torch.device
) -> tuple[Tensor, Tensor, Tensor]:
    x, y = batch
    imu = x["imu"].to(device, non_blocking=True)
    prev_bias = x["prev_bias"].to(device, non_blocking=True)
    bias = y.to(device, non_blocking=True)
    target = torch.cat([scaler.normalize(bias[..., TARGET_SLICES[t]], t) for t in TARGETS], -1)
    return imu, prev_bias, target


def train_step(
    nets: dict[str, nn.Module],
    optimizers: dict[str, torch.optim.Optimizer],
    batch: tuple[dict[str, Tensor], Tensor],
    scaler: BiasScaler,
    device: torch.device,
    grad_clip: float = 1.0,
) -> tuple[dict[str, Tensor], int]:
    """One optimization step of both networks on one batch of dataset samples.

    Args:
        nets: ``{"acc": net, "gyro": net}`` in train mode.
        optimizers: One optimizer per network.
        batch: ``(x, y)`` as collated from ``HelmetPoserDataset`` samples.
        scaler: The training split's bias standardization.
        device: Where the networks are.
        grad_clip: Max gradient norm per network; ``0`` disables clipping.

    Returns:
        The detached Eq. 11 loss per network and the number of steps (``B * T``) it averages.
    """
    imu, prev_bias, target = _batch_inputs(batch, scaler, device)
    losses = {}
    for t in TARGETS:
        sl = TARGET_SLICES[t]
        losses[t] = bias_loss(nets[t](imu, prev_bias[..., sl]), target[..., sl])
    for opt in optimizers.values():
        opt.zero_grad(set_to_none=True)
    # The graphs are disjoint: each network's gradient comes from its own loss only.
    sum(losses.values()).backward()
    for t in TARGETS:
        if grad_clip > 0:
            nn.utils.clip_grad_norm_(nets[t].parameters(), grad_clip)
        optimizers[t].step()
    return {t: v.detach() for t, v in losses.items()}, target.shape[0] * target.shape[1]


def _train_epoch(
    nets: dict[str, nn.Module],
    optimizers: dict[str, torch.optim.Optimizer],
    loader: DataLoader,
    scaler: BiasScaler,
    config: TrainConfig,
    device: torch.device,
    progress: Any,
) -> dict[str, float]:
    for net in nets.values():
        net.train()
    sums = {t: torch.zeros((), dtype=torch.float64, device=device) for t in TARGETS}
    steps = torch.zeros((), dtype=torch.float64, device=device)
    for i, batch in enumerate(loader):
        if config.max_steps_per_epoch is not None and i >= config.max_steps_per_epoch:
            break
        losses, n_steps = train_step(nets, optimizers, batch, scaler, device, config.grad_clip)
        for t in TARGETS:
            sums[t] += losses[t].double() * n_steps
        steps += n_steps
        progress.update(1)
        if not progress.disable:  # .item() synchronizes a GPU: only when it is shown
            progress.set_postfix({t: f"{losses[t].item():.4f}" for t in TARGETS}, refresh=False)
    return _reduce_means(sums, steps)


def _reduce_means(sums: dict[str, Tensor], steps: Tensor) -> dict[str, float]:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        packed = torch.stack([*sums.values(), steps])
        dist.all_reduce(packed)
        sums = dict(zip(sums, packed[:-1], strict=True))
        steps = packed[-1]
    if steps.item() == 0:
        return {t: math.nan for t in sums}
    return {t: (s / steps).item() for t, s in sums.items()}


@torch.no_grad()
def validation_loss(
    nets: dict[str, nn.Module], loader: Iterable, scaler: BiasScaler, device: torch.device
) -> dict[str, float]:
    """Eq. 11 loss of each network over a loader (every step weighted equally)."""
    for net in nets.values():
        net.eval()
    sums = dict.fromkeys(TARGETS, 0.0)
    steps = 0
    for batch in loader:
        imu, prev_bias, target = _batch_inputs(batch, scaler, device)
        for t in TARGETS:
            sl = TARGET_SLICES[t]
            pred = _unwrap(nets[t])(imu, prev_bias[..., sl])
            sums[t] += (pred - target[..., sl]).pow(2).sum(-1).double().sum().item()
        steps += target.shape[0] * target.shape[1]
    return {t: sums[t] / steps if steps else math.nan for t in TARGETS}


def _rng_state(generator: torch.Generator) -> dict[str, Any]:
    np_state = np.random.get_state()
    state: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "loader": generator.get_state(),
        "numpy": {
            "keys": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "python": to_primitive(random.getstate()),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _restore_rng(state: dict[str, Any], generator: torch.Generator) -> None:
    torch.set_rng_state(state["torch"])
    generator.set_state(state["loader"])
    npy = state["numpy"]
    np.random.set_state(
        (
            "MT19937",
            npy["keys"].numpy().astype(np.uint32),
            npy["pos"],
            npy["has_gauss"],
            npy["cached_gaussian"],
        )
    )
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


_ARCH_KEYS = (
    "model",
    "window",
    "hidden_size",
    "num_layers",
    "d_model",
    "nhead",
    "num_encoder_layers",
    "num_decoder_layers",
    "dim_feedforward",
    "causal_encoder",
    "residual",
)


def _check_resumable(saved: dict[str, Any], config: TrainConfig, path: Path) -> None:
    mismatched = [k for k in (*_ARCH_KEYS, "history") if saved.get(k) != getattr(config, k)]
    if mismatched:
        details = ", ".join(f"{k}: {saved.get(k)!r} -> {getattr(config, k)!r}" for k in mismatched)
        raise TrainError(
            f"cannot resume from {path}: the architecture/data options changed ({details}); "
            "use the original options or a new --out folder"
        )


def _write_losses_csv(path: Path, history: Sequence[dict[str, float]]) -> None:
    write_csv(path, history, LOSS_COLUMNS)


def _sequence_lists(datasets: dict[str, Any]) -> dict[str, list[str]]:
    return {name: list(getattr(ds, "sequence_ids", [])) for name, ds in datasets.items() if ds}


def _open_training_data(config: TrainConfig) -> tuple[Any, Any, BiasScaler, dict[str, Any]]:
    data_config = config.data_config()
    train_set = open_split(data_config, "train")
    if len(train_set) == 0:
        raise TrainError(
            f"the training split of protocol {config.protocol!r} under {config.root} has no "
            f"history of {data_config.history} steps; use shorter --history or more sequences"
        )
    stats = train_set.stats
    val_set = open_split(data_config, "val", stats=stats)
    if val_set is not None and len(val_set) == 0:
        val_set = None
    return train_set, val_set, BiasScaler.from_stats(stats), to_primitive(stats.to_dict())


def train(config: TrainConfig) -> TrainResult:
    """Train both networks; write checkpoints and loss curves to ``config.out``.

    Under ``torchrun`` (``WORLD_SIZE`` > 1) each process trains on its share of every epoch
    (DistributedSampler) with DistributedDataParallel; rank 0 alone writes files. Without a
    validation split (or one with no history), the best checkpoint follows the training loss.

    Raises:
        TrainError: Bad options, an empty training split, or a checkpoint that does not match.
    """
    started = time.perf_counter()
    if config.model not in DEFAULT_HISTORY:
        raise TrainError(f"--model {config.model!r} is unknown; use lstm or transformer")
    dist_info = _init_distributed("cuda" if config.device == "cuda" else "cpu")
    previous_threads = torch.get_num_threads()
    if config.threads:
        torch.set_num_threads(config.threads)
    try:
        return _train(config, dist_info, started)
    finally:
        torch.set_num_threads(previous_threads)
        if dist_info.enabled:
            import torch.distributed as dist

            dist.destroy_process_group()


def _train(config: TrainConfig, dist_info: _Dist, started: float) -> TrainResult:
    device = _resolve_device(config.device, dist_info)
    out = Path(config.out).expanduser()
    last_path, best_path = out / LAST_NAME, out / BEST_NAME
    generator = seed_everything(config.seed)

    train_set, val_set, scaler, stats = _open_training_data(config)
    model_config = config.model_config()
    nets: dict[str, nn.Module] = {}
    for t in TARGETS:
        torch.manual_seed(config.seed + TARGETS.index(t))
        nets[t] = build_model(model_config).to(device)
    torch.manual_seed(config.seed)
    optimizers = {
        t: torch.optim.Adam(nets[t].parameters(), lr=config.lr, weight_decay=config.weight_decay)
        for t in TARGETS
    }

    history: list[dict[str, float]] = []
    best = {t: {"epoch": -1, "val_loss": math.inf} for t in TARGETS}
    best_states: dict[str, dict[str, Tensor]] = {}
    start_epoch = 0
    if config.resume and last_path.is_file():
        saved = load_checkpoint(last_path, map_location=device)
        _check_resumable(saved["train_config"], config, last_path)
        for t in TARGETS:
            nets[t].load_state_dict(saved["models"][t])
            optimizers[t].load_state_dict(saved["optimizers"][t])
        _restore_rng(saved["rng"], generator)
        history = list(saved["history"])
        best = {t: dict(saved["best"][t]) for t in TARGETS}
        start_epoch = int(saved["epoch"])
        if best_path.is_file():
            best_states = load_checkpoint(best_path, map_location=device)["models"]
    elif config.resume and dist_info.is_main and config.progress:
        print(f"no {last_path} to resume from; starting a new run", file=sys.stderr)

    if dist_info.enabled:
        from torch.nn.parallel import DistributedDataParallel

        ids = [device.index] if device.type == "cuda" else None
        nets = {t: DistributedDataParallel(n, device_ids=ids) for t, n in nets.items()}

    train_loader = _make_loader(
        train_set, config, shuffle=True, generator=generator, dist_info=dist_info, device=device
    )
    val_loader = (
        _make_loader(
            val_set, config, shuffle=False, generator=None, dist_info=dist_info, device=device
        )
        if val_set is not None
        else None
    )
    base_payload = {
        "train_config": config.to_dict(),
        "model_config": model_config.to_dict(),
        "data_config": config.data_config().to_dict(),
        "stats": stats,
        "loss_unit": LOSS_UNIT,
        "data": {
            "source": data_source(config.root),
            "sequences": _sequence_lists({"train": train_set, "val": val_set}),
        },
    }
    show = config.progress and dist_info.is_main
    steps_per_epoch = len(train_loader)
    if config.max_steps_per_epoch is not None:
        steps_per_epoch = min(steps_per_epoch, config.max_steps_per_epoch)
    epoch_bar = tqdm(
        range(start_epoch, config.epochs),
        initial=start_epoch,
        total=config.epochs,
        desc=f"{config.model} epochs",
        disable=not show,
    )
    for epoch in epoch_bar:
        epoch_started = time.perf_counter()
        sampler = train_loader.sampler
        if hasattr(sampler, "set_epoch"):
            sampler.set_epoch(epoch)
        with tqdm(
            total=steps_per_epoch,
            desc=f"epoch {epoch + 1}",
            leave=False,
            disable=None if show else True,  # None: only on a terminal (logs get the epoch bar)
        ) as bar:
            train_losses = _train_epoch(nets, optimizers, train_loader, scaler, config, device, bar)
        val_losses = (
            validation_loss(nets, val_loader, scaler, device)
            if val_loader is not None
            else dict(train_losses)
        )
        row = {
            "epoch": epoch + 1,
            **{f"train_loss_{t}": train_losses[t] for t in TARGETS},
            **{f"val_loss_{t}": val_losses[t] for t in TARGETS},
            "lr": optimizers[TARGETS[0]].param_groups[0]["lr"],
            "epoch_seconds": time.perf_counter() - epoch_started,
        }
        history.append(row)
        improved = False
        for t in TARGETS:
            if val_losses[t] < best[t]["val_loss"] or best[t]["epoch"] < 0:
                best[t] = {"epoch": epoch + 1, "val_loss": float(val_losses[t])}
                best_states[t] = copy.deepcopy(_unwrap(nets[t]).state_dict())
                improved = True
        epoch_bar.set_postfix({f"val_{t}": f"{val_losses[t]:.4f}" for t in TARGETS})
        if dist_info.is_main:
            common = {**base_payload, "epoch": epoch + 1, "history": history, "best": best}
            if improved:
                save_checkpoint(best_path, {**common, "models": best_states})
            save_checkpoint(
                last_path,
                {
                    **common,
                    "models": {t: _unwrap(nets[t]).state_dict() for t in TARGETS},
                    "optimizers": {t: optimizers[t].state_dict() for t in TARGETS},
                    "rng": _rng_state(generator),
                },
            )
            out.mkdir(parents=True, exist_ok=True)
            _write_losses_csv(out / "losses.csv", history)
    epoch_bar.close()
    if dist_info.is_main and history:
        from baselines.plots import plot_losses

        plot_losses(history, out / "losses.png", title=f"{config.model} ({train_set.imu})")
    if dist_info.enabled:
        import torch.distributed as dist

        dist.barrier()
    return TrainResult(
        out=out,
        last=last_path,
        best=best_path,
        history=history,
        best_epochs={t: int(best[t]["epoch"]) for t in TARGETS},
        best_val_loss={t: float(best[t]["val_loss"]) for t in TARGETS},
        seconds=time.perf_counter() - started,
    )


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``python -m baselines.train``."""
    p = argparse.ArgumentParser(
        prog="python -m baselines.train",
        description="Train the LSTM or Transformer IMU-bias baselines (acc and gyro networks). "
        f"Losses: {LOSS_UNIT}.",
    )
    p.add_argument("--root", required=True, help="dataset root (prepared/*.h5, raw/*.bag)")
    p.add_argument("--out", required=True, help="output folder for checkpoints and losses")
    p.add_argument("--model", choices=["lstm", "transformer"], default="lstm")
    p.add_argument(
        "--imu", default=None, help="livox or vectornav (default: the protocol's, livox for paper)"
    )
    p.add_argument(
        "--protocol",
        default="paper",
        help="split preset: paper, cross_motion:w, cross_imu, loso:X, ...",
    )
    p.add_argument("--window", type=int, default=10, help="w: IMU samples per step (10)")
    p.add_argument(
        "--history",
        type=int,
        default=None,
        help="steps per sample (default: lstm 32, transformer 100)",
    )
    p.add_argument(
        "--stride",
        type=int,
        default=None,
        help="steps between samples (default: lstm history/2, transformer history)",
    )
    p.add_argument("--label", choices=["window", "denoised"], default="window")
    p.add_argument("--epochs", type=int, default=None, help="total epochs (default 200)")
    p.add_argument("--batch-size", type=int, default=None, help="per process (default 32)")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=0.0)
    p.add_argument("--grad-clip", type=float, default=1.0, help="max grad norm; 0 disables")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", choices=["cpu", "cuda", "auto"], default="cpu")
    p.add_argument("--num-workers", type=int, default=0)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--max-steps-per-epoch", type=int, default=None)
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--hidden-size", type=int, default=None, help="LSTM hidden size (256)")
    p.add_argument("--num-layers", type=int, default=2, help="LSTM layers (2)")
    p.add_argument("--d-model", type=int, default=None, help="Transformer width (512)")
    p.add_argument("--nhead", type=int, default=None, help="Transformer heads (8)")
    p.add_argument("--num-encoder-layers", type=int, default=2)
    p.add_argument("--num-decoder-layers", type=int, default=2)
    p.add_argument("--dim-feedforward", type=int, default=None, help="Transformer FF (2048)")
    p.add_argument(
        "--dropout", type=float, default=None, help="dropout (default: LSTM 0, Transformer 0.1)"
    )
    p.add_argument(
        "--non-causal-encoder",
        dest="causal_encoder",
        action="store_false",
        help="let the Transformer attend to future IMU windows of the history",
    )
    p.add_argument(
        "--residual",
        action="store_true",
        help="predict the change from the previous bias (not in the paper)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="a small run: " + ", ".join(f"{k}={v}" for k, v in QUICK_OVERRIDES.items()),
    )
    return p


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """Turn parsed options into a :class:`TrainConfig` (``--quick`` fills unset options)."""
    values = vars(args).copy()
    defaults = {f.name: f.default for f in fields(TrainConfig) if f.name not in ("root", "out")}
    for key in list(values):
        if values[key] is None and key in QUICK_OVERRIDES and args.quick:
            values[key] = QUICK_OVERRIDES[key]
        if values[key] is None:
            values[key] = defaults.get(key)
    return TrainConfig.from_dict(values)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m baselines.train``."""
    args = build_parser().parse_args(argv)
    config = config_from_args(args)
    try:
        result = train(config)
    except (TrainError, CheckpointError, *user_errors()) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if int(os.environ.get("RANK", "0")) == 0:
        summary = ", ".join(
            f"{t}: best val {result.best_val_loss[t]:.4f} at epoch {result.best_epochs[t]}"
            for t in TARGETS
        )
        print(f"trained {config.model} in {result.seconds:.1f} s -> {result.out} ({summary})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
