"""`PlannerController`: the paper's planner driving a scene at 20 Hz with one forecaster.

Per tick: a_t from the observed history and odometry (frtools.features.context_features), the
forecaster's (ranges, risk), then `planner.decide`. The forecast and the decision are returned
for /frtools/forecast and /frtools/planner. Runs of different forecasters on one scene are
paired: the planner itself draws no random numbers (only the data-collection mode does, from the
episode seed), so the same scene and seed give the same obstacle motion for every forecaster.

kalman and futureray plan in the current-pose frame, the one decide() reads every step in
(frtools/planner/forecasters.py, "Frames"). A learned forecaster (futureray) is checked at every
tick against the Kalman rollout of the same history (the paper's auxiliary Cartesian filter,
frtools/planner/validity.py), both in the labels' later-pose frame, where the check's threshold
was set; where they disagree the planner falls back to persistence and /frtools/planner says so
(`field_source`). /frtools/forecast logs the field planned on (the current-pose one).

Data collection (`perturb=True`, `frtools record --controller planner --forecaster persistence
--perturb`): the training cohorts are driven by the planner with persistence plus seeded command
perturbations (pipelines/planner.toml [perturb]): every `hold_s` a command offset is drawn and
held, with probability `probability`, and while it is held the safe-speed bound is relaxed by
`speed_relax`. The plain planner avoids too well for the data to hold enough near misses and
encounters; the perturbations push it into them while keeping runs goal-directed.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.core.control import (
    ControlOutput,
    DecisionRecord,
    ForecastRecord,
    Observation,
    Privileged,
)
from frtools.errors import UsageError
from frtools.features import context_features
from frtools.planner.config import PlannerConfig, default_config
from frtools.planner.forecasters import Forecaster, FutureRayForecaster, make_forecaster
from frtools.planner.memory import FieldMemory
from frtools.planner.planner import PlannerState, decide, goal_in_body
from frtools.seeding import rng

if TYPE_CHECKING:
    from frtools.core.scene import Scene


class PlannerController:
    """The planner with one forecaster, as a frtools.core.control.Controller."""

    name = "planner"

    def __init__(self, *, forecaster: str | Forecaster = "persistence",
                 model_path: str | Path | None = None, perturb: bool = False,
                 config: PlannerConfig | None = None) -> None:
        self.config = config or default_config()
        # kalman and futureray plan on their fields seen from the current pose, decide()'s frame
        self.model = (make_forecaster(forecaster, model_path=model_path, config=self.config,
                                      frame="current")
                      if isinstance(forecaster, str) else forecaster)
        if perturb and self.model.privileged:
            raise UsageError("--perturb is for data collection; it cannot be used with the "
                             "privileged oracle forecaster")
        self.forecaster: str | None = self.model.name
        self.model_checksum: str | None = (
            hashlib.sha256(Path(model_path).read_bytes()).hexdigest()
            if model_path is not None and self.model.name == "futureray" else None)
        """sha256 of the futureray model file (the run metadata's model checksum)."""
        self.privileged = bool(self.model.privileged)
        self.checker: Forecaster | None = (
            make_forecaster("kalman", config=self.config) if self.model.name == "futureray"
            else None)
        """The auxiliary Cartesian filter that checks a learned forecast (planner.validity)."""
        self.perturb = perturb
        self.memory = FieldMemory.of(self.config)
        """Returns that have left the field of view (frtools.planner.memory); None: off."""
        self._state = PlannerState()
        self._poses: NDArray[np.float64] = np.zeros((C.HISTORY, 3))
        self._ticks = 0
        self._rng = rng(0, "planner-perturb")
        self._offset = np.zeros(3)
        self._relax = 1.0

    def limit_commands(self, max_command: tuple[float, float, float] | None, *,
                       min_walk_mps: float = 0.0) -> None:
        """Plan within a robot's (vx, vy, wz) command limits and above its smallest walking
        speed (see PlannerConfig.for_robot)."""
        self.config = self.config.for_robot(max_command, min_walk_mps=min_walk_mps)

    def reset(self, *, scene: Scene, seed: int) -> None:
        """Start an episode: zero command, empty pose history, perturbations seeded by `seed`."""
        self._state = PlannerState()
        if self.memory is not None:
            self.memory.reset()
        self._ticks = 0
        self._rng = rng(seed, "planner-perturb")
        self._offset = np.zeros(3)
        self._relax = 1.0

    def _perturbation(self) -> None:
        p = self.config.perturb
        hold = max(1, round(p.hold_s / C.DT))
        if self._ticks % hold:
            return
        draw = self._rng.uniform(-1.0, 1.0, size=3) * (p.dvx_mps, p.dvy_mps, p.dwz_rps)
        active = self._rng.random() < p.probability
        self._offset = draw if active else np.zeros(3)
        self._relax = p.speed_relax if active else 1.0

    def act(self, obs: Observation, privileged: Privileged | None = None) -> ControlOutput:
        """One 20 Hz decision."""
        pose = np.asarray(obs.pose, dtype=np.float64)
        if self._ticks == 0:
            self._poses[:] = pose  # the history was padded with the first frame the same way
        else:
            self._poses = np.concatenate([self._poses[1:], pose[None]], axis=0)
        history = np.asarray(obs.history, dtype=np.float32)
        current = history[-1]
        context = context_features(history, vx=obs.twist[0], vy=obs.twist[1], yaw=pose[2])
        priv = [privileged] if (self.privileged and privileged is not None) else None
        if isinstance(self.model, FutureRayForecaster) and self.model.frame == "current":
            # plan on the current-pose field, check the model's own later-pose one
            frames = self.model.forecast_frames(history[None], context[None], current[None])
            ranges, risk, checked = frames.current, frames.risk, frames.later
        else:
            ranges, risk = self.model.forecast(history[None], context[None], current[None], priv,
                                               poses=self._poses[None])
            checked = ranges
        reference = None
        if self.checker is not None:
            reference = self.checker.forecast(history[None], context[None], current[None],
                                              poses=self._poses[None])[0][0]
        if self.perturb:
            self._perturbation()
        remembered = None
        if self.memory is not None:
            self.memory.update(current, pose, self._ticks * C.DT)
            remembered = self.memory.recall()
        decision = decide(current=current, forecast=ranges[0], risk=float(risk[0]),
                          risk_threshold=self.model.risk_threshold,
                          goal_body=goal_in_body(pose, obs.goal), state=self._state,
                          config=self.config,
                          perturbation=self._offset if self.perturb else None,
                          speed_relax=self._relax if self.perturb else 1.0,
                          reference=reference, checked=checked[0], history=history,
                          history_poses=self._poses, remembered=remembered)
        self._state = decision.next_state()
        self._ticks += 1
        forecast = ForecastRecord(forecaster=self.model.name, ranges=ranges[0],
                                  risk=float(risk[0]), used=decision.used_forecast)
        return ControlOutput(command=decision.command.copy(), forecast=forecast,
                             decision=DecisionRecord(fields=decision.record_fields()))


__all__ = ["PlannerController"]
