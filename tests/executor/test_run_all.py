"""benchmarks/run_all.py: finding the scripts, their quick settings, reading their JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "run_all.py"


@pytest.fixture(scope="module")
def run_all(repo_script):
    return repo_script("benchmarks/run_all.py")


def test_every_benchmark_script_but_the_runner_is_found(run_all) -> None:
    names = [p.stem for p in run_all.find_benchmarks()]
    assert "run_all" not in names
    assert {"record", "build_dataset", "train", "replay_eval"} <= set(names)
    assert [p.stem for p in run_all.find_benchmarks(["train"])] == ["train"]
    with pytest.raises(SystemExit, match="--only: no benchmark named nope"):
        run_all.find_benchmarks(["nope"])


def test_quick_settings_and_the_last_json_object_of_stdout(run_all) -> None:
    assert run_all.quick_args(SCRIPT.parent / "train.py") == ["--blocks", "2",
                                                               "--block-batches", "2"]
    result = {"ratio": 1.1, "nested": {"a": [1, 2]}}
    stdout = "progress 1/2\n{\"child\": 1}\n" + json.dumps(result, indent=2) + "\n"
    assert run_all.last_json_object(stdout) == result
    with pytest.raises(ValueError, match="no JSON object on stdout"):
        run_all.last_json_object("no json here\n")
