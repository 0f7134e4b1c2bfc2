"""What the robot saw and can no longer see: range returns that have left the field of view.

The range field covers +-45 deg, so an obstacle the robot passes closely leaves the field while it
is still beside the robot, and a diagonal or sideways motion (a 45 deg heading, a braking slide)
can then sweep the body's flank or rear quarter into it. The paper's corridor test cannot see
that: half of an edge heading's corridor lies outside the field. `FieldMemory` keeps, in the
odometry frame, each near return as it was last seen inside the field; a remembered point back
inside the field is dropped (the current field sees it again or sees past it, so a mover that
has gone is not remembered), and one older than `horizon_s` or further than `range_m` is
forgotten. `recall` gives the remembered points in the current body frame; the planner takes
them as static obstacles in every forecast step's corridor clearance and in the conflict test
of its braking slides and of backing away (frtools.planner.planner.decide).

Deterministic: the same frames and poses in the same order give the same memory, so planner
replay rebuilds it from a log's ticks.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.planner.config import PlannerConfig
from frtools.planner.geometry import COS_H, SIN_H, slide_targets
from frtools.planner.motion import conflict_time, rollout

_HALF_RAD = math.radians(C.FIELD_HALF_DEG)
_COS_J = np.cos(C.BEARINGS_RAD)
_SIN_J = np.sin(C.BEARINGS_RAD)
NO_POINTS = np.zeros((0, 2))
"""(0, 2): nothing remembered."""
_EMPTY_PLAN = np.full((C.K, C.J), C.R_MAX)
"""A forecast that sees nothing: the conflict test against remembered points alone."""


class FieldMemory:
    """Returns that have left the +-45 deg field, in the odometry frame, with when last seen."""

    def __init__(self, *, horizon_s: float, range_m: float) -> None:
        self.horizon_s = float(horizon_s)
        """A point not seen inside the field for longer than this (s) is forgotten."""
        self.range_m = float(range_m)
        """Returns further than this (m) are not remembered, nor points that end up further."""
        self._xy = np.zeros((0, 2))
        self._t = np.zeros(0)
        self._outside = NO_POINTS
        """The remembered points in the body frame of the last update (all outside the field)."""

    @classmethod
    def of(cls, config: PlannerConfig) -> FieldMemory | None:
        """The memory a planner config asks for ([memory]); None where horizon_s is 0 (off)."""
        m = config.memory
        return cls(horizon_s=m.horizon_s, range_m=m.range_m) if m.horizon_s > 0.0 else None

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self._xy = np.zeros((0, 2))
        self._t = np.zeros(0)
        self._outside = NO_POINTS

    def update(self, current: ArrayLike, pose: ArrayLike, t_s: float) -> None:
        """Take in one tick's observed field (J,) at odometry pose (x, y, yaw) and time t_s."""
        x, y, yaw = (float(v) for v in np.asarray(pose, dtype=np.float64))
        body = _to_body(self._xy, (x, y, yaw))
        r = np.hypot(body[:, 0], body[:, 1])
        keep = ((np.abs(np.arctan2(body[:, 1], body[:, 0])) > _HALF_RAD) & (r <= self.range_m)
                & (t_s - self._t <= self.horizon_s))
        ranges = np.asarray(current, dtype=np.float64)
        near = ranges <= self.range_m
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by = ranges[near] * _COS_J[near], ranges[near] * _SIN_J[near]
        seen = np.stack([x + c * bx - s * by, y + s * bx + c * by], axis=-1)
        self._xy = np.concatenate([self._xy[keep], seen])
        self._t = np.concatenate([self._t[keep], np.full(len(seen), float(t_s))])
        # what was kept is outside the field, and this tick's returns are all inside it
        self._outside = body[keep]

    def recall(self) -> NDArray[np.float64]:
        """(P, 2) the remembered points outside the field, in the body frame of the last update."""
        return self._outside


def remembered_clearance(points_m: NDArray[np.float64], *,
                         half_width_m: float) -> NDArray[np.float64]:
    """(P, 2) body-frame obstacle points -> (M,) the corridor clearance they leave each heading:
    the nearest one's distance along the heading among those ahead of the robot and within
    half_width_m of its line; R_MAX where none."""
    x, y = points_m[:, 0], points_m[:, 1]
    along = np.outer(COS_H, x) + np.outer(SIN_H, y)  # (M, P)
    across = np.outer(COS_H, y) - np.outer(SIN_H, x)
    inside = (along > 0.0) & (np.abs(across) <= half_width_m)
    clearance: NDArray[np.float64] = np.minimum.reduce(along, axis=-1, where=inside,
                                                       initial=C.R_MAX)
    return clearance


def unseen_conflicts(points_m: NDArray[np.float64], command: NDArray[np.float64], *,
                     brake_yield: float, backoff: float, config: PlannerConfig
                     ) -> tuple[tuple[bool, bool], float]:
    """Whether the braking slides to the left and to the right meet a remembered point within
    the horizon, and the conflict time (s, inf for none) of backing away at `backoff`, each
    rolled out from the last command (frtools.planner.motion)."""
    targets = np.vstack([slide_targets(brake_yield)[:2], [[-backoff, 0.0]]])
    t = conflict_time(rollout(targets, command, config=config), _EMPTY_PLAN,
                      radius_m=config.yielding.conflict_radius_m, static_points=points_m)
    return (bool(np.isfinite(t[0])), bool(np.isfinite(t[1]))), float(t[2])


def _to_body(xy: NDArray[np.float64], pose: tuple[float, float, float]) -> NDArray[np.float64]:
    """(P, 2) odometry-frame points -> the body frame of pose (x, y, yaw)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = xy[:, 0] - pose[0], xy[:, 1] - pose[1]
    out: NDArray[np.float64] = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)
    return out


__all__ = ["NO_POINTS", "FieldMemory", "remembered_clearance", "unseen_conflicts"]
