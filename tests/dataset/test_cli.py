"""`frtools build-dataset` and `frtools inspect DATASET` from the command line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from frtools import constants as C
from frtools.cli import main
from frtools.dataset.io import read_manifest
from frtools.errors import DatasetError

Kit = type  # the `kit` fixture (tests/dataset/conftest.py)


@pytest.mark.parametrize("command", ["build-dataset", "inspect"])
def test_help(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert "Usage" in out
    if command == "build-dataset":
        for option in ("--train", "--val", "--val-fraction", "--samples-per-log", "--workers",
                       "--perception", "--seed", "--tolerance-ms", "--skip-bad", "--out"):
            assert option in out


def test_build_then_inspect(kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]
                            ) -> None:
    for split, n in (("train", 3), ("val", 1)):
        for i in range(n):
            kit.write_log(tmp_path / f"runs/{split}/{split}-{i}__x.mcap",
                          obs=kit.uniform(40, 1.2 + i), gt=kit.uniform(40, 1.2 + i),
                          meta={"stratum": "dynamic"})
    code = main(["build-dataset", "--train", str(tmp_path / "runs/train"), "--val",
                 str(tmp_path / "runs/val"), "--out", str(tmp_path / "ds"),
                 "--samples-per-log", "10", "--seed", "3"])
    out = capsys.readouterr().out
    assert code == 0
    assert "train 30 samples from 3 logs, val 10 from 1" in out
    manifest = read_manifest(tmp_path / "ds")
    assert manifest["options"]["samples_per_log"] == 10
    assert manifest["options"]["seed"] == 3
    assert main(["inspect", str(tmp_path / "ds")]) == 0
    out = capsys.readouterr().out
    assert f"schema_version {C.SCHEMA_VERSION}" in out
    assert "dynamic" in out
    assert "/frtools/ranges_gt:after_log_end │      40" in out  # 4 logs x the last 10 frames
    assert "future min / sample" in out
    assert "33.3%" in out  # the 1.2 m val log encounters


@pytest.mark.parametrize(("args", "message", "code"), [
    (["--train", "{tmp}/nope", "--out", "{tmp}/ds"], "--train {tmp}/nope: not a folder", 2),
    (["--train", "{tmp}/runs", "--out", "{tmp}/ds", "--val", "{tmp}/runs", "--val-fraction",
      "0.2"], "--val and --val-fraction exclude each other", 2),
    (["--train", "{tmp}/runs", "--out", "{tmp}/ds", "--tolerance-ms", "30"],
     "--tolerance-ms 30.0: must be in (0, 25) so that frames 50 ms apart stay distinct", 2),
    (["--train", "{tmp}/runs", "--out", "{tmp}/ds"],
     "{tmp}/runs/b__x.mcap: missing required topic /odom (nav_msgs/msg/Odometry)", 1),
])
def test_errors_are_one_line(kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                             args: list[str], message: str, code: int) -> None:
    kit.write_log(tmp_path / "runs/a__x.mcap", obs=kit.uniform(30, 3.0))
    kit.write_log(tmp_path / "runs/b__x.mcap", obs=kit.uniform(30, 3.0), skip_topics=("/odom",))
    argv = ["build-dataset", *(a.format(tmp=tmp_path) for a in args)]
    assert main(argv) == code
    err = capsys.readouterr().err
    assert err == f"frtools: error: {message.format(tmp=tmp_path)}\n"
    assert not (tmp_path / "ds").exists()


def test_inspect_of_a_folder_that_is_not_a_dataset(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(tmp_path)]) == 1
    assert capsys.readouterr().err == (f"frtools: error: {tmp_path}/dataset.json: missing; "
                                       "not a finished dataset\n")


def test_killed_build_leaves_nothing_that_looks_finished(kit: Kit, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for i in range(3):
        kit.write_log(runs / f"a{i}__x.mcap", obs=kit.uniform(40, 3.0), gt=kit.uniform(40, 3.0))
    # The last log is a FIFO nobody writes to: the build blocks there, with the others done.
    os.mkfifo(runs / "z__x.mcap")
    proc = subprocess.Popen([sys.executable, "-m", "frtools", "build-dataset", "--train",
                             str(runs), "--out", str(tmp_path / "ds")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        building: list[Path] = []
        while time.monotonic() < deadline and not building:
            building = [p for p in tmp_path.glob(".ds.building-*") if (p / "train").is_dir()]
            time.sleep(0.05)
        assert building, "the build never started"
        time.sleep(0.3)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert not (tmp_path / "ds").exists()
    assert not (building[0] / "dataset.json").exists()
    with pytest.raises(DatasetError, match="not a finished dataset"):
        read_manifest(tmp_path / "ds")
    # The next build clears the dead build's folder.
    (runs / "z__x.mcap").unlink()
    kit.build(tmp_path / "ds", runs)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".ds")] == []
