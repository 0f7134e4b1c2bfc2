"""`frtools inspect PATH`: a log (MCAP) or a dataset folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from frtools.cli import app
from frtools.errors import UsageError


@app.command("inspect")
def inspect_command(
    path: Annotated[Path, typer.Argument(help="A log (.mcap, .mcap.partial) or a dataset folder.")],
) -> None:
    """Summarise a log or a dataset and say what in it breaks the contract."""
    if path.is_dir():
        from frtools.dataset.inspect import inspect_dataset, render_dataset_summary

        render_dataset_summary(inspect_dataset(path))
        return
    if path.name.endswith((".mcap", ".mcap.partial")):
        from frtools.logs.inspect import inspect_log, render_log_summary

        render_log_summary(inspect_log(path))
        return
    raise UsageError(f"{path}: not a log (.mcap) or a dataset folder")
