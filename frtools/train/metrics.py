"""Forecast-quality figures (paper sections 4-5; docs/format.md, section 8), the one
implementation the trainer's validation and replay-eval's open-loop forecast replay share.

Both reduce each batch (or log) of forecasts to per-anchor statistics (`anchor_stats`) and pool
them into the figures (`metrics_from_stats`). The trainer reports them under val/* keys:

- val/mae_all: mean |R_hat - R| over every forecast entry, metres;
- val/mae_first3: the same over the first three steps;
- val/mae_center_min: mean |min R_hat - min R| over the center bearings and the full horizon;
- val/trigger_sens, val/trigger_spec: the analytic trigger rule (frtools.features.trigger_label)
  applied to predicted fields, against the table's trigger label;
- val/risk_auroc: AUROC of the risk score for `encounter`;
- val/risk_threshold: the smallest threshold that flags at most `static_fp_rate` of the
  static-stratum validation negatives (so the largest sensitivity under that limit), with its
  val/risk_sens and val/risk_static_fpr.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.features import encounter_label, encounter_risk, trigger_label

PAPER_FIGURES: dict[str, float] = {
    "val/mae_all": 0.225,
    "val/mae_first3": 0.157,
    "val/mae_center_min": 0.192,
    "val/trigger_sens": 0.929,
    "val/trigger_spec": 0.988,
}
"""The paper's validation figures (section 5), for printing beside a run's."""
OVERESTIMATE_WITHIN = 1.2
"""Overestimation is counted on label entries below this range (m), as in eq. ray-weight."""


# --- Per-anchor statistics and the figures pooled from them -------------------------------------
def anchor_stats(ranges: NDArray[np.floating], risk: NDArray[np.floating],
                 future: NDArray[np.floating], *, trigger: NDArray[np.bool_] | None = None,
                 encounter: NDArray[np.bool_] | None = None) -> dict[str, NDArray[np.float64]]:
    """Per-anchor reductions the figures are built from (so callers keep (B,) vectors only).

    ranges, future: (B, K, J) metres; risk: (B,). trigger, encounter: (B,) labels of `future`
    where the caller has them (the sample table's); by default they are computed from it
    (frtools.features). Returns name -> (B,) arrays.
    """
    f = np.asarray(ranges, dtype=np.float64)
    y = np.asarray(future, dtype=np.float64)
    err = np.abs(f - y)
    near = y < OVERESTIMATE_WITHIN
    trig_y = trigger_label(y) if trigger is None else np.asarray(trigger, dtype=bool)
    enc = encounter_label(y) if encounter is None else np.asarray(encounter, dtype=bool)
    return {
        "err_all": err.mean(axis=(1, 2)),
        "err_first3": err[:, :3].mean(axis=(1, 2)),
        "center_f": f[:, :, C.CENTER].min(axis=(1, 2)),
        "center_y": y[:, :, C.CENTER].min(axis=(1, 2)),
        "near": near.sum(axis=(1, 2)).astype(np.float64),
        "over": (near & (f > y)).sum(axis=(1, 2)).astype(np.float64),
        "trigger_f": trigger_label(f).astype(np.float64),
        "trigger_y": trig_y.astype(np.float64),
        "encounter": enc.astype(np.float64),
        "risk": np.asarray(risk, dtype=np.float64).reshape(-1),
    }


def pool_stats(parts: Sequence[dict[str, NDArray[np.float64]]]
               ) -> dict[str, NDArray[np.float64]]:
    """anchor_stats of several batches or logs as one, in order."""
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def sensitivity_specificity(pred: NDArray[np.bool_], label: NDArray[np.bool_]
                            ) -> tuple[float, float]:
    """(TP / positives, TN / negatives); NaN where a class is absent."""
    pred = np.asarray(pred, dtype=bool)
    label = np.asarray(label, dtype=bool)
    pos, neg = label.sum(), (~label).sum()
    sens = float((pred & label).sum() / pos) if pos else float("nan")
    spec = float((~pred & ~label).sum() / neg) if neg else float("nan")
    return sens, spec


def metrics_from_stats(stats: dict[str, NDArray[np.float64]], *,
                       risk_threshold: float) -> dict[str, float]:
    """The forecast-quality figures from pooled anchor_stats (MAEs in m, rates in [0, 1]); the
    risk score is flagged at `risk_threshold`. Only {"n": 0.0} without anchors."""
    n = len(stats["err_all"])
    if n == 0:
        return {"n": 0.0}
    trig_f, trig_y = stats["trigger_f"] > 0.5, stats["trigger_y"] > 0.5
    encounter = stats["encounter"] > 0.5
    trig_sens, trig_spec = sensitivity_specificity(trig_f, trig_y)
    risk_sens, risk_spec = sensitivity_specificity(stats["risk"] >= risk_threshold, encounter)
    near = stats["near"].sum()
    return {
        "n": float(n),
        "mae_all_m": float(stats["err_all"].mean()),
        "mae_first3_m": float(stats["err_first3"].mean()),
        "mae_center_min_m": float(np.abs(stats["center_f"] - stats["center_y"]).mean()),
        "overestimation_rate_1p2": float(stats["over"].sum() / near) if near else float("nan"),
        "trigger_sensitivity": trig_sens,
        "trigger_specificity": trig_spec,
        "trigger_positive_rate": float(trig_y.mean()),
        "risk_auroc": auroc(stats["risk"], encounter),
        "risk_threshold": float(risk_threshold),
        "risk_sensitivity": risk_sens,
        "risk_specificity": risk_spec,
        "encounter_rate": float(encounter.mean()),
    }


def forecast_metrics(ranges: NDArray[np.floating], risk: NDArray[np.floating],
                     future: NDArray[np.floating], *, risk_threshold: float) -> dict[str, float]:
    """The forecast-quality figures of forecasts against labels (see metrics_from_stats).

    ranges, future: (B, K, J) metres; risk: (B,) in [0, 1].
    """
    return metrics_from_stats(anchor_stats(ranges, risk, future), risk_threshold=risk_threshold)


# --- The trainer's val/* figures -----------------------------------------------------------------
VAL_KEYS = {"val/mae_all": "mae_all_m", "val/mae_first3": "mae_first3_m",
            "val/mae_center_min": "mae_center_min_m", "val/trigger_sens": "trigger_sensitivity",
            "val/trigger_spec": "trigger_specificity", "val/risk_auroc": "risk_auroc"}
"""The trainer's name of each figure of metrics_from_stats it reports."""


class ForecastAccumulator:
    """Pools the per-anchor statistics of validation minibatches (numpy, float64)."""

    def __init__(self) -> None:
        self._stats: list[dict[str, NDArray[np.float64]]] = []
        self._static: list[NDArray[np.bool_]] = []

    def update(self, *, pred: NDArray[np.float32], target: NDArray[np.float32],
               trigger: NDArray[np.bool_], risk: NDArray[np.float32],
               encounter: NDArray[np.bool_], static: NDArray[np.bool_]) -> None:
        """pred, target: (B, K, J) metres; trigger, encounter (the table's labels), static:
        (B,) bool; risk: (B,) probabilities."""
        self._stats.append(anchor_stats(pred, risk, target, trigger=trigger,
                                        encounter=encounter))
        self._static.append(np.asarray(static, dtype=bool))

    def result(self, *, static_fp_rate: float) -> dict[str, float]:
        """The val/* figures (NaN where a figure has no samples to count); the risk threshold
        is chosen here (risk_threshold), and the risk figures are taken at it."""
        stats = pool_stats(self._stats) if self._stats else anchor_stats(
            np.zeros((0, C.K, C.J)), np.zeros(0), np.zeros((0, C.K, C.J)))
        static = np.concatenate(self._static) if self._static else np.zeros(0, bool)
        thr, sens, fpr = risk_threshold(stats["risk"], stats["encounter"] > 0.5, static,
                                        max_fp_rate=static_fp_rate)
        figures = metrics_from_stats(stats, risk_threshold=thr)
        return {**{key: figures.get(name, math.nan) for key, name in VAL_KEYS.items()},
                "val/risk_threshold": thr, "val/risk_sens": sens, "val/risk_static_fpr": fpr}


def auroc(scores: NDArray[np.floating], labels: NDArray[np.bool_]) -> float:
    """Area under the ROC curve (Mann-Whitney U, ties counted half). NaN without both classes."""
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(labels, dtype=bool)
    n_pos = int(y.sum())
    n_neg = len(y) - n_pos
    if n_pos == 0 or n_neg == 0:
        return math.nan
    _, inverse, counts = np.unique(s, return_inverse=True, return_counts=True)
    upper = np.cumsum(counts)                        # 1-based rank of each group's last member
    avg_rank = upper - (counts - 1) / 2.0
    rank_sum = float(avg_rank[inverse][y].sum())
    return (rank_sum - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg)


CALIBRATION_KNOTS = 64
"""At most this many knots in a risk calibration (risk_calibration)."""


def risk_calibration(scores: NDArray[np.floating], later_minimum_m: NDArray[np.floating], *,
                     scale_m: float, knots: int = CALIBRATION_KNOTS
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The learned risk score mapped into the analytic risk's units, fitted on validation.

    The planner's speed profile reads the risk as a level (its cap is vx_max (1 - 0.6 level)),
    and the analytic risk of persistence, Kalman and the oracle is a graded
    sigmoid((ENCOUNTER_RANGE - field minimum) / scale_m), while the risk head is a probability of
    an encounter that saturates at 1 whether the nearest return will be at 1.6 m or 0.6 m. The
    calibration is the mean analytic risk of the later geometry (later_minimum_m: each sample's
    label minimum over the horizon and bearings) given the score: an isotonic (pooled adjacent
    violators) fit over the distinct scores, kept at up to `knots` of them spread by sample count,
    with knots at 0 and 1 added where the scores do not reach them.

    Returns (score knots, risk knots) for np.interp, both strictly increasing and within [0, 1]
    (the fit is squeezed and a rising 1e-6 step added per knot, so distinct scores stay
    distinct). The identity (0, 0), (1, 1) without samples.
    """
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    low = np.asarray(later_minimum_m, dtype=np.float64).reshape(-1)
    if len(s) == 0:
        return np.array([0.0, 1.0]), np.array([0.0, 1.0])
    target = encounter_risk(low, scale_m=scale_m)
    values, inverse, counts = np.unique(s, return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=target, minlength=len(values))
    # pooled adjacent violators over the distinct scores, weighted by their sample counts
    block_sum: list[float] = []
    block_n: list[float] = []
    block_len: list[int] = []
    for total, n in zip(sums.tolist(), counts.tolist(), strict=True):
        block_sum.append(total)
        block_n.append(n)
        block_len.append(1)
        while len(block_sum) > 1 and (block_sum[-2] / block_n[-2] > block_sum[-1] / block_n[-1]):
            total_last, n_last, len_last = block_sum.pop(), block_n.pop(), block_len.pop()
            block_sum[-1] += total_last
            block_n[-1] += n_last
            block_len[-1] += len_last
    fit = np.repeat(np.array(block_sum) / np.array(block_n), block_len)
    # knots at distinct scores spread by cumulative sample count, the lowest and highest kept
    cum = np.cumsum(counts) / counts.sum()
    pick = np.unique(np.concatenate([[0, len(values) - 1], np.searchsorted(
        cum, np.linspace(0.0, 1.0, max(knots, 2))[1:-1]).clip(0, len(values) - 1)]))
    xs, ys = values[pick], np.clip(fit[pick], 0.0, 1.0)
    # the whole score range [0, 1] is covered (scores outside the validation range get the
    # nearest end's risk, one step apart, instead of ties), so there are always two knots
    if xs[0] > 0.0:
        xs, ys = np.concatenate([[0.0], xs]), np.concatenate([[ys[0]], ys])
    if xs[-1] < 1.0:
        xs, ys = np.concatenate([xs, [1.0]]), np.concatenate([ys, [ys[-1]]])
    # strictly increasing within [0, 1]: squeezed by (n - 1) steps of 1e-6, one step added per knot
    step = 1e-6
    ys = np.maximum.accumulate(ys) * (1.0 - step * (len(ys) - 1)) + step * np.arange(len(ys))
    return xs, ys


def risk_threshold(scores: NDArray[np.floating], labels: NDArray[np.bool_],
                   static: NDArray[np.bool_], *,
                   max_fp_rate: float) -> tuple[float, float, float]:
    """Threshold on the risk score (flag when score >= threshold) maximising sensitivity over
    all positives while flagging at most `max_fp_rate` of the static negatives.

    Returns (threshold, sensitivity, static false-positive rate). Without static negatives the
    limit cannot be measured and 0.5 is returned.
    """
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(labels, dtype=bool)
    neg = np.sort(s[np.asarray(static, dtype=bool) & ~y])[::-1]
    if len(neg) == 0:
        thr = 0.5
    else:
        allowed = math.floor(max_fp_rate * len(neg) + 1e-9)
        # Just above the (allowed + 1)-th largest static negative score.
        thr = float(np.nextafter(neg[allowed], np.inf)) if allowed < len(neg) else 0.0
    pos = s[y]
    sens = float((pos >= thr).mean()) if len(pos) else math.nan
    fpr = float((neg >= thr).mean()) if len(neg) else math.nan
    return thr, sens, fpr


__all__ = ["OVERESTIMATE_WITHIN", "PAPER_FIGURES", "VAL_KEYS", "ForecastAccumulator",
           "anchor_stats", "auroc", "forecast_metrics", "metrics_from_stats", "pool_stats",
           "risk_calibration", "risk_threshold", "sensitivity_specificity"]
