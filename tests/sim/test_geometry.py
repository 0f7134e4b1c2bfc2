"""Analytic planar ranges and surface distances against hand-computed geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from frtools import constants as C
from frtools.core.geometry import planar_ranges, surface_distance
from frtools.core.scene import Obstacle, Scene, Segment


def _scene(*obstacles: Obstacle) -> Scene:
    return Scene(scene_id="test-0000", cohort="demo", split="train", index=0,
                 family="static_sparse", stratum="static", start=(0.0, 0.0, 0.0),
                 goal=(8.0, 0.0), obstacles=obstacles, seed=1, cruise_speed_mps=1.8)


def test_centre_ray_reads_a_cylinder_at_a_known_distance() -> None:
    scene = _scene(Obstacle(id=0, shape="cylinder", size=(0.3, 1.0), x0=2.5, y0=0.0))
    ranges = planar_ranges(scene, 0.0, [[0.0, 0.0, 0.0]], [0.0, math.pi / 2, math.pi])
    np.testing.assert_allclose(ranges, [[2.2, C.R_MAX, C.R_MAX]], atol=1e-9)


def test_field_matches_the_circle_formula_at_every_bearing() -> None:
    # Cylinder of radius r at distance d to the left-front; ray hits where it cuts the circle.
    r, cx, cy, yaw = 0.4, 2.0, 1.0, 0.3
    scene = _scene(Obstacle(id=0, shape="cylinder", size=(r, 1.0), x0=cx, y0=cy))
    field = planar_ranges(scene, 0.0, [[0.0, 0.0, yaw]])[0]
    ang = yaw + C.BEARINGS_RAD
    b = np.cos(ang) * cx + np.sin(ang) * cy
    disc = b**2 - (cx**2 + cy**2 - r**2)
    expected = np.where(disc >= 0, b - np.sqrt(np.maximum(disc, 0)), C.R_MAX)
    np.testing.assert_allclose(field, np.minimum(expected, C.R_MAX), atol=1e-9)
    assert (field < C.R_MAX).sum() > 5


def test_rotated_box_and_wall_face() -> None:
    # A wall 4 m wide, 0.2 m thick, its face 3 m ahead; the 45-deg-rotated crate beside it.
    wall = Obstacle(id=0, shape="box", size=(0.2, 4.0, 1.0), x0=3.1, y0=0.0)
    crate = Obstacle(id=1, shape="box", size=(1.0, 1.0, 1.0), x0=0.0, y0=-2.0,
                     yaw=math.pi / 4)
    scene = _scene(wall, crate)
    bearings = np.array([0.0, math.atan2(1.0, 3.0), -math.pi / 2])
    ranges = planar_ranges(scene, 0.0, [[0.0, 0.0, 0.0]], bearings)[0]
    np.testing.assert_allclose(ranges, [3.0, math.hypot(3.0, 1.0), 2.0 - math.sqrt(0.5)],
                               atol=1e-9)


def test_moving_obstacle_is_cast_at_each_pose_time() -> None:
    mover = Obstacle(id=0, shape="cylinder", size=(0.25, 1.0), x0=3.0, y0=-4.0, role="crossing",
                     segments=(Segment(t0_s=1.0, duration_s=4.0, vx_mps=0.0, vy_mps=1.0),))
    scene = _scene(mover)
    t = np.array([0.0, 1.0, 5.0, 10.0])
    poses = np.zeros((4, 3))
    ranges = planar_ranges(scene, t, poses, [0.0])[:, 0]
    # Still at y = -4 until t = 1, on the ray at t = 5 (y = 0), parked there afterwards.
    np.testing.assert_allclose(ranges, [C.R_MAX, C.R_MAX, 2.75, 2.75], atol=1e-9)
    states = scene.obstacle_states(3.0)
    assert states == [{"id": 0, "shape": "cylinder", "x": 3.0, "y": -2.0, "yaw": 0.0,
                       "size": [0.25, 1.0]}]


def test_ray_from_inside_reads_zero_and_clip_is_r_max() -> None:
    scene = _scene(Obstacle(id=0, shape="cylinder", size=(0.5, 1.0), x0=0.1, y0=0.0),
                   Obstacle(id=1, shape="box", size=(0.5, 0.5, 1.0), x0=9.0, y0=0.0))
    np.testing.assert_array_equal(planar_ranges(scene, 0.0, [[0.0, 0.0, 0.0]], [0.0]), [[0.0]])
    np.testing.assert_array_equal(planar_ranges(scene, 0.0, [[2.0, 0.0, 0.0]], [0.0]), [[6.0]])


def test_surface_distance_of_circles_boxes_and_inside_points() -> None:
    scene = _scene(Obstacle(id=0, shape="cylinder", size=(0.5, 1.0), x0=0.0, y0=0.0),
                   Obstacle(id=1, shape="box", size=(2.0, 1.0, 1.0), x0=10.0, y0=0.0,
                            yaw=math.pi / 2))
    xy = np.array([[2.0, 0.0], [0.2, 0.0], [10.0, 3.0], [11.5, 2.0]])
    np.testing.assert_allclose(surface_distance(scene, 0.0, xy),
                               [1.5, 0.0, 2.0, math.hypot(1.0, 1.0)], atol=1e-9)


def test_geometry_reads_scene_json_as_well_as_scenes() -> None:
    from frtools.sim.scenes import make_scene

    scene = make_scene("demo", "train", 1)
    poses = np.array([scene.start, [1.0, 0.5, 0.2]])
    a = planar_ranges(scene, [0.5, 1.5], poses)
    np.testing.assert_array_equal(a, planar_ranges(scene.to_json(), [0.5, 1.5], poses))
    np.testing.assert_array_equal(a, planar_ranges(scene.to_dict(), [0.5, 1.5], poses))
    assert a.shape == (2, C.J)


def test_bad_time_shape_is_refused() -> None:
    scene = _scene()
    with pytest.raises(ValueError, match="t_s has shape"):
        planar_ranges(scene, np.zeros(3), np.zeros((2, 3)))
    np.testing.assert_array_equal(planar_ranges(scene, 0.0, np.zeros((2, 3)), [0.0]),
                                  [[6.0], [6.0]])
