"""The side of a braking slide: when the chosen corridor is blocked at the current pose, the
planner stops its forward motion and slides sideways, out of a forecast obstacle's path, around
the nearer end of what blocks the corridor, or toward the freer side (frtools.planner.planner).

Shapes: M = 11 headings, K = 10 forecast steps, J = 90 bearings.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.planner.geometry import CORRIDOR_HALF_WIDTH, FORWARD, HEADINGS_RAD
from frtools.planner.geometry import tables as _tables

SIDE_TIE_M = 0.25
"""Free corridor lengths toward the two sides closer than this count as equal when choosing a
braking slide."""
BLOCK_DEPTH_M = 0.3
"""The returns that block a corridor: those within this of its nearest one, along it."""


def brake_side(current: NDArray[np.float64], chosen: int, clearance: NDArray[np.float64],
               t: tuple[float, float, float], *, last_slide: float, lateral_mps: float,
               goal_bearing: float) -> float:
    """+1 (left) or -1 (right): the side of a braking slide.

    Out of a forecast obstacle's path first, where standing still would meet it (the slide
    whose rollout conflicts later); then on with the last tick's braking slide while that
    slide meets nothing (so the robot does not rock in front of a gap); then around the nearer
    end of what blocks the chosen corridor (a staggered gate closing it from the right ends on
    the left: its opening is there, not at its closed end against the corridor wall); then
    toward the side whose headings have the longer free corridor; then on in the direction of
    a sidestep under way, else toward the goal's side.

    current: (J,) observed field; clearance: (M, K) corridor clearance; t: the conflict times
    (s, inf for none) of the slides to the left, to the right and of standing still, rolled out
    from the last command (frtools/planner/motion.py); last_slide: the last tick's slide (+1 /
    -1, 0 when it was not braking); lateral_mps: the last command's vy."""
    if math.isfinite(t[2]) and t[0] != t[1]:
        # standing still would be hit: slide out of the path (a static corner beside the robot,
        # which stopping does not meet, is left to the rules below)
        return 1.0 if t[0] > t[1] else -1.0
    if last_slide != 0.0 and math.isinf(t[0 if last_slide > 0 else 1]):
        # keep the braking slide of the last tick while it meets nothing: re-deciding every
        # tick from a field that changes as the robot slides makes it rock in front of a gap
        return last_slide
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


def _around_the_block(current: NDArray[np.float64], chosen: int) -> float:
    """+1 / -1: the side on which the surface blocking the chosen corridor ends nearer (within
    the field of view); 0 when it ends on neither side in view, or nothing blocks it.

    The blocking surface is the run of neighbouring returns, from the corridor's nearest one,
    that lie within BLOCK_DEPTH_M of it along the heading; it ends on a side where a return
    further away follows it before the edge of the field."""
    tables = _tables(0.0)
    inside = tables.forward[chosen] & (current <= tables.max_range[chosen])
    if not inside.any():
        return 0.0
    along = current * tables.cos[chosen]
    j0 = int(np.flatnonzero(inside)[np.argmin(along[inside])])
    block = (along <= along[j0] + BLOCK_DEPTH_M) & (current < C.R_MAX - 1e-3)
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


__all__ = ["BLOCK_DEPTH_M", "SIDE_TIE_M", "brake_side"]
