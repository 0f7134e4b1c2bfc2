"""The Unitree Go1 walking under MuJoCo Playground's joystick policy (docs/format.md, section 7).

The policy (`frtools/sim/assets/go1/policy.onnx`, Apache-2.0, see PROVENANCE.md there) was trained
in MJX on the feet-only Go1 model, which frtools reads from the PyPI package `playground` 0.2.0
(installed with `--no-deps`; its files are found with `importlib.util.find_spec`, never by
importing it: its imports pull in JAX). C MuJoCo runs that model with the training physics
(0.004 s Euler steps, one solver iteration, five line-search iterations, Euler damping off), so
the policy sees what it was trained on.

Contacts: in the feet-only model only the four feet touch the floor. Here every collision geom of
the body (trunk, hips, thighs, calves, feet; class `collision`, group 3) also touches obstacles,
so any obstacle contact is seen. Against the ground the feet keep the training floor's contact
(friction 0.6, condim 3, as `scene_mjx_feetonly_flat_terrain.xml`), and the trunk and thigh geoms
get a ground contact too: that is the fall (the trunk or a thigh on the ground). Neither reaches
the ground while the robot walks (the trunk's bottom is about 0.2 m up, a thigh's about 0.13 m),
so the walking dynamics are the feet-only model's; the episode ends at the fall. Hips and calves
never touch the ground (as in training). The scene's ground and obstacles share collision bits,
so the robot's bodies are excluded from dynamic contact with the world body (the ground) and the
ground contacts are explicit contact pairs.

Layout in the composed model: the trunk is the root body ROOT_BODY ("base_link"); every other Go1
name is prefixed with GO1_PREFIX ("go1/"). Go1 geoms sit in group 3 only (visual meshes dropped).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import onnxruntime as ort
from numpy.typing import NDArray

from frtools.errors import SimError
from frtools.sim.legged import LeggedState, installed_package_dir
from frtools.sim.locomotion import CONTROL_DT, ROOT_BODY

# --- The policy's interface (MuJoCo Playground's Go1 joystick deploy script) --------------------
LEGS = ("FR", "FL", "RR", "RL")
"""Leg order of the policy's joint vectors: the MJCF's own order."""
JOINT_NAMES = tuple(f"{leg}_{part}_joint" for leg in LEGS for part in ("hip", "thigh", "calf"))
DEFAULT_POSE = np.array([0.1, 0.9, -1.8, -0.1, 0.9, -1.8, 0.1, 0.9, -1.8, -0.1, 0.9, -1.8])
"""(12,) rad: keyframe `home`; joint observations and actions are relative to it."""
ACTION_SCALE = 0.5
"""Position target = DEFAULT_POSE + ACTION_SCALE * action (the XML's position actuators, kp 35)."""
OBS_SIZE = 48
"""local_linvel (3), gyro (3), gravity (3), joint angles (12), joint velocities (12), last action
(12), command (3)."""
IMU_SITE = "imu"
"""The site the policy's velocity, gyro and gravity observations are taken at (axes = trunk's)."""

# --- Physics (the training options of go1_mjx_feetonly.xml) ---------------------------------------
TIMESTEP = 0.004
SUBSTEPS = round(CONTROL_DT / TIMESTEP)
"""Physics substeps per policy step (5)."""
SOLVER_ITERATIONS = 1
LS_ITERATIONS = 5
FLOOR_FRICTION = (0.6, 0.6, 0.005, 0.0001, 0.0001)
"""Feet-ground contact: the training floor's (friction 0.6, priority 1, so its values win)."""

# --- Commands -------------------------------------------------------------------------------------
COMMAND_LIMIT = np.array([1.9, 0.8, 1.2])
"""Largest command per axis (vx m/s, vy m/s, wz rad/s); larger ones are clipped, and the planner
plans within them. 1.9 / 0.8 m/s are the paper's envelope: the policy tracks 1.9 m/s forward to
within 0.01 m/s (trained to 1.5) and 0.8 m/s lateral; 1.2 rad/s is its training yaw range.
benchmarks/locomotion.py measures tracking and falls over this envelope."""
_COMMAND_LOW = -COMMAND_LIMIT
MIN_WALK_MPS = 0.4
"""The policy stands still at a planar command below about 0.3 m/s (forward or lateral: 0.1 and
0.2 m/s give no motion, 0.3 m/s gives 0.22 forward and 0.15 lateral) and follows one of 0.4 m/s
(0.38 forward, 0.36 lateral): the planner plans no slower motion (PlannerConfig.min_walk_mps)."""

# --- Composition ----------------------------------------------------------------------------------
GO1_PREFIX = "go1/"
MJCF_ROOT = "trunk"
"""The trunk's name in the XML; renamed to ROOT_BODY when attached."""
GEOM_GROUP = 3
OBSTACLE_CONAFFINITY = 2
"""Robot geoms: contype 0 (no self-collision), conaffinity 2 = the scene geoms' contype."""
FALL_BODIES = ("trunk", *(f"{leg}_thigh" for leg in LEGS))
"""Bodies whose geoms on the ground are a fall."""
CAMERA_FORWARD_M = 0.30
"""Depth camera ahead of the trunk origin along body x: the XML's `head` site (the Go1's face)."""
CAMERA_UP_M = 0.0
"""Depth camera above the trunk origin: the head site's height."""
STAND_HEIGHT_M = 0.2945
"""Trunk origin above the ground in the default pose with the feet on z = 0, as reset() places it
(keyframe `home` puts it at 0.278 m, the feet 16 mm into the floor; walking, 0.27-0.30 m)."""


def package_dir() -> Path:
    """The installed mujoco_playground folder, found without importing the package."""
    return installed_package_dir("mujoco_playground", robot="go1", requirement="playground==0.2.0")


def model_path() -> Path:
    """The feet-only Go1 model the policy was trained on."""
    path = package_dir() / "_src" / "locomotion" / "go1" / "xmls" / "go1_mjx_feetonly.xml"
    if not path.is_file():
        raise SimError(f"robot go1: model file {path} is missing")
    return path


def policy_path() -> Path:
    """The vendored ONNX policy (package data of frtools)."""
    return Path(__file__).parent / "assets" / "go1" / "policy.onnx"


def go1_spec() -> mujoco.MjSpec:
    """The feet-only Go1 without its visual meshes, lights, cameras and sensors; every collision
    geom named (`<body>_<k>` where unnamed) and set to touch obstacles only (dynamic contacts).

    A copy of one prepared per process: deleting the meshes costs more than building the
    rest of a world (the compiled models are byte-identical either way)."""
    return _prepared_go1_spec().copy()


@functools.cache
def _prepared_go1_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(model_path()))
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(geom)
    for kind in (spec.meshes, spec.lights, spec.cameras, spec.sensors):
        for item in list(kind):
            spec.delete(item)
    for body in spec.bodies:
        for k, geom in enumerate(body.geoms):
            if not geom.name:
                geom.name = f"{body.name}_{k}"
            geom.contype = 0
            geom.conaffinity = OBSTACLE_CONAFFINITY
            geom.group = GEOM_GROUP
    return spec


def set_physics_options(spec: mujoco.MjSpec) -> None:
    """The training options: 4 ms Euler steps, 1 iteration, 5 line-search ones, no Euler damping."""
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.iterations = SOLVER_ITERATIONS
    spec.option.ls_iterations = LS_ITERATIONS
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)


class Go1Robot(LeggedState):
    """The Go1 behind the Locomotion protocol: (vx, vy, wz) at 50 Hz through the ONNX policy.

    Per policy step: clip the command to COMMAND_LIMIT, build the 48-value observation from the
    current state, run the policy, set the position targets, then SUBSTEPS physics substeps.
    """

    name = "go1"
    max_command = tuple(float(v) for v in COMMAND_LIMIT)
    """(vx m/s, vy m/s, wz rad/s) per-axis limits step() clips commands to."""
    min_walk_mps = MIN_WALK_MPS
    camera_forward_m = CAMERA_FORWARD_M
    camera_height_m = STAND_HEIGHT_M + CAMERA_UP_M

    def __init__(self, *, policy: Path | None = None) -> None:
        path = policy or policy_path()
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        try:
            self._session = ort.InferenceSession(str(path), options,
                                                 providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime raises its own untyped errors
            raise SimError(f"robot go1: cannot load policy {path}: {err}") from err
        self._obs = np.zeros((1, OBS_SIZE), dtype=np.float32)
        self._action = np.zeros((1, 12), dtype=np.float32)
        # Bound once to these two buffers: run_with_iobinding then skips run()'s per-call
        # argument checks and output allocation (same kernels, same values).
        self._binding = self._session.io_binding()
        self._binding.bind_cpu_input(self._session.get_inputs()[0].name, self._obs)
        self._binding.bind_output(self._session.get_outputs()[0].name, "cpu", 0, np.float32,
                                  self._action.shape, self._action.ctypes.data)
        self._obs64 = np.zeros(OBS_SIZE)
        self._last_action = np.zeros(12)
        self._rot = np.zeros(9)
        self._bound = False
        self._data: mujoco.MjData | None = None

    # --- composition ------------------------------------------------------------------------------
    def attach(self, spec: mujoco.MjSpec) -> None:
        """Attach the Go1 to `spec` (trunk as ROOT_BODY, the rest under GO1_PREFIX), set the
        training physics options, and add the ground contacts (feet; trunk and thighs = fall)
        with every plane geom of the world body."""
        grounds = [g.name for g in spec.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
        if not grounds or not all(grounds):
            raise SimError("robot go1: the scene needs a named ground plane in its world body")
        set_physics_options(spec)
        robot = go1_spec()
        bodies = [b.name for b in robot.bodies if b.name != "world"]
        feet = list(LEGS)
        fall = [g.name for name in FALL_BODIES for g in robot.body(name).geoms]
        spec.attach(robot, prefix=GO1_PREFIX, frame=spec.worldbody.add_frame())
        spec.body(GO1_PREFIX + MJCF_ROOT).name = ROOT_BODY
        for body in bodies:
            spec.add_exclude(bodyname1="world",
                             bodyname2=ROOT_BODY if body == MJCF_ROOT else GO1_PREFIX + body)
        for ground in grounds:
            for foot in feet:
                spec.add_pair(geomname1=ground, geomname2=GO1_PREFIX + foot, condim=3,
                              friction=list(FLOOR_FRICTION))
            for geom in fall:
                spec.add_pair(geomname1=ground, geomname2=GO1_PREFIX + geom, condim=3)

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Resolve joint, actuator, site and geom ids; views into `data` are kept."""
        trunk, qadr, dadr, acts = self._resolve_joints(
            model, timestep=TIMESTEP, root_body=ROOT_BODY, prefix=GO1_PREFIX,
            joint_names=JOINT_NAMES)
        q0, d0, a0 = int(qadr[0]), int(dadr[0]), int(acts[0])
        span = np.arange(12)
        if not (np.array_equal(qadr, q0 + span) and np.array_equal(dadr, d0 + span)
                and np.array_equal(acts, a0 + span)):
            raise SimError("robot go1: joints or actuators are not contiguous in policy order")
        self._set_layout(model, trunk=trunk, q0=q0, d0=d0, a0=a0)
        self._imu_pos = model.site_pos[model.site(GO1_PREFIX + IMU_SITE).id].copy()
        self._imu = tuple(float(x) for x in self._imu_pos)
        fall_bodies = {trunk, *(model.body(GO1_PREFIX + b).id for b in FALL_BODIES[1:])}
        self._fall_geoms = frozenset(int(g) for g in np.flatnonzero(
            np.isin(model.geom_bodyid, sorted(fall_bodies))))
        self._feet = np.array([model.geom(GO1_PREFIX + leg).id for leg in LEGS])
        self._bound = True
        self._view(data)

    # --- episode ----------------------------------------------------------------------------------
    def _place(self, model: mujoco.MjModel, data: mujoco.MjData, x: float, y: float,
               yaw: float) -> None:
        self._base_pos[:] = (x, y, 0.5)
        self._base_quat[:] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        self._qpos[:] = DEFAULT_POSE
        mujoco.mj_kinematics(model, data)
        lowest = float(np.min(data.geom_xpos[self._feet, 2] - model.geom_size[self._feet, 0]))
        self._base_pos[2] -= lowest

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, *, x: float, y: float,
              yaw: float) -> None:
        """Stand in the default pose (keyframe `home`) with the feet on z = 0, at rest, facing
        `yaw`, position targets at the default pose. Only the robot's own state is touched; then
        mj_forward."""
        self._require_bound()
        if data is not self._data:
            self._view(data)
        self._place(model, data, x, y, yaw)
        for array in (data.qvel, data.qacc, data.qacc_warmstart, data.qfrc_applied):
            array[self._dofs] = 0.0
        self._ctrl[:] = DEFAULT_POSE
        mujoco.mj_forward(model, data)
        self._last_action[:] = 0.0

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, command: NDArray[np.float64],
             on_substep: Callable[[], None] | None = None) -> None:
        """Track body command (vx m/s, vy m/s, wz rad/s) for CONTROL_DT: one policy step, then
        SUBSTEPS physics substeps, calling `on_substep()` after each."""
        if data is not self._data:
            self._view(data)
        # np.minimum(np.maximum()) is np.clip without its Python-level dispatch.
        wanted = np.minimum(np.maximum(np.asarray(command, dtype=np.float64), _COMMAND_LOW),
                            COMMAND_LIMIT)
        action = self._act(wanted)
        np.multiply(action, ACTION_SCALE, out=self._ctrl)
        self._ctrl += DEFAULT_POSE
        for _ in range(SUBSTEPS):
            mujoco.mj_step(model, data)
            if on_substep is not None:
                on_substep()
        if self._unstable():
            raise SimError(f"robot go1: the simulation became unstable (NaN or huge state) "
                           f"and MuJoCo reset it; time now {data.time:.4f} s")

    def observation(self, data: mujoco.MjData, command: NDArray[np.float64]
                    ) -> NDArray[np.float64]:
        """(48,) the policy's input for the current state of `data` (qpos, qvel) and `command`.

        Computed from qpos and qvel directly (valid right after mj_step, when the sensors and
        site frames still hold the substep's start): the IMU site sits on the trunk with the
        trunk's axes, so gyro = the free joint's body-frame angular velocity w, local_linvel =
        R^T v + w x p_imu, and gravity = R^T (0, 0, -1).
        """
        if data is not self._data:
            self._view(data)
        obs = self._obs64
        rot = self._rot
        mujoco.mju_quat2Mat(rot, self._base_quat)
        r = rot.reshape(3, 3)
        w0, w1, w2 = (float(x) for x in self._base_ang)
        p0, p1, p2 = self._imu
        # w x p_imu by hand: np.cross costs more than the rest of the observation.
        obs[0:3] = r.T @ self._base_lin + np.array([w1 * p2 - w2 * p1, w2 * p0 - w0 * p2,
                                                    w0 * p1 - w1 * p0])
        omega = self._base_ang
        obs[3:6] = omega
        obs[6:9] = -r[2]
        np.subtract(self._qpos, DEFAULT_POSE, out=obs[9:21])
        obs[21:33] = self._qvel
        obs[33:45] = self._last_action
        obs[45:48] = command
        return obs

    def _act(self, command: NDArray[np.float64]) -> NDArray[np.float64]:
        """Run the policy on the current state for `command`; (12,) raw actions."""
        self._obs[0] = self.observation(self._data, command)
        self._session.run_with_iobinding(self._binding)
        self._last_action[:] = self._action[0]
        return self._last_action

    # --- state ------------------------------------------------------------------------------------
    def base_geom_ids(self) -> frozenset[int]:
        """The trunk's and thighs' collision geoms: ground contact of any of them is a fall."""
        self._require_bound()
        return self._fall_geoms

