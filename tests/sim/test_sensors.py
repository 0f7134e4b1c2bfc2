"""The simulator's ray casts: planar fields against the analytic geometry, the depth camera
against the planar field, and the seeded noise of the online range source."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from frtools import constants as C
from frtools.core.geometry import planar_ranges
from frtools.core.scene import Obstacle
from frtools.logs.messages import camera_intrinsics
from frtools.sim.robots import make_robot
from frtools.sim.scenes import make_scene
from frtools.sim.sensors import DepthCamera, GeometryRanges, PlanarRays
from frtools.sim.world import build_world


def test_range_ray_reads_a_cylinder_at_a_known_distance(hand_scene) -> None:
    # Cylinder of radius 0.3 m, centre 3.0 m ahead: the centre rays read 2.7 m.
    scene = hand_scene(Obstacle(id=0, shape="cylinder", size=(0.3, 1.0), x0=3.0, y0=0.0))
    world = build_world(scene, make_robot("base"))
    rays = PlanarRays(world, np.array([0.0, math.radians(3.0), math.pi / 2]))
    got = rays.cast(world.robot.pose(world.data))
    assert abs(got[0] - 2.7) < 0.01
    expected_3deg = 3.0 * math.cos(math.radians(3)) - math.sqrt(
        0.09 - (3.0 * math.sin(math.radians(3))) ** 2)
    assert abs(got[1] - expected_3deg) < 0.01
    assert got[2] == C.R_MAX


def test_simulated_fields_agree_with_the_analytic_geometry() -> None:
    for index in (0, 1, 3):
        scene = make_scene("demo", "bench", index)
        world = build_world(scene, make_robot("base"))
        rays90 = PlanarRays(world, C.BEARINGS_RAD)
        rays11 = PlanarRays(world, C.BEARINGS11_RAD)
        for t_s in (0.0, 2.0, 4.0):
            world.move_obstacles(t_s)
            mujoco.mj_forward(world.model, world.data)
            pose = np.array([1.0, 0.5, scene.start[2] + 0.2])
            np.testing.assert_allclose(rays90.cast(pose), planar_ranges(scene, t_s, pose)[0],
                                       atol=1e-6)
            np.testing.assert_allclose(rays11.cast(pose),
                                       planar_ranges(scene, t_s, pose, C.BEARINGS11_RAD)[0],
                                       atol=1e-6)


def test_depth_image_agrees_with_the_range_field_on_a_flat_wall(hand_scene) -> None:
    # A wall turned 0.3 rad, 2.5 m ahead: each depth column, back-projected into the plane,
    # lands on the range field at its bearing from the root.
    wall = Obstacle(id=0, shape="box", size=(0.2, 12.0, 1.5), x0=2.6, y0=0.0, yaw=0.3,
                    role="wall")
    world = build_world(hand_scene(wall), make_robot("base"))
    depth = DepthCamera(world).render()
    assert depth.shape == (C.CAM_HEIGHT, C.CAM_WIDTH)
    fx, _fy, cx, _cy = camera_intrinsics()
    cols = np.arange(C.CAM_WIDTH)
    z = depth[C.CAM_HEIGHT // 2 - 5]  # a row above the floor, well on the wall
    assert (z > 0).sum() > 150
    x_body = z + world.robot.camera_forward_m
    y_body = -(cols - cx) / fx * z
    bearing = np.arctan2(y_body, x_body)
    inside = (np.abs(bearing) < math.radians(44.5)) & (z > 0)
    field = PlanarRays(world, C.BEARINGS_RAD).cast(np.zeros(3))
    expected = np.interp(bearing[inside], C.BEARINGS_RAD, field)
    np.testing.assert_allclose(np.hypot(x_body, y_body)[inside], expected, atol=0.01)


def test_depth_excludes_the_robot_and_clips_to_no_return(hand_scene) -> None:
    world = build_world(hand_scene(), make_robot("base"))
    depth = DepthCamera(world).render()
    # Nothing but the floor: the upper half has no return (0); the lowest row sees the floor at
    # camera height / tan(angle below the axis); the robot's own body never appears.
    assert (depth[: C.CAM_HEIGHT // 2] == 0).all()
    _fx, fy, _cx, cy = camera_intrinsics()
    height = world.robot.camera_height_m
    np.testing.assert_allclose(depth[-1], height / ((C.CAM_HEIGHT - 1 - cy) / fy), rtol=1e-3)


def test_geometry_noise_is_seeded_and_sized_as_documented() -> None:
    truth = np.tile(np.linspace(0.5, 6.0, C.J), (400, 1))
    source = GeometryRanges()
    source.reset(seed=5)
    a = np.stack([source.observe(depth_m=None, ranges_gt=row) for row in truth])
    source.reset(seed=5)
    b = np.stack([source.observe(depth_m=None, ranges_gt=row) for row in truth])
    np.testing.assert_array_equal(a, b)
    err = a - truth
    assert (a[:, -1] == C.R_MAX).all()  # no return stays no return
    sigma = 0.02 + 0.01 * truth[0, :-1]
    np.testing.assert_allclose(err[:, :-1].std(axis=0), sigma, rtol=0.25)
    assert abs(err[:, :-1].mean()) < 0.005
    assert a.dtype == np.float32
