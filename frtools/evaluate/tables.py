"""The closed-loop tables: Table I's layout (method, S, C, d, v_x), the extended columns (timeout,
fall, stuck, path speed), per-stratum outcome counts (completion: Figure 5(b)), the logged
decision behaviour, and differences to a reference method with within-stratum paired bootstrap
intervals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from frtools.errors import UsageError
from frtools.evaluate.bootstrap import DRAWS, BootstrapResult, Interval, paired_bootstrap
from frtools.evaluate.outcomes import (
    ALL,
    BEHAVIOUR_METRICS,
    METRICS,
    OUTCOME_METRICS,
    RATE_METRICS,
    PairedSet,
    stratum_counts,
    stratum_means,
    stratum_sort_key,
)

PERCENT = {m: 100.0 for m in RATE_METRICS}
"""Rates are shown (and differenced) in percent / percentage points."""
COLUMN_TITLES = {
    "completion": "S (%)", "collision": "C (%)", "timeout": "T (%)", "fall": "F (%)",
    "stuck": "stuck (%)", "clearance_m": "d (m)", "vx_mps": "vx (m/s)",
    "path_speed_mps": "path speed (m/s)", "heading_switches": "heading switches / ep",
    "braking_toggles": "braking toggles / ep", "profile_toggles": "risk-profile toggles / ep",
    "braking_share": "braking share",
}
TABLE1 = ("completion", "collision", "clearance_m", "vx_mps")
"""The paper's Table I columns."""
HIGHER_IS_BETTER = {"completion": True, "collision": False, "timeout": False, "fall": False,
                    "stuck": False, "clearance_m": True, "vx_mps": True, "path_speed_mps": True}
BASELINE_FORECASTER = "persistence"
"""The behaviour table gives each method's heading switches as a multiple of this one's."""


def _scale(metric: str) -> float:
    return PERCENT.get(metric, 1.0)


@dataclass(frozen=True)
class MethodSummary:
    """One method's means (rates in percent) per stratum and over all paired scenes."""

    method: str
    label: str
    privileged: bool
    means: dict[str, dict[str, float]]
    """stratum (or ALL) -> metric -> mean (rates in percent)."""
    counts: dict[str, tuple[int, int]]
    """stratum (or ALL) -> (completed, scenes)."""
    flags: dict[str, dict[str, tuple[int, int]]]
    """flag (RATE_METRICS) -> stratum (or ALL) -> (episodes with it, episodes that know it)."""


@dataclass(frozen=True)
class Difference:
    """method - reference on the paired scenes, with bootstrap intervals (rates in points)."""

    method: str
    reference: str
    result: BootstrapResult


def summarise(paired: PairedSet) -> list[MethodSummary]:
    """Per-method means and completion counts over the paired scenes."""
    out = []
    for method in paired.methods:
        values = paired.values[method]
        means = stratum_means(values, paired.strata)
        out.append(MethodSummary(
            method=method, label=paired.labels[method], privileged=paired.privileged[method],
            means={s: {m: float(v[i]) * _scale(m) for i, m in enumerate(METRICS)}
                   for s, v in means.items()},
            counts=stratum_counts(values, paired.strata),
            flags={f: stratum_counts(values, paired.strata, flag=f) for f in RATE_METRICS}))
    return out


def resolve_reference(paired: PairedSet, reference: str) -> str:
    """The method key for `--reference` (a method key or a forecaster name).

    Raises UsageError naming --reference and the methods of the logs if `reference` matches
    no method or several.
    """
    if reference in paired.methods:
        return reference
    hits = [m for m in paired.methods if m.rsplit("-", 1)[-1] == reference]
    if len(hits) == 1:
        return hits[0]
    choices = ", ".join(paired.methods)
    if not hits:
        raise UsageError(f"--reference {reference}: no such method in the logs (methods: "
                         f"{choices})")
    raise UsageError(f"--reference {reference}: ambiguous, matches {', '.join(hits)} "
                     "(give the method key)")


DEFAULT_REFERENCE = "futureray"
"""The forecaster whose method differences are taken against when --reference is not given."""


def default_reference(summaries: list[MethodSummary]) -> str | None:
    """The reference when none was asked for: the FutureRay method if the logs have one, else
    the non-privileged method with the highest completion (the first in method order on ties
    or when no completion is known). None when there is no other method to compare with.
    """
    fair = [s for s in summaries if not s.privileged]
    if len(summaries) < 2 or not fair:
        return None
    candidates = [s for s in fair if s.method.rsplit("-", 1)[-1] == DEFAULT_REFERENCE] or fair
    known = [s for s in candidates if math.isfinite(s.means[ALL]["completion"])]
    if not known:
        return candidates[0].method
    best = max(s.means[ALL]["completion"] for s in known)
    return next(s.method for s in known if s.means[ALL]["completion"] == best)


def differences(paired: PairedSet, *, reference: str, draws: int = DRAWS, seed: int = 0,
                clusters: np.ndarray | None = None) -> list[Difference]:
    """Every other method minus `reference`, paired by scene, within-stratum bootstrap.

    clusters: (S,) the scene of each paired row when the rows are (scene, seed) episodes (the
    bootstrap then resamples scenes with all their seeds)."""
    scale = np.array([_scale(m) for m in METRICS])
    ref = paired.values[reference] * scale
    out = []
    for method in paired.methods:
        if method == reference:
            continue
        diff = paired.values[method] * scale - ref
        result = paired_bootstrap(diff, paired.strata, draws=draws,
                                  seed_parts=(seed, method, reference), clusters=clusters)
        out.append(Difference(method=method, reference=reference, result=result))
    return out


# --- rendering ------------------------------------------------------------------------------------
def _fmt(value: float, metric: str) -> str:
    if not math.isfinite(value):
        return "n/a"
    return f"{value:.1f}" if metric in PERCENT else f"{value:.3f}"


def _bests(summaries: list[MethodSummary], metric: str) -> set[str]:
    """Methods with the best value of a metric among non-privileged ones (ties included)."""
    vals = {s.method: s.means[ALL][metric] for s in summaries
            if not s.privileged and math.isfinite(s.means[ALL][metric])}
    if not vals:
        return set()
    best = (max if HIGHER_IS_BETTER[metric] else min)(vals.values())
    return {m for m, v in vals.items() if round(v, 3) == round(best, 3)}


def markdown_table(headers: list[str], rows: list[list[str]]) -> str:
    """A GitHub-flavoured markdown table."""
    lines = ["| " + " | ".join(headers) + " |",
             "|" + "|".join("---" if i == 0 else "---:" for i in range(len(headers))) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def table1_markdown(summaries: list[MethodSummary], *,
                    columns: tuple[str, ...] = TABLE1) -> str:
    """Table I layout: method, then the columns; bests in bold (privileged methods excluded)."""
    bests = {c: _bests(summaries, c) for c in columns}
    n = summaries[0].counts[ALL][1] if summaries else 0
    rows = []
    for s in summaries:
        cells = [f"**{_fmt(s.means[ALL][c], c)}**" if s.method in bests[c]
                 else _fmt(s.means[ALL][c], c) for c in columns]
        rows.append([s.label + (" \u2020" if s.privileged else ""), *cells])
    return markdown_table([f"Method (n={n})"] + [COLUMN_TITLES[c] for c in columns], rows)


def table2_markdown(summaries: list[MethodSummary], *, stratum: str = "high_dynamic") -> str:
    """Table II layout: method, S, C, T, vx, and completion in the high-dynamic stratum."""
    cols = ("completion", "collision", "timeout", "vx_mps")
    bests = {c: _bests(summaries, c) for c in cols}
    hd = {s.method: s.means.get(stratum, {}).get("completion", float("nan"))
          for s in summaries}
    fair = [v for m, v in hd.items() if math.isfinite(v)
            and not next(s for s in summaries if s.method == m).privileged]
    best_hd = round(max(fair), 3) if fair else None
    rows = []
    for s in summaries:
        cells = [f"**{_fmt(s.means[ALL][c], c)}**" if s.method in bests[c]
                 else _fmt(s.means[ALL][c], c) for c in cols]
        v = hd[s.method]
        cell = _fmt(v, "completion")
        if best_hd is not None and not s.privileged and math.isfinite(v) \
                and round(v, 3) == best_hd:
            cell = f"**{cell}**"
        rows.append([s.label + (" \u2020" if s.privileged else ""), *cells, cell])
    n_hd = summaries[0].counts.get(stratum, (0, 0))[1] if summaries else 0
    return markdown_table(["Method", "S (%)", "C (%)", "T (%)", "vx (m/s)",
                           f"S_HD (%, n={n_hd})"], rows)


def table1_text(summaries: list[MethodSummary]) -> str:
    """Table I as fixed-width text for the terminal."""
    headers = ["Method", "S (%)", "C (%)", "d (m)", "vx (m/s)", "n"]
    rows = [[s.label + (" [privileged]" if s.privileged else "")]
            + [_fmt(s.means[ALL][c], c) for c in TABLE1] + [str(s.counts[ALL][1])]
            for s in summaries]
    widths = [max(len(r[i]) for r in [headers, *rows]) for i in range(len(headers))]

    def fmt(r: list[str]) -> str:
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                         for i, (c, w) in enumerate(zip(r, widths, strict=True)))

    return "\n".join([fmt(headers), fmt(["-" * w for w in widths]), *map(fmt, rows)])


def counts_markdown(summaries: list[MethodSummary]) -> str:
    """Completed / scenes per stratum (Figure 5(b) as a table)."""
    strata = sorted({k for s in summaries for k in s.counts if k != ALL}, key=stratum_sort_key)
    rows = [[s.label + (" \u2020" if s.privileged else "")]
            + [f"{s.counts[k][0]}/{s.counts[k][1]}" if k in s.counts else "-"
               for k in [*strata, ALL]] for s in summaries]
    return markdown_table(["Method", *strata, ALL], rows)


def outcome_counts_markdown(summaries: list[MethodSummary]) -> str:
    """Episodes with each outcome flag / episodes, per method and stratum (and over all)."""
    rows = []
    for s in summaries:
        for stratum in sorted(s.counts, key=lambda k: (k == ALL, stratum_sort_key(k))):
            known = s.flags["completion"].get(stratum, (0, 0))[1]
            rows.append([s.label + (" \u2020" if s.privileged else ""), stratum, str(known)]
                        + [str(s.flags[f].get(stratum, (0, 0))[0]) for f in RATE_METRICS])
    return markdown_table(["Method", "stratum", "n",
                           *[COLUMN_TITLES[f].removesuffix(" (%)") for f in RATE_METRICS]], rows)


def behaviour_markdown(summaries: list[MethodSummary]) -> str:
    """Per-episode decision-behaviour means per method (planner runs), with heading switches
    as a multiple of the BASELINE_FORECASTER method's."""
    planned = [s for s in summaries
               if math.isfinite(s.means[ALL].get("heading_switches", float("nan")))]
    if not planned:
        return "(no logged planner decisions)"
    base = next((s for s in planned if s.method.rsplit("-", 1)[-1] == BASELINE_FORECASTER),
                None)
    ref = base.means[ALL]["heading_switches"] if base is not None else float("nan")
    rows = []
    for s in planned:
        m = s.means[ALL]
        ratio = m["heading_switches"] / ref if math.isfinite(ref) and ref > 0 else float("nan")
        rows.append([s.label + (" \u2020" if s.privileged else ""),
                     *[f"{m[k]:.2f}" if math.isfinite(m[k]) else "n/a"
                       for k in BEHAVIOUR_METRICS],
                     f"{ratio:.2f}" if math.isfinite(ratio) else "n/a"])
    return markdown_table(["Method", *[COLUMN_TITLES[k] for k in BEHAVIOUR_METRICS],
                           f"switches / {BASELINE_FORECASTER}'s"], rows)


def _ci(interval: Interval, i: int, metric: str) -> str:
    return (f"{_fmt(interval.estimate[i], metric)} "
            f"[{_fmt(interval.lo[i], metric)}, {_fmt(interval.hi[i], metric)}]")


def differences_markdown(diffs: list[Difference], labels: dict[str, str], *,
                         metrics: tuple[str, ...] = OUTCOME_METRICS) -> str:
    """method - reference per metric with 95% intervals (rates in percentage points)."""
    if not diffs:
        return "(no other method to compare)"
    rows = [[labels[d.method]] + [_ci(d.result.overall, METRICS.index(m), m) for m in metrics]
            for d in diffs]
    return markdown_table([f"Method - {labels[diffs[0].reference]}"]
                          + [COLUMN_TITLES[m] for m in metrics], rows)


def stratum_differences_markdown(diffs: list[Difference], labels: dict[str, str], *,
                                 metrics: tuple[str, ...] = TABLE1) -> str:
    """Per-stratum method - reference differences with their within-stratum intervals."""
    rows = []
    for d in diffs:
        for name in sorted(d.result.strata, key=stratum_sort_key):
            iv = d.result.strata[name]
            rows.append([labels[d.method], f"{name} (n={iv.n})"]
                        + [_ci(iv, METRICS.index(m), m) for m in metrics])
    if not rows:
        return "(no other method to compare)"
    return markdown_table(["Method", "stratum"] + [COLUMN_TITLES[m] for m in metrics], rows)


def difference_json(diff: Difference) -> dict[str, Any]:
    """Every number of one Difference, as plain JSON values."""
    def one(iv: Interval) -> dict[str, Any]:
        return {"n": iv.n, **{m: {"estimate": _num(iv.estimate[i]), "lo": _num(iv.lo[i]),
                                  "hi": _num(iv.hi[i])} for i, m in enumerate(METRICS)}}
    return {"method": diff.method, "reference": diff.reference, "draws": diff.result.draws,
            "level": diff.result.level, "overall": one(diff.result.overall),
            "strata": {k: one(v) for k, v in diff.result.strata.items()}}


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(float(x)) else None
