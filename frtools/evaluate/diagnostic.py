"""Figure 3: one rollout from forecast to command (the paper's forecast-to-control diagnostic).

(a) the bearing-time heatmaps at one tick, (b) the logged heading bank over time, with the
headings that flagged early proximity and the chosen heading and speed, (c) the center range now,
its +0.5 s forecast and the later geometry beside the issued commands. All from one planner log:
its /frtools/planner decisions, its ranges and odometry, and the forecasts replayed at its
anchors.

The rollout is chosen by one rule (`choose`, also stated in report.md): among the planner logs of
the reference method (FutureRay by default) in the high-dynamic stratum, the one whose most
closing tick closes the center range the most, i.e. the largest (current center range minus
the later geometry's minimum over the center bearings and the 0.5 s horizon), the Figure 3(a)
heatmaps' own score; that tick is the figure's tick. Without such a log: the reference method in
any stratum, then any non-privileged planner method, high-dynamic first. Ties: the lower seed,
then the log path. A `--tick LOG@T` given by hand picks the rollout (its first occurrence) and
the tick instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.evaluate.behaviour import DECISION_TYPE
from frtools.logs import topics
from frtools.logs.reader import LogContents, decode


@dataclass(frozen=True)
class HeatmapTick:
    """One Figure 3(a) candidate: a tick and every forecaster's field there."""

    score: float
    log: str
    t_s: float
    current: np.ndarray
    future: np.ndarray
    forecasts: dict[str, np.ndarray]


HIGH_DYNAMIC = "high_dynamic"
"""The stratum Figure 3 is drawn from (the paper: one high-dynamic quadruped rollout)."""


@dataclass(frozen=True)
class HeadingBank:
    """A log's planner decisions over time: what Figure 3(b) draws."""

    t_s: NDArray[np.float64]
    """(D,) episode time of each decision."""
    headings_deg: NDArray[np.float64]
    """(H,) the candidate headings, degrees (+ left)."""
    speed_bound: NDArray[np.float64]
    """(D, H) safe-speed bound per heading, m/s."""
    proximity: NDArray[np.bool_]
    """(D, H) predicted (early) proximity per heading."""
    chosen: NDArray[np.int64]
    """(D,) chosen heading index."""
    command: NDArray[np.float64]
    """(D, 3) vx, vy, wz issued (after the component and rate limits)."""
    braking: NDArray[np.bool_]
    """(D,) the decision braked."""


def heading_bank(contents: LogContents, *, t0_ns: int) -> HeadingBank | None:
    """The /frtools/planner decisions of a log, in time order (None if it has none or their
    bank size changes within the log)."""
    payloads = sorted(contents.messages.get(topics.PLANNER, []), key=lambda p: p[0])
    if not payloads:
        return None
    msgs = [decode(data, DECISION_TYPE) for _, data in payloads]
    headings = np.asarray(msgs[0].headings, dtype=np.float64)
    h = len(headings)
    if h == 0 or any(len(m.headings) != h or len(m.speed_bound) != h or len(m.proximity) != h
                     for m in msgs):
        return None
    return HeadingBank(
        t_s=(np.array([t for t, _ in payloads], dtype=np.int64) - t0_ns) / 1e9,
        headings_deg=np.rad2deg(headings),
        speed_bound=np.array([m.speed_bound for m in msgs], dtype=np.float64),
        proximity=np.array([m.proximity for m in msgs], dtype=bool),
        chosen=np.array([m.chosen for m in msgs], dtype=np.int64),
        command=np.array([(m.vx, m.vy, m.wz) for m in msgs], dtype=np.float64),
        braking=np.array([m.braking for m in msgs], dtype=bool))


@dataclass(frozen=True)
class Rollout:
    """Everything Figure 3 draws of one rollout."""

    log: str
    seed: int | None
    method: str
    label: str
    privileged: bool
    forecaster: str
    """The forecaster the log ran with (its replayed forecast is the one traced in (c))."""
    scene_id: str
    stratum: str
    score: float
    """How much the center range closes from the tick over the horizon (m): the choice's key."""
    tick: HeatmapTick
    """(a): the tick and every replayed forecaster's field there."""
    t_s: NDArray[np.float64]
    """(N,) anchor times, s."""
    center_now: NDArray[np.float64]
    """(N,) current observed center range (minimum over the center bearings), m."""
    center_forecast: NDArray[np.float64]
    """(N,) the log forecaster's center range at +0.5 s (NaN if it was not replayed), m."""
    center_later: NDArray[np.float64]
    """(N,) the later geometry's center range at +0.5 s, m."""
    bank: HeadingBank
    odom_t_s: NDArray[np.float64]
    """(M,) odometry times, s."""
    odom_vx: NDArray[np.float64]
    """(M,) measured body-forward speed, m/s."""
    by_hand: bool = False
    """Chosen with --tick rather than by the rule."""

    @property
    def order(self) -> tuple[float, bool, int, str]:
        """Sort key of the rule: largest score, then the lower seed, then the log path."""
        return (-self.score, self.seed is not None, self.seed or 0, self.log)


def center(field: NDArray[np.floating]) -> NDArray[np.float64]:
    """(..., J) fields -> (...,) minimum over the center bearings, metres."""
    return np.asarray(np.asarray(field)[..., C.CENTER].min(axis=-1), dtype=np.float64)


def choose(candidates: Sequence[Rollout], *, reference: str | None) -> Rollout | None:
    """The Figure 3 rollout by the module's rule (a by-hand one wins)."""
    hand = [r for r in candidates if r.by_hand]
    if hand:
        return min(hand, key=lambda r: r.order)
    fair = [r for r in candidates if not r.privileged]
    tiers = ([r for r in fair if r.method == reference and r.stratum == HIGH_DYNAMIC],
             [r for r in fair if r.method == reference],
             [r for r in fair if r.stratum == HIGH_DYNAMIC], fair)
    for tier in tiers:
        if tier:
            return min(tier, key=lambda r: r.order)
    return None


def keep_best(kept: dict[str, Rollout], rollout: Rollout) -> None:
    """Keep the best candidate per (method, high-dynamic or not, by hand or not), by the rule's
    order, whatever order the logs come in."""
    key = f"{rollout.method}|{rollout.stratum == HIGH_DYNAMIC}|{rollout.by_hand}"
    if key not in kept or rollout.order < kept[key].order:
        kept[key] = rollout


def tick_summary(r: Rollout) -> dict[str, float]:
    """The numbers the caption states at the tick (paper: center 5.27 m, +0.5 s prediction
    0.99 m and later geometry 0.91 m; +35 deg at 1.11 m/s)."""
    i = int(np.argmin(np.abs(r.t_s - r.tick.t_s)))
    d = int(np.argmin(np.abs(r.bank.t_s - r.tick.t_s)))
    cmd = r.bank.command[d]
    return {"t_s": float(r.tick.t_s), "center_now_m": float(r.center_now[i]),
            "center_forecast_m": float(r.center_forecast[i]),
            "center_later_m": float(r.center_later[i]),
            "chosen_deg": float(r.bank.headings_deg[r.bank.chosen[d]]),
            "speed_mps": float(math.hypot(cmd[0], cmd[1])),
            "flagged_headings": int(r.bank.proximity[d].sum()),
            "headings": len(r.bank.headings_deg)}


__all__ = ["HIGH_DYNAMIC", "HeadingBank", "HeatmapTick", "Rollout", "center", "choose",
           "heading_bank", "keep_best", "tick_summary"]
