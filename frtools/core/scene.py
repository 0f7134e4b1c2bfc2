"""The scene data model every stage shares: a scene's start, goal and obstacles with their
open-loop trajectories, the obstacles as arrays for vectorised geometry, and the scene's JSON
(the `scene.json` attachment of a log, docs/format.md, section 6).

Obstacles are vertical prisms (cylinders and boxes; walls are boxes) that follow open-loop
trajectories made of constant-velocity segments; nothing reacts to the robot. The procedural
generator of scenes and the cohorts are frtools.sim.scenes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools.errors import SceneError

SCENE_SCHEMA_VERSION = 1
SHAPES = ("cylinder", "box")
ROLES = ("static", "wall", "crossing")


# --- records --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Segment:
    """A constant-velocity piece of an open-loop trajectory."""

    t0_s: float
    duration_s: float
    vx_mps: float
    vy_mps: float


@dataclass(frozen=True)
class Obstacle:
    """One obstacle: a vertical prism standing on the ground."""

    id: int
    shape: str
    """'cylinder' or 'box'."""
    size: tuple[float, ...]
    """cylinder: (radius, height); box: (length, width, height) full extents, metres."""
    x0: float
    y0: float
    """World position at t = 0 (it stays there until its first segment starts)."""
    yaw: float = 0.0
    """Constant heading of a box's length axis, radians."""
    role: str = "static"
    """'static', 'wall' or 'crossing' (a mover timed to meet the robot)."""
    segments: tuple[Segment, ...] = ()

    def position(self, t_s: float) -> tuple[float, float]:
        """(x, y) at time t_s."""
        x, y = self.x0, self.y0
        for seg in self.segments:
            dt = min(max(t_s - seg.t0_s, 0.0), seg.duration_s)
            x += seg.vx_mps * dt
            y += seg.vy_mps * dt
        return x, y

    def state(self, t_s: float) -> dict[str, Any]:
        """The marker dict of messages.marker_array at time t_s."""
        x, y = self.position(t_s)
        return {"id": self.id, "shape": self.shape, "x": x, "y": y, "yaw": self.yaw,
                "size": list(self.size)}

    @property
    def height_m(self) -> float:
        return float(self.size[-1])


@dataclass(frozen=True)
class ObstacleArrays:
    """A scene's obstacles as arrays, for vectorised geometry (M obstacles, S segment slots)."""

    is_box: NDArray[np.bool_]
    """(M,)"""
    half: NDArray[np.float64]
    """(M, 2) box half length and half width; cylinders (radius, radius)."""
    yaw: NDArray[np.float64]
    """(M,) radians."""
    p0: NDArray[np.float64]
    """(M, 2) position at t = 0, metres."""
    seg: NDArray[np.float64]
    """(M, S, 4) t0_s, duration_s, vx, vy; unused slots have zero duration."""

    def positions(self, t_s: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """(N, M, 2) obstacle centres at times t_s (N,) (a scalar gives N = 1)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        if self.seg.shape[1] == 0:
            return np.broadcast_to(self.p0, (t.shape[0], *self.p0.shape)).copy()
        dt = np.clip(t[:, None, None] - self.seg[None, :, :, 0], 0.0, self.seg[None, :, :, 1])
        disp: NDArray[np.float64] = np.einsum("nms,msk->nmk", dt, self.seg[:, :, 2:4])
        return self.p0[None] + disp


@dataclass(frozen=True)
class Scene:
    """One procedural scene: start, goal and obstacles with open-loop motion."""

    scene_id: str
    cohort: str
    split: str
    index: int
    family: str
    stratum: str
    start: tuple[float, float, float]
    """x, y, yaw of the robot at t = 0 (world frame)."""
    goal: tuple[float, float]
    obstacles: tuple[Obstacle, ...]
    seed: int
    cruise_speed_mps: float
    """Nominal arrival speed the crossings were timed for."""
    startup_s: float = 0.0
    """Time the nominal robot loses accelerating from rest."""
    _arrays: ObstacleArrays | None = field(default=None, compare=False, repr=False)

    # --- time-dependent state ---------------------------------------------------------------------
    @property
    def arrays(self) -> ObstacleArrays:
        """The obstacles as arrays (built once)."""
        if self._arrays is None:
            object.__setattr__(self, "_arrays", _to_arrays(self.obstacles))
        assert self._arrays is not None
        return self._arrays

    def obstacle_states(self, t_s: float) -> list[dict[str, Any]]:
        """Obstacle dicts {id, shape, x, y, yaw, size} at time t_s (messages.marker_array's)."""
        pos = self.arrays.positions(t_s)[0]
        return [{"id": ob.id, "shape": ob.shape, "x": float(pos[i, 0]), "y": float(pos[i, 1]),
                 "yaw": ob.yaw, "size": list(ob.size)} for i, ob in enumerate(self.obstacles)]

    def nominal_arrival_s(self, along_m: float | NDArray[np.float64]) -> Any:
        """When a robot on the straight route at cruise speed is `along_m` from the start."""
        return self.startup_s + np.asarray(along_m) / self.cruise_speed_mps

    # --- JSON -------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (the scene.json attachment)."""
        return {
            "schema_version": SCENE_SCHEMA_VERSION, "scene_id": self.scene_id,
            "cohort": self.cohort, "split": self.split, "index": self.index,
            "family": self.family, "stratum": self.stratum, "start": list(self.start),
            "goal": list(self.goal), "seed": self.seed, "cruise_speed_mps": self.cruise_speed_mps,
            "startup_s": self.startup_s,
            "obstacles": [{"id": ob.id, "shape": ob.shape, "size": list(ob.size), "x0": ob.x0,
                           "y0": ob.y0, "yaw": ob.yaw, "role": ob.role,
                           "segments": [[s.t0_s, s.duration_s, s.vx_mps, s.vy_mps]
                                        for s in ob.segments]}
                          for ob in self.obstacles],
        }

    def to_json(self) -> str:
        """The scene as JSON text (round-trips through from_json exactly)."""
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Scene:
        """Inverse of to_dict; SceneError naming the field on a malformed dict."""
        try:
            if d.get("schema_version") != SCENE_SCHEMA_VERSION:
                raise SceneError(f"scene json: schema_version {d.get('schema_version')!r}, "
                                 f"expected {SCENE_SCHEMA_VERSION}")
            obstacles = tuple(
                Obstacle(id=int(o["id"]), shape=str(o["shape"]),
                         size=tuple(float(v) for v in o["size"]), x0=float(o["x0"]),
                         y0=float(o["y0"]), yaw=float(o["yaw"]), role=str(o["role"]),
                         segments=tuple(Segment(*(float(v) for v in s)) for s in o["segments"]))
                for o in d["obstacles"])
            for ob in obstacles:
                if ob.shape not in SHAPES:
                    raise SceneError(f"scene json: obstacle {ob.id} has unknown shape {ob.shape!r}")
            sx, sy, syaw = (float(v) for v in d["start"])
            gx, gy = (float(v) for v in d["goal"])
            return cls(scene_id=str(d["scene_id"]), cohort=str(d["cohort"]), split=str(d["split"]),
                       index=int(d["index"]), family=str(d["family"]), stratum=str(d["stratum"]),
                       start=(sx, sy, syaw), goal=(gx, gy), obstacles=obstacles,
                       seed=int(d["seed"]), cruise_speed_mps=float(d["cruise_speed_mps"]),
                       startup_s=float(d.get("startup_s", 0.0)))
        except KeyError as err:
            raise SceneError(f"scene json: missing field {err.args[0]!r}") from err
        except (TypeError, ValueError) as err:
            raise SceneError(f"scene json: malformed ({err})") from err

    @classmethod
    def from_json(cls, text: str | bytes) -> Scene:
        """Parse scene JSON (the log attachment); SceneError if it is not one."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as err:
            raise SceneError(f"scene json: not JSON ({err})") from err
        return cls.from_dict(d)


def as_scene(scene: Scene | str | bytes | dict[str, Any]) -> Scene:
    """A Scene from a Scene, its JSON text or its dict (LogContents.scene())."""
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, dict):
        return Scene.from_dict(scene)
    return Scene.from_json(scene)


def _to_arrays(obstacles: tuple[Obstacle, ...]) -> ObstacleArrays:
    m = len(obstacles)
    s = max((len(ob.segments) for ob in obstacles), default=0)
    is_box = np.array([ob.shape == "box" for ob in obstacles], dtype=bool)
    half = np.zeros((m, 2))
    for i, ob in enumerate(obstacles):
        half[i] = (ob.size[0] / 2, ob.size[1] / 2) if ob.shape == "box" else (ob.size[0],) * 2
    seg = np.zeros((m, s, 4))
    for i, ob in enumerate(obstacles):
        for k, sg in enumerate(ob.segments):
            seg[i, k] = (sg.t0_s, sg.duration_s, sg.vx_mps, sg.vy_mps)
    return ObstacleArrays(is_box=is_box, half=half,
                          yaw=np.array([ob.yaw for ob in obstacles], dtype=np.float64),
                          p0=np.array([(ob.x0, ob.y0) for ob in obstacles],
                                      dtype=np.float64).reshape(m, 2),
                          seg=seg)


__all__ = ["ROLES", "SCENE_SCHEMA_VERSION", "SHAPES", "Obstacle", "ObstacleArrays", "Scene",
           "Segment", "as_scene"]
