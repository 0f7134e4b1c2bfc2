"""Procedural scenes (docs/format.md, section 6): a pure function of (cohort, split, index).

Families: `static_sparse` and `slalom` (stratum static), `crossing` (dynamic) and `high_dynamic`.
Obstacles are cylinders and boxes (walls are boxes) that follow open-loop trajectories made of
constant-velocity segments; nothing reacts to the robot. Crossings are timed so that the mover
reaches the straight start-goal route when a robot driving it at the cohort's cruise speed
arrives there (`nominal_arrival_s`). The cruise speed is a cohort parameter per robot
(pipelines/cohorts.toml): only the timing of the movers depends on it, never the layout.

Scenes are generated in a route frame (start at the origin, goal ahead along +x) and rotated
into the world by a random heading, so that yaw varies across scenes. The records made here
(Scene, Obstacle, Segment) and their JSON are the shared data model of frtools.core.scene.
"""

from __future__ import annotations

import functools
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools.core.scene import Obstacle, Scene, Segment
from frtools.errors import ConfigError, SceneError
from frtools.seeding import derive_seed, rng

COHORTS = ("paper", "demo")
"""Cohort names; their parameters are in pipelines/cohorts.toml."""
SPLITS = ("train", "val", "tune", "bench")
STRATA = ("static", "dynamic", "high_dynamic")
FAMILIES = ("static_sparse", "slalom", "crossing", "high_dynamic")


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
            size: tuple[float, ...] = (side, float(gen.uniform(0.4, side)), 1.2)
            shape = "box"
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


__all__ = ["COHORTS", "FAMILIES", "SPLITS", "STRATA", "Cohort", "cohort_size", "get_cohort",
           "make_scene", "strata_order"]
