"""The predictor's loss (paper eq. ray-weight and eq. predictor-loss).

L_pred = L_ray + 0.5 L_clr + 0.5 L_trig + 0.25 L_risk, all averaged over the minibatch:
- L_ray: smooth-L1 (beta 0.1) per entry, weighted by eq. ray-weight, weights normalised to unit
  mean over all entries of the minibatch (`ray_weighting = "uniform"`: unweighted, not the
  paper's);
- L_clr: smooth-L1 between predicted and target soft minima over the horizon in the full, left,
  center and right regions, multiplied by `overestimation_factor` where the prediction is above
  the target;
- L_trig: binary cross-entropy between a smooth proximity test on the predicted regional minima
  (a soft OR of "center minimum < 0.8 m" and "overall minimum <= 0.538 m") and the analytic
  trigger label;
- L_risk: binary cross-entropy of the risk logit against `encounter`.

Shapes: ranges and targets (B, K, J) metres; trigger, encounter (B,) in {0, 1}.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from frtools import constants as C

if TYPE_CHECKING:
    from frtools.train.config import TrainConfig

RAY_BETA = 0.1
"""Smooth-L1 transition (m) of eq. ray-weight's h_0.1."""
NEAR_RANGE = 0.85
"""Targets below this (m) weigh (1 + 5)."""
CLOSE_RANGE = 1.2
"""Targets below this (m) that the prediction overestimates weigh (1 + 2)."""
REGIONS: dict[str, slice] = {"full": slice(0, C.J), "left": C.LEFT, "center": C.CENTER,
                             "right": C.RIGHT}
"""Bearing regions of the clearance loss."""
LOSS_KEYS = ("losses/total", "losses/ray", "losses/clr", "losses/trig", "losses/risk")


@dataclass(frozen=True)
class LossSettings:
    """The loss's open choices (see TrainConfig for the reasons behind the defaults)."""

    softmin_temperature: float = 0.05
    ray_weighting: str = "paper"
    overestimation_factor: float = 3.0
    trigger_smoothing: float = 0.05
    clearance_weight: float = 0.5
    trigger_weight: float = 0.5
    risk_weight: float = 0.25

    @classmethod
    def from_config(cls, config: TrainConfig) -> LossSettings:
        """The loss fields of a TrainConfig."""
        return cls(softmin_temperature=config.softmin_temperature,
                   ray_weighting=config.ray_weighting,
                   overestimation_factor=config.overestimation_factor,
                   trigger_smoothing=config.trigger_smoothing,
                   clearance_weight=config.clearance_weight,
                   trigger_weight=config.trigger_weight, risk_weight=config.risk_weight)


def _step_bearing_factor(device: torch.device) -> torch.Tensor:
    """(K, J): 3^[k <= 3] * 2^[j in C] of eq. ray-weight."""
    step = torch.ones(C.K, device=device)
    step[:3] = 3.0
    bearing = torch.ones(C.J, device=device)
    bearing[C.CENTER] = 2.0
    return step[:, None] * bearing[None, :]


def ray_weights(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. ray-weight for every entry, normalised to unit mean over the minibatch.

    pred, target: (B, K, J) metres. Returns (B, K, J), no gradient.
    """
    with torch.no_grad():
        near = 1.0 + 5.0 * (target < NEAR_RANGE).to(target.dtype)
        over = 1.0 + 2.0 * ((target < CLOSE_RANGE) & (pred > target)).to(target.dtype)
        w = _step_bearing_factor(target.device) * near * over
        return w / w.mean()


def soft_min(ranges: torch.Tensor, temperature: float) -> torch.Tensor:
    """Softmax-weighted mean of (B, K, Jr) over steps and bearings -> (B,).

    Unlike -T logsumexp(-x / T) it never lies below the true minimum and equals it when the
    nearest rays tie, so the trigger thresholds keep their meaning in metres.
    """
    flat = ranges.flatten(1)
    weights = torch.softmax(-flat / temperature, dim=1)
    return (weights * flat).sum(dim=1)


def regional_soft_minima(ranges: torch.Tensor, temperature: float) -> torch.Tensor:
    """(B, K, J) -> (B, 4) soft minima over the horizon, regions in REGIONS order."""
    return torch.stack([soft_min(ranges[:, :, sl], temperature) for sl in REGIONS.values()],
                       dim=1)


def clearance_loss(pred_min: torch.Tensor, target_min: torch.Tensor, *,
                   overestimation_factor: float) -> torch.Tensor:
    """Smooth-L1 between regional minima (B, 4), `overestimation_factor` x where pred > target."""
    diff = pred_min - target_min
    per = F.smooth_l1_loss(pred_min, target_min, beta=RAY_BETA, reduction="none")
    scale = torch.where(diff > 0, overestimation_factor, 1.0)
    return (scale * per).mean()


def trigger_loss(pred_min: torch.Tensor, trigger: torch.Tensor, *,
                 smoothing: float) -> torch.Tensor:
    """BCE of a smooth proximity test on predicted regional minima (B, 4) vs trigger (B,).

    p = 1 - (1 - sigmoid((0.8 - center) / s)) (1 - sigmoid((0.538 - full) / s)), computed in
    log space so that neither term saturates to log(0).
    """
    full = pred_min[:, 0]
    center = pred_min[:, 2]
    z_center = (C.TRIGGER_CENTER - center) / smoothing
    z_overall = (C.TRIGGER_OVERALL - full) / smoothing
    log_not = (-F.softplus(z_center) - F.softplus(z_overall)).clamp(max=-1e-30)  # log(1 - p)
    log_p = torch.log(-torch.expm1(log_not))
    return -(trigger * log_p + (1.0 - trigger) * log_not).mean()


def predictor_loss(ranges: torch.Tensor, risk_logit: torch.Tensor, *, target: torch.Tensor,
                   trigger: torch.Tensor, encounter: torch.Tensor, settings: LossSettings,
                   target_min: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Eq. predictor-loss. Returns the LOSS_KEYS terms (scalars; 'losses/total' has the graph).

    target_min: (B, 4) regional_soft_minima of `target`, if already known (the trainer
    computes them once per table); computed here otherwise.
    """
    per_entry = F.smooth_l1_loss(ranges, target, beta=RAY_BETA, reduction="none")
    if settings.ray_weighting == "paper":
        ray = (ray_weights(ranges, target) * per_entry).mean()
    elif settings.ray_weighting == "uniform":
        ray = per_entry.mean()
    else:
        raise ValueError(f"ray_weighting {settings.ray_weighting!r}: not paper or uniform")
    pred_min = regional_soft_minima(ranges, settings.softmin_temperature)
    if target_min is None:
        with torch.no_grad():
            target_min = regional_soft_minima(target, settings.softmin_temperature)
    clr = clearance_loss(pred_min, target_min,
                         overestimation_factor=settings.overestimation_factor)
    trig = trigger_loss(pred_min, trigger, smoothing=settings.trigger_smoothing)
    risk = F.binary_cross_entropy_with_logits(risk_logit, encounter)
    total = (ray + settings.clearance_weight * clr + settings.trigger_weight * trig
             + settings.risk_weight * risk)
    return {"losses/total": total, "losses/ray": ray, "losses/clr": clr, "losses/trig": trig,
            "losses/risk": risk}


__all__ = ["LOSS_KEYS", "REGIONS", "LossSettings", "clearance_loss", "predictor_loss",
           "ray_weights", "regional_soft_minima", "soft_min", "trigger_loss"]
