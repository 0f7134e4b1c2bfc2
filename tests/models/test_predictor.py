"""The FutureRay predictor: the paper's parameter count, shapes and the (0, 6] output range."""

from __future__ import annotations

import math

import pytest
import torch

from frtools import constants as C
from frtools.models.predictor import (
    EXPECTED_PARAMETERS,
    RANGE_FLOOR,
    SOFT_CLIP_BETA,
    FutureRayPredictor,
    PredictorConfig,
    count_parameters,
)


def test_parameter_count_is_the_papers():
    assert EXPECTED_PARAMETERS == 504_709
    assert count_parameters(FutureRayPredictor()) == 504_709
    # The output parametrisation adds no parameters.
    assert count_parameters(FutureRayPredictor(PredictorConfig(skip=False))) == 504_709


def test_shapes_and_output_range_on_extreme_inputs():
    torch.manual_seed(0)
    model = FutureRayPredictor().eval()
    history = torch.cat([torch.full((2, C.HISTORY, C.J), C.R_MAX),
                         torch.full((2, C.HISTORY, C.J), 0.05),
                         torch.rand(2, C.HISTORY, C.J) * C.R_MAX])
    context = torch.randn(6, C.CONTEXT_DIM) * 3
    # Push the head far in both directions: the output must stay in (0, R_MAX].
    with torch.no_grad():
        for scale in (1.0, 1e3, -1e3):
            model.range_head[-1].bias.fill_(scale)
            ranges, risk_logit = model(history, context)
            assert ranges.shape == (6, C.K, C.J)
            assert risk_logit.shape == (6,)
            assert float(ranges.min()) >= RANGE_FLOOR > 0
            assert float(ranges.max()) <= C.R_MAX


def test_skip_forecasts_persistence_when_the_head_is_silent():
    model = FutureRayPredictor().eval()
    with torch.no_grad():
        model.range_head[-1].weight.zero_()
        model.range_head[-1].bias.zero_()
        history = 0.5 + torch.rand(3, C.HISTORY, C.J) * 5.5
        history[:, -1, :10] = C.R_MAX                      # no-return rays
        ranges, _ = model(history, torch.zeros(3, C.CONTEXT_DIM))
    # The hard clip is exact: a 6.0 m ray forecasts 6.0 m, every other ray its current value.
    assert torch.equal(ranges, history[:, -1:, :].expand(-1, C.K, -1))


def test_soft_clip_of_older_checkpoints_is_kept():
    # A checkpoint's model_config from before the clip field rebuilds the softplus clips.
    config = PredictorConfig.from_dict({"skip": True})
    assert config.clip == "soft"
    assert PredictorConfig.from_dict(PredictorConfig().to_dict()).clip == "hard"
    model = FutureRayPredictor(config).eval()
    with torch.no_grad():
        model.range_head[-1].weight.zero_()
        model.range_head[-1].bias.zero_()
        history = torch.full((1, C.HISTORY, C.J), C.R_MAX)
        ranges, _ = model(history, torch.zeros(1, C.CONTEXT_DIM))
    # The softplus clips leave a 6.0 m ray ln(2) / beta = 1.4 cm short.
    assert abs(float(ranges.max()) - (C.R_MAX - math.log(2) / SOFT_CLIP_BETA)) < 1e-5


def test_hard_clip_passes_the_gradient_of_a_ray_pushed_past_the_range_limit():
    # A far ray whose head output overshoots 6 m still learns that an obstacle appeared there;
    # under the soft clip that gradient was ~sigmoid(-50 * 0.5), i.e. gone.
    torch.manual_seed(0)
    grads = {}
    for clip in ("hard", "soft"):
        model = FutureRayPredictor(PredictorConfig(clip=clip))
        with torch.no_grad():
            model.range_head[-1].weight.zero_()
            model.range_head[-1].bias.fill_(0.5)           # every ray forecast 0.5 m further
        history = torch.full((1, C.HISTORY, C.J), C.R_MAX)
        ranges, _ = model(history, torch.zeros(1, C.CONTEXT_DIM))
        assert float(ranges.detach().max()) <= C.R_MAX
        (ranges - 2.0).abs().mean().backward()             # the target: an obstacle at 2 m
        grads[clip] = float(model.range_head[-1].bias.grad.abs().sum())
    assert grads["hard"] == pytest.approx(1.0, rel=1e-5)   # d mean|r - 2| / d bias, all entries
    assert grads["soft"] < 1e-9


def test_unknown_clip_is_refused():
    with pytest.raises(ValueError, match="clip"):
        FutureRayPredictor(PredictorConfig(clip="tanh"))
