"""Clocks of a bag: header stamps on another clock than the log times, and mapped topics that
would be dropped because their times miss the imported span."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools.cli import main
from frtools.logs import messages as msgs
from frtools.logs import read_log, topics
from frtools.logs.reader import decode, decode_scans
from frtools.robot.importer import ImportConfig, import_bags

SIM_START_NS = 300_000_000_000
"""Simulation time of the first message: 300 s since the simulator started."""


def _sim_bag(path: Path, synth: Any, *, stamped_cmd: bool, sim_sensors: bool,
             sim_cmd: bool) -> Path:
    """2.4 s of scans and odometry at 10 Hz, 25 commands (vx 0.3) at 10 Hz, all logged at epoch
    times; header stamps in simulation time where asked."""
    spec = synth.BagSpec()
    for i in range(25):
        log_ns = synth.T0_NS + i * 100_000_000
        sim_ns = SIM_START_NS + i * 100_000_000
        stamp = sim_ns if sim_sensors else log_ns
        spec.add("/odom", synth.odometry_msg(stamp, x=0.03 * i, y=0, yaw=0, vx=0.3, vy=0, wz=0),
                 log_ns + 1_000_000)
        spec.add("/scan", synth.scan_msg(np.full(91, 1.5, np.float32), stamp,
                                         angle_min=-math.pi / 4,
                                         angle_increment=math.radians(1), frame="base_link"),
                 log_ns + 2_000_000)
        cmd_stamp = sim_ns if sim_cmd else log_ns
        cmd = msgs.twist_stamped(cmd_stamp, vx=0.3, vy=0.0, wz=0.0)
        spec.add("/cmd_vel", cmd if stamped_cmd else cmd.twist, log_ns)
    return synth.write_bag(path, spec, "sqlite3")


def _import(tmp_path: Path, bag: Path, map_text: str, synth: Any, out: str = "runs") -> Any:
    m = synth.write_map(tmp_path / "map.toml", map_text)
    return import_bags(ImportConfig(bags=(bag,), map_path=m, out_dir=tmp_path / out))


def _commands(log_path: Path) -> list[float]:
    log = read_log(log_path, topics_wanted=[topics.CMD_VEL])
    return [decode(p, "geometry_msgs/msg/TwistStamped").twist.linear.x
            for _, p in log.messages.get(topics.CMD_VEL, [])]


SCAN_CMD_MAP = 'robot = "sim"\nranges = "scan"\n[topics]\nscan = "/scan"\nodometry = "/odom"\n' \
               'command = "/cmd_vel"\n'


def test_sim_time_stamps_with_epoch_log_times_use_log_time_and_say_so(
        tmp_path: Path, synth: Any, capsys: pytest.CaptureFixture[str]) -> None:
    """Sensors stamped in simulation time, an unstamped Twist at log (epoch) time: once all 25
    commands were dropped silently; now the sensors are read at log time, with a warning."""
    bag = _sim_bag(tmp_path / "sim", synth, stamped_cmd=False, sim_sensors=True, sim_cmd=False)
    summary = _import(tmp_path, bag, SCAN_CMD_MAP, synth)
    [entry] = summary.logs
    log_path = tmp_path / "runs" / entry["log"]
    cmds = _commands(log_path)
    assert len(cmds) == entry["frames"] == 48
    assert cmds == pytest.approx([0.3] * 48)
    meta = read_log(log_path, topics_wanted=()).run_meta()
    warned = meta["import_warnings"]
    assert [w.split(":")[0] for w in warned] == ["/odom", "/scan"]
    assert "header stamps (first 300.0 s) are 53.9 years from the log times" in warned[0]
    assert 'sync.clock = "log"' in warned[0]
    assert meta["time_offset_ns"] > synth.T0_NS  # the bag's epoch clock, not 300 s
    assert any(line.startswith("  warning: /scan: header stamps") for line in summary.lines())
    assert main(["inspect", str(log_path)]) == 0
    shown = capsys.readouterr().out
    assert "import warnings (2):" in shown
    assert "- /scan: header stamps (first 300.0 s)" in shown
    # The map's own fix gives the same log, without the warnings.
    fixed = _import(tmp_path, bag, SCAN_CMD_MAP + '[sync]\nclock = "log"\n', synth, out="fixed")
    assert fixed.logs[0]["warnings"] == []
    assert _commands(tmp_path / "fixed" / entry["log"]) == cmds
    a = decode_scans(read_log(log_path, topics_wanted=[topics.RANGES]).messages[topics.RANGES])
    b = decode_scans(read_log(tmp_path / "fixed" / entry["log"],
                              topics_wanted=[topics.RANGES]).messages[topics.RANGES])
    np.testing.assert_array_equal(a[1], b[1])


def test_sim_time_command_stamps_fall_back_alone(tmp_path: Path, synth: Any) -> None:
    """Only the TwistStamped commands carry simulation time: they alone move to log time."""
    bag = _sim_bag(tmp_path / "simcmd", synth, stamped_cmd=True, sim_sensors=False, sim_cmd=True)
    summary = _import(tmp_path, bag, SCAN_CMD_MAP, synth)
    [entry] = summary.logs
    assert [w.split(":")[0] for w in entry["warnings"]] == ["/cmd_vel"]
    assert _commands(tmp_path / "runs" / entry["log"]) == pytest.approx([0.3] * 49)


def test_sim_time_on_the_tf_chain_odometry(tmp_path: Path, synth: Any) -> None:
    """Odometry from /tf whose transforms carry simulation time, scans at epoch stamps."""
    spec = synth.BagSpec()
    for i in range(25):
        log_ns = synth.T0_NS + i * 100_000_000
        spec.add("/tf", synth.static_tf(SIM_START_NS + i * 100_000_000, parent="odom",
                                        child="base_link", xyz=(0.05 * i, 0, 0), yaw=0.0),
                 log_ns)
        spec.add("/scan", synth.scan_msg([1.0] * 10, log_ns, angle_min=0.0,
                                         angle_increment=0.1, frame="base_link"), log_ns)
    bag = synth.write_bag(tmp_path / "tf_sim", spec, "mcap")
    map_text = synth.SCAN_MAP.replace('odometry = "/odom"\n', "") + '[odometry]\nsource = "tf"\n'
    [entry] = _import(tmp_path, bag, map_text, synth).logs
    assert entry["frames"] == 49
    assert [w.split(":")[0] for w in entry["warnings"]] == ["/tf odom -> base_link"]


def test_command_topic_none_of_whose_messages_meets_the_span(tmp_path: Path, synth: Any,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    """Commands stamped an hour off (a clock in another time zone): not a year, so no
    fallback, and none of them lies in the span. The command topic is optional, so the bag
    still imports (once a BagError): without /cmd_vel, with a printed and recorded warning."""
    spec = synth.BagSpec()
    for i in range(25):
        t = synth.T0_NS + i * 100_000_000
        spec.add("/odom", synth.odometry_msg(t, x=0, y=0, yaw=0, vx=0, vy=0, wz=0), t)
        spec.add("/scan", synth.scan_msg([1.0] * 10, t, angle_min=0.0, angle_increment=0.1,
                                         frame="base_link"), t)
        spec.add("/cmd_vel", msgs.twist_stamped(t + 3600 * 10**9, vx=0.3, vy=0, wz=0), t)
    bag = synth.write_bag(tmp_path / "tz", spec, "sqlite3")
    m = synth.write_map(tmp_path / "map.toml", SCAN_CMD_MAP)
    assert main(["record", "--from-bag", str(bag), "--map", str(m), "--out",
                 str(tmp_path / "runs")]) == 0
    printed = capsys.readouterr().out
    log_path = tmp_path / "runs" / "tz__robot.mcap"
    meta = read_log(log_path, topics_wanted=()).run_meta()
    [warning] = meta["import_warnings"]
    assert warning.startswith("/cmd_vel: none of its 25 messages (")
    assert "so the log has no commands (map map.toml: topics.command)" in warning
    assert "check sync.clock in the map" in warning
    assert f"  warning: {warning}" in printed.splitlines()
    assert "command" not in meta["source_topics"]
    assert _commands(log_path) == []
    assert len(read_log(log_path, topics_wanted=[topics.RANGES]).messages[topics.RANGES]) == 49


def test_most_of_a_topic_outside_the_span_is_a_recorded_warning(tmp_path: Path,
                                                                synth: Any) -> None:
    """Commands for 10 s, scans and odometry for 2.4 s: 75 of 100 commands cannot be used."""
    spec = synth.BagSpec()
    for i in range(100):
        t = synth.T0_NS + i * 100_000_000
        if i < 25:
            spec.add("/odom", synth.odometry_msg(t, x=0, y=0, yaw=0, vx=0, vy=0, wz=0), t)
            spec.add("/scan", synth.scan_msg([1.0] * 10, t, angle_min=0.0,
                                             angle_increment=0.1, frame="base_link"), t)
        spec.add("/cmd_vel", msgs.twist_stamped(t, vx=0.3, vy=0, wz=0), t)
    bag = synth.write_bag(tmp_path / "long_cmd", spec, "mcap")
    summary = _import(tmp_path, bag, SCAN_CMD_MAP, synth)
    [entry] = summary.logs
    [warning] = entry["warnings"]
    assert warning.startswith("/cmd_vel: only 25 of 100 messages")
    meta = read_log(tmp_path / "runs" / entry["log"], topics_wanted=()).run_meta()
    assert meta["import_warnings"] == [warning]
