"""The depth camera's analytic caster against mujoco.mj_multiRay itself: the same rays, every
pixel, for every obstacle shape, with the camera pitched and rolled as a walking trunk is."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from frtools import constants as C
from frtools.core.scene import Obstacle, Scene, Segment
from frtools.logs.messages import camera_intrinsics
from frtools.sim.raycast import grid_caster
from frtools.sim.robots import make_robot
from frtools.sim.sensors import SCENE_GROUPS, DepthCamera
from frtools.sim.world import build_world

TOL_M = 1e-6
"""Chosen tolerance: every pixel within a micrometre of mj_multiRay's (silhouettes included)."""


def _reference(camera: DepthCamera) -> np.ndarray:
    """The frame as mj_multiRay casts it, clipped as DepthCamera.render clips."""
    depth = camera.cast_multiray().astype(np.float32)
    depth[(depth < C.DEPTH_MIN) | (depth > C.DEPTH_MAX)] = 0.0
    return depth.reshape(camera.height, camera.width)


def _pose_camera(camera: DepthCamera, world, *, x: float, y: float, z: float, roll: float,
                 pitch: float, yaw: float) -> None:
    """Put the camera at (x, y, z) with the body turned (roll, pitch, yaw), by moving the
    robot's root frame: the sensors see only the scene, so after mj_kinematics that is enough."""
    quat, mat = np.zeros(4), np.zeros(9)
    mujoco.mju_euler2Quat(quat, np.array([roll, pitch, yaw]), "xyz")
    mujoco.mju_quat2Mat(mat, quat)
    world.data.xmat[world.root_body_id] = mat
    world.data.xpos[world.root_body_id] = np.array([x, y, z]) - \
        mat.reshape(3, 3) @ camera.offset_body
    np.testing.assert_allclose(camera.position(), [x, y, z], atol=1e-12)


@pytest.fixture
def mixed_scene(hand_scene):
    """Cylinders, boxes turned about z, a long wall, a crossing mover and a short box."""
    return hand_scene(
        Obstacle(id=0, shape="cylinder", size=(0.3, 1.0), x0=2.5, y0=0.4),
        Obstacle(id=1, shape="cylinder", size=(0.2, 1.7), x0=4.0, y0=-1.2),
        Obstacle(id=2, shape="box", size=(0.6, 0.4, 1.2), x0=3.2, y0=-0.3, yaw=0.7),
        Obstacle(id=3, shape="box", size=(0.2, 9.0, 1.5), x0=5.5, y0=0.0, yaw=-0.25,
                 role="wall"),
        Obstacle(id=4, shape="box", size=(0.5, 0.5, 0.8), x0=1.8, y0=-2.5, yaw=0.2,
                 role="crossing", segments=(Segment(0.0, 6.0, 0.0, 0.9),)),
        Obstacle(id=5, shape="box", size=(0.8, 0.6, 0.2), x0=1.2, y0=0.1, yaw=-0.4),
        Obstacle(id=6, shape="cylinder", size=(0.35, 0.25), x0=1.5, y0=1.1))


def test_analytic_depth_matches_mj_multiray_on_every_pixel(mixed_scene) -> None:
    world = build_world(mixed_scene, make_robot("base"))
    camera = DepthCamera(world)
    assert camera.analytic
    gen = np.random.default_rng(3)
    hits = 0
    for t_s in np.linspace(0.0, 5.0, 24):
        world.move_obstacles(float(t_s))
        mujoco.mj_kinematics(world.model, world.data)
        # Walking heights and tilts, and higher cameras that look down on the short obstacles.
        _pose_camera(camera, world, x=float(gen.uniform(-0.5, 2.0)),
                     y=float(gen.uniform(-1.0, 1.0)), z=float(gen.choice([0.29, 0.35, 0.6, 1.1])),
                     roll=float(gen.uniform(-0.35, 0.35)), pitch=float(gen.uniform(-0.35, 0.5)),
                     yaw=float(gen.uniform(-1.0, 1.0)))
        got, want = camera.render(), _reference(camera)
        np.testing.assert_array_equal(got > 0, want > 0)
        np.testing.assert_allclose(got, want, rtol=0, atol=TOL_M)
        hits += int(((got > 0) & (got < 5.0)).sum())
    assert hits > 24 * 2000  # the frames are full of obstacles and floor, not empty


@pytest.mark.parametrize(("x", "y", "z", "yaw", "what"), [
    (1.2, 0.1, 0.5, 0.0, "above the short box, looking over it"),
    (1.2, 0.1, 0.1, 0.3, "inside the short box: the exit points"),
    (5.2, -0.9, 0.3, -0.25 + math.pi / 2, "beside the wall, its ends behind the camera"),
    (5.36, 0.2, 0.3, -0.25, "a centimetre from the wall's face, looking at it"),
    (2.5, 0.4, 0.5, 0.5, "inside a cylinder"),
])
def test_analytic_depth_matches_mj_multiray_in_close_quarters(mixed_scene, x, y, z, yaw,
                                                              what) -> None:
    world = build_world(mixed_scene, make_robot("base"))
    camera = DepthCamera(world)
    mujoco.mj_kinematics(world.model, world.data)
    _pose_camera(camera, world, x=x, y=y, z=z, roll=0.1, pitch=0.2, yaw=yaw)
    got, want = camera.render(), _reference(camera)
    np.testing.assert_array_equal(got > 0, want > 0, err_msg=what)
    np.testing.assert_allclose(got, want, rtol=0, atol=TOL_M, err_msg=what)


def test_raw_distances_match_mj_multiray_within_the_depth_range(mixed_scene) -> None:
    # Unclipped: the caster's distance (inf = none) is mj_multiRay's (-1 = none) wherever either
    # is within the range the caster promises (DEPTH_MAX plus its margin).
    world = build_world(mixed_scene, make_robot("base"))
    camera = DepthCamera(world)
    world.move_obstacles(2.0)
    mujoco.mj_kinematics(world.model, world.data)
    _pose_camera(camera, world, x=0.3, y=-0.2, z=0.32, roll=-0.2, pitch=0.15, yaw=0.1)
    want = camera.cast_multiray().copy()
    want[want < 0] = np.inf
    pnt, _ = camera.rays()
    fx, fy, cx, cy = camera_intrinsics()
    caster = grid_caster(world.model, world.data, groups=SCENE_GROUPS,
                         a=(np.arange(C.CAM_WIDTH) - cx) / fx,
                         b=(np.arange(C.CAM_HEIGHT) - cy) / fy, depth_limit=6.5)
    assert caster is not None
    got = caster.cast(world.data, pnt, world.root_xmat())
    near = (np.minimum(got, want) <= 6.5)
    np.testing.assert_allclose(got[near], want[near], rtol=0, atol=TOL_M)
    assert near.sum() > 9000


@pytest.mark.parametrize(("geoms", "covered"), [
    ('<geom type="cylinder" size="0.3 0.5" pos="2 0 0.5" group="1"/>', True),
    ('<body mocap="true" pos="2 1 0" euler="0 0 30"><geom type="box" size="0.3 0.2 0.5" '
     'pos="0 0 0.5" group="1"/></body>', True),
    ('<geom type="sphere" size="0.3" pos="2 0 0.5" group="1"/>', False),
    ('<geom type="box" size="0.3 0.2 0.5" pos="2 0 0.5" euler="20 0 0" group="1"/>', False),
    ('<body pos="2 0 0.5"><freejoint/><geom type="box" size="0.3 0.2 0.5" group="1"/></body>',
     False),
    ('<geom type="sphere" size="0.3" pos="2 0 0.5" group="3"/>', True),  # not a scene group
])
def test_the_caster_covers_only_the_level_ground_and_vertical_prisms(geoms, covered) -> None:
    xml = (f'<mujoco><worldbody><geom type="plane" size="60 60 0.1" group="0"/>{geoms}'
           f'</worldbody></mujoco>')
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    caster = grid_caster(model, data, groups=SCENE_GROUPS, a=np.linspace(-1, 1, 8),
                         b=np.linspace(-0.5, 0.5, 4), depth_limit=6.5)
    assert (caster is not None) is covered


def test_the_culling_rectangles_of_prisms_wholly_ahead_are_those_of_the_clipped_path(
        mixed_scene: Scene) -> None:
    # The usual frame takes each rectangle from the extreme corners; the path for a box across
    # the near plane projects every corner (and edge crossing): the same rectangles, to the pixel.
    world = build_world(mixed_scene, make_robot("base"))
    camera = DepthCamera(world)
    caster = camera._caster
    assert caster is not None
    gen = np.random.default_rng(5)
    compared = 0
    for _ in range(40):
        mujoco.mj_kinematics(world.model, world.data)
        _pose_camera(camera, world, x=float(gen.uniform(-3.0, 0.5)),
                     y=float(gen.uniform(-1.0, 1.0)), z=0.3, roll=float(gen.uniform(-0.3, 0.3)),
                     pitch=float(gen.uniform(-0.3, 0.3)), yaw=float(gen.uniform(-1.5, 1.5)))
        pnt, rot = camera.position(), world.root_xmat()
        ids = caster._ids
        mat = world.data.geom_xmat[ids].reshape(-1, 3, 3)
        dif = pnt - world.data.geom_xpos[ids]
        rel = np.matmul(caster._corners, mat.transpose(0, 2, 1)) - dif[:, None, :]
        cam = np.matmul(rel, rot)
        ahead = cam[:, :, 0] >= 1e-6
        if not (ahead.all(axis=1) | ~ahead.any(axis=1)).all():
            continue  # a box across the near plane: both calls take the clipped path
        got = caster._rectangles(mat, dif, rot)
        boxes = caster._clipped_rectangles(cam, ahead).tolist()
        want = [(m, *b) for m, b in enumerate(boxes) if b[1] >= b[0] and b[3] >= b[2]]
        assert got == want
        compared += len(want)
    assert compared > 40  # many prisms in view over the frames


def test_skipping_the_z_entry_within_a_prisms_height_gives_the_same_floats(
        mixed_scene: Scene, monkeypatch: pytest.MonkeyPatch) -> None:
    # Outside a prism but within its height, the caster drops the z slab's entry (always behind
    # the camera there): every distance must be bit for bit that of the full slab test.
    from frtools.sim import raycast

    world = build_world(mixed_scene, make_robot("base"))
    camera = DepthCamera(world)
    caster = camera._caster
    assert caster is not None
    gen = np.random.default_rng(11)
    hits = 0
    for t_s in np.linspace(0.0, 4.0, 12):
        world.move_obstacles(float(t_s))
        mujoco.mj_kinematics(world.model, world.data)
        _pose_camera(camera, world, x=float(gen.uniform(-0.5, 2.0)),
                     y=float(gen.uniform(-1.0, 1.0)), z=float(gen.choice([0.29, 0.6])),
                     roll=float(gen.uniform(-0.3, 0.3)), pitch=float(gen.uniform(-0.3, 0.4)),
                     yaw=float(gen.uniform(-1.0, 1.0)))
        pnt, rot = camera.position(), world.root_xmat()
        fast = caster.cast(world.data, pnt, rot).copy()
        with monkeypatch.context() as patch:
            patch.setattr(raycast, "_WITHIN_M", math.inf)  # every prism through the full test
            full = caster.cast(world.data, pnt, rot)
        np.testing.assert_array_equal(fast.view(np.int64), full.view(np.int64))
        hits += int((fast < 5.0).sum())
    assert hits > 12 * 2000
