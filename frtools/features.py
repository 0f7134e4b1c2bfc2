"""Context features a_t (eq. aux) and the analytic labels (docs/format.md, sections 2-3).

These are the only definitions: the dataset builder, the trainer's checks, the forecasters and
replay-eval all call them. Everything is vectorised over any leading batch dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C


def closing_rates(prev_ranges: ArrayLike, ranges: ArrayLike) -> NDArray[np.float64]:
    """Per-bearing closing rate (R_{t-1} - R_t) / DT clipped to [0, RATE_CLIP] m/s.

    prev_ranges, ranges: (..., J) metres. Returns (..., J).
    """
    prev = np.asarray(prev_ranges, dtype=np.float64)
    cur = np.asarray(ranges, dtype=np.float64)
    return np.clip((prev - cur) / C.DT, 0.0, C.RATE_CLIP)


def time_to_contact(ranges: ArrayLike, rates: ArrayLike) -> NDArray[np.float64]:
    """Per-bearing R / rate clipped at TAU_CLIP s; TAU_CLIP for a ray that is not closing."""
    r = np.asarray(ranges, dtype=np.float64)
    rate = np.asarray(rates, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(rate > 0.0, r / np.where(rate > 0.0, rate, 1.0), C.TAU_CLIP)
    return np.minimum(tau, C.TAU_CLIP)


def context_features(history: ArrayLike, *, vx: ArrayLike, vy: ArrayLike,
                     yaw: ArrayLike) -> NDArray[np.float32]:
    """a_t = [vx, vy (m/s / 1, clipped to +-3), sin yaw, cos yaw, tau_min / 10.5, rdot_max].

    history: (..., HISTORY, J) observed fields, oldest first (only the last two are used).
    vx, vy: (...) body-frame velocity from odometry, m/s; yaw: (...) rad.
    Returns (..., 6) float32.
    """
    h = np.asarray(history, dtype=np.float64)
    rates = closing_rates(h[..., -2, :], h[..., -1, :])
    tau = time_to_contact(h[..., -1, :], rates)
    yaw = np.asarray(yaw, dtype=np.float64)
    out = np.stack(
        np.broadcast_arrays(
            np.clip(np.asarray(vx, dtype=np.float64), -C.VEL_CLIP, C.VEL_CLIP),
            np.clip(np.asarray(vy, dtype=np.float64), -C.VEL_CLIP, C.VEL_CLIP),
            np.sin(yaw), np.cos(yaw),
            tau.min(axis=-1) / C.TAU_CLIP,
            rates.max(axis=-1),
        ),
        axis=-1,
    )
    return out.astype(np.float32)


def encounter_label(future: ArrayLike) -> NDArray[np.bool_]:
    """Any future label range below ENCOUNTER_RANGE. future: (..., K, J) -> (...)."""
    f = np.asarray(future)
    hit: NDArray[np.bool_] = np.asarray((f < C.ENCOUNTER_RANGE).any(axis=(-2, -1)))
    return hit


def encounter_risk(minimum_m: ArrayLike, *, scale_m: float) -> NDArray[np.float64]:
    """The graded encounter: sigmoid((ENCOUNTER_RANGE - minimum) / scale_m), float64, the shape
    of `minimum_m`; 0.5 at the encounter range. The planner's analytic risk of a field (its
    minimum) and the risk calibration's target (the later geometry's minimum)."""
    z = (C.ENCOUNTER_RANGE - np.asarray(minimum_m, dtype=np.float64)) / scale_m
    risk: NDArray[np.float64] = 1.0 / (1.0 + np.exp(-z))
    return risk


def trigger_label(future: ArrayLike) -> NDArray[np.bool_]:
    """Center minimum over the horizon < TRIGGER_CENTER, or overall minimum <= TRIGGER_OVERALL.

    future: (..., K, J) -> (...).
    """
    f = np.asarray(future)
    center_min = f[..., C.CENTER].min(axis=(-2, -1))
    overall_min = f.min(axis=(-2, -1))
    fired: NDArray[np.bool_] = np.asarray((center_min < C.TRIGGER_CENTER)
                                          | (overall_min <= C.TRIGGER_OVERALL))
    return fired
