"""Controllers the recorder can drive a scene with, and `make_controller` to pick one by name.

`goal_seek` steers toward the goal at about the scene's cruise speed, with a small reactive push
away from close ranges and seeded command perturbations (so that recorded data covers varied
speeds and headings). It uses online inputs only: odometry, the goal and the observed ranges.
The planner (frtools.planner.controller.PlannerController) is the other implementation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from frtools import constants as C
from frtools.errors import UsageError
from frtools.sim.control import ControlOutput, Controller, Observation, Privileged
from frtools.sim.scenes import Scene

CONTROLLERS = ("goal_seek", "planner")

HEADING_GAIN = 2.0
"""wz per radian of heading error."""
WZ_MAX = 1.5
"""Largest yaw rate command, rad/s (the go2 policy tracks about 1 rad/s cleanly)."""
CRUISE_FRACTION = (0.85, 1.0)
"""Each episode drives at this fraction of the scene's cruise speed, drawn per seed."""
GOAL_SLOWDOWN_M = 1.0
"""Forward speed is capped at (distance to goal) / this, so the robot does not overshoot."""
PERTURB_EVERY_S = 0.5
"""A new random command offset every this many seconds ..."""
PERTURB_SIGMA = np.array([0.12, 0.12, 0.25])
"""... with these standard deviations (vx m/s, vy m/s, wz rad/s) ..."""
PERTURB_SMOOTHING = 0.2
"""... approached by this fraction per 20 Hz tick (a smooth, not stepped, perturbation)."""
AVOID_RANGE_M = 1.5
"""Rays closer than this push the robot sideways and slow it."""
AVOID_GAIN = np.array([0.9, 1.2])
"""Lateral m/s and yaw rad/s per unit of summed closeness."""


class GoalSeek:
    """Goal seeking with a reactive push and seeded command perturbations."""

    name = "goal_seek"
    forecaster: str | None = None
    privileged = False

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)
        self._cruise = 1.0
        self._offset = np.zeros(3)
        self._target = np.zeros(3)
        self._next_draw_s = 0.0
        self._sin_b = np.sin(C.BEARINGS_RAD)

    def reset(self, *, scene: Scene, seed: int) -> None:
        """Draw the episode's cruise speed and start the perturbation stream from `seed`."""
        self._rng = np.random.default_rng(seed)
        lo, hi = CRUISE_FRACTION
        self._cruise = min(scene.cruise_speed_mps * float(self._rng.uniform(lo, hi)), C.VX_MAX)
        self._offset[:] = 0.0
        self._target[:] = 0.0
        self._next_draw_s = 0.0

    def act(self, obs: Observation, privileged: Privileged | None = None) -> ControlOutput:
        """The command for the next 0.05 s (body frame, within VX_MAX / VY_MAX / WZ_MAX)."""
        if obs.t_s >= self._next_draw_s:
            self._target = PERTURB_SIGMA * self._rng.standard_normal(3)
            self._next_draw_s = obs.t_s + PERTURB_EVERY_S
        self._offset += PERTURB_SMOOTHING * (self._target - self._offset)

        x, y, yaw = obs.pose
        dx, dy = obs.goal[0] - x, obs.goal[1] - y
        dist = math.hypot(dx, dy)
        err = math.remainder(math.atan2(dy, dx) - yaw, 2 * math.pi)
        vx = min(self._cruise, dist / GOAL_SLOWDOWN_M) * max(math.cos(err), 0.0)
        wz = HEADING_GAIN * err
        vy = 0.0

        ranges = obs.history[-1].astype(np.float64)
        closeness = np.clip((AVOID_RANGE_M - ranges) / AVOID_RANGE_M, 0.0, 1.0)
        if closeness.any():
            # Obstacles on the left (positive bearing) push right, and vice versa.
            side = float(closeness @ self._sin_b) / 10.0
            vy -= AVOID_GAIN[0] * side
            wz -= AVOID_GAIN[1] * side
            front = float(ranges[C.CENTER].min())
            vx *= min(max((front - 0.5) / (AVOID_RANGE_M - 0.5), 0.25), 1.0)

        cmd = np.array([vx, vy, wz]) + self._offset
        cmd = np.clip(cmd, (0.0, -C.VY_MAX, -WZ_MAX), (C.VX_MAX, C.VY_MAX, WZ_MAX))
        return ControlOutput(command=cmd)


def make_controller(name: str, *, forecaster: str | None = None,
                    model_path: Path | None = None) -> Controller:
    """A controller by name: 'goal_seek', or 'planner' with a forecaster (and model)."""
    if name == "goal_seek":
        if forecaster is not None or model_path is not None:
            raise UsageError("--forecaster and --model need --controller planner")
        return GoalSeek()
    if name == "planner":
        # PLANNER: return frtools.planner.controller.PlannerController(forecaster=..., ...).
        raise UsageError("--controller planner is not available yet in this version")
    raise UsageError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")


__all__ = ["CONTROLLERS", "GoalSeek", "make_controller"]
