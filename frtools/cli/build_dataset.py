"""`frtools build-dataset`: logs -> Parquet sample tables (frtools.dataset.build)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from frtools.cli import command
from frtools.cli.options import Executor, OutDir, RayAddress, Seed, Workers
from frtools.console import make_console


@command("build-dataset")
def build_dataset_command(
    train: Annotated[Path, typer.Option("--train", help="Folder of training logs (*.mcap), or "
                                        "the single pool that --val-fraction splits.")],
    out: OutDir,
    val: Annotated[Path | None, typer.Option("--val", help="Folder of validation logs "
                                             "(scene-disjoint from --train).")] = None,
    val_fraction: Annotated[float | None, typer.Option(
        "--val-fraction", help="Split the --train pool: this fraction of each stratum's scenes "
        "(by a stable hash of the scene id) goes to val.")] = None,
    samples_per_log: Annotated[int | None, typer.Option(
        "--samples-per-log", help="Anchors (and perception frames) drawn per log without "
        "replacement, seeded (the paper: 100); default all.")] = None,
    perception: Annotated[bool, typer.Option(
        "--perception", help="Also write perception/{train,val}: depth frames with their 11- "
        "and 90-ray geometric targets.")] = False,
    tolerance_ms: Annotated[float, typer.Option(
        "--tolerance-ms", help="Match messages to frame times within this many ms.")] = 10.0,
    skip_bad: Annotated[bool, typer.Option(
        "--skip-bad", help="Skip and count logs with a missing topic, wrong message type or "
        "bad metadata instead of failing.")] = False,
    seed: Seed = 0,
    workers: Workers = 1,
    executor: Executor = "local",
    ray_address: RayAddress = None,
) -> None:
    """Turn MCAP logs into Parquet sample tables and dataset.json (docs/format.md, section 5)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from frtools.dataset.build import build_dataset
    from frtools.dataset.options import BuildOptions

    options = BuildOptions(out=out, train=train, val=val, val_fraction=val_fraction,
                           samples_per_log=samples_per_log, perception=perception, seed=seed,
                           tolerance_ms=tolerance_ms, skip_bad=skip_bad, workers=workers,
                           executor=executor, ray_address=ray_address)
    options.validate()
    console = make_console(stderr=True)
    with Progress(TextColumn("logs"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("{task.description}"), console=console, transient=True,
                  disable=not console.is_terminal) as bar:
        task = bar.add_task("", total=None)

        def progress(done: int, total: int, log: str) -> None:
            bar.update(task, completed=done, total=total, description=log)

        manifest = build_dataset(options, progress=progress)
    train_s, val_s = manifest.splits["train"], manifest.splits["val"]
    edge = sum(n for reason, n in manifest.skipped_anchors.items()
               if reason.endswith((":before_log_start", ":after_log_end")))
    bad = sum(manifest.skipped_anchors.values()) - edge
    typer.echo(f"{out}: train {train_s.labels.samples} samples from {train_s.logs} logs, "
               f"val {val_s.labels.samples} from {val_s.logs}; anchors skipped: {edge} at log "
               f"edges, {bad} for bad or missing data; {len(manifest.skipped_logs)} logs "
               f"skipped, {len(manifest.truncated_logs)} truncated, "
               f"{len(manifest.damaged_logs)} with damaged chunks (their time ranges left out)")
