"""The planner's two hystereses: the risk speed profile and the commitment to a heading.

A score that flickers around its threshold must not toggle the speed cap at every dip, and a
forecast whose late steps jitter from tick to tick (the Kalman rollout's) must not swing the
heading to another one and back within a few ticks. Both are pure functions of one tick's values
and what the previous tick carried (frtools.planner.planner.PlannerState).
"""

from __future__ import annotations

import math

from frtools import constants as C
from frtools.planner.config import PlannerConfig

NO_PENDING = -1
"""No heading is waiting to be committed to."""


def speed_profile(risk: float, risk_threshold: float, held_level: float, was_on: bool, *,
                  config: PlannerConfig) -> tuple[float, bool]:
    """The risk-dependent speed profile with hysteresis: (held risk level, profile on).

    The level is the risk, or the previous level `held_level` decayed with risk_memory_s if that
    is higher; the profile turns on when the risk reaches its threshold and off only when the
    held level has fallen below release_fraction x threshold, so a score flickering around the
    threshold keeps it on instead of releasing the speed cap at every dip."""
    s = config.speed
    level = max(float(risk), held_level * math.exp(-C.DT / s.risk_memory_s))
    if risk >= risk_threshold:
        return level, True
    return level, was_on and level >= s.risk_release_fraction * risk_threshold


def commit_heading(best: int, previous: int, pending: int, *, leave_now: bool,
                   confirm: bool) -> tuple[int, int]:
    """(the heading to take, the heading left pending for the next tick).

    With `confirm`, the robot keeps its heading on the first tick that another one beats it and
    takes the best one on the second tick running that its heading is not the best, or at once
    where its heading must be left now (`leave_now`: its corridor is predicted or currently in
    proximity, or its motion meets a forecast obstacle): a heading that wins one tick only is a
    flicker. Without `confirm` the best heading is always taken (the paper's argmax)."""
    if best == previous or not confirm or leave_now or pending != NO_PENDING:
        return best, NO_PENDING
    return previous, best


__all__ = ["NO_PENDING", "commit_heading", "speed_profile"]
