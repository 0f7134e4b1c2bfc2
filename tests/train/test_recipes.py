"""The shipped training recipes: pipelines/train.toml (the closed-loop one) and
pipelines/train_openloop.toml (the open-loop one, docs/training_history.md "2026-12-25, last")."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from frtools.train.config import build_config

PIPELINES = Path(__file__).resolve().parents[2] / "pipelines"


def test_the_open_loop_recipe_differs_from_the_shipped_one_in_its_four_choices() -> None:
    shipped = asdict(build_config(dataset=Path("d"), out=Path("o"),
                                  toml_path=PIPELINES / "train.toml"))
    open_loop = asdict(build_config(dataset=Path("d"), out=Path("o"),
                                    toml_path=PIPELINES / "train_openloop.toml"))
    changed = {k: (shipped[k], open_loop[k]) for k in shipped if shipped[k] != open_loop[k]}
    assert changed == {
        "skip_base": ("ego_warp", "kalman"),
        "ray_weighting": ("paper", "uniform"),
        "clearance_weight": (0.5, 0.0),
        "trigger_weight": (0.5, 0.0),
    }
