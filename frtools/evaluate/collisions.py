"""Each collision of a simulation log taken apart (docs/format.md, section 8): what was hit,
whether the range field saw it, and how long before contact the robot still had a way out.

PRIVILEGED: it reads the scene geometry a simulation log carries (`scene.json`); robot logs
have none and get no row. For an episode that collided (`first_collision_s` of its outcome,
inside its odometry):

- the obstacle hit is the one named by the first logged obstacle contact at or after that time
  (`/frtools/contact`, `obstacle_<id>`), else the one whose surface is nearest the root then;
  its role (static, wall, crossing, ...) and the body-frame bearing of its point nearest the
  root;
- the ticks examined are DT apart, counted back from the contact over LOOKBACK_S, with the
  robot's state interpolated from the odometry;
- it is *in view* at a tick where some ray of the 90-ray field, cast from the pose then through
  the true geometry, meets it before any other surface; `in_view_share` is the share of the
  ticks of the last IN_VIEW_WINDOW_S where it was, `last_seen_s` how long before contact it
  last was (inf, written empty in the CSV: on no tick of the look-back);
- an *escape* at a tick is a constant command that, rolled out for ESCAPE_HORIZON_S from the
  robot's body velocity then under the planner's rate limits (frtools.planner.motion.rollout,
  the way the planner's own candidates are), keeps the root FOOTPRINT_M from the obstacle hit,
  and from every other surface as far as FOOTPRINT_M or as it already was, whichever is less
  (a robot may pass a wall closer than its footprint without touching it). The commands tried,
  within the robot's command limits (the run's `planner_command_limits`, else the planner's):
  each of the 11 headings at ESCAPE_FRACTIONS of the forward limit (capped by the lateral one),
  standing, backing at BACK_FRACTIONS of it and a slide either way at the lateral limit, none
  slower than the robot's walking speed (`planner_min_walk_mps`) but standing.
  `escape_lead_s` is how long before contact the last tick with an escape was (NaN: none in the
  look-back, so the contact was beyond the robot's limits already then), `escapes` the kinds of
  command free at that tick (`faster`, `same` or `slower` than the robot's planar speed then,
  by SPEED_TOLERANCE_MPS; `stand`, `back`, `slide`) and `speed_mps` that speed.

A collision whose obstacle was in view with an escape left a forecast horizon before contact
(EARLY_S) is the planner's to avoid; one never in view, or without an escape, is the sensor's
or the platform's. replay-eval writes one row per collision (collisions.csv) and counts them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.core.geometry import planar_ranges, surface_distance
from frtools.core.scene import Obstacle, Scene
from frtools.evaluate.anchors import command_limits_of, interpolate_states, min_walk_of
from frtools.evaluate.episodes import Episode
from frtools.evaluate.outcomes import run_seed
from frtools.planner.config import PlannerConfig
from frtools.planner.geometry import HEADINGS_RAD
from frtools.planner.motion import rollout

LOOKBACK_S = 2.0
"""Ticks examined before the first contact, seconds."""
IN_VIEW_WINDOW_S = 1.0
"""The window before contact over which in_view_share is taken, seconds."""
ESCAPE_HORIZON_S = 1.5
"""How long each constant command is rolled out, seconds (three forecast horizons)."""
FOOTPRINT_M = C.R_ROBOT
"""An escape keeps the root this far from the obstacle hit (the 0.35 m footprint)."""
ESCAPE_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)
"""Speeds along each heading tried, as fractions of the forward command limit."""
BACK_FRACTIONS = (0.2, 0.4)
"""Backing speeds tried, as fractions of the forward command limit."""
EARLY_S = C.K * C.DT
"""An escape this long before contact (the forecast's horizon) left a planner with a perfect
forecast the time to see the conflict and take it."""
SPEED_TOLERANCE_MPS = 0.2
"""A free motion this much faster (slower) than the robot's speed then counts as `faster`
(`slower`)."""


@dataclass(frozen=True)
class CollisionCause:
    """One collision taken apart (see the module docstring)."""

    method: str
    label: str
    scene_id: str
    stratum: str
    seed: int | None
    contact_s: float
    obstacle_id: int
    obstacle_role: str
    contact_bearing_deg: float
    in_view_share: float
    last_seen_s: float
    escape_lead_s: float
    escapes: str
    speed_mps: float
    log: str

    def row(self) -> dict[str, object]:
        """The collisions.csv row."""
        return dataclasses.asdict(self)


COLUMNS = tuple(f.name for f in dataclasses.fields(CollisionCause))
"""collisions.csv's columns, in order: CollisionCause's fields."""


def _candidates(limits: tuple[float, float], walk_mps: float
                ) -> tuple[NDArray[np.float64], list[str]]:
    """(P, 2) constant commands tried as escapes and the kind of each ('move', 'stand', 'back',
    'slide'); moving ones are sorted into faster / same / slower later (`_kinds`)."""
    vx_max, vy_max = limits
    out: list[tuple[float, float]] = []
    kinds: list[str] = []

    def add(vx: float, vy: float, kind: str) -> None:
        key = (round(vx, 9), round(vy, 9))
        if key not in out:
            out.append(key)
            kinds.append(kind)

    for h in HEADINGS_RAD:
        for f in ESCAPE_FRACTIONS:
            v = f * vx_max
            if abs(math.sin(h)) > 1e-9:
                v = min(v, vy_max / abs(math.sin(h)))  # within the lateral limit
            if v >= walk_mps:
                add(v * math.cos(h), v * math.sin(h), "move")
    add(0.0, 0.0, "stand")
    for f in BACK_FRACTIONS:
        add(-max(f * vx_max, walk_mps), 0.0, "back")
    add(0.0, vy_max, "slide")
    add(0.0, -vy_max, "slide")
    return np.asarray(out), kinds


def _free(hit: Scene, others: Scene, t0: float, pose: NDArray[np.float64],
          velocity: NDArray[np.float64], targets: NDArray[np.float64],
          config: PlannerConfig) -> NDArray[np.bool_]:
    """(P,) which constant commands keep the root FOOTPRINT_M from the obstacle hit (`hit`,
    a scene of it alone) and, over ESCAPE_HORIZON_S, no nearer to the other surfaces
    (`others`) than FOOTPRINT_M or than the root is at t0, whichever is less."""
    steps = round(ESCAPE_HORIZON_S / C.DT)
    body = rollout(targets, velocity, config=config, steps=steps)  # (P, steps, 2)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    wx = pose[0] + c * body[..., 0] - s * body[..., 1]
    wy = pose[1] + s * body[..., 0] + c * body[..., 1]
    times = t0 + np.repeat(np.arange(1, steps + 1) * C.DT, len(targets))
    xy = np.stack([wx.T.reshape(-1), wy.T.reshape(-1)], axis=-1)  # step-major
    ok = (surface_distance(hit, times, xy) >= FOOTPRINT_M).reshape(steps, len(targets))
    if others.obstacles:
        now = float(surface_distance(others, t0, pose[None, :2])[0])
        keep = min(FOOTPRINT_M, now)
        ok &= (surface_distance(others, times, xy) >= keep).reshape(steps, len(targets))
    free: NDArray[np.bool_] = np.asarray(ok.all(axis=0))
    return free


def collision_cause(episode: Episode, *, config: PlannerConfig,
                    limits: tuple[float, float] | None = None) -> CollisionCause | None:
    """The collision of `episode` taken apart; None if it did not collide, has no finite first
    contact time inside its odometry, or carries no scene geometry (a robot log).

    config: the planner's values (its rate limits shape the escape rollouts); limits: the
    robot's (forward, lateral) command limits, by default the run's `planner_command_limits`,
    else the config's."""
    contact = episode.outcome.get("first_collision_s")
    if (episode.scene_json is None or not episode.outcome.get("collided")
            or not isinstance(contact, int | float) or isinstance(contact, bool)
            or not math.isfinite(contact) or len(episode.t_s) == 0
            or not episode.t_s[0] <= contact <= episode.t_s[-1] + C.DT):
        return None
    scene = Scene.from_json(episode.scene_json)
    if not scene.obstacles:
        return None
    tc = float(contact)
    limits = limits or _run_limits(episode) or config.command_limits
    x, y, yaw = _state_at(episode, np.array([tc]))[0, :3]
    k = _hit_index(episode, scene, tc, (x, y))
    hit = scene.obstacles[k]
    px, py = _nearest_point(hit, tc, (x, y))
    bearing = math.degrees(math.atan2(py - y, px - x) - yaw)
    bearing = (bearing + 180.0) % 360.0 - 180.0
    alone = dataclasses.replace(scene, obstacles=(hit,), _arrays=None)
    others = dataclasses.replace(scene, obstacles=tuple(o for i, o in enumerate(scene.obstacles)
                                                        if i != k), _arrays=None)

    # the look-back's ticks, DT apart counted back from the contact; the robot's state there
    # interpolated from the odometry
    n = round(LOOKBACK_S / C.DT) + 1
    ticks = tc - np.arange(n)[::-1] * C.DT
    ticks = ticks[ticks >= episode.t_s[0] - 1e-9]
    state = _state_at(episode, ticks)  # (T, 5) x, y, yaw, vx, vy
    poses = state[:, :3]

    # in view: ticks where the field through all obstacles differs from the field without the
    # one hit
    with_hit = planar_ranges(scene, ticks, poses)
    without = planar_ranges(others, ticks, poses)
    seen: NDArray[np.bool_] = np.asarray((with_hit < without - 1e-6).any(axis=1))
    window = ticks >= tc - IN_VIEW_WINDOW_S - 1e-9
    share = float(seen[window].mean()) if window.any() else math.nan
    last_seen = max(tc - float(ticks[seen].max()), 0.0) if seen.any() else math.inf

    # escapes, latest tick first
    walk = min_walk_of(episode.run_meta.get("planner_min_walk_mps"))
    targets, kinds = _candidates(limits, walk)
    lead, escapes, speed = math.nan, "", math.nan
    for i in range(len(ticks) - 1, -1, -1):
        free = _free(alone, others, float(ticks[i]), poses[i], state[i, 3:5], targets, config)
        if free.any():
            speed = float(math.hypot(*state[i, 3:5]))
            lead = max(tc - float(ticks[i]), 0.0)
            escapes = ",".join(_kinds(free, targets, kinds, speed))
            break
    return CollisionCause(
        method=episode.method, label=episode.label, scene_id=episode.scene_id,
        stratum=episode.stratum, seed=run_seed(episode.run_meta), contact_s=tc,
        obstacle_id=int(hit.id), obstacle_role=hit.role, contact_bearing_deg=bearing,
        in_view_share=share, last_seen_s=last_seen, escape_lead_s=lead, escapes=escapes,
        speed_mps=speed, log=str(episode.path))


def _hit_index(episode: Episode, scene: Scene, tc: float, xy: tuple[float, float]) -> int:
    """Index in scene.obstacles of the obstacle hit: the first logged obstacle contact at or
    after tc (less a tick) that names one of them, else the nearest surface to xy at tc."""
    ids = {f"obstacle_{o.id}": i for i, o in enumerate(scene.obstacles)}
    for t, body in episode.obstacle_contacts:
        if t >= tc - C.DT and body in ids:
            return ids[body]
    near = [float(surface_distance(dataclasses.replace(scene, obstacles=(o,), _arrays=None), tc,
                                   np.array([xy]))[0]) for o in scene.obstacles]
    return int(np.argmin(near))


def _nearest_point(obstacle: Obstacle, t_s: float, xy: tuple[float, float]
                   ) -> tuple[float, float]:
    """The point of the obstacle's outline nearest xy at time t_s (its centre when xy is
    inside a box, or for a cylinder, whose nearest point lies toward its centre anyway)."""
    cx, cy = obstacle.position(t_s)
    if obstacle.shape != "box":
        return cx, cy
    c, s = math.cos(obstacle.yaw), math.sin(obstacle.yaw)
    dx, dy = xy[0] - cx, xy[1] - cy
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    hx, hy = obstacle.size[0] / 2.0, obstacle.size[1] / 2.0
    if abs(lx) <= hx and abs(ly) <= hy:
        return cx, cy
    qx, qy = min(max(lx, -hx), hx), min(max(ly, -hy), hy)
    return cx + c * qx - s * qy, cy + s * qx + c * qy


def _state_at(episode: Episode, t_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 5) x, y, yaw, vx, vy of the odometry linearly interpolated at times t_s."""
    return interpolate_states(episode.t_s, episode.odom[:, :5], t_s)


def _kinds(free: NDArray[np.bool_], targets: NDArray[np.float64], kinds: list[str],
           speed: float) -> list[str]:
    """The kinds of the free commands, in a fixed order."""
    found: set[str] = set()
    for ok, target, kind in zip(free, targets, kinds, strict=True):
        if not ok:
            continue
        if kind != "move":
            found.add(kind)
            continue
        v = float(math.hypot(*target))
        if v > speed + SPEED_TOLERANCE_MPS:
            found.add("faster")
        elif v < speed - SPEED_TOLERANCE_MPS:
            found.add("slower")
        else:
            found.add("same")
    return [k for k in ("faster", "same", "slower", "stand", "back", "slide") if k in found]


def _median(values: list[float]) -> float:
    """The median of values; NaN for none."""
    return float(np.median(values)) if values else math.nan


def _run_limits(episode: Episode) -> tuple[float, float] | None:
    """The run's planner_command_limits (forward, lateral), None if absent or malformed."""
    try:
        limits = command_limits_of(episode.run_meta.get("planner_command_limits"))
    except (TypeError, ValueError):
        return None
    return None if limits is None else limits[:2]


@dataclass(frozen=True)
class CollisionSummary:
    """One method's collisions counted by kind (`summarise`)."""

    method: str
    label: str
    collisions: int
    in_view: int
    """The obstacle hit was in view on at least half of the last second."""
    escape_early: int
    """Some escape was left at least EARLY_S before contact."""
    planner: int
    """Both: seen, with time to get out of the way (the planner's to avoid)."""
    no_escape: int
    """No escape on any tick of the look-back."""
    median_lead_s: float
    """Median escape_lead_s over the collisions with an escape (NaN: none had one)."""


def summarise(causes: list[CollisionCause], *, early_s: float = EARLY_S
              ) -> list[CollisionSummary]:
    """Per method, in first-seen order: its collisions counted by kind (an escape counts as
    early from `early_s` before contact)."""
    by_method: dict[str, list[CollisionCause]] = {}
    for c in causes:
        by_method.setdefault(c.method, []).append(c)
    out = []
    for method, rows in by_method.items():
        in_view = [c.in_view_share >= 0.5 for c in rows]
        early = [c.escape_lead_s >= early_s for c in rows]
        out.append(CollisionSummary(
            method=method, label=rows[0].label, collisions=len(rows), in_view=sum(in_view),
            escape_early=sum(early), planner=sum(a and b for a, b in zip(in_view, early,
                                                                          strict=True)),
            no_escape=sum(math.isnan(c.escape_lead_s) for c in rows),
            median_lead_s=_median([c.escape_lead_s for c in rows
                                   if not math.isnan(c.escape_lead_s)])))
    return out


__all__ = ["COLUMNS", "CollisionCause", "CollisionSummary", "collision_cause", "summarise"]
