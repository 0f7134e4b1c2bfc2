"""How a planner run decided, from its logged `/frtools/planner` decisions.

Per episode (docs/format.md, section 8): heading switches (ticks whose chosen heading index differs
from the previous logged decision's), braking toggles (changes of the logged `braking` state),
risk-profile toggles (changes of the logged risk-profile state, where the decision message
carries one) and the share of decisions that brake. A log without planner decisions (goal_seek,
robot logs) has none of these: they are missing, not zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from frtools.logs import topics
from frtools.logs.reader import LogContents, decode

DECISION_TYPE = "frtools_msgs/msg/PlannerDecision"
RISK_PROFILE_FIELD = "slow_profile"
"""The decision message's boolean "the risk-dependent speed profile is active" field; logs whose
message has no such field report no risk-profile toggles."""


@dataclass(frozen=True)
class DecisionTrace:
    """One log's planner decisions in time order."""

    t_ns: NDArray[np.int64]
    """(N,) log time of each decision."""
    chosen: NDArray[np.int64]
    """(N,) chosen heading index."""
    braking: NDArray[np.bool_]
    """(N,) the decision braked."""
    command: NDArray[np.float64]
    """(N, 3) vx, vy, wz issued."""
    risk_profile: NDArray[np.bool_] | None
    """(N,) the risk-dependent speed profile was active; None if the message has no such field."""

    def __len__(self) -> int:
        return len(self.t_ns)


def decision_trace(contents: LogContents) -> DecisionTrace | None:
    """The /frtools/planner decisions of a log read with that topic (None if it has none)."""
    payloads = contents.messages.get(topics.PLANNER, [])
    if not payloads:
        return None
    n = len(payloads)
    t = np.empty(n, dtype=np.int64)
    chosen = np.empty(n, dtype=np.int64)
    braking = np.empty(n, dtype=bool)
    command = np.empty((n, 3))
    profile: NDArray[np.bool_] | None = None
    for i, (t_ns, data) in enumerate(payloads):
        msg = decode(data, DECISION_TYPE)
        t[i], chosen[i], braking[i] = t_ns, msg.chosen, msg.braking
        command[i] = (msg.vx, msg.vy, msg.wz)
        flag = getattr(msg, RISK_PROFILE_FIELD, None)
        if flag is not None:
            if profile is None:
                profile = np.zeros(n, dtype=bool)
            profile[i] = bool(flag)
    order = np.argsort(t, kind="stable")  # payloads may come in file order
    return DecisionTrace(t_ns=t[order], chosen=chosen[order], braking=braking[order],
                         command=command[order],
                         risk_profile=None if profile is None else profile[order])


def _changes(values: NDArray[np.generic]) -> float:
    return float(np.count_nonzero(values[1:] != values[:-1])) if len(values) else 0.0


@dataclass(frozen=True)
class Behaviour:
    """The decision-behaviour counts of one episode (NaN where unknown)."""

    heading_switches: float
    braking_toggles: float
    profile_toggles: float
    braking_share: float
    """Share of the episode's decisions that braked, in [0, 1]."""


UNKNOWN = Behaviour(heading_switches=float("nan"), braking_toggles=float("nan"),
                    profile_toggles=float("nan"), braking_share=float("nan"))
"""The counts of an episode without planner decisions."""


def behaviour(trace: DecisionTrace | None) -> Behaviour:
    """The counts over one episode's decisions (UNKNOWN without any)."""
    if trace is None or len(trace) == 0:
        return UNKNOWN
    profile = trace.risk_profile
    return Behaviour(
        heading_switches=_changes(trace.chosen), braking_toggles=_changes(trace.braking),
        profile_toggles=float("nan") if profile is None else _changes(profile),
        braking_share=float(trace.braking.mean()))


__all__ = ["RISK_PROFILE_FIELD", "UNKNOWN", "Behaviour", "DecisionTrace", "behaviour",
           "decision_trace"]
