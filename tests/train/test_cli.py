"""`frtools train` on the command line: help, a short run, errors as one line."""

from __future__ import annotations

import json
from pathlib import Path

from frtools.cli import main


def test_help_lists_the_options(capsys) -> None:
    assert main(["train", "--help"]) == 0
    text = capsys.readouterr().out
    for option in ("--out", "--epochs", "--patience", "--batch-size", "--lr", "--lr-schedule",
                   "--device", "--seed", "--resume", "--model", "--config"):
        assert option in text, option


def test_a_short_run_prints_figures_beside_the_papers(tiny_dataset: Path, tmp_path: Path,
                                                      capsys) -> None:
    out = tmp_path / "cli"
    code = main(["train", str(tiny_dataset), "--out", str(out), "--epochs", "1",
                 "--batch-size", "32", "--device", "cpu", "--seed", "1",
                 "--config", "pipelines/train.toml", "--lr-schedule", "cosine"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    # A cosine schedule's first epoch runs at the full rate, so the figures are the constant's.
    assert json.loads((out / "config.json").read_text())["lr_schedule"] == "cosine"
    assert [json.loads(line)["lr"] for line in (out / "metrics.jsonl").open()] == [2e-4]
    assert (out / "best.onnx").is_file()
    assert (out / "last.pt").is_file()
    assert "0.225 m" in printed
    assert "92.9%" in printed
    assert "98.8%" in printed
    assert "MAE, center minimum" in printed
    # Captured (not a terminal): plain text, and the epoch's validation line keeps its "(best)".
    assert "\x1b[" not in printed
    (best,) = [line for line in printed.splitlines() if "(best)" in line]
    assert best.lstrip().startswith("val loss")
    assert "center-min" in best
    # persistence's figures, from summary.json, sit beside the model's
    baseline = json.loads((out / "summary.json").read_text())["persistence"]
    assert "persistence" in printed
    assert f"{baseline['val/mae_all']:.3f} m" in printed


def test_bad_dataset_is_one_line_on_stderr(tmp_path: Path, capsys) -> None:
    code = main(["train", str(tmp_path / "nope"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert len(err.splitlines()) == 1
    assert "dataset.json" in err


def test_unknown_model_and_bad_values_are_usage_errors(tiny_dataset: Path, tmp_path: Path,
                                                       capsys) -> None:
    assert main(["train", str(tiny_dataset), "--out", str(tmp_path), "--model", "x"]) == 2
    assert "--model 'x'" in capsys.readouterr().err
    assert main(["train", str(tiny_dataset), "--out", str(tmp_path), "--lr", "-1"]) == 2
    assert "'lr'" in capsys.readouterr().err


def test_model_perception_without_its_trainer_is_a_usage_error(tiny_dataset: Path,
                                                               tmp_path: Path, monkeypatch,
                                                               capsys) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "frtools.train.perception", None)  # import fails
    code = main(["train", str(tiny_dataset), "--out", str(tmp_path), "--model", "perception"])
    assert code == 2
    assert "perception trainer" in capsys.readouterr().err

