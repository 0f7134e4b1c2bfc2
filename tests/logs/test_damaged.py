"""Damaged logs (a flipped bit, 16 changed bytes, a damaged summary) and logs that break the
contract's hard rules (45-ray scans, an unknown schema version, an unknown stratum): the reader
leaves damaged chunks out and says so, and `frtools inspect` never calls such a log whole."""

from __future__ import annotations

import struct
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from frtools import constants as C
from frtools.cli import main
from frtools.logs import messages as M
from frtools.logs import topics as T
from frtools.logs.contract import CHECK_TOPICS, usability_problems
from frtools.logs.inspect import inspect_log
from frtools.logs.reader import read_log
from frtools.logs.walk import summary_topics
from frtools.logs.writer import LogWriter

RUN_META = {"cohort": "test", "scene_id": "t-0", "stratum": "static", "seed": 0,
            "robot": "base", "controller": "goal_seek"}


def _write(path: Path, *, seconds: int = 4, rays: int = 90, meta: dict[str, Any] | None = None
           ) -> Path:
    """`seconds` s of 20 Hz ranges (varying values, 10 ms after the odometry ticks, so no two
    messages share a time) and 50 Hz odometry: a chunk closes on the odometry of each second."""
    bearings = np.linspace(-1.0, 1.0, rays)
    with LogWriter(path, run_meta={**RUN_META, **(meta or {})}) as log:
        events = [(k * 50_000_000 + 10_000_000, 0, k) for k in range(20 * seconds)]
        events += [(k * 20_000_000, 1, k) for k in range(50 * seconds)]
        for t, kind, k in sorted(events):
            if kind == 0:
                log.write(T.RANGES, M.laser_scan(np.full(rays, 1.0 + 0.01 * k), t,
                                                 bearings_rad=bearings), t)
            else:
                log.write(T.ODOM, M.odometry(t, x=0.01 * k, y=0, yaw=0, vx=0.5, vy=0, wz=0), t)
        log.set_outcome({"completed": True})
    return path


def _mcap_raises_on(path: Path) -> bool:
    """Whether the mcap library's own CRC-validating reader refuses the file."""
    try:
        with open(path, "rb") as stream:
            for _ in make_reader(stream, validate_crcs=True).iter_messages(log_time_order=False):
                pass
    except Exception:  # McapError for a CRC, zstandard.ZstdError for undecodable data
        return True
    return False


@pytest.mark.parametrize(("mode", "reason"), [
    ("bit", "its records fail the chunk's CRC check"),
    ("bytes16", "its records fail the chunk's CRC check"),
    ("frame", "its compressed data does not decode (ZstdError: "),
])
def test_a_damaged_chunk_is_reported_with_its_time_range_and_left_out(
        tmp_path: Path, damage: Any, mode: str, reason: str) -> None:
    good = _write(tmp_path / "good.mcap")
    bad = tmp_path / "bad.mcap"
    span = damage.chunk(good, 1, mode=mode, out=bad)
    assert (span.start_ns, span.end_ns) == (1_010_000_000, 2_000_000_000)
    assert _mcap_raises_on(bad)
    assert not _mcap_raises_on(good)

    whole = read_log(good, topics_wanted=None)
    log = read_log(bad, topics_wanted=None)
    assert whole.damaged == []
    assert not log.truncated
    assert [(d.start_ns, d.end_ns, d.offset) for d in log.damaged] == [
        (span.start_ns, span.end_ns, span.offset)]
    assert f"(1.01..2.00 s of log time): {reason}" in log.damaged[0].describe()
    # Nothing of the damaged second is used; everything else is exactly the undamaged read.
    for topic, msgs in whole.messages.items():
        outside = [m for m in msgs if not span.start_ns <= m[0] <= span.end_ns]
        assert [(t, bytes(d)) for t, d in log.messages[topic]] == [(t, bytes(d))
                                                                   for t, d in outside]
        assert log.channels[topic].count == len(outside)
    assert log.channels[T.RANGES].count == 60
    assert log.channels[T.ODOM].count == 150


def test_a_damaged_first_chunk_keeps_the_later_chunks_readable(tmp_path: Path,
                                                                damage: Any) -> None:
    """The first chunk holds the Channel and Schema records: the summary's copies stand in."""
    good = _write(tmp_path / "good.mcap")
    span = damage.chunk(good, 0, out=tmp_path / "bad.mcap")
    log = read_log(tmp_path / "bad.mcap", topics_wanted=[T.RANGES])
    assert len(log.damaged) == 1
    assert log.damaged[0].start_ns == span.start_ns == 0
    assert [t for t, _ in log.messages[T.RANGES]] == [k * 50_000_000 + 10_000_000
                                                      for k in range(20, 80)]
    assert log.channels[T.RANGES].typename == "sensor_msgs/msg/LaserScan"


def test_inspect_never_calls_a_damaged_log_whole(tmp_path: Path, damage: Any,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    damage.chunk(_write(tmp_path / "good.mcap"), 2, mode="bytes16", out=bad)
    summary = inspect_log(bad)
    assert not summary.ok
    assert summary.unusable == []
    assert summary.problems[0].startswith("damaged chunk at byte ")
    assert "(2.01..3.00 s of log time)" in summary.problems[0]
    assert {t.topic: t.count for t in summary.topics} == {T.RANGES: 60, T.ODOM: 150}
    assert main(["inspect", str(bad)]) == 1
    out, err = capsys.readouterr()
    assert err.count("\n") == 1
    assert err.startswith(f"frtools: error: {bad}: damaged chunk at")
    assert "1 damaged chunk(s)" in out
    assert "2.01..3.00 s of log time" in out
    assert "contract: ok" not in out
    assert "replay-eval refuses this log" in out


def test_a_damaged_summary_is_a_truncated_log_with_every_message(tmp_path: Path) -> None:
    good = _write(tmp_path / "good.mcap")
    data = bytearray(good.read_bytes())
    summary_start = int.from_bytes(data[-8 - 20: -8 - 12], "little")  # footer's summary_start
    data[summary_start + 40] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    whole, log = read_log(good, topics_wanted=None), read_log(bad, topics_wanted=None)
    assert log.truncated
    assert "summary section fails its CRC" in log.truncation_reason
    assert log.damaged == []
    assert log.messages == whole.messages
    assert inspect_log(bad).problems[0].startswith("truncated (the summary section fails")


@pytest.mark.parametrize(("kw", "problem"), [
    ({"rays": 45}, "topic /frtools/ranges: scan at t=10000000 ns has 45 rays, expected 90"),
    ({"meta": {"schema_version": "999"}},
     f"frtools.run.schema_version 999 is unknown; this frtools reads {C.SCHEMA_VERSION}"),
    ({"meta": {"stratum": "lunar"}},
     "frtools.run.stratum 'lunar' is not one of static, dynamic, high_dynamic, robot"),
])
def test_inspect_reports_what_the_other_verbs_refuse(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], kw: dict[str, Any],
        problem: str) -> None:
    path = _write(tmp_path / "x.mcap", seconds=1, **kw)
    summary = inspect_log(path)
    assert summary.unusable == [problem]
    assert problem in summary.problems
    assert usability_problems(read_log(path, topics_wanted=CHECK_TOPICS)) == [problem]
    assert main(["inspect", str(path)]) == 1
    out, err = capsys.readouterr()
    assert err == f"frtools: error: {path}: {problem}\n"
    assert "contract: ok" not in out
    assert "build-dataset and replay-eval refuse this log" in out


def test_the_check_needs_the_scan_payloads(tmp_path: Path) -> None:
    log = read_log(_write(tmp_path / "x.mcap", seconds=1), topics_wanted=[T.ODOM])
    with pytest.raises(ValueError, match="without the payloads of /frtools/ranges"):
        usability_problems(log)


def _short_scan(t_ns: int) -> bytes:
    """A 20-byte little-endian CDR payload: a header (stamp, frame id 'map') and nothing else."""
    return b"\x00\x01\x00\x00" + struct.pack("<iII", 0, t_ns, 4) + b"map\x00"


def test_a_scan_too_short_to_decode_is_a_one_line_problem(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Every /frtools/ranges message one 20-byte payload: the fast path must not read past it."""
    path = tmp_path / "short.mcap"
    with LogWriter(path, run_meta=RUN_META) as log:
        for k in range(20):
            t = k * 50_000_000
            log.write_raw(T.RANGES, "sensor_msgs/msg/LaserScan", _short_scan(t), t)
            log.write(T.ODOM, M.odometry(t, x=0.0, y=0, yaw=0, vx=0, vy=0, wz=0), t)
        log.set_outcome({"completed": True})
    problem = "topic /frtools/ranges: scan at t=0 ns does not decode as a LaserScan ("
    summary = inspect_log(path)
    assert len(summary.unusable) == 1
    assert summary.unusable[0].startswith(problem)
    assert "actual buffer size is 20" in summary.unusable[0]
    assert main(["inspect", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"frtools: error: {path}: {problem}")
    assert err.count("\n") == 1


def test_a_channel_emptied_by_damage_does_not_stretch_the_log(tmp_path: Path,
                                                              damage: Any) -> None:
    """A topic whose only message was in a damaged chunk keeps its channel (the summary defines
    it) with no messages: the log's span is that of the messages that remain."""
    path = tmp_path / "late.mcap"
    t0 = 100 * 10**9  # a robot clock: the log does not start at 0
    with LogWriter(path, run_meta=RUN_META) as log:
        log.write(T.CMD_VEL, M.twist_stamped(t0, vx=0, vy=0, wz=0), t0)
        for k in range(4 * 20):
            t = t0 + k * 50_000_000
            log.write(T.RANGES, M.laser_scan(np.full(90, 2.0), t), t)
            log.write(T.ODOM, M.odometry(t, x=0.0, y=0, yaw=0, vx=0, vy=0, wz=0), t)
        log.set_outcome({"completed": True})
    damage.chunk(path, 0)  # t0 .. t0 + 1 s (its last scan), the /cmd_vel message with it
    log = read_log(path, topics_wanted=CHECK_TOPICS)
    assert log.channels[T.CMD_VEL].count == 0
    assert log.first_ns == t0 + 1_000_000_000
    assert log.last_ns == t0 + 3_950_000_000
    assert inspect_log(path).duration_s == pytest.approx(2.95)


def _with_depth(path: Path, *, seconds: int) -> Path:
    """`seconds` s of 20 Hz ranges and depth images (28.8 kB each) and 50 Hz odometry."""
    rng = np.random.default_rng(0)
    with LogWriter(path, run_meta=RUN_META) as log:
        for k in range(20 * seconds):
            t = k * 50_000_000
            log.write(T.DEPTH, M.depth_image(rng.uniform(0.5, 5.0, (90, 160)), t), t)
            log.write(T.RANGES, M.laser_scan(np.full(90, 2.0), t), t)
            for j in range(2 + k % 2):
                t_odom = t + j * 20_000_000
                log.write(T.ODOM, M.odometry(t_odom, x=0.0, y=0, yaw=0, vx=0, vy=0, wz=0),
                          t_odom)
        log.set_outcome({"completed": True})
    return path


def _peak_bytes(path: Path) -> tuple[Any, int]:
    """(read_log(path, CHECK_TOPICS), the peak of Python memory while it ran)."""
    tracemalloc.start()
    try:
        log = read_log(path, topics_wanted=CHECK_TOPICS)
        return log, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_messages_of_undefined_channels_are_kept_only_if_asked_for(tmp_path: Path,
                                                                    damage: Any) -> None:
    """A damaged first chunk takes every Channel record with it. Only the payloads of a topic
    asked for, and only when a summary will define its channel, wait for it: not 5 s of depth
    images (2.9 MB) that a scan-only read throws away, nor any of a `.partial` without one."""
    depth_bytes = 99 * 28_800  # in the chunks after the damaged one
    whole = _with_depth(tmp_path / "whole.mcap", seconds=6)
    damage.chunk(whole, 0)
    assert summary_topics(whole.read_bytes()) is not None
    log, peak = _peak_bytes(whole)
    assert [t for t, _ in log.messages[T.RANGES]] == [k * 50_000_000 for k in range(20, 120)]
    assert T.DEPTH not in log.messages
    assert log.channels[T.DEPTH].count == 99
    assert peak < depth_bytes / 2

    # A killed recorder's file: the data section only, no summary to define the channels.
    data = whole.read_bytes()
    last = damage.chunks(whole)[-1]
    end = last.data_at + last.data_len
    partial = tmp_path / "cut.mcap.partial"
    partial.write_bytes(data[:end])
    assert summary_topics(partial.read_bytes()) == {}
    log, peak = _peak_bytes(partial)
    assert log.truncated
    assert log.channels == {}
    assert log.messages[T.RANGES] == []
    assert peak < depth_bytes / 2


def test_the_check_decodes_the_run_metadata_once(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """check_log's (scene_id, stratum) come from the metadata it checked, not a second decode."""
    import frtools.logs.contract as contract
    import frtools.logs.reader as reader

    log = read_log(_write(tmp_path / "x.mcap", seconds=1), topics_wanted=CHECK_TOPICS)
    calls: list[str] = []
    real = reader.decode_metadata

    def counted(raw: dict[str, str]) -> dict[str, Any]:
        calls.append(raw.get("scene_id", ""))
        return real(raw)

    monkeypatch.setattr(contract, "decode_metadata", counted)
    monkeypatch.setattr(reader, "decode_metadata", counted)
    assert contract.check_log(log, allow_damaged=False) == ("t-0", "static")
    assert calls == ["t-0"]
