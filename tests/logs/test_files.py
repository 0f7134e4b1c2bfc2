"""find_logs: the walk build-dataset and replay-eval share (partials, superseded ones, inputs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from frtools.logs import LogWriter, messages, topics
from frtools.logs.files import find_logs


def _log(path: Path) -> Path:
    """A one-message log, written by LogWriter (complete: `path`)."""
    with LogWriter(path, run_meta={"scene_id": path.stem, "seed": 0,
                                   "start": [0.0, 0.0, 0.0]}) as log:
        log.write(topics.RANGES, messages.laser_scan(np.full(90, 2.0), 0), 0)
    return path


def test_partials_are_logs_unless_superseded_by_their_complete_log(tmp_path: Path) -> None:
    a = _log(tmp_path / "b" / "a.mcap")
    killed = _log(tmp_path / "c.mcap").rename(tmp_path / "c.mcap.partial")
    stale = _log(tmp_path / "b" / "x.mcap").rename(tmp_path / "b" / "a.mcap.partial")
    (tmp_path / "notes.txt").write_text("not a log")

    found = find_logs(tmp_path)
    assert found.logs == [a, killed]            # sorted; the superseded partial left out
    assert found.superseded == [stale]
    assert found.missing == []
    kept = find_logs([tmp_path], keep_superseded=True)
    assert kept.logs == [a, stale, killed]
    assert kept.superseded == [stale]


def test_files_and_folders_each_once_and_missing_inputs_reported(tmp_path: Path) -> None:
    a = _log(tmp_path / "a.mcap")
    b = _log(tmp_path / "sub" / "b.mcap")
    found = find_logs([b, tmp_path, tmp_path / "gone", a])
    assert found.logs == [a, b]
    assert found.missing == [tmp_path / "gone"]
    assert find_logs(tmp_path / "sub").logs == [b]
