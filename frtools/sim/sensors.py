"""Simulated sensors: the depth camera, planar range fields, and the online range source.

Rays see only the scene's geom groups (world.py), never the robot. The planar range rays go
through `mujoco.mj_multiRay`; the depth camera's 14,400 rays are cast analytically against the
ground and the obstacles (raycast.py: the same geometry as mj_multiRay, several times faster),
and through mj_multiRay only in a scene with a geom that caster does not cover.

- Depth camera: 160 x 90 px, 102 deg horizontal FOV, square pixels, optical-axis (z) depth,
  looking along the root's +x from `camera_forward_m` ahead of the root at `camera_height_m`
  above the ground (body-fixed: it pitches and rolls with the trunk). Ray directions are scaled
  so that their optical z component is 1, so mj_multiRay's distance is the z-depth itself.
  Depth outside the 0.1-6 m clip reads 0 (no return), the 16UC1 convention.
- Planar ranges: horizontal rays from the root's (x, y) at RANGE_PLANE_Z_M, bearings relative
  to the root's yaw, obstacles only, clipped to R_MAX. geometry.planar_ranges computes the same
  field analytically from the scene description.
- Online ranges (/frtools/ranges): `make_range_source("geometry")` is the geometric field with
  GeometryRanges' seeded noise model; PERCEPTION adds `learned:PATH` (depth -> ranges).
"""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.errors import UsageError
from frtools.logs.messages import camera_intrinsics
from frtools.sim.raycast import GridCaster, grid_caster
from frtools.sim.world import GROUND_GROUP, OBSTACLE_GROUP, World

RANGE_PLANE_Z_M = 0.3
"""Height of the planar range rays; every obstacle is taller (cohorts.toml heights >= 0.6 m)."""
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Columns: the optical frame's x (right), y (down), z (forward) in the body frame (REP-103)."""
OPTICAL_QUAT_XYZW = (-0.5, 0.5, -0.5, 0.5)
"""The rotation BODY_FROM_OPTICAL as a quaternion, for base_link -> camera on /tf_static."""
DEPTH_MARGIN_M = 0.5
"""The analytic caster casts obstacles to DEPTH_MAX plus this (beyond, every pixel reads 0)."""


def _groups(*groups: int) -> NDArray[np.uint8]:
    mask = np.zeros(6, dtype=np.uint8)
    mask[list(groups)] = 1
    return mask


SCENE_GROUPS = _groups(GROUND_GROUP, OBSTACLE_GROUP)
OBSTACLE_GROUPS = _groups(OBSTACLE_GROUP)


def camera_offset_body(world: World) -> NDArray[np.float64]:
    """(3,) camera position in the root body frame: `camera_forward_m` ahead, and
    `camera_height_m` above the ground when the robot stands as placed by reset()."""
    robot = world.robot
    return np.array([robot.camera_forward_m, 0.0,
                     robot.camera_height_m - float(world.root_pos()[2])])


class DepthCamera:
    """The forward depth camera of a world's robot."""

    def __init__(self, world: World, *, width: int = C.CAM_WIDTH, height: int = C.CAM_HEIGHT,
                 hfov_deg: float = C.CAM_HFOV_DEG, analytic: bool = True) -> None:
        self.width, self.height = width, height
        fx, fy, cx, cy = camera_intrinsics(width, height, hfov_deg)
        u, v = np.meshgrid(np.arange(width), np.arange(height))
        optical = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u, dtype=float)], axis=-1)
        self._dirs_body = (optical.reshape(-1, 3) @ BODY_FROM_OPTICAL.T)  # (H*W, 3), x = 1
        self._vec = np.empty(height * width * 3)
        self._dist = np.empty(height * width)
        self._geomid = np.empty(height * width, dtype=np.int32)
        self._world = world
        self.offset_body = camera_offset_body(world)
        """(3,) camera position in the root body frame."""
        longest = float(np.linalg.norm(self._dirs_body, axis=1).max())
        self.cutoff_m = C.DEPTH_MAX * longest + 1.0
        """mj_multiRay's cutoff for these rays: past every distance within the depth clip."""
        self._caster: GridCaster | None = None
        if analytic:
            self._caster = grid_caster(
                world.model, world.data, groups=SCENE_GROUPS,
                a=(np.arange(width, dtype=np.float64) - cx) / fx,
                b=(np.arange(height, dtype=np.float64) - cy) / fy,
                depth_limit=C.DEPTH_MAX + DEPTH_MARGIN_M)
        self.analytic = self._caster is not None
        """True if frames are cast analytically (raycast.py), False if through mj_multiRay."""

    def position(self) -> NDArray[np.float64]:
        """(3,) world position of the camera now."""
        return self._world.root_pos() + self._world.root_xmat() @ self.offset_body

    def rays(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The frame's rays now: origin (3,) and directions (H*W, 3), world frame, row-major,
        each scaled so that its distance is the optical z-depth (as given to mj_multiRay)."""
        vec = self._vec.reshape(-1, 3)
        np.matmul(self._dirs_body, self._world.root_xmat().T, out=vec)
        return self.position(), vec

    def cast_multiray(self) -> NDArray[np.float64]:
        """(H*W,) distances of this frame's rays through mj_multiRay (-1 = no hit): the
        reference the analytic caster is tested and benchmarked against."""
        world = self._world
        pnt, vec = self.rays()
        mujoco.mj_multiRay(world.model, world.data, pnt, vec.reshape(-1), SCENE_GROUPS, 1, -1,
                           self._geomid, self._dist, None, self.height * self.width,
                           self.cutoff_m)
        return self._dist

    def render(self) -> NDArray[np.float32]:
        """(H, W) float32 z-depth in metres; 0 where nothing is within the 0.1-6 m clip."""
        if self._caster is None:
            dist = self.cast_multiray()
        else:
            dist = self._caster.cast(self._world.data, self.position(), self._world.root_xmat())
        depth = dist.astype(np.float32)
        depth[(depth < C.DEPTH_MIN) | (depth > C.DEPTH_MAX)] = 0.0
        return depth.reshape(self.height, self.width)


class PlanarRays:
    """Horizontal range rays from the root at RANGE_PLANE_Z_M (obstacles only)."""

    def __init__(self, world: World, bearings_rad: NDArray[np.float64]) -> None:
        self._world = world
        self.bearings = np.asarray(bearings_rad, dtype=np.float64)
        n = len(self.bearings)
        self._vec = np.zeros((n, 3))
        self._dist = np.empty(n)
        self._geomid = np.empty(n, dtype=np.int32)
        self._pnt = np.zeros(3)

    def cast(self, pose: NDArray[np.float64]) -> NDArray[np.float64]:
        """(J,) ranges in metres from pose (x, y, yaw), clipped to R_MAX."""
        ang = pose[2] + self.bearings
        self._vec[:, 0] = np.cos(ang)
        self._vec[:, 1] = np.sin(ang)
        self._pnt[:] = (pose[0], pose[1], RANGE_PLANE_Z_M)
        w = self._world
        mujoco.mj_multiRay(w.model, w.data, self._pnt, self._vec.reshape(-1), OBSTACLE_GROUPS, 1,
                           -1, self._geomid, self._dist, None, len(self.bearings), C.R_MAX + 1.0)
        d = self._dist
        return np.where((d < 0.0) | (d > C.R_MAX), C.R_MAX, d)


# --- the online range source -----------------------------------------------------------------
class RangeSource(Protocol):
    """What produces /frtools/ranges, the field the robot uses online."""

    name: str
    """Written to the run metadata ('geometry', 'learned:<path>')."""

    def reset(self, *, seed: int) -> None:
        """Start an episode."""

    def observe(self, *, depth_m: NDArray[np.float32] | None,
                ranges_gt: NDArray[np.float64]) -> NDArray[np.float32]:
        """(J,) float32 metres in (0, R_MAX] from this frame's depth (H, W) and geometric field."""


RANGE_NOISE_SIGMA_M = 0.02
"""Noise floor of the geometric range source: depth-derived ranges are good to about 2 cm."""
RANGE_NOISE_REL = 0.01
"""Range-proportional noise: stereo depth error grows with distance (1 % of the range)."""
RANGE_NOISE_MIN_M = 0.05
"""Noisy ranges are kept above this, so a range field stays positive."""


class GeometryRanges:
    """The geometric field plus seeded Gaussian noise, sigma = 0.02 m + 1 % of the range.

    Independent per ray and frame; rays with no return (R_MAX) stay at R_MAX, others are
    clipped to [RANGE_NOISE_MIN_M, R_MAX]. The noise stream is seeded per episode.
    """

    name = "geometry"

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)

    def reset(self, *, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def observe(self, *, depth_m: NDArray[np.float32] | None,
                ranges_gt: NDArray[np.float64]) -> NDArray[np.float32]:
        sigma = RANGE_NOISE_SIGMA_M + RANGE_NOISE_REL * ranges_gt
        noisy = ranges_gt + sigma * self._rng.standard_normal(ranges_gt.shape)
        out = np.where(ranges_gt >= C.R_MAX, C.R_MAX,
                       np.minimum(np.maximum(noisy, RANGE_NOISE_MIN_M), C.R_MAX))  # = np.clip
        return out.astype(np.float32)


def make_range_source(spec: str) -> RangeSource:
    """The online range source named by `--ranges`: 'geometry' (default) or 'learned:PATH'."""
    if spec == "geometry":
        return GeometryRanges()
    if spec.startswith("learned:"):
        from frtools.models.perception import LearnedRanges

        path = spec.removeprefix("learned:")
        if not path:
            raise UsageError("--ranges learned:PATH: PATH (best.pt or best.onnx) is missing")
        return LearnedRanges(path)
    raise UsageError(f"--ranges {spec!r}: expected 'geometry' or 'learned:PATH'")


__all__ = ["OPTICAL_QUAT_XYZW", "RANGE_PLANE_Z_M", "DepthCamera", "GeometryRanges", "PlanarRays",
           "RangeSource", "camera_offset_body", "make_range_source"]
