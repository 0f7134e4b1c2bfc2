"""Where each candidate command takes the robot over the horizon, and whether the forecast puts an
obstacle there: the planner's test of a candidate against a mover's predicted path.

The corridor clearance of the paper is measured from the current pose, so a robot that stops in
a crossing mover's path keeps a free corridor ahead until the mover walks into its flank. Here
each candidate (a heading and a speed along it, stopping included) is rolled out over the K steps
from the previous command under the planner's rate limits, and every forecast step's obstacle
points (the range field's end points in the current body frame) are checked against the robot's
position at that step. A candidate whose footprint an obstacle reaches within the horizon is in
*conflict*; the earlier, the worse. Vectorised over candidates x steps x bearings.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.planner.config import PlannerConfig

_COS_J = np.cos(C.BEARINGS_RAD)
_SIN_J = np.sin(C.BEARINGS_RAD)
_T = C.FUTURE_STEPS * C.DT
"""(K,) time of each forecast step, s."""
NO_RETURN_M = C.R_MAX - 1e-3
"""A ray at R_MAX saw nothing: it has no end point."""


def rollout(target: ArrayLike, previous: ArrayLike, *, config: PlannerConfig) -> NDArray[np.float64]:
    """Positions over the horizon of candidate planar commands, body frame of now.

    target: (..., 2) vx, vy the candidate asks for; previous: (2,) the command issued last tick.
    Each component moves from `previous` toward `target` at the planner's rate limits (forward
    acceleration / deceleration, lateral acceleration), as the issued command would; yaw is
    neglected over the 0.5 s horizon. Returns (..., K, 2) metres at each forecast step.
    """
    tgt = np.asarray(target, dtype=np.float64)[..., None, :]  # (..., 1, 2)
    prev = np.asarray(previous, dtype=np.float64)[:2]
    rl = config.rate_limits
    gap = tgt - prev
    up = np.array([rl.ax_accel, rl.ay]) * _T[:, None]  # (K, 2) the change reachable by t_k
    down = np.array([rl.ax_decel, rl.ay]) * _T[:, None]
    vel = prev + np.clip(gap, -down, up)  # (..., K, 2) velocity at the end of each step
    out: NDArray[np.float64] = np.cumsum(vel, axis=-2) * C.DT
    return out


def obstacle_points(plan_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(K, J) forecast ranges -> (K, J, 2) end points in the body frame and (K, J) which exist."""
    r = np.asarray(plan_m, dtype=np.float64)
    points = np.stack([r * _COS_J, r * _SIN_J], axis=-1)
    return points, r < NO_RETURN_M


def conflict_time(positions: ArrayLike, plan_m: ArrayLike, *,
                  radius_m: float) -> NDArray[np.float64]:
    """The first forecast time at which an obstacle point lies within `radius_m` of the robot.

    positions: (..., K, 2) from `rollout`; plan_m: (K, J) forecast ranges, step 1 first.
    Returns (...) seconds in (0, K DT], inf where no step conflicts.
    """
    pos = np.asarray(positions, dtype=np.float64)
    points, exists = obstacle_points(plan_m)
    dx = points[..., 0] - pos[..., 0:1]  # (..., K, J)
    dy = points[..., 1] - pos[..., 1:2]
    near = ((dx * dx + dy * dy) <= radius_m * radius_m) & exists
    hit = near.any(axis=-1)  # (..., K)
    first = np.where(hit.any(axis=-1), hit.argmax(axis=-1), -1)
    times: NDArray[np.float64] = np.where(first >= 0, _T[np.maximum(first, 0)], np.inf)
    return times


__all__ = ["conflict_time", "obstacle_points", "rollout"]
