"""The locomotion layer: one interface for every robot, taking body velocity commands at 50 Hz.

A robot adds its bodies to the scene's MjSpec, then runs inside the compiled model. `step`
advances physics by one control period (CONTROL_DT) and calls `on_substep` after every physics
substep, so the episode can check contacts at physics rate (collision = any positive contact
force between robot and obstacle in a substep; fall = base contact with the ground).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

CONTROL_DT = 0.02
"""Seconds per locomotion command (50 Hz)."""
ROOT_BODY = "base_link"
"""Name of every robot's root body: poses, ranges and the camera are taken from it."""


class Locomotion(Protocol):
    """A robot behind the fixed velocity-command interface (docs/format.md, section 7)."""

    name: str
    """'go2', 'go1' or 'base' (written into the run metadata)."""
    camera_height_m: float
    """Height of the depth camera above the ground (on the root body, looking along +x)."""
    camera_forward_m: float
    """Camera offset forward of the root along body x."""

    def attach(self, spec: mujoco.MjSpec) -> None:
        """Add the robot's bodies (root body named ROOT_BODY), actuators and options to `spec`."""

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Resolve ids in the compiled model; called once after compile."""

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, *, x: float, y: float,
              yaw: float) -> None:
        """Place the robot standing at (x, y, yaw) with zero velocity and reset its state."""

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, command: NDArray[np.float64],
             on_substep: Callable[[], None] | None = None) -> None:
        """Track body command (vx, vy, wz) for CONTROL_DT seconds of physics."""

    def pose(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """(x, y, yaw) of the root in the world."""

    def body_velocity(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """(vx, vy, wz) body-frame twist of the root."""

    def robot_body_ids(self) -> frozenset[int]:
        """Body ids that belong to the robot (for self-exclusion in ray casts and contacts)."""

    def base_geom_ids(self) -> frozenset[int]:
        """Geom ids whose contact with the ground means a fall (the trunk, not the feet)."""
