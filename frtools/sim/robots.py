"""Robots behind the Locomotion interface: `make_robot('go2' | 'go1' | 'base')`.

`base` (docs/format.md, section 7) is a rigid box the size of a quadruped's trunk and legs
(0.62 x 0.30 x 0.30 m, BaseRobot) on planar joints (slide x, slide y, hinge yaw; no vertical
freedom, so it cannot fall); the 0.35 m footprint stays the clearance radius only. Velocity
servos give the shaped reference velocity: the body-frame command through a first-order lag
(BASE_LAG_S) with acceleration limits (planar norm and yaw), followed by stiff servos. Fast and
deterministic: for tests and large sweeps. `go2` is frtools.sim.go2.Go2Robot, imported
only when asked for (it loads onnxruntime and the Menagerie model); so is `go1`,
frtools.sim.go1.Go1Robot (MuJoCo Playground's Go1 policy, at the paper's 1.9 / 0.8 m/s).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.errors import SimError, UsageError
from frtools.sim.locomotion import CONTROL_DT, ROOT_BODY, Locomotion

ROBOTS = ("go2", "go1", "base")

BASE_MASS_KG = 20.0
"""About a Go2's mass, so obstacle contacts load it similarly."""
BASE_LAG_S = 0.12
"""Velocity time constant: a quadruped's gait needs about a stride to change speed."""
BASE_ACCEL_MPS2 = 3.0
"""Planar acceleration limit (forward and lateral)."""
BASE_YAW_ACCEL = 8.0
"""Yaw acceleration limit, rad/s^2."""
BASE_HEIGHT_M = 0.3
"""Root height above the ground (the range plane of sensors.py is at this height)."""
BASE_BODY_HALF_SIZE_M = (0.31, 0.15, 0.15)
"""Half extents (length, width, height) of the body box, centred on the root: 0.62 x 0.30 m
seen from above, spanning 0.15-0.45 m above the ground (BaseRobot says why)."""
BASE_SERVO_S = 0.02
"""Time constant of the stiff servos that make the body follow the shaped reference velocity."""
BASE_FORCE_LIMIT_N = 400.0
"""Servo force limit: how hard the body can push against an obstacle."""
BASE_GEOM_GROUP = 3
"""Robot geoms sit outside the sensors' scene groups (world.py)."""
BASE_TIMESTEP = 1.0 / C.PHYSICS_HZ


class BaseRobot:
    """The `base` robot: a quadruped-sized box tracking (vx, vy, wz) through a lag and limits.

    Its collision body is a box of 0.62 m (along x) by 0.30 m by 0.30 m centred on the root
    (BASE_BODY_HALF_SIZE_M), the envelope of a Go1/Go2 trunk with its legs: Go1's trunk is about
    0.38 x 0.19 m and its legs span about 0.5-0.65 m along the body and 0.3 m across, Go2 is
    about 0.31 m wide. The box spans 0.15-0.45 m above the ground: below the trunk it stands for
    the legs, but it stops short of the feet so that it never touches the floor (every scene
    obstacle is at least 0.6 m tall, so it still meets everything the robot can hit). Its corners
    lie 0.344 m from the root, inside the 0.35 m footprint disc, so every collision has a negative
    clearance; the converse no longer holds: a pass that grazes the footprint but misses the
    body (say 0.30 m off the root's side) is not a collision.

    The 0.35 m footprint (C.R_ROBOT) is kept for everything else, as in the paper: the
    clearance metric (root-to-surface distance minus 0.35 m, from the scene's geometry), the
    planner's corridor, and the yaw torque limit. Mass (20 kg), lag, acceleration and command
    limits, servo time constants and the camera are as for the former 0.35 m disc body; the yaw
    servo's gain uses the box's inertia so it keeps its BASE_SERVO_S time constant.
    """

    name = "base"
    camera_height_m = 0.45
    camera_forward_m = 0.30

    def __init__(self) -> None:
        self._bound = False
        half_length, half_width, _ = BASE_BODY_HALF_SIZE_M
        self._yaw_inertia = BASE_MASS_KG * (half_length**2 + half_width**2) / 3.0
        """The box's yaw inertia, m (L^2 + W^2) / 12 with L, W the full length and width."""
        self._command = np.zeros(3)
        self._ref = np.zeros(3)
        """Body-frame reference velocity the servos track (the lagged, rate-limited command)."""

    def attach(self, spec: mujoco.MjSpec) -> None:
        """Add the body `base_link` with planar joints and velocity servos; 200 Hz physics."""
        spec.option.timestep = BASE_TIMESTEP
        body = spec.worldbody.add_body(name=ROOT_BODY, pos=[0.0, 0.0, BASE_HEIGHT_M])
        body.add_joint(name="base_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        body.add_joint(name="base_y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0])
        body.add_joint(name="base_yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        body.add_geom(name="base_body", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=list(BASE_BODY_HALF_SIZE_M), mass=BASE_MASS_KG,
                      group=BASE_GEOM_GROUP, contype=1, conaffinity=1, rgba=[0.1, 0.5, 0.9, 1])
        gain_lin = BASE_MASS_KG / BASE_SERVO_S
        gain_yaw = self._yaw_inertia / BASE_SERVO_S
        torque = BASE_FORCE_LIMIT_N * C.R_ROBOT
        for joint, gain, limit in (("base_x", gain_lin, BASE_FORCE_LIMIT_N),
                                   ("base_y", gain_lin, BASE_FORCE_LIMIT_N),
                                   ("base_yaw", gain_yaw, torque)):
            act = spec.add_actuator(name=joint, target=joint,
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_velocity(kv=gain)
            act.forcelimited = True
            act.forcerange = [-limit, limit]

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Resolve the joint and actuator addresses."""
        self._root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
        joints = [model.joint(n) for n in ("base_x", "base_y", "base_yaw")]
        q = [int(model.jnt_qposadr[j.id]) for j in joints]
        if q != list(range(q[0], q[0] + 3)):
            raise SimError("robot base: planar joints are not contiguous")
        self._q = slice(q[0], q[0] + 3)
        d0 = int(model.jnt_dofadr[joints[0].id])
        self._d = slice(d0, d0 + 3)
        self._act = [model.actuator(n).id for n in ("base_x", "base_y", "base_yaw")]
        if self._act != list(range(self._act[0], self._act[0] + 3)):
            raise SimError("robot base: actuators are not contiguous")
        self._ctrl = data.ctrl[self._act[0]:self._act[0] + 3]
        self._qpos = data.qpos[self._q]
        self._qvel = data.qvel[self._d]
        self._bodies = frozenset({self._root})
        self._geoms = frozenset(int(g) for g in np.flatnonzero(model.geom_bodyid == self._root))
        self._substeps = round(CONTROL_DT / model.opt.timestep)
        dt = float(model.opt.timestep)
        self._blend = dt / BASE_LAG_S
        self._dv_lin = BASE_ACCEL_MPS2 * dt
        self._dv_yaw = BASE_YAW_ACCEL * dt
        self._bound = True

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, *, x: float, y: float,
              yaw: float) -> None:
        """At rest at (x, y, yaw)."""
        if not self._bound:
            raise SimError("robot base: bind(model, data) must be called after compile")
        self._qpos[:] = (x, y, yaw)
        self._qvel[:] = 0.0
        self._ctrl[:] = 0.0
        self._command[:] = 0.0
        self._ref[:] = 0.0
        mujoco.mj_forward(model, data)

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, command: NDArray[np.float64],
             on_substep: Callable[[], None] | None = None) -> None:
        """Track body command (vx, vy, wz), clipped to the contract limits, for CONTROL_DT."""
        cmd = self._command
        cmd[:] = command
        np.clip(cmd[:2], (-C.VX_MAX, -C.VY_MAX), (C.VX_MAX, C.VY_MAX), out=cmd[:2])
        ctrl, qpos, ref = self._ctrl, self._qpos, self._ref
        for _ in range(self._substeps):
            # First-order lag toward the command, then the acceleration limits.
            dx, dy, dw = (cmd - ref) * self._blend
            norm = math.hypot(dx, dy)
            if norm > self._dv_lin:
                dx, dy = dx * self._dv_lin / norm, dy * self._dv_lin / norm
            ref[0] += dx
            ref[1] += dy
            ref[2] += min(max(dw, -self._dv_yaw), self._dv_yaw)
            # The servos act on world-frame slides; rotate the body reference by the current yaw.
            c, s = math.cos(qpos[2]), math.sin(qpos[2])
            ctrl[0] = c * ref[0] - s * ref[1]
            ctrl[1] = s * ref[0] + c * ref[1]
            ctrl[2] = ref[2]
            mujoco.mj_step(model, data)
            if on_substep is not None:
                on_substep()

    def pose(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """(x, y, yaw) of the root."""
        x, y, yaw = self._qpos
        return np.array([x, y, math.remainder(yaw, 2 * math.pi)])

    def body_velocity(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """(vx, vy, wz) in the body frame."""
        vxw, vyw, wz = self._qvel
        c, s = math.cos(self._qpos[2]), math.sin(self._qpos[2])
        return np.array([c * vxw + s * vyw, -s * vxw + c * vyw, wz])

    def robot_body_ids(self) -> frozenset[int]:
        return self._bodies

    def base_geom_ids(self) -> frozenset[int]:
        return self._geoms


def make_robot(name: str) -> Locomotion:
    """A fresh robot by name: 'go2' or 'go1' (legged, ONNX policies) or 'base'."""
    if name == "base":
        return BaseRobot()
    if name == "go2":
        from frtools.sim.go2 import Go2Robot

        return Go2Robot()
    if name == "go1":
        from frtools.sim.go1 import Go1Robot

        return Go1Robot()
    raise UsageError(f"unknown robot {name!r} (known: {', '.join(ROBOTS)})")


__all__ = ["ROBOTS", "BaseRobot", "make_robot"]
