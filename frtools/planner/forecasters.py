"""The four forecasters the planner compares (docs/format.md, section 10), behind one interface.

`forecast(history (B, 5, 90), context (B, 6), current (B, 90), privileged=None, poses=None)
 -> (ranges (B, 10, 90) float32 metres in (0, 6], risk (B,) float32 in [0, 1])`

- persistence: the current field repeated; analytic risk.
- kalman: causal Cartesian Kalman rollout of the observed end points (frtools/core/kalman.py);
  analytic risk of its field.
- futureray: the trained predictor (a train checkpoint or its ONNX export); its risk head, with
  the risk threshold chosen in training, both in the analytic risk's units through the model's
  validation calibration (frtools.train.metrics.risk_calibration).
- oracle: PRIVILEGED. Obstacles at their future positions (scene geometry), cast from the current
  pose; analytic risk. An upper bound for diagnostics, never an online method in a comparison.

Frames. The labels (docs/format.md section 3) see step k from the robot's later pose at
t + k DT; the planner reads every step from the current pose. kalman and futureray forecast in
either frame (`frame="later"`, the default, is the labels' frame: forecast error is measured
there and the validity check compares the two there); the closed-loop controller plans on
frame "current" (`as_planned`), as the oracle casts from the current pose. Planning on a
later-pose field counts the robot's own motion twice: once in the field, once in the
planner's rollouts from the current pose.

`poses` (B, HISTORY, 3) are the odometry poses (world x, y, yaw) of the history frames, oldest
first: kalman uses them for ego-motion compensation (without them it assumes constant body
velocity from the context), oracle needs the last one. Analytic risk is
sigmoid((1.65 m - field minimum) / 0.15 m) (planner.analytic_risk; pipelines/planner.toml [risk]).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.core.control import Privileged
from frtools.core.kalman import (
    kalman_forecast,
    kalman_frames,
    poses_from_context,
    relative_poses,
)
from frtools.errors import ModelError, UsageError
from frtools.planner.config import PlannerConfig, default_config
from frtools.planner.planner import analytic_risk

FORECASTERS = ("persistence", "kalman", "futureray", "oracle")
"""Names accepted by make_forecaster (and `frtools record --forecaster`)."""
FRAMES = ("later", "current")
"""Where kalman and futureray see step k from: the robot's later pose (the labels' frame), or
the current pose (the planner's)."""


def _check_frame(name: str, frame: str) -> str:
    if frame not in FRAMES:
        raise UsageError(f"{name} frame {frame!r}: expected one of {', '.join(FRAMES)}")
    return frame


class Forecaster(Protocol):
    """What the planner needs from a forecaster."""

    name: str
    privileged: bool
    """True only for the oracle."""
    risk_threshold: float
    """Risk at or above this is active in the planner."""

    def forecast(self, history: ArrayLike, context: ArrayLike, current: ArrayLike,
                 privileged: list[Privileged] | None = None, *,
                 poses: ArrayLike | None = None) -> tuple[NDArray[np.float32],
                                                          NDArray[np.float32]]:
        """(B, 5, 90), (B, 6), (B, 90) -> ranges (B, 10, 90), risk (B,)."""


def _check(history: ArrayLike, context: ArrayLike,
           current: ArrayLike) -> tuple[NDArray[np.float32], NDArray[np.float32],
                                        NDArray[np.float32]]:
    h = np.asarray(history, dtype=np.float32)
    c = np.asarray(context, dtype=np.float32)
    r = np.asarray(current, dtype=np.float32)
    b = h.shape[0] if h.ndim == 3 else -1
    if h.shape != (b, C.HISTORY, C.J) or c.shape != (b, C.CONTEXT_DIM) or r.shape != (b, C.J):
        raise UsageError(f"forecast() wants history (B, {C.HISTORY}, {C.J}), context "
                         f"(B, {C.CONTEXT_DIM}), current (B, {C.J}); got {h.shape}, {c.shape}, "
                         f"{r.shape}")
    return h, c, r


class _AnalyticRisk:
    """A forecaster whose risk is the planner's analytic risk of its own field (persistence,
    kalman, oracle), active at the configured analytic threshold."""

    def __init__(self, config: PlannerConfig) -> None:
        self.config = config
        self.risk_threshold = config.risk.analytic_threshold


class PersistenceForecaster(_AnalyticRisk):
    """The current field repeated over the horizon; analytic risk."""

    name = "persistence"
    privileged = False

    def forecast(self, history: ArrayLike, context: ArrayLike, current: ArrayLike,
                 privileged: list[Privileged] | None = None, *,
                 poses: ArrayLike | None = None) -> tuple[NDArray[np.float32],
                                                          NDArray[np.float32]]:
        """Repeat `current` K times."""
        _, _, r = _check(history, context, current)
        ranges = np.repeat(r[:, None, :], C.K, axis=1)
        return ranges, analytic_risk(ranges, config=self.config)


class KalmanForecaster(_AnalyticRisk):
    """Causal Cartesian Kalman rollout (frtools/core/kalman.py); analytic risk.

    frame "later" (the default) casts each step from the robot's predicted later pose, the
    labels' definition (docs/format.md section 3), so its forecast error compares with the
    learned forecaster's and it can check a learned forecast (planner.validity). frame "current"
    casts every step from the current pose, the frame the planner reads a forecast in: the
    closed-loop controller plans on that one (as the oracle casts from the current pose in
    closed loop). Planning on the later-pose field counted the robot's own motion twice (once
    in the field, once in the planner's rollouts and corridors from the current pose), and
    since that motion follows the chosen heading, each choice changed the next tick's field."""

    name = "kalman"
    privileged = False

    def __init__(self, config: PlannerConfig, *, frame: str = "later") -> None:
        super().__init__(config)
        self.frame = _check_frame("kalman", frame)

    def forecast(self, history: ArrayLike, context: ArrayLike, current: ArrayLike,
                 privileged: list[Privileged] | None = None, *,
                 poses: ArrayLike | None = None) -> tuple[NDArray[np.float32],
                                                          NDArray[np.float32]]:
        """Track the window's end points and roll them out K steps."""
        h, rel, twist = self._inputs(history, context, current, poses)
        ranges = kalman_forecast(h, rel_poses=rel, twist=twist, config=self.config.kalman,
                                 ego=self.frame == "later")
        return ranges, analytic_risk(ranges, config=self.config)

    def forecast_pair(self, history: ArrayLike, context: ArrayLike, current: ArrayLike, *,
                      poses: ArrayLike | None = None) -> FramePair:
        """The forecast in both frames, the window tracked once (what forecast() gives with
        frame "later" and with frame "current")."""
        h, rel, twist = self._inputs(history, context, current, poses)
        later, here = kalman_frames(h, rel_poses=rel, twist=twist, config=self.config.kalman)
        return FramePair(later=later, later_risk=analytic_risk(later, config=self.config),
                         current=here, current_risk=analytic_risk(here, config=self.config))

    @staticmethod
    def _inputs(history: ArrayLike, context: ArrayLike, current: ArrayLike,
                poses: ArrayLike | None) -> tuple[NDArray[np.float32], NDArray[np.float64],
                                                  NDArray[np.float64]]:
        """(history, history poses in the current body frame, twist) for the rollout."""
        h, c, _ = _check(history, context, current)
        if poses is None:
            rel = poses_from_context(c)
            wz = np.zeros(h.shape[0])
        else:
            p = np.asarray(poses, dtype=np.float64)
            if p.shape != (h.shape[0], C.HISTORY, 3):
                raise UsageError(f"kalman: poses must be (B, {C.HISTORY}, 3); got {p.shape}")
            rel = relative_poses(p)
            wz = -rel[:, -2, 2] / C.DT  # yaw of the previous frame relative to now
        twist = np.stack([c[:, 0].astype(np.float64), c[:, 1].astype(np.float64), wz], axis=-1)
        return h, rel, twist


class FramePair(NamedTuple):
    """One forecast in the labels' frame and in the planner's (forecast_pair)."""

    later: NDArray[np.float32]
    """(B, K, J) metres, step k seen from the robot's later pose (frame "later")."""
    later_risk: NDArray[np.float32]
    current: NDArray[np.float32]
    """(B, K, J) metres, step k seen from the current pose (frame "current")."""
    current_risk: NDArray[np.float32]


class FutureRayFrames(NamedTuple):
    """One FutureRay forecast in both frames."""

    later: NDArray[np.float32]
    """(B, K, J) metres, step k seen from the robot's later pose: the model's own output."""
    current: NDArray[np.float32]
    """(B, K, J) metres, the same forecast seen from the current pose (ego_unwarp)."""
    risk: NDArray[np.float32]
    """(B,) the risk head's probability, calibrated (LoadedPredictor.calibrated)."""


class FutureRayForecaster:
    """The trained predictor; its risk head and the risk threshold chosen in training, both
    through the model's risk calibration where it has one (into the analytic risk's units: the
    planner's speed cap reads the risk as a level).

    The model forecasts in the labels' frame, step k seen from the robot's later pose. frame
    "current" converts each step to the current pose with frtools.models.predictor.ego_unwarp:
    the inverse of the ego-motion the model's skip base assumes (a_t's body velocity held along
    a straight line; with the ego_warp base also the history's matched yaw rate). The
    closed-loop controller plans on that field and checks the later one against the
    later-frame Kalman rollout (planner.validity)."""

    name = "futureray"
    privileged = False

    def __init__(self, model_path: str | Path, *, frame: str = "later") -> None:
        from frtools.models.checkpoint import load_predictor  # torch only when asked for

        self.frame = _check_frame("futureray", frame)
        self.loaded = load_predictor(model_path)
        self.model_path = Path(model_path)
        # One forecast per 20 Hz tick is a few small matmuls: with more than one intra-op thread,
        # torch's worker threads spin-wait against the simulator for the same cores, which made
        # closed-loop recording ~20x slower on 2 cores. One thread costs nothing at batch 1.
        import torch

        torch.set_num_threads(1)
        # the threshold chosen in training, in the calibrated risk's units (the same scores
        # reach it: LoadedPredictor.calibrated)
        self.risk_threshold = self.loaded.level_threshold

    def in_frame(self, frame: str) -> FutureRayForecaster:
        """This forecaster (sharing the loaded model) in another frame."""
        other = copy.copy(self)
        other.frame = _check_frame("futureray", frame)
        return other

    def _predict(self, h: NDArray[np.float32], c: NDArray[np.float32],
                 base: NDArray[np.float32] | None = None
                 ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The model's field in its own (later-pose) frame and its risk, both clipped."""
        ranges, risk = self.loaded.predict(h, c, base)
        return (np.clip(np.asarray(ranges, dtype=np.float32), 1e-3, C.R_MAX),
                self.loaded.calibrated(np.clip(np.asarray(risk, dtype=np.float32).reshape(-1),
                                               0.0, 1.0)))

    def forecast_frames(self, history: ArrayLike, context: ArrayLike,
                        current: ArrayLike) -> FutureRayFrames:
        """Run the model on (history, context); its field in both frames."""
        import torch

        from frtools.models.predictor import ego_unwarp, later_poses

        h, c, _ = _check(history, context, current)
        cfg = self.loaded.model_config
        ht, ct = torch.from_numpy(h), torch.from_numpy(c)
        base = self.loaded.skip_field(h, c)
        if base is not None and cfg.kalman is not None:
            later, risk = self._predict(h, c, base)
            # The Kalman base cast again from the current pose, plus the learned change taken
            # into the current frame: converting the later-pose Kalman field itself moved the
            # holes its segment cast leaves at range jumps, so the corridors flickered.
            from frtools.models.predictor import kalman_base

            straight = later_poses(ht, ct, rotate=False)  # the base's poses, for both
            change = (ego_unwarp(torch.from_numpy(later), ht, ct, poses=straight)
                      - ego_unwarp(torch.from_numpy(base), ht, ct, poses=straight)).numpy()
            here_np = kalman_base(ht, ct, cfg.kalman, ego=False).numpy() + change
            return FutureRayFrames(later=later, risk=risk, current=np.clip(
                here_np, 1e-3, C.R_MAX).astype(np.float32))
        # the yaw matched from the history once, for the model's warp base and the conversion
        poses = later_poses(ht, ct, rotate=cfg.rotates)
        later, risk = self._predict(h, c, self.loaded.warp_base(ht, ct, poses))
        here = ego_unwarp(torch.from_numpy(later), ht, ct, rotate=cfg.rotates, poses=poses)
        return FutureRayFrames(later=later, current=here.numpy().astype(np.float32), risk=risk)

    def forecast(self, history: ArrayLike, context: ArrayLike, current: ArrayLike,
                 privileged: list[Privileged] | None = None, *,
                 poses: ArrayLike | None = None) -> tuple[NDArray[np.float32],
                                                          NDArray[np.float32]]:
        """Run the model on (history, context); its field in this forecaster's frame."""
        if self.frame == "current":
            both = self.forecast_frames(history, context, current)
            return both.current, both.risk
        h, c, _ = _check(history, context, current)
        return self._predict(h, c)

    def forecast_pair(self, history: ArrayLike, context: ArrayLike, current: ArrayLike, *,
                      poses: ArrayLike | None = None) -> FramePair:
        """The forecast in both frames from one pass of the model (forecast_frames)."""
        both = self.forecast_frames(history, context, current)
        return FramePair(later=both.later, later_risk=both.risk, current=both.current,
                         current_risk=both.risk)


class OracleForecaster(_AnalyticRisk):
    """PRIVILEGED upper bound: future obstacle positions cast from the current pose.

    In closed loop the oracle casts from the current pose, the frame the planner queries. In
    offline replay, where the later logged poses are known (`Privileged.future_poses`), it casts
    from those instead, so its fields are the labels' own definition (later-pose geometry) and
    its replay error checks the whole labelling chain."""

    name = "oracle"
    privileged = True

    def forecast(self, history: ArrayLike, context: ArrayLike, current: ArrayLike,
                 privileged: list[Privileged] | None = None, *,
                 poses: ArrayLike | None = None) -> tuple[NDArray[np.float32],
                                                          NDArray[np.float32]]:
        """planar_ranges of each scene at t + k DT from the last pose of `poses`."""
        from frtools.core.geometry import planar_ranges

        h, _, _ = _check(history, context, current)
        b = h.shape[0]
        if privileged is None or len(privileged) != b or poses is None:
            raise UsageError("the oracle forecaster needs privileged scene state and poses for "
                             "every batch element (it is a privileged diagnostic)")
        p = np.asarray(poses, dtype=np.float64).reshape(b, -1, 3)[:, -1]
        steps = C.FUTURE_STEPS * C.DT
        origins = np.stack([np.repeat(p[i:i + 1], C.K, axis=0) if priv.future_poses is None
                            else np.asarray(priv.future_poses, dtype=np.float64).reshape(C.K, 3)
                            for i, priv in enumerate(privileged)])  # (B, K, 3)
        times = np.stack([priv.t_s + steps for priv in privileged])  # (B, K)
        # one cast per scene (a replayed log's anchors share theirs): every ray is cast on its
        # own, so the ranges are those of one call per anchor
        ranges = np.empty((b, C.K, C.J), dtype=np.float32)
        groups: dict[int, list[int]] = {}
        for i, priv in enumerate(privileged):
            groups.setdefault(id(priv.scene), []).append(i)
        for rows in groups.values():
            cast = planar_ranges(privileged[rows[0]].scene, times[rows].reshape(-1),
                                 origins[rows].reshape(-1, 3), C.BEARINGS_RAD)
            ranges[rows] = cast.reshape(len(rows), C.K, C.J)
        return ranges, analytic_risk(ranges, config=self.config)


def as_planned(forecaster: Forecaster) -> Forecaster:
    """The forecaster as the closed-loop planner runs it (PlannerController): kalman and
    futureray in the current-pose frame there; every other forecaster is the same object."""
    if isinstance(forecaster, KalmanForecaster) and forecaster.frame != "current":
        return KalmanForecaster(forecaster.config, frame="current")
    if isinstance(forecaster, FutureRayForecaster) and forecaster.frame != "current":
        return forecaster.in_frame("current")
    return forecaster


def make_forecaster(name: str, *, model_path: str | Path | None = None,
                    config: PlannerConfig | None = None, frame: str = "later") -> Forecaster:
    """The forecaster called `name` (one of FORECASTERS); futureray needs model_path; frame
    (FRAMES) is kalman's and futureray's (ignored by the others)."""
    cfg = config or default_config()
    if name == "persistence":
        return PersistenceForecaster(cfg)
    if name == "kalman":
        return KalmanForecaster(cfg, frame=frame)
    if name == "oracle":
        return OracleForecaster(cfg)
    if name == "futureray":
        if model_path is None:
            raise UsageError("the futureray forecaster needs --model PATH (best.pt or best.onnx)")
        learned = FutureRayForecaster(model_path, frame=frame)
        fitted = learned.loaded.calibration_scale_m
        if fitted is not None and not math.isclose(fitted, cfg.risk.analytic_scale_m):
            raise ModelError(f"{model_path}: its risk calibration was fitted in analytic risk "
                             f"units of scale {fitted:g} m, the planner's [risk] analytic_scale_m "
                             f"is {cfg.risk.analytic_scale_m:g} m; retrain the model with these "
                             "planner settings")
        return learned
    raise UsageError(f"unknown forecaster {name!r}; expected one of {', '.join(FORECASTERS)}")


__all__ = [
    "FORECASTERS",
    "FRAMES",
    "Forecaster",
    "FramePair",
    "FutureRayForecaster",
    "FutureRayFrames",
    "KalmanForecaster",
    "OracleForecaster",
    "PersistenceForecaster",
    "as_planned",
    "make_forecaster",
]
