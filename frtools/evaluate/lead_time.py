"""How early a predicted-proximity flag precedes actual proximity: a pure function over boolean
tick sequences, so it is tested on hand-made sequences and used by the planner replay.

Definitions (one 20 Hz tick = DT):
- an *event* is a tick where `actual` turns true (the first tick, if it starts true, too);
- the event is *detected* if `flag` is true somewhere in the window of `max_lead_s` before it,
  the event tick included; its lead time is event tick - first tick of the flag run that holds the
  last such flagged tick, capped at `max_lead_s` (so a flag raised long before still counts only
  the window);
- a *false alarm* is a flag run (maximal run of true ticks) during which `actual` never holds
  and after whose end `actual` does not turn true within `max_lead_s`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C

MAX_LEAD_S = 1.0
"""Look-back window for a flag to count as warning of an event (twice the 0.5 s horizon)."""


@dataclass(frozen=True)
class LeadTimes:
    """Lead-time statistics of one or more tick sequences."""

    lead_s: NDArray[np.float64]
    """(E,) lead time per event, seconds; NaN for a missed event."""
    false_alarms: int
    duration_s: float
    """Total duration of the sequences, seconds."""

    @property
    def events(self) -> int:
        """Number of actual-proximity onsets."""
        return len(self.lead_s)

    @property
    def detected(self) -> int:
        """Events with a flag in the look-back window."""
        return int(np.isfinite(self.lead_s).sum())

    @property
    def mean_lead_s(self) -> float:
        """Mean lead time of detected events (NaN if none)."""
        ok = np.isfinite(self.lead_s)
        return float(self.lead_s[ok].mean()) if ok.any() else float("nan")

    @property
    def median_lead_s(self) -> float:
        """Median lead time of detected events (NaN if none)."""
        ok = np.isfinite(self.lead_s)
        return float(np.median(self.lead_s[ok])) if ok.any() else float("nan")

    @property
    def false_alarms_per_min(self) -> float:
        """False alarms per minute of replayed time."""
        return self.false_alarms / (self.duration_s / 60.0) if self.duration_s > 0 else 0.0

    def merged(self, other: LeadTimes) -> LeadTimes:
        """Pool two sets (e.g. over logs)."""
        return LeadTimes(lead_s=np.concatenate([self.lead_s, other.lead_s]),
                         false_alarms=self.false_alarms + other.false_alarms,
                         duration_s=self.duration_s + other.duration_s)


EMPTY = LeadTimes(lead_s=np.zeros(0), false_alarms=0, duration_s=0.0)


def _runs(mask: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(starts, ends) of maximal true runs; `ends` is exclusive."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.diff(padded)
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def lead_times(flag: NDArray[np.bool_], actual: NDArray[np.bool_], *, dt_s: float = C.DT,
               max_lead_s: float = MAX_LEAD_S) -> LeadTimes:
    """Lead times and false alarms of `flag` (T,) against `actual` (T,) (module docstring)."""
    flag = np.asarray(flag, dtype=bool)
    actual = np.asarray(actual, dtype=bool)
    if flag.shape != actual.shape or flag.ndim != 1:
        raise ValueError(f"flag {flag.shape} and actual {actual.shape} must be equal 1-D shapes")
    window = round(max_lead_s / dt_s)
    n = len(flag)
    f_start, f_end = _runs(flag)
    a_start, _ = _runs(actual)
    # run_start[i]: first tick of the flag run holding tick i (-1 if tick i is not flagged).
    run_start = np.full(n, -1, dtype=np.int64)
    if len(f_start):
        run_id = np.cumsum(np.diff(np.concatenate([[0], flag.astype(np.int8)])) == 1) - 1
        run_start = np.where(flag, f_start[np.maximum(run_id, 0)], -1)
    # last_flag[i]: last flagged tick at or before i (-1 if none).
    last_flag = np.maximum.accumulate(np.where(flag, np.arange(n), -1)) if n else run_start
    lead = np.full(len(a_start), np.nan)
    if len(a_start):
        last = last_flag[a_start]
        hit = (last >= 0) & (a_start - last <= window)
        start = run_start[np.where(hit, last, 0)]
        lead = np.where(hit, np.minimum(a_start - start, window) * dt_s, np.nan)
    # A flag run is confirmed if actual holds during it or turns true within the window after.
    confirmed = np.zeros(len(f_start), dtype=bool)
    if len(f_start):
        cum = np.concatenate([[0], np.cumsum(actual)])
        stop = np.minimum(f_end + window, n)
        during_or_after = cum[stop] - cum[f_start] > 0
        confirmed = during_or_after
    return LeadTimes(lead_s=lead.astype(np.float64), false_alarms=int((~confirmed).sum()),
                     duration_s=n * dt_s)
