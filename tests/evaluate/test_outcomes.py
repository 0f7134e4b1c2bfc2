"""Closed-loop outcomes from hand-built logs: rates, speeds and pairing come out exactly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools.errors import EvalError
from frtools.evaluate.episodes import load_episode, load_episodes
from frtools.evaluate.outcomes import (
    ALL,
    METRICS,
    body_forward_speed,
    episode_metrics,
    pair_methods,
    stratum_counts,
)
from frtools.evaluate.replay_eval import run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig
from frtools.evaluate.tables import differences, resolve_reference, summarise, table1_text
from frtools.logs.files import find_logs


def _step_speed(t: np.ndarray) -> np.ndarray:
    return np.where(t < 2.0, 0.5, 1.0)


def test_speeds_and_flags_of_one_episode(tmp_path: Path, logs: Any) -> None:
    odom = logs.odom(duration_s=5.0, vx=_step_speed)
    path = logs.write(tmp_path, scene_id="s-0", odom=odom,
                      outcome=logs.outcome(completed=True, collided=True, t_end=5.0))
    m = episode_metrics(load_episode(path))
    assert (m.completion, m.collision, m.timeout, m.fall) == (1.0, 1.0, 0.0, 0.0)
    assert m.vx_mps == pytest.approx(1.0, abs=1e-12)  # only samples at t >= 2 s
    # 2 s at 0.5 m/s then 3 s at 1.0 m/s: 4 m over 5 s.
    assert m.path_length_m == pytest.approx(4.0, abs=1e-9)
    assert m.path_speed_mps == pytest.approx(0.8, abs=1e-9)
    assert m.duration_s == 5.0
    assert np.isnan(m.clearance_m)  # no scene attachment: no obstacle geometry
    assert m.method == "planner-persistence"
    assert m.label == "Reactive persistence"


def test_short_episode_averages_its_whole_speed() -> None:
    t = np.arange(0, 1.5, 0.02)
    vx = np.linspace(0.0, 1.0, len(t))
    assert body_forward_speed(t, vx, duration=1.5) == pytest.approx(vx.mean())


def _bench(tmp_path: Path, logs: Any) -> Path:
    """Two methods on four scenes (two per stratum), plus one unpaired scene."""
    spec = {
        # scene: (stratum, persistence (completed, collided, vx), futureray (...))
        "s-0": ("static", (True, False, 1.0), (True, False, 0.8)),
        "s-1": ("static", (False, True, 1.2), (True, False, 0.9)),
        "d-0": ("dynamic", (False, True, 1.4), (True, False, 1.0)),
        "d-1": ("dynamic", (True, False, 1.1), (False, False, 0.7)),
    }
    for scene, (stratum, *runs) in spec.items():
        for forecaster, (done, hit, vx) in zip(("persistence", "futureray"), runs, strict=True):
            logs.write(tmp_path, scene_id=scene, stratum=stratum, forecaster=forecaster,
                       odom=logs.odom(duration_s=4.0, vx=vx),
                       outcome=logs.outcome(completed=done, collided=hit,
                                            timed_out=not (done or hit), t_end=4.0))
    logs.write(tmp_path, scene_id="x-9", stratum="static", forecaster="futureray",
               odom=logs.odom(duration_s=4.0, vx=1.0), outcome=logs.outcome(t_end=4.0))
    return tmp_path


def test_rates_per_method_and_stratum(tmp_path: Path, logs: Any) -> None:
    episodes, skipped = load_episodes(find_logs([_bench(tmp_path, logs)],
                                                keep_superseded=True).logs)
    assert skipped == []
    paired = pair_methods([episode_metrics(e) for e in episodes])
    assert paired.methods == ("planner-persistence", "planner-futureray")
    assert paired.scene_ids == ("s-0", "s-1", "d-0", "d-1")
    assert paired.unpaired == {"planner-persistence": [], "planner-futureray": ["x-9"]}
    by = {s.method: s for s in summarise(paired)}
    p, f = by["planner-persistence"], by["planner-futureray"]
    assert p.means[ALL]["completion"] == 50.0
    assert p.means[ALL]["collision"] == 50.0
    assert f.means[ALL]["completion"] == 75.0
    assert f.means[ALL]["timeout"] == 25.0
    assert f.means["static"]["completion"] == 100.0
    assert f.means["dynamic"]["completion"] == 50.0
    assert p.means[ALL]["vx_mps"] == pytest.approx((1.0 + 1.2 + 1.4 + 1.1) / 4)
    assert f.counts == {"static": (2, 2), "dynamic": (1, 2), ALL: (3, 4)}
    counts = stratum_counts(paired.values["planner-persistence"], paired.strata)
    assert counts["dynamic"] == (1, 2)
    ref = resolve_reference(paired, "futureray")
    assert ref == "planner-futureray"
    (diff,) = differences(paired, reference=ref, draws=2000, seed=3)
    i = METRICS.index("completion")
    assert diff.result.overall.estimate[i] == pytest.approx(-25.0)
    text = table1_text(summarise(paired))
    assert "Reactive persistence" in text
    assert "FutureRay" in text


def test_log_without_outcome_is_left_out_with_its_reason(tmp_path: Path, logs: Any) -> None:
    logs.write(tmp_path, scene_id="s-0", odom=logs.odom(duration_s=1.0, vx=1.0),
               outcome=None)
    good = logs.write(tmp_path, scene_id="s-1", odom=logs.odom(duration_s=1.0, vx=1.0),
                      outcome=logs.outcome(completed=True, t_end=1.0))
    partial = tmp_path / "s-2__planner-persistence.mcap.partial"
    (tmp_path / "s-0__planner-persistence.mcap").rename(partial)
    logs.write(tmp_path, scene_id="s-0", odom=logs.odom(duration_s=1.0, vx=1.0),
               outcome=None)
    episodes, skipped = load_episodes(find_logs([tmp_path], keep_superseded=True).logs)
    assert [e.path for e in episodes] == [good]
    skip, unfinished = skipped
    assert "s-0__planner-persistence.mcap" in skip.reason
    assert "frtools.outcome" in skip.reason
    assert unfinished.path == partial
    assert "unfinished log (.partial)" in unfinished.reason


def test_duplicate_runs_are_reported_not_mixed(tmp_path: Path, logs: Any) -> None:
    for name in ("a.mcap", "b.mcap"):
        logs.write(tmp_path, scene_id="s-0", name=name,
                   odom=logs.odom(duration_s=1.0, vx=1.0), outcome=logs.outcome(t_end=1.0))
    episodes, _ = load_episodes(find_logs([tmp_path], keep_superseded=True).logs)
    paired = pair_methods([episode_metrics(e) for e in episodes])
    assert len(paired.duplicates) == 1
    assert "second run of planner-persistence on s-0" in paired.duplicates[0].reason


def test_empty_folder_and_no_shared_scene(tmp_path: Path, logs: Any) -> None:
    with pytest.raises(EvalError, match="no logs"):
        run_replay_eval(ReplayEvalConfig(inputs=(tmp_path,), out=tmp_path / "report"))
    with pytest.raises(EvalError, match="missing: no such file"):
        run_replay_eval(ReplayEvalConfig(inputs=(tmp_path, tmp_path / "missing"),
                                         out=tmp_path / "report"))
    assert not (tmp_path / "report").exists()
    logs.write(tmp_path, scene_id="a", forecaster="persistence",
               odom=logs.odom(duration_s=1.0, vx=1.0), outcome=logs.outcome(t_end=1.0))
    logs.write(tmp_path, scene_id="b", forecaster="kalman",
               odom=logs.odom(duration_s=1.0, vx=1.0), outcome=logs.outcome(t_end=1.0))
    episodes, _ = load_episodes(find_logs([tmp_path], keep_superseded=True).logs)
    with pytest.raises(EvalError, match="share no scene id"):
        pair_methods([episode_metrics(e) for e in episodes])


def test_robot_log_unknown_flags_and_bag_time(tmp_path: Path, logs: Any) -> None:
    """An imported robot log: bag timestamps, no scene, collisions and falls unknown."""
    from frtools.logs import LogWriter, messages, topics

    t0_ns = 1_700_000_000_000_000_000
    t, state = logs.odom(duration_s=4.0, vx=_step_speed)
    path = tmp_path / "bag-0__teleop.mcap"
    meta = {"scene_id": "bag-0", "stratum": "robot", "controller": "teleop", "forecaster": None,
            "time_offset_ns": t0_ns}
    with LogWriter(path, run_meta=meta) as log:
        for ti, s in zip(t, state, strict=True):
            t_ns = t0_ns + round(ti * 1e9)
            log.write(topics.ODOM, messages.odometry(t_ns, x=s[0], y=s[1], yaw=s[2], vx=s[3],
                                                     vy=s[4], wz=s[5]), t_ns)
        log.set_outcome({"completed": True, "collided": None, "fell": None, "timed_out": None,
                         "t_end": 4.0, "unknown": ["collided", "fell", "timed_out"]})
    m = episode_metrics(load_episode(path))
    assert m.method == "teleop"
    assert m.stratum == "robot"
    assert m.completion == 1.0
    assert np.isnan(m.collision)
    assert np.isnan(m.fall)
    assert np.isnan(m.timeout)
    assert m.vx_mps == pytest.approx(1.0)
    assert m.path_speed_mps == pytest.approx((2 * 0.5 + 2 * 1.0) / 4.0)
    paired = pair_methods([m])
    (summary,) = summarise(paired)
    assert summary.means[ALL]["completion"] == 100.0
    assert np.isnan(summary.means[ALL]["collision"])
    assert "n/a" in table1_text([summary])
