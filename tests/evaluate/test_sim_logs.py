"""replay-eval on logs the simulator recorder wrote (the `base` robot, geometry ranges)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from frtools import constants as C
from frtools.core.geometry import planar_ranges
from frtools.core.scene import Scene
from frtools.evaluate.anchors import load_anchors
from frtools.evaluate.episodes import load_episode
from frtools.evaluate.outcomes import episode_metrics
from frtools.evaluate.replay_eval import planner_match, run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig
from frtools.logs.files import find_logs
from frtools.sim.episode import EpisodeOptions
from frtools.sim.record import record_scene
from frtools.sim.scenes import make_scene

CROSSING = 1
"""demo bench index of an ordinary dynamic crossing."""


@pytest.fixture(scope="module")
def sim_bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from frtools.planner.controller import PlannerController

    out = tmp_path_factory.mktemp("sim-bench")
    for index in (CROSSING, 4):
        scene = make_scene("demo", "bench", index)
        for controller in ("goal_seek", PlannerController(forecaster="persistence")):
            record_scene(scene=scene, robot="base", controller=controller, out_dir=out, seed=0,
                         options=EpisodeOptions(depth=False))
    return out


def test_outcomes_from_poses_match_the_recorders_numbers(sim_bench: Path) -> None:
    for path in find_logs(sim_bench).logs:
        episode = load_episode(path)
        m = episode_metrics(episode)
        o = episode.outcome
        assert m.clearance_m == pytest.approx(o["min_clearance_m"], abs=1e-9), path.name
        assert m.vx_mps == pytest.approx(o["mean_vx_after_2s"], abs=1e-9), path.name
        assert m.path_speed_mps == pytest.approx(o["path_speed_mps"], abs=1e-9), path.name
        assert (m.completion, m.collision) == (float(o["completed"]), float(o["collided"]))


def test_labels_are_the_geometry_at_later_logged_poses(sim_bench: Path) -> None:
    path = next(p for p in find_logs(sim_bench).logs if "planner-persistence" in p.name
                and f"{CROSSING:04d}" in p.name)
    anchors = load_anchors(path)
    assert anchors.label_source == "geometry"
    assert len(anchors) > 100
    assert anchors.scene_json is not None
    scene = Scene.from_json(anchors.scene_json)
    # Anchor i's step k is anchor (i + k)'s current geometry: recompute it from the later pose.
    i, k = 20, 6
    later = np.flatnonzero(anchors.t_ns == anchors.t_ns[i] + k * C.DT_NS)[0]
    expected = planar_ranges(scene, anchors.t_s[later], anchors.pose[later][None])[0]
    np.testing.assert_allclose(anchors.future[i, k - 1], expected, atol=2e-3)


def test_full_report_on_recorded_logs(sim_bench: Path, tmp_path: Path) -> None:
    result = run_replay_eval(ReplayEvalConfig(
        inputs=(sim_bench,), out=tmp_path / "r", forecasters=("persistence", "oracle"),
        reference="persistence", bootstrap=1000))
    assert [s.method for s in result.summaries] == ["planner-persistence", "goal_seek"]
    assert result.paired is not None
    assert len(result.paired.scene_ids) == 2
    assert result.forecasts is not None
    persistence = result.forecasts.metrics["persistence"]["dynamic"]
    assert persistence["mae_all_m"] > 0.1  # a crossing: the current field is not the future
    assert result.skipped == []
    report = (tmp_path / "r" / "report.md").read_text()
    assert "## Planner replay" in report
    assert "![trajectories](fig4_trajectories.png)" in report


def test_planner_replay_reproduces_the_logged_decisions(sim_bench: Path) -> None:
    from frtools.evaluate.forecast_replay import run_forecaster
    from frtools.evaluate.planner_replay import replay_decisions
    from frtools.planner.forecasters import make_forecaster

    for path in find_logs(sim_bench).logs:
        anchors = load_anchors(path)
        if anchors.log_forecaster is None:
            assert anchors.logged is None  # goal_seek logs no planner decisions
            continue
        fc = make_forecaster(anchors.log_forecaster)
        ranges, risk = run_forecaster(fc, anchors)
        dec = replay_decisions(anchors, ranges, risk, risk_threshold=fc.risk_threshold,
                               goal=anchors.goal, forecaster_name=fc.name)
        assert anchors.logged is not None
        assert (anchors.logged.chosen >= 0).all()
        np.testing.assert_array_equal(dec.chosen, anchors.logged.chosen, err_msg=path.name)
        assert dec.agreement == 1.0


def test_planner_replay_of_an_oracle_run_uses_what_the_oracle_knew_online(tmp_path: Path
                                                                          ) -> None:
    # In closed loop the oracle casts from the current pose; the planner replay must do the
    # same to reproduce its decisions (the open-loop figures use the later poses instead).
    from frtools.evaluate.forecast_replay import run_forecaster
    from frtools.evaluate.planner_replay import replay_decisions
    from frtools.planner.controller import PlannerController
    from frtools.planner.forecasters import make_forecaster

    path = record_scene(scene=make_scene("demo", "bench", CROSSING), robot="base",
                        controller=PlannerController(forecaster="oracle"), out_dir=tmp_path,
                        seed=0, options=EpisodeOptions(depth=False))
    anchors = load_anchors(path)
    fc = make_forecaster("oracle")
    ranges, risk = run_forecaster(fc, anchors, online=True)
    dec = replay_decisions(anchors, ranges, risk, risk_threshold=fc.risk_threshold,
                           goal=anchors.goal, forecaster_name=fc.name)
    assert anchors.logged is not None
    np.testing.assert_array_equal(dec.chosen, anchors.logged.chosen)
    offline, _ = run_forecaster(fc, anchors)
    # the later-pose labels, up to grazing rays at obstacle edges (MuJoCo vs analytic geometry)
    assert np.abs(offline - anchors.future).mean() < 5e-3


def test_a_go1_run_is_replayed_above_the_robots_walking_speed(tmp_path: Path) -> None:
    # the planner plans go1's slides at its walking speed; replay must use the same threshold
    # (the run metadata's planner_min_walk_mps) to decide the same way
    from frtools.evaluate.forecast_replay import run_forecaster
    from frtools.evaluate.planner_replay import replay_decisions
    from frtools.planner.controller import PlannerController
    from frtools.planner.forecasters import make_forecaster
    from frtools.sim.go1 import MIN_WALK_MPS

    path = record_scene(scene=make_scene("demo", "bench", CROSSING), robot="go1",
                        controller=PlannerController(forecaster="persistence"),
                        out_dir=tmp_path, seed=0, options=EpisodeOptions(depth=False))
    anchors = load_anchors(path)
    assert anchors.min_walk_mps == MIN_WALK_MPS
    fc = make_forecaster("persistence")
    ranges, risk = run_forecaster(fc, anchors)
    dec = replay_decisions(anchors, ranges, risk, risk_threshold=fc.risk_threshold,
                           goal=anchors.goal, forecaster_name=fc.name)
    assert anchors.logged is not None
    np.testing.assert_array_equal(dec.chosen, anchors.logged.chosen)
    # each replayed planar command is the one the next tick logged as its previous command
    # (the yaw rate follows the goal bearing, which replay takes from interpolated odometry)
    next_tick = np.diff(anchors.t_ns) == round(C.DT * 1e9)
    assert next_tick.mean() > 0.9
    np.testing.assert_allclose(dec.command[:-1, :2][next_tick],
                               anchors.logged.prev_command[1:, :2][next_tick], atol=1e-6)


def test_planner_replay_rebuilds_the_memory_of_what_left_the_field(tmp_path: Path) -> None:
    # with the memory on ([memory] horizon_s > 0) a decision depends on every earlier tick's
    # field; replay rebuilds the memory from the log's ticks and decides the same way
    import dataclasses

    from frtools.evaluate.forecast_replay import run_forecaster
    from frtools.evaluate.planner_replay import replay_decisions
    from frtools.planner.config import default_config
    from frtools.planner.controller import PlannerController
    from frtools.planner.forecasters import make_forecaster

    off = default_config()
    on = dataclasses.replace(off, memory=dataclasses.replace(off.memory, horizon_s=1.5))
    path = record_scene(scene=make_scene("demo", "bench", 0), robot="base",
                        controller=PlannerController(forecaster="persistence", config=on),
                        out_dir=tmp_path, seed=0, options=EpisodeOptions(depth=False))
    anchors = load_anchors(path)
    fc = make_forecaster("persistence")
    ranges, risk = run_forecaster(fc, anchors)
    kwargs = dict(risk_threshold=fc.risk_threshold, goal=anchors.goal, forecaster_name=fc.name)
    dec = replay_decisions(anchors, ranges, risk, planner_config=on,
                           **kwargs)  # type: ignore[arg-type]
    assert anchors.logged is not None
    np.testing.assert_array_equal(dec.chosen, anchors.logged.chosen)
    # without the memory some tick decides otherwise: the memory is what reproduced them
    blind = replay_decisions(anchors, ranges, risk, planner_config=off,
                             **kwargs)  # type: ignore[arg-type]
    assert (blind.chosen != anchors.logged.chosen).sum() >= 5


def test_replay_eval_notes_logs_recorded_with_another_planner_file(tmp_path: Path) -> None:
    # planner replay decides with pipelines/planner.toml; a run recorded with another planner
    # file gets a note saying so instead of a silently lower agreement
    import shutil

    from frtools.planner.config import DEFAULT_PATH, load_planner_config
    from frtools.planner.controller import PlannerController

    other = tmp_path / "planner.toml"
    shutil.copy(DEFAULT_PATH, other)
    other.write_text(other.read_text().replace("w_switch = 0.2", "w_switch = 0.3"))
    # the shipped values with other comments and layout: the same planner
    reworded = tmp_path / "reworded.toml"
    reworded.write_text("# a copy\n" + DEFAULT_PATH.read_text().replace(
        "w_switch = 0.2", "w_switch   =   0.2   # reworded"))
    scene = make_scene("demo", "bench", CROSSING)
    for name, config in (("shipped", None), ("other", load_planner_config(other)),
                         ("reworded", load_planner_config(reworded))):
        record_scene(scene=scene, robot="base",
                     controller=PlannerController(forecaster="persistence", config=config),
                     out_dir=tmp_path / name, seed=0, options=EpisodeOptions(depth=False))
    notes = {}
    for name in ("shipped", "other", "reworded"):
        result = run_replay_eval(ReplayEvalConfig(
            inputs=(tmp_path / name,), out=tmp_path / f"r-{name}", forecasters=("persistence",),
            reference="", bootstrap=100, figures=False))
        notes[name] = [n for n in result.notes if "planner.toml" in n]
    assert notes["shipped"] == []
    assert notes["reworded"] == []
    assert len(notes["other"]) == 1
    assert notes["other"][0].startswith("1 planner logs (e.g. demo-bench-0001")
    assert "other planner values" in notes["other"][0]
    # a log from before planner_values_sha256 is compared by its planner file's bytes, which a
    # comment edit changes: "unknown" (its own note), not "other"
    logs = {name: load_anchors(next((tmp_path / name).rglob("*.mcap")))
            for name in ("shipped", "other", "reworded")}
    assert planner_match(logs["shipped"]) == "same"
    assert planner_match(logs["reworded"]) == "same"
    assert planner_match(logs["other"]) == "other"
    before = {name: dataclasses.replace(a, planner_values_sha256=None) for name, a in logs.items()}
    assert planner_match(before["shipped"]) == "same"  # the shipped file's own bytes
    assert planner_match(before["reworded"]) == "unknown"
