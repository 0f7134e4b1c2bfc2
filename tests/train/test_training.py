"""Training end to end: overfitting approaching obstacles, exact resume, outputs, bad datasets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from frtools import constants as C
from frtools.errors import ConfigError, DatasetError, TrainError
from frtools.models.checkpoint import read_checkpoint
from frtools.train.config import with_updates
from frtools.train.loop import epoch_lr, train_predictor
from frtools.train.synthetic import synthetic_samples, write_synthetic_dataset


def test_overfits_approaching_obstacles_well_below_persistence(quick_config,
                                                              tmp_path: Path) -> None:
    data = write_synthetic_dataset(tmp_path / "ds", n_train=256, n_val=0, seed=0,
                                   val_is_train=True)
    s = synthetic_samples(256, seed=0)
    persistence = np.abs(s["future"] - s["history"][:, -1:, :])
    center = s["future"][:, :, C.CENTER].min(axis=(1, 2))
    persistence_center = np.abs(s["history"][:, -1, C.CENTER].min(axis=1) - center).mean()
    # Annealed to convergence: a constant rate leaves risk AUROC swinging 0.79-0.95 from epoch to
    # epoch, so the early-stopped epoch (and the figure) moved with the CPU's float rounding.
    result = train_predictor(quick_config(data, tmp_path / "out", epochs=40, batch_size=32,
                                          lr=1e-3, lr_schedule="cosine", seed=0))
    m = result.metrics
    assert persistence.mean() > 0.3                       # the obstacles really move
    assert m["val/mae_all"] < 0.5 * persistence.mean()
    assert m["val/mae_first3"] < 0.5 * persistence[:, :3].mean()
    assert m["val/mae_center_min"] < 0.6 * persistence_center
    assert m["val/risk_auroc"] > 0.9


def _weights(path: Path) -> dict[str, torch.Tensor]:
    weights: dict[str, torch.Tensor] = read_checkpoint(path)["model"]
    return weights


def _strip_times(path: Path) -> list[dict[str, object]]:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows]


def test_resume_after_a_kill_gives_the_same_weights(quick_config, tiny_dataset: Path,
                                                    tmp_path: Path) -> None:
    full = train_predictor(quick_config(tiny_dataset, tmp_path / "full", epochs=3))

    def kill_after_first(epoch: int, record: dict[str, object]) -> None:
        if epoch == 1:
            raise KeyboardInterrupt

    killed = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        train_predictor(quick_config(tiny_dataset, killed, epochs=3),
                        on_epoch_end=kill_after_first)
    assert read_checkpoint(killed / "last.pt")["epoch"] == 1
    assert not (killed / "best.onnx").exists()
    resumed = train_predictor(quick_config(tiny_dataset, killed, epochs=3, resume=True))
    assert resumed.best_epoch == full.best_epoch
    assert resumed.epochs_run == 3
    for name in ("last.pt", "best.pt"):
        a, b = _weights(tmp_path / "full" / name), _weights(killed / name)
        assert a.keys() == b.keys()
        assert all(torch.equal(a[k], b[k]) for k in a), name
    assert _strip_times(killed / "metrics.jsonl") == _strip_times(tmp_path / "full" /
                                                                  "metrics.jsonl")


def test_resume_refuses_other_settings(quick_config, trained_run, tiny_dataset: Path) -> None:
    with pytest.raises(TrainError, match="lr"):
        train_predictor(quick_config(tiny_dataset, trained_run.out, lr=5e-4, epochs=3,
                                     resume=True))


def test_cosine_schedule_anneals_each_epoch_and_pins_the_epoch_count_on_resume(
        quick_config, tiny_dataset: Path, tmp_path: Path) -> None:
    config = quick_config(tiny_dataset, tmp_path / "cos", epochs=4, lr=1e-3, lr_schedule="cosine")
    assert [epoch_lr(config, e) for e in (1, 2, 3, 4)] == pytest.approx(
        [1e-3, 0.5e-3 * (1 + np.cos(np.pi / 4)), 0.5e-3, 0.5e-3 * (1 - np.cos(np.pi / 4))])
    assert epoch_lr(quick_config(tiny_dataset, tmp_path, lr=1e-3), 4) == 1e-3  # constant
    run = train_predictor(with_updates(config, epochs=2))
    # The rate each epoch really ran at (read back from the optimizer) is in metrics.jsonl.
    rows = [json.loads(line) for line in (run.out / "metrics.jsonl").read_text().splitlines()]
    assert [r["lr"] for r in rows] == pytest.approx([1e-3, 0.5e-3])
    # The rate of every epoch depends on the count, so a resumed run may not change it.
    with pytest.raises(TrainError, match="epochs = 2"):
        train_predictor(with_updates(config, epochs=3, resume=True))
    with pytest.raises(ConfigError, match="lr_schedule"):
        with_updates(config, lr_schedule="step")


def test_output_folder_and_checkpoint_contents(trained_run, tiny_dataset: Path) -> None:
    out = trained_run.out
    for name in ("config.json", "metrics.jsonl", "best.pt", "last.pt", "best.onnx"):
        assert (out / name).is_file(), name
    assert not list(out.glob("*.tmp"))
    config = json.loads((out / "config.json").read_text())
    assert config["batch_size"] == 16
    assert config["seed"] == 3
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    for key in ("losses/ray", "losses/clr", "losses/trig", "losses/risk", "val/mae_all",
                "val/mae_first3", "val/mae_center_min", "val/trigger_sens",
                "val/trigger_spec", "val/risk_auroc", "val/ray", "val/clr", "val/trig"):
        assert key in rows[0], key
    # Persistence is scored with the same figures, so a run can be set beside its baseline.
    summary = json.loads((out / "summary.json").read_text())
    s = synthetic_samples(48, seed=6)                      # the tiny dataset's val split
    persistence = np.abs(s["future"] - s["history"][:, -1:, :])
    assert summary["persistence"]["val/mae_all"] == pytest.approx(persistence.mean(), rel=1e-5)
    assert summary["persistence"]["val/mae_first3"] == pytest.approx(
        persistence[:, :3].mean(), rel=1e-5)
    assert summary["persistence_val_mae"] == pytest.approx(persistence.mean(), rel=1e-5)
    assert summary["persistence"]["val/loss"] > 0
    assert "val/risk_auroc" not in summary["persistence"]
    import hashlib

    best = read_checkpoint(out / "best.pt")
    assert best["dataset_sha256"] == hashlib.sha256(
        (tiny_dataset / "dataset.json").read_bytes()).hexdigest()
    assert best["schema_version"] == C.SCHEMA_VERSION
    assert best["seed"] == 3
    assert 0.0 <= best["risk_threshold"] <= 1.0
    assert best["risk_threshold"] == trained_run.risk_threshold
    # the risk calibration: the best model's val scores against the val labels' minima, the
    # same in the ONNX export
    from frtools.models.checkpoint import load_predictor
    from frtools.train.metrics import risk_calibration

    scores = load_predictor(out / "best.pt").predict(s["history"], s["context"])[1]
    xs, ys = risk_calibration(scores, s["future"].reshape(len(scores), -1).min(axis=1),
                              scale_m=best["risk_calibration"]["scale_m"])
    np.testing.assert_allclose(best["risk_calibration"]["score"], xs, atol=1e-6)
    np.testing.assert_allclose(best["risk_calibration"]["risk"], ys, atol=1e-6)
    exported = load_predictor(out / "best.onnx").risk_calibration
    assert exported is not None
    np.testing.assert_allclose(exported[0], xs, atol=1e-6)
    np.testing.assert_allclose(exported[1], ys, atol=1e-6)
    last = read_checkpoint(out / "last.pt")
    assert {"optimizer", "rng_state", "best_val_loss", "bad_epochs"} <= last.keys()


def test_wrong_schema_version_fails_naming_the_file(quick_config, tiny_dataset: Path,
                                                    tmp_path: Path) -> None:
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(tiny_dataset, bad)
    part = bad / "train" / "part-00000.parquet"
    table = pq.read_table(part)
    meta = dict(table.schema.metadata)
    meta[b"frtools.schema_version"] = b"99"
    pq.write_table(table.replace_schema_metadata(meta), part)
    with pytest.raises(DatasetError, match=r"part-00000\.parquet.*schema_version"):
        train_predictor(quick_config(bad, tmp_path / "out"))


def test_a_table_that_is_not_a_samples_table_fails(quick_config, tiny_dataset: Path,
                                                   tmp_path: Path) -> None:
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(tiny_dataset, bad)
    part = bad / "val" / "part-00000.parquet"
    table = pq.read_table(part)
    pq.write_table(table.drop_columns(["future"]), part)
    with pytest.raises(DatasetError, match=r"val.*part-00000\.parquet|future"):
        train_predictor(quick_config(bad, tmp_path / "out"))


def test_missing_manifest_fails(quick_config, tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match=r"dataset\.json"):
        train_predictor(quick_config(tmp_path / "empty", tmp_path / "out"))
