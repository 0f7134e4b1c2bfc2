"""Each collision of a simulation log taken apart (docs/format.md, section 8): what was hit,
whether the range field saw it, and how long before contact the robot still had a way out.

PRIVILEGED: it reads the scene geometry a simulation log carries (`scene.json`); robot logs
have none and get no row. For an episode that collided (`first_collision_s` of its outcome):

- the obstacle hit is the one whose surface is nearest the robot root at the first contact;
  its role (static, wall, crossing, ...) and the bearing, in the body frame, of its point
  nearest the root;
- it is *in view* at a tick where some ray of the 90-ray field, cast from the logged pose
  through the true geometry, meets it before any other surface; `in_view_share` is the share
  of the ticks of the last IN_VIEW_WINDOW_S before contact where it was, `last_seen_s` how long
  before contact it last was (inf: not within LOOKBACK_S);
- an *escape* at a tick is a constant command that, rolled out for ESCAPE_HORIZON_S from the
  robot's body velocity at that tick under the planner's rate limits (the way the planner's own
  candidates are, frtools.planner.motion.rollout), keeps the root FOOTPRINT_M clear of every
  surface at every step. The commands tried: each of the 11 headings at ESCAPE_FRACTIONS of the
  forward limit (within the lateral one), standing, backing at BACK_FRACTIONS of it, and a slide
  either way at the lateral limit. `escape_lead_s` is how long before contact the last tick of
  the LOOKBACK_S with an escape was (NaN: none in the look-back, so the contact was beyond the
  robot's limits already then), `escapes` which kinds of command were free at that tick
  (`faster` / `slower` than the robot moved then, `stand`, `back`, `slide`) and `speed_mps`
  the robot's planar speed there.

A collision whose obstacle was in view with an escape left well before contact is the
planner's to avoid; one that was never in view or had no escape is the sensor's or the
platform's. replay-eval writes one row per collision (collisions.csv) and counts them by kind.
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
"""An escape keeps the root this far from every surface (the 0.35 m footprint)."""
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
COLUMNS = ("method", "label", "scene_id", "stratum", "seed", "contact_s", "obstacle_id",
           "obstacle_role", "contact_bearing_deg", "in_view_share", "last_seen_s",
           "escape_lead_s", "escapes", "speed_mps", "log")
"""collisions.csv's columns, in order."""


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


def _candidates(limits: tuple[float, float]) -> tuple[NDArray[np.float64], list[str]]:
    """(P, 2) constant commands tried as escapes, and the kind of each ('move', 'stand',
    'back', 'slide'); moving ones are sorted out into faster / slower later."""
    vx_max, vy_max = limits
    out: list[tuple[float, float]] = []
    kinds: list[str] = []
    for h in HEADINGS_RAD:
        for f in ESCAPE_FRACTIONS:
            v = f * vx_max
            # along the heading, within the lateral limit
            v = min(v, vy_max / abs(math.sin(h))) if abs(math.sin(h)) > 1e-9 else v
            out.append((v * math.cos(h), v * math.sin(h)))
            kinds.append("move")
    out.append((0.0, 0.0))
    kinds.append("stand")
    for f in BACK_FRACTIONS:
        out.append((-f * vx_max, 0.0))
        kinds.append("back")
    out.extend([(0.0, vy_max), (0.0, -vy_max)])
    kinds.extend(["slide", "slide"])
    return np.asarray(out), kinds


def _free(scene: Scene, t0: float, pose: NDArray[np.float64], velocity: NDArray[np.float64],
          targets: NDArray[np.float64], config: PlannerConfig) -> NDArray[np.bool_]:
    """(P,) which constant commands keep the root FOOTPRINT_M clear over ESCAPE_HORIZON_S."""
    steps = round(ESCAPE_HORIZON_S / C.DT)
    body = rollout(targets, velocity, config=config, steps=steps)  # (P, steps, 2)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    wx = pose[0] + c * body[..., 0] - s * body[..., 1]
    wy = pose[1] + s * body[..., 0] + c * body[..., 1]
    times = t0 + np.repeat(np.arange(1, steps + 1) * C.DT, len(targets))
    xy = np.stack([wx.T.reshape(-1), wy.T.reshape(-1)], axis=-1)  # step-major
    dist = surface_distance(scene, times, xy).reshape(steps, len(targets))
    free: NDArray[np.bool_] = np.asarray((dist >= FOOTPRINT_M).all(axis=0))
    return free


def collision_cause(episode: Episode, *, config: PlannerConfig,
                    limits: tuple[float, float] | None = None) -> CollisionCause | None:
    """The collision of `episode` taken apart; None if it did not collide, has no first
    contact time or carries no scene geometry (a robot log).

    config: the planner's values (its rate limits shape the escape rollouts); limits: the
    robot's (forward, lateral) command limits, by default the run's `planner_command_limits`,
    else the config's."""
    contact = episode.outcome.get("first_collision_s")
    if episode.scene_json is None or not isinstance(contact, int | float) or isinstance(
            contact, bool) or not episode.outcome.get("collided"):
        return None
    scene = Scene.from_json(episode.scene_json)
    if not scene.obstacles or len(episode.t_s) == 0:
        return None
    tc = float(contact)
    limits = limits or _run_limits(episode) or config.command_limits
    x, y, yaw = _state_at(episode, np.array([tc]))[0, :3]
    alone = [dataclasses.replace(scene, obstacles=(o,), _arrays=None) for o in scene.obstacles]
    near = [float(surface_distance(one, tc, np.array([[x, y]]))[0]) for one in alone]
    k = int(np.argmin(near))
    hit = scene.obstacles[k]
    px, py = _nearest_point(hit, tc, (x, y))
    bearing = math.degrees(math.atan2(py - y, px - x) - yaw)
    bearing = (bearing + 180.0) % 360.0 - 180.0

    # the look-back's ticks, counted back from the contact on the 20 Hz grid; the robot's state
    # there interpolated from the odometry
    n = round(LOOKBACK_S / C.DT) + 1
    ticks = tc - np.arange(n)[::-1] * C.DT
    ticks = ticks[ticks >= episode.t_s[0] - 1e-9]
    state = _state_at(episode, ticks)  # (T, 5) x, y, yaw, vx, vy
    poses = state[:, :3]

    # in view: ticks where the field through all obstacles differs from the field without the
    # one hit
    others = dataclasses.replace(scene, obstacles=tuple(o for i, o in enumerate(scene.obstacles)
                                                        if i != k), _arrays=None)
    with_hit = planar_ranges(scene, ticks, poses)
    without = planar_ranges(others, ticks, poses)
    seen: NDArray[np.bool_] = np.asarray((with_hit < without - 1e-6).any(axis=1))
    window = ticks >= tc - IN_VIEW_WINDOW_S - 1e-9
    share = float(seen[window].mean()) if window.any() else math.nan
    last_seen = max(tc - float(ticks[seen].max()), 0.0) if seen.any() else math.inf

    # escapes, latest tick first
    targets, kinds = _candidates(limits)
    lead, escapes, speed = math.nan, "", math.nan
    for i in range(len(ticks) - 1, -1, -1):
        free = _free(scene, float(ticks[i]), poses[i], state[i, 3:5], targets, config)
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
    """(T, 5) x, y, yaw, vx, vy of the odometry linearly interpolated at times t_s (yaw
    unwrapped first, so a turn through +-pi interpolates the short way)."""
    odom = episode.odom
    yaw = np.unwrap(odom[:, 2])
    cols = [odom[:, 0], odom[:, 1], yaw, odom[:, 3], odom[:, 4]]
    out = np.stack([np.interp(t_s, episode.t_s, col) for col in cols], axis=-1)
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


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
    return float(np.median(values)) if values else math.nan


def _run_limits(episode: Episode) -> tuple[float, float] | None:
    """The run's planner_command_limits (forward, lateral), None if absent or malformed."""
    value = episode.run_meta.get("planner_command_limits")
    if not isinstance(value, list) or len(value) != 3:
        return None
    try:
        return float(value[0]), float(value[1])
    except (TypeError, ValueError):
        return None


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
