"""Risk models (torch; no rclpy): the paper's GRU + temporal attention, and the CNN-LSTM-attention baseline.

Both map a window (batch, W, 9) of raw features to logits of loss of control; ``outputs`` 1 is P(roll-over), 2 is
[P(LOC | no flip), P(LOC | flip now)] (the flip decision, docs/design.md "Supervisor modes"), each head calibrated
on its own. Standardisation and calibration are buffers, so the file and its ONNX graph go from raw features to
a probability (why asinh: src/btc_frontend/README.md):
    z = asinh((x - mean) / std);  GRU: h = GRU(z)  |  CNN-LSTM: h = LSTM(maxpool(relu(conv1d(z))))
    e_t = v^T tanh(W_h h_t + W_q h_W),  a = softmax(e),  c = sum_t a_t h_t;  logit = W [c; h_W] + b
    p = sigmoid((logit - prior_offset) / temperature)   (per head)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

from .features import CHANNELS, N_CHANNELS

ARCHITECTURES = ("gru_attention", "cnn_lstm_attention")
OUTPUTS = (1, 2)
OUTPUT_NAMES = {1: ("p_rollover",), 2: ("p_loc_no_flip", "p_loc_flip_now")}
# Config keys added after files were first written, with the value an older file means by leaving them out.
_ADDED_KEYS = {"outputs": 1}


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and input contract of a risk model (stored in the model file)."""

    architecture: str
    window_steps: int = 100
    stride: int = 1  # rows between samples: 1 -> 10 ms, 5 -> 50 ms
    hidden_size: int = 32
    attention_size: int = 16
    conv_channels: int = 32
    conv_kernel: int = 5
    pool: int = 2
    horizon_s: float = 0.5
    input_squash: str = "asinh"  # "asinh" or "none", applied to the standardised input
    n_channels: int = N_CHANNELS
    channels: tuple[str, ...] = CHANNELS
    outputs: int = 1  # 1: P(roll-over); 2: [P(LOC | no flip), P(LOC | flip now)]

    def __post_init__(self):
        if self.architecture not in ARCHITECTURES:
            raise ValueError(f"architecture must be one of {ARCHITECTURES}, got {self.architecture!r}")
        if self.n_channels != N_CHANNELS or tuple(self.channels) != CHANNELS:
            raise ValueError(f"model input must be the {N_CHANNELS} channels {CHANNELS}, got {self.channels}")
        if self.input_squash not in ("asinh", "none"):
            raise ValueError(f"input_squash must be 'asinh' or 'none', got {self.input_squash!r}")
        if self.window_steps < 2 or self.stride < 1:
            raise ValueError("window_steps must be >= 2 and stride >= 1")
        if self.outputs not in OUTPUTS:
            raise ValueError(f"outputs must be one of {OUTPUTS}, got {self.outputs!r}")
        object.__setattr__(self, "channels", tuple(self.channels))

    @property
    def window_length_s(self) -> float:
        return self.window_steps * self.stride * 0.01

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """Strict: every field must be present (a file must never pick up a default it was not trained with),
        except the keys added later (``outputs``): a file written before them means what they default to."""
        names = [f.name for f in fields(cls)]
        d = {**_ADDED_KEYS, **d}
        missing, unknown = sorted(set(names) - set(d)), sorted(set(d) - set(names))
        if missing or unknown:
            raise ValueError(f"model config keys: missing {missing}, unknown {unknown}")
        d = dict(d)
        d["channels"] = tuple(d["channels"])
        return cls(**d)


def asinh(z: torch.Tensor) -> torch.Tensor:
    """sign(z) log(|z| + sqrt(z^2 + 1)), written out: the ONNX exporter has no aten::asinh."""
    a = torch.abs(z)
    return torch.sign(z) * torch.log(a + torch.sqrt(a * a + 1.0))


class TemporalAttention(nn.Module):
    """One additive attention head over time, queried by the newest hidden state."""

    def __init__(self, hidden: int, attention: int):
        super().__init__()
        self.w_h = nn.Linear(hidden, attention, bias=False)
        self.w_q = nn.Linear(hidden, attention, bias=True)
        self.v = nn.Linear(attention, 1, bias=False)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """h (B, T, H) -> context (B, H), weights (B, T)."""
        last = h[:, -1, :]
        e = self.v(torch.tanh(self.w_h(h) + self.w_q(last).unsqueeze(1))).squeeze(-1)
        a = torch.softmax(e, dim=1)
        return torch.sum(a.unsqueeze(-1) * h, dim=1), a


class RiskModel(nn.Module):
    """Common part: standardisation, the encoder of the subclass, attention head, linear, calibration."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.register_buffer("feature_mean", torch.zeros(N_CHANNELS))
        self.register_buffer("feature_std", torch.ones(N_CHANNELS))
        shape = () if cfg.outputs == 1 else (cfg.outputs,)  # a 1-output file holds scalars
        self.register_buffer("prior_offset", torch.zeros(shape))
        self.register_buffer("temperature", torch.ones(shape))
        self.attention = TemporalAttention(cfg.hidden_size, cfg.attention_size)
        self.head = nn.Linear(2 * cfg.hidden_size, cfg.outputs)

    def encode(self, z: torch.Tensor) -> torch.Tensor:  # (B, W, 9) standardised -> (B, T, H)
        raise NotImplementedError

    def raw_logit(self, x: torch.Tensor) -> torch.Tensor:
        """Uncalibrated logits of raw feature windows x (B, W, 9): (B,) for 1 output, (B, 2) for 2 (training's)."""
        z = (x - self.feature_mean) / self.feature_std
        if self.cfg.input_squash == "asinh":
            z = asinh(z)
        h = self.encode(z)
        context, _ = self.attention(h)
        out = self.head(torch.cat([context, h[:, -1, :]], dim=-1))
        return out.squeeze(-1) if self.cfg.outputs == 1 else out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Calibrated logits, (B,) or (B, 2)."""
        return (self.raw_logit(x) - self.prior_offset) / self.temperature

    def probability(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.forward(x))

    def set_normalisation(self, mean, std) -> None:
        self.feature_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.feature_std.copy_(torch.as_tensor(std, dtype=torch.float32))

    def set_calibration(self, prior_offset, temperature) -> None:
        """Scalars (broadcast to every head) or one value per head."""
        offset = torch.as_tensor(prior_offset, dtype=torch.float32).expand(self.prior_offset.shape)
        temp = torch.as_tensor(temperature, dtype=torch.float32).expand(self.temperature.shape)
        if not bool(torch.all(temp > 0)):
            raise ValueError(f"temperature must be > 0, got {temperature}")
        self.prior_offset.copy_(offset)
        self.temperature.copy_(temp)


class GruAttention(RiskModel):
    """The paper's frontend: GRU encoder + one temporal-attention head + linear -> sigmoid."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.gru = nn.GRU(N_CHANNELS, cfg.hidden_size, num_layers=1, batch_first=True)

    def encode(self, z):
        return self.gru(z)[0]


class CnnLstmAttention(RiskModel):
    """Baseline of the paper's reference [11]: 1-D convolution + max pooling, LSTM, temporal attention."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        self.conv = nn.Conv1d(N_CHANNELS, cfg.conv_channels, cfg.conv_kernel, padding=cfg.conv_kernel // 2)
        self.pool = nn.MaxPool1d(cfg.pool, stride=cfg.pool, ceil_mode=True)
        self.lstm = nn.LSTM(cfg.conv_channels, cfg.hidden_size, num_layers=1, batch_first=True)

    def encode(self, z):
        # Pool windows are aligned to the newest sample (ceil_mode pads the oldest end) by flipping time.
        c = torch.relu(self.conv(z.transpose(1, 2)))
        c = self.pool(c.flip(-1)).flip(-1)
        return self.lstm(c.transpose(1, 2))[0]


def build_model(cfg: ModelConfig) -> RiskModel:
    return {"gru_attention": GruAttention, "cnn_lstm_attention": CnnLstmAttention}[cfg.architecture](cfg)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
