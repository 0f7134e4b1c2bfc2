"""Collisions taken apart (frtools/evaluate/collisions.py): what was hit, whether the field saw
it, and how long before contact a way out was left, on hand-built scenes with known answers."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from frtools.core.scene import Obstacle, Scene, Segment
from frtools.evaluate.collisions import COLUMNS, collision_cause, summarise
from frtools.evaluate.episodes import load_episode
from frtools.evaluate.replay_eval import run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig
from frtools.planner.config import default_config


def _scene(*obstacles: Obstacle, scene_id: str = "c-0") -> Scene:
    return Scene(scene_id=scene_id, cohort="test", split="bench", index=0, family="static_sparse",
                 stratum="static", start=(0.0, 0.0, 0.0), goal=(9.0, 0.0),
                 obstacles=obstacles, seed=0, cruise_speed_mps=1.8)


def _box_ahead() -> Scene:
    """A 1 x 1 m box whose near face is at x = 3 m, across the route."""
    return _scene(Obstacle(id=7, shape="box", size=(1.0, 1.0, 1.0), x0=3.5, y0=0.0,
                           role="static"))


def _collided(logs: Any, directory: Path, scene: Scene, *, contact_s: float, vx: float = 1.0,
              forecaster: str = "persistence") -> Path:
    """A log of a robot driving along +x at vx that collided at contact_s."""
    outcome = {**logs.outcome(collided=True, t_end=contact_s), "first_collision_s": contact_s}
    return logs.write(directory, scene_id=scene.scene_id, forecaster=forecaster,
                      odom=logs.odom(duration_s=contact_s, vx=vx), scene_json=scene.to_json(),
                      outcome=outcome)


def test_driving_into_a_box_in_view_had_a_stop_until_its_stopping_distance(
        tmp_path: Path, logs: Any) -> None:
    # the root reaches the footprint's 0.35 m from the face at x = 2.65 m, t = 2.65 s
    path = _collided(logs, tmp_path, _box_ahead(), contact_s=2.65)
    cause = collision_cause(load_episode(path), config=default_config())
    assert cause is not None
    assert (cause.obstacle_id, cause.obstacle_role) == (7, "static")
    assert abs(cause.contact_bearing_deg) < 1.0
    assert cause.in_view_share == 1.0
    assert cause.last_seen_s == 0.0
    # stopping from 1 m/s at the planner's 3 m/s^2 rolls 0.14 m on (1 - 0.15 k per 50 ms step),
    # so standing still was free while the face was 0.49 m or more away: until t = 2.50 s
    assert math.isclose(cause.escape_lead_s, 0.15, abs_tol=1e-6)
    assert "stand" in cause.escapes.split(",")
    assert "back" in cause.escapes.split(",")
    assert "faster" not in cause.escapes  # nothing goes round a 1 m box from 0.5 m at speed
    assert math.isclose(cause.speed_mps, 1.0)


def _from_behind() -> Scene:
    """A cylinder (r = 0.3 m) coming from 3 m behind the start at 2 m/s along the route."""
    mover = Obstacle(id=2, shape="cylinder", size=(0.3, 1.0), x0=-3.0, y0=0.0, role="crossing",
                     segments=(Segment(0.0, 20.0, 2.0, 0.0),))
    return _scene(mover)


BEHIND_CONTACT_S = 2.35
"""A robot at 1 m/s ahead of _from_behind's mover: the gap 3 - 0.3 m closes at 1 m/s to the
0.35 m footprint."""


def test_a_mover_from_behind_was_never_in_view_and_only_speeding_up_got_away(
        tmp_path: Path, logs: Any) -> None:
    path = _collided(logs, tmp_path, _from_behind(), contact_s=BEHIND_CONTACT_S)
    cause = collision_cause(load_episode(path), config=default_config())
    assert cause is not None
    assert cause.obstacle_role == "crossing"
    assert abs(cause.contact_bearing_deg) > 179.0
    assert cause.in_view_share == 0.0
    assert math.isinf(cause.last_seen_s)
    kinds = cause.escapes.split(",")
    assert "faster" in kinds
    assert "stand" not in kinds
    assert 0.0 < cause.escape_lead_s < 1.0


def test_no_row_without_a_collision_a_contact_time_or_a_scene(tmp_path: Path,
                                                              logs: Any) -> None:
    scene = _box_ahead()
    clean = logs.write(tmp_path, scene_id="c-1", odom=logs.odom(duration_s=2.0, vx=1.0),
                       scene_json=scene.to_json(), outcome=logs.outcome(t_end=2.0,
                                                                        timed_out=True))
    no_time = logs.write(tmp_path, scene_id="c-2", odom=logs.odom(duration_s=2.0, vx=1.0),
                         scene_json=scene.to_json(),
                         outcome=logs.outcome(collided=True, t_end=2.0))
    robot = logs.write(tmp_path, scene_id="c-3", odom=logs.odom(duration_s=2.0, vx=1.0),
                       outcome={**logs.outcome(collided=True, t_end=2.0),
                                "first_collision_s": 1.5})
    for path in (clean, no_time, robot):
        assert collision_cause(load_episode(path), config=default_config()) is None


def test_replay_eval_writes_a_row_per_collision_and_counts_them_by_kind(
        tmp_path: Path, logs: Any) -> None:
    bench = tmp_path / "bench"
    box = _box_ahead()
    _collided(logs, bench, box, contact_s=2.65, forecaster="persistence")
    logs.write(bench, scene_id=box.scene_id, forecaster="kalman",
               odom=logs.odom(duration_s=2.0, vx=1.0), scene_json=box.to_json(),
               outcome=logs.outcome(completed=True, t_end=2.0))
    result = run_replay_eval(ReplayEvalConfig(inputs=(bench,), out=tmp_path / "r",
                                              forecast_replay=False, bootstrap=200,
                                              figures=False, reference="kalman"))
    assert [c.method for c in result.collisions] == ["planner-persistence"]
    with (tmp_path / "r" / "collisions.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS
    assert len(rows) == 1
    assert rows[0]["obstacle_role"] == "static"
    assert float(rows[0]["in_view_share"]) == 1.0
    doc = json.loads((tmp_path / "r" / "metrics.json").read_text())
    (summary,) = doc["collisions"]["by_method"]
    assert (summary["collisions"], summary["in_view"], summary["escape_early"],
            summary["planner"]) == (1, 1, 0, 0)  # seen, but stopping was free only 0.15 s out
    report = (tmp_path / "r" / "report.md").read_text()
    assert "### Collisions taken apart" in report
    assert summarise(result.collisions)[0].collisions == 1


def test_the_robots_own_limits_bound_the_escapes(tmp_path: Path, logs: Any) -> None:
    # the same mover, but a robot limited to 0.5 m/s forward and 0.2 m/s lateral (its
    # planner_command_limits) can neither outrun it nor step aside in time: no escape at all in
    # the look-back; at 1.0 / 0.5 m/s one is left until well over a second before contact
    scene = _from_behind()
    leads = []
    for limits in ([0.5, 0.2, 1.0], [1.0, 0.5, 1.0]):
        outcome = {**logs.outcome(collided=True, t_end=BEHIND_CONTACT_S),
                   "first_collision_s": BEHIND_CONTACT_S}
        path = logs.write(tmp_path, scene_id=scene.scene_id, name=f"limits-{limits[0]}.mcap",
                          odom=logs.odom(duration_s=BEHIND_CONTACT_S, vx=1.0),
                          scene_json=scene.to_json(), outcome=outcome,
                          extra_meta={"planner_command_limits": limits})
        cause = collision_cause(load_episode(path), config=default_config())
        assert cause is not None
        leads.append(cause)
    slow, fast = leads
    assert math.isnan(slow.escape_lead_s)
    assert slow.escapes == ""
    assert math.isnan(slow.speed_mps)
    assert fast.escape_lead_s > 1.0
    (summary,) = summarise([slow])
    assert (summary.collisions, summary.no_escape, summary.planner) == (1, 1, 0)
