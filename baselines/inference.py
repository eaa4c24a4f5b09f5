"""Run a trained baseline pair over whole sequences (stateful, in window order).

Two modes:

- ``"teacher"`` (the paper's set-up): the previous-bias input of window ``k`` is the
  ground-truth label of the previous valid window (``sequence_tensors()["prev_bias"]``). The
  sequence is cut at invalid windows into runs of valid windows, as the training histories
  are; each run starts from a fresh state.
- ``"autoregressive"``: the previous-bias input is the network's own prediction for window
  ``k - 1``. Only the very first input is ground truth: the label of the sequence's first
  valid window (an initial bias is assumed known, as after a static initialization). No
  label is needed after that, so the chain runs through invalid windows (Vicon gaps do not
  affect the IMU); it is only cut where the IMU input itself is not finite, and the last
  prediction carries over the cut.

The LSTM carries its state across a whole run. The Transformer sees a run in consecutive
blocks of ``history`` steps (the layout it was trained on); in autoregressive mode it
encodes each block once and decodes it one step at a time. Invalid windows come out as NaN
in both modes (they have no label to score against).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Literal

import numpy as np
import torch
from torch import Tensor, nn

from baselines.data import TARGET_SLICES, TARGETS, BiasScaler
from baselines.models import LSTMBiasNet, TransformerBiasNet

__all__ = ["MODES", "limited_threads", "predict_sequence", "valid_segments"]

Mode = Literal["teacher", "autoregressive"]
MODES: tuple[str, str] = ("teacher", "autoregressive")


def valid_segments(valid: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ``[start, stop)`` ranges of consecutive ``True`` entries of ``valid``."""
    valid = np.asarray(valid, bool)
    edges = np.diff(np.concatenate([[False], valid, [False]]).astype(np.int8))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


@contextmanager
def limited_threads(n_threads: int) -> Iterator[None]:
    """Run torch CPU ops with at most ``n_threads`` intra-op threads, then restore.

    Step-by-step inference is a long chain of tiny ops: more threads only add
    synchronization (10x slower per step on a loaded 2-core machine, measured).
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(max(1, min(previous, n_threads)))
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@torch.no_grad()
def _lstm_teacher(net: LSTMBiasNet, imu: Tensor, prev: Tensor) -> Tensor:
    return net.forward_stateful(imu[None], prev[None])[0][0]


@torch.no_grad()
def _lstm_autoregressive(net: LSTMBiasNet, imu: Tensor, first_prev: Tensor) -> Tensor:
    state = None
    step_prev = first_prev[None, None]
    outputs = []
    for k in range(imu.shape[0]):
        pred, state = net.forward_stateful(imu[None, k : k + 1], step_prev, state)
        outputs.append(pred[0])
        step_prev = pred
    return torch.cat(outputs, dim=0)


@torch.no_grad()
def _transformer_teacher(
    net: TransformerBiasNet, imu: Tensor, prev: Tensor, history: int
) -> Tensor:
    blocks = [
        net(imu[s : s + history][None], prev[s : s + history][None])[0]
        for s in range(0, imu.shape[0], history)
    ]
    return torch.cat(blocks, dim=0)


@torch.no_grad()
def _transformer_autoregressive(
    net: TransformerBiasNet, imu: Tensor, first_prev: Tensor, history: int
) -> Tensor:
    outputs = []
    carried = first_prev[None, None]
    for start in range(0, imu.shape[0], history):
        block_imu = imu[start : start + history][None]
        memory = net.encode(block_imu)
        block_prev = carried
        for _ in range(block_imu.shape[1]):
            pred = net.decode(memory, block_prev)[:, -1:]
            block_prev = torch.cat([block_prev, pred], dim=1)
        outputs.append(block_prev[0, 1:])
        carried = block_prev[:, -1:]
    return torch.cat(outputs, dim=0)


def _first_label(tensors: Mapping[str, Tensor], valid: np.ndarray) -> Tensor:
    index = np.flatnonzero(valid)
    if not len(index):
        return torch.zeros(6)
    return torch.as_tensor(tensors["bias"], dtype=torch.float32)[int(index[0])]


def predict_sequence(
    models: Mapping[str, nn.Module],
    tensors: Mapping[str, Tensor],
    scaler: BiasScaler,
    *,
    mode: Mode = "teacher",
    history: int = 100,
    device: str | torch.device = "cpu",
    n_threads: int = 1,
) -> dict[str, np.ndarray]:
    """Predict the per-window biases of one whole sequence.

    Args:
        models: ``{"acc": net, "gyro": net}`` (``LSTMBiasNet`` or ``TransformerBiasNet``).
        tensors: ``HelmetPoserDataset.sequence_tensors(seq)``: ``imu (K, w, 6)`` and
            ``prev_bias (K, 6)`` normalized, ``bias (K, 6)`` physical, ``valid (K,)``.
        scaler: The training split's bias standardization.
        mode: ``"teacher"`` or ``"autoregressive"`` (see the module docstring).
        history: Transformer block length (its training history).
        device: Where to run.
        n_threads: CPU threads for inference (see :func:`limited_threads`).

    Returns:
        ``{"acc": (K,3), "gyro": (K,3)}`` in physical units (m/s^2, rad/s); invalid windows
        are NaN.
    """
    if mode not in MODES:
        raise ValueError(f"inference mode {mode!r} is unknown; use 'teacher' or 'autoregressive'")
    imu_all = torch.as_tensor(tensors["imu"], dtype=torch.float32).to(device)
    prev_all = torch.as_tensor(tensors["prev_bias"], dtype=torch.float32).to(device)
    valid = np.asarray(torch.as_tensor(tensors["valid"]).cpu().numpy(), bool)
    finite = torch.isfinite(imu_all).flatten(1).all(dim=1).cpu().numpy()
    first = _first_label(tensors, valid).to(device)
    out: dict[str, np.ndarray] = {}
    with limited_threads(n_threads):
        for target in TARGETS:
            net = models[target].to(device).eval()
            sl = TARGET_SLICES[target]
            if mode == "teacher":
                pred = _teacher(net, imu_all, prev_all[:, sl], valid, history)
            else:
                first_prev = scaler.normalize(first[sl], target)
                pred = _autoregressive(net, imu_all, first_prev, finite, history)
            physical = scaler.denormalize(pred, target).double().cpu().numpy()
            physical[~valid] = np.nan
            out[target] = physical
    return out


def _teacher(net: nn.Module, imu: Tensor, prev: Tensor, valid: np.ndarray,
             history: int) -> Tensor:  # fmt: skip
    pred = torch.full((imu.shape[0], prev.shape[1]), float("nan"), device=imu.device)
    for start, stop in valid_segments(valid):
        if isinstance(net, LSTMBiasNet):
            pred[start:stop] = _lstm_teacher(net, imu[start:stop], prev[start:stop])
        elif isinstance(net, TransformerBiasNet):
            pred[start:stop] = _transformer_teacher(net, imu[start:stop], prev[start:stop], history)
        else:
            raise TypeError(f"no inference for {type(net).__name__}")
    return pred


def _autoregressive(net: nn.Module, imu: Tensor, first_prev: Tensor, finite: np.ndarray,
                    history: int) -> Tensor:  # fmt: skip
    pred = torch.full((imu.shape[0], first_prev.shape[0]), float("nan"), device=imu.device)
    carried = first_prev
    for start, stop in valid_segments(finite):
        if isinstance(net, LSTMBiasNet):
            chunk = _lstm_autoregressive(net, imu[start:stop], carried)
        elif isinstance(net, TransformerBiasNet):
            chunk = _transformer_autoregressive(net, imu[start:stop], carried, history)
        else:
            raise TypeError(f"no inference for {type(net).__name__}")
        pred[start:stop] = chunk
        carried = chunk[-1]
    return pred
