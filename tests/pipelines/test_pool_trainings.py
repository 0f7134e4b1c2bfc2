"""pipelines/pool_trainings.py: one method's episodes pooled over the episode tables of several
trainings, paired with the first table's baselines, and bad tables as one-line errors."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

COLUMNS = ("method", "label", "privileged", "scene_id", "stratum", "completion", "collision",
           "timeout", "fall", "stuck", "clearance_m", "seed")
SCENES = (("s-0", "static"), ("s-1", "static"), ("d-0", "dynamic"), ("d-1", "dynamic"))


@pytest.fixture(scope="module")
def pool(repo_script: Callable[[str], ModuleType]) -> ModuleType:
    """pipelines/pool_trainings.py as a module."""
    return repo_script("pipelines/pool_trainings.py")


def _table(path: Path, outcomes: dict[str, list[int]], clearance: float) -> Path:
    """episodes.csv with methods -> completion flag per scene (two simulator seeds each)."""
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        for method, done in outcomes.items():
            for (scene, stratum), flag in zip(SCENES, done, strict=True):
                for seed in (0, 1):
                    writer.writerow({
                        "method": method, "label": method, "privileged": "False",
                        "scene_id": scene, "stratum": stratum, "completion": flag,
                        "collision": 1 - flag, "timeout": 0, "fall": 0, "stuck": 0,
                        "clearance_m": clearance if method == "planner-futureray" else 0.1,
                        "seed": seed})
    return path


def test_pools_the_method_over_tables_against_the_first_tables_baselines(tmp_path: Path,
                                                                        pool: ModuleType):
    first = _table(tmp_path / "a.csv", {"planner-futureray": [1, 0, 1, 0],
                                         "planner-persistence": [1, 1, 1, 0]}, clearance=0.3)
    # the second training's table: its persistence rows are ignored (the first table's count)
    second = _table(tmp_path / "b.csv", {"planner-futureray": [1, 1, 1, 1],
                                          "planner-persistence": [0, 0, 0, 0]}, clearance=0.5)
    out = pool.pool([first, second], method="planner-futureray", draws=2000)
    assert out["episodes"] == 16  # 4 scenes x 2 simulator seeds x 2 trainings
    assert out["pooled"]["completion"] == pytest.approx(75.0)  # (2 + 4) of 8 per seed
    assert out["pooled"]["clearance_m"] == pytest.approx(0.4)
    diff = out["differences"]["planner-persistence"]
    assert diff["completion"]["estimate"] == pytest.approx(0.0)  # 75 % against 75 %
    assert diff["collision"]["estimate"] == pytest.approx(0.0)
    assert diff["clearance_m"]["estimate"] == pytest.approx(0.3)
    assert diff["clearance_m"]["lo"] == pytest.approx(0.3)  # the same gain in every scene
    assert diff["completion"]["lo"] < 0.0 < diff["completion"]["hi"]
    assert set(out["differences"]) == {"planner-persistence"}
    # the same inputs and seed, the same intervals
    assert pool.pool([first, second], method="planner-futureray", draws=2000) == out


def test_bad_tables_are_one_line_errors(tmp_path: Path, capsys, pool: ModuleType):
    good = _table(tmp_path / "a.csv", {"planner-futureray": [1, 0, 1, 0],
                                        "planner-persistence": [1, 1, 1, 0]}, clearance=0.3)
    other = _table(tmp_path / "b.csv", {"planner-kalman": [1, 1, 1, 1]}, clearance=0.3)
    assert pool.main([str(good), str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"pool_trainings: {other}: no episode of method planner-futureray"
    bad = tmp_path / "c.csv"
    bad.write_text("method,scene_id\nplanner-futureray,s-0\n")
    assert pool.main([str(bad)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"pool_trainings: {bad}: not a replay-eval episodes.csv (no column stratum)")
    assert pool.main([str(tmp_path / "missing.csv")]) == 2
    assert "missing.csv: cannot read" in capsys.readouterr().err


def test_prints_json(tmp_path: Path, capsys, pool: ModuleType):
    table = _table(tmp_path / "a.csv", {"planner-futureray": [1, 0, 1, 0],
                                         "planner-kalman": [1, 1, 1, 1]}, clearance=0.3)
    assert pool.main([str(table), "--draws", "500"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["differences"]["planner-kalman"]["completion"]["estimate"] == pytest.approx(-50.0)
