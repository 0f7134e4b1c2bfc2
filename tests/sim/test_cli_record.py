"""`frtools record` from the command line: a run, its help, and bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from frtools.cli import main


def test_record_help_lists_the_options(capsys) -> None:
    assert main(["record", "--help"]) == 0
    out = capsys.readouterr().out
    for option in ("--cohort", "--split", "--out", "--robot", "--scenes", "--workers",
                   "--seed", "--controller", "--stop-on-collision"):
        assert option in out


def test_inspect_help(capsys) -> None:
    assert main(["inspect", "--help"]) == 0
    assert "breaks the contract" in capsys.readouterr().out


def test_record_writes_logs_and_says_where(tmp_path, capsys) -> None:
    out = tmp_path / "runs"
    code = main(["record", "--cohort", "demo", "--split", "val", "--out", str(out),
                 "--robot", "base", "--scenes", "3:4", "--seed", "2"])
    assert code == 0
    captured = capsys.readouterr()
    assert "recorded 1 log in" in captured.out
    assert str(out) in captured.out
    assert "demo-val-0003" in captured.err  # the per-scene outcome line
    assert [p.name for p in out.iterdir()] == ["demo-val-0003__goal_seek.mcap"]


def test_the_default_robot_is_the_papers_go1(tmp_path, capsys) -> None:
    from frtools.logs import read_log

    out = tmp_path / "runs"
    assert main(["record", "--cohort", "demo", "--split", "val", "--out", str(out),
                 "--scenes", "3:4", "--seed", "2"]) == 0
    capsys.readouterr()
    (log,) = out.iterdir()
    assert read_log(log).run_meta()["robot"] == "go1"


@pytest.mark.parametrize(("args", "message"), [
    (["--cohort", "nope", "--split", "val"], "unknown cohort 'nope' (known: paper, demo)"),
    (["--cohort", "demo", "--split", "test"],
     "unknown split 'test' (known: train, val, tune, bench)"),
    (["--cohort", "demo", "--split", "val", "--scenes", "2:9"],
     "--scenes 2:9 is outside demo/val (it has 4 scenes: 0:4 at most)"),
    (["--cohort", "demo", "--split", "val", "--scenes", "x"],
     "--scenes 'x': expected START:STOP, e.g. 0:20"),
    (["--cohort", "demo", "--split", "val", "--robot", "tank"],
     "unknown robot 'tank' (known: go2, go1, base)"),
    (["--cohort", "demo", "--split", "val", "--controller", "planner"],
     "--controller planner needs --forecaster (persistence, kalman, futureray or oracle)"),
])
def test_bad_input_is_one_line_and_a_nonzero_exit(tmp_path, capsys, args, message) -> None:
    code = main(["record", *args, "--out", str(tmp_path / "o"), "--robot", "base"]
                if "--robot" not in args else ["record", *args, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip().splitlines() == [f"frtools: error: {message}"]


def test_unwritable_output_folder(tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    env = {**os.environ, "FRTOOLS_DEBUG": ""}
    proc = subprocess.run([sys.executable, "-m", "frtools", "record", "--cohort", "demo",
                           "--split", "val", "--robot", "base", "--out", str(blocker / "runs")],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "Traceback" not in proc.stderr
    assert lines == [f"frtools: error: --out {blocker / 'runs'}: {blocker} is a file, not a folder"]
    assert not list(Path(tmp_path).glob("**/*.mcap*"))


def test_ctrl_c_in_a_command_is_one_line_and_exit_130(tmp_path, capsys, monkeypatch) -> None:
    def interrupted(*_args: object, **_kwargs: object) -> None:
        raise KeyboardInterrupt

    # Typer turns a KeyboardInterrupt into a silent exit 130 (older releases: "Aborted!", 1).
    monkeypatch.setattr("frtools.sim.record.record_cohort", interrupted)
    code = main(["record", "--cohort", "demo", "--split", "val", "--robot", "base", "--out",
                 str(tmp_path / "runs")])
    assert (code, capsys.readouterr().err) == (130, "frtools: interrupted\n")


def test_sigint_while_recording_leaves_only_a_partial_log(tmp_path) -> None:
    out = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "frtools", "record", "--cohort", "demo",
                             "--split", "val", "--robot", "base", "--scenes", "0:1",
                             "--realtime", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "FRTOOLS_DEBUG": ""})
    deadline = time.monotonic() + 120
    while not list(out.glob("*.partial")) and proc.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)  # --realtime: the episode runs for seconds more, so this lands inside it
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    # 130, or death by SIGINT itself: depending on where the interrupt landed, CPython may end
    # the process with the signal at exit (its exit_sigint) although main() handled it and
    # printed its line (seen in about half of the runs here); a shell reports both as 130.
    assert proc.returncode in (130, -signal.SIGINT), err
    assert err.splitlines()[-1] == "frtools: interrupted"
    assert "Traceback" not in err
    assert "Aborted" not in err
    assert [p.name for p in out.iterdir()] == ["demo-val-0000__goal_seek.mcap.partial"]
