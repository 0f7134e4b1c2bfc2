"""`frtools train` (not built yet; see its issue)."""

from __future__ import annotations

from frtools.cli import app
from frtools.errors import UsageError


@app.command("train")
def train_command() -> None:
    """Not available yet in this version."""
    raise UsageError("'train' is not available yet in this version")
