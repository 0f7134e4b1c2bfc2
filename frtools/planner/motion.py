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

from functools import lru_cache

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
_BELOW_NO_RETURN = float(np.nextafter(NO_RETURN_M, -np.inf))
"""The largest range below NO_RETURN_M: r <= it is r < NO_RETURN_M."""
_COS_SIN_J = np.stack([_COS_J, _SIN_J], axis=-1)
"""(J, 2) cos and sin of each bearing."""
_STEP = np.repeat(np.arange(C.K), C.J).reshape(C.K, C.J)
"""(K, J) the step index of each forecast range."""


def rollout(target: ArrayLike, previous: ArrayLike, *, config: PlannerConfig,
            steps: int = C.K) -> NDArray[np.float64]:
    """Positions over the horizon of candidate planar commands, body frame of now.

    target: (..., 2) vx, vy the candidate asks for; previous: (2,) the command issued last tick.
    Each component moves from `previous` toward `target` at the planner's rate limits (forward
    acceleration / deceleration, lateral acceleration), as the issued command would; yaw is
    neglected (the planner rolls out its 0.5 s horizon, frtools.evaluate.collisions 1.5 s).
    Returns (..., steps, 2) metres at each step of DT (the forecast's K steps by default).
    """
    tgt = np.asarray(target, dtype=np.float64)[..., None, :]  # (..., 1, 2)
    prev = np.asarray(previous, dtype=np.float64)[:2]
    rl = config.rate_limits
    gap = tgt - prev
    down, up = _reachable_change(rl.ax_accel, rl.ax_decel, rl.ay, steps)
    vel = prev + np.minimum(np.maximum(gap, down), up)  # (..., K, 2) at the end of each step
    out: NDArray[np.float64] = np.cumsum(vel, axis=-2) * C.DT
    return out


@lru_cache(maxsize=8)
def _reachable_change(ax_accel: float, ax_decel: float, ay: float, steps: int
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(steps, 2) the most negative and the most positive change of (vx, vy) reachable by each
    step's time, per set of rate limits and step count (read-only)."""
    t = np.arange(1, steps + 1) * C.DT
    up = np.array([ax_accel, ay]) * t[:, None]
    down = -(np.array([ax_decel, ay]) * t[:, None])
    return down, up


def obstacle_points(plan_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(K, J) forecast ranges -> (K, J, 2) end points in the body frame and (K, J) which exist."""
    r = np.asarray(plan_m, dtype=np.float64)
    points = np.stack([r * _COS_J, r * _SIN_J], axis=-1)
    return points, r < NO_RETURN_M


def conflict_time(positions: ArrayLike, plan_m: ArrayLike, *, radius_m: float,
                  static_points: ArrayLike | None = None) -> NDArray[np.float64]:
    """The first forecast time at which an obstacle point lies within `radius_m` of the robot.

    positions: (..., K, 2) from `rollout`; plan_m: (K, J) forecast ranges, step 1 first;
    static_points: (P, 2) body-frame points that stay where they are over the horizon (what
    has left the field of view, frtools.planner.memory), each a conflict only for a motion that
    brings the robot nearer to it than it is now. Returns (...) seconds in (0, K DT], inf where
    no step conflicts.
    """
    pos = np.asarray(positions, dtype=np.float64)
    times = _forecast_conflict(pos, np.asarray(plan_m, dtype=np.float64), radius_m)
    if static_points is None:
        return times
    fixed = np.asarray(static_points, dtype=np.float64).reshape(-1, 2)
    if not len(fixed):
        return times
    flat = pos.reshape(-1, C.K, 2)
    reach = float(np.sqrt((flat * flat).sum(axis=-1).max())) + radius_m
    fixed = fixed[np.hypot(fixed[:, 0], fixed[:, 1]) <= reach]
    if not len(fixed):
        return times
    d = flat[:, :, None, :] - fixed[None, None, :, :]  # (N, K, P, 2)
    d2 = (d * d).sum(axis=-1)
    # one already within the radius at the start conflicts only with motions that come nearer
    near = ((d2 <= radius_m * radius_m) & (d2 < (fixed * fixed).sum(axis=-1))).any(axis=-1)
    first = near.argmax(axis=-1)  # (N,) the earliest conflicting step
    hit = near[np.arange(near.shape[0]), first]
    fixed_t = np.where(hit, _T[first], np.inf).reshape(pos.shape[:-2])
    out: NDArray[np.float64] = np.minimum(times, fixed_t)
    return out


def _forecast_conflict(pos: NDArray[np.float64], r: NDArray[np.float64],
                       radius_m: float) -> NDArray[np.float64]:
    """conflict_time against the forecast's end points alone."""
    flat = np.ascontiguousarray(pos.reshape(-1, C.K, 2))
    x, y = flat[..., 0], flat[..., 1]  # (N, K)
    # only points some candidate can reach at their step count: the rest are dropped before
    # the pairwise distances (at the first steps the robot has hardly moved); a ray that saw
    # nothing (r >= NO_RETURN_M) has no point, so the bound stays below it
    reach = np.minimum(np.sqrt((x * x + y * y).max(axis=0)) + radius_m, _BELOW_NO_RETURN)
    mask = r <= reach[:, None]  # (K, J)
    if not mask.any():
        return np.full(pos.shape[:-2], np.inf)
    k = _STEP[mask]  # (P,) step of each point, ascending (boolean indexing is row-major)
    # x + iy: one gather and one subtraction give both components (the same floats)
    points = (r[..., None] * _COS_SIN_J).view(np.complex128)[..., 0][mask]  # (P,)
    # (N, P): each point against the robot at its own step
    d = points - flat.view(np.complex128)[..., 0][:, k]
    dx, dy = d.real, d.imag
    near = (dx * dx + dy * dy) <= radius_m * radius_m
    # the points come step by step, so a candidate's first near point is at its earliest
    # conflicting step
    first = near.argmax(axis=-1)
    hit = near[np.arange(near.shape[0]), first]
    times: NDArray[np.float64] = np.where(hit, _T[k[first]], np.inf).reshape(pos.shape[:-2])
    return times


__all__ = ["conflict_time", "obstacle_points", "rollout"]
