"""replay-eval leaves out damaged logs and logs that break the contract's hard rules (the same
rules inspect and build-dataset apply), each with its reason in metrics.json."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools import constants as C
from frtools.cli import main
from frtools.errors import LogError
from frtools.evaluate.anchors import load_anchors
from frtools.evaluate.episodes import load_episodes
from frtools.evaluate.replay_eval import run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig
from frtools.logs import LogWriter, messages, topics

SECONDS = 3.0


def _log(folder: Path, logs: Any, *, scene_id: str, forecaster: str, stratum: str = "static",
         rays: int = C.J, meta: dict[str, Any] | None = None, short_scans: bool = False
         ) -> Path:
    """A finished 3 s run with 20 Hz ranges of `rays` rays and 50 Hz odometry; short_scans:
    every scan a 20-byte CDR payload (header and frame id, no scan fields)."""
    path = folder / topics.log_name(scene_id, "planner", forecaster)
    t_s, state = logs.odom(duration_s=SECONDS, vx=1.0)
    events: list[tuple[int, str, Any]] = [
        (round(t * 1e9), topics.ODOM, messages.odometry(round(t * 1e9), x=s[0], y=s[1], yaw=s[2],
                                                        vx=s[3], vy=s[4], wz=s[5]))
        for t, s in zip(t_s, state, strict=True)]
    bearings = np.linspace(-1.0, 1.0, rays)
    events += [(k * C.DT_NS, topics.RANGES, messages.laser_scan(
        np.full(rays, 4.0), k * C.DT_NS, bearings_rad=bearings)) for k in range(61)]
    run_meta = {"cohort": "test", "scene_id": scene_id, "stratum": stratum, "seed": 0,
                "robot": "base", "controller": "planner", "forecaster": forecaster, **(meta or {})}
    with LogWriter(path, run_meta=run_meta) as log:
        for t_ns, topic, msg in sorted(events, key=lambda e: (e[0], e[1])):
            if short_scans and topic == topics.RANGES:
                stamp = struct.pack("<iII", t_ns // 10**9, t_ns % 10**9, 4)
                log.write_raw(topic, "sensor_msgs/msg/LaserScan",
                              b"\x00\x01\x00\x00" + stamp + b"map\x00", t_ns)
            else:
                log.write(topic, msg, t_ns)
        log.set_outcome(logs.outcome(completed=True, t_end=SECONDS))
    return path


SHORT = "topic /frtools/ranges: scan at t=0 ns does not decode as a LaserScan (unpack_from"


@pytest.fixture
def bench(tmp_path: Path, logs: Any, damage: Any) -> tuple[Path, dict[str, str]]:
    """Two good runs of scene g-0, and one run of each bad kind: path name -> how its reason
    starts (a damaged chunk's reason then says what is wrong with it)."""
    folder = tmp_path / "bench"
    folder.mkdir()
    for forecaster in ("persistence", "kalman"):
        _log(folder, logs, scene_id="g-0", forecaster=forecaster)
    bad: dict[str, str] = {}
    for mode in ("bit", "frame"):  # a CRC mismatch, and a zstd frame that cannot decode
        path = _log(folder, logs, scene_id=f"d-{mode}", forecaster="kalman")
        damage.chunk(path, 1, mode=mode)  # log time 1.00 .. 2.00 s
        bad[path.name] = (f"{path}: damaged chunk at byte {damage.chunks(path)[1].offset} "
                          "(1.00..2.00 s of log time): its ")
    cases = {"rays": ({"rays": 45}, "topic /frtools/ranges: scan at t=0 ns has 45 rays, "
                                    "expected 90"),
             "v999": ({"meta": {"schema_version": "999"}},
                      "frtools.run.schema_version 999 is unknown; this frtools reads "
                      f"{C.SCHEMA_VERSION}"),
             "lunar": ({"stratum": "lunar"}, "frtools.run.stratum 'lunar' is not one of "
                                             "static, dynamic, high_dynamic, robot")}
    for name, (kw, problem) in cases.items():
        path = _log(folder, logs, scene_id=f"x-{name}", forecaster="kalman", **kw)
        bad[path.name] = f"{path}: {problem}"
    path = _log(folder, logs, scene_id="x-short", forecaster="kalman", short_scans=True)
    bad[path.name] = f"{path}: {SHORT}"  # then struct's words, whose numbers say it is short
    return folder, bad


def _agree(reasons: dict[str, str], bad: dict[str, str]) -> None:
    assert sorted(reasons) == sorted(bad)
    for name, reason in reasons.items():
        assert reason.startswith(bad[name]), (reason, bad[name])
        if name.startswith("d-"):
            assert reason.endswith("; its messages are left out")
            assert "CRC check" in reason if "-bit_" in name else "does not decode" in reason
        elif name.startswith("x-short"):
            assert reason.endswith("(actual buffer size is 20))"), reason
        else:
            assert reason == bad[name]


def test_episode_and_anchor_loading_refuse_bad_logs(bench: tuple[Path, dict[str, str]]) -> None:
    folder, bad = bench
    episodes, skipped = load_episodes(sorted(folder.glob("*.mcap")))
    assert sorted(e.path.name for e in episodes) == ["g-0__planner-kalman.mcap",
                                                     "g-0__planner-persistence.mcap"]
    _agree({s.path.name: s.reason for s in skipped}, bad)
    refused = {}
    for name in bad:
        with pytest.raises(LogError) as err:
            load_anchors(folder / name)
        refused[name] = str(err.value)
    _agree(refused, bad)


def test_replay_eval_leaves_them_out_with_their_reasons(
        bench: tuple[Path, dict[str, str]], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    folder, bad = bench
    result = run_replay_eval(ReplayEvalConfig(
        inputs=(folder,), out=tmp_path / "report", forecasters=("persistence",),
        reference="kalman", bootstrap=200, figures=False))
    assert sorted((e.scene_id, e.method) for e in result.episodes) == [
        ("g-0", "planner-kalman"), ("g-0", "planner-persistence")]
    assert {e.stratum for e in result.episodes} == {"static"}  # no "lunar" column
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    _agree({Path(s["log"]).name: s["reason"] for s in metrics["skipped"]}, bad)
    assert main(["replay-eval", str(folder), "--out", str(tmp_path / "cli"), "--forecasters",
                 "persistence", "--reference", "kalman", "--bootstrap", "200",
                 "--no-replay"]) == 0
    assert "6 logs left out" in capsys.readouterr().err


def test_replay_eval_checks_each_log_once(tmp_path: Path, logs: Any,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """One contract check per log serves the closed-loop metrics and the replays: each scan
    topic is stacked and checked once, not once per part."""
    import frtools.logs.contract as contract

    folder = tmp_path / "one"
    folder.mkdir()
    _log(folder, logs, scene_id="g-0", forecaster="kalman")
    checked: list[int] = []
    real = contract.first_bad_scan

    def counted(payloads: list[tuple[int, bytes]], *, bearings: int) -> Any:
        checked.append(len(payloads))
        return real(payloads, bearings=bearings)

    monkeypatch.setattr(contract, "first_bad_scan", counted)
    result = run_replay_eval(ReplayEvalConfig(
        inputs=(folder,), out=tmp_path / "report", forecasters=("persistence",),
        reference="", bootstrap=10, figures=False))
    assert [e.method for e in result.episodes] == ["planner-kalman"]
    assert result.skipped == []
    assert result.forecasts is not None
    assert checked == [61]  # the one scan topic, its 61 scans


def test_a_log_without_scans_is_left_out_of_the_replays_only(tmp_path: Path,
                                                             logs: Any) -> None:
    """The closed-loop metrics need only /odom; the replays also need /frtools/ranges, which
    the one check (with the closed-loop topics) leaves to them."""
    folder = tmp_path / "two"
    folder.mkdir()
    _log(folder, logs, scene_id="g-0", forecaster="kalman")
    bare = logs.write(folder, scene_id="g-0", forecaster="persistence",
                      odom=logs.odom(duration_s=SECONDS, vx=1.0),
                      outcome=logs.outcome(completed=True, t_end=SECONDS))
    result = run_replay_eval(ReplayEvalConfig(
        inputs=(folder,), out=tmp_path / "report", forecasters=("persistence",),
        reference="", bootstrap=10, figures=False))
    assert sorted(e.method for e in result.episodes) == ["planner-kalman",
                                                         "planner-persistence"]
    assert [(s.path, s.reason) for s in result.skipped] == [
        (bare, f"forecast replay: {bare}: missing required topic /frtools/ranges "
               "(sensor_msgs/msg/LaserScan)")]
