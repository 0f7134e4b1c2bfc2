"""`record_scene` / `record_cohort`: every contract topic decodes with rosbags' reader at its
stated type and rate; metadata, outcome and the scene attachment; repeatable logs."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from frtools import constants as C
from frtools.core.geometry import planar_ranges
from frtools.core.scene import Scene
from frtools.logs import read_log
from frtools.logs import topics as T
from frtools.logs.reader import decode_depth_images, decode_scans
from frtools.logs.typestore import typestore
from frtools.sim.record import RecordConfig, record_cohort, record_scene
from frtools.sim.scenes import make_scene

SCENE = ("demo", "bench", 1)  # a crossing scene


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Scene]:
    scene = make_scene(*SCENE, robot="base")
    path = record_scene(scene=scene, robot="base", controller="goal_seek",
                        out_dir=tmp_path_factory.mktemp("rec"), seed=3)
    return path, scene


EXPECTED_RATES = {T.DEPTH: 20.0, T.CAMERA_INFO: 1.0, T.RANGES: 20.0, T.RANGES_GT: 20.0,
                  T.RANGES11_GT: 20.0, T.ODOM: 50.0, T.TF: 50.0, T.CMD_VEL: 20.0,
                  T.GOAL: 1.0, T.OBSTACLES: 20.0}


def test_every_contract_topic_decodes_with_rosbags_at_its_type_and_rate(recorded) -> None:
    path, _scene = recorded
    assert path.name == "demo-bench-0001__goal_seek.mcap"
    times: dict[str, list[int]] = {}
    decoded: dict[str, object] = {}
    with AnyReader([path], default_typestore=typestore()) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, t_ns, raw in reader.messages():
            decoded[conn.topic] = reader.deserialize(raw, conn.msgtype)
            times.setdefault(conn.topic, []).append(t_ns)
    for spec in T.CONTRACT:
        if spec.closed_loop_only or (spec.topic == T.CONTACT and spec.topic not in types):
            continue
        assert types[spec.topic] == spec.typename, spec.topic
    for topic, rate in EXPECTED_RATES.items():
        dt = np.diff(times[topic]) / 1e9
        np.testing.assert_allclose(dt, 1.0 / rate, atol=1e-9, err_msg=topic)
    assert len(times[T.TF_STATIC]) == 1
    assert decoded[T.DEPTH].encoding == "16UC1"
    assert (decoded[T.DEPTH].height, decoded[T.DEPTH].width) == (C.CAM_HEIGHT, C.CAM_WIDTH)
    assert len(decoded[T.RANGES].ranges) == C.J
    assert len(decoded[T.RANGES11_GT].ranges) == C.J11
    assert decoded[T.RANGES].angle_min == pytest.approx(C.BEARINGS_RAD[0])
    static = decoded[T.TF_STATIC].transforms[0]
    assert (static.header.frame_id, static.child_frame_id) == (T.FRAME_BASE, T.FRAME_CAMERA)
    odom = decoded[T.ODOM]
    assert (odom.header.frame_id, odom.child_frame_id) == (T.FRAME_WORLD, T.FRAME_BASE)
    # Header stamps equal log times (the templates patch every stamp).
    assert odom.header.stamp.sec * 1_000_000_000 + odom.header.stamp.nanosec == times[T.ODOM][-1]


def test_logged_geometry_matches_the_scene_attachment(recorded) -> None:
    path, scene = recorded
    log = read_log(path, topics_wanted=[T.RANGES_GT, T.RANGES, T.ODOM, T.DEPTH])
    assert log.truncated is False
    assert Scene.from_dict(log.scene()) == scene
    t, gt = decode_scans(log.require(T.RANGES_GT, "sensor_msgs/msg/LaserScan"))
    _, observed = decode_scans(log.messages[T.RANGES])
    from frtools.logs.reader import decode_odometry

    t_odom, state = decode_odometry(log.messages[T.ODOM])
    at = np.searchsorted(t_odom, t)
    exact = t_odom[np.minimum(at, len(t_odom) - 1)] == t
    # At frames that coincide with odometry samples (every 0.1 s), the logged field is the
    # analytic field from the logged pose: relabelling from the attachment reproduces it.
    poses = state[at[exact], :3]
    np.testing.assert_allclose(gt[exact], planar_ranges(scene, t[exact] * 1e-9, poses),
                               atol=2e-5)
    noise = observed - gt
    assert 0.005 < np.abs(noise[gt < C.R_MAX]).mean() < 0.1
    _, depth = decode_depth_images(log.messages[T.DEPTH])
    assert depth.shape == (len(t), C.CAM_HEIGHT, C.CAM_WIDTH)
    assert depth.max() <= C.DEPTH_MAX + 1e-3


def test_run_metadata_and_outcome(recorded) -> None:
    path, scene = recorded
    log = read_log(path)
    meta = log.run_meta()
    assert {k: meta[k] for k in ("schema_version", "cohort", "scene_id", "stratum", "seed",
                                 "robot", "controller", "forecaster", "ranges_source")} == {
        "schema_version": C.SCHEMA_VERSION, "cohort": "demo", "scene_id": "demo-bench-0001",
        "stratum": "dynamic", "seed": 3, "robot": "base", "controller": "goal_seek",
        "forecaster": None, "ranges_source": "geometry"}
    assert meta["goal"] == list(scene.goal)
    assert meta["start"] == list(scene.start)
    assert "model_checksum" in meta
    assert "frtools_version" in meta
    outcome = log.outcome()
    for key in ("completed", "collided", "fell", "timed_out", "t_end", "min_clearance_m",
                "path_length_m", "mean_vx_after_2s", "first_collision_s"):
        assert key in outcome
    assert outcome["t_end"] == pytest.approx(log.channels[T.ODOM].last_ns / 1e9)


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.glob("*.mcap"))}


def test_logs_are_identical_whatever_the_worker_count(tmp_path) -> None:
    base = dict(cohort="demo", split="val", robot="base", scenes=(1, 3), seed=11)
    one = record_cohort(RecordConfig(out_dir=tmp_path / "one", workers=1, **base),
                        progress=False)
    two = record_cohort(RecordConfig(out_dir=tmp_path / "two", workers=2, **base),
                        progress=False)
    assert [r.scene_id for r in one.records] == ["demo-val-0001", "demo-val-0002"]
    assert _digest(tmp_path / "one") == _digest(tmp_path / "two")
    assert len(_digest(tmp_path / "one")) == 2
    assert [r.outcome for r in one.records] == [r.outcome for r in two.records]
    assert not list((tmp_path / "one").glob("*.partial"))


class _ForecastingController:
    """Emits a forecast and a planner decision at every tick, as the planner does."""

    name = "planner"
    forecaster = "persistence"
    privileged = False
    model_checksum = "sha256:abc"

    def reset(self, *, scene, seed) -> None:
        pass

    def act(self, obs, privileged=None):
        from frtools.core.control import ControlOutput, DecisionRecord, ForecastRecord

        current = obs.history[-1]
        forecast = ForecastRecord(forecaster="persistence",
                                  ranges=np.tile(current, (C.K, 1)), risk=0.25, used=True)
        m = 11
        decision = DecisionRecord(fields=dict(
            headings_rad=np.linspace(-0.5, 0.5, m), clearance_m=np.ones((m, C.K)),
            speed_bound_mps=np.ones(m), utility=np.zeros(m), proximity=np.zeros(m, bool),
            current_proximity=False, chosen=5, braking=False, realigning=False, vx=0.5, vy=0.0,
            wz=0.0))
        return ControlOutput(command=np.array([0.5, 0.0, 0.0]), forecast=forecast,
                             decision=decision)


def test_forecast_and_planner_topics_are_logged_when_the_controller_has_them(tmp_path) -> None:
    from frtools.logs.inspect import inspect_log
    from frtools.logs.reader import decode

    scene = make_scene("demo", "val", 0)
    path = record_scene(scene=scene, robot="base", controller=_ForecastingController(),
                        out_dir=tmp_path, seed=0)
    assert path.name == "demo-val-0000__planner-persistence.mcap"
    log = read_log(path, topics_wanted=[T.FORECAST, T.PLANNER, T.RANGES])
    assert log.run_meta()["model_checksum"] == "sha256:abc"
    forecasts = log.require(T.FORECAST, "frtools_msgs/msg/RangeForecast")
    assert len(forecasts) == len(log.messages[T.RANGES])
    first = decode(forecasts[0][1], "frtools_msgs/msg/RangeForecast")
    _, observed = decode_scans(log.messages[T.RANGES][:1])
    np.testing.assert_array_equal(np.asarray(first.ranges).reshape(C.K, C.J)[3], observed[0])
    decision = decode(log.require(T.PLANNER)[0][1], "frtools_msgs/msg/PlannerDecision")
    assert decision.chosen == 5
    assert len(decision.clearance) == 11 * C.K
    assert inspect_log(path).problems == []
