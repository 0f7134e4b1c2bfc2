"""The stuck outcome and the logged decision-behaviour counts: the rule on exact poses, then on
real base-robot episodes (a dead end the planner cannot leave, a crossing it passes) recorded
into tmp_path, and both in replay-eval's report and metrics.json."""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools.core.scene import Obstacle, Scene
from frtools.evaluate.behaviour import RISK_PROFILE_FIELD
from frtools.evaluate.episodes import load_episode
from frtools.evaluate.outcomes import (
    STUCK_PROGRESS_M,
    STUCK_WINDOW_S,
    episode_metrics,
    stuck_onset,
)
from frtools.evaluate.replay_eval import run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig
from frtools.logs import messages, read_log, topics
from frtools.logs.reader import decode
from frtools.logs.typestore import msg_class
from frtools.sim.episode import EpisodeOptions
from frtools.sim.record import record_scene

GOAL = (8.0, 0.0)


def _track(t: np.ndarray, x: np.ndarray, y: np.ndarray | None = None) -> np.ndarray:
    return np.stack([x, np.zeros_like(x) if y is None else y], axis=1)


# --- the rule on exact poses ----------------------------------------------------------------------
def test_a_robot_that_stops_for_longer_than_the_window_is_stuck_from_where_progress_ended(
) -> None:
    t = np.arange(0, 8.0, 0.02)
    x = np.where(t < 3.0, t, 3.0) + np.where(t > 6.0, t - 6.0, 0.0)  # 1 m/s, 3 s halt, 1 m/s
    onset = stuck_onset(t, _track(t, x), GOAL)
    # Windows starting after 3 - 0.2 s gain less than 0.2 m before the robot moves again.
    assert onset == pytest.approx(3.0 - STUCK_PROGRESS_M, abs=0.03)
    # A halt shorter than the window leaves every window with progress.
    x_short = np.where(t < 3.0, t, 3.0) + np.where(t > 4.5, t - 4.5, 0.0)
    assert stuck_onset(t, _track(t, x_short), GOAL) is None


def test_slow_progress_is_progress_and_slower_is_not() -> None:
    t = np.arange(0, 6.0, 0.02)
    speed = STUCK_PROGRESS_M / STUCK_WINDOW_S  # 0.1 m/s
    assert stuck_onset(t, _track(t, 1.5 * speed * t), GOAL) is None
    assert stuck_onset(t, _track(t, 0.5 * speed * t), GOAL) == pytest.approx(0.0)


def test_pacing_back_and_forth_or_sliding_sideways_is_no_progress() -> None:
    t = np.arange(0, 6.0, 0.02)
    pacing = 2.0 + 0.5 * np.sin(2.0 * t)  # the raw distance drops by 1 m now and then
    assert stuck_onset(t, _track(t, pacing), GOAL) is not None
    sideways = _track(t, np.full_like(t, 2.0), 0.3 * t)  # a brake-slide along a wall
    assert stuck_onset(t, sideways, GOAL) == pytest.approx(0.0)


def test_an_episode_shorter_than_the_window_is_never_stuck() -> None:
    t = np.arange(0, 1.9, 0.02)
    assert stuck_onset(t, _track(t, np.zeros_like(t)), GOAL) is None


def test_a_log_without_a_goal_has_no_stuck_flag(tmp_path: Path, logs: Any) -> None:
    odom = logs.odom(duration_s=4.0, vx=0.0)
    path = logs.write(tmp_path, scene_id="r-0", odom=odom, outcome=logs.outcome(t_end=4.0))
    m = episode_metrics(load_episode(path))
    assert np.isnan(m.stuck)
    assert np.isnan(m.stuck_at_s)
    assert np.isnan(m.heading_switches)  # no planner decisions: unknown, not zero
    with_goal = logs.write(tmp_path, scene_id="r-1", odom=odom, outcome=logs.outcome(t_end=4.0),
                           extra_meta={"goal": [5.0, 0.0]})
    assert episode_metrics(load_episode(with_goal)).stuck == 1.0


# --- behaviour counts from logged decisions ------------------------------------------------------
def _decision(t_ns: int, *, chosen: int, braking: bool) -> Any:
    return messages.planner_decision(
        t_ns, headings_rad=np.linspace(-0.785, 0.785, 11), clearance_m=np.ones((11, 10)),
        speed_bound_mps=np.ones(11), utility=np.zeros(11), proximity=np.zeros(11, dtype=bool),
        current_proximity=braking, chosen=chosen, braking=braking, realigning=False,
        vx=1.0, vy=0.0, wz=0.0)


def _decisions(chosen: list[int], braking: list[bool]) -> list[tuple[int, str, Any]]:
    # Written out of time order: the counts follow the stamps, not the file.
    return [(i * 50_000_000, topics.PLANNER, _decision(i * 50_000_000, chosen=c, braking=b))
            for i, (c, b) in reversed(list(enumerate(zip(chosen, braking, strict=True))))]


def test_behaviour_counts_of_known_decisions(tmp_path: Path, logs: Any) -> None:
    chosen = [5, 5, 6, 6, 5, 5, 5, 4, 4, 4]
    braking = [False, True, True, False, False, False, True, True, False, False]
    odom = logs.odom(duration_s=0.5, vx=1.0)
    path = logs.write(tmp_path, scene_id="s-0", odom=odom, outcome=logs.outcome(t_end=0.5),
                      extra_messages=_decisions(chosen, braking))
    m = episode_metrics(load_episode(path))
    assert m.heading_switches == 3.0  # 5->6, 6->5, 5->4
    assert m.braking_toggles == 4.0
    assert m.braking_share == pytest.approx(0.4)
    has_profile = RISK_PROFILE_FIELD in msg_class(
        "frtools_msgs/msg/PlannerDecision").__dataclass_fields__
    assert np.isnan(m.profile_toggles) != has_profile
    # A second method switching twice as often: the report gives the ratio to persistence.
    jitter = [5, 6, 5, 6, 6, 6, 5, 4, 5, 5]  # 6 switches
    logs.write(tmp_path, scene_id="s-0", forecaster="kalman", odom=odom,
               outcome=logs.outcome(t_end=0.5), extra_messages=_decisions(jitter, braking))
    run_replay_eval(ReplayEvalConfig(inputs=(tmp_path,), out=tmp_path / "rep",
                                     forecast_replay=False, figures=False, bootstrap=100))
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "| Reactive persistence | 3.00 | 4.00 |" in report
    row = next(r for r in report.splitlines() if r.startswith("| Kalman rollout | 6.00 | 4.00 |"))
    assert row.endswith("| 0.40 | 2.00 |")
    doc = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    means = doc["closed_loop"]["methods"]["planner-kalman"]["means"]["all"]
    assert (means["heading_switches"], means["braking_share"]) == (6.0, pytest.approx(0.4))


# --- real base-robot episodes ---------------------------------------------------------------------
def dead_end_scene() -> Scene:
    """A pocket: a wall across the route 2.5 m ahead, closed on both sides, open behind."""
    def wall(i: int, length: float, width: float, x: float, y: float) -> Obstacle:
        return Obstacle(id=i, shape="box", size=(length, width, 1.0), x0=x, y0=y, role="wall")

    return Scene(scene_id="t-deadend-0", cohort="test", split="tune", index=0,
                 family="dead_end", stratum="static", start=(0.0, 0.0, 0.0), goal=(6.0, 0.0),
                 obstacles=(wall(0, 0.2, 3.0, 2.5, 0.0), wall(1, 2.6, 0.2, 1.3, 1.4),
                            wall(2, 2.6, 0.2, 1.3, -1.4)),
                 seed=0, cruise_speed_mps=1.8)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Base-robot planner episodes: the dead end (5 s limit) and the conftest crossing."""
    from frtools.planner.controller import PlannerController

    from .conftest import crossing_scene

    out = tmp_path_factory.mktemp("stuck")
    fast = EpisodeOptions(depth=False, limit_s=5.0)
    paths = {
        "dead_end": record_scene(scene=dead_end_scene(), robot="base", options=fast, seed=0,
                                 controller=PlannerController(forecaster="persistence"),
                                 out_dir=out / "persistence"),
        "crossing": record_scene(scene=crossing_scene(scene_id="t-deadend-1"), robot="base",
                                 controller=PlannerController(forecaster="persistence"),
                                 out_dir=out / "persistence", seed=0,
                                 options=EpisodeOptions(depth=False)),
        "crossing_kalman": record_scene(
            scene=crossing_scene(scene_id="t-deadend-1"), robot="base", seed=0,
            controller=PlannerController(forecaster="kalman"), out_dir=out / "kalman",
            options=EpisodeOptions(depth=False, limit_s=6.0)),
    }
    return paths


def test_the_planner_pinned_in_a_dead_end_is_stuck_and_times_out(recorded: dict[str, Path]
                                                                  ) -> None:
    episode = load_episode(recorded["dead_end"])
    m = episode_metrics(episode)
    assert (m.completion, m.timeout, m.stuck) == (0.0, 1.0, 1.0)
    # It drove up to the wall first, then stalled there.
    assert 1.0 < m.stuck_at_s < 3.0
    dist = np.hypot(6.0 - episode.odom[:, 0], 0.0 - episode.odom[:, 1])
    start = np.searchsorted(episode.t_s, m.stuck_at_s)
    end = np.searchsorted(episode.t_s, m.stuck_at_s + STUCK_WINDOW_S)
    assert dist[0] - dist[start] > 1.0
    assert dist[:start + 1].min() - dist[:end + 1].min() < STUCK_PROGRESS_M
    assert m.braking_share > 0.3  # what pinned it: the brake at the wall


def test_a_crossing_passed_in_stride_is_not_stuck(recorded: dict[str, Path]) -> None:
    m = episode_metrics(load_episode(recorded["crossing"]))
    assert (m.completion, m.stuck) == (1.0, 0.0)
    assert np.isnan(m.stuck_at_s)


def test_behaviour_counts_of_a_recorded_episode_match_its_decisions(recorded: dict[str, Path]
                                                                    ) -> None:
    path = recorded["crossing_kalman"]
    contents = read_log(path, topics_wanted=[topics.PLANNER])
    msgs = [decode(data, "frtools_msgs/msg/PlannerDecision")
            for _, data in sorted(contents.messages[topics.PLANNER], key=lambda p: p[0])]
    chosen = [msg.chosen for msg in msgs]
    braking = [msg.braking for msg in msgs]
    m = episode_metrics(load_episode(path))
    assert m.heading_switches == sum(a != b for a, b in itertools.pairwise(chosen))
    assert m.braking_toggles == sum(a != b for a, b in itertools.pairwise(braking))
    assert m.braking_share == pytest.approx(sum(braking) / len(braking))
    assert m.heading_switches > 10  # the Kalman rollout's jitter, the point 5


def test_report_and_metrics_carry_stuck_and_behaviour(recorded: dict[str, Path],
                                                      tmp_path: Path) -> None:
    logs_dir = recorded["dead_end"].parents[1]
    run_replay_eval(ReplayEvalConfig(inputs=(logs_dir,), out=tmp_path / "rep",
                                     forecast_replay=False, figures=False, bootstrap=200))
    doc = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    methods = doc["closed_loop"]["methods"]
    persistence = methods["planner-persistence"]
    # Paired scenes: only the crossing (the dead end is persistence's alone).
    assert doc["closed_loop"]["paired_scenes"] == 1
    assert persistence["flag_counts"]["stuck"]["all"] == [0, 1]
    kalman = methods["planner-kalman"]
    assert kalman["means"]["all"]["heading_switches"] == episode_metrics(
        load_episode(recorded["crossing_kalman"])).heading_switches
    assert doc["closed_loop"]["stuck_rule"] == {"window_s": STUCK_WINDOW_S,
                                                "min_progress_m": STUCK_PROGRESS_M}
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "| stuck (%) |" in report
    assert "### Outcome counts per stratum" in report
    assert "| Reactive persistence | all | 1 | 1 | 0 | 0 | 0 | 0 |" in report


def test_replayed_switches_follow_the_logged_ones_where_the_replay_agrees(
        recorded: dict[str, Path]) -> None:
    from frtools.evaluate.anchors import load_anchors
    from frtools.evaluate.forecast_replay import run_forecaster
    from frtools.evaluate.planner_replay import PlannerReplay
    from frtools.planner.forecasters import as_planned, make_forecaster

    anchors = load_anchors(recorded["crossing_kalman"])
    kalman = as_planned(make_forecaster("kalman"))  # the current-pose field it planned on
    assert kalman.name == "kalman"
    ranges, risk = run_forecaster(kalman, anchors)
    replay = PlannerReplay()
    dec = replay.add(kalman, anchors, ranges, risk, goal=anchors.goal)
    logged = anchors.logged
    assert logged is not None
    agree = (dec.chosen == logged.chosen) & (logged.prev_chosen >= 0)
    assert agree.mean() > 0.8
    assert np.array_equal(dec.switched[agree], (logged.chosen != logged.prev_chosen)[agree])
    rate = replay.summary()["kalman"]["all"]["heading_switch_rate"]
    assert rate == pytest.approx(dec.switched.mean())
    assert rate > 0.1  # Kalman's jitter: about two ticks in five here
