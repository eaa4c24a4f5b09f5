"""The two bias predictors of the paper (Section II-C): an LSTM and an encoder-decoder Transformer.

Both networks map a history of ``T`` steps to ``T`` bias predictions. One step is one
pre-integration window ``k``; its inputs are the last ``w`` IMU samples of the window
(normalized, ``(w, 6)`` = acc xyz, gyro xyz) and the bias of the previous window ``k - 1``
(normalized, the 3 components the network predicts). The output is the normalized bias of
window ``k`` (3 components). Two separate networks are trained, one for the accelerometer bias
and one for the gyroscope bias.

Example:
    >>> import torch
    >>> from baselines.models import ModelConfig, build_model
    >>> net = build_model(ModelConfig(kind="lstm", window=10, hidden_size=16))
    >>> net(torch.zeros(2, 32, 10, 6), torch.zeros(2, 32, 3)).shape
    torch.Size([2, 32, 3])
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

import torch
from torch import Tensor, nn

__all__ = [
    "IMU_CHANNELS",
    "LSTMBiasNet",
    "LstmState",
    "ModelConfig",
    "ModelError",
    "SinusoidalPositionalEncoding",
    "TransformerBiasNet",
    "build_model",
    "causal_mask",
]

#: Channels per IMU sample: acc xyz (m/s^2) then gyro xyz (rad/s).
IMU_CHANNELS = 6

#: LSTM hidden and cell state, each ``(num_layers, B, hidden_size)``.
LstmState = tuple[Tensor, Tensor]

ModelKind = Literal["lstm", "transformer"]


class ModelError(ValueError):
    """A model configuration or input that the baselines cannot use."""


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild one bias network (stored in checkpoints).

    The defaults are the paper's: LSTM 2 layers x 256 hidden, unidirectional; Transformer with
    8 heads, 2 encoder and 2 decoder layers, ``d_model`` 512.

    Attributes:
        kind: ``"lstm"`` or ``"transformer"``.
        window: ``w``, IMU samples per step (the step input is ``w * 6`` numbers).
        out_dim: Bias components predicted (3: acc or gyro).
        hidden_size: LSTM hidden size.
        num_layers: LSTM layers.
        lstm_dropout: Dropout between LSTM layers.
        d_model: Transformer embedding size.
        nhead: Transformer attention heads.
        num_encoder_layers: Transformer encoder layers.
        num_decoder_layers: Transformer decoder layers.
        dim_feedforward: Transformer feed-forward size.
        transformer_dropout: Transformer dropout (attention, feed-forward, positional encoding).
        max_len: Longest history the positional encoding covers.
        residual: Predict the change from the previous bias: output = previous bias + head
            (off in the paper; makes persistence, ``b_k = b_{k-1}``, the starting point).
        causal_encoder: Mask the encoder self-attention and the decoder's cross-attention so the
            prediction for step ``k`` sees IMU windows ``<= k`` only (an online predictor). The
            decoder's self-attention is always causal.
    """

    kind: ModelKind = "lstm"
    window: int = 10
    out_dim: int = 3
    hidden_size: int = 256
    num_layers: int = 2
    lstm_dropout: float = 0.0
    d_model: int = 512
    nhead: int = 8
    num_encoder_layers: int = 2
    num_decoder_layers: int = 2
    dim_feedforward: int = 2048
    transformer_dropout: float = 0.1
    max_len: int = 1024
    residual: bool = False
    causal_encoder: bool = True

    def __post_init__(self) -> None:
        if self.kind not in ("lstm", "transformer"):
            raise ModelError(f"model kind {self.kind!r} is unknown; use 'lstm' or 'transformer'")
        if self.window < 1 or self.out_dim < 1:
            raise ModelError(
                f"window ({self.window}) and out_dim ({self.out_dim}) must be positive integers"
            )
        if self.kind == "transformer" and self.d_model % self.nhead:
            raise ModelError(
                f"d_model {self.d_model} is not divisible by nhead {self.nhead}; "
                "choose d_model as a multiple of the number of heads"
            )

    def to_dict(self) -> dict[str, Any]:
        """Primitives only (safe for ``torch.load(weights_only=True)``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Rebuild from :meth:`to_dict` output; unknown keys are ignored (older checkpoints)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def causal_mask(size: int, device: torch.device | None = None) -> Tensor:
    """Boolean ``(size, size)`` mask, ``True`` where step ``i`` may NOT attend to step ``j > i``."""
    return torch.triu(torch.ones(size, size, dtype=torch.bool, device=device), diagonal=1)


class SinusoidalPositionalEncoding(nn.Module):
    """The fixed sine/cosine encoding of Vaswani et al., added to ``(B, T, d_model)`` inputs.

    ``PE[pos, 2i] = sin(pos / 10000^(2i/d))``, ``PE[pos, 2i+1] = cos(pos / 10000^(2i/d))``.
    """

    def __init__(self, d_model: int, max_len: int = 1024, dropout: float = 0.0) -> None:
        super().__init__()
        position = torch.arange(max_len, dtype=torch.float64).unsqueeze(1)
        inv_freq = torch.exp(
            torch.arange(0, d_model, 2, dtype=torch.float64) * (-math.log(10000.0) / d_model)
        )
        table = torch.zeros(max_len, d_model, dtype=torch.float64)
        table[:, 0::2] = torch.sin(position * inv_freq)
        table[:, 1::2] = torch.cos(position * inv_freq[: d_model // 2])
        self.register_buffer("table", table.to(torch.float32), persistent=False)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        """Add the encoding of positions ``0 .. T-1`` to ``x`` of shape ``(B, T, d_model)``."""
        steps = x.shape[1]
        if steps > self.table.shape[0]:
            raise ModelError(
                f"history of {steps} steps is longer than the positional encoding's max_len "
                f"{self.table.shape[0]}; build the model with a larger max_len"
            )
        return self.dropout(x + self.table[:steps])


def _check_inputs(imu: Tensor, prev_bias: Tensor, config: ModelConfig) -> None:
    expected = (config.window, IMU_CHANNELS)
    if imu.dim() != 4 or tuple(imu.shape[2:]) != expected:
        raise ModelError(
            f"imu input has shape {tuple(imu.shape)}; expected (B, T, {expected[0]}, "
            f"{expected[1]}) for window {config.window}"
        )
    if prev_bias.shape != (*imu.shape[:2], config.out_dim):
        raise ModelError(
            f"prev_bias has shape {tuple(prev_bias.shape)}; expected "
            f"{(*imu.shape[:2], config.out_dim)} (the previous bias of the predicted sensor)"
        )


class LSTMBiasNet(nn.Module):
    """LSTM over steps: input ``[flatten(imu window), previous bias]``, FC head to the bias.

    The state is carried across steps; :meth:`forward_stateful` returns it so a whole sequence
    can be processed in pieces (stateful evaluation).
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.lstm = nn.LSTM(
            input_size=config.window * IMU_CHANNELS + config.out_dim,
            hidden_size=config.hidden_size,
            num_layers=config.num_layers,
            batch_first=True,
            dropout=config.lstm_dropout if config.num_layers > 1 else 0.0,
        )
        self.head = nn.Linear(config.hidden_size, config.out_dim)

    def forward_stateful(
        self, imu: Tensor, prev_bias: Tensor, state: LstmState | None = None
    ) -> tuple[Tensor, LstmState]:
        """Predict ``(B, T, out_dim)`` from ``imu (B, T, w, 6)`` and ``prev_bias (B, T, out_dim)``.

        Returns:
            The predictions and the state after the last step (feed it to the next call).
        """
        _check_inputs(imu, prev_bias, self.config)
        steps = torch.cat([imu.flatten(2), prev_bias], dim=-1)
        hidden, new_state = self.lstm(steps, state)
        out = self.head(hidden)
        return (prev_bias + out if self.config.residual else out), new_state

    def forward(self, imu: Tensor, prev_bias: Tensor) -> Tensor:
        """Predict ``(B, T, out_dim)`` starting from a zero state."""
        return self.forward_stateful(imu, prev_bias)[0]


class TransformerBiasNet(nn.Module):
    """Encoder-decoder Transformer: IMU windows to the encoder, previous biases to the decoder.

    Both sequences are embedded linearly to ``d_model`` and get the sinusoidal positional
    encoding. The decoder's input at step ``k`` is the bias of window ``k - 1`` (the shifted
    bias history) under a causal mask, so the output at ``k`` depends on biases ``< k`` only.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.src_embed = nn.Linear(config.window * IMU_CHANNELS, config.d_model)
        self.tgt_embed = nn.Linear(config.out_dim, config.d_model)
        self.position = SinusoidalPositionalEncoding(
            config.d_model, config.max_len, config.transformer_dropout
        )
        self.transformer = nn.Transformer(
            d_model=config.d_model,
            nhead=config.nhead,
            num_encoder_layers=config.num_encoder_layers,
            num_decoder_layers=config.num_decoder_layers,
            dim_feedforward=config.dim_feedforward,
            dropout=config.transformer_dropout,
            batch_first=True,
        )
        self.head = nn.Linear(config.d_model, config.out_dim)

    def encode(self, imu: Tensor) -> Tensor:
        """Encoder memory ``(B, T, d_model)`` of the IMU windows ``(B, T, w, 6)``."""
        steps = imu.shape[1]
        mask = causal_mask(steps, imu.device) if self.config.causal_encoder else None
        src = self.position(self.src_embed(imu.flatten(2)))
        return self.transformer.encoder(src, mask=mask, is_causal=self.config.causal_encoder)

    def decode(self, memory: Tensor, prev_bias: Tensor) -> Tensor:
        """Predictions ``(B, T', out_dim)`` for the first ``T'`` steps of the memory.

        ``prev_bias`` is ``(B, T', out_dim)`` with ``T' <= T``. With the causal encoder the
        result equals the first ``T'`` outputs of :meth:`forward`, which lets autoregressive
        inference encode a history once and decode it step by step.
        """
        steps = prev_bias.shape[1]
        mask = causal_mask(steps, prev_bias.device)
        if self.config.causal_encoder:
            memory = memory[:, :steps]
            memory_mask = mask
        else:
            memory_mask = None
        tgt = self.position(self.tgt_embed(prev_bias))
        out = self.transformer.decoder(
            tgt,
            memory,
            tgt_mask=mask,
            memory_mask=memory_mask,
            tgt_is_causal=True,
            memory_is_causal=self.config.causal_encoder,
        )
        out = self.head(out)
        return prev_bias + out if self.config.residual else out

    def forward(self, imu: Tensor, prev_bias: Tensor) -> Tensor:
        """Predict ``(B, T, out_dim)`` from ``imu (B, T, w, 6)``, ``prev_bias (B, T, out_dim)``."""
        _check_inputs(imu, prev_bias, self.config)
        return self.decode(self.encode(imu), prev_bias)


def build_model(config: ModelConfig) -> nn.Module:
    """Return a freshly initialized network for ``config``."""
    if config.kind == "lstm":
        return LSTMBiasNet(config)
    return TransformerBiasNet(config)
