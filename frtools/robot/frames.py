"""Rigid transforms for the importer: quaternions, roll-pitch-yaw, and a small tf tree.

A robot bag says where its sensors sit through `/tf_static` (and, in older ROS 1 bags, through
`/tf` messages that never change). `TfTree` collects those edges and answers "where is frame F
on the base" by walking parent links, the way tf2 would for a static chain.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

OPTICAL_FROM_LINK = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
"""Rotation taking camera-link coordinates (x forward, y left, z up; REP-103) to optical
coordinates (x right, y down, z forward; REP-103 `_optical` frames)."""


def quat_matrix(qx: float, qy: float, qz: float, qw: float) -> NDArray[np.float64]:
    """(3, 3) rotation matrix of a unit quaternion (normalised here)."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw) or 1.0
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rpy_matrix(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """(3, 3) rotation R = Rz(yaw) Ry(pitch) Rx(roll) (fixed-axis roll, pitch, yaw; REP-103)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_rpy(rot: NDArray[np.float64]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a rotation matrix, inverse of `rpy_matrix`."""
    pitch = math.asin(max(-1.0, min(1.0, -float(rot[2, 0]))))
    roll = math.atan2(float(rot[2, 1]), float(rot[2, 2]))
    yaw = math.atan2(float(rot[1, 0]), float(rot[0, 0]))
    return roll, pitch, yaw


def matrix_quat(rot: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a rotation matrix, inverse of `quat_matrix`."""
    m = rot
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return float(x), float(y), float(z), float(w)


@dataclass(frozen=True)
class Rigid:
    """A rigid transform p_parent = rot @ p_child + trans."""

    rot: NDArray[np.float64]
    """(3, 3) rotation."""
    trans: NDArray[np.float64]
    """(3,) translation, metres."""

    @staticmethod
    def identity() -> Rigid:
        """The transform that changes nothing."""
        return Rigid(np.eye(3), np.zeros(3))

    @staticmethod
    def from_pose(pose: Iterable[float]) -> Rigid:
        """From (x, y, z, roll, pitch, yaw): metres and radians."""
        x, y, z, roll, pitch, yaw = (float(v) for v in pose)
        return Rigid(rpy_matrix(roll, pitch, yaw), np.array([x, y, z]))

    @staticmethod
    def from_msg(tr: Any) -> Rigid:
        """From a geometry_msgs/Transform (a message class rosbags builds at run time)."""
        t, q = tr.translation, tr.rotation
        return Rigid(quat_matrix(q.x, q.y, q.z, q.w), np.array([t.x, t.y, t.z], dtype=float))

    def __matmul__(self, other: Rigid) -> Rigid:
        return Rigid(self.rot @ other.rot, self.rot @ other.trans + self.trans)

    def inverse(self) -> Rigid:
        """The transform the other way round."""
        return Rigid(self.rot.T, -self.rot.T @ self.trans)

    def pose(self) -> tuple[float, float, float, float, float, float]:
        """(x, y, z, roll, pitch, yaw)."""
        roll, pitch, yaw = matrix_rpy(self.rot)
        x, y, z = (float(v) for v in self.trans)
        return x, y, z, roll, pitch, yaw

    def planar_yaw(self) -> float:
        """Heading of the child's x axis in the parent's xy plane, radians."""
        return math.atan2(float(self.rot[1, 0]), float(self.rot[0, 0]))


@dataclass
class TfTree:
    """Static edges parent -> child, from /tf_static first and constant /tf edges second."""

    static: dict[str, tuple[str, Rigid]] = field(default_factory=dict)
    """child -> (parent, transform) from /tf_static."""
    dynamic_first: dict[str, tuple[str, Rigid]] = field(default_factory=dict)
    """child -> (parent, first transform seen) from /tf, used only for frames /tf_static lacks."""

    def add(self, parent: str, child: str, transform: Rigid, *, static: bool) -> None:
        """Record one edge (frame names without a leading '/')."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if static:
            self.static[child] = (parent, transform)
        else:
            self.dynamic_first.setdefault(child, (parent, transform))

    def frames(self) -> list[str]:
        """Every frame named by an edge, sorted."""
        names = set(self.static) | set(self.dynamic_first)
        names |= {p for p, _ in self.static.values()} | {p for p, _ in self.dynamic_first.values()}
        return sorted(names)

    def _chain_to_root(self, frame: str, *, skip: frozenset[str]) -> list[tuple[str, Rigid]]:
        """[(frame, T_parent_frame), ...] walking up to the root; cycle-safe."""
        chain: list[tuple[str, Rigid]] = []
        seen = {frame}
        while True:
            edge = self.static.get(frame) or (None if frame in skip else
                                              self.dynamic_first.get(frame))
            if edge is None:
                return chain
            parent, transform = edge
            chain.append((parent, transform))
            if parent in seen:
                return chain
            seen.add(parent)
            frame = parent

    def lookup(self, base: str, frame: str, *, moving: Iterable[str] = ()) -> Rigid | None:
        """T_base_frame (p_base = T @ p_frame), or None if the two are not connected.

        `moving`: frames whose /tf edges really move (the odometry child), never used as static.
        """
        base, frame = base.lstrip("/"), frame.lstrip("/")
        if base == frame:
            return Rigid.identity()
        skip = frozenset(m.lstrip("/") for m in moving)
        up_frame = [(frame, Rigid.identity())]
        acc = Rigid.identity()
        for parent, transform in self._chain_to_root(frame, skip=skip):
            acc = transform @ acc
            up_frame.append((parent, acc))
        up_base = {base: Rigid.identity()}
        acc = Rigid.identity()
        for parent, transform in self._chain_to_root(base, skip=skip):
            acc = transform @ acc
            up_base[parent] = acc
        for name, t_name_frame in up_frame:
            t_name_base = up_base.get(name)
            if t_name_base is not None:
                return t_name_base.inverse() @ t_name_frame
        return None
