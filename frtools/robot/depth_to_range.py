"""Geometric depth-to-range conversion: a depth image becomes the 90-ray planar range field.

Method (used when `frtools record --from-bag` runs without `--perception`):

1. Every pixel (u, v) with depth d in the camera clip [DEPTH_MIN, DEPTH_MAX] is back-projected
   through the pinhole intrinsics to the point d * ((u - cx) / fx, (v - cy) / fy, 1) of the optical
   frame, then moved into the base frame with the camera's pose on the base.
2. Points whose base-frame height z lies inside the band (zmin, zmax) are obstacles; floor and
   ceiling pixels fall outside the band and are ignored.
3. Each point has a planar distance hypot(x, y) from the base origin and a bearing atan2(y, x)
   about the base's forward axis. Bearing j's value is the nearest planar distance among the
   obstacle points inside its sector [phi_j - 0.5 deg, phi_j + 0.5 deg), clipped to R_MAX.
4. Free space is only what the band itself shows: a pixel with no return whose ray is inside
   the band at the far clip marks its sector observed-free (R_MAX). A floor pixel says nothing
   about its sector at band height (with the camera ahead of the base, a near floor point and a
   far wall point of one pixel column have different bearings about the base).
5. A sector with neither (outside the field of view, between two pixel columns, or only floor)
   takes the value of the nearest observed sector, so a narrower camera never reports free space
   it did not see; a frame with no observed sector at all reads R_MAX.

The laser-scan path (`scan_to_range.py`) uses the same sector minimum (`sector_minimum`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.robot.frames import OPTICAL_FROM_LINK, rpy_matrix

CHUNK_PIXELS = 4_000_000
"""Pixels converted at once (bounds memory on long bags with large images)."""


def sector_minimum(bearing_rad: NDArray[np.floating], distance_m: NDArray[np.floating], *,
                   hit: NDArray[np.bool_], observed: NDArray[np.bool_] | None = None,
                   bearings_rad: NDArray[np.floating] = C.BEARINGS_RAD,
                   r_max: float = C.R_MAX) -> NDArray[np.float32]:
    """Minimum planar distance per bearing sector, with the coverage fill of the module doc.

    bearing_rad, distance_m, hit: (B, N) per point; `hit` marks obstacle returns. observed:
    (B, N) points that show their sector was looked at (default: every point; hits always do).
    bearings_rad: (J,) ascending, evenly spaced sector centres. Returns (B, J) float32 metres in
    (0, r_max].
    """
    bearings = np.asarray(bearings_rad, dtype=np.float64)
    n_b, _ = bearing_rad.shape
    j = bearings.shape[0]
    step = float(bearings[1] - bearings[0]) if j > 1 else 2 * np.pi
    lo = float(bearings[0]) - step / 2.0
    idx = np.floor((bearing_rad - lo) / step).astype(np.int64)
    inside = (idx >= 0) & (idx < j)
    flat = np.arange(n_b, dtype=np.int64)[:, None] * j + idx
    covered = np.zeros(n_b * j, dtype=bool)
    looked = inside if observed is None else inside & (observed | hit)
    covered[flat[looked]] = True
    out = np.full(n_b * j, np.inf, dtype=np.float64)
    take = inside & hit
    np.minimum.at(out, flat[take], np.asarray(distance_m, dtype=np.float64)[take])
    out = np.minimum(out, r_max).reshape(n_b, j)
    covered = covered.reshape(n_b, j)
    return _fill_uncovered(out, covered, r_max=r_max).astype(np.float32)


def _fill_uncovered(values: NDArray[np.float64], covered: NDArray[np.bool_], *,
                    r_max: float) -> NDArray[np.float64]:
    """Give each uncovered sector the value of the nearest covered one (ties: the nearer range)."""
    if covered.all():
        return values
    n_b, j = values.shape
    cols = np.arange(j)
    left = np.maximum.accumulate(np.where(covered, cols, -1), axis=1)
    right = np.minimum.accumulate(np.where(covered, cols, j)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(n_b)[:, None]
    has_left, has_right = left >= 0, right < j
    v_left = np.where(has_left, values[rows, np.clip(left, 0, j - 1)], np.inf)
    v_right = np.where(has_right, values[rows, np.clip(right, 0, j - 1)], np.inf)
    d_left = np.where(has_left, cols - left, j + 1)
    d_right = np.where(has_right, right - cols, j + 1)
    fill = np.where(d_left < d_right, v_left, np.where(d_right < d_left, v_right,
                                                        np.minimum(v_left, v_right)))
    fill = np.where(np.isfinite(fill), fill, r_max)
    return np.where(covered, values, fill)


def pixel_rays(height: int, width: int, *, intrinsics: Sequence[float]) -> NDArray[np.float64]:
    """(H*W, 3) optical-frame rays (x/z, y/z, 1) of every pixel, row-major."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    return rays.reshape(-1, 3)


def depth_to_ranges(depth: ArrayLike, *, intrinsics: Sequence[float],
                    cam_pose_on_base: Sequence[float],
                    bearings_rad: NDArray[np.floating] = C.BEARINGS_RAD,
                    band: tuple[float, float]) -> NDArray[np.float32]:
    """Planar ranges from z-depth images (method in the module docstring).

    depth: (B, H, W) metres of optical-axis depth; 0, NaN or anything outside the camera clip
    [DEPTH_MIN, DEPTH_MAX] is no return. intrinsics: (fx, fy, cx, cy) pixels.
    cam_pose_on_base: (x, y, z, roll, pitch, yaw) metres and radians of the camera LINK frame
    (x forward, y left, z up) in the base frame; the optical axis is the link's x axis.
    bearings_rad: (J,) ascending sector centres about the base's forward axis.
    band: (zmin, zmax) metres, heights in the BASE frame that count as obstacles.
    Returns (B, J) float32 metres in (0, R_MAX].
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 2:
        d = d[None]
    n_frames, height, width = d.shape
    x, y, z, roll, pitch, yaw = (float(v) for v in cam_pose_on_base)
    rot = rpy_matrix(roll, pitch, yaw) @ OPTICAL_FROM_LINK.T
    dirs = pixel_rays(height, width, intrinsics=intrinsics) @ rot.T  # (P, 3) base-frame per metre
    origin = np.array([x, y, z])
    # Bearing of a pixel with no return: where its ray is at the far clip.
    far = dirs * C.DEPTH_MAX + origin
    far_bearing = np.arctan2(far[:, 1], far[:, 0])
    zmin, zmax = float(band[0]), float(band[1])
    far_in_band = (far[:, 2] >= zmin) & (far[:, 2] <= zmax)
    per_chunk = max(1, CHUNK_PIXELS // (height * width))
    out = np.empty((n_frames, len(bearings_rad)), dtype=np.float32)
    for start in range(0, n_frames, per_chunk):
        block = d[start:start + per_chunk].reshape(-1, height * width)
        valid = np.isfinite(block) & (block >= C.DEPTH_MIN) & (block <= C.DEPTH_MAX)
        dd = np.where(valid, block, 0.0).astype(np.float64)[..., None]
        pts = dd * dirs + origin  # (b, P, 3)
        hit = valid & (pts[..., 2] >= zmin) & (pts[..., 2] <= zmax)
        bearing = np.where(valid, np.arctan2(pts[..., 1], pts[..., 0]), far_bearing)
        dist = np.hypot(pts[..., 0], pts[..., 1])
        out[start:start + per_chunk] = sector_minimum(bearing, dist, hit=hit,
                                                      observed=~valid & far_in_band,
                                                      bearings_rad=bearings_rad)
    return out
