"""What one replay-eval run is given and what it computes: ReplayEvalConfig and
ReplayEvalResult, shared by the run (`replay_eval`) and the report writer (`report`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from frtools.errors import UsageError
from frtools.evaluate.bootstrap import DRAWS
from frtools.evaluate.collisions import CollisionCause
from frtools.evaluate.diagnostic import HeatmapTick, Rollout
from frtools.evaluate.episodes import Skipped
from frtools.evaluate.forecast_replay import ForecastReplay
from frtools.evaluate.outcomes import EpisodeMetrics, PairedSet
from frtools.evaluate.planner_replay import PlannerReplay
from frtools.evaluate.seeds import SeedStudy
from frtools.evaluate.tables import Difference, MethodSummary

DEFAULT_FORECASTERS = ("persistence", "kalman", "futureray", "oracle")
"""The forecasters replayed unless told otherwise (futureray only with a model)."""


@dataclass(frozen=True)
class ReplayEvalConfig:
    """Options of one replay-eval run."""

    inputs: tuple[Path, ...]
    """Folders (searched recursively) or files of logs."""
    out: Path
    """Report folder (replaced atomically)."""
    model: Path | None = None
    """FutureRay checkpoint (best.pt or best.onnx); needed for the futureray forecaster."""
    forecasters: tuple[str, ...] = DEFAULT_FORECASTERS
    """Forecasters for the open-loop and planner replays (futureray dropped without --model)."""
    reference: str | None = None
    """Method differences are taken against this method (key or forecaster name); an unknown
    one is a UsageError. None (not given): `tables.default_reference`, silently; "": none."""
    bootstrap: int = DRAWS
    """Bootstrap draws."""
    seed: int = 0
    """Seed of the bootstrap."""
    forecast_replay: bool = True
    """Run the open-loop forecast and planner replays (the slow part)."""
    workers: int = 1
    """Worker processes over logs (1 = in this process); the result does not depend on it."""
    figures: bool = True
    """Write the PNG figures (tests and quick looks may skip them)."""
    ticks: tuple[tuple[str, float], ...] = ()
    """Figure 3(a) ticks chosen by hand: (log name or scene id, episode time s). Empty: the
    replay_eval.HEATMAP_TICKS ticks where the center range closes the most."""


def parse_tick(text: str) -> tuple[str, float]:
    """`LOG@T` (log file name, with or without .mcap, or scene id; T in seconds) -> (LOG, T)."""
    name, sep, t = text.rpartition("@")
    try:
        if not sep or not name:
            raise ValueError
        return name, float(t)
    except ValueError:
        raise UsageError(f"--tick {text!r}: expected LOG@SECONDS, e.g. "
                         "demo-bench-0001__planner-futureray@2.0") from None


@dataclass
class ReplayEvalResult:
    """Everything replay-eval computed (what report.md and metrics.json hold)."""

    config: ReplayEvalConfig
    logs: list[Path]
    skipped: list[Skipped]
    episodes: list[EpisodeMetrics]
    paired: PairedSet | None
    summaries: list[MethodSummary]
    reference: str | None
    diffs: list[Difference]
    forecasts: ForecastReplay | None
    planner: PlannerReplay | None
    heatmaps: list[HeatmapTick]
    trajectories: dict[tuple[int | None, str], dict[str, Any]]
    """Figure 4 panels by (simulator seed, scene id)."""
    forecasters: tuple[str, ...]
    notes: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    seeds: SeedStudy | None = None
    """Per-seed tables and the spread across seeds, for logs of several simulator seeds (the
    tables above are then pooled over them)."""
    rollout: Rollout | None = None
    """The Figure 3 rollout (frtools.evaluate.diagnostic), None without a replayed planner log."""
    collisions: list[CollisionCause] = field(default_factory=list)
    """Every collision of a simulation log taken apart (frtools.evaluate.collisions), in log
    order."""


__all__ = ["DEFAULT_FORECASTERS", "HeatmapTick", "ReplayEvalConfig", "ReplayEvalResult",
           "parse_tick"]
