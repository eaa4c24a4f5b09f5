"""Run a trained baseline pair over whole sequences (stateful, in window order).

Two modes:

- ``"teacher"`` (the paper's set-up): the previous-bias input of window ``k`` is the
  ground-truth label of window ``k - 1`` (``sequence_tensors()["prev_bias"]``).
- ``"autoregressive"``: the previous-bias input is the network's own prediction for
  ``k - 1``; only the first window of each valid segment starts from the ground truth
  (an initial bias is assumed known, as after a static initialization).

The sequence is cut at invalid windows into contiguous valid segments, as the training
histories are. The LSTM carries its state across a whole segment. The Transformer sees the
segment in consecutive blocks of ``history`` steps (the layout it was trained on); in
autoregressive mode it encodes each block once and decodes it one step at a time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np
import torch
from torch import Tensor, nn

from baselines.data import TARGET_SLICES, TARGETS, BiasScaler
from baselines.models import LSTMBiasNet, TransformerBiasNet

__all__ = ["MODES", "predict_sequence", "valid_segments"]

Mode = Literal["teacher", "autoregressive"]
MODES: tuple[str, str] = ("teacher", "autoregressive")


def valid_segments(valid: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ``[start, stop)`` ranges of consecutive ``True`` entries of ``valid``."""
    valid = np.asarray(valid, bool)
    edges = np.diff(np.concatenate([[False], valid, [False]]).astype(np.int8))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


@torch.no_grad()
def _lstm_segment(net: LSTMBiasNet, imu: Tensor, prev: Tensor, mode: Mode) -> Tensor:
    if mode == "teacher":
        return net.forward_stateful(imu[None], prev[None])[0][0]
    state = None
    step_prev = prev[:1]
    outputs = []
    for k in range(imu.shape[0]):
        pred, state = net.forward_stateful(imu[None, k : k + 1], step_prev[None], state)
        outputs.append(pred[0])
        step_prev = pred[0]
    return torch.cat(outputs, dim=0)


@torch.no_grad()
def _transformer_segment(
    net: TransformerBiasNet, imu: Tensor, prev: Tensor, mode: Mode, history: int
) -> Tensor:
    outputs = []
    carried: Tensor | None = None
    for start in range(0, imu.shape[0], history):
        block_imu = imu[start : start + history][None]
        if mode == "teacher":
            outputs.append(net(block_imu, prev[start : start + history][None])[0])
            continue
        memory = net.encode(block_imu)
        block_prev = (prev[start : start + 1] if carried is None else carried)[None]
        for _ in range(block_imu.shape[1]):
            pred = net.decode(memory, block_prev)[:, -1:]
            block_prev = torch.cat([block_prev, pred], dim=1)
        block_out = block_prev[0, 1:]
        carried = block_out[-1:]
        outputs.append(block_out)
    return torch.cat(outputs, dim=0)


def predict_sequence(
    models: Mapping[str, nn.Module],
    tensors: Mapping[str, Tensor],
    scaler: BiasScaler,
    *,
    mode: Mode = "teacher",
    history: int = 100,
    device: str | torch.device = "cpu",
) -> dict[str, np.ndarray]:
    """Predict the per-window biases of one whole sequence.

    Args:
        models: ``{"acc": net, "gyro": net}`` (``LSTMBiasNet`` or ``TransformerBiasNet``).
        tensors: ``HelmetPoserDataset.sequence_tensors(seq)``: ``imu (K, w, 6)`` and
            ``prev_bias (K, 6)`` normalized, ``valid (K,)``.
        scaler: The training split's bias standardization.
        mode: ``"teacher"`` or ``"autoregressive"``.
        history: Transformer block length (its training history).
        device: Where to run.

    Returns:
        ``{"acc": (K,3), "gyro": (K,3)}`` in physical units (m/s^2, rad/s); invalid windows
        are NaN.
    """
    if mode not in MODES:
        raise ValueError(f"inference mode {mode!r} is unknown; use 'teacher' or 'autoregressive'")
    imu_all = torch.as_tensor(tensors["imu"], dtype=torch.float32).to(device)
    prev_all = torch.as_tensor(tensors["prev_bias"], dtype=torch.float32).to(device)
    valid = np.asarray(torch.as_tensor(tensors["valid"]).cpu().numpy(), bool)
    n_windows = imu_all.shape[0]
    out = {t: np.full((n_windows, 3), np.nan) for t in TARGETS}
    for target in TARGETS:
        net = models[target].to(device).eval()
        sl = TARGET_SLICES[target]
        for start, stop in valid_segments(valid):
            imu, prev = imu_all[start:stop], prev_all[start:stop, sl]
            if isinstance(net, LSTMBiasNet):
                pred = _lstm_segment(net, imu, prev, mode)
            elif isinstance(net, TransformerBiasNet):
                pred = _transformer_segment(net, imu, prev, mode, history)
            else:
                raise TypeError(f"no inference for {type(net).__name__}")
            out[target][start:stop] = scaler.denormalize(pred, target).double().cpu().numpy()
    return out
