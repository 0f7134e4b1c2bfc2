"""staged_folder: an output folder is built in a hidden sibling and renamed into place whole
(build-dataset, replay-eval), or not at all."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from frtools.paths import staged_folder


def test_a_finished_folder_replaces_the_old_one_whole(tmp_path: Path) -> None:
    out = tmp_path / "report"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with staged_folder(out) as tmp:
        assert tmp.parent == tmp_path
        assert tmp.name.startswith(".report.building-")
        (tmp / "new.txt").write_text("new")
        assert (out / "old.txt").read_text() == "old"  # untouched until the block completes
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["report"]  # no staging, no moved-aside copy


def test_a_failed_build_leaves_the_old_folder_and_no_made_parents(tmp_path: Path) -> None:
    out = tmp_path / "report"
    out.mkdir()
    (out / "old.txt").write_text("old")
    def build_half(folder: Path) -> None:
        with staged_folder(folder) as tmp:
            (tmp / "part.txt").write_text("part")
            raise RuntimeError("half way")

    with pytest.raises(RuntimeError, match="half way"):
        build_half(out)
    assert [p.name for p in out.iterdir()] == ["old.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["report"]
    deep = tmp_path / "a" / "b" / "ds"
    with pytest.raises(RuntimeError), staged_folder(deep):
        raise RuntimeError("failed")
    assert [p.name for p in tmp_path.iterdir()] == ["report"]  # a/ and a/b/ removed again


def test_a_dead_runs_staging_folder_is_cleared(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    stale = tmp_path / f".ds.building-{dead}"
    stale.mkdir()
    (stale / "part-00000.parquet").write_text("left by a killed build")
    with staged_folder(tmp_path / "ds") as tmp:
        (tmp / "dataset.json").write_text("{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
