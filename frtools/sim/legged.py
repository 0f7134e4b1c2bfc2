"""What the two legged robots (go1, go2) share: finding their model package without importing
it, and the state of a floating trunk with 12 leg joints read through numpy views of MjData.

A subclass binds to a compiled model with `_resolve_joints` (the trunk and its 12 joints'
addresses), checks the joints' order its own way, records the layout with `_set_layout`
(`_trunk`, `_bodies` and the qpos/qvel/ctrl addresses), then calls `_view(data)`.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from frtools.errors import SimError

UNSTABLE_WARNINGS = tuple(int(w) for w in (
    mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADCTRL))
"""MuJoCo warnings raised when it finds NaN or huge state and silently resets the whole data."""
_UNSTABLE = np.array(UNSTABLE_WARNINGS)


def installed_package_dir(module: str, *, robot: str, requirement: str) -> Path:
    """The folder of an installed package, found without importing it (its imports are heavy);
    SimError naming the robot and the pip command if it is missing."""
    found = importlib.util.find_spec(module)
    if found is None or not found.submodule_search_locations:
        raise SimError(f"robot {robot}: the package {requirement.split('==')[0]} is not "
                       f"installed (pip install --no-deps {requirement})")
    return Path(next(iter(found.submodule_search_locations)))


class LeggedState:
    """Trunk pose and velocity, body ids and the numpy views behind them (see module doc)."""

    name: str
    _bound: bool
    _data: mujoco.MjData | None
    _bodies: frozenset[int]
    _joint_q0: int
    _joint_d0: int
    _act0: int
    _base_q: int
    _base_d: int

    def _resolve_joints(self, model: mujoco.MjModel, *, timestep: float, root_body: str,
                        prefix: str, joint_names: tuple[str, ...]
                        ) -> tuple[int, NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """(trunk body id, qpos addresses, dof addresses, actuator ids) of the joints in
        `joint_names` order; SimError when the timestep is not the policy's or the trunk is
        missing."""
        if abs(model.opt.timestep - timestep) > 1e-12:
            raise SimError(f"robot {self.name}: model timestep {model.opt.timestep} s, the "
                           f"policy needs {timestep} s (attach() sets it; do not override it "
                           "afterwards)")
        trunk = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root_body)
        if trunk < 0:
            raise SimError(f"robot {self.name}: body {root_body!r} not in the model (was "
                           "attach() called?)")
        joints = np.array([model.joint(prefix + n).id for n in joint_names])
        actuator_of = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
        acts = np.array([actuator_of[int(j)] for j in joints])
        return trunk, model.jnt_qposadr[joints], model.jnt_dofadr[joints], acts

    def _set_layout(self, model: mujoco.MjModel, *, trunk: int, q0: int, d0: int,
                    a0: int) -> None:
        """Record the trunk, its free joint's and the 12 contiguous joints' addresses, the
        dofs from the free joint to the last leg joint, and every body of the robot's tree."""
        free = int(model.body_jntadr[trunk])
        self._trunk = trunk
        self._base_q = int(model.jnt_qposadr[free])
        self._base_d = int(model.jnt_dofadr[free])
        self._joint_q0, self._joint_d0, self._act0 = q0, d0, a0
        self._dofs = slice(self._base_d, d0 + 12)
        self._bodies = frozenset(int(b) for b in np.flatnonzero(model.body_rootid == trunk))

    def _view(self, data: mujoco.MjData) -> None:
        """Keep numpy views of `data`'s robot state (again when handed a new MjData)."""
        self._require_bound()
        self._data = data
        q0, d0, a0, bq, bd = (self._joint_q0, self._joint_d0, self._act0, self._base_q,
                              self._base_d)
        self._qpos = data.qpos[q0:q0 + 12]
        self._qvel = data.qvel[d0:d0 + 12]
        self._ctrl = data.ctrl[a0:a0 + 12]
        self._base_pos = data.qpos[bq:bq + 3]
        self._base_quat = data.qpos[bq + 3:bq + 7]
        self._base_lin = data.qvel[bd:bd + 3]
        self._base_ang = data.qvel[bd + 3:bd + 6]
        self._warning_counts = data.warning.number

    def _unstable(self) -> bool:
        """Whether MuJoCo found NaN or huge state (and silently reset the whole data)."""
        return bool(self._warning_counts[_UNSTABLE].any())

    def _require_bound(self) -> None:
        if not self._bound:
            raise SimError(f"robot {self.name}: bind(model, data) must be called after compile")

    def pose(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """(x m, y m, yaw rad) of the trunk in the world, from qpos (valid right after mj_step)."""
        if data is not self._data:
            self._view(data)
        w, x, y, z = self._base_quat
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return np.array([self._base_pos[0], self._base_pos[1], yaw])

    def body_velocity(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """(vx, vy) m/s of the trunk origin in the heading frame (body x and y levelled) and the
        yaw rate wz rad/s: the frame a velocity command is given in."""
        if data is not self._data:
            self._view(data)
        w, x, y, z = (float(v) for v in self._base_quat)
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy = float(self._base_lin[0]), float(self._base_lin[1])
        wx, wy, wz = (float(v) for v in self._base_ang)  # body frame
        # world z component of the body-frame angular velocity: third row of the rotation matrix
        yaw_rate = 2.0 * (x * z - w * y) * wx + 2.0 * (y * z + w * x) * wy \
            + (1.0 - 2.0 * (x * x + y * y)) * wz
        return np.array([c * vx + s * vy, -s * vx + c * vy, yaw_rate])

    def robot_body_ids(self) -> frozenset[int]:
        """Every body of the robot: the trunk and the 12 leg links."""
        self._require_bound()
        return self._bodies


__all__ = ["UNSTABLE_WARNINGS", "LeggedState", "installed_package_dir"]
