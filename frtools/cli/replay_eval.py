"""`frtools replay-eval`: the paper's metrics, tables and figures from logs
(frtools.evaluate.replay_eval)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from frtools.cli import command
from frtools.cli.options import OutDir, Seed, Workers
from frtools.errors import UsageError
from frtools.paths import check_out_dir


def _forecaster_list(text: str) -> tuple[str, ...]:
    from frtools.planner.forecasters import FORECASTERS

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in FORECASTERS]
    if unknown:
        raise UsageError(f"--forecasters: unknown {', '.join(unknown)} "
                         f"(choose from {', '.join(FORECASTERS)})")
    return names


@command("replay-eval")
def replay_eval_command(
    inputs: Annotated[list[Path], typer.Argument(help="Folders of logs (*.mcap, searched "
                                                 "recursively) or log files.")],
    out: OutDir,
    model: Annotated[Path | None, typer.Option(
        "--model", help="FutureRay checkpoint (best.pt or best.onnx) for the futureray "
        "forecaster.")] = None,
    forecasters: Annotated[str, typer.Option(
        "--forecasters", help="Comma-separated forecasters for the open-loop and planner "
        "replays.")] = "persistence,kalman,futureray,oracle",
    reference: Annotated[str | None, typer.Option(
        "--reference", help="Method that differences are taken against (a method key such as "
        "planner-futureray, or a forecaster name); '' for none. A name the logs do not have "
        "is an error. Default: the FutureRay method if the logs have one, else the "
        "non-privileged method with the highest completion.", show_default=False)] = None,
    bootstrap: Annotated[int, typer.Option("--bootstrap", min=100,
                                           help="Paired bootstrap draws.")] = 50_000,
    tick: Annotated[list[str] | None, typer.Option(
        "--tick", help="A Figure 3(a) heatmap tick, LOG@SECONDS (log name or scene id); "
        "repeatable. Default: the ticks where the center range closes the most.")] = None,
    no_replay: Annotated[bool, typer.Option(
        "--no-replay", help="Closed-loop tables only (skip forecast and planner replay).")]
    = False,
    seed: Seed = 0,
    workers: Workers = 1,
) -> None:
    """Closed-loop outcomes (Table I), bootstrap differences, forecast and planner replay, and
    the figures, written to OUT/report.md with metrics.json and CSV files."""
    from frtools.evaluate.replay_eval import run_replay_eval
    from frtools.evaluate.result import ReplayEvalConfig, parse_tick
    from frtools.evaluate.tables import table1_text

    check_out_dir(out)
    if model is not None and not model.exists():
        raise UsageError(f"--model {model}: no such file")
    config = ReplayEvalConfig(inputs=tuple(inputs), out=out, model=model,
                              forecasters=_forecaster_list(forecasters),
                              reference=reference, bootstrap=bootstrap, seed=seed,
                              forecast_replay=not no_replay, workers=workers,
                              ticks=tuple(parse_tick(t) for t in tick or ()))
    result = run_replay_eval(config)
    if result.summaries:
        typer.echo(table1_text(result.summaries))
        if result.seeds is not None:
            from frtools.evaluate.seeds import seed_label

            seeds = ", ".join(map(seed_label, result.seeds.seeds))
            typer.echo(f"pooled over simulator seeds {seeds} ({len(result.seeds.changed)} "
                       "paired conclusions change between seeds; per seed in report.md)")
        if any(s.privileged for s in result.summaries):
            typer.echo("[privileged]: reads simulator state; an upper bound, not a method.")
    if result.paired is not None:
        for method, scenes in result.paired.unpaired.items():
            if scenes:
                typer.echo(f"unpaired: {method} ran {len(scenes)} scenes another method did not "
                           f"({', '.join(scenes[:5])}{', ...' if len(scenes) > 5 else ''}); "
                           "left out of every paired number", err=True)
    for note in result.notes:
        typer.echo(f"note: {note}")
    if result.skipped:
        typer.echo(f"{len(result.skipped)} logs left out (reasons in {out / 'report.md'})",
                   err=True)
    typer.echo(f"{out / 'report.md'}: {len(result.episodes)} episodes from "
               f"{len(result.logs)} logs in {result.timings_s.get('total_s', 0.0):.1f} s")
