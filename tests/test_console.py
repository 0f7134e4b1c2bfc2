"""Every command's console: plain, wide text when the output is not a terminal."""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np
import pytest

from frtools.cli import main
from frtools.console import PIPE_WIDTH, make_console
from frtools.logs import messages as M
from frtools.logs import topics as T
from frtools.logs.writer import LogWriter

SHA = hashlib.sha256(b"a robot bag").hexdigest()


def _robot_like_log(path: Path) -> Path:
    """A log whose run metadata carries a long value (a source sha256), as imported logs do."""
    meta = {"cohort": "robot", "scene_id": "bag-0", "stratum": "robot", "seed": None,
            "robot": "synthetic", "controller": "teleop", "source_sha256": SHA,
            "source_file": "/data/bags/2026-12-01/a_rather_long_folder_name/run_0001.bag"}
    with LogWriter(path, run_meta=meta) as log:
        for k in range(5):
            t = k * 50_000_000
            log.write(T.RANGES, M.laser_scan(np.full(90, 3.0), t), t)
            log.write(T.ODOM, M.odometry(t, x=0.0, y=0.0, yaw=0.0, vx=0.0, vy=0.0, wz=0.0), t)
        log.set_outcome({"completed": True})
    return path


@pytest.mark.parametrize("env", [{}, {"FORCE_COLOR": "1"}, {"TTY_COMPATIBLE": "1"}])
def test_captured_inspect_output_is_plain_and_unwrapped(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        env: dict[str, str]) -> None:
    monkeypatch.delenv("COLUMNS", raising=False)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    assert main(["inspect", str(_robot_like_log(tmp_path / "bag-0__teleop.mcap"))]) == 0
    out = capsys.readouterr().out
    assert "\x1b[" not in out
    (line,) = [ln for ln in out.splitlines() if "source_sha256" in ln]
    assert SHA in line  # the whole digest on one line, neither wrapped nor cut
    assert max(len(ln) for ln in out.splitlines()) <= PIPE_WIDTH
    assert any(len(ln) > 80 for ln in out.splitlines())


def test_columns_sets_the_width_of_non_terminal_output(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("COLUMNS", "40")
    console = make_console()
    assert console.width == 40
    assert not console.is_terminal
    console.print("x " * 30)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2  # 60 columns into 40
    assert max(len(ln) for ln in lines) == 40


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_terminal_gets_colour_unless_no_color(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TERM", "xterm-256color")
    monkeypatch.delenv("NO_COLOR", raising=False)
    monkeypatch.setattr("sys.stdout", _Tty())
    console = make_console()
    assert console.is_terminal
    assert console.color_system is not None
    assert not console.no_color
    monkeypatch.setenv("NO_COLOR", "1")
    assert make_console().no_color


def test_every_console_comes_from_the_factory() -> None:
    """One place decides width and colour: no module builds its own rich Console."""
    import frtools

    root = Path(frtools.__file__).parent
    offenders = [str(p.relative_to(root)) for p in root.rglob("*.py")
                 if p.name != "console.py" and "Console(" in p.read_text()]
    assert offenders == []
