"""build-dataset on damaged logs (a chunk that fails its CRC) and on logs that break the
contract's hard rules: the damaged second is left out and recorded, the others are refused."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools import constants as C
from frtools.cli import main
from frtools.dataset.io import read_manifest, read_split
from frtools.errors import LogError
from frtools.logs import LogWriter, topics
from frtools.logs.reader import read_log

Kit = type  # the `kit` fixture (tests/dataset/conftest.py)
N = 100  # 5 s: one-second chunks


def _frames(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """(frame index of each row, its history (R, 5, 90)) of a built train split."""
    table = read_split(folder, "train")
    history = np.stack([np.stack(h) for h in table.column("history").to_pylist()])
    return table.column("t_ns").to_numpy() // C.DT_NS, history


@pytest.mark.parametrize("mode", ["bit", "bytes16"])
def test_anchors_near_a_damaged_chunk_are_left_out_and_recorded(
        kit: Kit, logs_dir: Path, tmp_path: Path, damage: Any, mode: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(4)
    obs = rng.uniform(0.5, 5.0, (N, C.J))
    path = kit.write_log(logs_dir / "s__x.mcap", obs=obs, gt=kit.uniform(N, 3.0))
    whole = kit.build(tmp_path / "whole", logs_dir)
    span = damage.chunk(path, 2, mode=mode)  # log time 2.00 .. 3.00 s
    assert (span.start_ns, span.end_ns) == (2 * 10**9, 3 * 10**9)

    manifest = kit.build(tmp_path / "ds", logs_dir)
    record = manifest.logs[0]
    assert manifest.damaged_logs == ["s__x.mcap"]
    assert manifest.skipped_logs == []
    assert len(record.damaged_chunks) == 1
    assert "(2.00..3.00 s of log time): its records fail the chunk's CRC check" in \
        record.damaged_chunks[0]
    # Frames 2.05 .. 3.00 s were in the chunk; anchors 1.50 .. 3.20 s have a window
    # (t - 0.2 s .. t + 0.5 s, +-10 ms) that reaches into it.
    assert record.samples.candidates == N - 20
    assert record.samples.skipped == {"/frtools/ranges:before_log_start": 4,
                                      "/frtools/ranges_gt:after_log_end": 10,
                                      "log:damaged_chunk": 15}
    frames, history = _frames(tmp_path / "ds")
    assert frames.tolist() == [*range(4, 30), *range(65, 90)]
    # The rows that remain are exactly the undamaged build's rows of those anchors.
    whole_frames, whole_history = _frames(tmp_path / "whole")
    assert whole.damaged_logs == []
    assert whole_frames.tolist() == list(range(4, 90))
    np.testing.assert_array_equal(history, whole_history[np.isin(whole_frames, frames)])
    assert read_manifest(tmp_path / "ds")["damaged_logs"] == ["s__x.mcap"]

    assert main(["build-dataset", "--train", str(logs_dir), "--out", str(tmp_path / "cli")]) == 0
    out = capsys.readouterr().out
    assert "15 for bad or missing data" in out
    assert "1 with damaged chunks" in out
    assert main(["inspect", str(tmp_path / "cli")]) == 0
    assert "damaged log s__x.mcap: damaged chunk at byte" in capsys.readouterr().out


@pytest.mark.parametrize(("log", "problem"), [
    ({"obs": np.full((N, 45), 3.0, np.float32)},
     "topic /frtools/ranges: scan at t=0 ns has 45 rays, expected 90"),
    ({"meta": {"schema_version": "999"}},
     f"frtools.run.schema_version 999 is unknown; this frtools reads {C.SCHEMA_VERSION}"),
    ({"meta": {"stratum": "lunar"}},
     "frtools.run.stratum 'lunar' is not one of static, dynamic, high_dynamic, robot"),
])
def test_logs_that_inspect_calls_unusable_are_refused(kit: Kit, logs_dir: Path, tmp_path: Path,
                                                      log: dict[str, Any], problem: str) -> None:
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(N, 3.0))
    bad = kit.write_log(logs_dir / "b__x.mcap", **{"obs": kit.uniform(N, 3.0), **log})
    with pytest.raises(LogError, match=f"^{bad}: {problem}$".replace("(", r"\(")):
        kit.build(tmp_path / "ds", logs_dir)
    manifest = kit.build(tmp_path / "ds", logs_dir, skip_bad=True)
    assert [(s.path, s.reason) for s in manifest.skipped_logs] == [("b__x.mcap",
                                                                    f"{bad}: {problem}")]
    assert [r.path for r in manifest.logs] == ["a__x.mcap"]


def _short_scans(path: Path, kit: Kit) -> Path:
    """A good log, then the same log with every /frtools/ranges message replaced by a 20-byte
    CDR payload (header and frame id only, no scan fields)."""
    good = kit.write_log(path.with_name("good.mcap"), obs=kit.uniform(N, 3.0))
    log = read_log(good, topics_wanted=None)
    with LogWriter(path, run_meta=log.run_meta()) as out:
        for topic, payloads in sorted(log.messages.items()):
            typename = log.channels[topic].typename
            for t_ns, data in payloads:
                if topic == topics.RANGES:
                    stamp = struct.pack("<iII", t_ns // 10**9, t_ns % 10**9, 4)
                    data = b"\x00\x01\x00\x00" + stamp + b"map\x00"
                out.write_raw(topic, typename, data, t_ns)
    good.unlink()
    return path


SHORT = "topic /frtools/ranges: scan at t=0 ns does not decode as a LaserScan (unpack_from"


def test_a_scan_too_short_to_decode_is_refused_or_skipped(
        kit: Kit, logs_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(N, 3.0))
    bad = _short_scans(logs_dir / "b__x.mcap", kit)
    with pytest.raises(LogError) as caught:
        kit.build(tmp_path / "ds", logs_dir)
    assert str(caught.value).startswith(f"{bad}: {SHORT}")
    manifest = kit.build(tmp_path / "ds", logs_dir, skip_bad=True)
    assert [r.path for r in manifest.logs] == ["a__x.mcap"]
    assert [s.path for s in manifest.skipped_logs] == ["b__x.mcap"]
    assert manifest.skipped_logs[0].reason.startswith(f"{bad}: {SHORT}")
    assert read_manifest(tmp_path / "ds")["skipped_logs"][0]["path"] == "b__x.mcap"
    assert main(["build-dataset", "--train", str(logs_dir), "--out", str(tmp_path / "cli")]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"frtools: error: {bad}: {SHORT}")
    assert err.count("\n") == 1


def test_a_failed_build_leaves_no_new_parent_folders(
        kit: Kit, logs_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = kit.write_log(logs_dir / "b__x.mcap", obs=kit.uniform(N, 3.0),
                        skip_topics=("/odom",))
    out = tmp_path / "new" / "deep" / "ds"
    with pytest.raises(LogError, match=f"^{bad}: missing required topic /odom"):
        kit.build(out, logs_dir)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    assert main(["build-dataset", "--train", str(logs_dir), "--out", str(out)]) == 1
    assert capsys.readouterr().err == (f"frtools: error: {bad}: missing required topic /odom "
                                       "(nav_msgs/msg/Odometry)\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    # A folder that already existed stays, with what was in it; only the new ones go.
    (tmp_path / "kept").mkdir()
    (tmp_path / "kept" / "notes.txt").write_text("mine")
    assert main(["build-dataset", "--train", str(logs_dir), "--out",
                 str(tmp_path / "kept" / "a" / "ds")]) == 1
    assert [p.name for p in (tmp_path / "kept").iterdir()] == ["notes.txt"]
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(N, 3.0))
    assert kit.build(out, logs_dir, skip_bad=True).logs[0].path == "a__x.mcap"
    assert (out / "dataset.json").is_file()
