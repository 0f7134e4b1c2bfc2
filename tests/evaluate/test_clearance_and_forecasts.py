"""Clearance from the scene attachment, and open-loop forecast replay on simulated logs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools import constants as C
from frtools.evaluate.anchors import load_anchors
from frtools.evaluate.episodes import load_episode
from frtools.evaluate.forecast_replay import replay_forecasts, run_forecaster
from frtools.evaluate.outcomes import episode_metrics
from frtools.planner.forecasters import make_forecaster
from frtools.train.metrics import auroc, forecast_metrics


def test_clearance_is_closest_surface_distance_minus_footprint(tmp_path: Path,
                                                                 logs: Any) -> None:
    scene = logs.crossing_scene()
    # Standing at (3, -1.5): the cylinder comes from y = -3 at 1 m/s, passes at t = 1.5 s.
    # Closest approach: centre on the robot, surface distance 0 -> clearance -0.35. Stop at
    # t = 1.0 s instead: centre at y = -2, 0.5 m away, surface 0.2 m -> clearance -0.15 m.
    t, state = logs.odom(duration_s=1.0, vx=0.0, start=(3.0, -1.5))
    path = logs.write(tmp_path, scene_id=scene.scene_id, stratum="dynamic", odom=(t, state),
                      scene_json=scene.to_json(), outcome=logs.outcome(collided=True, t_end=1.0))
    m = episode_metrics(load_episode(path))
    assert m.clearance_m == pytest.approx(0.5 - 0.3 - C.R_ROBOT, abs=1e-9)
    assert m.collision == 1.0
    assert m.path_speed_mps == 0.0


def _static_robot_log(tmp_path: Path, logs: Any, *, at: tuple[float, float]) -> Path:
    """A 6 s log of a robot standing at `at` facing +x while the cylinder crosses in front."""
    scene = logs.crossing_scene()

    def pose(t: np.ndarray) -> np.ndarray:
        return np.stack([np.full_like(t, at[0]), np.full_like(t, at[1]), np.zeros_like(t)], axis=1)

    fields = logs.geometry_fields(scene, duration_s=6.0, pose_at=pose)
    return logs.write(tmp_path, scene_id=scene.scene_id, stratum="dynamic",
                      odom=logs.odom(duration_s=6.0, vx=0.0, start=at), ranges=fields,
                      ranges_gt=fields, scene_json=scene.to_json(),
                      outcome=logs.outcome(timed_out=True, t_end=6.0))


def test_the_oracle_replays_the_later_pose_labels_of_a_moving_robot(tmp_path: Path,
                                                                  logs: Any) -> None:
    # The robot drives at 0.8 m/s while the cylinder crosses: the labels are measured from the
    # later poses, and the oracle's replay casts from exactly those (Privileged.future_poses).
    scene = logs.crossing_scene()
    vx, start = 0.8, (0.0, 0.0)

    def pose(t: np.ndarray) -> np.ndarray:
        return np.stack([start[0] + vx * t, np.full_like(t, start[1]), np.zeros_like(t)], axis=1)

    fields = logs.geometry_fields(scene, duration_s=4.0, pose_at=pose)
    path = logs.write(tmp_path, scene_id=scene.scene_id, stratum="dynamic",
                      odom=logs.odom(duration_s=4.0, vx=vx, start=start), ranges=fields,
                      ranges_gt=fields, scene_json=scene.to_json(),
                      outcome=logs.outcome(timed_out=True, t_end=4.0))
    anchors = load_anchors(path)
    np.testing.assert_allclose(anchors.future_poses[:, :, 0],
                               anchors.pose[:, :1] + vx * C.DT * np.arange(1, C.K + 1), atol=1e-6)
    replay = replay_forecasts([anchors], [make_forecaster("persistence"),
                                          make_forecaster("oracle")])
    assert replay.metrics["oracle"]["all"]["mae_all_m"] < 1e-4
    assert replay.metrics["persistence"]["all"]["mae_all_m"] > 0.05


def test_oracle_is_near_zero_and_persistence_is_not_on_a_crossing(tmp_path: Path,
                                                                   logs: Any) -> None:
    anchors = load_anchors(_static_robot_log(tmp_path, logs, at=(1.0, 0.0)))
    # 121 ticks; an anchor needs 4 before and 10 after.
    assert len(anchors) == 121 - 4 - 10
    assert anchors.label_source == "geometry"
    np.testing.assert_allclose(anchors.pose[0], [1.0, 0.0, 0.0])
    fcs = [make_forecaster(n) for n in ("persistence", "kalman", "oracle")]
    replay = replay_forecasts([anchors], fcs)
    oracle = replay.metrics["oracle"]["all"]
    persistence = replay.metrics["persistence"]["all"]
    assert oracle["mae_all_m"] < 1e-4
    assert oracle["mae_center_min_m"] < 1e-4
    assert oracle["trigger_sensitivity"] in (1.0,) or np.isnan(oracle["trigger_sensitivity"])
    assert persistence["mae_all_m"] > 0.02
    assert persistence["mae_center_min_m"] > 0.05
    assert replay.privileged == {"persistence": False, "kalman": False, "oracle": True}
    assert replay.ticks == 3 * len(anchors)
    assert set(replay.metrics["kalman"]) == {"all", "dynamic", "source:geometry"}


def test_robot_log_labels_come_from_later_observations(tmp_path: Path, logs: Any) -> None:
    scene = logs.crossing_scene()
    fields = logs.geometry_fields(scene, duration_s=3.0, pose_at=lambda t: np.zeros((len(t), 3)))
    path = logs.write(tmp_path, scene_id="robot-0", stratum="robot", ranges=fields,
                      odom=logs.odom(duration_s=3.0, vx=0.0), outcome=logs.outcome(t_end=3.0))
    anchors = load_anchors(path)
    assert anchors.label_source == "observed"
    np.testing.assert_array_equal(anchors.future[0], fields[5:15])
    replay = replay_forecasts([anchors], [make_forecaster("persistence"),
                                          make_forecaster("oracle")])
    assert "oracle" not in replay.metrics or not replay.metrics["oracle"]  # no scene: skipped
    assert replay.metrics["persistence"]["source:observed"]["n"] == len(anchors)


def test_forecast_metric_definitions() -> None:
    future = np.full((2, C.K, C.J), 6.0)
    future[0, :, 45] = 0.5  # trigger and encounter in sample 0
    forecast = future.copy()
    forecast[0, :, 45] = 1.0  # over-estimates the near entries by 0.5 m
    forecast[1] += 0.0
    m = forecast_metrics(forecast, np.array([0.9, 0.1]), future, risk_threshold=0.5)
    assert m["mae_all_m"] == pytest.approx(0.5 * C.K / (2 * C.K * C.J))
    assert m["mae_first3_m"] == pytest.approx(0.5 * 3 / (2 * 3 * C.J))
    assert m["mae_center_min_m"] == pytest.approx(0.25)
    assert m["overestimation_rate_1p2"] == 1.0
    # 1.0 m center minimum: no center trigger (< 0.8) and overall 1.0 > 0.538: missed.
    assert (m["trigger_sensitivity"], m["trigger_specificity"]) == (0.0, 1.0)
    assert (m["risk_sensitivity"], m["risk_specificity"], m["risk_auroc"]) == (1.0, 1.0, 1.0)
    assert auroc(np.array([0.1, 0.1, 0.2]), np.array([False, True, True])) == pytest.approx(0.75)
    assert np.isnan(auroc(np.array([0.1]), np.array([True])))


def test_planner_replay_lead_times_on_a_crossing(tmp_path: Path, logs: Any) -> None:
    from frtools.evaluate.planner_replay import PlannerReplay, actual_proximity

    # Standing at (2.2, 0): the cylinder crosses x = 3 at 1 m/s, in the forward corridor
    # (|y| <= 0.47 + 0.3 m) for about 1.5 s around t = 3 s.
    anchors = load_anchors(_static_robot_log(tmp_path, logs, at=(2.2, 0.0)))
    actual = actual_proximity(anchors.geometry_now)
    assert actual.any()
    assert not actual.all()
    replay = PlannerReplay()
    for name in ("persistence", "oracle"):
        fc = make_forecaster(name)
        ranges, risk = run_forecaster(fc, anchors)
        dec = replay.add(fc, anchors, ranges, risk, goal=(8.0, 0.0))
        np.testing.assert_array_equal(dec.actual, actual)
    summary = replay.summary()
    p, o = summary["persistence"]["all"], summary["oracle"]["all"]
    assert p["events"] == o["events"] == 1
    # Persistence sees proximity only once it is there; the oracle's forecast warns earlier.
    assert p["mean_lead_s"] == pytest.approx(0.0)
    assert o["mean_lead_s"] >= 0.1
    assert summary["oracle"]["dynamic"]["events"] == 1
