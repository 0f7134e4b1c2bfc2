"""Loading the logs replay-eval works on: one `Episode` per finished run.

A method is the log's `controller[-forecaster]` (its `frtools.run` metadata), so runs of several
methods on the same scenes can share a folder and are paired by scene id. Logs that cannot be
evaluated (no outcome metadata, a `.partial` file, not an frtools log, a damaged chunk, or any
other break of frtools.logs.contract's rules, the same that inspect and build-dataset apply) are
skipped and reported, never silently mixed in.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools.errors import EvalError, LogError
from frtools.evaluate.behaviour import DecisionTrace, decision_trace
from frtools.logs import read_log, topics
from frtools.logs.contract import CHECK_TOPICS, check_log
from frtools.logs.reader import LogContents, decode, decode_odometry

CLOSED_LOOP_TOPICS = (topics.ODOM,)
"""The topics the closed-loop metrics need (the forecast replay also needs /frtools/ranges)."""
CONTACT_TYPE = "frtools_msgs/msg/ContactEvent"
"""The message type of /frtools/contact."""
PRIVILEGED_FORECASTERS = frozenset({"oracle"})
"""Forecasters that read simulator state; marked privileged in every table and plot."""

DISPLAY_NAMES = {
    "persistence": "Reactive persistence",
    "kalman": "Kalman rollout",
    "futureray": "FutureRay",
    "oracle": "Oracle (privileged)",
}
"""Paper-style names of the shared-planner forecasters (Table I)."""


def method_id(controller: str, forecaster: str | None) -> str:
    """The method key of a run: `controller[-forecaster]`, as in the log name."""
    return controller if not forecaster else f"{controller}-{forecaster}"


def display_name(method: str, *, forecaster: str | None, privileged: bool) -> str:
    """A readable label for tables and plots; privileged methods always say so."""
    name = DISPLAY_NAMES.get(forecaster or "", method)
    if privileged and "privileged" not in name:
        name = f"{name} (privileged)"
    return name


@dataclass(frozen=True)
class Episode:
    """One finished run, with what the closed-loop metrics need."""

    path: Path
    method: str
    controller: str
    forecaster: str | None
    privileged: bool
    scene_id: str
    stratum: str
    outcome: dict[str, Any]
    scene_json: str | None
    """The `scene.json` attachment (None for a robot log)."""
    t_s: NDArray[np.float64]
    """(N,) episode time of each odometry sample, seconds."""
    odom: NDArray[np.float64]
    """(N, 6) x, y, yaw (world) and vx, vy, wz (body) per odometry sample."""
    run_meta: dict[str, Any] = field(default_factory=dict)
    decisions: DecisionTrace | None = None
    """The logged /frtools/planner decisions (None for a log without them)."""
    obstacle_contacts: tuple[tuple[float, str], ...] = ()
    """(episode time s, other body) of each logged /frtools/contact with an obstacle, in time
    order (empty for a log without them, or read without that topic)."""

    @property
    def goal(self) -> tuple[float, float] | None:
        """The planar goal (run metadata, else the scene); None for a log without one."""
        return goal_of(self.run_meta, self.scene_json)

    @property
    def label(self) -> str:
        """Display name of the method."""
        return display_name(self.method, forecaster=self.forecaster, privileged=self.privileged)


@dataclass(frozen=True)
class Skipped:
    """A log left out, and why (reported in report.md and metrics.json)."""

    path: Path
    reason: str


def goal_of(run_meta: dict[str, Any], scene_json: str | None) -> tuple[float, float] | None:
    """The planar goal from `frtools.run` (or the scene); None for a log without one."""
    goal = run_meta.get("goal")
    if goal is None and scene_json is not None:
        goal = json.loads(scene_json).get("goal")
    if goal is None:
        return None
    try:
        return float(goal[0]), float(goal[1])
    except (TypeError, ValueError, IndexError, KeyError):
        return None


def episode_t0_ns(contents: LogContents, outcome: dict[str, Any],
                  run_meta: dict[str, Any]) -> int:
    """Log time of episode time 0.

    An explicit `t0_ns` (outcome or run metadata) wins; a simulation log (it has the scene
    attachment) is stamped in episode time from 0, which the scene's obstacle trajectories are
    parameterised by; any other log (robot logs) starts at its first message, whatever clock
    its times are in. An imported log's `time_offset_ns` is not a log time: it is the bag time
    of the log's time 0 (the importer has already subtracted it), so it is never subtracted
    again here.
    """
    for source in (outcome, run_meta):
        if source.get("t0_ns") is not None:
            return int(source["t0_ns"])
    if topics.SCENE_ATTACHMENT in contents.attachments:
        return 0
    return contents.first_ns


def _odometry(contents: LogContents) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    payloads = contents.require(topics.ODOM, "nav_msgs/msg/Odometry")
    if not payloads:
        raise LogError(f"{contents.path}: topic {topics.ODOM} has no messages")
    t_ns, state = decode_odometry(payloads)
    order = np.argsort(t_ns, kind="stable")  # payloads may come in file order
    return t_ns[order], state[order]


def episode_from_contents(contents: LogContents, *, checked: bool = False) -> Episode:
    """An Episode from a log read with at least the /odom and CHECK_TOPICS payloads (and the
    /frtools/planner ones for the decision-behaviour counts).

    Raises LogError (naming the file) for a log that breaks the contract check or has a damaged
    chunk, EvalError (naming the file and field) for one without outcome metadata or without
    the run fields that methods are grouped by. checked: the caller has already applied
    `check_log(contents, allow_damaged=False, needs=CLOSED_LOOP_TOPICS)` (replay-eval checks
    each log once for all its parts), so it is not run again.
    """
    path = contents.path
    if not checked:
        check_log(contents, allow_damaged=False, needs=CLOSED_LOOP_TOPICS)
    run_meta = contents.run_meta()
    outcome = contents.outcome()
    if outcome is None:
        raise EvalError(f"{path}: no '{topics.META_OUTCOME}' metadata (the run did not finish); "
                        "left out")
    for key in ("controller", "scene_id"):
        if not run_meta.get(key):
            raise EvalError(f"{path}: '{topics.META_RUN}' metadata has no '{key}'")
    controller = str(run_meta["controller"])
    forecaster = run_meta.get("forecaster") or None
    forecaster = None if forecaster is None else str(forecaster)
    privileged = bool(run_meta.get("privileged", False)) or forecaster in PRIVILEGED_FORECASTERS
    t_ns, odom = _odometry(contents)
    t0 = episode_t0_ns(contents, outcome, run_meta)
    data = contents.attachments.get(topics.SCENE_ATTACHMENT)
    return Episode(
        path=path, method=method_id(controller, forecaster), controller=controller,
        forecaster=forecaster, privileged=privileged, scene_id=str(run_meta["scene_id"]),
        stratum=str(run_meta.get("stratum") or "unknown"), outcome=outcome,
        scene_json=None if data is None else data.decode(), t_s=(t_ns - t0) / 1e9, odom=odom,
        run_meta=run_meta, decisions=decision_trace(contents),
        obstacle_contacts=_obstacle_contacts(contents, t0),
    )


def _obstacle_contacts(contents: LogContents, t0_ns: int) -> tuple[tuple[float, str], ...]:
    """The logged contacts with obstacles as (episode time s, other body), in time order."""
    out = []
    for t_ns, data in contents.messages.get(topics.CONTACT, []):
        try:
            msg = decode(data, CONTACT_TYPE)
        except LogError as err:
            raise LogError(f"{contents.path}: topic {topics.CONTACT}: {err}") from err
        if msg.kind == "obstacle":
            out.append(((t_ns - t0_ns) / 1e9, str(msg.other_body)))
    return tuple(sorted(out))


def load_episode(path: Path | str) -> Episode:
    """Read one log's odometry, metadata and scene (see `episode_from_contents`)."""
    path = Path(path)
    if path.name.endswith(".partial"):
        raise EvalError(f"{path}: an unfinished log (.partial); left out")
    contents = read_log(path, topics_wanted=[topics.ODOM, topics.PLANNER, topics.CONTACT,
                                             *CHECK_TOPICS])
    return episode_from_contents(contents)


def load_episodes(paths: Iterable[Path]) -> tuple[list[Episode], list[Skipped]]:
    """Load every log that can be evaluated; the others come back as Skipped with the reason."""
    episodes: list[Episode] = []
    skipped: list[Skipped] = []
    for path in paths:
        try:
            episodes.append(load_episode(path))
        except (EvalError, LogError) as err:
            skipped.append(Skipped(path=path, reason=str(err)))
    return episodes, skipped
