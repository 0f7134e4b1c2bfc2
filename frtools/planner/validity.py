"""The validity check of a learned forecast against an auxiliary Cartesian filter.

The paper: "an auxiliary Cartesian filter checks the validity of FutureRay predictions but does
not provide ranges for candidate motions". The filter is the Kalman rollout of
frtools/core/kalman.py, run on the same history. Where the learned forecast and the filter
disagree on what the planner reads (the radial window minima c_mk over headings and steps, both
saturated at the range that can still change a decision), the forecast is not used and the
planner falls back to persistence. The filter's field itself is never planned on.

Only the learned forecast is checked: persistence and the Kalman rollout are the baselines and the
oracle is the bound.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike

from frtools import constants as C


class FieldSource(StrEnum):
    """Which field the planner planned on at a tick, and why (logged on /frtools/planner)."""

    FORECAST = "forecast"
    """The forecaster's field (the nearest observed range was below the 5 m gate)."""
    PERSISTENCE_FAR = "persistence_far"
    """The current field repeated: nothing observed within the 5 m gate."""
    PERSISTENCE_INVALID = "persistence_invalid"
    """The current field repeated: the learned forecast disagreed with the auxiliary filter."""


def disagreement(forecast_c_m: ArrayLike, reference_c_m: ArrayLike, *, cap_m: float) -> float:
    """Mean absolute difference (m) of two (M, K) window-minimum tables, each saturated at cap_m.

    Ranges beyond the cap change no speed bound or clearance term, so they do not count."""
    f = np.minimum(np.asarray(forecast_c_m, dtype=np.float64), cap_m)
    r = np.minimum(np.asarray(reference_c_m, dtype=np.float64), cap_m)
    return float(np.abs(f - r).mean())


def select_field(current_m: ArrayLike, forecast_m: ArrayLike, *, valid: bool
                 ) -> tuple[FieldSource, np.ndarray]:
    """The (K, J) field to plan on and its source. `valid`: the forecast passed the check (or
    was not checked)."""
    cur = np.asarray(current_m, dtype=np.float64)
    if cur.min() >= C.LEARNED_RANGE_GATE:
        return FieldSource.PERSISTENCE_FAR, np.broadcast_to(cur, (C.K, C.J))
    if not valid:
        return FieldSource.PERSISTENCE_INVALID, np.broadcast_to(cur, (C.K, C.J))
    return FieldSource.FORECAST, np.asarray(forecast_m, dtype=np.float64)


__all__ = ["FieldSource", "disagreement", "select_field"]
