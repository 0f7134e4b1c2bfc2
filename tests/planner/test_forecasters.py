"""The four forecasters behind one interface, on hand-built scenes with known geometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from frtools import constants as C
from frtools.core.control import Privileged
from frtools.core.geometry import planar_ranges
from frtools.core.kalman import cast_segments
from frtools.core.scene import Obstacle, Scene, Segment
from frtools.errors import UsageError
from frtools.features import context_features
from frtools.planner.config import default_config
from frtools.planner.forecasters import FORECASTERS, make_forecaster
from frtools.planner.planner import analytic_risk

CENTER_J = 45


def scene_with(*obstacles: Obstacle) -> Scene:
    return Scene(scene_id="test-0000", cohort="demo", split="train", index=0,
                 family="crossing", stratum="dynamic", start=(0.0, 0.0, 0.0), goal=(10.0, 0.0),
                 obstacles=tuple(obstacles), seed=1, cruise_speed_mps=1.8)


WALL = Obstacle(id=0, shape="box", size=(0.2, 20.0, 1.0), x0=3.1, y0=0.0, role="wall")
"""A flat wall whose face is 3.0 m ahead of the start."""


def drive(scene: Scene, *, vx: float, wz: float = 0.0, t0: float = 0.0, n: int = 5 + C.K):
    """Poses (n, 3) and ranges (n, J) of a robot driving at body (vx, 0, wz) from the start."""
    poses = [np.array(scene.start, dtype=np.float64)]
    for _ in range(n - 1):
        x, y, yaw = poses[-1]
        poses.append(np.array([x + vx * np.cos(yaw) * C.DT, y + vx * np.sin(yaw) * C.DT,
                               yaw + wz * C.DT]))
    p = np.stack(poses)
    t = t0 + np.arange(n) * C.DT
    return p, planar_ranges(scene, t, p, C.BEARINGS_RAD).astype(np.float32), t


def inputs(ranges: np.ndarray, poses: np.ndarray, *, vx: float):
    h = ranges[:C.HISTORY][None]
    ctx = context_features(h, vx=vx, vy=0.0, yaw=poses[C.HISTORY - 1, 2])
    return h, ctx, h[:, -1], poses[:C.HISTORY][None]


def test_make_forecaster_names_and_errors() -> None:
    assert FORECASTERS == ("persistence", "kalman", "futureray", "oracle")
    with pytest.raises(UsageError, match="unknown forecaster 'lidar'"):
        make_forecaster("lidar")
    with pytest.raises(UsageError, match="needs --model"):
        make_forecaster("futureray")
    assert make_forecaster("oracle").privileged
    assert not make_forecaster("kalman").privileged


def test_persistence_repeats_the_current_field() -> None:
    poses, ranges, _ = drive(scene_with(WALL), vx=1.0)
    h, ctx, cur, _ = inputs(ranges, poses, vx=1.0)
    out, risk = make_forecaster("persistence").forecast(h, ctx, cur)
    assert out.shape == (1, C.K, C.J)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out[0], np.tile(cur[0], (C.K, 1)))
    assert risk[0] == pytest.approx(analytic_risk(cur, config=default_config())[0])


@pytest.mark.parametrize("with_poses", [True, False])
def test_kalman_moves_a_static_wall_with_the_robot(with_poses: bool) -> None:
    poses, ranges, _ = drive(scene_with(WALL), vx=1.0)
    h, ctx, cur, p = inputs(ranges, poses, vx=1.0)
    out, risk = make_forecaster("kalman").forecast(h, ctx, cur, poses=p if with_poses else None)
    truth = ranges[C.HISTORY:]
    # the wall gets 5 cm closer per step from 2.8 m at the last history frame
    np.testing.assert_allclose(out[0, :, CENTER_J], truth[:, CENTER_J], atol=0.02)
    assert np.abs(out[0] - truth).mean() < 0.03
    persistence = np.abs(np.tile(cur[0], (C.K, 1)) - truth).mean()
    assert persistence > 0.2  # what the rollout corrects
    assert 0.0 <= risk[0] <= 1.0


def test_kalman_in_the_current_frame_keeps_a_static_wall_where_it_is() -> None:
    # the planner's frame: the robot drives at the wall, but every step is cast from the
    # current pose, so the static wall stays at the current field's ranges
    poses, ranges, _ = drive(scene_with(WALL), vx=1.0)
    h, ctx, cur, p = inputs(ranges, poses, vx=1.0)
    out, _ = make_forecaster("kalman", frame="current").forecast(h, ctx, cur, poses=p)
    assert np.abs(out[0] - np.tile(cur[0], (C.K, 1))).mean() < 0.02
    later, _ = make_forecaster("kalman").forecast(h, ctx, cur, poses=p)
    assert later[0, -1, CENTER_J] < out[0, -1, CENTER_J] - 0.4  # 0.5 s at 1 m/s closer
    with pytest.raises(UsageError, match="kalman frame 'body'"):
        make_forecaster("kalman", frame="body")


def test_kalman_in_the_current_frame_is_the_future_geometry_from_the_current_pose() -> None:
    # the robot drives at 1 m/s toward a cylinder closing at 1.5 m/s: the current-frame rollout
    # is where the cylinder will be, seen from where the robot is now (the robot's own motion
    # is the planner's to roll out, not the field's)
    mover = Obstacle(id=0, shape="cylinder", size=(0.4, 1.0), x0=5.0, y0=0.0, role="crossing",
                     segments=(Segment(t0_s=0.0, duration_s=10.0, vx_mps=-1.5, vy_mps=0.0),))
    scene = scene_with(mover)
    poses, ranges, t = drive(scene, vx=1.0)
    h, ctx, cur, p = inputs(ranges, poses, vx=1.0)
    out, _ = make_forecaster("kalman", frame="current").forecast(h, ctx, cur, poses=p)
    now = np.repeat(poses[C.HISTORY - 1:C.HISTORY], C.K, axis=0)
    truth = planar_ranges(scene, t[C.HISTORY:], now, C.BEARINGS_RAD)
    np.testing.assert_allclose(out[0, :, CENTER_J], truth[:, CENTER_J], atol=0.1)
    # 1.5 m/s, not the 2.5 m/s closing speed the robot's own motion adds
    assert out[0, 0, CENTER_J] - out[0, -1, CENTER_J] == pytest.approx(0.675, abs=0.08)


def test_kalman_averages_range_noise_along_a_surface() -> None:
    # a static wall 3 m ahead seen through the sensor's noise (0.02 m + 1 %): each end point's
    # own five-frame velocity is noise of a few tenths of a m/s; averaged along the surface it
    # falls below the deadband, so the current-frame rollout keeps the wall where it is
    from dataclasses import replace

    from frtools.planner.forecasters import KalmanForecaster

    poses, ranges, _ = drive(scene_with(WALL), vx=0.0)
    noisy = ranges + np.random.default_rng(3).normal(size=ranges.shape) * (0.02 + 0.01 * ranges)
    h, ctx, cur, p = inputs(noisy.astype(np.float32), poses, vx=0.0)
    cfg = default_config()
    alone = replace(cfg, kalman=replace(cfg.kalman, smooth_rays=0.0))
    # the share of rays whose last step moved more than 10 cm from where the filter has them
    bent = [(np.abs(f.forecast(h, ctx, cur, poses=p)[0][0, -1] - cur[0]) > 0.1).mean()
            for f in (KalmanForecaster(cfg, frame="current"),
                      KalmanForecaster(alone, frame="current"))]
    assert bent[0] < 0.1
    assert bent[1] > 0.3


def test_kalman_uses_odometry_yaw_rate_when_turning() -> None:
    poses, ranges, _ = drive(scene_with(WALL), vx=0.5, wz=0.8)
    h, ctx, cur, p = inputs(ranges, poses, vx=0.5)
    truth = ranges[C.HISTORY:]
    with_odom, _ = make_forecaster("kalman").forecast(h, ctx, cur, poses=p)
    without, _ = make_forecaster("kalman").forecast(h, ctx, cur)
    err_odom = np.abs(with_odom[0] - truth)[:, 10:80].mean()
    err_ctx = np.abs(without[0] - truth)[:, 10:80].mean()
    assert err_odom < 0.05
    assert err_odom < err_ctx


def test_kalman_tracks_an_approaching_obstacle() -> None:
    mover = Obstacle(id=0, shape="cylinder", size=(0.4, 1.0), x0=4.0, y0=0.0, role="crossing",
                     segments=(Segment(t0_s=0.0, duration_s=10.0, vx_mps=-1.5, vy_mps=0.0),))
    scene = scene_with(mover)
    poses, ranges, _ = drive(scene, vx=0.0)
    h, ctx, cur, p = inputs(ranges, poses, vx=0.0)
    out, _ = make_forecaster("kalman").forecast(h, ctx, cur, poses=p)
    truth = ranges[C.HISTORY:]
    # the cylinder's nearest point closes at 1.5 m/s, 7.5 cm per step (0.75 m over the horizon,
    # which persistence misses); five frames pin the rate down to a few cm over the horizon
    np.testing.assert_allclose(out[0, :, CENTER_J], truth[:, CENTER_J], atol=0.08)
    hit = truth < C.R_MAX
    kalman_err = np.abs(out[0] - truth)[hit].mean()
    persistence_err = np.abs(np.tile(cur[0], (C.K, 1)) - truth)[hit].mean()
    assert kalman_err < 0.5 * persistence_err


def test_oracle_is_future_geometry_from_the_current_pose() -> None:
    mover = Obstacle(id=0, shape="cylinder", size=(0.3, 1.0), x0=2.0, y0=-2.0, role="crossing",
                     segments=(Segment(t0_s=0.0, duration_s=10.0, vx_mps=0.0, vy_mps=2.0),))
    scene = scene_with(mover)
    poses, ranges, t = drive(scene, vx=1.0)
    h, ctx, cur, p = inputs(ranges, poses, vx=1.0)
    oracle = make_forecaster("oracle")
    t_now = t[C.HISTORY - 1]
    out, _ = oracle.forecast(h, ctx, cur, [Privileged(scene=scene, t_s=t_now)], poses=p)
    pose_now = np.repeat(poses[C.HISTORY - 1][None], C.K, axis=0)
    expect = planar_ranges(scene, t_now + np.arange(1, C.K + 1) * C.DT, pose_now,
                           C.BEARINGS_RAD)
    np.testing.assert_allclose(out[0], expect, rtol=1e-6)
    with pytest.raises(UsageError, match="privileged"):
        oracle.forecast(h, ctx, cur)


def test_oracle_batch_of_two_scenes_equals_each_anchor_alone() -> None:
    # replay hands the oracle a log's anchors as one batch (one cast per scene); a batch that
    # mixes scenes, times and the later-pose frame must give each anchor's own field
    crossing = scene_with(Obstacle(id=0, shape="cylinder", size=(0.3, 1.0), x0=2.0, y0=-2.0,
                                   role="crossing", segments=(Segment(
                                       t0_s=0.0, duration_s=10.0, vx_mps=0.0, vy_mps=2.0),)))
    boxed = scene_with(Obstacle(id=0, shape="box", size=(0.4, 0.6, 1.0), x0=2.5, y0=0.3,
                                role="static"))
    poses, ranges, t = drive(crossing, vx=1.0)
    h, ctx, cur, p = inputs(ranges, poses, vx=1.0)
    later = np.column_stack([1.0 + 0.05 * np.arange(1, C.K + 1), np.zeros(C.K), np.zeros(C.K)])
    privileged = [Privileged(scene=crossing, t_s=float(t[C.HISTORY - 1])),
                  Privileged(scene=boxed, t_s=0.3),
                  Privileged(scene=crossing, t_s=0.1, future_poses=later)]
    oracle = make_forecaster("oracle")
    batch = (np.repeat(h, 3, axis=0), np.repeat(ctx, 3, axis=0), np.repeat(cur, 3, axis=0))
    out, risk = oracle.forecast(*batch, privileged, poses=np.repeat(p, 3, axis=0))
    for i, priv in enumerate(privileged):
        alone, alone_risk = oracle.forecast(h, ctx, cur, [priv], poses=p)
        np.testing.assert_array_equal(out[i], alone[0])
        assert risk[i] == alone_risk[0]
    assert not np.array_equal(out[0], out[1])  # two scenes, two fields
    assert out[1].min() < 2.5 < out[0][:, C.J // 2].min()  # the box ahead, the crosser not yet


def test_kalman_of_an_empty_field_is_empty() -> None:
    h = np.full((1, C.HISTORY, C.J), C.R_MAX, dtype=np.float32)
    ctx = context_features(h, vx=1.0, vy=0.0, yaw=0.0)
    out, risk = make_forecaster("kalman").forecast(h, ctx, h[:, -1])
    np.testing.assert_array_equal(out, np.full((1, C.K, C.J), C.R_MAX, dtype=np.float32))
    assert risk[0] < 1e-6


def _cast_every_pair(a: np.ndarray, b: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """cast_segments' crossing test over every (ray, segment) pair: the reference it must equal."""
    cos, sin = np.cos(C.BEARINGS_RAD)[:, None], np.sin(C.BEARINGS_RAD)[:, None]
    ex, ey = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    ax, ay = a[..., 0], a[..., 1]
    denom = cos * ey[..., None, :] - sin * ex[..., None, :]
    safe = np.where(np.abs(denom) > 1e-12, denom, np.inf)
    t = (ax * ey - ay * ex)[..., None, :] / safe
    u = (ax[..., None, :] * sin - ay[..., None, :] * cos) / safe
    hit = ok[..., None, :] & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
    nearest: np.ndarray = np.where(hit, t, C.R_MAX).min(axis=-1, initial=C.R_MAX)
    clipped: np.ndarray = np.clip(nearest, 0.05, C.R_MAX)
    return clipped


def test_kalman_cast_tests_only_nearby_rays_and_finds_every_crossing() -> None:
    # Segments of a field (ends on neighbouring bearings), random ones anywhere (behind the
    # robot too), ends exactly on rays, zero-length ones, ones through and nearly through the
    # origin, an end at the origin and non-finite ends: the ranges equal the every-pair test's
    # bit for bit.
    g = np.random.default_rng(3)
    r = g.uniform(0.05, 6.0, (6, 40))
    th = g.uniform(-1.0, 1.0, (6, 40))
    th2 = th + g.choice([-1.0, 1.0], (6, 40)) * np.deg2rad(C.BEARING_STEP_DEG)
    r2 = r + g.normal(0.0, 0.2, (6, 40))
    field_a = np.stack([r * np.cos(th), r * np.sin(th)], axis=-1)
    field_b = np.stack([r2 * np.cos(th2), r2 * np.sin(th2)], axis=-1)
    anywhere_a = g.uniform(-8.0, 8.0, (6, 40, 2))
    anywhere_b = anywhere_a + g.normal(0.0, 2.0, (6, 40, 2))
    j = g.integers(0, C.J, (6, 40))
    on_ray_a = np.stack([r * np.cos(C.BEARINGS_RAD[j]), r * np.sin(C.BEARINGS_RAD[j])], axis=-1)
    on_ray_b = on_ray_a.copy()
    nxt = (j + 1) % C.J
    on_ray_b[:, ::2] = np.stack([r * np.cos(C.BEARINGS_RAD[nxt]),
                                 r * np.sin(C.BEARINGS_RAD[nxt])], axis=-1)[:, ::2]
    through_a = g.uniform(-3.0, 3.0, (6, 40, 2))
    through_b = -through_a * g.uniform(0.0, 2.0, (6, 40, 1)) + g.normal(0.0, 1e-9, (6, 40, 2))
    a = np.concatenate([field_a, anywhere_a, on_ray_a, through_a])  # (24, 40, 2)
    b = np.concatenate([field_b, anywhere_b, on_ray_b, through_b])
    a[6, 0] = 0.0
    a[7, 1, 1] = np.nan
    b[8, 2, 0] = np.inf
    ok = g.random(a.shape[:-1]) > 0.2
    expected = _cast_every_pair(a, b, ok)
    assert ((expected > 0.05) & (expected < C.R_MAX)).sum() > 500  # crossings, not only clips
    np.testing.assert_array_equal(cast_segments(a, b, ok), expected)
    none = np.zeros((3, 0, 2))
    np.testing.assert_array_equal(cast_segments(none, none, np.zeros((3, 0), bool)),
                                  np.full((3, C.J), C.R_MAX))


def test_bad_shapes_name_the_expected_shapes() -> None:
    with pytest.raises(UsageError, match=r"history \(B, 5, 90\)"):
        make_forecaster("persistence").forecast(np.zeros((5, 90)), np.zeros(6), np.zeros(90))


def test_futureray_runs_a_checkpoint_and_its_onnx_export(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from frtools.models.checkpoint import FORMAT, save_checkpoint
    from frtools.models.predictor import FutureRayPredictor, PredictorConfig

    torch.manual_seed(0)
    cfg = PredictorConfig(frame_hidden=16, frame_embed=8, gru_hidden=8, context_hidden=16,
                          range_hidden=16, risk_hidden=8)
    model = FutureRayPredictor(cfg).eval()
    path = save_checkpoint(tmp_path / "best.pt", {
        "format": FORMAT, "schema_version": C.SCHEMA_VERSION, "model": model.state_dict(),
        "model_config": cfg.to_dict(), "config": {}, "risk_threshold": 0.37,
    })
    poses, ranges, _ = drive(scene_with(WALL), vx=1.0)
    h, ctx, cur, p = inputs(ranges, poses, vx=1.0)
    fr = make_forecaster("futureray", model_path=path)
    assert fr.risk_threshold == pytest.approx(0.37)
    assert not fr.privileged
    out, risk = fr.forecast(h, ctx, cur, poses=p)
    assert out.shape == (1, C.K, C.J)
    assert risk.shape == (1,)
    assert np.all((out > 0) & (out <= C.R_MAX))
    assert 0.0 <= risk[0] <= 1.0
    with torch.no_grad():
        ref, logit = model(torch.from_numpy(h), torch.from_numpy(ctx))
    np.testing.assert_allclose(out, ref.numpy(), rtol=1e-5, atol=1e-5)
    assert risk[0] == pytest.approx(float(torch.sigmoid(logit)[0]), abs=1e-6)


def test_as_planned_is_the_closed_loop_controllers_forecaster() -> None:
    from frtools.planner.controller import PlannerController
    from frtools.planner.forecasters import KalmanForecaster, as_planned, make_forecaster

    later = make_forecaster("kalman")
    assert isinstance(later, KalmanForecaster)
    assert later.frame == "later"
    planned = as_planned(later)
    assert isinstance(planned, KalmanForecaster)
    assert planned.frame == "current"
    controller_model = PlannerController(forecaster="kalman").model
    assert isinstance(controller_model, KalmanForecaster)
    assert controller_model.frame == planned.frame
    persistence = make_forecaster("persistence")
    assert as_planned(persistence) is persistence


def warp_checkpoint(path: Path) -> Path:
    """A tiny ego_warp predictor with a silent range head: its later-pose forecast is the
    current field seen from the later poses, the static-world forecast; risk ~0."""
    import torch

    from frtools.models.checkpoint import FORMAT, save_checkpoint
    from frtools.models.predictor import FutureRayPredictor, PredictorConfig

    torch.manual_seed(0)
    cfg = PredictorConfig(frame_hidden=16, frame_embed=8, gru_hidden=8, context_hidden=16,
                          range_hidden=16, risk_hidden=8, skip_base="ego_warp")
    model = FutureRayPredictor(cfg).eval()
    with torch.no_grad():
        model.range_head[-1].weight.zero_()
        model.range_head[-1].bias.zero_()
        model.risk_head[-1].weight.zero_()
        model.risk_head[-1].bias.fill_(-5.0)
    return save_checkpoint(path, {
        "format": FORMAT, "schema_version": C.SCHEMA_VERSION, "model": model.state_dict(),
        "model_config": cfg.to_dict(), "config": {}, "risk_threshold": 0.5,
    })


def test_futureray_in_the_current_frame_keeps_a_static_wall_where_it_is(tmp_path: Path) -> None:
    import torch

    from frtools.models.predictor import ego_unwarp
    from frtools.planner.forecasters import FutureRayForecaster, as_planned

    path = warp_checkpoint(tmp_path / "best.pt")
    poses, ranges, _ = drive(scene_with(WALL), vx=1.5)
    h, ctx, cur, p = inputs(ranges, poses, vx=1.5)
    later = make_forecaster("futureray", model_path=path)
    assert isinstance(later, FutureRayForecaster)
    assert later.frame == "later"
    out_later, risk_later = later.forecast(h, ctx, cur, poses=p)
    # the labels' frame: the wall 7.5 cm closer per step, 0.75 m at the horizon
    assert out_later[0, 0, CENTER_J] - out_later[0, -1, CENTER_J] == pytest.approx(0.675,
                                                                                   abs=0.03)
    here = as_planned(later)
    assert isinstance(here, FutureRayForecaster)
    assert here.frame == "current"
    assert here.loaded is later.loaded  # the same model, not loaded twice
    out_here, risk_here = here.forecast(h, ctx, cur, poses=p)
    np.testing.assert_array_equal(risk_here, risk_later)
    np.testing.assert_allclose(out_here, ego_unwarp(torch.from_numpy(out_later),
                                                    torch.from_numpy(h),
                                                    torch.from_numpy(ctx)).numpy(), atol=1e-6)
    # the planner's frame: the static wall stays at the current field's ranges
    assert np.abs(out_here[0] - np.tile(cur[0], (C.K, 1))).max() < 0.08
    assert np.abs(out_here[0] - np.tile(cur[0], (C.K, 1))).mean() < 0.01
    with pytest.raises(UsageError, match="futureray frame 'body'"):
        make_forecaster("futureray", model_path=path, frame="body")


def test_the_controller_plans_futureray_in_the_current_frame(tmp_path: Path) -> None:
    # driving at 1.8 m/s toward a wall 3 m ahead: on the later-pose field the planner sees the
    # wall closing at twice its speed and swerves; on the current-pose one it holds the route.
    # Both check the same later-pose field against the later-pose Kalman rollout.
    from frtools.core.control import Observation
    from frtools.planner.controller import PlannerController
    from frtools.planner.forecasters import FutureRayForecaster
    from frtools.planner.planner import FORWARD

    path = warp_checkpoint(tmp_path / "best.pt")
    poses, ranges, _ = drive(scene_with(WALL), vx=1.8, n=6)
    runs = {}
    for frame, ctl in (("current", PlannerController(forecaster="futureray", model_path=path)),
                       ("later", PlannerController(
                           forecaster=FutureRayForecaster(path, frame="later")))):
        assert isinstance(ctl.model, FutureRayForecaster)
        assert ctl.model.frame == frame
        ticks = []
        for i in range(len(poses)):
            seen = ranges[max(0, i - C.HISTORY + 1):i + 1]
            history = np.concatenate([np.repeat(seen[:1], C.HISTORY - len(seen), 0), seen])
            out = ctl.act(Observation(t_s=i * C.DT, history=history, pose=poses[i],
                                      twist=np.array([1.8, 0.0, 0.0]),
                                      goal=np.array([10.0, 0.0])))
            assert out.forecast is not None
            assert out.decision is not None
            ticks.append((out.decision.fields, out.forecast.ranges, ranges[i]))
        runs[frame] = ticks
    for fields, logged, now in runs["current"]:
        assert fields["chosen"] == FORWARD
        assert fields["field_source"] == "forecast"
        # /frtools/forecast logs the field planned on: the wall where it is now
        assert abs(logged[-1, CENTER_J] - now[CENTER_J]) < 0.03
    assert any(f["chosen"] != FORWARD for f, _, _ in runs["later"])
    assert [f["disagreement_m"] for f, _, _ in runs["current"]] == \
        [f["disagreement_m"] for f, _, _ in runs["later"]]


def turning_batch() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Three anchors of a robot turning at 0.6 rad/s past a crossing cylinder and a wall: the
    yaw match, the tracking and both casts all do something."""
    mover = Obstacle(id=1, shape="cylinder", size=(0.3, 1.0), x0=3.0, y0=-1.5,
                     role="crossing",
                     segments=(Segment(t0_s=0.0, duration_s=10.0, vx_mps=0.0, vy_mps=1.2),))
    poses, ranges, _ = drive(scene_with(WALL, mover), vx=1.2, wz=0.6, n=3 + C.HISTORY)
    parts = [inputs(ranges[i:], poses[i:], vx=1.2) for i in range(3)]
    h, ctx, cur, p = (np.concatenate(x) for x in zip(*parts, strict=True))
    return h, ctx, cur, p


def test_kalman_forecast_pair_is_both_frames_tracked_once() -> None:
    from frtools.planner.forecasters import KalmanForecaster

    h, ctx, cur, p = turning_batch()
    kalman = make_forecaster("kalman")
    assert isinstance(kalman, KalmanForecaster)
    pair = kalman.forecast_pair(h, ctx, cur, poses=p)
    for ranges, risk, frame in ((pair.later, pair.later_risk, "later"),
                                (pair.current, pair.current_risk, "current")):
        alone, alone_risk = make_forecaster("kalman", frame=frame).forecast(h, ctx, cur, poses=p)
        np.testing.assert_array_equal(ranges, alone)
        np.testing.assert_array_equal(risk, alone_risk)
    assert np.abs(pair.later - pair.current).max() > 0.3  # the frames differ: a real check


def test_futureray_forecast_pair_is_both_frames_from_one_pass(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from frtools.models.checkpoint import FORMAT, save_checkpoint
    from frtools.models.predictor import (
        FutureRayPredictor,
        PredictorConfig,
        ego_unwarp,
        later_poses,
    )
    from frtools.planner.forecasters import FutureRayForecaster

    torch.manual_seed(3)  # a random range head: the learned change is not zero
    cfg = PredictorConfig(frame_hidden=16, frame_embed=8, gru_hidden=8, context_hidden=16,
                          range_hidden=16, risk_hidden=8, skip_base="ego_warp")
    path = save_checkpoint(tmp_path / "best.pt", {
        "format": FORMAT, "schema_version": C.SCHEMA_VERSION,
        "model": FutureRayPredictor(cfg).state_dict(), "model_config": cfg.to_dict(),
        "config": {}, "risk_threshold": 0.5})
    h, ctx, cur, p = turning_batch()
    yaw = later_poses(torch.from_numpy(h), torch.from_numpy(ctx))[2][:, -1, 0]
    assert float(yaw.abs().min()) > 0.05  # the yaw match the pass shares found the turn
    fr = make_forecaster("futureray", model_path=path)
    assert isinstance(fr, FutureRayForecaster)
    pair = fr.forecast_pair(h, ctx, cur, poses=p)
    later, risk = fr.forecast(h, ctx, cur, poses=p)
    here, here_risk = fr.in_frame("current").forecast(h, ctx, cur, poses=p)
    np.testing.assert_array_equal(pair.later, later)  # the model's own warp base, in its graph
    np.testing.assert_array_equal(pair.current, here)
    # the conversion with the shared yaw match is the one that matches it again
    np.testing.assert_array_equal(pair.current, np.clip(ego_unwarp(
        torch.from_numpy(later), torch.from_numpy(h), torch.from_numpy(ctx)).numpy(), 1e-3,
        C.R_MAX))
    np.testing.assert_array_equal(pair.later_risk, risk)
    np.testing.assert_array_equal(pair.current_risk, here_risk)
    assert np.abs(pair.later - pair.current).max() > 0.1
