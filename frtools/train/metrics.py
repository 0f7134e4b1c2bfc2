"""Validation figures of the predictor (paper section 5; docs/format.md, section 8).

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

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.features import trigger_label

PAPER_FIGURES: dict[str, float] = {
    "val/mae_all": 0.225,
    "val/mae_first3": 0.157,
    "val/mae_center_min": 0.192,
    "val/trigger_sens": 0.929,
    "val/trigger_spec": 0.988,
}
"""The paper's validation figures (section 5), for printing beside a run's."""


class ForecastAccumulator:
    """Sums the forecast metrics over validation minibatches (numpy, float64)."""

    def __init__(self) -> None:
        self.n = 0
        self.abs_sum = 0.0
        self.abs_first3_sum = 0.0
        self.center_min_sum = 0.0
        self.tp = self.fn = self.tn = self.fp = 0
        self._risk: list[NDArray[np.float32]] = []
        self._encounter: list[NDArray[np.bool_]] = []
        self._static: list[NDArray[np.bool_]] = []

    def update(self, *, pred: NDArray[np.float32], target: NDArray[np.float32],
               trigger: NDArray[np.bool_], risk: NDArray[np.float32],
               encounter: NDArray[np.bool_], static: NDArray[np.bool_]) -> None:
        """pred, target: (B, K, J) metres; trigger, encounter, static: (B,) bool; risk: (B,)
        probabilities."""
        err = np.abs(pred.astype(np.float64) - target)
        self.n += len(pred)
        self.abs_sum += float(err.sum())
        self.abs_first3_sum += float(err[:, :3].sum())
        pc = pred[:, :, C.CENTER].min(axis=(1, 2)).astype(np.float64)
        tc = target[:, :, C.CENTER].min(axis=(1, 2)).astype(np.float64)
        self.center_min_sum += float(np.abs(pc - tc).sum())
        fired = trigger_label(pred)
        self.tp += int((fired & trigger).sum())
        self.fn += int((~fired & trigger).sum())
        self.tn += int((~fired & ~trigger).sum())
        self.fp += int((fired & ~trigger).sum())
        self._risk.append(risk)
        self._encounter.append(encounter)
        self._static.append(static)

    def result(self, *, static_fp_rate: float) -> dict[str, float]:
        """The val/* figures (NaN where a figure has no samples to count)."""
        n = max(self.n, 1)
        risk = np.concatenate(self._risk) if self._risk else np.zeros(0, np.float32)
        enc = np.concatenate(self._encounter) if self._encounter else np.zeros(0, bool)
        static = np.concatenate(self._static) if self._static else np.zeros(0, bool)
        thr, sens, fpr = risk_threshold(risk, enc, static, max_fp_rate=static_fp_rate)
        return {
            "val/mae_all": self.abs_sum / (n * C.K * C.J),
            "val/mae_first3": self.abs_first3_sum / (n * 3 * C.J),
            "val/mae_center_min": self.center_min_sum / n,
            "val/trigger_sens": _ratio(self.tp, self.tp + self.fn),
            "val/trigger_spec": _ratio(self.tn, self.tn + self.fp),
            "val/risk_auroc": auroc(risk, enc),
            "val/risk_threshold": thr,
            "val/risk_sens": sens,
            "val/risk_static_fpr": fpr,
        }


def _ratio(num: int, den: int) -> float:
    return num / den if den else math.nan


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
        allowed = int(math.floor(max_fp_rate * len(neg) + 1e-9))
        # Just above the (allowed + 1)-th largest static negative score.
        thr = float(np.nextafter(neg[allowed], np.inf)) if allowed < len(neg) else 0.0
    pos = s[y]
    sens = float((pos >= thr).mean()) if len(pos) else math.nan
    fpr = float((neg >= thr).mean()) if len(neg) else math.nan
    return thr, sens, fpr


__all__ = ["PAPER_FIGURES", "ForecastAccumulator", "auroc", "risk_threshold"]
