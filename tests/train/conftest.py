"""Fixtures of the trainer's tests: tiny synthetic datasets and one short training run."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from frtools.train.config import TrainConfig
from frtools.train.loop import TrainResult, train_predictor
from frtools.train.synthetic import write_synthetic_dataset


def _quick_config(dataset: Path, out: Path, **changes: Any) -> TrainConfig:
    """A config small enough for a test: CPU, no progress display, small batches."""
    base: dict[str, Any] = {
        "dataset": dataset, "out": out, "epochs": 2, "patience": 8, "batch_size": 16, "lr": 1e-3,
        "device": "cpu", "seed": 3, "eval_batch_size": 64, "progress": False}
    base.update(changes)
    return TrainConfig(**base)


@pytest.fixture(scope="session")
def quick_config() -> Callable[..., TrainConfig]:
    """quick_config(dataset, out, **changes) -> a test-sized TrainConfig."""
    return _quick_config


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """64 train and 48 val samples of approaching obstacles (SAMPLES schema)."""
    return write_synthetic_dataset(tmp_path_factory.mktemp("tiny") / "dataset", n_train=64,
                                   n_val=48, seed=5)


@pytest.fixture(scope="session")
def trained_run(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> TrainResult:
    """Two epochs on the tiny dataset; its folder holds best.pt, last.pt and best.onnx."""
    out = tmp_path_factory.mktemp("run") / "model"
    return train_predictor(_quick_config(tiny_dataset, out))
