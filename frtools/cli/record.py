"""`frtools record` (being built: see issue 2)."""

from __future__ import annotations

from frtools.cli import app
from frtools.errors import UsageError


@app.command("record")
def record_command() -> None:
    """Not available yet in this version."""
    raise UsageError("'record' is not available yet in this version")
