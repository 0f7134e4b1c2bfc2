"""A scene as a MuJoCo model: ground, obstacles as mocap bodies, and the robot.

Geom groups: the ground is group GROUND_GROUP (0), obstacles OBSTACLE_GROUP (1); robots keep their
geoms in groups 2-5, so sensors see the scene and never the robot (checked at build time).
Obstacles collide with the robot only (contype 2, conaffinity 1: not with each other or the
ground); they are moved along their open-loop trajectories after every physics substep.

Contacts are checked after every substep (ContactMonitor): any positive normal force between a
robot geom and an obstacle geom is a collision; the robot's base geoms touching the ground is a
fall (docs/format.md, section 8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from frtools.core.scene import Scene
from frtools.errors import SimError
from frtools.sim.locomotion import ROOT_BODY, Locomotion

GROUND_GROUP = 0
OBSTACLE_GROUP = 1
SCENE_CONTYPE = 2
SCENE_CONAFFINITY = 1
"""Scene geoms collide with robot geoms (contype 1) but not with each other."""
GROUND_HALF_SIZE_M = 60.0
TRACK_BLOCK = 2048
"""Substeps of moving-obstacle positions computed at a time."""


@dataclass
class ContactEvent:
    """The start of a contact between the robot and the scene."""

    t_ns: int
    kind: str
    """'obstacle' (collision) or 'base' (fall)."""
    robot_body: str
    other_body: str
    force_n: float


@dataclass
class World:
    """A compiled scene with its robot: model, data and the ids the episode needs."""

    scene: Scene
    robot: Locomotion
    model: mujoco.MjModel
    data: mujoco.MjData
    mocap_ids: NDArray[np.intp]
    """(M,) mocap index of each obstacle, in scene order."""
    obstacle_body_ids: NDArray[np.intp]
    root_body_id: int
    ground_geom_id: int
    timestep_ns: int
    """Physics substep in integer nanoseconds (log time is counted in substeps)."""
    substep: int = 0
    """Substeps since the episode started."""
    monitor: ContactMonitor = field(init=False)

    def __post_init__(self) -> None:
        self.monitor = ContactMonitor(self)
        arrays = self.scene.arrays
        moving = (arrays.seg[:, :, 1] > 0).any(axis=1) if arrays.seg.shape[1] else \
            np.zeros(len(self.mocap_ids), dtype=bool)
        # Only obstacles with a trajectory are moved after each substep; the rest stay put.
        self._movers = self.mocap_ids[moving]
        self._seg = arrays.seg[moving]
        self._p0 = arrays.p0[moving]
        # Their positions at every substep, computed ahead in blocks (after_substep looks them up).
        self._track = np.zeros((0, len(self._movers), 2))
        self._mocap_pos = self.data.mocap_pos  # a view: each attribute access makes a new one
        # Where the movers are a run of mocap ids (as build_world makes them), a slice: cheaper
        # to assign than an index array.
        ids = self._movers
        contiguous = len(ids) > 0 and np.array_equal(ids, np.arange(ids[0], ids[0] + len(ids)))
        self._mover_rows: slice | NDArray[np.intp] = \
            slice(int(ids[0]), int(ids[0]) + len(ids)) if contiguous else ids

    @property
    def t_ns(self) -> int:
        """Episode time of `data`, integer nanoseconds."""
        return self.substep * self.timestep_ns

    def move_obstacles(self, t_s: float) -> None:
        """Put the moving obstacles where their trajectories are at t_s."""
        if len(self._movers):
            self.data.mocap_pos[self._movers, :2] = self._mover_positions(np.array([t_s]))[0]

    def _mover_positions(self, t_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, Mm, 2) the moving obstacles' positions at times t_s (N,)."""
        seg = self._seg[None]
        dt = np.clip(t_s[:, None, None] - seg[..., 0], 0.0, seg[..., 1])  # (N, Mm, S)
        return np.stack([self._p0[:, 0] + (dt * seg[..., 2]).sum(axis=2),
                         self._p0[:, 1] + (dt * seg[..., 3]).sum(axis=2)], axis=2)

    def _extend_track(self, substep: int) -> None:
        """Compute the movers' positions up to at least `substep` (a block at a time)."""
        start = len(self._track)
        stop = max(substep + 1, start + TRACK_BLOCK)
        # The same float time as t_ns * 1e-9 of each substep.
        t_s = (np.arange(start, stop, dtype=np.int64) * self.timestep_ns).astype(np.float64) * 1e-9
        self._track = np.concatenate([self._track, self._mover_positions(t_s)], axis=0)

    def reset(self) -> None:
        """Robot at the scene's start, obstacles at t = 0, time zero."""
        mujoco.mj_resetData(self.model, self.data)
        self.substep = 0
        arrays = self.scene.arrays
        if len(self.mocap_ids):
            self.data.mocap_pos[self.mocap_ids, :2] = arrays.positions(0.0)[0]
        self.move_obstacles(0.0)
        x, y, yaw = self.scene.start
        self.robot.reset(self.model, self.data, x=x, y=y, yaw=yaw)
        mujoco.mj_forward(self.model, self.data)
        self.monitor.reset()

    def after_substep(self) -> list[ContactEvent]:
        """Advance the substep counter, move obstacles, check contacts (new contact events)."""
        self.substep += 1
        if len(self._movers):
            k = self.substep
            if k >= len(self._track):
                self._extend_track(k)
            self._mocap_pos[self._mover_rows, :2] = self._track[k]
        return self.monitor.check(self.substep * self.timestep_ns)

    def root_xmat(self) -> NDArray[np.float64]:
        """(3, 3) world orientation of the robot's root body."""
        xmat: NDArray[np.float64] = self.data.xmat[self.root_body_id].reshape(3, 3)  # mujoco: Any
        return xmat

    def root_pos(self) -> NDArray[np.float64]:
        """(3,) world position of the robot's root body."""
        xpos: NDArray[np.float64] = self.data.xpos[self.root_body_id]
        return xpos


def build_world(scene: Scene, robot: Locomotion) -> World:
    """Compile `scene` with `robot` attached; the robot sets the physics options it needs.

    Raises SimError if the model does not compile or a robot geom sits in a scene geom group.
    """
    spec = mujoco.MjSpec()
    spec.modelname = scene.scene_id
    spec.option.timestep = 0.005  # the default 200 Hz; a robot model may set its own in attach()
    spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE,
                            size=[GROUND_HALF_SIZE_M, GROUND_HALF_SIZE_M, 0.1],
                            group=GROUND_GROUP, contype=SCENE_CONTYPE,
                            conaffinity=SCENE_CONAFFINITY, rgba=[0.5, 0.5, 0.5, 1])
    for ob in scene.obstacles:
        body = spec.worldbody.add_body(name=f"obstacle_{ob.id}", mocap=True,
                                       pos=[ob.x0, ob.y0, 0.0],
                                       quat=[math.cos(ob.yaw / 2), 0, 0, math.sin(ob.yaw / 2)])
        if ob.shape == "cylinder":
            kind, size = mujoco.mjtGeom.mjGEOM_CYLINDER, [ob.size[0], ob.size[1] / 2, 0.0]
        else:
            kind, size = mujoco.mjtGeom.mjGEOM_BOX, [ob.size[0] / 2, ob.size[1] / 2,
                                                     ob.size[2] / 2]
        body.add_geom(name=f"obstacle_{ob.id}", type=kind, size=size,
                      pos=[0.0, 0.0, ob.height_m / 2], group=OBSTACLE_GROUP,
                      contype=SCENE_CONTYPE, conaffinity=SCENE_CONAFFINITY,
                      rgba=[0.9, 0.4, 0.1, 1])
    robot.attach(spec)
    try:
        model = spec.compile()
    except ValueError as err:
        raise SimError(f"scene {scene.scene_id}: model does not compile ({err})") from err
    data = mujoco.MjData(model)
    robot.bind(model, data)
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
    if root < 0:
        raise SimError(f"robot {robot.name}: no body named {ROOT_BODY!r}")
    robot_bodies = np.array(sorted(robot.robot_body_ids()), dtype=np.intp)
    robot_geoms = np.isin(model.geom_bodyid, robot_bodies)
    if np.isin(model.geom_group[robot_geoms], (GROUND_GROUP, OBSTACLE_GROUP)).any():
        raise SimError(f"robot {robot.name}: its geoms must not use geom groups "
                       f"{GROUND_GROUP} or {OBSTACLE_GROUP} (the sensors' scene groups)")
    bodies = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obstacle_{ob.id}")
                       for ob in scene.obstacles], dtype=np.intp)
    world = World(scene=scene, robot=robot, model=model, data=data,
                  mocap_ids=model.body_mocapid[bodies].astype(np.intp) if len(bodies)
                  else np.zeros(0, np.intp),
                  obstacle_body_ids=bodies, root_body_id=root,
                  ground_geom_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ground"),
                  timestep_ns=round(model.opt.timestep * 1e9))
    world.reset()
    return world


class ContactMonitor:
    """Collision and fall flags from the contacts of each physics substep."""

    def __init__(self, world: World) -> None:
        model = world.model
        self._world = world
        robot_bodies = np.array(sorted(world.robot.robot_body_ids()), dtype=np.intp)
        self._is_robot = np.isin(model.geom_bodyid, robot_bodies)
        self._is_obstacle = np.isin(model.geom_bodyid, world.obstacle_body_ids)
        self._is_base = np.zeros(model.ngeom, dtype=bool)
        self._is_base[sorted(world.robot.base_geom_ids())] = True
        self._ground = world.ground_geom_id
        # Every geom pair's kind, the byte at g1 * ngeom + g2: 1 a robot-obstacle contact,
        # 2 a base geom on the ground, 0 any other (a foot on the ground).
        hit = (self._is_robot[:, None] & self._is_obstacle[None, :]) | \
            (self._is_obstacle[:, None] & self._is_robot[None, :])
        ground = np.arange(model.ngeom) == self._ground
        fall = (self._is_base[:, None] & ground[None, :]) | \
            (ground[:, None] & self._is_base[None, :])
        self._ngeom = int(model.ngeom)
        self._pair_kind_bytes = np.where(hit, 1, np.where(fall, 2, 0)).astype(np.uint8).tobytes()
        self._force = np.zeros(6)
        self._touching: set[tuple[int, int]] = set()
        self.reset()

    def reset(self) -> None:
        """Clear the flags (new episode)."""
        self.collided = False
        self.fell = False
        self.first_collision_ns: int | None = None
        self.first_fall_ns: int | None = None
        self.collision_substeps = 0
        self.max_force_n = 0.0
        self._touching = set()

    def _normal_force(self, i: int) -> float:
        mujoco.mj_contactForce(self._world.model, self._world.data, i, self._force)
        return float(self._force[0])

    def check(self, t_ns: int) -> list[ContactEvent]:
        """Update the flags from the current contacts; events for contacts that just began."""
        data = self._world.data
        if data.ncon == 0:
            if self._touching:
                self._touching = set()
            return []
        # A Python loop over the few contacts of a substep beats numpy's per-call overhead.
        pairs = data.contact.geom.tolist()
        kind_of, ngeom = self._pair_kind_bytes, self._ngeom
        candidates = [i for i, (a, b) in enumerate(pairs) if kind_of[a * ngeom + b]]
        if not candidates:  # the usual substep: only feet on the ground
            if self._touching:
                self._touching = set()
            return []
        model = self._world.model
        events: list[ContactEvent] = []
        now: set[tuple[int, int]] = set()
        collided_now = False
        for i in candidates:
            force = self._normal_force(i)
            if force <= 0.0:
                continue
            a, b = pairs[i]
            robot_geom, other = (a, b) if self._is_robot[a] else (b, a)
            key = (robot_geom, other)
            if key in now:  # several contact points of one geom pair: one event
                continue
            now.add(key)
            kind = "obstacle" if kind_of[a * ngeom + b] == 1 else "base"
            if kind == "obstacle":
                collided_now = True
                self.max_force_n = max(self.max_force_n, force)
                if not self.collided:
                    self.collided, self.first_collision_ns = True, t_ns
            elif not self.fell:
                self.fell, self.first_fall_ns = True, t_ns
            if key not in self._touching:
                events.append(ContactEvent(
                    t_ns=t_ns, kind=kind,
                    robot_body=model.body(int(model.geom_bodyid[robot_geom])).name,
                    other_body=model.body(int(model.geom_bodyid[other])).name or "world",
                    force_n=force))
        self.collision_substeps += int(collided_now)
        self._touching = now
        return events


__all__ = ["ContactEvent", "ContactMonitor", "World", "build_world"]
