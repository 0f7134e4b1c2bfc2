"""LogWriter / read_log round trips: content, metadata, partial files, truncation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools.errors import LogError
from frtools.logs import LogWriter, messages, read_log, topics
from frtools.logs.reader import decode_depth_images, decode_odometry, decode_scans


def _write(path: Path, seconds: float = 3.0) -> None:
    with LogWriter(path, run_meta={"scene_id": "s0", "seed": 7, "start": [0.0, 0.0, 0.0]},
                   scene_json='{"scene_id": "s0"}') as log:
        for i in range(int(seconds * 20)):
            t = i * 50_000_000
            log.write(topics.RANGES, messages.laser_scan(np.full(90, 1.0 + 0.01 * i), t), t)
            log.write(topics.DEPTH, messages.depth_image(np.full((90, 160), 2.5), t), t)
            log.write(topics.ODOM, messages.odometry(t, x=0.1 * i, y=-0.2, yaw=0.4, vx=1.0,
                                                     vy=0.1, wz=-0.3), t)
        log.set_outcome({"completed": True, "t_end": seconds})


def test_round_trip_of_values_and_metadata(tmp_path: Path) -> None:
    path = tmp_path / "s0__goal_seek.mcap"
    _write(path)
    assert path.exists()
    assert not path.with_name(path.name + ".partial").exists()
    log = read_log(path, topics_wanted=[topics.RANGES, topics.DEPTH, topics.ODOM])
    assert not log.truncated
    assert log.run_meta()["seed"] == 7
    assert log.run_meta()["start"] == [0.0, 0.0, 0.0]
    assert log.outcome() == {"completed": True, "t_end": 3.0}
    assert log.scene() == {"scene_id": "s0"}
    t, ranges = decode_scans(log.messages[topics.RANGES])
    assert ranges.shape == (60, 90)
    np.testing.assert_allclose(ranges[:, 0], 1.0 + 0.01 * np.arange(60), rtol=1e-6)
    np.testing.assert_array_equal(t, np.arange(60) * 50_000_000)
    _, depth = decode_depth_images(log.messages[topics.DEPTH])
    np.testing.assert_allclose(depth, 2.5, atol=1e-6)
    _, odom = decode_odometry(log.messages[topics.ODOM])
    np.testing.assert_allclose(odom[10], [1.0, -0.2, 0.4, 1.0, 0.1, -0.3], atol=1e-9)
    assert log.channels[topics.RANGES].rate_hz == pytest.approx(20.0)


def test_the_fast_message_path_writes_what_mcaps_own_writer_writes(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from mcap.writer import Writer

    from frtools.logs import writer

    # Small chunks, so that chunks also close on size between the one-second flushes.
    monkeypatch.setattr(writer, "CHUNK_BYTES", 100_000)
    fast = tmp_path / "fast" / "s0__goal_seek.mcap"
    slow = tmp_path / "slow" / "s0__goal_seek.mcap"
    with LogWriter(fast, run_meta={"scene_id": "s0"}) as log:
        assert log._writer is not None
        assert log._writer.fast  # this mcap release: the fast path is what runs
    _write(fast)

    def mcaps_add_message(self: writer._Writer, *args: Any, **kwargs: Any) -> None:
        with self._compressing():  # chunks closed on size: at the same level
            Writer.add_message(self, *args, **kwargs)

    monkeypatch.setattr(writer._Writer, "add_message", mcaps_add_message)
    _write(slow)
    assert fast.read_bytes() == slow.read_bytes()
    read = read_log(fast, topics_wanted=[topics.DEPTH])
    assert len(read.messages[topics.DEPTH]) == 60


def test_chunks_are_zstd_at_the_writers_level_and_mcap_is_left_as_it_was(
        tmp_path: Path) -> None:
    import mcap.writer
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from frtools.logs import writer

    path = tmp_path / "s0__goal_seek.mcap"
    _write(path)
    assert mcap.writer.zstandard is zstandard  # swapped only while a chunk is finished
    chunks = [r for r in StreamReader(open(path, "rb"), skip_magic=False,  # noqa: SIM115
                                      emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) >= 3  # one per second of log time
    level = zstandard.ZstdCompressor(level=writer.ZSTD_LEVEL)
    for chunk in chunks:
        assert chunk.compression == "zstd"
        raw = zstandard.ZstdDecompressor().decompress(chunk.data,
                                                      max_output_size=chunk.uncompressed_size)
        assert len(raw) == chunk.uncompressed_size
        assert level.compress(raw) == chunk.data
        assert zstandard.compress(raw) != chunk.data  # not mcap's default level 3


def test_a_failed_run_keeps_its_partial_name(tmp_path: Path) -> None:
    path = tmp_path / "s1__goal_seek.mcap"

    def crash() -> None:
        with LogWriter(path, run_meta={"scene_id": "s1"}) as log:
            log.write(topics.ODOM, messages.odometry(0, x=0, y=0, yaw=0, vx=0, vy=0, wz=0), 0)
            raise RuntimeError("simulator crashed")

    with pytest.raises(RuntimeError, match="simulator crashed"):
        crash()
    partial = path.with_name(path.name + ".partial")
    assert not path.exists()
    assert partial.exists()
    assert read_log(partial).channels[topics.ODOM].count == 1


def test_a_cut_file_reads_up_to_its_last_complete_chunk(tmp_path: Path) -> None:
    path = tmp_path / "s0__goal_seek.mcap"
    _write(path, seconds=6.0)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = read_log(cut, topics_wanted=[topics.RANGES])
    assert log.truncated
    # Chunks are flushed every second of log time: at most ~1 s (+ the torn chunk) is lost.
    assert 6.0 * 0.6 - 2.0 <= log.last_ns / 1e9 <= 6.0
    assert log.run_meta()["scene_id"] == "s0"


def test_a_topic_of_the_wrong_type_is_refused(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="/odom must be nav_msgs/msg/Odometry"), \
            LogWriter(tmp_path / "x.mcap", run_meta={}) as log:
        log.write(topics.ODOM, messages.laser_scan(np.ones(90), 0), 0)


def test_not_an_mcap_file_is_named(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"hello world, not a log")
    with pytest.raises(LogError, match=r"bogus\.mcap: not an MCAP file"):
        read_log(bogus)
