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


# --- ego_unwarp: later-pose fields back to the current pose -------------------------------------

def _static_drive(*obstacles: object, vx: float, wz: float):
    """History (1, 5, J) and context (1, 6) of a robot driving at body (vx, 0, wz) through a
    static scene of `obstacles`; also the scene and the last history pose and time."""
    import numpy as np

    from frtools.core.geometry import planar_ranges
    from frtools.core.scene import Scene
    from frtools.features import context_features

    scene = Scene(scene_id="test-0000", cohort="demo", split="train", index=0,
                  family="crossing", stratum="static", start=(0.0, 0.0, 0.0), goal=(10.0, 0.0),
                  obstacles=tuple(obstacles), seed=1, cruise_speed_mps=1.8)  # type: ignore[arg-type]
    poses = [np.zeros(3)]
    for _ in range(C.HISTORY - 1):
        x, y, yaw = poses[-1]
        poses.append(np.array([x + vx * np.cos(yaw) * C.DT, y + vx * np.sin(yaw) * C.DT,
                               yaw + wz * C.DT]))
    p = np.stack(poses)
    t = np.arange(C.HISTORY) * C.DT
    h = planar_ranges(scene, t, p, C.BEARINGS_RAD).astype(np.float32)[None]
    ctx = context_features(h, vx=vx, vy=0.0, yaw=p[-1, 2])
    context = torch.from_numpy(ctx.reshape(1, -1).astype(np.float32))
    return torch.from_numpy(h), context, scene, p[-1], t[-1]


def _later_fields(scene, pose, t_s, history, context):
    """The exact fields of the static scene seen from the later poses the model assumes."""
    import numpy as np

    from frtools.core.geometry import planar_ranges
    from frtools.models.predictor import later_poses

    dx, dy, yaw = (v[0, :, 0].numpy().astype(np.float64) for v in later_poses(history, context))
    x0, y0, th0 = pose
    later = np.stack([x0 + np.cos(th0) * dx - np.sin(th0) * dy,
                      y0 + np.sin(th0) * dx + np.cos(th0) * dy, th0 + yaw], axis=-1)
    fields = planar_ranges(scene, np.full(C.K, t_s), later, C.BEARINGS_RAD)
    return torch.from_numpy(fields.astype(np.float32))[None]


def _wall():
    from frtools.core.scene import Obstacle

    # a flat wall whose face is 3.0 m ahead of the start
    return Obstacle(id=0, shape="box", size=(0.2, 20.0, 1.0), x0=3.1, y0=0.0, role="wall")


@pytest.mark.parametrize(("vx", "wz"), [(1.0, 0.0), (1.9, 0.0), (1.0, 0.6), (0.5, -0.9)])
def test_ego_unwarp_of_a_static_walls_later_fields_is_the_current_field(vx, wz):
    from frtools.models.predictor import ego_unwarp

    history, context, scene, pose, t_s = _static_drive(_wall(), vx=vx, wz=wz)
    later = _later_fields(scene, pose, t_s, history, context)
    current = history[:, -1:, :].expand(-1, C.K, -1)
    # what the planner would count twice: the wall 5 to 95 cm closer, or turned
    assert float((later - current).abs().mean()) > 0.25
    back = ego_unwarp(later, history, context)
    err = (back - current).abs()
    assert back.shape == (1, C.K, C.J)
    # the nearest-ray lookup's sawtooth on an oblique wall (1 deg rays) is the whole error
    assert float(err.mean()) < 0.01
    assert float(err.max()) < 0.08


def test_ego_unwarp_misses_only_occlusion_edges_behind_a_cylinder():
    from frtools.core.scene import Obstacle
    from frtools.models.predictor import ego_unwarp

    post = Obstacle(id=1, shape="cylinder", size=(0.4, 1.0), x0=2.0, y0=0.6, role="static")
    history, context, scene, pose, t_s = _static_drive(_wall(), post, vx=1.0, wz=0.0)
    later = _later_fields(scene, pose, t_s, history, context)
    current = history[:, -1:, :].expand(-1, C.K, -1)
    err = (ego_unwarp(later, history, context) - current).abs()
    assert float((later - current).abs().mean()) > 0.3
    assert float(err.quantile(0.9)) < 0.03
    # the wall the cylinder hides from one pose but not the other: a few rays per step
    assert float((err > 0.05).float().mean()) < 0.1


def test_ego_unwarp_of_a_stationary_robot_changes_nothing():
    from frtools.models.predictor import ego_unwarp, later_poses

    torch.manual_seed(0)
    history = (0.5 + torch.rand(1, C.J) * 5.5).expand(3, C.HISTORY, C.J).contiguous()
    ranges = 0.5 + torch.rand(3, C.K, C.J) * 5.4
    ranges[:, :, :7] = C.R_MAX                                   # no-return rays stay so
    context = torch.zeros(3, C.CONTEXT_DIM)
    assert float(later_poses(history, context)[2].abs().max()) == 0.0   # no turn matched
    assert float((ego_unwarp(ranges, history, context) - ranges).abs().max()) < 1e-5


# --- the "kalman" skip base ------------------------------------------------------------------

def _kalman_model():
    from dataclasses import asdict

    from frtools.planner.config import default_config

    model = FutureRayPredictor(PredictorConfig(
        skip_base="kalman", kalman=asdict(default_config().kalman))).eval()
    with torch.no_grad():  # a silent head: the model forecasts its skip base
        model.range_head[-1].weight.zero_()
        model.range_head[-1].bias.zero_()
    return model


def test_the_kalman_base_is_the_kalman_rollout_of_the_models_own_inputs_only():
    import numpy as np

    from frtools.core.kalman import kalman_forecast, poses_from_context
    from frtools.planner.config import default_config

    history, context, *_ = _static_drive(_wall(), vx=1.2, wz=0.0)
    history, context = history.expand(3, -1, -1).clone(), context.expand(3, -1).clone()
    context[1, 1] = 0.4                                 # sideways too
    context[2, :2] = 0.0                                # standing
    with torch.no_grad():
        ranges, _ = _kalman_model()(history, context)
    h, c = history.numpy(), context.numpy()
    twist = np.stack([c[:, 0], c[:, 1], np.zeros(3)], axis=-1).astype(np.float64)
    expected = kalman_forecast(h, rel_poses=poses_from_context(c), twist=twist,
                               config=default_config().kalman, ego=True)
    assert torch.equal(ranges, torch.from_numpy(expected).clamp(RANGE_FLOOR, C.R_MAX))


def test_a_kalman_base_without_its_filter_settings_is_refused():
    with pytest.raises(ValueError, match="kalman"):
        FutureRayPredictor(PredictorConfig(skip_base="kalman"))
