"""The FutureRay predictor (paper section 4, "Control-Aligned Future Sensor Space").

A per-frame encoder (90 -> 256 -> 128, layer norm and GELU after each linear layer) embeds each
of the five history fields, a GRU with 128 hidden units runs over them oldest first, and a
context MLP (134 -> 256, layer norm, GELU) combines the last GRU state with a_t. Two heads
follow: a range head 256 -> 256 -> 900 and a risk head 256 -> 64 -> 1. This arrangement has
exactly the 504,709 trainable parameters the paper states.

Output parametrisation (the paper fixes only the range, (0, 6] m): with `skip=True` (the
default) the range head predicts the change in metres from the current field, y = R_t + delta,
so an untrained head forecasts persistence and training learns the motion; this adds no
parameters. y is then clipped into [RANGE_FLOOR, R_MAX]. With `clip="hard"` (the default) the
forward pass clamps and the backward pass is the identity (straight-through): a far ray can
forecast exactly 6.0 m, and an entry the head has pushed past 6 m still gets the gradient that
pulls it back when an obstacle appears there. The earlier `clip="soft"` (two softplus clips of
sharpness SOFT_CLIP_BETA) left a 6.0 m ray 1.4 cm short and, once training pushed far rays past
6 m (a median of +1.9 m under an L1 fit on go2 data), gave 54 % of the far-to-hit entries less
than 5 % of their gradient (docs/training.md). With `skip=False` the head's output is a logit and
the range R_MAX * sigmoid(logit). Input normalisation (ranges / R_MAX, rdot_max / RATE_CLIP) is
inside the model, so an ONNX export takes the raw table columns.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from frtools import constants as C

RANGE_FLOOR = 1e-3
"""Smallest range the model outputs, metres; keeps the output inside (0, R_MAX]."""
SOFT_CLIP_BETA = 50.0
"""Sharpness (1/m) of the softplus clips that keep skip outputs inside (RANGE_FLOOR, R_MAX]."""

CLIPS = ("hard", "soft")
"""PredictorConfig.clip values."""

EXPECTED_PARAMETERS = 504_709
"""The paper's count of trainable parameters."""


@dataclass(frozen=True)
class PredictorConfig:
    """Architecture of the predictor; saved in every checkpoint so it can be rebuilt."""

    frame_hidden: int = 256
    """Width of the first layer of the per-frame encoder."""
    frame_embed: int = 128
    """Output width of the per-frame encoder (GRU input)."""
    gru_hidden: int = 128
    """GRU hidden units."""
    context_hidden: int = 256
    """Width of the context MLP (GRU state + a_t -> this)."""
    range_hidden: int = 256
    """Hidden width of the range head."""
    risk_hidden: int = 64
    """Hidden width of the risk head."""
    skip: bool = True
    """Head predicts the change from the current field in metres (persistence at init);
    False: the head predicts a logit, range = R_MAX * sigmoid(logit)."""
    clip: str = "hard"
    """How skip outputs are kept in (0, R_MAX]: "hard" (clamp, straight-through gradient) or
    "soft" (softplus clips; checkpoints written before the clip field existed)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain dict for checkpoints and JSON."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PredictorConfig:
        """Inverse of to_dict; unknown keys are ignored so older checkpoints still load."""
        known = {f: data[f] for f in cls.__dataclass_fields__ if f in data}
        if data and "clip" not in data:
            known["clip"] = "soft"  # the only clip before the field existed
        return cls(**known)


class FutureRayPredictor(nn.Module):
    """history (B, 5, 90) m, context (B, 6) a_t -> ranges (B, 10, 90) m in (0, 6], risk_logit (B,).

    sigmoid(risk_logit) is the encounter score q_t.
    """

    context_scale: torch.Tensor
    """(6,) scale applied to the context a_t: 1 / RATE_CLIP on its last feature (a buffer)."""

    def __init__(self, config: PredictorConfig | None = None) -> None:
        super().__init__()
        cfg = config or PredictorConfig()
        if cfg.clip not in CLIPS:
            raise ValueError(f"PredictorConfig.clip = {cfg.clip!r}: must be one of {CLIPS}")
        self.config = cfg
        self.frame_encoder = nn.Sequential(
            nn.Linear(C.J, cfg.frame_hidden), nn.LayerNorm(cfg.frame_hidden), nn.GELU(),
            nn.Linear(cfg.frame_hidden, cfg.frame_embed), nn.LayerNorm(cfg.frame_embed), nn.GELU(),
        )
        self.gru = nn.GRU(cfg.frame_embed, cfg.gru_hidden, batch_first=True)
        self.context_mlp = nn.Sequential(
            nn.Linear(cfg.gru_hidden + C.CONTEXT_DIM, cfg.context_hidden),
            nn.LayerNorm(cfg.context_hidden), nn.GELU(),
        )
        self.range_head = nn.Sequential(
            nn.Linear(cfg.context_hidden, cfg.range_hidden), nn.GELU(),
            nn.Linear(cfg.range_hidden, C.K * C.J),
        )
        self.risk_head = nn.Sequential(
            nn.Linear(cfg.context_hidden, cfg.risk_hidden), nn.GELU(),
            nn.Linear(cfg.risk_hidden, 1),
        )
        if cfg.skip:
            # Start from persistence: the learned change begins small.
            last = self.range_head[-1]
            assert isinstance(last, nn.Linear)
            nn.init.zeros_(last.bias)
            last.weight.data.mul_(0.1)
        self.register_buffer("context_scale", torch.tensor(
            [1.0, 1.0, 1.0, 1.0, 1.0, 1.0 / C.RATE_CLIP], dtype=torch.float32), persistent=False)

    def forward(self, history: torch.Tensor,
                context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """history: (B, 5, 90) metres, oldest first; context: (B, 6) a_t.

        Returns ranges (B, 10, 90) metres in (0, R_MAX] and risk_logit (B,).
        """
        x = history / C.R_MAX
        frames = self.frame_encoder(x)                         # (B, 5, 128)
        _, h_last = self.gru(frames)                           # (1, B, 128)
        z = self.context_mlp(torch.cat([h_last[0], context * self.context_scale], dim=-1))
        head = self.range_head(z).view(-1, C.K, C.J)           # (B, 10, 90)
        if self.config.skip and self.config.clip == "hard":
            y = history[:, -1:, :] + head
            # Exactly the clamped value forward, the identity backward (straight-through).
            ranges = y.clamp(RANGE_FLOOR, C.R_MAX) + (y - y.detach())
        elif self.config.skip:
            y = history[:, -1:, :] + head
            y = C.R_MAX - F.softplus(C.R_MAX - y, beta=SOFT_CLIP_BETA)
            ranges = RANGE_FLOOR + F.softplus(y - RANGE_FLOOR, beta=SOFT_CLIP_BETA)
        else:
            ranges = (C.R_MAX * torch.sigmoid(head)).clamp_min(RANGE_FLOOR)
        risk_logit = self.risk_head(z).squeeze(-1)
        return ranges, risk_logit


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


__all__ = ["CLIPS", "EXPECTED_PARAMETERS", "RANGE_FLOOR", "SOFT_CLIP_BETA", "FutureRayPredictor",
           "PredictorConfig", "count_parameters"]
