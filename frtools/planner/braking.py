"""The side of a braking slide: when the chosen corridor is blocked at the current pose, the
planner stops its forward motion and slides sideways, out of a forecast obstacle's path, behind
a blocker the range history sees moving across the corridor, around the nearer end of what
blocks it, or toward the freer side (frtools.planner.planner).

Shapes: M = 11 headings, K = 10 forecast steps, J = 90 bearings.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.planner.geometry import CORRIDOR_HALF_WIDTH, FORWARD, HEADINGS_RAD
from frtools.planner.geometry import tables as _tables
from frtools.planner.motion import NO_RETURN_M, obstacle_points

SIDE_TIE_M = 0.25
"""Free corridor lengths toward the two sides closer than this count as equal when choosing a
braking slide."""
BLOCK_DEPTH_M = 0.3
"""The returns that block a corridor: those within this of its nearest one, along it."""
DRIFT_MPS = 0.4
"""A blocking surface whose returns drift across the corridor faster than this (m/s) is moving:
the slide goes the other way, behind it. Measured on the go1 tune split's planner logs (seed 0,
persistence and Kalman, 0.2 s between the oldest and newest history frame): static scenes read
0.09 m/s at the median and above 0.3 m/s on 9-10 % of ticks (range noise); with a mover within
1.3 m in front, the drift's sign is the mover's on 88-94 % of the ticks it exceeds 0.3 m/s."""
DRIFT_BAND_M = 1.5
"""Returns further than this across the corridor's centre line are not part of its block."""


def brake_side(current: NDArray[np.float64], chosen: int, clearance: NDArray[np.float64],
               t: tuple[float, float, float], *, last_slide: float, lateral_mps: float,
               goal_bearing: float, drift_mps: float = math.nan,
               unseen: tuple[bool, bool] = (False, False), t_back: float | None = None,
               leave_following: bool = False) -> float:
    """+1 (left) or -1 (right): the side of a braking slide; 0: back away instead.

    Out of a forecast obstacle's path first, where standing still would meet it (backing away
    where that meets it later than either slide, else the slide whose rollout conflicts later;
    a mover coming at the robot head-on, or faster than it slides, is met by both slides);
    then on with the last tick's braking slide while that
    slide meets nothing (so the robot does not rock in front of a gap, nor between the two
    sides as its own slide changes the drift it sees); then behind a blocking surface that the
    range history sees moving across the corridor (`drift_mps`, from `block_drift`: the slide
    against its motion, so a crosser passes in front instead of being followed); then around
    the nearer end of what blocks the chosen corridor (a staggered gate closing it from the
    right ends on the left: its opening is there, not at its closed end against the corridor
    wall); then toward the side whose headings have the longer free corridor; then on in the
    direction of a sidestep under way, else toward the goal's side.

    current: (J,) observed field; clearance: (M, K) corridor clearance; t: the conflict times
    (s, inf for none) of the slides to the left, to the right and of standing still, rolled out
    from the last command (frtools/planner/motion.py); last_slide: the last tick's slide (+1 /
    -1, 0 when it was not braking); lateral_mps: the last command's vy; drift_mps: the blocking
    surface's velocity across the chosen heading (+ toward its left; NaN: unknown); unseen:
    whether the slides to the left and to the right meet a remembered point
    (frtools.planner.memory) within the horizon; t_back: the conflict time of backing away
    (None: the robot does not back away); leave_following: a kept slide that moves the way the
    blocking surface drifts is not kept (the drift rule then slides behind it)."""
    if math.isfinite(t[2]) and t_back is not None and t_back > max(t[0], t[1]):
        # standing still would be hit, and either slide sooner than backing away
        return 0.0
    if math.isfinite(t[2]) and t[0] != t[1]:
        # standing still would be hit: slide out of the path (a static corner beside the robot,
        # which stopping does not meet, is left to the rules below)
        return 1.0 if t[0] > t[1] else -1.0
    free = (math.isinf(t[0]) and not unseen[0], math.isinf(t[1]) and not unseen[1])
    side = _preferred_side(current, chosen, clearance, last_slide=last_slide, slide_free=free,
                           lateral_mps=lateral_mps, goal_bearing=goal_bearing, drift_mps=drift_mps,
                           leave_following=leave_following)
    if unseen[0 if side > 0 else 1] and free[1 if side > 0 else 0]:
        # that slide would meet what the robot passed and can no longer see; the other is free
        return -side
    return side


def _preferred_side(current: NDArray[np.float64], chosen: int, clearance: NDArray[np.float64], *,
                    last_slide: float, slide_free: tuple[bool, bool], lateral_mps: float,
                    goal_bearing: float, drift_mps: float, leave_following: bool = False) -> float:
    """brake_side's rules after the first: +1 / -1."""
    following = (leave_following and abs(drift_mps) > DRIFT_MPS
                 and (drift_mps > 0.0) == (last_slide > 0.0))
    if last_slide != 0.0 and slide_free[0 if last_slide > 0 else 1] and not following:
        # keep the braking slide of the last tick while it meets nothing: re-deciding every
        # tick from a field that changes as the robot slides makes it rock in front of a gap
        return last_slide
    if abs(drift_mps) > DRIFT_MPS:
        # it moves across the corridor: slide the other way, behind it, not along with it
        return -1.0 if drift_mps > 0.0 else 1.0
    side = _around_the_block(current, chosen)
    if side != 0.0:
        return side
    room = np.minimum(clearance[:, 0], clearance.min(axis=1))
    room_left, room_right = float(room[FORWARD + 1:].max()), float(room[:FORWARD].max())
    if abs(room_left - room_right) > SIDE_TIE_M:
        return 1.0 if room_left > room_right else -1.0
    if abs(lateral_mps) > 1e-6:
        return 1.0 if lateral_mps > 0.0 else -1.0
    return 1.0 if goal_bearing >= 0.0 else -1.0


def block_drift(history: NDArray[np.floating], poses: NDArray[np.floating], chosen: int) -> float:
    """Velocity (m/s) across heading `chosen` of what blocks its corridor, from the range history.

    The blocking returns are those of the newest frame within BLOCK_DEPTH_M, along the heading,
    of the corridor's nearest one and within DRIFT_BAND_M across it; the oldest frame is taken
    into the newest body frame by the odometry poses and its returns in the same band compared:
    the drift is the change of their mean lateral offset over the frames' time span. + toward
    the heading's left; NaN where nothing blocks the corridor or either frame has fewer than
    three such returns. history: (H, J) ranges, oldest first; poses: (H, 3) x, y, yaw of each.
    """
    frames = np.asarray(history, dtype=np.float64)
    pose = np.asarray(poses, dtype=np.float64)
    now = frames[-1]
    nearest = _corridor_nearest(now, chosen)
    if nearest is None:
        return math.nan
    d0 = float(nearest[0][nearest[1]])
    # the oldest frame's end points in the newest body frame
    dx, dy = pose[0, :2] - pose[-1, :2]
    c, s = math.cos(pose[-1, 2]), math.sin(pose[-1, 2])
    rel = float(pose[0, 2] - pose[-1, 2])
    old = frames[0]
    x_old = c * dx + s * dy + old * np.cos(C.BEARINGS_RAD + rel)
    y_old = -s * dx + c * dy + old * np.sin(C.BEARINGS_RAD + rel)
    points, seen = obstacle_points(now[None])  # the newest frame's end points
    heading = float(HEADINGS_RAD[chosen])
    ch, sh = math.cos(heading), math.sin(heading)

    def offset(x: NDArray[np.float64], y: NDArray[np.float64], valid: NDArray[np.bool_]) -> float:
        along, across = x * ch + y * sh, y * ch - x * sh
        band = valid & (np.abs(along - d0) <= BLOCK_DEPTH_M) & (np.abs(across) <= DRIFT_BAND_M)
        return float(across[band].mean()) if np.count_nonzero(band) >= 3 else math.nan

    span = (len(frames) - 1) * C.DT
    return (offset(points[0, :, 0], points[0, :, 1], seen[0])
            - offset(x_old, y_old, old < NO_RETURN_M)) / span


def _corridor_nearest(current: NDArray[np.float64], chosen: int
                      ) -> tuple[NDArray[np.float64], int] | None:
    """(each return's distance along heading `chosen`, the bearing index of the nearest return
    inside its corridor); None when the corridor holds no return."""
    tables = _tables(0.0)
    inside = tables.forward[chosen] & (current <= tables.max_range[chosen])
    if not inside.any():
        return None
    along: NDArray[np.float64] = current * tables.cos[chosen]
    return along, int(np.flatnonzero(inside)[np.argmin(along[inside])])


def _around_the_block(current: NDArray[np.float64], chosen: int) -> float:
    """+1 / -1: the side on which the surface blocking the chosen corridor ends nearer (within
    the field of view); 0 when it ends on neither side in view, or nothing blocks it.

    The blocking surface is the run of neighbouring returns, from the corridor's nearest one,
    that lie within BLOCK_DEPTH_M of it along the heading; it ends on a side where a return
    further away follows it before the edge of the field."""
    nearest = _corridor_nearest(current, chosen)
    if nearest is None:
        return 0.0
    along, j0 = nearest
    block = (along <= along[j0] + BLOCK_DEPTH_M) & (current < NO_RETURN_M)
    across = current * np.sin(C.BEARINGS_RAD - HEADINGS_RAD[chosen])
    ends_left = np.flatnonzero(~block[j0:])
    ends_right = np.flatnonzero(~block[j0::-1])
    # the slide that takes the corridor past each end: the end's lateral offset plus half a width
    left = (float(across[j0 + ends_left[0] - 1]) + CORRIDOR_HALF_WIDTH if ends_left.size
            else np.inf)
    right = (CORRIDOR_HALF_WIDTH - float(across[j0 - ends_right[0] + 1]) if ends_right.size
             else np.inf)
    if np.isinf(left) and np.isinf(right):
        return 0.0
    return 1.0 if left < right else -1.0


__all__ = ["BLOCK_DEPTH_M", "DRIFT_BAND_M", "DRIFT_MPS", "SIDE_TIE_M", "block_drift", "brake_side"]
