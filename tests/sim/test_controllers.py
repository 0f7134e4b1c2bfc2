"""goal_seek: toward the goal, around what it sees, within limits, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from frtools import constants as C
from frtools.core.control import Observation
from frtools.errors import UsageError
from frtools.sim.controllers import GoalSeek, corridor_free, make_controller
from frtools.sim.scenes import make_scene


def _obs(t_s: float, ranges: np.ndarray, goal=(8.0, 0.0), yaw: float = 0.0) -> Observation:
    return Observation(t_s=t_s, history=np.tile(ranges.astype(np.float32), (C.HISTORY, 1)),
                       pose=np.array([0.0, 0.0, yaw]), twist=np.zeros(3),
                       goal=np.array(goal, dtype=float))


def test_open_field_drives_at_cruise_toward_the_goal() -> None:
    ctrl = GoalSeek()
    ctrl.reset(scene=make_scene("demo", "train", 0), seed=1)
    cmds = np.array([ctrl.act(_obs(k * C.DT, np.full(C.J, C.R_MAX))).command
                     for k in range(40)])
    # Ramped up at the controller's acceleration limit, then at about cruise speed.
    assert np.diff(cmds[:, 0]).max() <= 1.5 * C.DT + 1e-12
    assert (cmds[20:, 0] > 1.2).all()
    assert (cmds[:, 0] <= C.VX_MAX).all()
    assert np.abs(cmds[:, 1]).max() <= C.VY_MAX


def test_a_close_obstacle_ahead_makes_it_sidestep_to_the_open_side() -> None:
    ranges = np.full(C.J, C.R_MAX)
    ranges[35:60] = 1.0  # an obstacle ahead, reaching further to the left
    free = corridor_free(ranges)
    assert free[C.CENTER].max() < 1.1
    assert free[0] == C.R_MAX
    ctrl = GoalSeek()
    ctrl.reset(scene=make_scene("demo", "train", 0), seed=1)
    cmd = [ctrl.act(_obs(k * C.DT, ranges)).command for k in range(10)][-1]
    assert cmd[1] < -0.2  # to the right (negative y), where the field is open


def test_same_seed_same_commands_other_seed_other_commands() -> None:
    scene = make_scene("demo", "train", 0)
    runs = []
    for seed in (3, 3, 4):
        ctrl = GoalSeek()
        ctrl.reset(scene=scene, seed=seed)
        runs.append(np.array([ctrl.act(_obs(k * C.DT, np.full(C.J, 3.0), yaw=0.1)).command
                              for k in range(30)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_make_controller_names_what_is_known() -> None:
    assert make_controller("goal_seek").name == "goal_seek"
    with pytest.raises(UsageError, match="unknown controller 'wander'"):
        make_controller("wander")
    with pytest.raises(UsageError, match="need --controller planner"):
        make_controller("goal_seek", forecaster="kalman")


def test_corridor_free_is_the_nearest_blocking_return_along_each_heading() -> None:
    # Against the definition on every (heading, ray) pair: the nearest return ahead within the
    # corridor's half width blocks it; rays without a return (R_MAX) never block.
    gen = np.random.default_rng(2)
    ranges = np.where(gen.random(C.J) < 0.5, gen.uniform(0.3, 8.0, C.J), C.R_MAX)
    delta = C.BEARINGS_RAD[None, :] - C.BEARINGS_RAD[:, None]
    along, across = ranges * np.cos(delta), ranges * np.abs(np.sin(delta))
    blocks = (across < C.R_ROBOT + 0.1) & (along > 0.0) & (ranges < C.R_MAX)
    want = np.where(blocks, along, C.R_MAX).min(axis=1)
    np.testing.assert_array_equal(corridor_free(ranges), want)
    assert (want < C.R_MAX).sum() > 45
    np.testing.assert_array_equal(corridor_free(np.full(C.J, C.R_MAX)), C.R_MAX)
