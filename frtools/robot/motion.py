"""Robot motion from a bag: odometry to the contract's world pose and body-frame twist, and
nearest-message resampling onto fixed grids.

nav_msgs/Odometry (REP-105) gives the pose of `child_frame_id` in `header.frame_id` and the
twist in the CHILD frame, i.e. already body-frame; some drivers publish it in the world frame
instead (map: `odometry.twist = "world"`), and some publish none (`"differentiate"`). Both real
bags tried here (TurtleBot 4, Neato) follow REP-105: their twist matches the body-frame finite
difference of their poses. The importer measures that agreement for every bag and writes it
into the run metadata (`twist_check`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools.errors import BagError
from frtools.logs.reader import odometry_state
from frtools.robot.frames import Rigid, TfTree
from frtools.robot.mapping import OdometryMap


@dataclass(frozen=True)
class Motion:
    """The base's planar motion at the source's own times."""

    t_ns: NDArray[np.int64]
    """(N,) ascending."""
    state: NDArray[np.float64]
    """(N, 6): x, y (m), yaw (rad) in the world frame; vx, vy (m/s), wz (rad/s) body frame."""
    twist_check: dict[str, float | None]
    """RMS (m/s) of reported body velocity minus the finite-difference body velocity, for the
    twist read as child frame and as world frame (None when the robot hardly moved)."""


def nearest(src_t: NDArray[np.int64], grid_t: NDArray[np.int64], *, tolerance_ns: int,
            ) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Index of the nearest source time for each grid time, and whether it is within tolerance.

    src_t: (N,) ascending, N >= 1; grid_t: (M,). Returns (idx (M,), ok (M,)).
    """
    right = np.clip(np.searchsorted(src_t, grid_t), 0, len(src_t) - 1)
    left = np.clip(right - 1, 0, len(src_t) - 1)
    pick_left = np.abs(grid_t - src_t[left]) <= np.abs(src_t[right] - grid_t)
    idx = np.where(pick_left, left, right)
    return idx, np.abs(src_t[idx] - grid_t) <= tolerance_ns


def hold_last(src_t: NDArray[np.int64], grid_t: NDArray[np.int64], *, hold_ns: int,
              ) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Index of the last source time at or before each grid time, and whether it is fresh."""
    idx = np.searchsorted(src_t, grid_t, side="right") - 1
    ok = idx >= 0
    idx = np.clip(idx, 0, max(len(src_t) - 1, 0))
    ok &= (grid_t - src_t[idx]) <= hold_ns
    return idx, ok


def body_from_world(yaw: NDArray[np.float64], vx_w: NDArray[np.float64],
                    vy_w: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotate world-frame planar velocities into the body frame at heading `yaw`."""
    c, s = np.cos(yaw), np.sin(yaw)
    return c * vx_w + s * vy_w, -s * vx_w + c * vy_w


def differentiated(t_ns: NDArray[np.int64], pose: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 3) body-frame vx, vy, wz by central differences of the (N, 3) pose x, y, yaw."""
    if len(t_ns) < 2:
        return np.zeros((len(t_ns), 3))
    t = (t_ns - t_ns[0]) / 1e9  # strictly increasing: callers drop duplicate stamps
    yaw = np.unwrap(pose[:, 2])
    vx_w, vy_w = np.gradient(pose[:, 0], t), np.gradient(pose[:, 1], t)
    vx, vy = body_from_world(pose[:, 2], vx_w, vy_w)
    return np.stack([vx, vy, np.gradient(yaw, t)], axis=1)


def _rms_check(state: NDArray[np.float64], fd: NDArray[np.float64],
               world: NDArray[np.float64]) -> dict[str, float | None]:
    moving = np.hypot(fd[:, 0], fd[:, 1]) > 0.05
    if moving.sum() < 5:
        return {"child_rms_mps": None, "world_rms_mps": None}
    child_err = state[moving, 3:5] - fd[moving, :2]
    world_err = world[moving] - fd[moving, :2]
    return {"child_rms_mps": round(float(np.sqrt((child_err ** 2).mean())), 4),
            "world_rms_mps": round(float(np.sqrt((world_err ** 2).mean())), 4)}


def from_odometry(t_ns: NDArray[np.int64], msgs: list[Any], *, cfg: OdometryMap, tree: TfTree,
                  where: str) -> Motion:
    """Motion of the base frame from nav_msgs/Odometry messages (ROS 2 form).

    Messages sharing a stamp (two publishers, a re-sent message) are kept once: the first.
    The frame they describe is `cfg.child_frame`, else their child_frame_id; an empty one is a
    BagError naming `where` (bag and topic) and the field.
    """
    t_ns, first = np.unique(t_ns, return_index=True)
    msgs = [msgs[i] for i in first]
    n = len(msgs)
    raw = np.empty((n, 6))
    children = set()
    empty = 0
    for i, m in enumerate(msgs):
        raw[i] = odometry_state(m)
        frame = cfg.child_frame.lstrip("/") or m.child_frame_id.lstrip("/")
        empty += not frame
        children.add(frame)
    if empty:
        raise BagError(f"{where}: child_frame_id is empty in {empty} of {n} odometry messages, "
                       "so the frame they describe is unknown; set odometry.child_frame in the "
                       f"map (\"{cfg.base_frame}\" if they describe odometry.base_frame)")
    child = sorted(children)[0]
    if len(children) > 1:
        raise BagError(f"{where}: odometry messages name several child frames "
                       f"({', '.join(sorted(children))})")
    state = raw.copy()
    if child != cfg.base_frame:
        t_cb = tree.lookup(child, cfg.base_frame, moving=(child,))
        if t_cb is None:
            raise BagError(f"{where}: odometry child frame '{child}' is not odometry.base_frame "
                           f"'{cfg.base_frame}', and tf does not connect them")
        # Base pose = child pose composed with the static child -> base offset (planar).
        ox, oy, dyaw = float(t_cb.trans[0]), float(t_cb.trans[1]), t_cb.planar_yaw()
        c, s = np.cos(raw[:, 2]), np.sin(raw[:, 2])
        state[:, 0] = raw[:, 0] + c * ox - s * oy
        state[:, 1] = raw[:, 1] + s * ox + c * oy
        state[:, 2] = raw[:, 2] + dyaw
        if cfg.twist == "child":
            # Velocity of the base point in child axes, then rotated into base axes.
            vx_c = raw[:, 3] - raw[:, 5] * oy
            vy_c = raw[:, 4] + raw[:, 5] * ox
            cd, sd = math.cos(dyaw), math.sin(dyaw)
            state[:, 3], state[:, 4] = cd * vx_c + sd * vy_c, -sd * vx_c + cd * vy_c
    state[:, 2] = np.arctan2(np.sin(state[:, 2]), np.cos(state[:, 2]))
    fd = differentiated(t_ns, state[:, :3])
    world_as_body = np.stack(body_from_world(state[:, 2], raw[:, 3], raw[:, 4]), axis=1)
    check = _rms_check(state, fd, world_as_body)
    if cfg.twist == "world":
        state[:, 3:5] = world_as_body
    elif cfg.twist == "differentiate":
        state[:, 3:] = fd
    return Motion(t_ns=t_ns, state=state, twist_check=check)


def from_tf(edges: dict[tuple[str, str], tuple[NDArray[np.int64], list[Rigid]]], *,
            cfg: OdometryMap, tree: TfTree, where: str) -> Motion:
    """Motion of the base from the /tf chain world_frame -> ... -> base_frame.

    The chain's moving edges are sampled at the times of the edge nearest the base; static
    edges come from the tree. The twist is differentiated from the poses.
    """
    parent_of = {child: parent for (parent, child) in edges}
    chain: list[tuple[str, str]] = []
    frame = cfg.base_frame
    while frame != cfg.world_frame:
        parent = parent_of.get(frame)
        if parent is None:
            static = tree.static.get(frame)
            if static is None:
                known = ", ".join(f"{p}->{c}" for p, c in sorted(edges))
                raise BagError(f"{where}: no /tf chain {cfg.world_frame} -> {cfg.base_frame} "
                               f"(the bag's /tf has: {known or 'nothing'})")
            parent = static[0]
        chain.append((parent, frame))
        frame = parent
        if len(chain) > 32:
            raise BagError(f"{where}: /tf chain from {cfg.base_frame} loops")
    moving = [e for e in chain if e in edges]
    if not moving:
        raise BagError(f"{where}: the tf chain {cfg.world_frame} -> {cfg.base_frame} never moves")
    t_ns = np.unique(edges[moving[0]][0])
    state = np.empty((len(t_ns), 6))
    picks = {e: nearest(edges[e][0], t_ns, tolerance_ns=1 << 62)[0] for e in moving}
    for i in range(len(t_ns)):
        acc = Rigid.identity()
        for edge in chain:  # base-most first: T_world_base = T_world_a @ ... @ T_x_base
            step = (edges[edge][1][int(picks[edge][i])] if edge in edges
                    else tree.static[edge[1]][1])
            acc = step @ acc
        state[i, :3] = (acc.trans[0], acc.trans[1], acc.planar_yaw())
    state[:, 3:] = differentiated(t_ns, state[:, :3])
    return Motion(t_ns=t_ns, state=state,
                  twist_check={"child_rms_mps": None, "world_rms_mps": None})


__all__ = ["Motion", "body_from_world", "differentiated", "from_odometry", "from_tf",
           "hold_last", "nearest"]
