"""`record --ranges learned:PATH`: the trained net fills /frtools/ranges in simulation."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools import constants as C
from frtools.errors import ModelError, UsageError
from frtools.logs import read_log
from frtools.logs import topics as T
from frtools.logs.reader import decode_depth_images, decode_scans
from frtools.models.perception import load_perception
from frtools.sim.episode import EpisodeOptions
from frtools.sim.record import record_scene
from frtools.sim.scenes import make_scene
from frtools.sim.sensors import make_range_source

Run = dict[str, Any]
"""The overfit_run fixture (tests/perception/conftest.py)."""



def test_learned_ranges_are_the_nets_output_on_the_logged_depth(overfit_run: Run,
                                                                 tmp_path: Path) -> None:
    model = overfit_run["out"] / "best.onnx"
    scene = make_scene("demo", "bench", 1, robot="base")
    path = record_scene(scene=scene, robot="base", controller="goal_seek", out_dir=tmp_path,
                        seed=3, ranges_source=f"learned:{model}",
                        options=EpisodeOptions(limit_s=0.5))

    log = read_log(path, topics_wanted=[T.DEPTH, T.RANGES])
    meta = log.run_meta()
    assert meta["ranges_source"] == f"learned:{model}"
    assert meta["ranges_model_checksum"] == hashlib.sha256(model.read_bytes()).hexdigest()
    _, depth = decode_depth_images(log.messages[T.DEPTH])
    _, ranges = decode_scans(log.messages[T.RANGES])
    assert depth.shape[0] == ranges.shape[0] >= 10
    # The log stores depth in millimetres; the net saw metres, so allow for the rounding.
    _, expected = load_perception(model).predict(depth)
    assert np.abs(ranges - expected).max() < 0.02
    assert ranges.min() > 0
    assert ranges.max() <= C.R_MAX


def test_learned_spec_errors_name_the_path(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"PATH .* is missing"):
        make_range_source("learned:")
    with pytest.raises(ModelError, match=r"nope\.onnx: ONNX model not found"):
        make_range_source(f"learned:{tmp_path / 'nope.onnx'}")
