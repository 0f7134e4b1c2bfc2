"""Collisions taken apart (frtools/evaluate/collisions.py): what was hit, whether the field saw
it, and how long before contact a way out was left, on hand-built scenes with known answers."""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from frtools.core.geometry import surface_distance
from frtools.core.scene import Obstacle, Scene, Segment
from frtools.evaluate.collisions import COLUMNS, collision_cause, summarise
from frtools.evaluate.episodes import load_episode
from frtools.evaluate.replay_eval import run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig
from frtools.logs import messages, topics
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
    """A cylinder (r = 0.3 m) coming from 3 m behind the start at 2 m/s along the route, and a
    box far ahead (in view all along, never reached)."""
    mover = Obstacle(id=2, shape="cylinder", size=(0.3, 1.0), x0=-3.0, y0=0.0, role="crossing",
                     segments=(Segment(0.0, 20.0, 2.0, 0.0),))
    far = Obstacle(id=3, shape="box", size=(1.0, 1.0, 1.0), x0=8.0, y0=0.0, role="static")
    return _scene(mover, far)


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
    contact_nan = logs.write(tmp_path, scene_id="c-4", odom=logs.odom(duration_s=2.0, vx=1.0),
                             scene_json=scene.to_json(),
                             outcome={**logs.outcome(collided=True, t_end=2.0),
                                      "first_collision_s": float("nan")})
    before_odometry = logs.write(tmp_path, scene_id="c-5", scene_json=scene.to_json(),
                                 odom=logs.odom(duration_s=2.0, vx=1.0, start=(0.0, 0.0)),
                                 outcome={**logs.outcome(collided=True, t_end=2.0),
                                          "first_collision_s": 3.5})
    for path in (clean, no_time, robot, contact_nan, before_odometry):
        assert collision_cause(load_episode(path), config=default_config()) is None


def _contact_time(scene: Scene, pose_at: Any, *, until_s: float) -> float:
    """The first 1 ms time at which the root comes within the 0.35 m footprint of a surface."""
    t = np.arange(0.0, until_s, 0.001)
    d = surface_distance(scene, t, pose_at(t)[:, :2])
    return float(t[np.flatnonzero(d < 0.35)[0]])


def _odom(t: np.ndarray, pose: np.ndarray, vx: float) -> tuple[np.ndarray, np.ndarray]:
    state = np.zeros((len(t), 6))
    state[:, :3], state[:, 3] = pose, vx
    return t, state


def test_a_run_along_minus_x_through_the_yaw_wrap_into_a_rotated_box(tmp_path: Path,
                                                                     logs: Any) -> None:
    # the robot drives along -x (yaw pi, logged as +pi and -pi on alternate samples, as a
    # heading hovering at the wrap reads) into a box turned 30 deg; every answer is computed
    # here from the geometry alone
    box = Obstacle(id=4, shape="box", size=(1.0, 1.0, 1.0), x0=-3.6, y0=0.2, yaw=math.radians(30),
                   role="static")
    scene = _scene(box)
    t = np.arange(0.0, 4.0, 0.02)
    yaw = np.where(np.arange(len(t)) % 2 == 0, math.pi - 1e-4, -math.pi + 1e-4)

    def pose_at(tt: np.ndarray) -> np.ndarray:
        return np.stack([-tt, np.zeros_like(tt), np.full_like(tt, math.pi)], axis=1)

    contact = _contact_time(scene, pose_at, until_s=4.0)
    t = t[t <= contact + 0.02]
    pose = pose_at(t)
    pose[:, 2] = yaw[:len(t)]
    path = logs.write(tmp_path, scene_id=scene.scene_id, odom=_odom(t, pose, 1.0),
                      scene_json=scene.to_json(),
                      outcome={**logs.outcome(collided=True, t_end=contact),
                               "first_collision_s": contact})
    cause = collision_cause(load_episode(path), config=default_config())
    assert cause is not None
    assert cause.obstacle_id == 4
    # the bearing of the outline's nearest point, by brute force over its edge
    corners = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5], [0.5, 0.5]])
    edge = np.concatenate([np.linspace(a, b, 2000) for a, b in itertools.pairwise(corners)])
    c, s_ = math.cos(box.yaw), math.sin(box.yaw)
    world = np.stack([box.x0 + c * edge[:, 0] - s_ * edge[:, 1],
                      box.y0 + s_ * edge[:, 0] + c * edge[:, 1]], axis=1)
    root = pose_at(np.array([contact]))[0]
    nearest = world[np.argmin(np.hypot(*(world - root[:2]).T))]
    expected = math.degrees(math.atan2(nearest[1] - root[1], nearest[0] - root[0]) - math.pi)
    expected = (expected + 180.0) % 360.0 - 180.0
    assert abs(cause.contact_bearing_deg - expected) < 0.5
    assert cause.in_view_share == 1.0  # straight ahead of a robot facing -x, not behind it
    # it drove straight at the box: only stopping (or backing, or a slide, which stops too)
    # was left at the end, at its stopping distance; nothing faster got round it
    assert "stand" in cause.escapes.split(",")
    assert "faster" not in cause.escapes
    assert 0.0 < cause.escape_lead_s < 0.3


def test_the_obstacle_hit_is_the_logged_contacts_not_the_nearest_surface(tmp_path: Path,
                                                                        logs: Any) -> None:
    # a wall alongside 0.30 m from the root (nearer than the footprint, never touched) and the
    # box ahead, which the robot hits: the contact log names the box
    wall = Obstacle(id=1, shape="box", size=(6.0, 0.2, 1.0), x0=2.0, y0=0.40, role="wall")
    box = Obstacle(id=7, shape="box", size=(1.0, 1.0, 1.0), x0=3.5, y0=-0.6, role="static")
    scene = _scene(wall, box)
    contact = 2.65  # the root 0.35 m from the box's face at x = 3.0 (it spans y -1.1 .. -0.1)
    events = [(round(contact * 1e9), topics.CONTACT,
               messages.contact_event(round(contact * 1e9), kind="obstacle", robot_body="trunk",
                                      other_body="obstacle_7", force_n=12.0))]
    outcome = {**logs.outcome(collided=True, t_end=contact), "first_collision_s": contact}
    with_contacts = logs.write(tmp_path, scene_id=scene.scene_id, name="named.mcap",
                               odom=logs.odom(duration_s=contact, vx=1.0),
                               scene_json=scene.to_json(), outcome=outcome,
                               extra_messages=events)
    without = logs.write(tmp_path, scene_id=scene.scene_id, name="unnamed.mcap",
                         odom=logs.odom(duration_s=contact, vx=1.0),
                         scene_json=scene.to_json(), outcome=outcome)
    named = collision_cause(load_episode(with_contacts), config=default_config())
    guessed = collision_cause(load_episode(without), config=default_config())
    assert named is not None
    assert guessed is not None
    assert (named.obstacle_id, named.obstacle_role) == (7, "static")
    # the box's near corner (3.0, -0.1) seen from the root at about (2.64, 0): -15.5 deg
    assert -17.0 < named.contact_bearing_deg < -14.0
    # without the contact log the nearest surface is the wall (0.30 m against 0.35 m)
    assert (guessed.obstacle_id, guessed.obstacle_role) == (1, "wall")
    # the wall 0.30 m off does not rule out standing still: it is only as near as it already was
    assert "stand" in named.escapes.split(",")
    assert named.escape_lead_s > 0.0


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


def test_a_sideways_run_facing_plus_y_into_a_box_on_its_left(tmp_path: Path,
                                                             logs: Any) -> None:
    # facing +y (yaw 90 deg) the robot slides to its left (body vy = 0.8 m/s, world -x) into a
    # box whose face is at x = -2.0: contact when the root is 0.35 m from it, x = -1.65
    box = Obstacle(id=5, shape="box", size=(1.0, 1.0, 1.0), x0=-2.5, y0=0.0, role="static")
    scene = _scene(box)
    contact = 1.65 / 0.8
    t = np.arange(0.0, contact + 0.02, 0.02)
    state = np.zeros((len(t), 6))
    state[:, 0], state[:, 2], state[:, 4] = -0.8 * t, math.pi / 2, 0.8
    path = logs.write(tmp_path, scene_id=scene.scene_id, odom=(t, state),
                      scene_json=scene.to_json(),
                      outcome={**logs.outcome(collided=True, t_end=contact),
                               "first_collision_s": contact})
    cause = collision_cause(load_episode(path), config=default_config())
    assert cause is not None
    assert abs(cause.contact_bearing_deg - 90.0) < 0.5  # on its left, outside the field
    # only its near corner enters the field's left edge rays, in the last few ticks
    assert 0.0 < cause.in_view_share < 0.5
    # stopping the 0.8 m/s slide at the 2 m/s^2 lateral rate carries the root 0.14 m on
    # (0.8 - 0.1 k per step), so every motion meets the box once it is nearer than 0.49 m:
    # the last free tick is 0.20 s before contact (the root 0.51 m from the face)
    assert math.isclose(cause.escape_lead_s, 0.20, abs_tol=1e-6)
