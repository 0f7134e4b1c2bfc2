"""Planner replay: the planner's decision at every logged tick under each forecaster, and how early
it flags predicted proximity before the logged geometry comes within the proximity rule.

At each anchor tick the PLANNER's pure `decide` gets the logged current field, the forecaster's
forecast and risk, and the goal in the logged body frame; its state (previous command and
heading) chains through consecutive ticks and restarts after a gap. The *flag* is predicted
proximity on the forward heading; the *actual* event is the same rule on the logged geometry at
that tick (corridor clearance of the forward heading at or below PROXIMITY_CLEARANCE). Lead
times and false alarms follow frtools.evaluate.lead_time.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.evaluate.forecast_replay import Anchors, risk_threshold_of
from frtools.evaluate.lead_time import EMPTY, MAX_LEAD_S, LeadTimes, lead_times
from frtools.planner.config import PlannerConfig
from frtools.planner.forecasters import Forecaster

GOAL_AHEAD_M = 10.0
"""A log without a goal (robot logs) is replayed with a goal this far ahead of each pose."""


@dataclass(frozen=True)
class TickDecisions:
    """The replayed decisions of one forecaster over one log's anchors."""

    flag: NDArray[np.bool_]
    """(B,) predicted proximity on the forward heading."""
    actual: NDArray[np.bool_]
    """(B,) the proximity rule on the logged geometry at the tick."""
    chosen: NDArray[np.int64]
    """(B,) chosen heading index."""
    braking: NDArray[np.bool_]
    command: NDArray[np.float64]
    """(B, 3) vx, vy, wz issued."""
    used_forecast: NDArray[np.bool_]
    switched: NDArray[np.bool_]
    """(B,) the chosen heading differs from the previous one the tick started from."""
    agreement: float | None = None
    """Fraction of ticks whose replayed heading equals the logged one (the log's own
    forecaster only; None otherwise)."""


def segments(t_ns: NDArray[np.int64]) -> list[slice]:
    """Runs of consecutive 20 Hz ticks (a gap larger than 1.5 DT starts a new run)."""
    if len(t_ns) == 0:
        return []
    cuts = np.flatnonzero(np.diff(t_ns) > 1.5 * C.DT_NS) + 1
    bounds = [0, *cuts.tolist(), len(t_ns)]
    return [slice(a, b) for a, b in itertools.pairwise(bounds)]


def actual_proximity(geometry: NDArray[np.floating]) -> NDArray[np.bool_]:
    """(B, J) logged fields -> (B,) forward-heading corridor clearance <= PROXIMITY_CLEARANCE."""
    from frtools.planner.planner import FORWARD, corridor_clearance

    clearance = corridor_clearance(geometry)[:, FORWARD]
    return np.asarray(clearance <= C.PROXIMITY_CLEARANCE, dtype=bool)


def _goals_body(anchors: Anchors, goal: tuple[float, float] | None) -> NDArray[np.float64]:
    from frtools.planner.planner import goal_in_body

    if goal is None:
        return np.tile([GOAL_AHEAD_M, 0.0], (len(anchors), 1))
    return np.stack([goal_in_body(p, goal) for p in anchors.pose]) if len(anchors) else \
        np.zeros((0, 2))


def replay_decisions(anchors: Anchors, ranges: NDArray[np.float32], risk: NDArray[np.float32],
                     *, risk_threshold: float, goal: tuple[float, float] | None,
                     forecaster_name: str | None = None,
                     planner_config: PlannerConfig | None = None) -> TickDecisions:
    """Run the planner at every anchor of one log with one forecaster's (ranges, risk).

    Where the log recorded planner decisions, each tick starts from the logged previous command
    and heading; `forecaster_name` equal to the log's own forecaster also measures how often the
    replayed heading reproduces the logged one. planner_config: the planner's values
    (default: pipelines/planner.toml), within the log's robot limits.
    """
    from frtools.planner.config import default_config
    from frtools.planner.memory import FieldMemory
    from frtools.planner.planner import FORWARD, PlannerState, decide

    config = (planner_config or default_config()).for_robot(anchors.command_limits,
                                                            min_walk_mps=anchors.min_walk_mps)
    n = len(anchors)
    flag = np.zeros(n, dtype=bool)
    chosen = np.zeros(n, dtype=np.int64)
    braking = np.zeros(n, dtype=bool)
    used = np.zeros(n, dtype=bool)
    switched = np.zeros(n, dtype=bool)
    command = np.zeros((n, 3))
    goals = _goals_body(anchors, goal)
    logged = anchors.logged
    for run in segments(anchors.t_ns):
        state = PlannerState()
        memory = FieldMemory.of(config)  # rebuilt from the run's own ticks, as it was recorded
        for i in range(run.start, run.stop):
            if logged is not None and logged.prev_chosen[i] >= 0:
                # Open loop: the robot's state is what it logged (its previous command and
                # heading); the planner's memories (side pressure, held risk and its speed
                # profile, a braking slide) chain through the replay.
                state = replace(state, command=logged.prev_command[i],
                                heading=int(logged.prev_chosen[i]))
            remembered = None
            if memory is not None:
                memory.update(anchors.current[i], anchors.pose[i], float(anchors.t_s[i]))
                remembered = memory.recall()
            d = decide(current=anchors.current[i], forecast=ranges[i], risk=float(risk[i]),
                       risk_threshold=risk_threshold, goal_body=goals[i], state=state,
                       config=config, history=anchors.history[i],
                       history_poses=anchors.history_poses[i], remembered=remembered)
            flag[i] = d.proximity[FORWARD]
            chosen[i], braking[i], used[i] = d.chosen, d.braking, d.used_forecast
            command[i] = d.command
            switched[i] = run.start < i and d.chosen != state.heading
            state = d.next_state()
    agreement = None
    if logged is not None and anchors.log_forecaster == forecaster_name:
        has = logged.chosen >= 0
        agreement = float((logged.chosen[has] == chosen[has]).mean()) if has.any() else None
    return TickDecisions(flag=flag, actual=actual_proximity(anchors.geometry_now),
                         chosen=chosen, braking=braking, command=command, used_forecast=used,
                         switched=switched, agreement=agreement)


def log_lead_times(anchors: Anchors, decisions: TickDecisions, *,
                   max_lead_s: float = MAX_LEAD_S) -> LeadTimes:
    """Lead times of one log's replayed flags, per run of consecutive ticks, pooled."""
    out = EMPTY
    for run in segments(anchors.t_ns):
        out = out.merged(lead_times(decisions.flag[run], decisions.actual[run],
                                    max_lead_s=max_lead_s))
    return out


@dataclass
class PlannerReplay:
    """Planner-replay statistics per forecaster (pooled over logs and per stratum)."""

    lead: dict[str, dict[str, LeadTimes]] = field(default_factory=dict)
    """forecaster -> group ('all' or a stratum) -> pooled lead times."""
    ticks: dict[str, int] = field(default_factory=dict)
    flagged: dict[str, int] = field(default_factory=dict)
    braking: dict[str, int] = field(default_factory=dict)
    switched: dict[str, int] = field(default_factory=dict)
    vx_sum: dict[str, float] = field(default_factory=dict)
    privileged: dict[str, bool] = field(default_factory=dict)
    agree: dict[str, float] = field(default_factory=dict)
    agree_ticks: dict[str, int] = field(default_factory=dict)

    def add(self, forecaster: Forecaster, anchors: Anchors, ranges: NDArray[np.float32],
            risk: NDArray[np.float32], *, goal: tuple[float, float] | None) -> TickDecisions:
        """Replay one log under one forecaster and pool its statistics."""
        name = forecaster.name
        dec = replay_decisions(anchors, ranges, risk, risk_threshold=risk_threshold_of(forecaster),
                               goal=goal, forecaster_name=name)
        lt = log_lead_times(anchors, dec)
        groups = self.lead.setdefault(name, {})
        for group in ("all", anchors.stratum):
            groups[group] = groups.get(group, EMPTY).merged(lt)
        self.ticks[name] = self.ticks.get(name, 0) + len(anchors)
        self.flagged[name] = self.flagged.get(name, 0) + int(dec.flag.sum())
        self.braking[name] = self.braking.get(name, 0) + int(dec.braking.sum())
        self.switched[name] = self.switched.get(name, 0) + int(dec.switched.sum())
        self.vx_sum[name] = self.vx_sum.get(name, 0.0) + float(dec.command[:, 0].sum())
        self.privileged[name] = bool(getattr(forecaster, "privileged", False))
        if dec.agreement is not None:
            n_agree = dec.agreement * len(anchors)
            self.agree[name] = self.agree.get(name, 0.0) + n_agree
            self.agree_ticks[name] = self.agree_ticks.get(name, 0) + len(anchors)
        return dec

    def merge(self, other: PlannerReplay) -> None:
        """Pool another replay's statistics into this one."""
        for name, groups in other.lead.items():
            mine = self.lead.setdefault(name, {})
            for group, lt in groups.items():
                mine[group] = mine.get(group, EMPTY).merged(lt)
        for table in ("ticks", "flagged", "braking", "switched", "vx_sum", "agree",
                      "agree_ticks"):
            mine_t, theirs = getattr(self, table), getattr(other, table)
            for name, value in theirs.items():
                mine_t[name] = mine_t.get(name, 0) + value
        self.privileged.update(other.privileged)

    def summary(self) -> dict[str, dict[str, dict[str, float]]]:
        """forecaster -> group -> numbers (lead time mean/median s, events, false alarms/min)."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        for name, groups in self.lead.items():
            ticks = max(self.ticks.get(name, 0), 1)
            out[name] = {}
            for group, lt in groups.items():
                row = {"events": float(lt.events), "detected": float(lt.detected),
                       "mean_lead_s": lt.mean_lead_s, "median_lead_s": lt.median_lead_s,
                       "false_alarms": float(lt.false_alarms),
                       "false_alarms_per_min": lt.false_alarms_per_min,
                       "replayed_s": lt.duration_s}
                if group == "all":
                    row |= {"ticks": float(self.ticks[name]),
                            "flag_rate": self.flagged[name] / ticks,
                            "braking_rate": self.braking[name] / ticks,
                            "heading_switch_rate": self.switched.get(name, 0) / ticks,
                            "mean_command_vx_mps": self.vx_sum[name] / ticks,
                            "logged_heading_agreement": (
                                self.agree[name] / self.agree_ticks[name]
                                if self.agree_ticks.get(name) else float("nan"))}
                out[name][group] = row
        return out
