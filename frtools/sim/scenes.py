"""Procedural scenes (docs/format.md, section 6): a pure function of (cohort, split, index).

Families: `static_sparse` and `slalom` (stratum static), `crossing` (dynamic) and `high_dynamic`.
Obstacles are cylinders and boxes (walls are boxes) that follow open-loop trajectories made of
constant-velocity segments; nothing reacts to the robot. Crossings are timed so that the mover
reaches the straight start-goal route when a robot driving it at the cohort's cruise speed
arrives there (`nominal_arrival_s`). The cruise speed is a cohort parameter per robot
(pipelines/cohorts.toml): only the timing of the movers depends on it, never the layout.

Scenes are generated in a route frame (start at the origin, goal ahead along +x) and rotated
into the world by a random heading, so that yaw varies across scenes.
"""

from __future__ import annotations

import functools
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools.errors import ConfigError, SceneError
from frtools.seeding import derive_seed, rng

SCENE_SCHEMA_VERSION = 1
COHORTS = ("paper", "demo")
"""Cohort names; their parameters are in pipelines/cohorts.toml."""
SPLITS = ("train", "val", "bench")
STRATA = ("static", "dynamic", "high_dynamic")
FAMILIES = ("static_sparse", "slalom", "crossing", "high_dynamic")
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
        disp = np.einsum("nms,msk->nmk", dt, self.seg[:, :, 2:4])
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


# --- cohort configuration -------------------------------------------------------------------------
def cohorts_path() -> Path:
    """pipelines/cohorts.toml (FRTOOLS_COHORTS overrides it)."""
    override = os.environ.get("FRTOOLS_COHORTS")
    if override:
        return Path(override)
    return Path(__file__).resolve().parents[2] / "pipelines" / "cohorts.toml"


@dataclass(frozen=True)
class Cohort:
    """A cohort's parameters: seed part, cruise speeds and per-split stratum counts."""

    name: str
    seed: str
    cruise_speed_mps: float
    cruise_speed_by_robot: dict[str, float]
    splits: dict[str, dict[str, int]]
    """split -> stratum -> scene count."""

    def cruise_speed(self, robot: str | None) -> float:
        """The nominal arrival speed for `robot` (the cohort default for None or others)."""
        return self.cruise_speed_by_robot.get(robot or "", self.cruise_speed_mps)


@functools.cache
def _config() -> dict[str, Any]:
    path = cohorts_path()
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as err:
        raise ConfigError(f"{path}: cannot read cohort config ({err.strerror})") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: {err}") from err


def _params(family: str) -> dict[str, Any]:
    table = _config().get(family)
    if not isinstance(table, dict):
        raise ConfigError(f"{cohorts_path()}: missing table [{family}]")
    return table


def _p(table: dict[str, Any], family: str, key: str) -> Any:
    try:
        return table[key]
    except KeyError:
        raise ConfigError(f"{cohorts_path()}: [{family}] has no field {key!r}") from None


def get_cohort(name: str) -> Cohort:
    """A cohort by name (SceneError for an unknown one, ConfigError for a broken config)."""
    if name not in COHORTS:
        raise SceneError(f"unknown cohort {name!r} (known: {', '.join(COHORTS)})")
    table = _config().get("cohorts", {}).get(name)
    where = f"{cohorts_path()}: [cohorts.{name}]"
    if not isinstance(table, dict):
        raise ConfigError(f"{where} is missing")
    try:
        splits = {split: {stratum: int(table["splits"][split].get(stratum, 0))
                          for stratum in STRATA} for split in SPLITS}
        return Cohort(name=name, seed=str(table["seed"]),
                      cruise_speed_mps=float(table["cruise_speed_mps"]),
                      cruise_speed_by_robot={str(k): float(v) for k, v in
                                             table.get("cruise_speed_by_robot", {}).items()},
                      splits=splits)
    except KeyError as err:
        raise ConfigError(f"{where} has no field {err.args[0]!r}") from None


def cohort_size(cohort: str, split: str) -> int:
    """Number of scenes in a cohort's split."""
    c = get_cohort(cohort)
    if split not in SPLITS:
        raise SceneError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
    return sum(c.splits[split].values())


def strata_order(cohort: str, split: str) -> tuple[str, ...]:
    """The stratum of every index of a split: a seeded shuffle, so any index range is mixed."""
    c = get_cohort(cohort)
    counts = c.splits[split]
    labels = [s for s in STRATA for _ in range(counts[s])]
    order = rng(c.seed, split, "strata").permutation(len(labels))
    return tuple(labels[i] for i in order)


# --- generation -----------------------------------------------------------------------------------
def make_scene(cohort: str, split: str, index: int, *, robot: str | None = None) -> Scene:
    """The scene (cohort, split, index); `robot` picks the cruise speed that times crossings.

    Pure: the same arguments always give the same scene. SceneError on an unknown cohort or
    split or an index out of range.
    """
    n = cohort_size(cohort, split)
    if not 0 <= index < n:
        raise SceneError(f"scene index {index} out of range for {cohort}/{split} "
                         f"({n} scenes: 0..{n - 1})")
    c = get_cohort(cohort)
    stratum = strata_order(cohort, split)[index]
    seed = derive_seed(c.seed, split, index)
    gen = np.random.default_rng(seed)
    route = _params("route")
    if stratum == "static":
        family = "slalom" if gen.random() < float(_p(route, "route", "slalom_fraction")) \
            else "static_sparse"
    elif stratum == "dynamic":
        family = "crossing"
    else:
        family = "high_dynamic"
    length = float(gen.uniform(*_p(route, "route", "length_m")))
    lateral = float(gen.uniform(*_p(route, "route", "goal_lateral_m")))
    if family == "slalom":
        lateral *= 0.3  # keep the goal inside the corridor
    cruise = c.cruise_speed(robot)
    startup = float(_p(route, "route", "startup_s"))
    goal_local = np.array([length, lateral])
    layout = _Layout(goal=goal_local, start_clear=float(_p(route, "route", "start_clear_m")),
                     goal_clear=float(_p(route, "route", "goal_clear_m")))
    if family == "static_sparse":
        _static_sparse(gen, layout, _params("static_sparse"))
    elif family == "slalom":
        _slalom(gen, layout, _params("slalom"))
    else:
        p = _params(family)
        _statics(gen, layout, _params("static_sparse"), count=_p(p, family, "static_count"))
        _movers(gen, layout, p, family=family, cruise=cruise, startup=startup)
    heading = float(gen.uniform(-math.pi, math.pi))
    return _to_world(layout, scene_id=f"{cohort}-{split}-{index:04d}", cohort=cohort, split=split,
                     index=index, family=family, stratum=stratum, seed=seed, cruise=cruise,
                     startup=startup, heading=heading)


@dataclass
class _Layout:
    """Obstacles under construction in the route frame (start at origin, goal ahead)."""

    goal: NDArray[np.float64]
    start_clear: float
    goal_clear: float
    items: list[dict[str, Any]] = field(default_factory=list)

    def free(self, x: float, y: float, extent: float, gap: float) -> bool:
        """Whether an obstacle of bounding radius `extent` at (x, y) keeps clear of the rest."""
        if math.hypot(x, y) < self.start_clear + extent:
            return False
        if math.hypot(x - self.goal[0], y - self.goal[1]) < self.goal_clear + extent:
            return False
        return all(math.hypot(x - it["x"], y - it["y"]) >= extent + it["extent"] + gap
                   for it in self.items if it["role"] != "crossing")

    def add(self, **item: Any) -> None:
        self.items.append(item)


def _shape(gen: np.random.Generator, p: dict[str, Any], *, allow_wall: bool
           ) -> tuple[str, tuple[float, ...], str]:
    """(shape, size, role) of one static obstacle."""
    h = float(gen.uniform(*p["height_m"]))
    u = gen.random()
    if allow_wall and u < float(p["wall_fraction"]):
        return "box", (float(gen.uniform(*p["wall_length_m"])), float(p["wall_thickness_m"]),
                       h), "wall"
    if gen.random() < float(p["box_fraction"]):
        return "box", (float(gen.uniform(*p["box_side_m"])), float(gen.uniform(*p["box_side_m"])),
                       h), "static"
    return "cylinder", (float(gen.uniform(*p["cylinder_radius_m"])), h), "static"


def _extent(shape: str, size: tuple[float, ...]) -> float:
    return math.hypot(size[0], size[1]) / 2 if shape == "box" else size[0]


def _place(gen: np.random.Generator, layout: _Layout, p: dict[str, Any], *, near_route: bool,
           allow_wall: bool) -> None:
    """Place one static obstacle by rejection sampling (skipped if no free spot is found)."""
    shape, size, role = _shape(gen, p, allow_wall=allow_wall)
    extent = _extent(shape, size)
    half_w = 0.6 if near_route else float(p["half_width_m"])
    length = float(layout.goal[0])
    for _ in range(40):
        s = float(gen.uniform(0.0, length))
        y = float(gen.uniform(-half_w, half_w)) + s / length * float(layout.goal[1])
        if layout.free(s, y, extent, float(p["min_gap_m"])):
            yaw = float(gen.uniform(-math.pi, math.pi)) if shape == "box" else 0.0
            layout.add(x=s, y=y, yaw=yaw, shape=shape, size=size, role=role, extent=extent,
                       segments=())
            return


def _static_sparse(gen: np.random.Generator, layout: _Layout, p: dict[str, Any]) -> None:
    count = int(gen.integers(p["count"][0], p["count"][1] + 1))
    for _ in range(count):
        _place(gen, layout, p, near_route=gen.random() < float(p["on_route_fraction"]),
               allow_wall=True)


def _statics(gen: np.random.Generator, layout: _Layout, p: dict[str, Any], *,
             count: list[int]) -> None:
    for _ in range(int(gen.integers(count[0], count[1] + 1))):
        _place(gen, layout, p, near_route=False, allow_wall=True)


def _slalom(gen: np.random.Generator, layout: _Layout, p: dict[str, Any]) -> None:
    """Two side walls and staggered walls alternating from either side along the route."""
    width = float(gen.uniform(*p["corridor_width_m"]))
    length = float(layout.goal[0])
    thick, height = float(p["wall_thickness_m"]), float(p["wall_height_m"])
    side_len = length + 2.0
    for sign in (-1.0, 1.0):
        layout.add(x=length / 2, y=sign * (width / 2 + thick / 2), yaw=0.0, shape="box",
                   size=(side_len, thick, height), role="wall", extent=0.0, segments=())
    spacing = float(gen.uniform(*p["gate_spacing_m"]))
    first = float(gen.choice([-1.0, 1.0]))
    usable_lo, usable_hi = layout.start_clear + 0.3, length - layout.goal_clear - 0.3
    xs = np.arange(usable_lo, usable_hi + 1e-9, spacing)
    for k, x in enumerate(xs):
        block = float(gen.uniform(*p["block_fraction"])) * width
        sign = first if k % 2 == 0 else -first
        y = sign * (width / 2 - block / 2)
        layout.add(x=float(x), y=y, yaw=math.pi / 2, shape="box", size=(block, thick, height),
                   role="wall", extent=0.0, segments=())


def _movers(gen: np.random.Generator, layout: _Layout, p: dict[str, Any], *, family: str,
            cruise: float, startup: float) -> None:
    """Crossing obstacles timed to reach the route when the nominal robot does.

    Random draws never depend on `cruise`, so a scene's layout is the same for every robot;
    only the movers' start times shift.
    """
    n = int(gen.integers(p["movers"][0], p["movers"][1] + 1))
    length = float(layout.goal[0])
    lo, hi = p["along_route_m"]
    hi = min(float(hi), length - layout.goal_clear)
    for _ in range(n):
        along = float(gen.uniform(float(lo), hi))
        speed = float(gen.uniform(*p["speed_mps"]))
        angle = math.radians(float(gen.uniform(*p["angle_deg"]))) * float(gen.choice([-1, 1]))
        jitter = float(gen.uniform(*p["meet_jitter_s"]))
        offset = float(gen.uniform(*p["lateral_offset_m"]))
        approach = float(gen.uniform(*p["approach_m"]))
        if gen.random() < float(p["box_fraction"]):
            side = float(gen.uniform(0.5, 0.9))
            shape, size = "box", (side, float(gen.uniform(0.4, side)), 1.2)
        else:
            shape, size = "cylinder", (float(gen.uniform(*p["radius_m"])), 1.7)
        # Crossing point on the straight route (route frame), and the mover's direction.
        route_dir = layout.goal / np.linalg.norm(layout.goal)
        normal = np.array([-route_dir[1], route_dir[0]])
        point = route_dir * along + normal * offset
        route_yaw = math.atan2(route_dir[1], route_dir[0])
        u = np.array([math.cos(route_yaw + angle), math.sin(route_yaw + angle)])
        t_meet = startup + along / cruise + jitter
        t_go = t_meet - approach / speed
        if t_go < 0.0:  # not enough time to come from `approach` away: start moving at once
            approach, t_go = speed * t_meet, 0.0
        start = point - u * approach
        travel = approach + approach + 2.0  # continue past the route as far again, then stop
        seg = (t_go, travel / speed, float(u[0] * speed), float(u[1] * speed))
        layout.add(x=float(start[0]), y=float(start[1]),
                   yaw=route_yaw + angle if shape == "box" else 0.0, shape=shape, size=size,
                   role="crossing", extent=_extent(shape, size), segments=(seg,))


def _to_world(layout: _Layout, *, scene_id: str, cohort: str, split: str, index: int,
              family: str, stratum: str, seed: int, cruise: float, startup: float,
              heading: float) -> Scene:
    """Rotate the route frame by `heading` about the start (at the world origin)."""
    c, s = math.cos(heading), math.sin(heading)

    def rot(x: float, y: float) -> tuple[float, float]:
        return c * x - s * y, s * x + c * y

    obstacles = []
    for i, it in enumerate(layout.items):
        x, y = rot(it["x"], it["y"])
        segs = tuple(Segment(t0, dur, *rot(vx, vy)) for t0, dur, vx, vy in it["segments"])
        yaw = math.remainder(it["yaw"] + heading, 2 * math.pi) if it["shape"] == "box" else 0.0
        obstacles.append(Obstacle(id=i, shape=it["shape"], size=tuple(it["size"]), x0=x, y0=y,
                                  yaw=yaw, role=it["role"], segments=segs))
    gx, gy = rot(float(layout.goal[0]), float(layout.goal[1]))
    start_yaw = math.atan2(gy, gx)
    return Scene(scene_id=scene_id, cohort=cohort, split=split, index=index, family=family,
                 stratum=stratum, start=(0.0, 0.0, start_yaw), goal=(gx, gy),
                 obstacles=tuple(obstacles), seed=seed, cruise_speed_mps=cruise,
                 startup_s=startup)


__all__ = ["COHORTS", "FAMILIES", "SPLITS", "STRATA", "Cohort", "Obstacle", "ObstacleArrays",
           "Scene", "Segment", "as_scene", "cohort_size", "get_cohort", "make_scene",
           "strata_order"]
