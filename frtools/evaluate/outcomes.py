"""Closed-loop outcomes from logs (docs/format.md, section 8; paper section 6).

Per episode: completion, collision, fall and timeout flags (from `frtools.outcome`), the stuck
flag (from the logged poses, `stuck_onset`; all flags may overlap), minimum clearance (closest
distance from the robot root to an obstacle surface over the logged poses, from the attached
scene geometry, minus the 0.35 m footprint), body-forward speed averaged after 2 s (the whole
episode if that window is empty), path speed (distance travelled over duration) and the
decision-behaviour counts of frtools.evaluate.behaviour. Per method and stratum: their means
over the scenes every method ran (the paired set); scenes some method lacks are reported and
left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.core.geometry import surface_distance
from frtools.core.scene import Scene
from frtools.errors import EvalError
from frtools.evaluate.behaviour import behaviour
from frtools.evaluate.episodes import Episode, Skipped

VX_WINDOW_S = 2.0
"""Body-forward speed is averaged over odometry samples after this episode time (s)."""
STUCK_WINDOW_S = 2.0
"""An episode is stuck when its progress toward the goal stalls for this long (the issue's 2 s)."""
STUCK_PROGRESS_M = 0.2
"""Progress below this within STUCK_WINDOW_S (a 0.1 m/s average) is no progress, metres."""

OUTCOME_METRICS = ("completion", "collision", "timeout", "fall", "stuck", "clearance_m",
                   "vx_mps", "path_speed_mps")
"""The closed-loop outcome columns, in table order. The first five are 0/1 flags."""
RATE_METRICS = OUTCOME_METRICS[:5]
BEHAVIOUR_METRICS = ("heading_switches", "braking_toggles", "profile_toggles", "braking_share")
"""The decision-behaviour columns (planner runs only; missing for other controllers)."""
METRICS = OUTCOME_METRICS + BEHAVIOUR_METRICS
"""Every per-episode metric column, in table order."""
ALL = "all"
"""The pseudo-stratum of every paired scene together."""
STRATUM_ORDER = ("static", "dynamic", "high_dynamic", "robot")


@dataclass(frozen=True)
class EpisodeMetrics:
    """The closed-loop numbers of one episode."""

    method: str
    label: str
    privileged: bool
    scene_id: str
    stratum: str
    completion: float
    collision: float
    timeout: float
    fall: float
    stuck: float
    """1.0 if some STUCK_WINDOW_S window made no progress toward the goal (`stuck_onset`); NaN
    for a log without a goal."""
    clearance_m: float
    """Minimum over the episode of (root-to-surface distance - R_ROBOT); NaN without a scene."""
    vx_mps: float
    path_speed_mps: float
    duration_s: float
    path_length_m: float
    heading_switches: float
    """Logged decisions whose chosen heading differs from the previous one's."""
    braking_toggles: float
    """Changes of the logged braking state."""
    profile_toggles: float
    """Changes of the logged risk-profile state (NaN where the log does not carry it)."""
    braking_share: float
    """Share of the logged decisions that braked, in [0, 1]."""
    stuck_at_s: float
    """Episode time the first window without progress began (NaN if never stuck)."""
    log: str
    seed: int | None = None
    """The simulator seed the run was recorded with (`frtools.run` seed; None without one)."""

    def row(self) -> dict[str, Any]:
        """As a flat dict (CSV row)."""
        return asdict(self)


def _flag(outcome: dict[str, Any], name: str) -> float:
    """1.0 / 0.0 for a recorded flag; NaN where the log says it is unknown (a robot log does not
    observe contacts or falls), so rates are taken over the episodes that know."""
    value = outcome.get(name)
    if value is None or name in (outcome.get("unknown") or ()):
        return float("nan")
    return float(bool(value))


def duration_s(episode: Episode) -> float:
    """Episode duration: the outcome's `t_end` (s), else the last odometry time."""
    t_end = episode.outcome.get("t_end")
    if t_end is None and len(episode.t_s):
        return float(episode.t_s[-1])
    return float(t_end) if t_end is not None else 0.0


def body_forward_speed(t_s: NDArray[np.float64], vx: NDArray[np.float64], *,
                       duration: float) -> float:
    """Mean body-frame forward speed over samples with VX_WINDOW_S < t <= duration.

    The whole episode's samples are used if that window is empty. t_s, vx: (N,) s, m/s.
    """
    inside = t_s <= duration + 1e-9
    window = inside & (t_s > VX_WINDOW_S + 1e-9)
    use = window if window.any() else inside
    if not use.any():
        return float("nan")
    return float(vx[use].mean())


def path_length(xy: NDArray[np.float64]) -> float:
    """Distance travelled along (N, 2) planar positions, metres."""
    if len(xy) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def min_clearance(scene_json: str | None, t_s: NDArray[np.float64],
                  xy: NDArray[np.float64]) -> float:
    """min_t surface_distance(scene, t, xy_t) - R_ROBOT over (N,) times and (N, 2) positions.

    NaN for a log without a scene attachment (robot logs have no obstacle geometry).
    """
    if scene_json is None or len(t_s) == 0:
        return float("nan")
    scene = Scene.from_json(scene_json)
    dist = np.asarray(surface_distance(scene, t_s, xy), dtype=np.float64)
    if dist.size == 0:
        return float("nan")
    return float(dist.min() - C.R_ROBOT)


def stuck_onset(t_s: NDArray[np.float64], xy: NDArray[np.float64], goal: tuple[float, float],
                *, window_s: float = STUCK_WINDOW_S,
                progress_m: float = STUCK_PROGRESS_M) -> float | None:
    """Start of the first window without progress toward the goal, or None if there is none.

    Progress is measured on the best goal distance so far, b(t) = min over s <= t of |goal -
    xy(s)|, so moving back and forth or sideways is not progress and a detour that comes back
    is not double counted. The window [t, t + window_s] made no progress when b(t) - b(t +
    window_s) < progress_m. Only windows that end inside the logged samples count (an episode
    ends on completion, so every window lies before it). t_s: (N,) s ascending; xy: (N, 2) m.
    """
    if len(t_s) < 2:
        return None
    dist = np.hypot(goal[0] - xy[:, 0], goal[1] - xy[:, 1])
    best = np.minimum.accumulate(dist)
    end = np.searchsorted(t_s, t_s + window_s - 1e-9)  # first sample at or after t + window
    start = np.flatnonzero(end < len(t_s))
    stalled = start[best[start] - best[end[start]] < progress_m]
    return float(t_s[stalled[0]]) if len(stalled) else None


def episode_metrics(episode: Episode) -> EpisodeMetrics:
    """The closed-loop numbers of one episode (see the module docstring)."""
    dur = duration_s(episode)
    inside = episode.t_s <= dur + 1e-9
    t_s, odom = episode.t_s[inside], episode.odom[inside]
    xy = odom[:, :2]
    length = path_length(xy)
    out = episode.outcome
    goal = episode.goal
    onset = None if goal is None else stuck_onset(t_s, xy, goal)
    counts = behaviour(episode.decisions)
    return EpisodeMetrics(
        method=episode.method, label=episode.label, privileged=episode.privileged,
        scene_id=episode.scene_id, stratum=episode.stratum,
        completion=_flag(out, "completed"), collision=_flag(out, "collided"),
        timeout=_flag(out, "timed_out"), fall=_flag(out, "fell"),
        stuck=float("nan") if goal is None else float(onset is not None),
        clearance_m=min_clearance(episode.scene_json, t_s, xy),
        vx_mps=body_forward_speed(t_s, odom[:, 3], duration=dur),
        path_speed_mps=length / dur if dur > 0 else 0.0,
        duration_s=dur, path_length_m=length, heading_switches=counts.heading_switches,
        braking_toggles=counts.braking_toggles, profile_toggles=counts.profile_toggles,
        braking_share=counts.braking_share,
        stuck_at_s=float("nan") if onset is None else onset, log=str(episode.path),
        seed=run_seed(episode.run_meta),
    )


def run_seed(run_meta: dict[str, Any]) -> int | None:
    """The run's simulator seed from its `frtools.run` metadata (None if absent or not an
    integer: robot logs, hand-written logs)."""
    value = run_meta.get("seed")
    return value if isinstance(value, int) and not isinstance(value, bool) else None


# --- pairing --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PairedSet:
    """Episodes of every method on the scenes all of them ran, aligned by scene."""

    methods: tuple[str, ...]
    labels: dict[str, str]
    privileged: dict[str, bool]
    scene_ids: tuple[str, ...]
    strata: NDArray[np.str_]
    """(S,) stratum of each paired scene."""
    values: dict[str, NDArray[np.float64]]
    """method -> (S, len(METRICS)) per-scene metrics in METRICS order."""
    unpaired: dict[str, list[str]]
    """method -> scene ids it ran that some other method did not (left out of paired stats)."""
    duplicates: list[Skipped]
    episodes: dict[str, dict[str, EpisodeMetrics]]
    """method -> scene id -> metrics (all episodes, paired or not)."""


def stratum_sort_key(name: str) -> tuple[int, str]:
    """Paper order of strata (static, dynamic, high-dynamic, robot), then others by name."""
    return (STRATUM_ORDER.index(name) if name in STRATUM_ORDER else len(STRATUM_ORDER), name)


def pair_methods(metrics: Sequence[EpisodeMetrics]) -> PairedSet:
    """Group episodes by method and align them on the scenes every method ran.

    A second log of the same method and scene is a duplicate: kept out and reported. Raises
    EvalError if there is nothing to evaluate or no scene is shared by all methods.
    """
    if not metrics:
        raise EvalError("no evaluable episodes (every log was left out; see the reasons above)")
    by_method: dict[str, dict[str, EpisodeMetrics]] = {}
    duplicates: list[Skipped] = []
    for m in metrics:
        scenes = by_method.setdefault(m.method, {})
        if m.scene_id in scenes:
            duplicates.append(Skipped(path=Path(m.log),
                                      reason=f"{m.log}: second run of {m.method} on "
                                      f"{m.scene_id} (first: {scenes[m.scene_id].log}); left out"))
            continue
        scenes[m.scene_id] = m
    methods = tuple(sorted(by_method, key=_method_sort_key))
    common = set.intersection(*(set(s) for s in by_method.values()))
    if not common:
        raise EvalError(f"methods {', '.join(methods)} share no scene id; nothing can be paired")
    strata_of = {sid: m.stratum for scenes in by_method.values() for sid, m in scenes.items()}
    scene_ids = tuple(sorted(common, key=lambda s: (stratum_sort_key(strata_of[s]), s)))
    values = {
        method: np.array([[getattr(by_method[method][s], k) for k in METRICS] for s in scene_ids],
                         dtype=np.float64).reshape(len(scene_ids), len(METRICS))
        for method in methods
    }
    unpaired = {method: sorted(set(by_method[method]) - common) for method in methods}
    labels = {meth: next(iter(by_method[meth].values())).label for meth in methods}
    privileged = {meth: next(iter(by_method[meth].values())).privileged for meth in methods}
    return PairedSet(methods=methods, labels=labels, privileged=privileged, scene_ids=scene_ids,
                     strata=np.array([strata_of[s] for s in scene_ids]), values=values,
                     unpaired=unpaired, duplicates=duplicates, episodes=by_method)


_FORECASTER_ORDER = ("persistence", "kalman", "futureray", "oracle")


def _method_sort_key(method: str) -> tuple[int, str]:
    """Paper order: the shared-planner baselines, FutureRay, the oracle, then the rest."""
    tail = method.rsplit("-", 1)[-1]
    rank = _FORECASTER_ORDER.index(tail) if tail in _FORECASTER_ORDER else len(_FORECASTER_ORDER)
    return (rank, method)


def stratum_means(values: NDArray[np.float64], strata: NDArray[np.str_]
                  ) -> dict[str, NDArray[np.float64]]:
    """Mean of (S, M) per-scene values per stratum and over all scenes (ALL); NaN-aware."""
    out: dict[str, NDArray[np.float64]] = {}
    with np.errstate(all="ignore"):
        for name in sorted(set(strata.tolist()), key=stratum_sort_key):
            out[name] = _nanmean(values[strata == name])
        out[ALL] = _nanmean(values)
    return out


def _nanmean(block: NDArray[np.float64]) -> NDArray[np.float64]:
    count = np.isfinite(block).sum(axis=0)
    total = np.where(np.isfinite(block), block, 0.0).sum(axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def stratum_counts(values: NDArray[np.float64], strata: NDArray[np.str_], *,
                   flag: str = "completion") -> dict[str, tuple[int, int]]:
    """(episodes with the flag set, episodes that know it) per stratum and over all (ALL);
    for completion, Figure 5(b)."""
    done = values[:, METRICS.index(flag)]
    known = np.isfinite(done)

    def count(mask: NDArray[np.bool_]) -> tuple[int, int]:
        return int((done[mask & known] > 0.5).sum()), int((mask & known).sum())

    out = {name: count(strata == name)
           for name in sorted(set(strata.tolist()), key=stratum_sort_key)}
    out[ALL] = count(np.ones(len(done), dtype=bool))
    return out
