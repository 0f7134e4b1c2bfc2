"""Analytic planar geometry of a scene: range fields and surface distances, numpy only.

Every obstacle is a vertical prism (a circle or an oriented rectangle in the plane) that is
taller than the range plane, so planar ray casting needs no simulator. Replay-eval, the oracle
forecaster and the dataset builder use this from a Scene or its JSON (the log attachment); the
simulator's own ray casts (frtools.sim.sensors) agree with it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.core.scene import ObstacleArrays, Scene, as_scene

_INF = np.inf


def _times(t_s: ArrayLike, n: int) -> NDArray[np.float64]:
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim == 0:
        return np.full(n, float(t))
    if t.shape != (n,):
        raise ValueError(f"t_s has shape {t.shape}; expected a scalar or ({n},)")
    return t


def _centres(arrays: ObstacleArrays, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, M, 2) obstacle centres at times t (N,), computed once per distinct time."""
    uniq, inverse = np.unique(t, return_inverse=True)
    return arrays.positions(uniq)[inverse.reshape(-1)]


def ray_hits(origins: NDArray[np.float64], directions: NDArray[np.float64],
             centres: NDArray[np.float64], arrays: ObstacleArrays) -> NDArray[np.float64]:
    """Distance along unit rays to the first obstacle surface; inf where nothing is hit.

    origins: (N, 2) metres; directions: (N, J, 2) unit vectors; centres: (N, M, 2) metres.
    Returns (N, J). A ray starting inside an obstacle reads 0.
    """
    n, j = directions.shape[:2]
    m = centres.shape[1]
    if m == 0:
        return np.full((n, j), _INF)
    rel = origins[:, None, :] - centres  # (N, M, 2) origin relative to obstacle centre
    best = np.full((n, j), _INF)
    with np.errstate(divide="ignore", invalid="ignore"):
        circ = ~arrays.is_box
        if circ.any():
            r = arrays.half[circ, 0]  # (Mc,)
            oc = rel[:, circ, :]  # (N, Mc, 2)
            b = np.einsum("njk,nmk->njm", directions, oc)  # (N, J, Mc)
            c = np.einsum("nmk,nmk->nm", oc, oc) - r**2  # (N, Mc)
            disc = b * b - c[:, None, :]
            sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
            near = -b - sq
            far = -b + sq
            hit = np.where(c[:, None, :] <= 0.0, 0.0, np.where((near >= 0.0), near, _INF))
            hit = np.where(np.isnan(sq) | (far < 0.0), _INF, hit)
            best = np.minimum(best, hit.min(axis=2))
        box = arrays.is_box
        if box.any():
            cy, sy = np.cos(arrays.yaw[box]), np.sin(arrays.yaw[box])  # (Mb,)
            ob = rel[:, box, :]
            # Rotate into each box's frame: local = R(-yaw) @ v.
            ox = ob[..., 0] * cy + ob[..., 1] * sy  # (N, Mb)
            oy = -ob[..., 0] * sy + ob[..., 1] * cy
            dx = directions[..., 0, None] * cy + directions[..., 1, None] * sy  # (N, J, Mb)
            dy = -directions[..., 0, None] * sy + directions[..., 1, None] * cy
            hx, hy = arrays.half[box, 0], arrays.half[box, 1]
            tx1 = (-hx - ox[:, None, :]) / dx
            tx2 = (hx - ox[:, None, :]) / dx
            ty1 = (-hy - oy[:, None, :]) / dy
            ty2 = (hy - oy[:, None, :]) / dy
            # A ray parallel to a slab: inside it for all t, or never.
            in_x = (np.abs(ox) <= hx)[:, None, :]
            in_y = (np.abs(oy) <= hy)[:, None, :]
            par_x, par_y = dx == 0.0, dy == 0.0
            lo_x = np.where(par_x, np.where(in_x, -_INF, _INF), np.minimum(tx1, tx2))
            hi_x = np.where(par_x, np.where(in_x, _INF, -_INF), np.maximum(tx1, tx2))
            lo_y = np.where(par_y, np.where(in_y, -_INF, _INF), np.minimum(ty1, ty2))
            hi_y = np.where(par_y, np.where(in_y, _INF, -_INF), np.maximum(ty1, ty2))
            t_in = np.maximum(lo_x, lo_y)
            t_out = np.minimum(hi_x, hi_y)
            hit = np.where((t_out >= t_in) & (t_out >= 0.0), np.maximum(t_in, 0.0), _INF)
            best = np.minimum(best, hit.min(axis=2))
    return best


def planar_ranges(scene: Scene | str | dict[str, Any], t_s: ArrayLike, poses: ArrayLike,
                  bearings_rad: ArrayLike = C.BEARINGS_RAD) -> NDArray[np.float64]:
    """Range fields from robot roots at the obstacles' positions at time t_s.

    scene: a Scene, its JSON or its dict; t_s: scalar or (N,) seconds; poses: (N, 3) x, y, yaw
    (a single (3,) pose gives N = 1); bearings_rad: (J,) relative to each pose's yaw.
    Returns (N, J) float64 metres, clipped to R_MAX (no hit reads R_MAX).
    """
    sc = as_scene(scene)
    p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    b = np.asarray(bearings_rad, dtype=np.float64)
    t = _times(t_s, p.shape[0])
    ang = p[:, 2:3] + b[None, :]  # (N, J)
    directions = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    arrays = sc.arrays
    centres = _centres(arrays, t)
    return np.minimum(ray_hits(p[:, :2], directions, centres, arrays), C.R_MAX)


def surface_distance(scene: Scene | str | dict[str, Any], t_s: ArrayLike,
                     xy: ArrayLike) -> NDArray[np.float64]:
    """Distance from points to the nearest obstacle surface at time t_s (0 inside).

    t_s: scalar or (N,) seconds; xy: (N, 2) metres. Returns (N,) metres; inf without obstacles.
    """
    sc = as_scene(scene)
    pts = np.atleast_2d(np.asarray(xy, dtype=np.float64))
    t = _times(t_s, pts.shape[0])
    arrays = sc.arrays
    if len(arrays.yaw) == 0:
        return np.full(pts.shape[0], _INF)
    rel = pts[:, None, :] - _centres(arrays, t)  # (N, M, 2)
    cy, sy = np.cos(arrays.yaw), np.sin(arrays.yaw)
    lx = np.abs(rel[..., 0] * cy + rel[..., 1] * sy)
    ly = np.abs(-rel[..., 0] * sy + rel[..., 1] * cy)
    qx, qy = lx - arrays.half[:, 0], ly - arrays.half[:, 1]
    d_box = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    d_circle = np.maximum(np.hypot(rel[..., 0], rel[..., 1]) - arrays.half[:, 0], 0.0)
    d: NDArray[np.float64] = np.where(arrays.is_box, d_box, d_circle)
    nearest: NDArray[np.float64] = d.min(axis=1)
    return nearest


def path_length_m(xy: ArrayLike) -> float:
    """Planar distance travelled along (N, >=2) positions (columns x, y), metres: the
    `path_length_m` of a log's outcome, simulated or imported."""
    p = np.asarray(xy, dtype=np.float64)
    if len(p) < 2:
        return 0.0
    return float(np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1])).sum())


__all__ = ["path_length_m", "planar_ranges", "ray_hits", "surface_distance"]
