"""Each figure is written, non-empty, and plots the data it says it does."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from frtools import constants as C
from frtools.evaluate import plots


def _png(path: Path) -> bytes:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 2000
    return data


def test_heatmaps_plot_persistence_forecast_and_geometry(tmp_path: Path) -> None:
    current = np.full(C.J, 5.0)
    future = np.full((C.K, C.J), 5.0)
    future[:, C.CENTER] = np.linspace(4.0, 1.0, C.K)[:, None]
    forecast = future + 0.1
    data = plots.plot_heatmaps(tmp_path / "h.png", current=current,
                               forecasts={"kalman": forecast}, future=future, title="t")
    _png(tmp_path / "h.png")
    assert list(data["panels"]) == ["current persistence", "forecast: kalman", "later geometry"]
    np.testing.assert_array_equal(data["panels"]["current persistence"],
                                  np.full((C.K, C.J), 5.0))
    assert data["center_min"] == {"current persistence": 5.0, "forecast: kalman": 1.1,
                                  "later geometry": 1.0}


def test_stratum_completion_matrix(tmp_path: Path) -> None:
    data = plots.plot_stratum_completion(
        tmp_path / "c.png", labels=["A", "B"], strata=["static", "dynamic"],
        counts=[[(18, 20), (14, 20)], [(20, 20), (0, 0)]])
    _png(tmp_path / "c.png")
    np.testing.assert_array_equal(data["completed"], [[18, 14], [20, 0]])
    np.testing.assert_allclose(data["percent"], [[90.0, 70.0], [100.0, np.nan]])


def test_pareto_frontier_maximises_both_axes(tmp_path: Path) -> None:
    # (speed, completion): C dominates D; A, B, C are the frontier.
    x = [1.30, 1.10, 0.90, 0.80]
    y = [75.0, 80.0, 93.3, 60.0]
    np.testing.assert_array_equal(plots.pareto_frontier(np.array(x), np.array(y)), [2, 1, 0])
    data = plots.plot_completion_speed(
        tmp_path / "p.png", methods=["p", "k", "planner-futureray", "o-oracle"],
        labels=["A", "B", "C", "D"], completion_pct=y, path_speed_mps=x,
        privileged=[False, False, False, True])
    _png(tmp_path / "p.png")
    assert data["frontier"] == ["C", "B", "A"]
    assert data["points"][2] == ("C", 0.90, 93.3)
    # A privileged point never enters the frontier, even when it would dominate.
    data = plots.plot_completion_speed(
        tmp_path / "p2.png", methods=["a", "oracle"], labels=["A", "O"],
        completion_pct=[50.0, 100.0], path_speed_mps=[1.0, 2.0], privileged=[False, True])
    assert data["frontier"] == ["A"]


def test_completion_speed_with_no_known_completion_warns_nothing(tmp_path: Path) -> None:
    """Robot logs have no completion flag: every completion is NaN, and numpy stays quiet."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        data = plots.plot_completion_speed(
            tmp_path / "p.png", methods=["teleop", "planner-kalman"], labels=["T", "K"],
            completion_pct=[float("nan")] * 2, path_speed_mps=[0.4, 0.6],
            privileged=[False, False])
    _png(tmp_path / "p.png")
    assert data["frontier"] == []
    assert data["points"][1][:2] == ("K", 0.6)


def test_trajectories_over_obstacle_paths(tmp_path: Path, logs: Any) -> None:
    scene = logs.crossing_scene()
    xy = np.stack([np.linspace(0, 4, 20), np.zeros(20)], axis=1)
    panel = {"scene_id": scene.scene_id, "scene_json": scene.to_json(), "start": (0.0, 0.0),
             "goal": scene.goal, "stratum": "dynamic",
             "runs": {"planner-kalman": {"xy": xy, "t_end": 4.0, "outcome": "completed",
                                         "clearance_m": 0.2},
                      "planner-persistence": {"xy": xy[:10], "t_end": 2.0,
                                              "outcome": "collided", "clearance_m": -0.1}}}
    labels = {"planner-kalman": "Kalman rollout", "planner-persistence": "Reactive persistence"}
    data = plots.plot_trajectories(tmp_path / "t.png", scenes=[panel],
                                   methods=["planner-persistence", "planner-kalman"],
                                   labels=labels)
    _png(tmp_path / "t.png")
    got = data["scenes"][scene.scene_id]
    # Full method names in the legend and in the outcome lines, padded to line up.
    assert data["legend"] == ["Reactive persistence", "Kalman rollout"]
    assert got["notes"] == ["Reactive persistence collided   2.0 s  d=-0.10 m",
                            "Kalman rollout       completed  4.0 s  d=+0.20 m"]
    np.testing.assert_array_equal(got["runs"]["planner-kalman"], xy)
    paths = got["obstacle_paths"]
    assert paths.shape == (2, 8, 2)  # two obstacles, eight exposures over [0, 4] s
    np.testing.assert_allclose(paths[0, 0], [3.0, -3.0])  # the crossing cylinder at t = 0
    np.testing.assert_allclose(paths[0, -1], [3.0, 1.0])  # ... and at t = 4 s (1 m/s)
    np.testing.assert_allclose(paths[1, :, 0], 6.0)  # the static box stays put
