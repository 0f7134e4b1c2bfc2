"""frtools.planner: the paper's local planner, its four forecasters and the closed-loop controller.

- planner.py: `decide` (one pure decision per tick) and the paper's equations;
- forecasters.py: `make_forecaster('persistence' | 'kalman' | 'futureray' | 'oracle')`;
- kalman.py: the causal Cartesian Kalman rollout;
- motion.py: candidate motions rolled out over the horizon and tested against the forecast;
- validity.py: the check of a learned forecast against the auxiliary Kalman filter;
- controller.py: `PlannerController`, the frtools.core.control.Controller `record` drives;
- config.py: pipelines/planner.toml as a frozen dataclass.
Import the submodules directly; this package imports nothing heavy (torch loads only for
futureray).
"""

from __future__ import annotations

from frtools.planner.config import PlannerConfig, load_planner_config
from frtools.planner.planner import Decision, PlannerState, decide

__all__ = ["Decision", "PlannerConfig", "PlannerState", "decide", "load_planner_config"]
