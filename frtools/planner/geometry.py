"""Tables of the planner's geometry and of its per-config terms, computed once.

The candidate headings and their trigonometry, the corridor and radial-window tables over
headings x bearings, and small arrays that depend only on a few config values (rate limits, the
heading-change penalty from each previous heading, ...), cached per value so that a decision
does not rebuild them. Every cached array is read-only by convention: do not modify it.
Shapes: M = 11 headings, J = 90 bearings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.planner.config import PlannerConfig

# --- Values the paper fixes -----------------------------------------------------------------------
M = 11
HEADINGS_DEG = np.linspace(-C.FIELD_HALF_DEG, C.FIELD_HALF_DEG, M)
"""(11,) candidate translation headings, degrees, ascending (index 5 is straight ahead)."""
HEADINGS_RAD = np.deg2rad(HEADINGS_DEG)
FORWARD = M // 2
CORRIDOR_HALF_WIDTH = C.R_ROBOT + C.M_C
"""|b| <= r_robot + m_c (eq. corridor), metres."""


# --- Geometry tables ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Tables:
    cos: NDArray[np.float64]
    """(M, J) cos(phi_j - theta_m)."""
    forward: NDArray[np.bool_]
    """(M, J) cos > 0 (l > 0 for any positive range)."""
    max_range: NDArray[np.float64]
    """(M, J) largest range with |b| <= half-width (|b| = R |sin|); inf where sin = 0."""
    window: NDArray[np.bool_]
    """(M, J) bearings inside the radial window of each heading."""
    all_forward: bool
    """Every (heading, bearing) pair is forward (the field spans less than 180 degrees)."""


@lru_cache(maxsize=8)
def tables(window_half_deg: float) -> Tables:
    delta = C.BEARINGS_RAD[None, :] - HEADINGS_RAD[:, None]
    sin = np.abs(np.sin(delta))
    with np.errstate(divide="ignore"):
        max_range = np.where(sin > 1e-12, CORRIDOR_HALF_WIDTH / sin, np.inf)
    window = np.abs(C.BEARINGS_DEG[None, :] - HEADINGS_DEG[:, None]) <= window_half_deg
    forward = np.cos(delta) > 0.0
    return Tables(cos=np.cos(delta), forward=forward, max_range=max_range, window=window,
                   all_forward=bool(forward.all()))


@lru_cache(maxsize=8)
def window_index(window_half_deg: float) -> NDArray[np.intp] | None:
    """Start and end bearing of each heading's radial window, interleaved for
    np.minimum.reduceat (the last heading's end left off where it is the field's edge); None
    where a window is empty or not one run of bearings."""
    window = tables(window_half_deg).window
    bounds: list[int] = []
    for m in range(M):
        idx = np.flatnonzero(window[m])
        if idx.size == 0 or idx[-1] - idx[0] + 1 != idx.size:
            return None
        bounds += [int(idx[0]), int(idx[-1]) + 1]
    if bounds[-1] == C.J:
        bounds.pop()
    if any(b >= C.J for b in bounds):
        return None
    return np.array(bounds, dtype=np.intp)


@cache
def quartile_index(n: int) -> tuple[int, int, float]:
    """The two neighbours of the lower quartile's position in n sorted values and its fraction."""
    pos = 0.25 * (n - 1)
    lo = int(np.floor(pos))
    return lo, min(lo + 1, n - 1), pos - lo


@lru_cache(maxsize=16)
def rate_tables(ax_accel: float, ax_decel: float, ay: float, ayaw: float, wz_max: float,
                 vx_max: float, vy_max: float, vx_back: float = 0.0
                 ) -> tuple[NDArray[np.float64], ...]:
    """(3,) arrays of rate_limit per set of limits (read-only): the largest fall and rise over
    one tick, and the lower and upper command limits (forward speed down to -vx_back)."""
    return (np.array([ax_decel, ay, ayaw]) * C.DT, np.array([ax_accel, ay, ayaw]) * C.DT,
            np.array([-vx_back, -vy_max, -wz_max]), np.array([vx_max, vy_max, wz_max]))


SIN_FWD = np.sin(np.deg2rad(C.FIELD_HALF_DEG))
COS_H = np.cos(HEADINGS_RAD)
SIN_H = np.sin(HEADINGS_RAD)
UNIT_H = np.stack([COS_H, SIN_H], axis=-1)
"""(M, 2) unit vector of each heading."""
COS_H2 = COS_H**2
ABS_SIN_H = np.abs(SIN_H)
SIN_LEFT = np.maximum(SIN_H, 0.0)
SIN_RIGHT = np.maximum(-SIN_H, 0.0)
HALF_RAD = np.deg2rad(C.FIELD_HALF_DEG)


@cache
def nominal_speeds(vx_max: float, vy_max: float) -> NDArray[np.float64]:
    """(M,) the largest speed along each heading within the forward / lateral limits (m/s);
    cached per pair of limits (read-only: do not modify the array)."""
    lateral = np.where(np.abs(SIN_H) > 1e-9, vy_max / np.maximum(np.abs(SIN_H), 1e-9), np.inf)
    return np.minimum(vx_max / COS_H, lateral)


LEFT = C.BEARINGS_RAD > 0.0
RIGHT = C.BEARINGS_RAD < 0.0
LEFT_RUN = slice(int(np.flatnonzero(LEFT)[0]), int(np.flatnonzero(LEFT)[-1]) + 1)
RIGHT_RUN = slice(int(np.flatnonzero(RIGHT)[0]), int(np.flatnonzero(RIGHT)[-1]) + 1)
"""The bearings of each side as one run (the bearings ascend): a slice is cheaper than a mask."""
ROWS = np.arange(M)


@lru_cache(maxsize=64)
def turn_terms(heading: int, w_heading_change: float, w_switch: float
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(M,) the heading-change and switch penalties from the previous heading (read-only)."""
    turn = np.abs(HEADINGS_RAD - HEADINGS_RAD[heading])
    return w_heading_change * turn / HALF_RAD, w_switch * (turn > 0.0)


@lru_cache(maxsize=8)
def yield_term(w_yield: float) -> NDArray[np.float64]:
    """(M,) the bonus of turning aside when the forward heading predicts proximity."""
    bonus: NDArray[np.float64] = w_yield * ABS_SIN_H / SIN_FWD
    return bonus


@lru_cache(maxsize=8)
def speed_fractions(slow_fraction: float) -> NDArray[np.float64]:
    """(F,) the candidate speeds along a heading, as fractions of its bound (read-only)."""
    return np.array([1.0, slow_fraction, 0.0])


@lru_cache(maxsize=8)
def slide_targets(brake_yield_mps: float) -> NDArray[np.float64]:
    """(3, 2) the planar commands of a braking slide to the left, to the right, and of standing
    still (read-only)."""
    return np.array([[0.0, 1.0], [0.0, -1.0], [0.0, 0.0]]) * brake_yield_mps


def backoff_speed(config: PlannerConfig) -> float:
    """The backward speed of a braking robot (m/s): the config's, at least the robot's smallest
    walking speed; 0 where the config never backs away."""
    back = config.speed.backoff_mps
    return max(back, config.min_walk_mps) if back > 0.0 else 0.0


# --- Per-config tables of decide() ----------------------------------------------------------------
@dataclass(frozen=True)
class DecisionTables:
    """What one decision needs that depends only on its config, built once per config object.

    Scalars fold a term's weight and normaliser into one factor; (M,) arrays are read-only."""

    window_index: NDArray[np.intp] | None
    """window_index(window_half_deg) of the radial window."""
    nominal: NDArray[np.float64]
    """(M,) nominal_speeds of the command limits."""
    fractions: NDArray[np.float64]
    """(F,) speed_fractions(slow_fraction)."""
    turn: NDArray[np.float64]
    """(M, M) heading-change plus switch penalty of each heading (column) from each previous
    heading (row)."""
    yield_bonus: NDArray[np.float64]
    """(M,) yield_term(w_yield)."""
    risk_cos: NDArray[np.float64]
    """(M,) w_risk cos(heading)^2: the risk penalty per unit of risk."""
    side_left: NDArray[np.float64]
    """(M,) w_side sin+(heading) / sin(45 deg): the penalty per unit of left-side pressure."""
    side_right: NDArray[np.float64]
    """(M,) the same per unit of right-side pressure."""
    clearance_scale: float
    """w_clearance / clearance_cap_m."""
    goal_scale: float
    """w_goal / (vx_max progress_horizon_s)."""
    command_scale: float
    """w_command_change / vx_max."""
    side_keep: float
    """exp(-DT / side_memory_s): one tick's decay of the side pressure."""
    risk_keep: float
    """exp(-DT / risk_memory_s): one tick's decay of the held risk level."""


def _decision_tables(config: PlannerConfig) -> DecisionTables:
    u = config.utility
    vx_max, vy_max = config.command_limits
    change, switch = (np.stack(t) for t in zip(*(turn_terms(h, u.w_heading_change, u.w_switch)
                                                  for h in range(M)), strict=True))
    tables_ = DecisionTables(
        window_index=window_index(config.speed.window_half_deg),
        nominal=nominal_speeds(vx_max, vy_max),
        fractions=speed_fractions(config.yielding.slow_fraction),
        turn=change + switch, yield_bonus=yield_term(u.w_yield), risk_cos=u.w_risk * COS_H2,
        side_left=u.w_side * SIN_LEFT / SIN_FWD, side_right=u.w_side * SIN_RIGHT / SIN_FWD,
        clearance_scale=u.w_clearance / u.clearance_cap_m,
        goal_scale=u.w_goal / (vx_max * u.progress_horizon_s),
        command_scale=u.w_command_change / vx_max,
        side_keep=math.exp(-C.DT / u.side_memory_s),
        risk_keep=math.exp(-C.DT / config.speed.risk_memory_s))
    for value in vars(tables_).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return tables_


_BY_CONFIG: dict[int, tuple[PlannerConfig, DecisionTables]] = {}


def decision_tables(config: PlannerConfig) -> DecisionTables:
    """The DecisionTables of a config, cached by the config object's identity: hashing a frozen
    config's sixty fields would cost more than a decision's smaller steps."""
    hit = _BY_CONFIG.get(id(config))
    if hit is None or hit[0] is not config:
        if len(_BY_CONFIG) >= 64:
            _BY_CONFIG.clear()
        hit = (config, _decision_tables(config))
        _BY_CONFIG[id(config)] = hit
    return hit[1]
