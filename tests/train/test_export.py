"""best.onnx against PyTorch, and load_predictor for both file kinds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from frtools import constants as C
from frtools.errors import ModelError
from frtools.models.checkpoint import load_predictor, read_checkpoint, save_checkpoint


def _inputs(batch: int) -> tuple[np.ndarray, np.ndarray]:
    g = np.random.default_rng(11)
    history = g.uniform(0.2, C.R_MAX, (batch, C.HISTORY, C.J)).astype(np.float32)
    history[:, :, :30] = C.R_MAX
    context = g.normal(0.0, 1.0, (batch, C.CONTEXT_DIM)).astype(np.float32)
    return history, context


@pytest.mark.parametrize("batch", [1, 7, 300])
def test_onnx_matches_pytorch(trained_run, batch: int) -> None:
    torch_model = load_predictor(trained_run.out / "best.pt")
    onnx_model = load_predictor(trained_run.out / "best.onnx")
    history, context = _inputs(batch)
    r_pt, q_pt = torch_model.predict(history, context)
    r_ox, q_ox = onnx_model.predict(history, context)
    assert r_pt.shape == r_ox.shape == (batch, C.K, C.J)
    assert q_pt.shape == q_ox.shape == (batch,)
    assert r_pt.dtype == q_pt.dtype == np.float32
    assert float(np.abs(r_pt - r_ox).max()) < 1e-4
    assert float(np.abs(q_pt - q_ox).max()) < 1e-4
    assert float(r_ox.min()) > 0.0
    assert float(r_ox.max()) <= C.R_MAX
    assert onnx_model.risk_threshold == pytest.approx(torch_model.risk_threshold)
    assert onnx_model.schema_version == torch_model.schema_version == C.SCHEMA_VERSION
    assert onnx_model.config["seed"] == torch_model.config["seed"] == 3


def test_predict_takes_one_unbatched_sample(trained_run) -> None:
    model = load_predictor(trained_run.out / "best.pt")
    history, context = _inputs(3)
    ranges, risk = model.predict(history[1], context[1])
    batched, _risks = model.predict(history, context)
    assert ranges.shape == (C.K, C.J)
    assert risk.shape == ()
    np.testing.assert_allclose(ranges, batched[1], atol=1e-5)
    with pytest.raises(ModelError, match=r"history \(B, 5, 90\)"):
        model.predict(history[:, :4], context)


def test_checkpoint_of_another_schema_version_is_refused(trained_run, tmp_path: Path) -> None:
    data = read_checkpoint(trained_run.out / "best.pt")
    data["schema_version"] = C.SCHEMA_VERSION + 1
    path = save_checkpoint(tmp_path / "future.pt", data)
    with pytest.raises(ModelError, match=r"future\.pt: checkpoint schema_version"):
        load_predictor(path)


def test_not_a_checkpoint_is_refused(tmp_path: Path) -> None:
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ModelError, match=r"junk\.pt"):
        load_predictor(tmp_path / "junk.pt")
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(ModelError, match="not an frtools predictor checkpoint"):
        load_predictor(tmp_path / "other.pt")
    with pytest.raises(ModelError, match="not found"):
        load_predictor(tmp_path / "missing.onnx")


def test_a_kalman_base_model_exports_its_base_as_an_input_and_matches_pytorch(
        tiny_dataset: Path, quick_config, tmp_path: Path) -> None:
    import onnxruntime as ort

    from frtools.planner.forecasters import FutureRayForecaster
    from frtools.train.loop import train_predictor

    run = train_predictor(quick_config(tiny_dataset, tmp_path / "model", epochs=1,
                                       skip_base="kalman"))
    session = ort.InferenceSession(str(run.out / "best.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["history", "context", "base"]
    torch_model = load_predictor(run.out / "best.pt")
    onnx_model = load_predictor(run.out / "best.onnx")
    assert onnx_model.model_config == torch_model.model_config
    assert onnx_model.model_config.kalman is not None  # the filter settings travel with it
    history, context = _inputs(9)
    r_pt, q_pt = torch_model.predict(history, context)
    r_ox, q_ox = onnx_model.predict(history, context)
    assert float(np.abs(r_pt - r_ox).max()) < 1e-4
    assert float(np.abs(q_pt - q_ox).max()) < 1e-4
    # the frame conversion takes out the ego-motion this base assumed: a straight line
    assert not onnx_model.model_config.rotates
    forecaster = FutureRayForecaster(run.out / "best.onnx")
    both = forecaster.forecast_frames(history, context, history[:, -1])
    np.testing.assert_allclose(both.later, r_ox, atol=1e-6)
    assert float(np.abs(both.current - both.later).mean()) > 0.01  # a moving robot: frames differ
    # a robot standing still: the later poses are the current pose, so the two frames agree
    # (the Kalman base cast from the current pose plus the same learned change)
    still = context.copy()
    still[:, :2] = 0.0
    both = forecaster.forecast_frames(history, still, history[:, -1])
    np.testing.assert_allclose(both.current, both.later, atol=1e-3)  # far rays read 6.0 m
