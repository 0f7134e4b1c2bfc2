"""The base robot's velocity tracking, collision detection, and episode ends."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from frtools import constants as C
from frtools.core.scene import Obstacle
from frtools.errors import UsageError
from frtools.logs import read_log
from frtools.logs import topics as T
from frtools.logs.reader import decode
from frtools.sim import robots
from frtools.sim.episode import EpisodeOptions, run_episode
from frtools.sim.record import record_scene
from frtools.sim.robots import make_robot
from frtools.sim.sensors import GeometryRanges
from frtools.sim.world import build_world


def test_base_tracks_commands_through_its_lag_and_limits(hand_scene) -> None:
    world = build_world(hand_scene(start=(0.0, 0.0, 0.7)), make_robot("base"))
    robot, model, data = world.robot, world.model, world.data
    command = np.array([1.5, 0.3, 0.0])
    speeds = []
    for _ in range(100):  # 2 s
        robot.step(model, data, command, world.after_substep)
        speeds.append(robot.body_velocity(data))
    speeds = np.array(speeds)
    # Acceleration-limited start: after 0.1 s the speed is at most a_max * 0.1 s.
    assert np.hypot(*speeds[4, :2]) <= robots.BASE_ACCEL_MPS2 * 0.1 + 1e-6
    np.testing.assert_allclose(speeds[-1], command, atol=0.01)
    # Body-frame tracking: the path heads along yaw 0.7 plus the lateral component.
    x, y, yaw = robot.pose(data)
    assert yaw == pytest.approx(0.7, abs=1e-6)
    heading = np.arctan2(y, x)
    assert heading == pytest.approx(0.7 + np.arctan2(0.3, 1.5), abs=0.02)


def test_base_clips_to_the_contract_command_limits(hand_scene) -> None:
    world = build_world(hand_scene(), make_robot("base"))
    for _ in range(150):
        world.robot.step(world.model, world.data, np.array([5.0, -3.0, 0.0]),
                         world.after_substep)
    np.testing.assert_allclose(world.robot.body_velocity(world.data)[:2],
                               [C.VX_MAX, -C.VY_MAX], atol=0.01)


def test_driving_base_into_a_wall_sets_the_collision_flag(tmp_path, wall_scene,
                                                          constant_command) -> None:
    path = record_scene(scene=wall_scene, robot="base", controller=constant_command(1.0),
                        out_dir=tmp_path, seed=0)
    log = read_log(path, topics_wanted=[T.CONTACT])
    outcome = log.outcome()
    assert outcome["collided"] is True
    assert outcome["fell"] is False
    assert outcome["completed"] is False
    # A collision is a flag: the episode goes on to the time limit, pushing against the wall.
    assert outcome["timed_out"] is True
    assert outcome["t_end"] == C.EPISODE_S
    # The body's front (0.31 m ahead of the root) reaches the face 2.0 m ahead after about
    # 1.69 m of travel.
    assert 1.5 < outcome["first_collision_s"] < 2.4
    assert outcome["min_clearance_m"] < 0.0
    events = [decode(data, "frtools_msgs/msg/ContactEvent") for _, data in
              log.messages[T.CONTACT]]
    assert events[0].kind == "obstacle"
    assert (events[0].robot_body, events[0].other_body) == ("base_link", "obstacle_0")
    assert events[0].force > 0.0


def _pass_cylinder(hand_scene, constant_command, y0: float) -> dict[str, Any]:
    """Drive the base robot at 1 m/s along +x past a 0.2 m pillar at (2.0, y0) for 4 s."""
    pillar = Obstacle(id=0, shape="cylinder", size=(0.2, 1.0), x0=2.0, y0=y0)
    result = run_episode(scene=hand_scene(pillar), robot=make_robot("base"),
                         controller=constant_command(1.0), seed=0,
                         ranges_source=GeometryRanges(),
                         options=EpisodeOptions(depth=False, limit_s=4.0))
    return result.outcome


def test_base_passing_inside_the_footprint_but_clear_of_the_body_is_no_collision(
        hand_scene, constant_command) -> None:
    # The pillar's surface passes 0.30 m from the root: inside the 0.35 m footprint, 0.15 m
    # clear of the body's 0.15 m half width.
    o = _pass_cylinder(hand_scene, constant_command, y0=0.5)
    assert o["min_clearance_m"] == pytest.approx(0.30 - C.R_ROBOT, abs=0.01)
    assert o["collided"] is False
    assert o["first_collision_s"] is None
    assert o["final_goal_distance_m"] < 20.0 - 3.5  # it drove on past the pillar


def test_base_driving_straight_into_a_pillar_is_a_collision(hand_scene,
                                                            constant_command) -> None:
    o = _pass_cylinder(hand_scene, constant_command, y0=0.0)
    assert o["collided"] is True
    # The body's front is 0.31 m ahead of the root, the pillar's face 1.8 m ahead.
    assert 1.4 < o["first_collision_s"] < 2.2
    assert o["min_clearance_m"] < -0.03


def test_the_base_body_is_a_quadruped_sized_box_inside_the_footprint(hand_scene) -> None:
    import mujoco

    world = build_world(hand_scene(), make_robot("base"))
    model = world.model
    (geom,) = world.robot.base_geom_ids()
    assert model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_BOX
    half = model.geom_size[geom]
    np.testing.assert_allclose(half, [0.31, 0.15, 0.15])
    # Its corners lie inside the footprint disc: a collision always has a negative clearance.
    assert np.hypot(half[0], half[1]) < C.R_ROBOT
    # It clears the floor (no ground contact, so no fall) and keeps the 20 kg mass.
    assert world.root_pos()[2] - half[2] == pytest.approx(0.15)
    assert model.body_mass[world.root_body_id] == pytest.approx(robots.BASE_MASS_KG)
    mujoco.mj_forward(model, world.data)
    assert world.data.ncon == 0


def test_stop_on_collision_ends_the_episode_at_the_first_contact(wall_scene,
                                                                 constant_command) -> None:
    result = run_episode(scene=wall_scene, robot=make_robot("base"),
                         controller=constant_command(1.0), seed=0,
                         ranges_source=GeometryRanges(),
                         options=EpisodeOptions(stop_on_collision=True, depth=False))
    o = result.outcome
    assert o["collided"]
    assert not o["timed_out"]
    assert o["t_end"] - o["first_collision_s"] <= 0.02 + 1e-9


def test_episode_completes_within_the_goal_radius(hand_scene, constant_command) -> None:
    scene = hand_scene(goal=(3.0, 0.0))
    result = run_episode(scene=scene, robot=make_robot("base"), controller=constant_command(1.0),
                         seed=0, ranges_source=GeometryRanges(),
                         options=EpisodeOptions(depth=False))
    o = result.outcome
    assert o["completed"]
    assert not o["collided"]
    assert not o["timed_out"]
    assert o["final_goal_distance_m"] <= C.GOAL_RADIUS
    assert o["path_length_m"] == pytest.approx(3.0 - o["final_goal_distance_m"], abs=1e-6)


def test_frames_are_exactly_20_hz_and_the_controller_sees_a_history(hand_scene,
                                                                    constant_command) -> None:
    controller = constant_command(0.5)
    run_episode(scene=hand_scene(), robot=make_robot("base"), controller=controller, seed=0,
                ranges_source=GeometryRanges(),
                options=EpisodeOptions(depth=False, limit_s=1.0))
    times = np.array([obs.t_s for obs in controller.observations])
    np.testing.assert_allclose(np.diff(times), C.DT, atol=1e-9)
    assert len(times) == 21
    assert controller.observations[-1].history.shape == (C.HISTORY, C.J)


def test_unknown_robot_is_a_usage_error() -> None:
    with pytest.raises(UsageError, match="unknown robot 'tank' \\(known: go2, go1, base\\)"):
        make_robot("tank")


class _TumblingRobot:
    """A free box that drops onto the ground: its base touching the ground is a fall."""

    name = "tumbler"
    camera_height_m = 0.5
    camera_forward_m = 0.1

    def attach(self, spec) -> None:
        import mujoco

        body = spec.worldbody.add_body(name="base_link", pos=[0, 0, 0.6])
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.3, 0.2, 0.1], group=3, mass=10)

    def bind(self, model, data) -> None:
        self._root = model.body("base_link").id
        self._geoms = frozenset(int(g) for g in np.flatnonzero(model.geom_bodyid == self._root))

    def reset(self, model, data, *, x, y, yaw) -> None:
        import mujoco

        data.qpos[:3] = (x, y, 0.6)
        mujoco.mj_forward(model, data)

    def step(self, model, data, command, on_substep=None) -> None:
        import mujoco

        for _ in range(4):
            mujoco.mj_step(model, data)
            if on_substep is not None:
                on_substep()

    def pose(self, data):
        return np.array([data.qpos[0], data.qpos[1], 0.0])

    def body_velocity(self, data):
        return np.zeros(3)

    def robot_body_ids(self):
        return frozenset({self._root})

    def base_geom_ids(self):
        return self._geoms


def test_base_contact_with_the_ground_is_a_fall_and_ends_the_episode(tmp_path, hand_scene,
                                                                     constant_command) -> None:
    path = record_scene(scene=hand_scene(), robot=_TumblingRobot(),
                        controller=constant_command(0.0), out_dir=tmp_path, seed=0)
    log = read_log(path, topics_wanted=[T.CONTACT])
    o = log.outcome()
    assert o["fell"] is True
    assert o["collided"] is False
    assert o["timed_out"] is False
    # Free fall of the box's underside from 0.5 m takes about 0.32 s.
    assert 0.25 < o["first_fall_s"] < 0.4
    assert o["t_end"] - o["first_fall_s"] <= 0.02 + 1e-9
    event = decode(log.messages[T.CONTACT][0][1], "frtools_msgs/msg/ContactEvent")
    assert (event.kind, event.robot_body, event.other_body) == ("base", "base_link", "world")


def test_make_robot_builds_both_robots_behind_one_interface() -> None:
    base, go2 = make_robot("base"), make_robot("go2")
    assert (base.name, go2.name) == ("base", "go2")
    assert make_robot("base") is not base  # a fresh robot each time
    for robot in (base, go2):
        assert robot.camera_height_m > 0.3
        assert robot.camera_forward_m > 0.0
