"""The FutureRay predictor: the paper's parameter count, shapes and the (0, 6] output range."""

from __future__ import annotations

import torch

from frtools import constants as C
from frtools.models.predictor import (EXPECTED_PARAMETERS, RANGE_FLOOR, FutureRayPredictor,
                                      PredictorConfig, count_parameters)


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
        history = 0.5 + torch.rand(3, C.HISTORY, C.J) * 5.0
        ranges, _ = model(history, torch.zeros(3, C.CONTEXT_DIM))
    expected = history[:, -1:, :].expand(-1, C.K, -1)
    # The softplus clips cost at most ln(2) / beta = 1.4 cm, only near the ends of the range.
    assert float((ranges - expected).abs().max()) < 0.015
    mid = (history[:, -1] > 1.0) & (history[:, -1] < 5.0)
    assert float((ranges[:, 0] - history[:, -1])[mid].abs().max()) < 1e-4
