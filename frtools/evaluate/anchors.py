"""Anchors of one log for forecast and planner replay: history, context and later labels.

The anchors are exactly the dataset builder's (frtools.dataset.samples.extract_samples): the
history is the observed fields at t-0.20 .. t, the labels the fields at t+0.05 .. t+0.50 from
the geometry topic (simulation) or from the later observed ranges (robot logs), and an anchor
with any gap or faulty message in those windows is skipped, never padded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.dataset import anchors as A
from frtools.dataset import samples as S
from frtools.errors import EvalError, LogError
from frtools.evaluate.behaviour import decision_trace
from frtools.evaluate.episodes import episode_t0_ns, goal_of
from frtools.evaluate.forecast_replay import Anchors, LoggedDecisions
from frtools.logs import read_log, topics
from frtools.logs.contract import CHECK_TOPICS, LASER_SCAN, check_log
from frtools.logs.reader import LogContents

REPLAY_TOPICS = (*CHECK_TOPICS, topics.ODOM, topics.PLANNER, topics.CONTACT)
TOLERANCE_NS = 10_000_000
"""A message within +-10 ms of a 20 Hz target time is that tick's message (build-dataset's
default --tolerance-ms)."""


def anchors_from_contents(contents: LogContents, *, log_name: str | None = None,
                          checked: bool = False) -> Anchors:
    """Every replayable anchor of a log read with REPLAY_TOPICS and sort_messages=False.

    Raises LogError naming the file (and topic) for a log that breaks the contract check, has a
    damaged chunk, or has no /odom messages. checked: the caller has already applied
    `check_log(contents, allow_damaged=False, needs=...)` with any `needs` (replay-eval's
    closed-loop one: only /frtools/ranges' presence is left to check here).
    """
    where = str(contents.path)
    if not checked:
        check_log(contents, allow_damaged=False)
    elif topics.RANGES not in contents.channels:  # the one rule a narrower `needs` skips
        raise LogError(f"{where}: missing required topic {topics.RANGES} ({LASER_SCAN})")
    run = contents.run_meta()
    outcome = contents.outcome() or {}
    if not contents.require(topics.ODOM):  # its type was checked with the contract's rules
        raise LogError(f"{where}: topic {topics.ODOM} has no messages")
    observed = S.scan_stream(contents, topics.RANGES)
    if contents.messages.get(topics.RANGES_GT):
        labels, source = S.scan_stream(contents, topics.RANGES_GT), "geometry"
    else:
        labels, source = observed, "observed"
    odom = S.odom_stream(contents)
    samples = S.extract_samples(observed=observed, labels=labels, odom=odom,
                                label_source=source, tolerance_ns=TOLERANCE_NS)
    # Poses of the history frames (the Kalman rollout's ego motion, the oracle's origin),
    # interpolated in odometry time like the context's velocities.
    history_poses = interpolate_poses(odom, samples.t_ns[:, None]
                                      + A.offsets_ns(C.HISTORY_STEPS)[None, :])
    # The later poses the labels were measured from (the oracle's replay origins).
    future_poses = interpolate_poses(odom, samples.t_ns[:, None]
                                     + A.offsets_ns(C.FUTURE_STEPS)[None, :])
    now_idx, _ = A.match(labels, samples.t_ns, tolerance_ns=TOLERANCE_NS)
    geometry_now = np.asarray(labels.values, dtype=np.float32)[now_idx] if len(labels) else \
        np.zeros((0, C.J), np.float32)
    t0 = episode_t0_ns(contents, outcome, run)
    data = contents.attachments.get(topics.SCENE_ATTACHMENT)
    scene = None if data is None else data.decode()
    return Anchors(
        log=log_name or contents.path.name, scene_id=str(run.get("scene_id", "")),
        stratum=str(run.get("stratum") or ("robot" if scene is None else "unknown")),
        label_source=source, t_ns=samples.t_ns, t_s=(samples.t_ns - t0) / 1e9,
        history=samples.history, context=samples.context, future=samples.future,
        history_poses=history_poses, future_poses=future_poses,
        geometry_now=geometry_now.reshape(len(samples), C.J),
        goal=goal_of(run, scene), scene_json=scene,
        log_forecaster=str(run.get("forecaster") or "") or None,
        command_limits=command_limits_of(run.get("planner_command_limits")),
        min_walk_mps=min_walk_of(run.get("planner_min_walk_mps")),
        planner_config_sha256=str(run.get("planner_config_sha256") or "") or None,
        planner_values_sha256=str(run.get("planner_values_sha256") or "") or None,
        logged=logged_decisions(contents, samples.t_ns),
    )


def command_limits_of(value: Any) -> tuple[float, float, float] | None:
    """planner_command_limits of the run metadata as (vx, vy, wz), None if absent or not a
    list of three."""
    if not isinstance(value, list) or len(value) != 3:
        return None
    return (float(value[0]), float(value[1]), float(value[2]))


def min_walk_of(value: Any) -> float:
    """planner_min_walk_mps of the run metadata (0.0 if absent: logs from before it, robots
    without a walking threshold)."""
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) \
        else 0.0


def interpolate_states(t: NDArray[np.float64], values: NDArray[np.float64],
                       q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(Q, C) odometry columns (N, C), sampled at times t (N,) ascending, linearly interpolated
    at times q (Q,); column 2 is the yaw, unwrapped first (so a turn through +-pi interpolates
    the short way) and wrapped back into [-pi, pi)."""
    cols = np.asarray(values, dtype=np.float64).copy()
    cols[:, 2] = np.unwrap(cols[:, 2])
    out = np.stack([np.interp(q, t, cols[:, c]) for c in range(cols.shape[1])], axis=-1)
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


def interpolate_poses(odom: A.Stream, t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    """(..., 3) x, y, yaw of the odometry stream linearly interpolated at times t_ns (...);
    yaw is unwrapped first, so a turn through +-pi interpolates the short way."""
    flat = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    state = np.asarray(odom.values, dtype=np.float64)
    if len(state) == 0:
        return np.zeros((*np.shape(t_ns), 3))
    t = (odom.t_ns - odom.t_ns[0]).astype(np.float64)
    q = (flat - odom.t_ns[0]).astype(np.float64)
    return interpolate_states(t, state[:, :3], q).reshape(*np.shape(t_ns), 3)


def logged_decisions(contents: LogContents, anchor_t_ns: NDArray[np.int64]
                     ) -> LoggedDecisions | None:
    """The /frtools/planner decisions at each anchor tick and the tick before (None if the log
    has none, e.g. goal_seek or robot logs)."""
    trace = decision_trace(contents)
    if trace is None:
        return None
    stream = A.make_stream(topics.PLANNER, trace.t_ns, np.arange(len(trace)),
                           np.zeros(len(trace), dtype=np.int8))
    now, now_reason = A.match(stream, anchor_t_ns, tolerance_ns=TOLERANCE_NS)
    prev, prev_reason = A.match(stream, anchor_t_ns - C.DT_NS, tolerance_ns=TOLERANCE_NS)
    rows_now = stream.values[now]
    rows_prev = stream.values[prev]
    ok_prev = (prev_reason == A.OK)[:, None]
    return LoggedDecisions(
        chosen=np.where(now_reason == A.OK, trace.chosen[rows_now], -1),
        prev_chosen=np.where(prev_reason == A.OK, trace.chosen[rows_prev], -1),
        prev_command=np.where(ok_prev, trace.command[rows_prev], np.nan))


def load_anchors(path: Path | str) -> Anchors:
    """Read one log and return its anchors (LogError / EvalError name the file)."""
    contents = read_log(path, topics_wanted=REPLAY_TOPICS, sort_messages=False)
    try:
        return anchors_from_contents(contents)
    except ValueError as err:
        raise EvalError(f"{path}: cannot decode for forecast replay ({err})") from err
