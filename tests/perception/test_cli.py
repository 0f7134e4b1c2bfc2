"""`frtools train --model perception DATASET --out DIR` end to end (one short epoch)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from frtools.cli import main
from frtools.models.perception import load_perception
from frtools.train.perception import read_perception_frames

PIPELINE = Path(__file__).resolve().parents[2] / "pipelines" / "perception.toml"


def test_train_command_with_model_perception(dataset_writer: Callable[..., Path], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    dataset = dataset_writer(tmp_path / "ds", n_train=8, n_val=4, seed=5)
    out = tmp_path / "perception-demo"
    code = main(["train", "--model", "perception", str(dataset), "--out", str(out),
                 "--epochs", "1", "--batch-size", "8", "--device", "cpu", "--seed", "2",
                 "--config", str(PIPELINE)])
    assert code == 0
    printed = capsys.readouterr().out
    summary = json.loads(printed[printed.index("{\n"):])  # the summary follows the progress
    assert summary["best_epoch"] == 0
    assert summary["train_frames"] == 8
    config = json.loads((out / "config.json").read_text())
    assert (config["lr"], config["batch_size"], config["epochs"], config["seed"]) == (
        1e-3, 8, 1, 2)
    assert config["augment"]["flip"] is True
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 1
    assert "val/mae90_m" in json.loads(lines[0])
    depth = read_perception_frames(dataset, "val").depth
    r11, r90 = load_perception(out / "best.onnx").predict(depth)
    assert r11.shape == (4, 11)
    assert r90.shape == (4, 90)


def test_train_command_names_a_dataset_without_perception_frames(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["train", "--model", "perception", str(tmp_path / "none"), "--out",
                 str(tmp_path / "m"), "--device", "cpu"])


    assert code != 0
    err = capsys.readouterr().err
    assert "frtools: error:" in err
    assert "none" in err
    assert "dataset.json" in err
