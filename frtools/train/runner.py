"""The skeleton both trainers share (the predictor's, frtools/train/loop.py, and the perception
net's, frtools/train/perception/loop.py): the device, early stopping on the validation loss,
each epoch's learning rate, the checks before a resume, metrics.jsonl, and the progress display.

The trainers differ in their data, model, loss, figures and checkpoint contents; what is here is
what a training run is, whichever net it trains.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from frtools.errors import TrainError
from frtools.train.config import DEVICES, scheduled_lr


def resolve_device(name: str) -> torch.device:
    """`auto` -> cuda when available, else cpu; TrainError for cuda without a GPU or a name
    outside DEVICES."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainError("--device cuda: no CUDA device is available to torch")
    if name not in DEVICES:
        raise TrainError(f"--device {name!r}: must be one of {', '.join(DEVICES)}")
    return torch.device(name)


@dataclass
class EarlyStopping:
    """Early stopping on the validation loss: stop after `patience` epochs without a lower one.

    A NaN loss never counts as lower, so a diverged run stops instead of saving NaN weights.
    """

    patience: int
    best_loss: float = math.inf
    best_epoch: int = -1
    """The epoch of best_loss; the value given here until an epoch has improved on infinity."""
    bad_epochs: int = 0

    def update(self, loss: float, *, epoch: int) -> bool:
        """Record an epoch's validation loss; True if it is the best so far."""
        if loss < self.best_loss:
            self.best_loss, self.best_epoch, self.bad_epochs = loss, epoch, 0
            return True
        self.bad_epochs += 1
        return False

    @property
    def stop(self) -> bool:
        """Whether `patience` epochs in a row have not improved."""
        return self.bad_epochs >= self.patience


def set_epoch_lr(optimizer: torch.optim.Optimizer, config: Any, epoch: int) -> float:
    """Set the optimizer's rate for 1-based `epoch` under config.lr, config.lr_schedule and
    config.epochs (scheduled_lr); returns it."""
    lr = scheduled_lr(config.lr, schedule=config.lr_schedule, epoch=epoch, epochs=config.epochs)
    for group in optimizer.param_groups:
        group["lr"] = lr
    return lr


def check_same_settings(saved: Mapping[str, Any], config: Any, *, names: Iterable[str],
                        where: Path, defaults: Mapping[str, Any] | None = None) -> None:
    """TrainError unless `config` has the value the resumed run's saved config had for each of
    `names` (plus epochs under a cosine schedule, whose rate is a function of the epoch count).

    A name the saved config lacks is taken from `defaults`, or not checked."""
    names = tuple(names) + (("epochs",) if config.lr_schedule == "cosine" else ())
    for name in names:
        if name in saved:
            was = saved[name]
        elif defaults is not None and name in defaults:
            was = defaults[name]
        else:
            continue
        if was != getattr(config, name):
            raise TrainError(f"{where}: was trained with {name} = {was!r}, this run has "
                             f"{getattr(config, name)!r}; resume needs the same value")


def require_keys(state: Mapping[str, Any], keys: Iterable[str], *, where: Path) -> None:
    """TrainError unless the checkpoint dict `state` holds the resume state `keys`."""
    for key in keys:
        if key not in state:
            raise TrainError(f"{where}: not a resumable checkpoint (no '{key}')")


def remove_stale(out: Path, names: Iterable[str]) -> None:
    """Delete a former run's files from `out`, so that a new run cannot leave them to be
    mistaken for its own."""
    for name in names:
        (out / name).unlink(missing_ok=True)


@dataclass(frozen=True)
class MetricsLog:
    """metrics.jsonl: one JSON line per finished epoch, appended as the run goes."""

    path: Path

    def restart(self) -> None:
        """An empty log, for a new run."""
        self.path.write_text("")

    def keep_until(self, epoch: int) -> None:
        """Drop the lines of epochs after `epoch` (written before a kill, then redone on
        resume)."""
        if not self.path.exists():
            return
        keep = [line for line in self.path.read_text().splitlines()
                if line.strip() and json.loads(line)["epoch"] <= epoch]
        self.path.write_text("".join(line + "\n" for line in keep))

    def append(self, record: Mapping[str, Any], *, sort_keys: bool = False) -> None:
        """Add one epoch's line."""
        with self.path.open("a") as fh:
            fh.write(json.dumps(record, sort_keys=sort_keys) + "\n")


def progress_display(*, enabled: bool, console: Any = None, remaining: bool = False,
                     info: bool = False, transient: bool = False) -> Any:
    """A rich Progress with the description, a bar, done/total and the elapsed time; with
    `remaining` the estimated time left, with `info` each task's `info` field."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns: list[ProgressColumn] = [TextColumn("[bold]{task.description}"), BarColumn(),
                                     MofNCompleteColumn(), TimeElapsedColumn()]
    if remaining:
        columns.append(TimeRemainingColumn())
    if info:
        columns.append(TextColumn("{task.fields[info]}"))
    return Progress(*columns, disable=not enabled, transient=transient, console=console)


__all__ = ["EarlyStopping", "MetricsLog", "check_same_settings", "progress_display",
           "remove_stale", "require_keys", "resolve_device", "set_epoch_lr"]
