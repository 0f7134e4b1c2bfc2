"""Anchors of one log for forecast and planner replay: history, context and later labels.

The offsets follow DESIGN.md section 3: history = ticks t-4..t of `/frtools/ranges`, labels =
ticks t+1..t+10 of the geometry topic (simulation) or of the observed ranges (robot logs). A tick
is usable only if every one of those 15 ticks is present at the 20 Hz spacing (gaps and the
ends of the log are masked, never padded).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.errors import EvalError, LogError
from frtools.evaluate.episodes import episode_t0_ns
from frtools.evaluate.forecast_replay import Anchors
from frtools.features import context_features
from frtools.logs import read_log, topics
from frtools.logs.reader import LogContents, decode_odometry, decode_scans

REPLAY_TOPICS = (topics.RANGES, topics.RANGES_GT, topics.ODOM)
HISTORY_OFFSETS = np.arange(-(C.HISTORY - 1), 1)
"""(5,) tick offsets of the history, oldest first."""
FUTURE_OFFSETS = np.arange(1, C.K + 1)
"""(10,) tick offsets of the labels, step 1 first."""
GAP_TOLERANCE_NS = C.DT_NS // 4
"""A tick spacing within DT_NS +- this counts as consecutive."""


def consecutive_windows(t_ns: NDArray[np.int64], *, before: int, after: int) -> NDArray[np.bool_]:
    """(N,) True where ticks i-before .. i+after exist and are all DT_NS apart."""
    n = len(t_ns)
    ok = np.zeros(n, dtype=bool)
    if n < before + after + 1:
        return ok
    good_gap = np.abs(np.diff(t_ns) - C.DT_NS) <= GAP_TOLERANCE_NS  # (N-1,)
    bad = np.concatenate([[0], np.cumsum(~good_gap)])  # bad gaps among the first i gaps
    idx = np.arange(before, n - after)
    ok[idx] = bad[idx + after] - bad[idx - before] == 0
    return ok


def _matched(t_ref: NDArray[np.int64], t_other: NDArray[np.int64]) -> NDArray[np.int64]:
    """Index into t_other of the sample at each t_ref (within tolerance), -1 where none."""
    if len(t_other) == 0:
        return np.full(len(t_ref), -1)
    pos = np.clip(np.searchsorted(t_other, t_ref), 0, len(t_other) - 1)
    prev = np.clip(pos - 1, 0, len(t_other) - 1)
    best = np.where(np.abs(t_other[prev] - t_ref) < np.abs(t_other[pos] - t_ref), prev, pos)
    return np.where(np.abs(t_other[best] - t_ref) <= GAP_TOLERANCE_NS, best, -1)


def anchors_from_contents(contents: LogContents, *, log_name: str | None = None) -> Anchors:
    """Every replayable anchor of a log read with REPLAY_TOPICS (see the module docstring).

    Raises LogError naming the file and topic if /frtools/ranges or /odom is missing.
    """
    where = str(contents.path)
    run = contents.run_meta()
    outcome = contents.outcome() or {}
    t_r, ranges = decode_scans(contents.require(topics.RANGES, "sensor_msgs/msg/LaserScan"),
                               where=f"{where} {topics.RANGES}")
    odom_payloads = contents.require(topics.ODOM, "nav_msgs/msg/Odometry")
    if len(odom_payloads) == 0:
        raise LogError(f"{where}: topic {topics.ODOM} has no messages")
    t_o, odom = decode_odometry(odom_payloads)
    gt_payloads = contents.messages.get(topics.RANGES_GT, [])
    if gt_payloads:
        t_g, gt = decode_scans(gt_payloads, where=f"{where} {topics.RANGES_GT}")
        label_idx = _matched(t_r, t_g)
        labels, source = gt, "geometry"
    else:
        label_idx, labels, source = np.arange(len(t_r)), ranges, "observed"
    ok = consecutive_windows(t_r, before=C.HISTORY - 1, after=C.K)
    idx = np.flatnonzero(ok)
    fut_rows = label_idx[idx[:, None] + FUTURE_OFFSETS[None, :]] if len(idx) else \
        np.zeros((0, C.K), dtype=np.int64)
    has_label = (fut_rows >= 0).all(axis=1)
    # Odometry at or before the anchor: what the robot knew at that tick.
    odom_at = np.searchsorted(t_o, t_r[idx], side="right") - 1
    has_odom = odom_at >= 0
    keep = has_label & has_odom
    idx, fut_rows, odom_at = idx[keep], fut_rows[keep], odom_at[keep]
    history = ranges[idx[:, None] + HISTORY_OFFSETS[None, :]]
    state = odom[odom_at]
    context = context_features(history, vx=state[:, 3], vy=state[:, 4], yaw=state[:, 2])
    t0 = episode_t0_ns(contents, outcome, run)
    scene = contents.attachments.get(topics.SCENE_ATTACHMENT)
    return Anchors(
        log=log_name or contents.path.name, scene_id=str(run.get("scene_id", "")),
        stratum=str(run.get("stratum") or ("robot" if scene is None else "unknown")),
        label_source=source, t_ns=t_r[idx], t_s=(t_r[idx] - t0) / 1e9,
        history=np.ascontiguousarray(history, dtype=np.float32), context=context,
        future=np.ascontiguousarray(labels[fut_rows], dtype=np.float32),
        pose=state[:, :3].copy(), scene_json=None if scene is None else scene.decode(),
    )


def load_anchors(path: Path | str) -> Anchors:
    """Read one log and return its anchors (LogError / EvalError name the file)."""
    contents = read_log(path, topics_wanted=REPLAY_TOPICS)
    try:
        return anchors_from_contents(contents)
    except ValueError as err:
        raise EvalError(f"{path}: cannot decode for forecast replay ({err})") from err
