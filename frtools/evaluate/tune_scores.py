"""The scores of the planner tuner (frtools.evaluate.tuning): one episode's, one forecaster's,
and the paired gain of one candidate over another, episode by episode, with its bootstrap
interval over scenes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from frtools.errors import UsageError
from frtools.evaluate.bootstrap import paired_bootstrap
from frtools.evaluate.outcomes import EpisodeMetrics


@dataclass
class Scored:
    """One candidate's tune runs."""

    values: dict[str, float]
    score: float
    per_forecaster: dict[str, dict[str, float]]
    """forecaster -> episodes, completion, collision, stuck, timeout rates and its score."""
    folder: str
    episodes: list[dict[str, Any]] = field(default_factory=list)
    """One row per recorded episode: forecaster, scene, seed, stratum and its score."""
    vs_current: dict[str, float] | None = None
    """The paired gain over the current values' run: gain, lo, hi (95 %), scenes."""


def episode_score(m: EpisodeMetrics, *, collision_weight: float, stuck_weight: float
                  ) -> float:
    """One episode's score (its flags as 0 / 1; a flag it cannot have, such as stuck without a
    goal, counts 0)."""
    def flag(name: str) -> float:
        v = float(getattr(m, name))
        return v if math.isfinite(v) else 0.0

    return (flag("completion") - collision_weight * flag("collision")
            - stuck_weight * flag("stuck"))


def forecaster_scores(metrics: list[EpisodeMetrics], *, collision_weight: float,
                      stuck_weight: float) -> dict[str, float]:
    """One forecaster's episodes, completion, collision, stuck and timeout rates and score."""
    n = len(metrics)

    def rate(name: str) -> float:
        vals = [getattr(m, name) for m in metrics if math.isfinite(getattr(m, name))]
        return sum(vals) / len(vals) if vals else 0.0

    row = {"episodes": float(n), **{k: rate(k) for k in ("completion", "collision", "stuck",
                                                         "timeout")}}
    # the mean of the episodes' own scores, so that paired gains add up to score differences
    # (the same as from the rates above wherever every flag is known, as in simulation)
    row["score"] = sum(episode_score(m, collision_weight=collision_weight,
                                     stuck_weight=stuck_weight) for m in metrics) / n if n else 0.0
    return row


def paired_gain(candidate: Scored, incumbent: Scored, *, draws: int = 20_000,
                seed: int = 0) -> dict[str, float]:
    """The candidate's score gain over the incumbent's, paired by (scene, seed) episode (each
    the mean over the forecasters of its score difference), with its 95 % interval from the
    within-stratum bootstrap over scenes that resamples a scene with all its seeds
    (frtools.evaluate.bootstrap). Returns gain, lo, hi and the number of scenes; UsageError
    where the two were not run on the same episodes."""
    def table(s: Scored) -> dict[tuple[str, int], dict[str, Any]]:
        out: dict[tuple[str, int], dict[str, Any]] = {}
        for row in s.episodes:
            cell = out.setdefault((row["scene"], int(row["seed"])),
                                  {"stratum": row["stratum"], "scores": {}})
            cell["scores"][row["forecaster"]] = float(row["score"])
        return out

    a, b = table(candidate), table(incumbent)
    if not a or a.keys() != b.keys() or any(
            a[k]["scores"].keys() != b[k]["scores"].keys() for k in a):
        raise UsageError(f"{candidate.folder} and {incumbent.folder}: not the same episodes "
                         "(scenes, seeds and forecasters); cannot pair them")
    keys = sorted(a)
    diff = np.array([np.mean([a[k]["scores"][f] - b[k]["scores"][f] for f in a[k]["scores"]])
                     for k in keys])
    strata = np.array([a[k]["stratum"] for k in keys])
    scenes = np.array([k[0] for k in keys])
    res = paired_bootstrap(diff, strata, draws=draws, seed_parts=("tune", seed),
                           clusters=scenes).overall
    return {"gain": float(res.estimate[0]), "lo": float(res.lo[0]), "hi": float(res.hi[0]),
            "scenes": float(len(set(scenes.tolist())))}


def gain_text(gain: dict[str, float]) -> str:
    """A paired gain as '+0.006 [-0.054, +0.058]'."""
    return f"{gain['gain']:+.3f} [{gain['lo']:+.3f}, {gain['hi']:+.3f}]"


def scored_line(scored: Scored) -> str:
    """One candidate's score, per forecaster, its values and its paired gain, on one line."""
    per = ", ".join(f"{f} {row['score']:.3f}" for f, row in scored.per_forecaster.items())
    gain = scored.vs_current
    paired = "" if gain is None else f"; paired gain over the current values {gain_text(gain)}"
    return (f"score {scored.score:.3f} ({per}) for "
            + ", ".join(f"{k} = {v:g}" for k, v in scored.values.items()) + paired)


__all__ = ["Scored", "episode_score", "forecaster_scores", "gain_text", "paired_gain",
           "scored_line"]
