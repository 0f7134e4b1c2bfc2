"""`frtools inspect PATH`: a log (MCAP) or a dataset folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from frtools.cli import command
from frtools.errors import LogError, UsageError


@command("inspect")
def inspect_command(
    path: Annotated[Path, typer.Argument(help="A log (.mcap, .mcap.partial) or a dataset folder.")],
) -> None:
    """Summarise a log or a dataset and say what in it breaks the contract.

    Exits 1 for a log with damaged chunks or one that build-dataset and replay-eval refuse, so
    `frtools inspect LOG && ...` stops there; a truncated log or an off-rate topic is listed
    and exits 0 (the other verbs use what it holds).
    """
    if path.is_dir():
        from frtools.dataset.inspect import inspect_dataset, render_dataset_summary

        render_dataset_summary(inspect_dataset(path))
        return
    if path.name.endswith((".mcap", ".mcap.partial")):
        from frtools.logs.inspect import inspect_log, render_log_summary

        summary = inspect_log(path)
        render_log_summary(summary)
        refused = [chunk.describe() for chunk in summary.damaged] + summary.unusable
        if refused:
            more = f" (and {len(refused) - 1} more problem(s) above)" if len(refused) > 1 else ""
            raise LogError(f"{path}: {refused[0]}{more}")
        return
    raise UsageError(f"{path}: not a log (.mcap) or a dataset folder")
