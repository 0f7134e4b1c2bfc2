"""frtools' record walker and numpy decoders (frtools.logs.reader) against the mcap library and
rosbags, on logs the builder reads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from frtools import constants as C
from frtools.logs import topics
from frtools.logs.messages import quaternion_yaw
from frtools.logs.reader import decode, decode_odometry, decode_scans, read_log

Kit = type  # the `kit` fixture (tests/dataset/conftest.py)


def _log(kit: Kit, folder: Path) -> Path:
    n = 100  # 5 s: five one-second chunks
    rng = np.random.default_rng(2)
    odom_t = kit.odom_times(n * C.DT_NS + 11 * C.DT_NS)
    odom = rng.normal(size=(len(odom_t), 6))
    return kit.write_log(folder / "r__x.mcap", obs=rng.uniform(0.5, 6, (n, C.J)),
                         gt=rng.uniform(0.5, 6, (n, C.J)), odom=odom, odom_t=odom_t)


def test_read_log_matches_the_mcap_library(kit: Kit, logs_dir: Path) -> None:
    path = _log(kit, logs_dir)
    log = read_log(path, topics_wanted=None)
    with open(path, "rb") as stream:
        reference: dict[str, list[tuple[int, bytes]]] = {}
        for _s, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            reference.setdefault(channel.topic, []).append((message.log_time, message.data))
    assert not log.truncated
    assert {t: [(ts, bytes(d)) for ts, d in m] for t, m in log.messages.items()} == reference
    assert log.channels[topics.RANGES].count == 100
    assert log.run_meta()["scene_id"] == "r"


def test_truncated_log_keeps_exactly_its_complete_chunks(kit: Kit, logs_dir: Path) -> None:
    path = _log(kit, logs_dir)
    full = read_log(path, topics_wanted=[topics.RANGES])
    data = path.read_bytes()
    cut = path.with_name("cut.mcap")
    cut.write_bytes(data[: len(data) // 2])
    log = read_log(cut, topics_wanted=[topics.RANGES])
    assert log.truncated
    assert "cut off" in log.truncation_reason
    kept = log.messages[topics.RANGES]
    assert 0 < len(kept) < 100
    assert kept == full.messages[topics.RANGES][: len(kept)]  # a prefix, nothing invented


def test_numpy_decoders_match_rosbags(kit: Kit, logs_dir: Path) -> None:
    log = read_log(_log(kit, logs_dir), topics_wanted=[topics.ODOM, topics.RANGES])
    _t, state = decode_odometry(log.messages[topics.ODOM])
    msgs = [decode(p, "nav_msgs/msg/Odometry") for _, p in log.messages[topics.ODOM]]
    reference = np.array([[m.pose.pose.position.x, m.pose.pose.position.y,
                           quaternion_yaw(m.pose.pose.orientation), m.twist.twist.linear.x,
                           m.twist.twist.linear.y, m.twist.twist.angular.z] for m in msgs])
    np.testing.assert_allclose(state, reference, atol=1e-12)
    _t, ranges = decode_scans(log.messages[topics.RANGES])
    scans = [decode(p, "sensor_msgs/msg/LaserScan").ranges for _, p in log.messages[topics.RANGES]]
    np.testing.assert_array_equal(ranges, np.stack(scans))
