"""The one place a rich Console is made, so every command prints alike to a terminal and a pipe.

On a terminal rich decides the width and colours (NO_COLOR turns colour off). Anywhere else (a
pipe, a file, a test's captured output) the text is plain, with no escape codes whatever
FORCE_COLOR or TTY_COMPATIBLE say, and PIPE_WIDTH columns wide (or $COLUMNS when set), so a
sha256 or a table row stays on one line for grep and diff.
"""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console

PIPE_WIDTH = 160
"""Columns of output that is not a terminal (unless $COLUMNS says otherwise)."""


def _isatty(stream: object) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty()) if callable(isatty) else False
    except ValueError:  # a closed stream (end of a test run) is no terminal
        return False


def pipe_width() -> int:
    """Width of non-terminal output: $COLUMNS if it is a positive number, else PIPE_WIDTH."""
    columns = os.environ.get("COLUMNS", "")
    return int(columns) if columns.isdigit() and int(columns) > 0 else PIPE_WIDTH


def make_console(*, stderr: bool = False, quiet: bool = False,
                 highlight: bool = False) -> Console:
    """A rich Console on stdout (or stderr): plain and PIPE_WIDTH wide unless it is a terminal.

    The stream is looked up now, so a console made inside a command writes where sys.stdout
    points then (a test's capture included).
    """
    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    if _isatty(stream):
        return Console(stderr=stderr, quiet=quiet, highlight=highlight,
                       no_color=os.environ.get("NO_COLOR", "") != "")
    return Console(stderr=stderr, quiet=quiet, highlight=highlight, force_terminal=False,
                   force_interactive=False, color_system=None, no_color=True,
                   width=pipe_width())


__all__ = ["PIPE_WIDTH", "make_console", "pipe_width"]
