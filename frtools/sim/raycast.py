"""Depth-camera rays cast analytically against the scene: the ground plane and the obstacles,
vertical prisms (cylinders, and boxes turned about z only; walls are boxes).

It computes what `mujoco.mj_multiRay` computes over the scene's geom groups (world.py), several
times faster: for every ray `pnt + x * vec`, the smallest x >= 0 at which it meets a surface
(the exit point when it starts inside a geom), inf where it meets none, up to `depth_limit`
(farther obstacles are not cast). Positions and orientations are read from MjData
(`geom_xpos`, `geom_xmat`) at every frame, as mj_multiRay reads them, so moving obstacles are
where physics has them.

Per frame: the ground in closed form for every ray; then each obstacle only on the rays of the
image rectangle that bounds the projection of its bounding box (clipped to just ahead of the
camera, so that an obstacle beside or around the camera is covered too; one wholly behind it or
beyond `depth_limit` is skipped). Each rectangle is intersected exactly as one dense block of
rays, with MuJoCo's own formulas (slabs for box faces and the vertical extent, the quadratic for
a cylinder's side), and the nearest hit per ray is kept. tests/sim/test_raycast.py holds it to
mj_multiRay itself: every pixel within a micrometre.

`grid_caster` returns None when the scene holds a geom this caster does not cover (another
shape, a tilted or jointed obstacle, a plane other than the level ground); the camera then uses
mj_multiRay.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

MINVAL = 1e-15
"""MuJoCo's mjMINVAL: a cylinder's side is not cast for rays closer than this to vertical."""
NEAR_PLANE_M = 1e-6
"""The bounding boxes are clipped this far ahead of the camera: only a ray meeting an obstacle
solely within a micrometre of the camera's image plane could be missed."""
_PIXEL_MARGIN = 1
"""Columns and rows kept beyond each projected rectangle, so that rounding never culls a grazing
ray (exactness is the intersection's job; the culling only has to keep every ray that can hit)."""
_TILT_TOL = 1e-9
"""An obstacle's z axis must be vertical to this tolerance to be cast as a vertical prism."""
_WITHIN_M = 1e-300
"""The camera is within a prism's height when it is this far inside both z faces: far enough
that a z entry (a face's offset over a ray's z component, at most about 1.6 in size) can never
round to zero."""
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                  dtype=np.float64)
"""The 8 corners of a box as signs of its half extents."""
_EDGES = np.array([(i, i ^ bit) for i in range(8) for bit in (1, 2, 4) if i < i ^ bit])
"""(12, 2) the corner pairs that are a box's edges (they differ in one sign)."""


class GridCaster:
    """Casts the rays of a pinhole grid from one point against the ground and vertical prisms.

    A ray's body direction is (1, -a_u, -b_v) for the grid's normalised image coordinates a (W,)
    (right) and b (H,) (down), so its distance x is its depth along the body's x axis.
    """

    def __init__(self, *, ground: int, cylinders: list[int], boxes: list[int],
                 model: mujoco.MjModel, a: NDArray[np.float64], b: NDArray[np.float64],
                 depth_limit: float) -> None:
        self._ground_half = model.geom_size[ground, :2].copy()
        self._ids = np.array(cylinders + boxes, dtype=np.intp)
        self._ncyl = len(cylinders)
        size = model.geom_size[self._ids]
        # Half extents (x, y, z) of each prism in its frame; a cylinder's x and y are its radius.
        self._half = size.copy()
        self._half[: self._ncyl] = size[: self._ncyl][:, [0, 0, 1]]
        self._half_list: list[list[float]] = self._half.tolist()
        self._corners = _SIGNS[None] * self._half[:, None, :]  # (M, 8, 3), prism frame
        self._width, self._height = len(a), len(b)
        self._a, self._b = a, b
        self._a_flat = np.tile(a, len(b))  # (H*W,) per ray, row-major
        self._fx, self._fy = 1.0 / (a[1] - a[0]), 1.0 / (b[1] - b[0])
        self._cx, self._cy = -a[0] * self._fx, -b[0] * self._fy
        self._focal = np.array([self._fx, self._fy])
        self._depth_limit = depth_limit
        longest = float(np.sqrt(1.0 + np.max(a ** 2) + np.max(b ** 2)))
        self._reach_m = depth_limit * longest
        self._steep_cos = 1.0 / longest - 1e-9
        """A ray can be vertical only if the camera's axis is this close (cosine) to vertical."""
        """How far from the camera a ray reaches before its depth passes depth_limit."""
        self._rows = np.arange(self._height)
        self._row_start = self._rows * self._width

    # --- one frame -------------------------------------------------------------------------------
    def cast(self, data: mujoco.MjData, pnt: NDArray[np.float64], rot: NDArray[np.float64]
             ) -> NDArray[np.float64]:
        """(H*W,) distance x along each ray to the nearest surface, inf where none; row-major.

        pnt: (3,) the rays' origin; rot: (3, 3) the camera body's rotation (world from body)."""
        # Ray z components: R[2] . (1, -a, -b), for the whole grid as an outer sum.
        vz_image = (rot[2, 0] - self._b * rot[2, 2])[:, None] - (self._a * rot[2, 1])[None, :]
        vz = vz_image.reshape(-1)
        # The ground z = 0, met from above only (MuJoCo: rays with vz > -MINVAL miss it).
        dist: NDArray[np.float64] = np.full(vz.shape, np.inf)
        if pnt[2] >= 0.0:  # (a camera below the ground meets it behind every ray)
            np.divide(-pnt[2], vz, out=dist, where=vz < -MINVAL)
        if float(np.hypot(pnt[0], pnt[1])) + self._reach_m > min(self._ground_half):
            for axis in (0, 1):  # the plane's edge may be in reach
                v = ((rot[axis, 0] - self._b * rot[axis, 2])[:, None]
                     - (self._a * rot[axis, 1])[None, :]).reshape(-1)
                dist[np.abs(pnt[axis] + dist * v) > self._ground_half[axis]] = np.inf
        if len(self._ids):
            self._obstacles(data, pnt, rot, dist, vz_image)
        return dist

    def _obstacles(self, data: mujoco.MjData, pnt: NDArray[np.float64], rot: NDArray[np.float64],
                   dist: NDArray[np.float64], vz_image: NDArray[np.float64]) -> None:
        """Lower `dist` where a ray meets an obstacle first, one prism's image rectangle at a
        time (a handful are in view: the loop costs less than gathering ragged candidates).
        Per-prism scalars are Python floats: numpy's cost per call exceeds their arithmetic.
        vz_image: (H, W) the rays' world z components, as cast() computed them for the ground."""
        mat = data.geom_xmat[self._ids].reshape(-1, 3, 3)
        dif = pnt - data.geom_xpos[self._ids]  # (M, 3) camera relative to each prism's centre
        rectangles = self._rectangles(mat, dif, rot)
        if not rectangles:
            return
        local = np.einsum("mji,mj->mi", mat, dif).tolist()  # the camera in each prism's frame
        # A ray's direction in the prism's frame: C (1, -a, -b), C = mat^T rot, component k
        # (C[k, 0] - C[k, 2] b) - C[k, 1] a: its row and column terms for every prism at once
        # (elementwise, so the same floats as per rectangle; a numpy call per term and
        # rectangle costs more than the whole image's terms).
        coef_array = np.einsum("mji,jk->mik", mat, rot)
        coef = coef_array.tolist()
        row_term = coef_array[:, :, 0, None] - coef_array[:, :, 2, None] * self._b  # (M, 3, H)
        col_term = coef_array[:, :, 1, None] * self._a  # (M, 3, W)
        # A prism turned about z only has C's last row equal to R's (mat's z column is exactly
        # (0, 0, 1)): its rays' z components are then the ground's, the same floats from the
        # same operations, so the rectangle's are a view of vz_image. Not where R's row holds a
        # zero, whose sign C's sum could flip.
        rot_z = rot[2].tolist()
        shared_z = all(rot_z)
        image = dist.reshape(self._height, self._width)
        steep = abs(float(rot[2, 0])) >= self._steep_cos
        with np.errstate(divide="ignore", invalid="ignore"):  # parallel rays, missed discs
            for m, u0, u1, v0, v1 in rectangles:
                (l0, l1, l2), (h0, h1, h2) = local[m], self._half_list[m]
                neg, pos = (-h0 - l0, -h1 - l1, -h2 - l2), (h0 - l0, h1 - l1, h2 - l2)
                if m < self._ncyl:
                    disc_c = l0 * l0 + l1 * l1 - h0 * h0
                    inside = disc_c <= 0.0 and abs(l2) <= h2
                else:
                    inside = abs(l0) <= h0 and abs(l1) <= h1 and abs(l2) <= h2
                rows, cols = slice(v0, v1 + 1), slice(u0, u1 + 1)
                lvx = row_term[m, 0, rows, None] - col_term[m, 0, None, cols]  # (h, w)
                lvy = row_term[m, 1, rows, None] - col_term[m, 1, None, cols]
                if shared_z and coef[m][2] == rot_z:
                    lvz = vz_image[rows, cols]
                else:
                    lvz = row_term[m, 2, rows, None] - col_term[m, 2, None, cols]
                if m < self._ncyl:
                    enter, leave = _disc(l0, l1, disc_c, lvx, lvy, steep=steep)
                else:
                    ex, lx = _slab(neg[0], pos[0], lvx)
                    ey, ly = _slab(neg[1], pos[1], lvy)
                    enter, leave = np.maximum(ex, ey, out=ex), np.minimum(lx, ly, out=lx)
                view = image[rows, cols]
                if not inside and neg[2] < -_WITHIN_M and pos[2] > _WITHIN_M:
                    # The usual case: the camera outside the prism but within its height. Every
                    # ray then enters the z slab behind the camera (its entry is < 0), so the
                    # entry into the prism, max(entry into the x-y section, z entry), is the x-y
                    # entry wherever that is >= 0, the only entries kept: the same hits as below,
                    # without the z entry.
                    lz = np.divide(neg[2], lvz)
                    np.maximum(lz, np.divide(pos[2], lvz), out=lz)
                    np.minimum(leave, lz, out=leave)
                    hit = enter >= 0.0
                    hit &= enter <= leave
                    # (np.minimum's where= argument is several times slower than np.where.)
                    np.minimum(view, np.where(hit, enter, np.inf), out=view)
                    continue
                ez, lz = _slab(neg[2], pos[2], lvz)
                enter = np.maximum(enter, ez)  # NaN (a missed disc) stays NaN and compares False
                leave = np.minimum(leave, lz)
                if inside:  # from inside (or on) a prism, a ray meets it where it leaves
                    x = np.where((enter <= leave) & (leave >= 0.0),
                                 np.where(enter >= 0.0, enter, leave), np.inf)
                else:  # from outside, a ray that meets the prism enters it ahead of the camera
                    x = np.where((enter <= leave) & (enter >= 0.0), enter, np.inf)
                np.minimum(view, x, out=view)

    def _rectangles(self, mat: NDArray[np.float64], dif: NDArray[np.float64],
                    rot: NDArray[np.float64]) -> list[tuple[int, int, int, int, int]]:
        """(prism, first column, last column, first row, last row) of the rays that can meet
        each prism, for the prisms that some ray can meet: the image rectangle bounding its
        bounding box's part ahead of the camera (clipped at NEAR_PLANE_M); none for a prism
        wholly behind the camera, beyond depth_limit or beside the image."""
        # matmul, not einsum (a third of the cost): only the culling sees these values, and its
        # pixel margin absorbs any rounding difference.
        rel = np.matmul(self._corners, mat.transpose(0, 2, 1)) - dif[:, None, :]  # camera->corner
        cam = np.matmul(rel, rot)  # (M, 8, 3) in the camera body frame
        ahead = cam[:, :, 0]
        nearest, farthest = ahead.min(axis=1).tolist(), ahead.max(axis=1).tolist()
        if any(near < NEAR_PLANE_M <= far for near, far in zip(nearest, farthest, strict=True)):
            boxes = self._clipped_rectangles(cam, ahead >= NEAR_PLANE_M).tolist()
            return [(m, *box) for m, box in enumerate(boxes) if box[1] >= box[0]
                    and box[3] >= box[2]]
        # Each prism wholly ahead or wholly behind (the usual frame): u = cx - fx side / ahead
        # falls as fx side / ahead grows, so the extreme corners give the extreme columns (and
        # rows), in the same floating-point values as projecting every corner.
        with np.errstate(divide="ignore", invalid="ignore"):  # prisms behind: not used
            scaled = cam[:, :, 1:] * self._focal / ahead[:, :, None]  # fx side/ahead, fy up/ahead
        high, low = scaled.max(axis=1).tolist(), scaled.min(axis=1).tolist()
        (cx, cy), last_u, last_v = (self._cx, self._cy), self._width - 1, self._height - 1
        out = []
        for m, (near, far) in enumerate(zip(nearest, farthest, strict=True)):
            if far < NEAR_PLANE_M or near > self._depth_limit:
                continue
            u0 = math.floor(cx - high[m][0]) - _PIXEL_MARGIN
            u1 = math.ceil(cx - low[m][0]) + _PIXEL_MARGIN
            v0 = math.floor(cy - high[m][1]) - _PIXEL_MARGIN
            v1 = math.ceil(cy - low[m][1]) + _PIXEL_MARGIN
            if u0 > last_u or u1 < 0 or v0 > last_v or v1 < 0:
                continue  # entirely beside the image
            out.append((m, max(u0, 0), min(u1, last_u), max(v0, 0), min(v1, last_v)))
        return out

    def _clipped_rectangles(self, cam: NDArray[np.float64], ok: NDArray[np.bool_]
                            ) -> NDArray[np.intp]:
        """_rectangles where a prism's bounding box crosses the near plane: the crossing points
        of its edges are vertices of the clipped box."""
        ahead, side, up = cam[:, :, 0], cam[:, :, 1], cam[:, :, 2]
        # Where its edges cross the near plane are vertices of the clipped box (projected far
        # out to the side the box extends to).
        a0, a1 = ahead[:, _EDGES[:, 0]], ahead[:, _EDGES[:, 1]]
        with np.errstate(divide="ignore", invalid="ignore"):  # non-crossing edges: unused
            s = (NEAR_PLANE_M - a0) / (a1 - a0)
            side = np.concatenate([side, side[:, _EDGES[:, 0]] + s * (
                side[:, _EDGES[:, 1]] - side[:, _EDGES[:, 0]])], axis=1)
            up = np.concatenate([up, up[:, _EDGES[:, 0]] + s * (
                up[:, _EDGES[:, 1]] - up[:, _EDGES[:, 0]])], axis=1)
        ok = np.concatenate([ok, (a0 - NEAR_PLANE_M) * (a1 - NEAR_PLANE_M) < 0.0], axis=1)
        depth = np.concatenate([ahead, np.full_like(a0, NEAR_PLANE_M)], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self._cx - self._fx * side / depth
            v = self._cy - self._fy * up / depth
        limits = np.stack([np.where(ok, u, np.inf).min(axis=1),
                           np.where(ok, u, -np.inf).max(axis=1),
                           np.where(ok, v, np.inf).min(axis=1),
                           np.where(ok, v, -np.inf).max(axis=1)], axis=1)  # (M, 4)
        margin = np.array([-_PIXEL_MARGIN, _PIXEL_MARGIN, -_PIXEL_MARGIN, _PIXEL_MARGIN])
        rounded = np.where(margin < 0, np.floor(limits), np.ceil(limits)) + margin
        last = np.array([self._width - 1, self._width - 1, self._height - 1, self._height - 1])
        boxes: NDArray[np.intp] = np.clip(rounded, 0, last).astype(np.intp)
        outside = (rounded[:, 0] > last[0]) | (rounded[:, 1] < 0) | (rounded[:, 2] > last[2]) \
            | (rounded[:, 3] < 0) | ~ok.any(axis=1) | (ahead.min(axis=1) > self._depth_limit)
        boxes[outside, 1] = -1
        return boxes


def _slab(neg: NDArray[np.float64], pos: NDArray[np.float64], direction: NDArray[np.float64]
          ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Entry and exit x of a ray through the slab |origin + x direction| <= half, given
    neg = -half - origin and pos = half - origin (MuJoCo's faces: (side half - origin) /
    direction). A ray parallel to the slab gets (-inf, inf) inside it and (inf, inf) or
    (-inf, -inf) outside, from IEEE division by zero."""
    t1 = neg / direction
    t2 = pos / direction
    return np.minimum(t1, t2), np.maximum(t1, t2)


def _disc(px: float, py: float, c: float, vx: NDArray[np.float64], vy: NDArray[np.float64], *,
          steep: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Entry and exit x of a ray's horizontal trace through a disc at the origin: MuJoCo's
    quadratic a x^2 + 2 b x + c = 0 with c = |p|^2 - r^2; NaN where it misses. A vertical ray
    (a < MINVAL) is inside the disc's column for all x, or never; there is none unless `steep`
    (the camera's axis within the image's half-angle of vertical)."""
    a = vx * vx + vy * vy
    b = vx * px + vy * py
    root = np.sqrt(b * b - a * c)  # NaN where the trace misses the disc
    np.negative(b, out=b)
    enter = b - root
    enter /= a
    leave = np.add(b, root, out=root)
    leave /= a
    if not steep:
        return enter, leave
    vertical = a < MINVAL
    if vertical.any():  # a camera looking nearly straight down: never while walking
        over = vertical & (c <= 0.0)
        enter[vertical], leave[vertical] = np.nan, np.nan
        enter[over], leave[over] = -np.inf, np.inf
    return enter, leave


def grid_caster(model: mujoco.MjModel, data: mujoco.MjData, *, groups: NDArray[np.uint8],
                a: NDArray[np.float64], b: NDArray[np.float64], depth_limit: float
                ) -> GridCaster | None:
    """A GridCaster for the visible geoms of `groups` (a 6-byte mask, as mj_multiRay's), or None
    if one of them is not the level ground plane or a vertical cylinder or box whose body is
    welded to the world or a mocap body. `data` must hold the geom poses (mj_kinematics)."""
    ground: int | None = None
    cylinders: list[int] = []
    boxes: list[int] = []
    for g in range(model.ngeom):
        group = min(max(int(model.geom_group[g]), 0), 5)
        if not groups[group] or _invisible(model, g):
            continue
        kind = int(model.geom_type[g])
        mat = data.geom_xmat[g]
        if kind == mujoco.mjtGeom.mjGEOM_PLANE:
            level = np.array_equal(mat, np.eye(3).reshape(-1)) and \
                not np.any(data.geom_xpos[g])
            if ground is not None or not level:
                return None
            ground = g
        elif kind in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX):
            vertical = abs(mat[8] - 1.0) <= _TILT_TOL and \
                max(abs(mat[2]), abs(mat[5]), abs(mat[6]), abs(mat[7])) <= _TILT_TOL
            body = int(model.geom_bodyid[g])
            jointed = model.body_mocapid[body] < 0 and model.body_weldid[body] != 0
            if not vertical or jointed:  # a jointed body could tilt later
                return None
            (cylinders if kind == mujoco.mjtGeom.mjGEOM_CYLINDER else boxes).append(g)
        else:
            return None
    if ground is None:
        return None
    return GridCaster(ground=ground, cylinders=cylinders, boxes=boxes, model=model, a=a, b=b,
                      depth_limit=depth_limit)


def _invisible(model: mujoco.MjModel, g: int) -> bool:
    """mj_multiRay skips geoms with zero alpha (their own, or their material's)."""
    mat = int(model.geom_matid[g])
    alpha = model.mat_rgba[mat, 3] if mat >= 0 else model.geom_rgba[g, 3]
    return bool(alpha == 0)


__all__ = ["GridCaster", "grid_caster"]
