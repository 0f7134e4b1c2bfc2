"""Importing synthetic bags of every format: ranges, body-frame velocities, metadata, topics."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools import constants as C
from frtools.logs import read_log, topics
from frtools.logs.reader import decode, decode_depth_images, decode_odometry, decode_scans
from frtools.robot.importer import ImportConfig, import_bags
from frtools.robot.motion import nearest


def _import(tmp_path: Path, bag: Path, map_text: str, synth: Any, **kw: Any) -> Any:
    m = synth.write_map(tmp_path / "map.toml", map_text)
    return import_bags(ImportConfig(bags=(bag,), map_path=m, out_dir=tmp_path / "runs", **kw))


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_depth_bag_gives_wall_ranges_and_body_velocities(tmp_path: Path, synth: Any,
                                                         fmt: str) -> None:
    run = synth.WallRun()
    bag = synth.wall_depth_bag(tmp_path / "wall_run", fmt, run)
    summary = _import(tmp_path, bag, synth.DEPTH_MAP.format(twist="child"), synth)
    [entry] = summary.logs
    assert entry["log"] == "wall_run__robot.mcap"
    log = read_log(tmp_path / "runs" / entry["log"], topics_wanted=None)
    assert not log.truncated
    assert topics.RANGES_GT not in log.channels
    # 3 s at 20 Hz from t = 0: 61 frames, none skipped (the 30 Hz camera is never > 17 ms away).
    t, ranges = decode_scans(log.messages[topics.RANGES])
    assert len(t) == 61
    assert t[0] == 0
    assert np.all(np.diff(t) == C.DT_NS)
    # Truth: the wall distance at the camera frame each grid frame took (nearest image).
    image_t = np.round(np.arange(int(run.duration_s * run.camera_hz) + 1) / run.camera_hz * 1e9)
    idx, ok = nearest(image_t.astype(np.int64), t, tolerance_ns=int(0.1e9))
    assert ok.all()
    d = run.distance(image_t[idx] / 1e9)
    center = ranges[:, 44:46].mean(axis=1)
    np.testing.assert_allclose(center, d, atol=0.01)
    outer = d[:, None] / np.cos(np.abs(C.BEARINGS_RAD))
    assert np.all(ranges >= d[:, None] - 0.01)
    assert np.all(ranges <= outer + 0.03)
    # Odometry: body-frame twist as driven; 50 Hz; world pose along the heading.
    ot, state = decode_odometry(log.messages[topics.ODOM])
    assert len(ot) == 151
    assert np.all(np.diff(ot) == 20_000_000)
    np.testing.assert_allclose(state[:, 3:], [[0.5, 0.2, 0.0]] * len(ot), atol=1e-6)
    np.testing.assert_allclose(state[:, 2], run.yaw, atol=1e-6)
    speed = math.hypot(*run.speed)
    assert log.outcome()["path_length_m"] == pytest.approx(speed * 3.0, rel=0.01)
    # Commands (10 Hz TwistStamped) held onto the 20 Hz grid.
    cmds = [decode(p, "geometry_msgs/msg/TwistStamped") for _, p in log.messages[topics.CMD_VEL]]
    assert len(cmds) == 61
    assert cmds[5].twist.linear.y == pytest.approx(0.2)
    # Depth frames in the contract's 160 x 90 camera, with matching intrinsics.
    _t, depth = decode_depth_images(log.messages[topics.DEPTH])
    assert depth.shape == (61, C.CAM_HEIGHT, C.CAM_WIDTH)
    info = decode(log.messages[topics.CAMERA_INFO][0][1], "sensor_msgs/msg/CameraInfo")
    fx = (C.CAM_WIDTH / 2) / math.tan(math.radians(C.CAM_HFOV_DEG) / 2)
    assert info.k[0] == pytest.approx(fx, rel=0.02)
    meta = log.run_meta()
    assert meta["cohort"] == "robot"
    assert meta["stratum"] == "robot"
    assert meta["ranges_source"] == "depth_geometry"
    assert meta["controller"] == "teleop"
    assert meta["robot"] == "synthetic"
    assert meta["schema_version"] == C.SCHEMA_VERSION
    assert meta["source_format"] == {"ros1": "rosbag1", "sqlite3": "rosbag2-sqlite3",
                                     "mcap": "rosbag2-mcap"}[fmt]
    if bag.is_file():
        assert meta["source_sha256"] == hashlib.sha256(bag.read_bytes()).hexdigest()
    assert meta["time_offset_ns"] == synth.T0_NS
    outcome = log.outcome()
    assert outcome["completed"] is None
    assert outcome["t_end"] == pytest.approx(3.0)
    assert not list(tmp_path.glob(".runs.import-*"))


def test_world_frame_twist_is_rotated_into_the_body(tmp_path: Path, synth: Any) -> None:
    run = synth.WallRun(twist_frame="world", duration_s=1.0, encoding="16UC1")
    bag = synth.wall_depth_bag(tmp_path / "world_twist", "sqlite3", run)
    summary = _import(tmp_path, bag, synth.DEPTH_MAP.format(twist="world"), synth)
    log = read_log(tmp_path / "runs" / summary.logs[0]["log"], topics_wanted=[topics.ODOM])
    _, state = decode_odometry(log.messages[topics.ODOM])
    np.testing.assert_allclose(state[:, 3:5], [[0.5, 0.2]] * len(state), atol=1e-6)
    # The same bag read as REP-105 (child frame) is flagged: its twist matches world frame.
    summary = _import(tmp_path, bag, synth.DEPTH_MAP.format(twist="child"), synth)
    assert any("world-frame" in w for w in summary.logs[0]["warnings"])
    assert summary.logs[0]["frames"] == 21


@pytest.mark.parametrize(("no_return", "on_tf_static"), [(0.0, False), (math.inf, True),
                                                       (5.0, True)])
def test_full_circle_scan_from_an_offset_laser(tmp_path: Path, synth: Any, no_return: float,
                                               on_tf_static: bool) -> None:
    """The Neato's mount (backwards, 10 cm behind, on /tf, 0.0 = no return, two publishers),
    the TurtleBot's conventions (/tf_static, inf = no return) and Stage's (no return = exactly
    range_max, 5 m here) give the same field."""
    run = synth.ScanRun(no_return=no_return, on_tf_static=on_tf_static)
    bag = synth.wall_scan_bag(tmp_path / "scan_run", "ros1", run)
    summary = _import(tmp_path, bag, synth.SCAN_MAP, synth)
    log = read_log(tmp_path / "runs" / summary.logs[0]["log"], topics_wanted=None)
    t, ranges = decode_scans(log.messages[topics.RANGES])
    # Scans stamped 0.4 s before they were logged: the header clock pairs them with odometry.
    assert len(t) == 61
    assert summary.logs[0]["frames_skipped"] == 0
    inside = np.abs(C.BEARINGS_DEG) < 25
    np.testing.assert_allclose(ranges[:, inside],
                               np.broadcast_to(2.0 / np.cos(C.BEARINGS_RAD[inside]),
                                               (61, inside.sum())), atol=0.03)
    np.testing.assert_array_equal(ranges[:, np.abs(C.BEARINGS_DEG) > 29], C.R_MAX)
    meta = log.run_meta()
    assert meta["ranges_source"] == "laser_scan"
    assert meta["source_format"] == "rosbag1"
    static = decode(log.messages[topics.TF_STATIC][0][1], "tf2_msgs/msg/TFMessage")
    tr = static.transforms[0]
    assert tr.child_frame_id == "base_laser_link"
    assert tr.transform.translation.x == pytest.approx(-0.1016)
    assert abs(tr.transform.rotation.z) == pytest.approx(1.0)


def test_long_bag_is_cut_into_episodes(tmp_path: Path, synth: Any) -> None:
    bag = synth.wall_scan_bag(tmp_path / "long", "mcap", synth.ScanRun(duration_s=5.0))
    summary = _import(tmp_path, bag, synth.SCAN_MAP, synth, episode_s=2.0)
    names = [entry["log"] for entry in summary.logs]
    assert names == ["long-e000__robot.mcap", "long-e001__robot.mcap", "long-e002__robot.mcap"]
    assert [entry["frames"] for entry in summary.logs] == [40, 40, 21]
    second = read_log(tmp_path / "runs" / names[1], topics_wanted=[topics.RANGES])
    t, _ = decode_scans(second.messages[topics.RANGES])
    assert t[0] == 0
    meta = second.run_meta()
    assert meta["episode"] == 1
    assert meta["episode_start_s"] == pytest.approx(2.0)
    assert meta["time_offset_ns"] == synth.T0_NS + 2_000_000_000


def test_perception_net_writes_the_ranges(tmp_path: Path, synth: Any) -> None:
    """--perception MODEL: /frtools/ranges is the net's output on the logged depth frames."""
    import torch

    from frtools.models.perception import PerceptionNet, load_perception
    from frtools.train.perception import write_checkpoint

    torch.manual_seed(0)
    net = PerceptionNet()
    ckpt = write_checkpoint(tmp_path / "best.pt", model=net, epoch=0, metrics={}, seed=0,
                            config={}, parameter_count=sum(p.numel() for p in net.parameters()))
    run = synth.WallRun(duration_s=1.0, size=(C.CAM_WIDTH, C.CAM_HEIGHT), encoding="16UC1")
    bag = synth.wall_depth_bag(tmp_path / "learned", "sqlite3", run)
    summary = _import(tmp_path, bag, synth.DEPTH_MAP.format(twist="child"), synth,
                      perception=ckpt)
    log = read_log(tmp_path / "runs" / summary.logs[0]["log"], topics_wanted=None)
    meta = log.run_meta()
    assert meta["ranges_source"] == "perception"
    assert meta["model_checksum"] == hashlib.sha256(Path(ckpt).read_bytes()).hexdigest()
    _, ranges = decode_scans(log.messages[topics.RANGES])
    _, depth = decode_depth_images(log.messages[topics.DEPTH])
    _, expected = load_perception(ckpt).predict(depth)
    np.testing.assert_allclose(ranges, np.clip(expected, 1e-3, C.R_MAX), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(("goal", "completed"), [((0.3, 0.0), True), ((5.0, 0.0), False)])
def test_goal_from_the_map_decides_completion(tmp_path: Path, synth: Any,
                                              goal: tuple[float, float], completed: bool) -> None:
    bag = synth.wall_scan_bag(tmp_path / "goal", "mcap", synth.ScanRun(duration_s=1.0))
    map_text = f"goal = [{goal[0]}, {goal[1]}]\n" + synth.SCAN_MAP
    summary = _import(tmp_path, bag, map_text, synth)
    log = read_log(tmp_path / "runs" / summary.logs[0]["log"], topics_wanted=[topics.GOAL])
    assert log.outcome()["completed"] is completed
    assert log.run_meta()["goal"] == list(goal)
    pose = decode(log.messages[topics.GOAL][0][1], "geometry_msgs/msg/PoseStamped").pose
    assert (pose.position.x, pose.position.y) == goal


def test_odometry_from_the_tf_chain(tmp_path: Path, synth: Any) -> None:
    """No Odometry topic: the pose comes from /tf odom -> base_footprint -> base_link and the
    body velocity from its differences."""
    spec = synth.BagSpec()
    spec.add("/tf_static", synth.static_tf(synth.T0_NS, parent="base_footprint",
                                           child="base_link", xyz=(0.0, 0.0, 0.1), yaw=0.0),
             synth.T0_NS)
    yaw = 0.4
    for i in range(41):
        t = synth.T0_NS + i * 50_000_000
        d = 0.8 * i * 0.05  # 0.8 m/s along the heading
        spec.add("/tf", synth.static_tf(t, parent="odom", child="base_footprint",
                                        xyz=(d * math.cos(yaw), d * math.sin(yaw), 0.0),
                                        yaw=yaw), t)
        spec.add("/scan", synth.scan_msg([1.0] * 10, t, angle_min=0.0, angle_increment=0.1,
                                         frame="base_link"), t)
    bag = synth.write_bag(tmp_path / "tf_odom", spec, "sqlite3")
    map_text = synth.SCAN_MAP.replace('odometry = "/odom"\n', "") + \
        '[odometry]\nsource = "tf"\n'
    summary = _import(tmp_path, bag, map_text, synth)
    log = read_log(tmp_path / "runs" / summary.logs[0]["log"], topics_wanted=[topics.ODOM])
    _, state = decode_odometry(log.messages[topics.ODOM])
    np.testing.assert_allclose(state[:, 2], yaw, atol=1e-9)
    np.testing.assert_allclose(state[:, 3], 0.8, atol=1e-6)
    np.testing.assert_allclose(state[:, 4:], 0.0, atol=1e-6)


@pytest.mark.parametrize("name", ["depth_camera", "laser_scan"])
def test_shipped_generic_maps_import_a_matching_bag(tmp_path: Path, synth: Any,
                                                    name: str) -> None:
    shipped = Path(__file__).resolve().parents[2] / "pipelines" / "import" / f"{name}.toml"
    if name == "depth_camera":
        bag = synth.wall_depth_bag(tmp_path / "cam", "mcap", synth.WallRun(duration_s=1.0))
    else:
        bag = synth.wall_scan_bag(tmp_path / "laser", "ros1", synth.ScanRun(duration_s=1.0))
    summary = import_bags(ImportConfig(bags=(bag,), map_path=shipped, out_dir=tmp_path / "r"))
    [entry] = summary.logs
    assert entry["frames"] == 21
    assert entry["ranges_source"] == ("depth_geometry" if name == "depth_camera" else
                                      "laser_scan")
    log = read_log(tmp_path / "r" / entry["log"], topics_wanted=[topics.RANGES])
    _, ranges = decode_scans(log.messages[topics.RANGES])
    wall = 4.0 if name == "depth_camera" else 2.0
    assert abs(float(ranges[0, 44]) - wall) < 0.03


def test_same_bag_and_map_give_a_byte_identical_log(tmp_path: Path, synth: Any) -> None:
    bag = synth.wall_scan_bag(tmp_path / "again", "sqlite3", synth.ScanRun(duration_s=1.0))
    m = synth.write_map(tmp_path / "map.toml", synth.SCAN_MAP)
    for out in ("r1", "r2"):
        import_bags(ImportConfig(bags=(bag,), map_path=m, out_dir=tmp_path / out))
    first = (tmp_path / "r1" / "again__robot.mcap").read_bytes()
    assert first == (tmp_path / "r2" / "again__robot.mcap").read_bytes()
