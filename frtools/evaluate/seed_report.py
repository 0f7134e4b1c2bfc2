"""The several-seed part of a replay-eval report: report.md's "Across simulator seeds" section,
its metrics.json entry and the seeds_*.csv files (frtools.evaluate.seeds computes them)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from frtools.evaluate.outcomes import ALL, METRICS, OUTCOME_METRICS, stratum_sort_key
from frtools.evaluate.seeds import SeedStudy, Spread, seed_label
from frtools.evaluate.tables import (
    COLUMN_TITLES,
    PERCENT,
    TABLE1,
    Difference,
    MethodSummary,
    difference_json,
    markdown_table,
)

POOLED = "pooled"
"""The seed column's value for numbers over every seed together."""
WriteCsv = Callable[[Path, list[str], list[list[Any]]], None]


def _fmt(value: float, metric: str) -> str:
    if not math.isfinite(value):
        return "n/a"
    return f"{value:.1f}" if metric in PERCENT else f"{value:.3f}"


def _ci(value: tuple[float, float, float], metric: str) -> str:
    v, lo, hi = value
    return f"{_fmt(v, metric)} [{_fmt(lo, metric)}, {_fmt(hi, metric)}]"


def _label(summary: MethodSummary) -> str:
    return summary.label + (" \u2020" if summary.privileged else "")


def _per_seed_rows(study: SeedStudy, pooled: list[MethodSummary]
                   ) -> list[tuple[str, MethodSummary]]:
    """(seed label, summary) for every seed's summaries, then the pooled ones, by method."""
    rows = []
    for p in pooled:
        for r in study.per_seed:
            rows += [(seed_label(r.seed), s) for s in r.summaries if s.method == p.method]
        rows.append((POOLED, p))
    return rows


def _diff_rows(study: SeedStudy, pooled: list[Difference]) -> list[tuple[str, Difference]]:
    rows = []
    for p in pooled:
        for r in study.per_seed:
            rows += [(seed_label(r.seed), d) for d in r.diffs if d.method == p.method]
        rows.append((POOLED, p))
    return rows


def _spread_of(study: SeedStudy, method: str, reference: str, stratum: str,
               metric: str) -> Spread | None:
    return next((s for s in study.spread if (s.method, s.reference, s.stratum, s.metric)
                 == (method, reference, stratum, metric)), None)


def _change_line(s: Spread, labels: dict[str, str], scenes: dict[str, int]) -> str:
    seeds = "; ".join(f"seed {seed_label(k)} {_ci(v, s.metric)}" for k, v in s.per_seed.items())
    what = " and ".join({"sign": "the sign", "excludes 0": "whether the interval excludes 0"}[c]
                        for c in s.changes)
    return (f"- {labels[s.method]} - {labels[s.reference]}, {COLUMN_TITLES[s.metric]}, "
            f"{s.stratum} ({scenes.get(s.stratum, 0)} scenes): {what} "
            f"{'differ' if len(s.changes) > 1 else 'differs'} between seeds ({seeds}; pooled "
            f"{_ci(s.pooled, s.metric)})")


def seed_markdown(study: SeedStudy, *, pooled: list[MethodSummary],
                  diffs: list[Difference], labels: dict[str, str]) -> list[str]:
    """report.md lines of the section (after the pooled closed-loop tables)."""
    seeds = ", ".join(seed_label(s) for s in study.seeds)
    lines = ["## Across simulator seeds", "",
             f"Seeds {seeds} (each log's `frtools.run` seed): the same scenes and model, another "
             "sensor-noise stream. The closed-loop tables above pool every (scene, seed) "
             "episode (n counts episodes; their intervals resample scenes with all their "
             "seeds). Here each seed alone, exactly as a single-seed run of its logs reports "
             "it, and the spread across seeds: min-max and the sample standard deviation "
             "(ddof 1) of the per-seed values.", "",
             "### Table I per seed", ""]
    rows = [[_label(s), seed, *[_fmt(s.means[ALL][c], c) for c in TABLE1],
             str(s.counts[ALL][1])] for seed, s in _per_seed_rows(study, pooled)]
    lines += [markdown_table(["Method", "seed", *[COLUMN_TITLES[c] for c in TABLE1], "n"],
                             rows), ""]
    lines += ["### Spread across seeds (all scenes)", ""]
    rows = []
    for s in pooled:
        for metric in OUTCOME_METRICS:
            sp = _spread_of(study, s.method, "", ALL, metric)
            if sp is None:
                continue
            rows.append([_label(s), COLUMN_TITLES[metric], _fmt(sp.pooled[0], metric),
                         " / ".join(_fmt(v[0], metric) for v in sp.per_seed.values()),
                         f"{_fmt(sp.low, metric)} - {_fmt(sp.high, metric)}",
                         _fmt(sp.std, metric)])
    lines += [markdown_table(["Method", "metric", "pooled", f"per seed ({seeds})", "min - max",
                              "std"], rows), ""]
    if diffs:
        ref = labels[diffs[0].reference]
        lines += [f"### Paired differences to {ref} per seed (method - reference; 95% "
                  "intervals; rates in percentage points)", ""]
        rows = [[labels[d.method], seed,
                 *[_ci((float(d.result.overall.estimate[METRICS.index(m)]),
                        float(d.result.overall.lo[METRICS.index(m)]),
                        float(d.result.overall.hi[METRICS.index(m)])), m) for m in TABLE1]]
                for seed, d in _diff_rows(study, diffs)]
        lines += [markdown_table([f"Method - {ref}", "seed", *[COLUMN_TITLES[m] for m in TABLE1]],
                                 rows), ""]
        scenes = {ALL: len(set(study.clusters.tolist()))}
        scenes.update({k: v.n for k, v in diffs[0].result.strata.items()})
        changed = sorted(study.changed, key=lambda s: (s.method, s.stratum != ALL,
                                                       stratum_sort_key(s.stratum),
                                                       OUTCOME_METRICS.index(s.metric)))
        lines += ["### Where a conclusion changes between seeds", "",
                  "A paired difference's conclusion: its sign (-, 0, +) and whether its 95% "
                  "interval excludes 0, per seed, over all scenes and per stratum, for every "
                  "outcome column.", ""]
        if changed:
            lines += [_change_line(s, labels, scenes) for s in changed]
        else:
            lines.append("- none: every paired difference keeps its sign and its interval's "
                         "relation to 0 in every seed.")
        lines += ["", "Every per-seed number is in seeds_methods.csv, seeds_differences.csv, "
                  "seeds_spread.csv and metrics.json (`seeds`).", ""]
    return lines


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _spread_json(s: Spread) -> dict[str, Any]:
    return {"method": s.method, "reference": s.reference or None, "stratum": s.stratum,
            "metric": s.metric,
            "per_seed": {seed_label(k): [_num(x) for x in v] for k, v in s.per_seed.items()},
            "pooled": [_num(x) for x in s.pooled], "min": _num(s.low), "max": _num(s.high),
            "std": _num(s.std), "changes": s.changes}


def seed_json(study: SeedStudy) -> dict[str, Any]:
    """metrics.json's `seeds` entry."""
    per_seed = {}
    for r in study.per_seed:
        per_seed[seed_label(r.seed)] = {
            "paired_scenes": len(r.paired.scene_ids),
            "methods": {s.method: {"means": s.means,
                                   "counts": {k: list(v) for k, v in s.counts.items()}}
                        for s in r.summaries},
            "differences": [difference_json(d) for d in r.diffs]}
    return {"seeds": [seed_label(s) for s in study.seeds],
            "pooled_rows": "(scene, seed) episodes; the bootstrap resamples scenes",
            "pooled_episodes": len(study.pooled.scene_ids),
            "scenes": len(set(study.clusters.tolist())), "per_seed": per_seed,
            "spread": [_spread_json(s) for s in study.spread],
            "changes": [_spread_json(s) for s in study.changed]}


def write_seed_csvs(study: SeedStudy, out: Path, *, pooled: list[MethodSummary],
                    diffs: list[Difference], write_csv: WriteCsv) -> None:
    """seeds_methods.csv, seeds_differences.csv and seeds_spread.csv."""
    rows = [[seed, s.method, s.label, s.privileged, stratum, s.counts.get(stratum, (0, 0))[1],
             *[s.means[stratum][m] for m in METRICS]]
            for seed, s in _per_seed_rows(study, pooled) for stratum in s.means]
    write_csv(out / "seeds_methods.csv", ["seed", "method", "label", "privileged", "stratum",
                                          "scenes", *METRICS], rows)
    rows = []
    for seed, d in _diff_rows(study, diffs):
        for group, iv in {ALL: d.result.overall, **d.result.strata}.items():
            for i, m in enumerate(METRICS):
                lo, hi = float(iv.lo[i]), float(iv.hi[i])
                excludes = (lo > 0 or hi < 0) if math.isfinite(lo) and math.isfinite(hi) else ""
                rows.append([seed, d.method, d.reference, group, iv.n, m, float(iv.estimate[i]),
                             lo, hi, excludes])
    write_csv(out / "seeds_differences.csv", ["seed", "method", "reference", "stratum",
                                              "scenes", "metric", "estimate", "lo", "hi",
                                              "excludes_zero"], rows)
    rows = [[s.method, s.reference, s.stratum, s.metric, len(s.values), s.pooled[0],
             s.pooled[1], s.pooled[2], s.low, s.high, s.std, "; ".join(s.changes)]
            for s in study.spread]
    write_csv(out / "seeds_spread.csv", ["method", "reference", "stratum", "metric", "seeds",
                                         "pooled", "pooled_lo", "pooled_hi", "min", "max", "std",
                                         "changes"], rows)


__all__ = ["POOLED", "seed_json", "seed_markdown", "write_seed_csvs"]
