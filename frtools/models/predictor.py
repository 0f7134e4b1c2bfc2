"""The FutureRay predictor (paper section 4, "Control-Aligned Future Sensor Space").

A per-frame encoder (90 -> 256 -> 128, layer norm and GELU after each linear layer) embeds each
of the five history fields, a GRU with 128 hidden units runs over them oldest first, and a
context MLP (134 -> 256, layer norm, GELU) combines the last GRU state with a_t. Two heads
follow: a range head 256 -> 256 -> 900 and a risk head 256 -> 64 -> 1. This arrangement has
exactly the 504,709 trainable parameters the paper states.

Output parametrisation (the paper fixes only the range, (0, 6] m): with `skip=True` (the
default) the range head predicts the change in metres from the current field, y = R_t + delta,
so an untrained head forecasts persistence and training learns the motion; this adds no
parameters (skip_base chooses what the change is added to; see PredictorConfig). y is then
clipped into [RANGE_FLOOR, R_MAX]. With `clip="hard"` (the default) the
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

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from frtools import constants as C
from frtools.core.kalman import KalmanConfig, kalman_forecast, poses_from_context

RANGE_FLOOR = 1e-3
"""Smallest range the model outputs, metres; keeps the output inside (0, R_MAX]."""
SOFT_CLIP_BETA = 50.0
"""Sharpness (1/m) of the softplus clips that keep skip outputs inside (RANGE_FLOOR, R_MAX]."""

CLIPS = ("hard", "soft")
"""PredictorConfig.clip values."""
SKIP_BASES = ("current", "translate", "ego_warp", "kalman")
"""PredictorConfig.skip_base values."""
YAW_SEARCH_DEG = 16.0
"""history_yaw searches yaw changes over the 0.2 s history within +-this: it covers the 1 rad/s
yaw-rate limit (11.5 deg) with room for the gait's sway."""
WARP_ITERATIONS = 2
"""Fixed-point passes of ego_warp's lookup (one pass leaves ~1 deg at 1 m; two settle it)."""

KALMAN_BASE_CHUNK = 256
"""Samples per numpy call of the "kalman" skip base (its segment-cast temporaries grow as
batch x K x J x segments)."""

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

    skip_base: str = "current"
    """What the skip adds the head's change to: "current" (the current field repeated),
    "translate" (the current field seen from where a_t's body velocity puts the robot at each
    step), "ego_warp" (the same plus the yaw rate matched from the history's own fields;
    ego_warp has the details) or "kalman" (the Cartesian Kalman rollout of the history's end
    points from the same inputs; kalman_base has the details). No parameters either way."""
    kalman: dict[str, float] | None = None
    """The "kalman" base's KalmanConfig fields (frtools/core/kalman.py), kept with the model
    so that it keeps the base it was trained on whatever planner.toml says later."""

    @property
    def rotates(self) -> bool:
        """Whether the later poses the skip base assumes turn (later_poses' `rotate`): the
        ego-motion that ego_unwarp takes out again."""
        return self.skip_base == "ego_warp"

    @property
    def needs_base(self) -> bool:
        """Whether the skip base is computed outside the model's graph ("kalman": numpy), so
        that an exported graph takes it as a third input and inference hands it in."""
        return self.skip and self.skip_base == "kalman"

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
        if cfg.skip_base not in SKIP_BASES:
            raise ValueError(f"PredictorConfig.skip_base = {cfg.skip_base!r}: must be one of "
                             f"{SKIP_BASES}")
        if cfg.skip_base == "kalman" and cfg.kalman is None:
            raise ValueError("PredictorConfig.skip_base = 'kalman' needs PredictorConfig.kalman "
                             "(the KalmanConfig fields of the base)")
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

    def skip_field(self, history: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The skip's base (B, 10, 90) metres for config.skip_base (no gradient, no parameters):
        a trainer may compute it once per sample and pass it to forward."""
        if self.config.skip_base == "current":
            return history[:, -1:, :].expand(-1, C.K, -1)
        if self.config.skip_base == "kalman":
            assert self.config.kalman is not None
            return kalman_base(history, context, self.config.kalman)
        return ego_warp(history, context, rotate=self.config.rotates)

    def forward(self, history: torch.Tensor, context: torch.Tensor,
                base: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """history: (B, 5, 90) metres, oldest first; context: (B, 6) a_t; base: skip_field of
        them if already known (computed here otherwise).

        Returns ranges (B, 10, 90) metres in (0, R_MAX] and risk_logit (B,).
        """
        x = history / C.R_MAX
        frames = self.frame_encoder(x)                         # (B, 5, 128)
        _, h_last = self.gru(frames)                           # (1, B, 128)
        z = self.context_mlp(torch.cat([h_last[0], context * self.context_scale], dim=-1))
        head = self.range_head(z).view(-1, C.K, C.J)           # (B, 10, 90)
        if base is None:
            base = (history[:, -1:, :] if self.config.skip_base == "current"
                    else self.skip_field(history, context))
        if self.config.skip and self.config.clip == "hard":
            y = base + head
            # Exactly the clamped value forward, the identity backward (straight-through).
            ranges = y.clamp(RANGE_FLOOR, C.R_MAX) + (y - y.detach())
        elif self.config.skip:
            y = base + head
            y = C.R_MAX - F.softplus(C.R_MAX - y, beta=SOFT_CLIP_BETA)
            ranges = RANGE_FLOOR + F.softplus(y - RANGE_FLOOR, beta=SOFT_CLIP_BETA)
        else:
            ranges = (C.R_MAX * torch.sigmoid(head)).clamp_min(RANGE_FLOOR)
        risk_logit = self.risk_head(z).squeeze(-1)
        return ranges, risk_logit


def _pull(field: torch.Tensor, dx: torch.Tensor, dy: torch.Tensor, yaw: torch.Tensor, *,
          iterations: int = WARP_ITERATIONS, fill: torch.Tensor | None = None) -> torch.Tensor:
    """`field` (B, J) seen from poses (dx, dy, yaw) in its own frame, each (B, M, 1) -> (B, M, J).

    Each ray j of a pose, at bearing phi_j + yaw in the field's frame, looks up the field at the
    bearing of its end point (nearest ray; outside the field, the edge ray, or `fill` (B, M, J)
    where given), `iterations` times, and reads the distance from the pose to that end point. A
    no-return (R_MAX) stays R_MAX.
    """
    phi = torch.as_tensor(C.BEARINGS_RAD, dtype=field.dtype, device=field.device)
    lo, step = float(C.BEARINGS_RAD[0]), math.radians(C.BEARING_STEP_DEG)
    cos, sin = torch.cos(phi + yaw), torch.sin(phi + yaw)            # (B, M, J)
    table = field[:, None, :].expand(-1, dx.shape[1], -1)
    r, looked = table, table
    beta = phi.expand_as(table)
    for _ in range(iterations):
        beta = torch.atan2(dy + r * sin, dx + r * cos)
        idx = torch.round((beta - lo) / step).clamp(0, C.J - 1).long()
        looked = torch.gather(table, 2, idx)
        px, py = looked * torch.cos(beta) - dx, looked * torch.sin(beta) - dy
        r = torch.sqrt(px * px + py * py)
    far = looked >= C.R_MAX - 1e-3
    out = torch.where(far, torch.full_like(r, C.R_MAX), r).clamp(RANGE_FLOOR, C.R_MAX)
    if fill is None:
        return out
    half = C.FIELD_HALF_DEG * math.pi / 180.0
    return torch.where(beta.abs() > half, fill, out)


def _match_cost(old: torch.Tensor, cur: torch.Tensor, context: torch.Tensor,
                cand: torch.Tensor) -> torch.Tensor:
    """history_yaw's cost (B, M) of yaw candidates `cand` (B, M) rad."""
    span = (C.HISTORY - 1) * C.DT
    dx = (context[:, 0] * span)[:, None, None].expand(-1, cand.shape[1], 1)
    dy = (context[:, 1] * span)[:, None, None].expand(-1, cand.shape[1], 1)
    seen = _pull(old, dx, dy, cand[:, :, None])                                    # (B, M, J)
    both = ((seen < C.R_MAX - 1e-3) | (cur[:, None, :] < C.R_MAX - 1e-3)).to(old.dtype)
    return ((seen - cur[:, None, :]).abs().clamp(max=1.0) * both).sum(-1) \
        / both.sum(-1).clamp(min=1.0) + (1e-4 * 180.0 / math.pi) * cand.abs()


def history_yaw(history: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
    """The robot's yaw change over the history window (B,) rad, matched from its own fields.

    The oldest field is seen from the current pose for each yaw candidate (translation: a_t's
    body velocity over the window), and the candidate whose view is closest to
    the current field wins: mean of min(|difference|, 1 m) over the rays where either reads a
    return, plus a 1e-4 m/deg tie-break toward no turn (a featureless field keeps 0). Coarse to
    fine: whole degrees over +-YAW_SEARCH_DEG, then quarter degrees around the best.
    """
    old, cur = history[:, 0, :], history[:, -1, :]
    b = old.shape[0]
    coarse = torch.arange(-YAW_SEARCH_DEG, YAW_SEARCH_DEG + 0.5, 1.0, dtype=old.dtype,
                          device=old.device)
    cand = (coarse * (math.pi / 180.0))[None, :].expand(b, -1)
    best = cand.gather(1, _match_cost(old, cur, context, cand).argmin(1, keepdim=True))
    fine = torch.tensor([-0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75], dtype=old.dtype,
                        device=old.device) * (math.pi / 180.0)
    cand = best + fine[None, :]
    return cand.gather(1, _match_cost(old, cur, context, cand).argmin(1, keepdim=True))[:, 0]


def later_poses(history: torch.Tensor, context: torch.Tensor, *, rotate: bool = True
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The robot's later poses the model assumes, in the current body frame: (dx, dy, yaw), each
    (B, K, 1) metres / rad at t + k DT, k = 1..K: a_t's body velocity (context[:, 0:2], m/s)
    held along a straight line and, with `rotate`, the history's yaw rate (history_yaw over the
    window) held; yaw 0 without."""
    with torch.no_grad():
        steps = torch.arange(1, C.K + 1, dtype=history.dtype, device=history.device) * C.DT
        dx = context[:, 0, None, None] * steps[None, :, None]          # (B, K, 1)
        dy = context[:, 1, None, None] * steps[None, :, None]
        if not rotate:
            return dx, dy, torch.zeros_like(dx)
        rate = history_yaw(history.clamp(RANGE_FLOOR, C.R_MAX), context) \
            / ((C.HISTORY - 1) * C.DT)
        return dx, dy, rate[:, None, None] * steps[None, :, None]


Poses = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""later_poses' (dx, dy, yaw), each (B, K, 1)."""


def ego_warp(history: torch.Tensor, context: torch.Tensor, *, rotate: bool = True,
             poses: Poses | None = None) -> torch.Tensor:
    """The current field (last of history (B, 5, J)) seen from the robot's later poses ->
    (B, K, J) metres: a static world and the poses of later_poses (a_t's body velocity held
    and, with `rotate`, the history's yaw rate held; `poses`: later_poses(history, context,
    rotate=rotate) already computed, so a caller that also needs ego_unwarp matches the yaw
    once; `rotate` is then unused). No gradient flows through it (it is the skip's base, like
    the current field)."""
    with torch.no_grad():
        cur = history[:, -1, :].clamp(RANGE_FLOOR, C.R_MAX)
        if poses is None:
            poses = later_poses(history, context, rotate=rotate)
        return _pull(cur, *poses)


def kalman_base(history: torch.Tensor, context: torch.Tensor,
                kalman: dict[str, float], *, ego: bool = True) -> torch.Tensor:
    """The "kalman" skip base (B, K, J) metres: frtools.core.kalman's rollout of the
    history's ray end points (tracked with a constant-velocity filter each, moved at their
    filtered velocities, cast back as surface segments) with the history frames placed by a_t's
    body velocity alone (poses_from_context: no odometry poses, no yaw rate, so the model's
    inputs are still only the five fields and a_t) and each step cast from where that velocity
    puts the robot: later_poses(rotate=False), a straight line. `kalman` holds the KalmanConfig
    fields. Computed in numpy in chunks, outside the autograd and ONNX graphs."""
    config = KalmanConfig(**kalman)
    h = history.detach().cpu().numpy().astype(np.float32)
    c = context.detach().cpu().numpy().astype(np.float32)
    twist = np.zeros((len(c), 3))
    twist[:, :2] = c[:, :2]
    out = np.empty((len(c), C.K, C.J), dtype=np.float32)
    for i in range(0, len(c), KALMAN_BASE_CHUNK):
        part = slice(i, i + KALMAN_BASE_CHUNK)
        out[part] = kalman_forecast(h[part], rel_poses=poses_from_context(c[part]),
                                    twist=twist[part], config=config, ego=ego)
    return torch.from_numpy(out).to(device=history.device, dtype=history.dtype)


def ego_unwarp(ranges: torch.Tensor, history: torch.Tensor, context: torch.Tensor, *,
               rotate: bool = True, poses: Poses | None = None) -> torch.Tensor:
    """Fields seen from the robot's later poses -> the same geometry seen from the current pose.

    ranges: (B, K, J) metres, step k seen from the k-th pose of later_poses(history, context)
    (the labels' frame, which the model forecasts in); history (B, 5, J) metres; context (B, 6)
    a_t. Returns (B, K, J) metres, step k still the geometry at t + k DT but every ray cast from
    the current pose, the frame the planner reads: each step is looked up (as ego_warp does) from
    the current pose expressed in that step's later pose, the inverse of the pose ego_warp uses,
    so the ego-motion taken out is the one the model assumed. A ray whose end point lies outside
    the later pose's field of view (beside the robot once it has moved on) keeps the current
    field's range there: the later field says nothing about it. Occlusion edges (seen from one
    pose, hidden from the other) are not recovered. Zero velocity and zero yaw rate return
    `ranges` unchanged. poses: later_poses(history, context, rotate=rotate) where the caller has
    them already. No gradient."""
    with torch.no_grad():
        b, k = ranges.shape[0], ranges.shape[1]
        dx, dy, yaw = poses if poses is not None else later_poses(history, context,
                                                                  rotate=rotate)  # (B, K, 1)
        c, s = torch.cos(yaw), torch.sin(yaw)
        # the current pose seen from the later pose (x, y, yaw): R(-yaw) (-x, -y), -yaw
        bx, by = -(c * dx + s * dy), s * dx - c * dy
        cur = history[:, -1:, :].clamp(RANGE_FLOOR, C.R_MAX).expand(-1, k, -1)
        out = _pull(ranges.reshape(b * k, C.J).clamp(RANGE_FLOOR, C.R_MAX),
                    bx.reshape(b * k, 1, 1), by.reshape(b * k, 1, 1), -yaw.reshape(b * k, 1, 1),
                    fill=cur.reshape(b * k, 1, C.J))
        return out.reshape(b, k, C.J)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


__all__ = ["CLIPS", "EXPECTED_PARAMETERS", "RANGE_FLOOR", "SKIP_BASES", "SOFT_CLIP_BETA",
           "WARP_ITERATIONS", "YAW_SEARCH_DEG", "FutureRayPredictor", "Poses", "PredictorConfig",
           "count_parameters", "ego_unwarp", "ego_warp", "history_yaw", "kalman_base",
           "later_poses"]
