"""`inspect_log`: summaries, contract problems, and a recorder killed with SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from frtools.cli import main
from frtools.logs import messages as M
from frtools.logs import topics as T
from frtools.logs.inspect import inspect_log
from frtools.logs.writer import LogWriter

RUN_META = {"cohort": "demo", "scene_id": "demo-train-0000", "stratum": "static", "seed": 0,
            "robot": "base", "controller": "goal_seek"}


def _write(path: Path, *, ranges_hz: float = 20.0, odom: bool = True, wrong_type: bool = False,
           outcome: bool = True) -> Path:
    """A small hand-made log: 2 s of ranges and odometry."""
    with LogWriter(path, run_meta=RUN_META) as log:
        for k in range(int(2 * ranges_hz) + 1):
            t = int(k * 1e9 / ranges_hz)
            log.write(T.RANGES, M.laser_scan(np.full(90, 3.0), t), t)
        for k in range(101):
            t = k * 20_000_000
            if odom:
                log.write(T.ODOM, M.odometry(t, x=0.01 * k, y=0, yaw=0, vx=0.5, vy=0, wz=0), t)
        if wrong_type:
            scan = M.laser_scan(np.zeros(90), 0)
            from frtools.logs.typestore import typestore

            log.write_raw(T.CMD_VEL, "sensor_msgs/msg/LaserScan",
                          typestore().serialize_cdr(scan, scan.__msgtype__), 0)
        if outcome:
            log.set_outcome({"completed": True})
    return path


def test_a_good_log_has_no_problems(tmp_path) -> None:
    summary = inspect_log(_write(tmp_path / "good.mcap"))
    assert summary.problems == []
    topics = {t.topic: t for t in summary.topics}
    assert topics[T.RANGES].count == 41
    assert abs(topics[T.RANGES].rate_hz - 20.0) < 1e-9
    assert topics[T.ODOM].nominal_hz == 50.0
    assert summary.duration_s == 2.0
    assert summary.run_meta["controller"] == "goal_seek"
    assert summary.outcome == {"completed": True}


def test_contract_problems_are_named(tmp_path) -> None:
    summary = inspect_log(_write(tmp_path / "bad.mcap", ranges_hz=10.0, odom=False,
                                 wrong_type=True, outcome=False))
    assert summary.unusable == ["missing required topic /odom (nav_msgs/msg/Odometry)"]
    assert summary.problems == [
        "missing required topic /odom (nav_msgs/msg/Odometry)",
        "no 'frtools.outcome' metadata (the run did not finish)",
        "topic /frtools/ranges runs at 10.00 Hz, contract 20 Hz",
        "topic /cmd_vel has type sensor_msgs/msg/LaserScan, expected "
        "geometry_msgs/msg/TwistStamped",
    ]


def test_inspect_command_prints_topics_and_problems(tmp_path, capsys) -> None:
    path = _write(tmp_path / "bad.mcap", odom=False)
    assert main(["inspect", str(path)]) == 1   # the other verbs refuse a log without /odom
    out, err = capsys.readouterr()
    assert "/frtools/ranges" in out
    assert "frtools.run" in out
    assert "missing required topic /odom" in out
    assert err.startswith(f"frtools: error: {path}: missing required topic /odom")


def test_a_non_mcap_file_is_one_line_error(tmp_path, capsys) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"not an mcap file at all")
    assert main(["inspect", str(path)]) == 1
    assert capsys.readouterr().err.strip() == f"frtools: error: {path}: not an MCAP file"


def test_a_recorder_killed_mid_run_leaves_a_readable_log(tmp_path) -> None:
    out = tmp_path / "runs"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # --realtime paces simulation to the wall clock, so the simulated time reached is at most
    # the wall time since the log file appeared.
    proc = subprocess.Popen([sys.executable, "-m", "frtools", "record", "--cohort", "demo",
                             "--split", "train", "--scenes", "0:3", "--robot", "base",
                             "--realtime", "--out", str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        partial = out / "demo-train-0000__goal_seek.mcap.partial"
        while not partial.exists():
            assert time.monotonic() < deadline, "the recorder never started a log"
            assert proc.poll() is None, "the recorder exited early"
            time.sleep(0.005)
        appeared = time.monotonic()
        time.sleep(3.2)
        elapsed = time.monotonic() - appeared
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (out / "demo-train-0000__goal_seek.mcap").exists()  # still mid-episode
    summary = inspect_log(partial)
    assert summary.truncated
    assert summary.problems[0].startswith("truncated")
    assert summary.run_meta["scene_id"] == "demo-train-0000"
    assert "scene.json" in summary.attachments
    # At most the last 1.5 s is lost.
    assert summary.duration_s >= elapsed - 1.5, (summary.duration_s, elapsed)
    counts = {t.topic: t.count for t in summary.topics}
    assert counts[T.ODOM] >= 50 * (elapsed - 1.5)
