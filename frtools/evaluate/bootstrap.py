"""Within-stratum paired bootstrap over scenes (paper section 6: 50,000 draws, 95% marginal
intervals).

Each draw resamples scenes with replacement inside every stratum, keeping each stratum's size,
so the overall estimate is the stratum-size-weighted mean, which equals the pooled mean of the
observed paired differences. With several simulator seeds the rows are (scene, seed) episodes and
the resampled unit is still the scene (`clusters`): a scene is drawn with all its seeds, since
the seeds of one scene share its layout and obstacle motion and are not independent. Draws are
multinomial counts per stratum and the resampled sums are one matrix product, so 50,000 draws
over 60 scenes and seven metrics take milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from frtools.seeding import rng

DRAWS = 50_000
LEVEL = 0.95
_BLOCK = 10_000
"""Draws per block, which bounds memory at _BLOCK x scenes-per-stratum counts."""


@dataclass(frozen=True)
class Interval:
    """A bootstrap estimate with its marginal interval, per metric."""

    estimate: NDArray[np.float64]
    """(M,) the observed mean paired difference (NaN-aware)."""
    lo: NDArray[np.float64]
    """(M,) lower bound of the LEVEL interval."""
    hi: NDArray[np.float64]
    """(M,) upper bound."""
    n: int
    """Paired scenes used."""


@dataclass(frozen=True)
class BootstrapResult:
    """Overall and per-stratum intervals of a paired difference."""

    overall: Interval
    strata: dict[str, Interval]
    draws: int
    level: float


def _masked_sums(counts: NDArray[np.int64], values: NDArray[np.float64],
                 finite: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(B, M) resampled sums of finite values and (B, M) resampled counts of finite values."""
    c = counts.astype(np.float64)
    return c @ values, c @ finite


def _by_cluster(values: NDArray[np.float64], finite: NDArray[np.float64],
                strata: NDArray[np.str_], clusters: NDArray[np.str_]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.str_]]:
    """Per-cluster sums of values and of finite counts, and each cluster's stratum, clusters in
    the order they first appear (so one row per cluster resamples exactly as without them)."""
    _, first, inverse = np.unique(clusters, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    rows = rank[inverse.reshape(-1)]
    sums = np.zeros((len(order), values.shape[1]))
    counts = np.zeros((len(order), values.shape[1]))
    np.add.at(sums, rows, values)
    np.add.at(counts, rows, finite)
    return sums, counts, strata[first[order]]


def paired_bootstrap(diff: NDArray[np.float64], strata: NDArray[np.str_], *,
                     draws: int = DRAWS, seed_parts: tuple[object, ...] = (0,),
                     level: float = LEVEL,
                     clusters: NDArray[np.str_] | None = None) -> BootstrapResult:
    """Intervals of the mean of per-scene paired differences.

    diff: (S, M) method-minus-reference value per scene and metric (NaN = not available, left
    out of that metric's mean). strata: (S,) stratum per scene. seed_parts: passed to
    frtools.seeding.rng, so the same inputs and seed give the same intervals. clusters: (S,)
    the scene of each row when rows are (scene, seed) episodes: scenes are resampled with all
    their rows, the estimate stays the mean over rows, and each Interval's n counts scenes.
    """
    diff = np.asarray(diff, dtype=np.float64)
    if diff.ndim == 1:
        diff = diff[:, None]
    strata = np.asarray(strata)
    finite = np.isfinite(diff).astype(np.float64)
    values = np.where(finite > 0, diff, 0.0)
    if clusters is not None:
        values, finite, strata = _by_cluster(values, finite, strata, np.asarray(clusters))
    n_scenes, n_metrics = values.shape
    gen = rng("replay-eval", "bootstrap", *seed_parts)
    alpha = (1.0 - level) / 2.0
    names = sorted(set(strata.tolist()))
    total_sum = np.zeros((draws, n_metrics))
    total_cnt = np.zeros((draws, n_metrics))
    per_stratum: dict[str, Interval] = {}
    for name in names:
        rows = np.flatnonzero(strata == name)
        n = len(rows)
        s_sum = np.empty((draws, n_metrics))
        s_cnt = np.empty((draws, n_metrics))
        pvals = np.full(n, 1.0 / n)
        for start in range(0, draws, _BLOCK):
            stop = min(start + _BLOCK, draws)
            counts = gen.multinomial(n, pvals, size=stop - start)
            s_sum[start:stop], s_cnt[start:stop] = _masked_sums(counts, values[rows],
                                                                finite[rows])
        total_sum += s_sum
        total_cnt += s_cnt
        per_stratum[name] = _interval(s_sum, s_cnt, values[rows], finite[rows], alpha, n)
    overall = _interval(total_sum, total_cnt, values, finite, alpha, n_scenes)
    return BootstrapResult(overall=overall, strata=per_stratum, draws=draws, level=level)


def _interval(sums: NDArray[np.float64], counts: NDArray[np.float64],
              values: NDArray[np.float64], finite: NDArray[np.float64], alpha: float,
              n: int) -> Interval:
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(counts > 0, sums / np.maximum(counts, 1.0), np.nan)
        n_fin = finite.sum(axis=0)
        estimate = np.where(n_fin > 0, values.sum(axis=0) / np.maximum(n_fin, 1.0), np.nan)
    lo = np.full(means.shape[1], np.nan)
    hi = np.full(means.shape[1], np.nan)
    ok = n_fin > 0
    if ok.any():
        q = np.nanquantile(means[:, ok], [alpha, 1.0 - alpha], axis=0)
        lo[ok], hi[ok] = q[0], q[1]
    return Interval(estimate=estimate, lo=lo, hi=hi, n=n)
