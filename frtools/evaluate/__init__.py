"""replay-eval: the paper's section-6 metrics, tables and figures from logs.

Layers: `episodes` (finding and loading logs), `outcomes` (closed-loop numbers and pairing),
`bootstrap` (within-stratum paired intervals), `tables`, `anchors` + `forecast_replay`
(open-loop forecast metrics), `lead_time` + `planner_replay`, `plots`, `report`, and
`replay_eval` (the one-pass run behind `frtools replay-eval`).
"""

from __future__ import annotations

from frtools.evaluate.bootstrap import BootstrapResult, Interval, paired_bootstrap
from frtools.evaluate.lead_time import LeadTimes, lead_times
from frtools.evaluate.outcomes import EpisodeMetrics, PairedSet, episode_metrics, pair_methods
from frtools.evaluate.replay_eval import ReplayEvalConfig, ReplayEvalResult, run_replay_eval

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
