"""`frtools train`: the FutureRay predictor (or, with --model perception, the depth-to-range
net) from a dataset folder's Parquet tables."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from frtools.cli import command
from frtools.cli.options import OutDir
from frtools.console import make_console
from frtools.errors import UsageError
from frtools.paths import check_out_dir


@command("train")
def train_command(
    dataset: Annotated[Path, typer.Argument(help="Dataset folder (dataset.json, train/, val/).")],
    out: OutDir,
    epochs: Annotated[int | None, typer.Option("--epochs", help="Maximum epochs [40].")] = None,
    patience: Annotated[int | None, typer.Option(
        "--patience", help="Early stopping: epochs without a lower validation loss [8].")] = None,
    batch_size: Annotated[int | None, typer.Option(
        "--batch-size", help="Minibatch size [256; perception 128].")] = None,
    lr: Annotated[float | None, typer.Option(
        "--lr", help="Adam learning rate [2e-4; perception 1e-3].")] = None,
    lr_schedule: Annotated[str | None, typer.Option(
        "--lr-schedule", help="constant (the paper) or cosine: each epoch's rate annealed "
        "from --lr towards 0 by the last epoch; metrics.jsonl records it as lr \\[constant].")]
    = None,
    device: Annotated[str | None, typer.Option(
        "--device", help="auto (cuda when available), cpu or cuda \\[auto].")] = None,
    seed: Annotated[int | None, typer.Option(
        "--seed", help="Seed of the initial weights and the shuffles [0].")] = None,
    resume: Annotated[bool, typer.Option(
        "--resume", help="Continue from OUT/last.pt (same dataset and settings).")] = False,
    model: Annotated[str, typer.Option(
        "--model", help="predictor (FutureRay) or perception (depth-to-range).")] = "predictor",
    config: Annotated[Path | None, typer.Option(
        "--config", help="TOML file whose \\[train] table sets defaults (pipelines/train.toml).")]
    = None,
) -> None:
    """Train a model; write config.json, metrics.jsonl, best.pt, last.pt and best.onnx to OUT."""
    from frtools.train.config import MODELS, build_config

    if model not in MODELS:
        raise UsageError(f"--model {model!r}: must be one of {', '.join(MODELS)}")
    check_out_dir(out)
    cfg = build_config(dataset=dataset, out=out, model=model, toml_path=config, overrides={
        "epochs": epochs, "patience": patience, "batch_size": batch_size, "lr": lr,
        "lr_schedule": lr_schedule, "device": device, "seed": seed, "resume": resume or None})
    if model == "perception":
        try:
            from frtools.train.perception import train_perception
        except ImportError as err:
            raise UsageError("--model perception: the perception trainer "
                             "(frtools.train.perception) is not available in this version") \
                from err
        summary = train_perception(cfg, toml_path=config)
        typer.echo(json.dumps(summary, indent=2, sort_keys=True, default=str))
        return

    from frtools.train.loop import train_predictor

    result = train_predictor(cfg)
    _print_figures(result.metrics, best_epoch=result.best_epoch, epochs_run=result.epochs_run,
                   risk_threshold=result.risk_threshold, out=result.out)


def _print_figures(metrics: dict[str, Any], *, best_epoch: int, epochs_run: int,
                   risk_threshold: float, out: Path) -> None:
    """The best epoch's validation figures beside the paper's (section 5)."""
    from rich.table import Table

    from frtools.train.metrics import PAPER_FIGURES

    def show(key: str, value: Any) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "n/a"
        return f"{value:.1%}" if "trigger" in key or "sens" in key else f"{value:.3f} m"

    # The same figures for persistence (the current field repeated), which train wrote into
    # summary.json: the baseline a forecast has to beat.
    try:
        baseline = json.loads((out / "summary.json").read_text()).get("persistence", {})
    except (OSError, ValueError):
        baseline = {}
    table = Table(title=f"validation, best epoch {best_epoch} of {epochs_run} ({out})")
    table.add_column("figure")
    table.add_column("this run", justify="right")
    table.add_column("persistence", justify="right")
    table.add_column("paper", justify="right")
    names = {"val/mae_all": "MAE, all entries", "val/mae_first3": "MAE, first 3 steps",
             "val/mae_center_min": "MAE, center minimum", "val/trigger_sens":
             "trigger sensitivity", "val/trigger_spec": "trigger specificity"}
    for key, paper in PAPER_FIGURES.items():
        table.add_row(names[key], show(key, metrics.get(key)), show(key, baseline.get(key)),
                      show(key, paper))
    auroc = metrics.get("val/risk_auroc")
    table.add_row("risk AUROC", "n/a" if auroc is None or math.isnan(auroc) else f"{auroc:.3f}",
                  "-", "-")
    table.add_row("risk threshold (static FP <= 1%)", f"{risk_threshold:.3f}", "-", "-")
    make_console().print(table)
