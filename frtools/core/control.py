"""The controller interface the recorder drives at 20 Hz; the planner is one implementation.

Online inputs are only what a robot has: the observed range history, odometry and the goal.
Privileged simulator state reaches a controller only if it declares `privileged = True` (the
oracle forecaster, labelled as such everywhere); it is never used by a reported method.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from frtools.core.scene import Scene


@dataclass(frozen=True)
class Observation:
    """What a controller sees at one 20 Hz tick."""

    t_s: float
    """Episode time, seconds."""
    history: NDArray[np.float32]
    """(HISTORY, J) observed range fields (/frtools/ranges), oldest first, metres."""
    pose: NDArray[np.float64]
    """(3,) x, y, yaw from odometry (world frame)."""
    twist: NDArray[np.float64]
    """(3,) vx, vy, wz body-frame from odometry."""
    goal: NDArray[np.float64]
    """(2,) goal x, y (world frame)."""


@dataclass(frozen=True)
class Privileged:
    """Simulator state for privileged controllers (oracle) only."""

    scene: Scene
    t_s: float
    future_poses: NDArray[np.float64] | None = None
    """(K, 3) the robot's later logged poses (x, y, yaw at t + k DT). Only offline replay knows
    them; the oracle then casts from them (the labels' own definition), else from the current
    pose (closed loop)."""


@dataclass(frozen=True)
class ForecastRecord:
    """The forecast a controller used, logged on /frtools/forecast."""

    forecaster: str
    ranges: NDArray[np.float32]
    """(K, J) metres, step 1 first."""
    risk: float
    used: bool


@dataclass(frozen=True)
class DecisionRecord:
    """A planner decision, logged on /frtools/planner (see messages.planner_decision)."""

    fields: dict[str, Any]
    """Keyword arguments of messages.planner_decision, without t_ns."""


@dataclass(frozen=True)
class ControlOutput:
    """A controller's answer at one tick."""

    command: NDArray[np.float64]
    """(3,) vx, vy, wz body-frame command after the controller's own limits."""
    forecast: ForecastRecord | None = None
    decision: DecisionRecord | None = None


class Controller(Protocol):
    """Drives a scene from observations at 20 Hz."""

    name: str
    """'goal_seek', 'planner', ... (the log name's <controller>)."""
    forecaster: str | None
    """Forecaster name for planner-driven runs (the log name's <forecaster>), else None."""
    privileged: bool
    """True only for controllers that read simulator state (oracle)."""

    def reset(self, *, scene: Scene, seed: int) -> None:
        """Start an episode."""

    def act(self, obs: Observation, privileged: Privileged | None = None) -> ControlOutput:
        """The command for the next 0.05 s."""


__all__ = ["ControlOutput", "Controller", "DecisionRecord", "ForecastRecord", "Observation",
           "Privileged"]
