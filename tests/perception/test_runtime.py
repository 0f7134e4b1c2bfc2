"""load_perception: .pt and .onnx give the same metres; foreign files are refused."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import onnx
import pytest
import torch

from frtools import constants as C
from frtools.errors import ModelError
from frtools.models.perception import load_perception
from frtools.train.perception import read_perception_frames

Run = dict[str, Any]
"""The overfit_run fixture (tests/perception/conftest.py)."""



def test_onnx_matches_torch_within_1e_4(overfit_run: Run) -> None:
    depth = np.array(read_perception_frames(overfit_run["dataset"], "val").depth)
    depth[0, :10, :10] = 0.0  # no return
    depth[1, 40, :] = np.nan
    depth[2] *= 1.7  # beyond the clip
    torch_net = load_perception(overfit_run["out"] / "best.pt")
    onnx_net = load_perception(overfit_run["out"] / "best.onnx")
    t11, t90 = torch_net.predict(depth)
    o11, o90 = onnx_net.predict(depth)
    assert t11.shape == (16, C.J11)
    assert t90.shape == (16, C.J)
    assert np.abs(o11 - t11).max() < 1e-4
    assert np.abs(o90 - t90).max() < 1e-4
    assert t90.min() > 0
    assert t90.max() <= C.R_MAX
    assert onnx_net.schema_version == C.SCHEMA_VERSION
    assert onnx_net.metadata["epoch"] == overfit_run["summary"]["best_epoch"]


def test_predict_is_batched_and_accepts_one_frame(overfit_run: Run) -> None:
    depth = read_perception_frames(overfit_run["dataset"], "val").depth
    whole = load_perception(overfit_run["out"] / "best.onnx")
    chunked = load_perception(overfit_run["out"] / "best.onnx", batch_size=5)
    w11, w90 = whole.predict(depth)
    c11, c90 = chunked.predict(depth)
    assert np.abs(w90 - c90).max() < 1e-5
    assert np.abs(w11 - c11).max() < 1e-5
    s11, s90 = whole.predict(depth[3])
    assert s11.shape == (C.J11,)
    assert s90.shape == (C.J,)
    assert np.abs(s90 - w90[3]).max() < 1e-5
    with pytest.raises(ModelError, match=r"best\.onnx: predict\(\) wants depth \(B, 90, 160\)"):
        whole.predict(np.zeros((2, 160, 90), np.float32))


def test_another_schema_version_is_refused(overfit_run: Run, tmp_path: Path) -> None:
    data = torch.load(overfit_run["out"] / "best.pt", weights_only=True)
    data["schema_version"] = C.SCHEMA_VERSION + 1
    old = tmp_path / "old.pt"
    torch.save(data, old)
    with pytest.raises(ModelError, match=rf"old\.pt: checkpoint schema_version "
                                         rf"{C.SCHEMA_VERSION + 1}, this frtools reads"):
        load_perception(old)
    proto = onnx.load(str(overfit_run["out"] / "best.onnx"))
    for entry in proto.metadata_props:
        if entry.key == "frtools.schema_version":
            entry.value = str(C.SCHEMA_VERSION + 1)
    old_onnx = tmp_path / "old.onnx"
    onnx.save(proto, str(old_onnx))
    with pytest.raises(ModelError, match=rf"old\.onnx: model schema_version "
                                         rf"{C.SCHEMA_VERSION + 1}, this frtools reads"):
        load_perception(old_onnx)


def test_foreign_and_missing_files_are_refused(tmp_path: Path) -> None:
    other = tmp_path / "predictor.pt"
    torch.save({"format": "frtools.predictor", "schema_version": C.SCHEMA_VERSION}, other)
    with pytest.raises(ModelError, match=r"predictor\.pt: not an frtools perception checkpoint "
                                         r"\(format 'frtools.predictor'\)"):
        load_perception(other)
    with pytest.raises(ModelError, match=r"nothing\.onnx: ONNX model not found"):
        load_perception(tmp_path / "nothing.onnx")
    with pytest.raises(ModelError, match=r"nothing\.pt: checkpoint not found"):
        load_perception(tmp_path / "nothing.pt")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not onnx")
    with pytest.raises(ModelError, match=r"garbage\.onnx: not a loadable ONNX model"):
        load_perception(garbage)
