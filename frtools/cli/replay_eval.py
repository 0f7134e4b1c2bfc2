"""`frtools replay-eval` (not built yet; see its issue)."""

from __future__ import annotations

from frtools.cli import app
from frtools.errors import UsageError


@app.command("replay-eval")
def replay_eval_command() -> None:
    """Not available yet in this version."""
    raise UsageError("'replay-eval' is not available yet in this version")
