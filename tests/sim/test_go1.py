"""The Go1 under MuJoCo Playground's joystick policy, in real MuJoCo: observation, walking,
obstacle contact, falls and byte-identical logs."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import pytest

from frtools.cli import main
from frtools.core.scene import Obstacle, Scene
from frtools.sim.go1 import (
    COMMAND_LIMIT,
    DEFAULT_POSE,
    GO1_PREFIX,
    STAND_HEIGHT_M,
    SUBSTEPS,
    TIMESTEP,
    Go1Robot,
)
from frtools.sim.locomotion import CONTROL_DT, ROOT_BODY
from frtools.sim.robots import make_robot
from frtools.sim.world import World, build_world

STEPS_PER_S = round(1.0 / CONTROL_DT)


@pytest.fixture(scope="module")
def open_world() -> World:
    """The Go1 on the scene ground with no obstacles (the goal far away)."""
    scene = Scene(scene_id="test-train-0000", cohort="demo", split="train", index=0,
                  family="static_sparse", stratum="static", start=(0.0, 0.0, 0.0),
                  goal=(40.0, 0.0), obstacles=(), seed=7, cruise_speed_mps=1.8)
    return build_world(scene, make_robot("go1"))


def drive(world: World, command: tuple[float, float, float], seconds: float) -> None:
    """Send `command` for `seconds`, checking contacts after every substep as episodes do."""
    cmd = np.asarray(command, dtype=np.float64)
    for _ in range(round(seconds * STEPS_PER_S)):
        world.robot.step(world.model, world.data, cmd, world.after_substep)


def test_observation_from_a_known_state_matches_the_hand_computed_one(open_world: World
                                                                       ) -> None:
    world = open_world
    world.reset()
    robot, model, data = world.robot, world.model, world.data
    assert isinstance(robot, Go1Robot)
    trunk = model.body(ROOT_BODY).id
    q, d = int(model.jnt_qposadr[model.body_jntadr[trunk]]), int(model.jnt_dofadr[
        model.body_jntadr[trunk]])
    gen = np.random.default_rng(3)
    quat = gen.normal(size=4)
    data.qpos[q:q + 7] = [0.4, -0.2, 0.3, *(quat / np.linalg.norm(quat))]
    joints = DEFAULT_POSE + gen.uniform(-0.2, 0.2, 12)
    data.qpos[q + 7:q + 19] = joints
    data.qvel[d:d + 18] = gen.uniform(-1.0, 1.0, 18)
    command = np.array([1.2, -0.3, 0.7])
    obs = robot.observation(data, command).copy()  # from qpos/qvel alone, before any forward

    mujoco.mj_forward(model, data)
    imu = model.site(GO1_PREFIX + "imu").id
    rot = data.site_xmat[imu].reshape(3, 3)
    site_vel = np.zeros(6)  # (angular, linear) of the IMU site in its own frame
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, imu, site_vel, 1)
    by_hand = np.concatenate([
        site_vel[3:],  # local_linvel: the velocimeter at the imu site
        site_vel[:3],  # gyro at the imu site
        rot.T @ np.array([0.0, 0.0, -1.0]),  # gravity in the imu frame
        joints - DEFAULT_POSE, data.qvel[d + 6:d + 18], np.zeros(12), command])
    assert obs.shape == (48,)
    np.testing.assert_allclose(obs, by_hand, atol=1e-12)
    # the policy's joint order is the MJCF's: FR, FL, RR, RL x (hip, thigh, calf)
    assert model.joint(GO1_PREFIX + "FR_hip_joint").qposadr[0] == q + 7
    assert model.joint(GO1_PREFIX + "RL_calf_joint").qposadr[0] == q + 18


def test_walks_6_5_m_in_5_s_at_1_5_mps_without_falling(open_world: World) -> None:
    world = open_world
    world.reset()
    drive(world, (1.5, 0.0, 0.0), 5.0)
    x, y, _ = world.robot.pose(world.data)
    assert x >= 6.5
    assert abs(y) < 0.5
    assert not world.monitor.fell
    assert not world.monitor.collided
    assert 0.22 < world.root_pos()[2] < 0.34


def test_reset_stands_on_its_feet_with_the_training_physics(open_world: World) -> None:
    world = open_world
    world.reset()
    model, data = world.model, world.data
    feet = [model.geom(GO1_PREFIX + leg).id for leg in ("FR", "FL", "RR", "RL")]
    assert (data.geom_xpos[feet, 2] - model.geom_size[feet, 0]).min() == pytest.approx(0, abs=1e-9)
    assert world.root_pos()[2] == pytest.approx(STAND_HEIGHT_M, abs=1e-3)
    assert model.opt.timestep == TIMESTEP == 0.004
    assert SUBSTEPS == 5
    assert (model.opt.iterations, model.opt.ls_iterations) == (1, 5)
    assert model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    np.testing.assert_array_equal(data.ctrl, DEFAULT_POSE)
    assert tuple(COMMAND_LIMIT) == (1.9, 0.8, 1.2)
    assert not (model.geom_group[np.isin(model.geom_bodyid, sorted(
        world.robot.robot_body_ids()))] == 2).any()  # the visual meshes are gone


def test_walking_into_a_wall_registers_obstacle_contact(
        hand_scene: Callable[..., Scene]) -> None:
    wall = Obstacle(id=0, shape="box", size=(0.2, 4.0, 1.0), x0=1.6, y0=0.0, role="wall")
    world = build_world(hand_scene(wall), make_robot("go1"))
    events = []

    def on_substep() -> None:
        events.extend(world.after_substep())

    cmd = np.array([1.0, 0.0, 0.0])
    for _ in range(3 * STEPS_PER_S):
        world.robot.step(world.model, world.data, cmd, on_substep)
    assert world.monitor.collided
    assert world.monitor.max_force_n > 0.0
    hits = [e for e in events if e.kind == "obstacle"]
    assert hits
    assert hits[0].other_body == "obstacle_0"
    assert hits[0].robot_body.startswith(GO1_PREFIX) or hits[0].robot_body == ROOT_BODY
    assert world.robot.pose(world.data)[0] < 1.5 - 0.2  # the face is at 1.5 m: held behind it
    assert not any(e.kind == "base" for e in events)


def test_a_tipped_robot_registers_a_fall(open_world: World) -> None:
    world = open_world
    world.reset()
    data = world.data
    trunk = world.model.body(ROOT_BODY).id
    q = int(world.model.jnt_qposadr[world.model.body_jntadr[trunk]])
    data.qpos[q + 2] = 0.3
    data.qpos[q + 3:q + 7] = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)  # on its side
    mujoco.mj_forward(world.model, data)
    drive(world, (0.0, 0.0, 0.0), 1.0)
    assert world.monitor.fell
    assert world.monitor.first_fall_ns is not None
    assert world.monitor.first_fall_ns < 1_000_000_000


def test_walking_flat_never_touches_the_ground_with_trunk_or_thighs(open_world: World) -> None:
    # the fall contacts must not act while walking: at the envelope's corner, no base contact
    world = open_world
    world.reset()
    drive(world, (1.9, 0.8, 0.0), 2.0)
    drive(world, (0.5, -0.8, 1.2), 2.0)
    assert not world.monitor.fell


def test_the_same_seed_records_a_byte_identical_log(tmp_path: Path) -> None:
    logs = []
    for run in ("a", "b"):
        out = tmp_path / run
        code = main(["record", "--cohort", "demo", "--split", "val", "--robot", "go1",
                     "--scenes", "3:4", "--seed", "2", "--out", str(out)])
        assert code == 0
        (log,) = out.glob("*.mcap")
        logs.append(log.read_bytes())
    assert len(logs[0]) > 10_000
    assert logs[0] == logs[1]
