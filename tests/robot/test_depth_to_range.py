"""The geometric depth-to-range and laser-to-range conversions on frames with known answers."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
import pytest

from frtools import constants as C
from frtools.logs.messages import camera_intrinsics
from frtools.robot.depth_to_range import depth_to_ranges, sector_minimum
from frtools.robot.frames import Rigid
from frtools.robot.scan_to_range import scan_to_ranges

HALF_SECTOR = math.radians(0.5)


def wall_truth(distance_m: float) -> np.ndarray:
    """Nearest planar distance to a wall x = d within each bearing's 1-deg sector."""
    return distance_m / np.cos(np.maximum(np.abs(C.BEARINGS_RAD) - HALF_SECTOR, 0.0))


def test_wall_at_known_distance_from_a_pitched_camera(synth: Any) -> None:
    intr = camera_intrinsics()
    depth = synth.wall_depth(distance_m=2.5, intrinsics=intr, height=C.CAM_HEIGHT,
                             width=C.CAM_WIDTH, cam_pose=synth.CAM_POSE)
    ranges = depth_to_ranges(depth[None], intrinsics=intr, cam_pose_on_base=synth.CAM_POSE,
                             band=(0.1, 1.0))
    assert ranges.shape == (1, C.J)
    assert ranges.dtype == np.float32
    # A pixel column is ~0.9 deg wide at the centre: the sector minimum is within 2.5 cm.
    np.testing.assert_allclose(ranges[0], wall_truth(2.5), atol=0.025)
    assert abs(ranges[0, 44] - 2.5) < 0.005


def test_floor_is_free_space_and_the_band_decides_what_is_an_obstacle(synth: Any) -> None:
    intr = camera_intrinsics()
    # A wall far beyond the clip: the camera (pitched down) sees only floor within 6 m.
    depth = synth.wall_depth(distance_m=50.0, intrinsics=intr, height=C.CAM_HEIGHT,
                             width=C.CAM_WIDTH, cam_pose=synth.CAM_POSE)
    assert (depth > 0).any()
    free = depth_to_ranges(depth[None], intrinsics=intr, cam_pose_on_base=synth.CAM_POSE,
                           band=(0.1, 1.0))
    np.testing.assert_array_equal(free, C.R_MAX)
    # With a band reaching down to the floor, the nearest floor pixels become obstacles.
    floor = depth_to_ranges(depth[None], intrinsics=intr, cam_pose_on_base=synth.CAM_POSE,
                            band=(-0.05, 1.0))
    assert floor.max() < 3.5


def test_no_return_pixels_and_nan_read_r_max() -> None:
    intr = camera_intrinsics()
    depth = np.zeros((2, C.CAM_HEIGHT, C.CAM_WIDTH), np.float32)
    depth[1] = np.nan
    out = depth_to_ranges(depth, intrinsics=intr, cam_pose_on_base=(0, 0, 0.3, 0, 0, 0),
                          band=(0.1, 1.0))
    np.testing.assert_array_equal(out, C.R_MAX)


def test_narrow_camera_fills_unseen_bearings_from_the_nearest_seen_one(synth: Any) -> None:
    """A 60 deg camera covers only +-30 deg: the outer bearings take the edge values."""
    w, h = 80, 60
    intr = camera_intrinsics(w, h, 60.0)
    depth = synth.wall_depth(distance_m=2.0, intrinsics=intr, height=h, width=w,
                             cam_pose=(0, 0, 0.4, 0, 0, 0))
    out = depth_to_ranges(depth[None], intrinsics=intr, cam_pose_on_base=(0, 0, 0.4, 0, 0, 0),
                          band=(0.05, 1.0))[0]
    edge = out[np.abs(C.BEARINGS_DEG) < 30]
    assert out[0] == pytest.approx(edge[0])
    assert out[-1] == pytest.approx(edge[-1])
    assert out[0] == pytest.approx(2.0 / math.cos(math.radians(29.5)), abs=0.03)


def test_sector_minimum_takes_the_nearest_return_and_fills_gaps() -> None:
    bearings = np.deg2rad(np.array([[-44.7, -44.2, 0.3, 0.4, 44.9]]))
    dist = np.array([[3.0, 2.0, 5.0, 4.0, 9.0]])
    hit = np.array([[True, True, True, True, True]])
    out = sector_minimum(bearings, dist, hit=hit)[0]
    assert out[0] == pytest.approx(2.0)  # two returns in sector 0: the nearer
    assert out[45] == pytest.approx(4.0)
    assert out[89] == pytest.approx(C.R_MAX)  # beyond R_MAX is clipped
    assert out[20] == pytest.approx(2.0)  # uncovered: nearest covered sector (0, 20 away)...
    assert out[30] == pytest.approx(4.0)  # ... or 45, 15 away


@pytest.mark.parametrize(("laser_yaw", "no_return"), [(math.pi, 0.0), (math.pi / 2, math.inf),
                                                      (0.0, math.nan)])
def test_laser_turned_on_its_mount_is_binned_about_the_base(synth: Any, laser_yaw: float,
                                                            no_return: float) -> None:
    angles = np.deg2rad(np.arange(-180.0, 181.0, 1.0))  # full circle, both ends at +-pi
    ranges = synth.laser_wall_ranges(angles=angles, laser_xy=(-0.1, 0.0), laser_yaw=laser_yaw,
                                     wall_x=2.0, half_width=1.0, no_return=no_return)
    out = scan_to_ranges(ranges[None], angle_min=float(angles[0]),
                         angle_increment=float(angles[1] - angles[0]), range_min=0.02,
                         range_max=5.0,
                         laser_on_base=Rigid.from_pose((-0.1, 0.0, 0.09, 0, 0, laser_yaw)))[0]
    inside = np.abs(C.BEARINGS_DEG) < 25
    np.testing.assert_allclose(out[inside], 2.0 / np.cos(C.BEARINGS_RAD[inside]), atol=0.03)
    np.testing.assert_array_equal(out[np.abs(C.BEARINGS_DEG) > 29], C.R_MAX)


def test_readings_at_range_max_or_below_range_min_are_no_return() -> None:
    """Stage reports no return as exactly range_max: those rays are free space, not a 5 m wall;
    a reading just inside the limits is a return."""
    angles = np.deg2rad(np.arange(-45.0, 45.0, 1.0) + 0.5)  # one ray per sector centre
    ranges = np.full(angles.shape, 5.0, np.float32)  # range_max everywhere ...
    ranges[10], ranges[20], ranges[30] = 4.99, 0.01, 0.05  # ... a return, too near, a return
    out = scan_to_ranges(ranges[None], angle_min=float(angles[0]),
                         angle_increment=math.radians(1.0), range_min=0.02, range_max=5.0,
                         laser_on_base=Rigid.identity())[0]
    expected = np.full(C.J, C.R_MAX, np.float32)
    expected[10], expected[30] = 4.99, 0.05
    np.testing.assert_allclose(out, expected, atol=1e-5)


def test_upside_down_laser_mirrors_its_angles() -> None:
    """A laser rolled by 180 deg sweeps clockwise: its +30.5 deg ray points 30.5 deg right."""
    angles = np.deg2rad(np.arange(-90.0, 90.5, 0.5))
    ranges = np.full(angles.shape, np.inf, np.float32)
    ranges[np.argmin(np.abs(angles - math.radians(30.5)))] = 1.5
    out = scan_to_ranges(ranges[None], angle_min=float(angles[0]),
                         angle_increment=math.radians(0.5), range_min=0.1, range_max=10.0,
                         laser_on_base=Rigid.from_pose((0, 0, 0.2, math.pi, 0, 0)))[0]
    assert np.argmin(out) == 14  # the sector [-31, -30) deg
    assert out.min() == pytest.approx(1.5, abs=1e-5)


# --- agreement with the simulator ---------------------------------------------------------------
SIM_SPLITS = ("train", "val")
SIM_TOLERANCE_M = 0.05
"""docs/robot_import.md: on simulated depth frames, >= 95 % of the rays that the camera can see
(not at an obstacle's edge) agree with the simulator's planar ranges within 5 cm."""


def test_geometric_conversion_agrees_with_simulator_ranges() -> None:
    """Depth frames of the simulator's camera vs its analytic planar ranges (demo scenes)."""
    from frtools.core.geometry import planar_ranges
    from frtools.sim.robots import make_robot
    from frtools.sim.scenes import cohort_size, make_scene
    from frtools.sim.sensors import DepthCamera
    from frtools.sim.world import build_world

    errors, truths = [], []
    off = np.zeros(3)
    cases = [(split, i) for split in SIM_SPLITS for i in range(cohort_size("demo", split))]
    for split, index in cases:
        scene = make_scene("demo", split, index)
        robot = make_robot("base")
        world = build_world(scene, robot)
        world.reset()
        camera = DepthCamera(world)
        off = camera.offset_body
        root_z = float(world.root_pos()[2])
        (sx, sy, _), (gx, gy) = scene.start, scene.goal
        for f in np.linspace(0.0, 0.8, 6):
            t = 8.0 * f
            pose = np.array([sx + f * (gx - sx), sy + f * (gy - sy),
                             math.atan2(gy - sy, gx - sx) + 0.3 * math.sin(7 * f)])
            truth = planar_ranges(scene, t, pose)[0]
            if truth.min() < 0.8:  # the robot would be inside or touching an obstacle
                continue
            robot.reset(world.model, world.data, x=pose[0], y=pose[1], yaw=pose[2])
            world.move_obstacles(t)
            mujoco.mj_forward(world.model, world.data)
            ours = depth_to_ranges(camera.render()[None], intrinsics=camera_intrinsics(),
                                   cam_pose_on_base=(off[0], off[1], off[2], 0, 0, 0),
                                   band=(0.1 - root_z, 0.6 - root_z))[0]
            errors.append(ours - truth)
            truths.append(truth)
    err, truth = np.abs(np.array(errors)), np.array(truths)
    assert len(err) >= 30
    # Rays the camera (ahead of the root, +-51 deg) can see, away from obstacle edges.
    px = truth * np.cos(C.BEARINGS_RAD) - off[0]
    py = truth * np.sin(C.BEARINGS_RAD)
    visible = (np.abs(np.arctan2(py, px)) < math.radians(C.CAM_HFOV_DEG / 2) - 0.01) & \
        (truth < C.R_MAX)
    jump = np.abs(np.diff(truth, axis=1)) > 0.3
    edge = np.zeros_like(visible)
    edge[:, 1:] |= jump
    edge[:, :-1] |= jump
    seen = visible & ~edge
    assert seen.sum() > 500
    assert np.median(err[seen]) < 0.01
    assert (err[seen] <= SIM_TOLERANCE_M).mean() >= 0.95
    # Free rays read R_MAX, except where the camera cannot see them (beside a near obstacle,
    # outside its field of view): those take the nearest seen sector's range (conservative).
    free = truth >= C.R_MAX
    assert (err[free] == 0).mean() >= 0.95
