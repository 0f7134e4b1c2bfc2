"""Several simulator seeds of one bench: Table I per seed and pooled, the spread across seeds,
and where a conclusion changes between seeds.

A run's seed is its `frtools.run` seed, so the logs may lie in one folder per seed (as
pipelines/paper.sh records them) or together anywhere under the inputs (their names are the
same for every seed, so they cannot share one folder). Within a seed, methods are paired by
scene exactly as for a single seed, with the same bootstrap. Pooled, a row is a (scene, seed)
episode: means and counts are over every such episode, and the bootstrap resamples scenes with
all their seeds (`bootstrap.paired_bootstrap`'s clusters), since the seeds of one scene share its
layout and obstacle motion. Logs of one seed only are no study: replay-eval then reports exactly
as it always has.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from frtools.errors import EvalError
from frtools.evaluate.bootstrap import DRAWS
from frtools.evaluate.outcomes import (
    ALL,
    METRICS,
    OUTCOME_METRICS,
    EpisodeMetrics,
    PairedSet,
    pair_methods,
)
from frtools.evaluate.tables import Difference, MethodSummary, differences, summarise

SEED_TAG = "@seed"
"""A pooled row's id is `<scene_id>@seed<S>` (`@seed-` for a log without a seed)."""

Seed = int | None


def seed_label(seed: Seed) -> str:
    """How a seed is named in tables and CSV files ('-' for logs without one)."""
    return "-" if seed is None else str(seed)


def seeds_of(episodes: Sequence[EpisodeMetrics]) -> list[Seed]:
    """The distinct simulator seeds of the episodes, in order (a missing seed first)."""
    return sorted({e.seed for e in episodes}, key=lambda s: (s is not None, s or 0))


def unit_id(scene_id: str, seed: Seed) -> str:
    """The pooled row id of one scene under one seed."""
    return f"{scene_id}{SEED_TAG}{seed_label(seed)}"


@dataclass(frozen=True)
class SeedResult:
    """One seed's closed-loop tables, computed as for a single-seed bench."""

    seed: Seed
    paired: PairedSet
    summaries: list[MethodSummary]
    diffs: list[Difference]


@dataclass(frozen=True)
class Spread:
    """One number across the seeds: a method's mean or a paired difference, in one stratum."""

    method: str
    reference: str
    """The reference method of a difference; '' for a method's own mean."""
    stratum: str
    metric: str
    per_seed: dict[Seed, tuple[float, float, float]]
    """seed -> (value, lo, hi): a method's mean (lo = hi = NaN) or a difference's estimate and
    95% interval; seeds that lack the method are absent."""
    pooled: tuple[float, float, float]
    """The same over the pooled (scene, seed) rows."""

    @property
    def values(self) -> NDArray[np.float64]:
        """(seeds,) the finite per-seed values, in seed order."""
        v = np.array([x[0] for x in self.per_seed.values()], dtype=np.float64)
        return v[np.isfinite(v)]

    @property
    def low(self) -> float:
        """The smallest per-seed value (NaN if none is known)."""
        return float(self.values.min()) if self.values.size else math.nan

    @property
    def high(self) -> float:
        """The largest per-seed value (NaN if none is known)."""
        return float(self.values.max()) if self.values.size else math.nan

    @property
    def std(self) -> float:
        """Sample standard deviation across seeds (ddof 1; NaN below two seeds)."""
        return float(self.values.std(ddof=1)) if self.values.size >= 2 else math.nan

    @property
    def signs(self) -> set[int]:
        """The signs (-1, 0, +1) the per-seed values take."""
        return {int(np.sign(v)) for v in self.values}

    @property
    def exclusions(self) -> set[bool]:
        """For a difference: whether each seed's interval excludes 0 (seeds with one)."""
        return {bool(lo > 0 or hi < 0) for _, lo, hi in self.per_seed.values()
                if math.isfinite(lo) and math.isfinite(hi)}

    @property
    def changes(self) -> list[str]:
        """What changes between seeds for a difference: 'sign' and / or 'excludes 0' (whether
        the 95% interval excludes 0); empty for a method's mean, or when every seed agrees."""
        if not self.reference:
            return []
        out = ["sign"] if len(self.signs) > 1 else []
        return out + (["excludes 0"] if len(self.exclusions) > 1 else [])


@dataclass(frozen=True)
class SeedStudy:
    """Every seed's tables, the pooled paired rows and the spread across seeds."""

    seeds: tuple[Seed, ...]
    per_seed: list[SeedResult]
    pooled: PairedSet
    """Rows are (scene, seed) episodes, ids `unit_id(scene, seed)`."""
    clusters: NDArray[np.str_]
    """(rows,) the scene id of each pooled row (the bootstrap's resampled unit)."""
    spread: list[Spread]
    notes: list[str]

    def seed_result(self, seed: Seed) -> SeedResult | None:
        """One seed's tables (None if that seed had nothing to pair)."""
        return next((r for r in self.per_seed if r.seed == seed), None)

    @property
    def changed(self) -> list[Spread]:
        """The differences whose conclusion changes between seeds."""
        return [s for s in self.spread if s.changes]


def pool(episodes: Sequence[EpisodeMetrics]) -> tuple[PairedSet, NDArray[np.str_]]:
    """The pooled paired set ((scene, seed) rows) and each row's scene id."""
    units = [replace(e, scene_id=unit_id(e.scene_id, e.seed)) for e in episodes]
    paired = pair_methods(units)
    clusters = np.array([s.rsplit(SEED_TAG, 1)[0] for s in paired.scene_ids])
    return paired, clusters


def study(episodes: Sequence[EpisodeMetrics], *, pooled: PairedSet, clusters: NDArray[np.str_],
          pooled_summaries: list[MethodSummary], pooled_diffs: list[Difference],
          reference: str | None, draws: int = DRAWS, seed: int = 0) -> SeedStudy:
    """Per-seed tables (each exactly a single-seed replay-eval's) and the spread across seeds."""
    seeds = seeds_of(episodes)
    per_seed: list[SeedResult] = []
    notes: list[str] = []
    for s in seeds:
        try:
            paired = pair_methods([e for e in episodes if e.seed == s])
        except EvalError as err:
            notes.append(f"seed {seed_label(s)}: {err}; left out of the per-seed tables")
            continue
        diffs = (differences(paired, reference=reference, draws=draws, seed=seed)
                 if reference is not None and reference in paired.methods else [])
        per_seed.append(SeedResult(seed=s, paired=paired, summaries=summarise(paired),
                                   diffs=diffs))
    return SeedStudy(seeds=tuple(seeds), per_seed=per_seed, pooled=pooled, clusters=clusters,
                     spread=_method_spread(per_seed, pooled_summaries)
                     + _difference_spread(per_seed, pooled_diffs), notes=notes)


_NAN3 = (math.nan, math.nan, math.nan)


def _method_spread(per_seed: list[SeedResult], pooled: list[MethodSummary]) -> list[Spread]:
    out = []
    for summary in pooled:
        by_seed = {r.seed: next((s for s in r.summaries if s.method == summary.method), None)
                   for r in per_seed}
        for stratum, means in summary.means.items():
            for metric in OUTCOME_METRICS:
                values = {seed: (s.means[stratum][metric], math.nan, math.nan)
                          for seed, s in by_seed.items()
                          if s is not None and stratum in s.means}
                out.append(Spread(method=summary.method, reference="", stratum=stratum,
                                  metric=metric, per_seed=values,
                                  pooled=(means[metric], math.nan, math.nan)))
    return out


def _difference_spread(per_seed: list[SeedResult], pooled: list[Difference]) -> list[Spread]:
    out = []
    for diff in pooled:
        by_seed = {r.seed: next((d for d in r.diffs if d.method == diff.method), None)
                   for r in per_seed}
        groups = [ALL, *diff.result.strata]
        for group in groups:
            for metric in OUTCOME_METRICS:
                i = METRICS.index(metric)
                values = {}
                for seed, d in by_seed.items():
                    iv = None if d is None else (d.result.overall if group == ALL
                                                 else d.result.strata.get(group))
                    if iv is not None:
                        values[seed] = (float(iv.estimate[i]), float(iv.lo[i]), float(iv.hi[i]))
                iv = diff.result.overall if group == ALL else diff.result.strata[group]
                out.append(Spread(method=diff.method, reference=diff.reference, stratum=group,
                                  metric=metric, per_seed=values,
                                  pooled=(float(iv.estimate[i]), float(iv.lo[i]),
                                          float(iv.hi[i]))
                                  if iv is not None else _NAN3))
    return out


__all__ = ["SEED_TAG", "SeedResult", "SeedStudy", "Spread", "pool", "seed_label", "seeds_of",
           "study", "unit_id"]
