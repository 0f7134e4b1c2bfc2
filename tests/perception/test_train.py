"""Training the perception net end to end on synthetic frames (one shared short run)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools.dataset.samples import PerceptionFrames
from frtools.errors import DatasetError, TrainError
from frtools.models.perception import read_checkpoint
from frtools.train.perception import (
    AugmentConfig,
    PerceptionConfig,
    read_perception_frames,
    train_perception,
    with_updates,
    write_perception_dataset,
)

Run = dict[str, Any]
"""The overfit_run fixture (tests/perception/conftest.py)."""



def test_overfits_a_small_set_of_frames(overfit_run: Run) -> None:
    frames = read_perception_frames(overfit_run["dataset"], "train")
    spread = float(np.abs(frames.ranges90 - frames.ranges90.mean()).mean())
    assert spread > 1.5  # targets really vary (near cylinders and open 6 m rays)
    best = overfit_run["summary"]["best"]
    # Memorised: the 90-ray head's error in metres is a small fraction of the targets' spread.
    assert best["val/mae90_m"] < 0.25 * spread, (best, spread)
    assert best["val/mae11_m"] < 0.25 * spread, (best, spread)
    assert best["val/mae90_near_m"] < 0.5
    first = json.loads((overfit_run["out"] / "metrics.jsonl").read_text().splitlines()[0])
    assert best["val/loss"] < 0.2 * first["val/loss"]


def test_metrics_and_files_of_a_run(overfit_run: Run) -> None:
    out: Path = overfit_run["out"]
    summary = overfit_run["summary"]
    assert {"best.pt", "last.pt", "best.onnx", "config.json", "metrics.jsonl"} <= set(
        summary["files"])
    assert not list(out.glob("*.tmp"))
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [m["epoch"] for m in lines] == list(range(4))
    for key in ("train/loss", "train/images_per_s", "val/loss", "val/mae11_m", "val/mae90_m",
                "val/mae11_near_m", "val/mae90_near_m", "best_epoch"):
        assert all(key in m for m in lines), key
    best_epoch = min(lines, key=lambda m: m["val/loss"])["epoch"]
    assert summary["best_epoch"] == best_epoch == lines[-1]["best_epoch"]
    config = PerceptionConfig.from_dict(json.loads((out / "config.json").read_text()))
    assert config == overfit_run["config"]
    best = read_checkpoint(out / "best.pt")
    assert best["epoch"] == best_epoch
    assert best["seed"] == 3
    assert best["parameter_count"] == 11_222_053
    last = read_checkpoint(out / "last.pt")
    assert last["epoch"] == 3
    assert "optimizer_state" in last


def test_resume_continues_where_last_pt_stopped(overfit_run: Run, tmp_path: Path) -> None:
    out = tmp_path / "model"
    shutil.copytree(overfit_run["out"], out)
    # A line of an epoch that a kill cut short before last.pt was written is redone.
    with (out / "metrics.jsonl").open("a") as fh:
        fh.write(json.dumps({"epoch": 4, "val/loss": 0.0}) + "\n")
    config = with_updates(overfit_run["config"], out=out, epochs=5, resume=True,
                          steps_per_epoch=2)
    summary = train_perception(config)
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [m["epoch"] for m in lines] == list(range(5))
    assert lines[-1]["val/loss"] > 0
    assert summary["epochs_run"] == 1
    assert read_checkpoint(out / "last.pt")["epoch"] == 4


def test_cosine_schedule_sets_each_epochs_rate_and_pins_the_epoch_count(
        dataset_writer: Any, tmp_path: Path) -> None:
    dataset = dataset_writer(tmp_path / "ds", n_train=4, n_val=4, val_is_train=True)
    config = PerceptionConfig(dataset=dataset, out=tmp_path / "m", epochs=2, batch_size=4,
                              steps_per_epoch=1, eval_batch_size=4, device="cpu",
                              progress=False, lr=1e-3, lr_schedule="cosine",
                              augment=AugmentConfig(flip=False, blur=False, noise=False,
                                                    erase=False))
    train_perception(config)
    lines = [json.loads(x) for x in (tmp_path / "m/metrics.jsonl").read_text().splitlines()]
    # The rate the optimizer ran at: lr, then lr * (1 + cos(pi / 2)) / 2.
    assert [m["lr"] for m in lines] == pytest.approx([1e-3, 0.5e-3])
    with pytest.raises(TrainError, match=r"last\.pt: was trained with epochs = 2, this run has 3"):
        train_perception(with_updates(config, epochs=3, resume=True))


def test_resume_from_a_checkpoint_without_resume_state_is_a_train_error(overfit_run: Run,
                                                                        tmp_path: Path) -> None:
    out = tmp_path / "model"
    out.mkdir()
    shutil.copy(overfit_run["out"] / "best.pt", out / "last.pt")  # weights only
    with pytest.raises(TrainError, match=r"last\.pt: not a resumable checkpoint "
                                         r"\(no 'optimizer_state'\)"):
        train_perception(with_updates(overfit_run["config"], out=out, resume=True))


def test_dataset_without_perception_frames_is_refused(tmp_path: Path) -> None:
    empty = PerceptionFrames(t_ns=np.zeros(0, np.int64),
                             depth=np.zeros((0, 90, 160), np.float32),
                             ranges11=np.zeros((0, 11), np.float32),
                             ranges90=np.zeros((0, 90), np.float32))
    root = write_perception_dataset(tmp_path / "ds", {"train": empty, "val": empty})
    with pytest.raises(DatasetError, match=r"no perception frames in split 'train'.*--perception"):
        train_perception(PerceptionConfig(dataset=root, out=tmp_path / "m", progress=False))
    with pytest.raises(DatasetError, match=r"dataset\.json: missing"):
        train_perception(PerceptionConfig(dataset=tmp_path, out=tmp_path / "m", progress=False))


def test_cuda_without_a_gpu_is_a_train_error(tmp_path: Path) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    with pytest.raises(TrainError, match="--device cuda: no CUDA device"):
        train_perception(PerceptionConfig(dataset=tmp_path, out=tmp_path / "m", device="cuda",
                                          progress=False))


def test_same_command_on_cuda_keeps_the_data_on_the_device(overfit_run: Run,
                                                           tmp_path: Path) -> None:
    import torch

    if not torch.cuda.is_available():
        pytest.skip("no CUDA device here; the GPU path runs where one is")
    config = with_updates(overfit_run["config"], out=tmp_path / "cuda", device="auto", epochs=2,
                          augment=PerceptionConfig().augment)

    summary = train_perception(config)
    assert summary["device"].startswith("cuda")
    assert (tmp_path / "cuda" / "best.onnx").is_file()
