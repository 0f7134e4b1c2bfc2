"""replay-eval: the paper's section-6 metrics, tables and figures from logs.

Layers: `episodes` (loading logs), `outcomes` (closed-loop numbers and pairing), `bootstrap`
(within-stratum paired intervals), `tables`, `anchors` + `forecast_replay` (open-loop forecast
replay), `lead_time` + `planner_replay`, `result` (a run's config and result), `plots`, `report`,
and `replay_eval` (the one-pass run behind `frtools replay-eval`).
"""

from __future__ import annotations

from frtools.evaluate.bootstrap import BootstrapResult, Interval, paired_bootstrap
from frtools.evaluate.lead_time import LeadTimes, lead_times
from frtools.evaluate.outcomes import EpisodeMetrics, PairedSet, episode_metrics, pair_methods
from frtools.evaluate.replay_eval import run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig, ReplayEvalResult

__all__ = [
    "BootstrapResult",
    "EpisodeMetrics",
    "Interval",
    "LeadTimes",
    "PairedSet",
    "ReplayEvalConfig",
    "ReplayEvalResult",
    "episode_metrics",
    "lead_times",
    "pair_methods",
    "paired_bootstrap",
    "run_replay_eval",
]
