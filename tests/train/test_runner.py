"""The loop skeleton both trainers share (frtools/train/runner.py)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

from frtools.errors import TrainError
from frtools.train.runner import (
    EarlyStopping,
    MetricsLog,
    check_same_settings,
    require_keys,
    set_epoch_lr,
)


@dataclass(frozen=True)
class _Config:
    lr: float = 1e-3
    lr_schedule: str = "constant"
    epochs: int = 4


def test_early_stopping_waits_patience_epochs_and_ignores_nan() -> None:
    stopper = EarlyStopping(patience=2)
    assert stopper.update(1.0, epoch=0)
    assert stopper.best_epoch == 0
    assert not stopper.update(1.0, epoch=1)
    assert not stopper.stop
    assert stopper.update(0.5, epoch=2)
    assert stopper.bad_epochs == 0
    assert not stopper.update(float("nan"), epoch=3)
    assert not stopper.update(0.7, epoch=4)
    assert stopper.stop
    assert (stopper.best_epoch, stopper.best_loss) == (2, 0.5)


def test_set_epoch_lr_follows_the_schedule() -> None:
    optimizer = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=1.0)
    cosine = _Config(lr_schedule="cosine")
    rates = [set_epoch_lr(optimizer, cosine, e) for e in (1, 3)]
    assert rates == pytest.approx([1e-3, 0.5e-3])
    assert optimizer.param_groups[0]["lr"] == pytest.approx(0.5e-3)
    assert set_epoch_lr(optimizer, _Config(), 3) == 1e-3


def test_metrics_log_restarts_appends_and_drops_redone_epochs(tmp_path: Path) -> None:
    log = MetricsLog(tmp_path / "metrics.jsonl")
    log.restart()
    assert log.path.read_text() == ""
    for epoch in range(4):
        log.append({"epoch": epoch, "b": 1, "a": 2}, sort_keys=epoch % 2 == 1)
    lines = log.path.read_text().splitlines()
    assert lines[0] == '{"epoch": 0, "b": 1, "a": 2}'
    assert lines[1].startswith('{"a": 2')
    log.keep_until(1)
    assert [json.loads(x)["epoch"] for x in log.path.read_text().splitlines()] == [0, 1]


def test_resume_checks_name_the_setting_that_changed(tmp_path: Path) -> None:
    where = tmp_path / "last.pt"
    check_same_settings({"lr": 1e-3}, _Config(epochs=9), names=("lr", "lr_schedule"),
                        where=where)
    with pytest.raises(TrainError, match=r"last\.pt: was trained with lr = 0\.01, this run has "
                                         r"0\.001; resume needs the same value"):
        check_same_settings({"lr": 1e-2}, _Config(), names=("lr",), where=where)
    # Under cosine the epoch count is part of the schedule; a missing saved value can default.
    with pytest.raises(TrainError, match="epochs = 4, this run has 5"):
        check_same_settings({"epochs": 4}, _Config(lr_schedule="cosine", epochs=5),
                            names=(), where=where)
    with pytest.raises(TrainError, match="lr_schedule = 'constant', this run has 'cosine'"):
        check_same_settings({}, _Config(lr_schedule="cosine"), names=("lr_schedule",),
                            where=where, defaults={"lr_schedule": "constant"})
    with pytest.raises(TrainError, match=r"last\.pt: not a resumable checkpoint \(no 'b'\)"):
        require_keys({"a": 1}, ("a", "b"), where=where)
