"""Shared helpers for the simulation tests: hand-built scenes and a constant-command controller."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from frtools.core.control import ControlOutput, Observation, Privileged
from frtools.core.scene import Obstacle, Scene


def _hand_scene(*obstacles: Obstacle, start: tuple[float, float, float] = (0.0, 0.0, 0.0),
               goal: tuple[float, float] = (20.0, 0.0)) -> Scene:
    """A scene with exactly these obstacles (the goal far enough not to end the episode)."""
    return Scene(scene_id="test-train-0000", cohort="demo", split="train", index=0,
                 family="static_sparse", stratum="static", start=start, goal=goal,
                 obstacles=obstacles, seed=7, cruise_speed_mps=1.8)


class ConstantCommand:
    """A controller that always sends the same body command."""

    name = "constant"
    forecaster = None
    privileged = False

    def __init__(self, vx: float, vy: float = 0.0, wz: float = 0.0) -> None:
        self.command = np.array([vx, vy, wz])
        self.observations: list[Observation] = []

    def reset(self, *, scene: Scene, seed: int) -> None:
        self.observations = []

    def act(self, obs: Observation, privileged: Privileged | None = None) -> ControlOutput:
        self.observations.append(obs)
        return ControlOutput(command=self.command.copy())


@pytest.fixture
def hand_scene() -> Callable[..., Scene]:
    """hand_scene(*obstacles, start=, goal=) -> Scene."""
    return _hand_scene


@pytest.fixture
def constant_command() -> type[ConstantCommand]:
    """ConstantCommand(vx, vy=0, wz=0): a controller always sending that command."""
    return ConstantCommand


@pytest.fixture
def wall_scene() -> Scene:
    """A 6 m wide wall whose near face is 2.0 m ahead of the start."""
    return _hand_scene(Obstacle(id=0, shape="box", size=(0.2, 6.0, 1.0), x0=2.1, y0=0.0,
                               role="wall"))
