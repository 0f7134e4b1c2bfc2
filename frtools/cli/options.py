"""Options shared by several commands, as Annotated aliases (one definition each)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

Seed = Annotated[int, typer.Option("--seed", help="Seed for every random choice of the run.")]
Workers = Annotated[int, typer.Option("--workers", min=1,
                                      help="Parallel worker processes (1 = in-process).")]
OutDir = Annotated[Path, typer.Option("--out", help="Output folder.")]
Executor = Annotated[str, typer.Option(
    "--executor", help="Where tasks run: local (this process or a process pool) or ray "
    "(pip install -e '.[ray]').")]
RayAddress = Annotated[str | None, typer.Option(
    "--ray-address", help="With --executor ray: a running cluster (auto, HOST:PORT); default "
    "starts Ray on this machine with --workers CPUs.")]
