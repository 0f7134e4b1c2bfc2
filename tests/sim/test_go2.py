"""The Go2 under its ONNX policy, in real MuJoCo: tracking, no falls, determinism, composition."""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from frtools.errors import SimError
from frtools.sim.go2 import (
    COMMAND_LIMIT,
    GEOM_GROUPS,
    GO2_PREFIX,
    SUBSTEPS,
    TIMESTEP,
    Go2Robot,
)
from frtools.sim.locomotion import CONTROL_DT, ROOT_BODY

STEPS_PER_S = round(1.0 / CONTROL_DT)


def flat_world(robot: Go2Robot, *, box_at_x: float | None = None
               ) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Ground plane (+ an optional mocap box obstacle) with the robot attached, compiled, bound."""
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    if box_at_x is not None:
        body = spec.worldbody.add_body(name="obstacle_0", mocap=True, pos=[box_at_x, 0.0, 0.5])
        body.add_geom(name="obstacle_0", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 1.0, 0.5])
    robot.attach(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    robot.bind(model, data)
    return model, data


@pytest.fixture(scope="module")
def go2() -> tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]:
    robot = Go2Robot()
    model, data = flat_world(robot)
    return robot, model, data


def walk(robot: Go2Robot, model: mujoco.MjModel, data: mujoco.MjData, command: tuple[float, ...],
         seconds: float) -> dict[str, np.ndarray]:
    """Walk `command` from a fresh stand at the origin; per policy step velocity, height, and
    whether a base geom touched the ground in any substep."""
    robot.reset(model, data, x=0.0, y=0.0, yaw=0.0)
    ground = model.geom("ground").id
    base = robot.base_geom_ids()
    root = robot_root(model)
    fell = [False]

    def check_fall() -> None:
        for i in range(data.ncon):
            c = data.contact[i]
            pair = {int(c.geom1), int(c.geom2)}
            if ground in pair and pair & base and c.dist < 0:
                fell[0] = True

    n = round(seconds * STEPS_PER_S)
    velocity, height, fall = np.zeros((n, 3)), np.zeros(n), np.zeros(n, dtype=bool)
    cmd = np.asarray(command, dtype=np.float64)
    for i in range(n):
        robot.step(model, data, cmd, check_fall)
        velocity[i], fall[i] = robot.body_velocity(data), fell[0]
        height[i] = data.xpos[root, 2]
    return {"velocity": velocity, "height": height, "fell": fall}


def robot_root(model: mujoco.MjModel) -> int:
    return model.body(ROOT_BODY).id


def test_tracks_forward_and_does_not_fall(go2: tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]
                                          ) -> None:
    robot, model, data = go2
    run = walk(robot, model, data, (0.8, 0.0, 0.0), 10.0)
    after = run["velocity"][2 * STEPS_PER_S:]
    assert after[:, 0].mean() == pytest.approx(0.8, rel=0.10)
    # every 2 s window after the first 2 s is on target too, not only the whole mean
    windows = after[:, 0].reshape(-1, 2 * STEPS_PER_S).mean(axis=1)
    assert np.all(np.abs(windows - 0.8) < 0.08)
    assert abs(after[:, 1].mean()) < 0.05
    assert not run["fell"].any()
    assert run["height"].min() > 0.2


def test_real_time_factor_is_reported(go2: tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]
                                      ) -> None:
    # Printed, not asserted (no timed assertions): simulated s per wall s, no depth, no callback.
    robot, model, data = go2
    robot.reset(model, data, x=0.0, y=0.0, yaw=0.0)
    command = np.array([0.8, 0.0, 0.0])
    start = time.perf_counter()
    for _ in range(10 * STEPS_PER_S):
        robot.step(model, data, command)
    wall = time.perf_counter() - start
    print(f"go2 10 s walk at 0.8 m/s without depth: {10.0 / wall:.1f}x real time")
    assert robot.pose(data)[0] > 7.0


def test_tracks_lateral(go2: tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]) -> None:
    robot, model, data = go2
    after = walk(robot, model, data, (0.0, 0.3, 0.0), 6.0)["velocity"][2 * STEPS_PER_S:]
    assert after[:, 1].mean() == pytest.approx(0.3, rel=0.10)
    assert abs(after[:, 0].mean()) < 0.05


def test_turns_at_one_radian_per_second(go2: tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]
                                        ) -> None:
    robot, model, data = go2
    run = walk(robot, model, data, (0.5, 0.0, 1.0), 6.0)
    after = run["velocity"][2 * STEPS_PER_S:]
    assert after[:, 2].mean() == pytest.approx(1.0, rel=0.10)
    assert after[:, 0].mean() == pytest.approx(0.5, rel=0.10)
    assert not run["fell"].any()


def test_contract_top_speed_is_clipped_to_what_the_policy_holds(
        go2: tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]) -> None:
    # Unclipped, 1.9 m/s (the contract's VX_MAX) topples the policy within seconds.
    robot, model, data = go2
    run = walk(robot, model, data, (1.9, 0.0, 0.0), 6.0)
    assert not run["fell"].any()
    assert run["velocity"][3 * STEPS_PER_S:, 0].mean() == pytest.approx(COMMAND_LIMIT[0], rel=0.08)


def commanded_run(robot: Go2Robot, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """A varied 3 s command sequence from (1, -2, 0.5); the final (x, y, yaw)."""
    robot.reset(model, data, x=1.0, y=-2.0, yaw=0.5)
    for i in range(3 * STEPS_PER_S):
        t = i * CONTROL_DT
        robot.step(model, data, np.array([0.6 + 0.3 * np.sin(t), 0.2 * np.cos(2 * t), 0.4]))
    return robot.pose(data)


def test_same_commands_give_the_same_final_pose() -> None:
    robot = Go2Robot()
    model, data = flat_world(robot)
    first = commanded_run(robot, model, data)
    again = commanded_run(robot, model, data)  # the same robot and data, after reset()
    new_data = commanded_run(robot, model, mujoco.MjData(model))  # a new MjData, no re-bind
    other = Go2Robot()
    fresh = commanded_run(other, *flat_world(other))  # a new robot in a new model
    assert np.linalg.norm(first[:2] - np.array([1.0, -2.0])) > 1.0  # it really walked
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, new_data)
    np.testing.assert_array_equal(first, fresh)


def test_reset_stands_at_the_requested_pose(go2: tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]
                                            ) -> None:
    robot, model, data = go2
    robot.reset(model, data, x=2.0, y=-1.5, yaw=-2.5)
    np.testing.assert_allclose(robot.pose(data), [2.0, -1.5, -2.5], atol=1e-12)
    np.testing.assert_allclose(robot.body_velocity(data), 0.0, atol=1e-12)
    feet = [model.geom(GO2_PREFIX + leg).id for leg in ("FR", "FL", "RR", "RL")]
    bottoms = data.geom_xpos[feet, 2] - model.geom_size[feet, 0]
    assert bottoms.min() == pytest.approx(0.0, abs=1e-9)


def test_step_runs_eight_substeps_and_calls_back_after_each(
        go2: tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]) -> None:
    robot, model, data = go2
    robot.reset(model, data, x=0.0, y=0.0, yaw=0.0)
    times: list[float] = []
    before = data.time
    robot.step(model, data, np.zeros(3), lambda: times.append(data.time))
    assert SUBSTEPS == 8
    np.testing.assert_allclose(np.array(times) - before, TIMESTEP * np.arange(1, 9), atol=1e-12)


def test_composition_names_ids_and_options(go2: tuple[Go2Robot, mujoco.MjModel, mujoco.MjData]
                                           ) -> None:
    robot, model, _ = go2
    root = robot_root(model)
    assert model.body(root).name == ROOT_BODY
    assert robot.robot_body_ids() == frozenset(range(1, 14))  # trunk + 12 leg links
    assert all(model.body_rootid[b] == root for b in robot.robot_body_ids())
    base = robot.base_geom_ids()
    assert len(base) == 3
    assert all(model.geom_bodyid[g] == root for g in base)
    feet = {model.geom(GO2_PREFIX + leg).id for leg in ("FR", "FL", "RR", "RL")}
    assert not base & feet
    robot_geoms = np.isin(model.geom_bodyid, list(robot.robot_body_ids()))
    assert set(model.geom_group[robot_geoms]) <= set(GEOM_GROUPS)
    assert model.opt.timestep == TIMESTEP
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.impratio == 100.0
    assert robot.camera_forward_m == pytest.approx(0.28)
    assert 0.38 < robot.camera_height_m < 0.46


def test_walks_into_a_mocap_obstacle_in_the_same_model() -> None:
    robot = Go2Robot()
    model, data = flat_world(robot, box_at_x=1.2)
    robot.reset(model, data, x=0.0, y=0.0, yaw=0.0)
    box = model.geom("obstacle_0").id
    robot_bodies = robot.robot_body_ids()
    force = np.zeros(6)
    touched = [0.0]

    def check() -> None:
        for i in range(data.ncon):
            c = data.contact[i]
            pair = (int(c.geom1), int(c.geom2))
            if box in pair and model.geom_bodyid[sum(pair) - box] in robot_bodies:
                mujoco.mj_contactForce(model, data, i, force)
                touched[0] = max(touched[0], float(force[0]))

    for _ in range(3 * STEPS_PER_S):
        robot.step(model, data, np.array([0.8, 0.0, 0.0]), check)
    assert touched[0] > 0.0
    assert robot.pose(data)[0] < 1.2 - 0.1  # the box's face is at 1.1 m: the trunk stays behind it


def test_bind_rejects_a_foreign_timestep() -> None:
    robot = Go2Robot()
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    robot.attach(spec)
    spec.option.timestep = 0.005
    model = spec.compile()
    with pytest.raises(SimError, match=r"timestep 0\.005"):
        robot.bind(model, mujoco.MjData(model))


def test_an_unstable_simulation_is_an_error_not_a_silent_reset(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to MUJOCO_LOG.TXT in the cwd
    robot = Go2Robot()
    model, data = flat_world(robot)
    robot.reset(model, data, x=3.0, y=0.0, yaw=0.0)
    data.qvel[6] = np.nan  # MuJoCo would reset the data and put the robot back at the origin
    with pytest.raises(SimError, match="unstable"):
        robot.step(model, data, np.zeros(3))


def test_unbound_robot_says_so() -> None:
    robot = Go2Robot()
    with pytest.raises(SimError, match="bind"):
        robot.robot_body_ids()
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    with pytest.raises(SimError, match="bind"):
        robot.step(model, mujoco.MjData(model), np.zeros(3))


def test_missing_policy_file_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nope.onnx"
    with pytest.raises(SimError, match=r"nope\.onnx"):
        Go2Robot(policy=missing)
