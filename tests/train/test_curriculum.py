"""The paper's curriculum (static layouts first, then the mixture) and the ego-motion skip base."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from frtools import constants as C
from frtools.errors import ConfigError
from frtools.models.checkpoint import load_predictor
from frtools.models.predictor import FutureRayPredictor, PredictorConfig, ego_warp, history_yaw
from frtools.train.data import load_split
from frtools.train.loop import curriculum_order, curriculum_phase, train_predictor
from frtools.train.synthetic import synthetic_samples


def test_curriculum_order_is_static_first_then_the_mixture(quick_config,
                                                           tiny_dataset: Path) -> None:
    train = load_split(tiny_dataset, "train", device=torch.device("cpu"))
    static = train.static
    config = quick_config(tiny_dataset, tiny_dataset / "unused", epochs=4,
                          curriculum_static_epochs=2)
    phases = [curriculum_phase(config, epoch) for epoch in range(1, 5)]
    assert phases == ["static", "static", "mixture", "mixture"]
    n_static = int(static.sum())
    assert 0 < n_static < len(static)
    orders = [curriculum_order(3, epoch - 1, static, phase=phase)
              for epoch, phase in zip(range(1, 5), phases, strict=True)]
    for order in orders[:2]:  # each static sample exactly once, nothing else
        assert sorted(order.tolist()) == torch.nonzero(static).squeeze(1).tolist()
    for order in orders[2:]:  # every sample exactly once
        assert sorted(order.tolist()) == list(range(len(static)))
    assert orders[0].tolist() != orders[1].tolist()  # shuffled per epoch
    # Same seed and epoch, same order.
    assert curriculum_order(3, 0, static, phase="static").tolist() == orders[0].tolist()


def test_a_curriculum_run_logs_its_phases_and_keeps_a_mixture_epoch(quick_config,
                                                                    tiny_dataset: Path,
                                                                    tmp_path: Path) -> None:
    result = train_predictor(quick_config(tiny_dataset, tmp_path / "cur", epochs=3,
                                          curriculum_static_epochs=2))
    rows = [json.loads(line) for line in (result.out / "metrics.jsonl").read_text().splitlines()]
    n_static = int(load_split(tiny_dataset, "train", device=torch.device("cpu")).static.sum())
    assert [r["phase"] for r in rows] == ["static", "static", "mixture"]
    assert [r["train_samples"] for r in rows] == [n_static, n_static, 64]
    assert [r["best"] for r in rows] == [False, False, True]
    assert result.best_epoch == 3
    plain = train_predictor(quick_config(tiny_dataset, tmp_path / "plain", epochs=3))
    assert result.metrics["val/loss"] != plain.metrics["val/loss"]  # the option takes effect


def test_curriculum_needs_a_mixture_epoch(quick_config, tiny_dataset: Path,
                                          tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="curriculum_static_epochs"):
        quick_config(tiny_dataset, tmp_path, epochs=2, curriculum_static_epochs=2).validate()
    with pytest.raises(ConfigError, match="skip_base"):
        quick_config(tiny_dataset, tmp_path, skip_base="warp").validate()
    with pytest.raises(ConfigError, match=r"ray_weighting.*one of paper, uniform"):
        quick_config(tiny_dataset, tmp_path, ray_weighting="flat").validate()


def test_the_loss_takes_every_loss_field_of_the_config(quick_config, tiny_dataset: Path,
                                                       tmp_path: Path) -> None:
    from dataclasses import fields

    from frtools.train.losses import LossSettings

    config = quick_config(tiny_dataset, tmp_path, ray_weighting="uniform",
                          softmin_temperature=0.07, overestimation_factor=2.0,
                          trigger_smoothing=0.06, clearance_weight=0.4, trigger_weight=0.3,
                          risk_weight=0.2)
    settings = LossSettings.from_config(config)
    for f in fields(LossSettings):
        assert getattr(settings, f.name) == getattr(config, f.name), f.name
    assert settings != LossSettings()


def test_resume_refuses_another_ray_weighting(quick_config, tiny_dataset: Path,
                                              tmp_path: Path) -> None:
    from frtools.errors import TrainError

    train_predictor(quick_config(tiny_dataset, tmp_path / "run", epochs=1))
    with pytest.raises(TrainError, match="ray_weighting"):
        train_predictor(quick_config(tiny_dataset, tmp_path / "run", epochs=2, resume=True,
                                     ray_weighting="uniform"))


def _wall_field(x_wall: float, yaw_deg: float = 0.0) -> np.ndarray:
    """A wall x = x_wall (world) and a pillar seen from the origin at yaw `yaw_deg`."""
    world = C.BEARINGS_RAD + np.radians(yaw_deg)
    wall = np.where(np.cos(world) > 0.1, x_wall / np.cos(world), C.R_MAX)
    pillar = np.where(np.abs(np.degrees(world) - 10.0) < 4.0, 1.5, C.R_MAX)
    return np.clip(np.minimum(wall, pillar), 0.0, C.R_MAX)


def test_ego_warp_moves_a_wall_closer_by_the_body_velocity() -> None:
    vx = 1.5
    moving = [_wall_field(3.0 + vx * (C.HISTORY - 1 - h) * C.DT) for h in range(C.HISTORY)]
    history = torch.tensor(np.stack([moving, [_wall_field(3.0)] * C.HISTORY]),
                           dtype=torch.float32)
    history[:, :, :5] = C.R_MAX  # no returns at the right edge
    context = torch.zeros(2, C.CONTEXT_DIM)
    context[0, 0] = vx  # sample 1 stands still
    for rotate in (False, True):
        warped = ego_warp(history, context, rotate=rotate).numpy()
        assert warped.shape == (2, C.K, C.J)
        for k in range(1, C.K + 1):
            expect = _wall_field(3.0 - vx * k * C.DT)
            # The lookup is to the nearest 1-deg ray: within 1 cm over the wall's centre.
            np.testing.assert_allclose(warped[0, k - 1, 30:40], expect[30:40], atol=0.01)
        assert (warped[0, 0, :4] == C.R_MAX).all()  # (later the wall spreads into them)
        np.testing.assert_allclose(warped[1], np.repeat(history[1, -1:].numpy(), C.K, 0),
                                   atol=1e-5)


def test_history_yaw_matches_a_turn_and_ego_warp_keeps_turning() -> None:
    rate_deg = 40.0  # deg/s: 2 deg per frame, 8 deg over the window
    frames = [_wall_field(2.5, rate_deg * (h - C.HISTORY + 1) * C.DT) for h in range(C.HISTORY)]
    history = torch.tensor(np.stack([frames]), dtype=torch.float32)
    context = torch.zeros(1, C.CONTEXT_DIM)
    turned = float(torch.rad2deg(history_yaw(history, context))[0])
    assert turned == pytest.approx(rate_deg * (C.HISTORY - 1) * C.DT, abs=0.3)
    warped = ego_warp(history, context).numpy()[0]
    still = ego_warp(history, context, rotate=False).numpy()[0]
    for k in (1, 5, 10):
        expect = _wall_field(2.5, rate_deg * k * C.DT)
        # Rays 0-64 see what the current field saw (a 20 deg turn takes the rest past its edge);
        # the quarter-degree estimate is at most one ray off at the pillar's edges by step 10.
        err = np.abs(warped[k - 1, :65] - expect[:65]).mean()
        assert err < 0.05
        assert err < 0.2 * np.abs(still[k - 1, :65] - expect[:65]).mean()


def test_ego_warp_beats_persistence_on_static_samples_and_is_the_untrained_skip() -> None:
    s = synthetic_samples(200, seed=4)
    static = s["stratum"] == "static"
    history = torch.from_numpy(s["history"])
    context = torch.from_numpy(s["context"])
    warped = ego_warp(history, context).numpy()
    persistence = np.abs(s["future"] - s["history"][:, -1:, :])[static].mean()
    assert persistence > 0.1
    assert np.abs(s["future"] - warped)[static].mean() < 0.2 * persistence
    for skip_base in ("translate", "ego_warp"):
        model = FutureRayPredictor(PredictorConfig(skip_base=skip_base))
        last = model.range_head[-1]
        assert isinstance(last, torch.nn.Linear)
        torch.nn.init.zeros_(last.weight)
        with torch.no_grad():
            ranges, _ = model(history, context)
            cached, _ = model(history, context, model.skip_field(history, context))
        expect = ego_warp(history, context, rotate=skip_base == "ego_warp").numpy()
        np.testing.assert_allclose(ranges.numpy(), expect, atol=1e-6)
        np.testing.assert_allclose(cached.numpy(), expect, atol=1e-6)


def test_an_ego_warp_run_exports_an_onnx_model_that_matches(quick_config, tiny_dataset: Path,
                                                            tmp_path: Path) -> None:
    result = train_predictor(quick_config(tiny_dataset, tmp_path / "warp", epochs=1,
                                          skip_base="ego_warp"))
    torch_model = load_predictor(result.out / "best.pt")
    onnx_model = load_predictor(result.out / "best.onnx")
    s = synthetic_samples(9, seed=8)
    r_pt, _ = torch_model.predict(s["history"], s["context"])
    r_ox, _ = onnx_model.predict(s["history"], s["context"])
    assert float(np.abs(r_pt - r_ox).max()) < 1e-4
    assert torch_model.config["skip_base"] == "ego_warp"


def test_resume_of_a_run_saved_before_skip_base_names_it(quick_config, tiny_dataset: Path,
                                                         tmp_path: Path) -> None:
    from frtools.errors import TrainError
    from frtools.models.checkpoint import read_checkpoint, save_checkpoint

    config = quick_config(tiny_dataset, tmp_path / "old", epochs=1, skip_base="current")
    train_predictor(config)
    state = read_checkpoint(tmp_path / "old" / "last.pt")
    for name in ("skip_base", "curriculum_static_epochs"):  # as written before the fields
        del state["config"][name]
    save_checkpoint(tmp_path / "old" / "last.pt", state)
    with pytest.raises(TrainError, match="skip_base = 'current'"):
        train_predictor(quick_config(tiny_dataset, tmp_path / "old", epochs=2, resume=True))
