"""Controllers the recorder can drive a scene with, and `make_controller` to pick one by name.

`goal_seek` faces the goal and translates at about the scene's cruise speed along the heading
nearest the goal whose footprint-wide corridor in the observed range field is open, slowing as
that corridor shortens, with seeded command perturbations (so that recorded data covers varied
speeds and headings). It uses online inputs only: odometry, the goal and the observed ranges.
The planner (frtools.planner.controller.PlannerController) is the other implementation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from frtools import constants as C
from frtools.core.control import Controller, ControlOutput, Observation, Privileged
from frtools.core.scene import Scene
from frtools.errors import UsageError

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
PERTURB_SIGMA = np.array([0.08, 0.08, 0.2])
"""... with these standard deviations (vx m/s, vy m/s, wz rad/s) ..."""
PERTURB_SMOOTHING = 0.2
"""... approached by this fraction per 20 Hz tick (a smooth, not stepped, perturbation)."""
COMMAND_ACCEL = np.array([1.5, 1.5, 4.0])
"""The command changes by at most this per second (vx, vy m/s^2, wz rad/s^2): legged
locomotion falls on step commands near its speed limit."""
CORRIDOR_HALF_M = C.R_ROBOT + 0.1
"""Half width of the corridor checked along a translation heading: footprint plus a margin."""
NEED_RANGE_M = 2.0
"""A heading is open if its corridor is free this far (or to the goal, if nearer)."""
SLOW_RANGE_M = (0.5, 2.0)
"""Speed ramps from 0 to full as the free corridor length grows over this interval."""
BACK_OFF_MPS = 0.3
"""Reverse speed when no heading has even SLOW_RANGE_M[0] of free corridor."""
TURN_IN_PLACE_RAD = math.radians(60.0)
"""A goal further off the heading than this is turned toward first (the field sees +-45 deg)."""


class GoalSeek:
    """Goal seeking along open headings, with seeded command perturbations."""

    name = "goal_seek"
    forecaster: str | None = None
    privileged = False

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)
        self._cruise = 1.0
        self._offset = np.zeros(3)
        self._target = np.zeros(3)
        self._next_draw_s = 0.0
        self._last = np.zeros(3)

    def reset(self, *, scene: Scene, seed: int) -> None:
        """Draw the episode's cruise speed and start the perturbation stream from `seed`."""
        self._rng = np.random.default_rng(seed)
        lo, hi = CRUISE_FRACTION
        self._cruise = min(scene.cruise_speed_mps * float(self._rng.uniform(lo, hi)), C.VX_MAX)
        self._offset[:] = 0.0
        self._target[:] = 0.0
        self._next_draw_s = 0.0
        self._last = np.zeros(3)

    def act(self, obs: Observation, privileged: Privileged | None = None) -> ControlOutput:
        """The command for the next 0.05 s (body frame, within VX_MAX / VY_MAX / WZ_MAX)."""
        # Three-vectors as Python floats: the same IEEE arithmetic as numpy's, without the cost
        # of a numpy call per operation.
        if obs.t_s >= self._next_draw_s:
            self._target = PERTURB_SIGMA * self._rng.standard_normal(3)
            self._next_draw_s = obs.t_s + PERTURB_EVERY_S
        offset = [o + PERTURB_SMOOTHING * (t - o)
                  for o, t in zip(self._offset.tolist(), self._target.tolist(), strict=True)]
        self._offset[:] = offset

        x, y, yaw = obs.pose.tolist()
        goal_x, goal_y = obs.goal.tolist()
        dx, dy = goal_x - x, goal_y - y
        dist = math.hypot(dx, dy)
        err = math.remainder(math.atan2(dy, dx) - yaw, 2 * math.pi)
        speed = min(self._cruise, dist / GOAL_SLOWDOWN_M)
        # Face the goal; translate along the open heading nearest to it (the robot can strafe),
        # so that what it is avoiding stays in view.
        wz = HEADING_GAIN * err
        if abs(err) > TURN_IN_PLACE_RAD:
            vx, vy = 0.2 * speed, 0.0
        else:
            free = corridor_free(obs.history[-1].astype(np.float64))
            open_ = free >= min(NEED_RANGE_M, dist)
            if open_.any():
                cost = np.abs(C.BEARINGS_RAD - err) + np.where(open_, 0.0, np.inf)
                j = int(np.argmin(cost))
            else:
                j = int(np.argmax(free))
            lo, hi = SLOW_RANGE_M
            free_j = float(free[j])
            if free_j < lo:
                vx, vy = -BACK_OFF_MPS, 0.0
            else:
                v = speed * min((free_j - lo) / (hi - lo), 1.0)
                heading = float(C.BEARINGS_RAD[j])
                vx, vy = v * math.cos(heading), v * math.sin(heading)

        last = self._last.tolist()
        new = []
        for k, value in enumerate((vx, vy, wz)):
            wanted = min(max(value + offset[k], _CMD_LOW[k]), _CMD_HIGH[k])
            new.append(last[k] + min(max(wanted - last[k], -_CMD_STEP[k]), _CMD_STEP[k]))
        self._last = np.array(new)
        return ControlOutput(command=self._last.copy())


_CMD_LOW = (-BACK_OFF_MPS, -C.VY_MAX, -WZ_MAX)
_CMD_HIGH = (C.VX_MAX, C.VY_MAX, WZ_MAX)
_CMD_STEP = tuple((COMMAND_ACCEL * C.DT).tolist())
"""The command's bounds and its largest change per 20 Hz tick (vx, vy, wz)."""
_DELTA = C.BEARINGS_RAD[None, :] - C.BEARINGS_RAD[:, None]
_COS_DELTA = np.cos(_DELTA)
_ABS_SIN_DELTA = np.abs(np.sin(_DELTA))
"""(heading, ray) angle between each candidate heading and each ray of the field."""


def corridor_free(ranges: np.ndarray) -> np.ndarray:
    """(J,) free length (m) of a footprint-wide corridor along each bearing of the field.

    ranges: (J,) observed field, metres. A return blocks a corridor if it lies ahead within
    CORRIDOR_HALF_M of its axis; rays without a return (R_MAX) block nothing, so only the rays
    with a return are compared (none: every corridor is free to R_MAX).
    """
    hit = np.flatnonzero(ranges < C.R_MAX)
    if len(hit) == 0:
        return np.full(len(ranges), C.R_MAX)
    r = ranges[hit][None, :]
    along = r * _COS_DELTA[:, hit]
    across = r * _ABS_SIN_DELTA[:, hit]
    blocks = (across < CORRIDOR_HALF_M) & (along > 0.0)
    free: np.ndarray = np.minimum(np.where(blocks, along, C.R_MAX).min(axis=1), C.R_MAX)
    return free


def make_controller(name: str, *, forecaster: str | None = None,
                    model_path: Path | None = None, perturb: bool = False,
                    planner_config: Path | None = None) -> Controller:
    """A controller by name: 'goal_seek', or 'planner' with a forecaster (and model);
    `perturb` is the planner's data-collection mode (frtools.planner.controller);
    `planner_config` a planner TOML file to use instead of pipelines/planner.toml."""
    if name == "goal_seek":
        if forecaster is not None or model_path is not None or perturb \
                or planner_config is not None:
            raise UsageError("--forecaster, --model, --perturb and --planner-config need "
                             "--controller planner")
        return GoalSeek()
    if name == "planner":
        from frtools.planner.config import load_planner_config
        from frtools.planner.controller import PlannerController

        if forecaster is None:
            raise UsageError("--controller planner needs --forecaster "
                             "(persistence, kalman, futureray or oracle)")
        if model_path is not None and forecaster != "futureray":
            raise UsageError(f"--model is for --forecaster futureray, not {forecaster!r}")
        config = None if planner_config is None else load_planner_config(planner_config)
        return PlannerController(forecaster=forecaster, model_path=model_path,
                                 perturb=perturb, config=config)
    raise UsageError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")


__all__ = ["CONTROLLERS", "GoalSeek", "make_controller"]
