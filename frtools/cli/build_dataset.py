"""`frtools build-dataset` (not built yet; see its issue)."""

from __future__ import annotations

from frtools.cli import app
from frtools.errors import UsageError


@app.command("build-dataset")
def build_dataset_command() -> None:
    """Not available yet in this version."""
    raise UsageError("'build-dataset' is not available yet in this version")
