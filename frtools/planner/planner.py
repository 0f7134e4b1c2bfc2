"""The local planner of the paper ("Querying Future Sensor Space for Control").

`decide` is a pure function of one tick's inputs (current field, forecast, risk, goal in the body
frame, previous command): the closed-loop controller calls it at 20 Hz and replay-eval can call
it again on logged ticks. Everything is vectorised over headings x steps x bearings.

Shapes: M = 11 headings, K = 10 forecast steps, J = 90 bearings. Ranges in metres from the robot
root, bearings and headings in the current body frame (REP-103: x forward, y left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.planner.config import PlannerConfig, default_config
from frtools.planner.geometry import CORRIDOR_HALF_WIDTH as CORRIDOR_HALF_WIDTH
from frtools.planner.geometry import COS_H2 as _COS_H2
from frtools.planner.geometry import FORWARD as FORWARD
from frtools.planner.geometry import HALF_RAD as _HALF_RAD
from frtools.planner.geometry import HEADINGS_DEG as HEADINGS_DEG
from frtools.planner.geometry import HEADINGS_RAD as HEADINGS_RAD
from frtools.planner.geometry import LEFT_RUN as _LEFT_RUN
from frtools.planner.geometry import RIGHT_RUN as _RIGHT_RUN
from frtools.planner.geometry import ROWS as _ROWS
from frtools.planner.geometry import SIN_FWD as _SIN_FWD
from frtools.planner.geometry import SIN_LEFT as _SIN_LEFT
from frtools.planner.geometry import SIN_RIGHT as _SIN_RIGHT
from frtools.planner.geometry import UNIT_H as _UNIT_H
from frtools.planner.geometry import M as M
from frtools.planner.geometry import nominal_speeds as nominal_speeds
from frtools.planner.geometry import quartile_index as _quartile_index
from frtools.planner.geometry import rate_tables as _rate_tables
from frtools.planner.geometry import slide_targets as _slide_targets
from frtools.planner.geometry import speed_fractions as _fractions
from frtools.planner.geometry import tables as _tables
from frtools.planner.geometry import turn_terms as _turn_terms
from frtools.planner.geometry import window_index as _window_index
from frtools.planner.geometry import yield_term as _yield_term
from frtools.planner.motion import conflict_time, rollout
from frtools.planner.validity import FieldSource, disagreement, select_field

# --- Values the paper fixes -----------------------------------------------------------------------
EARLY_STEPS = 3
EARLY_HITS = 2
"""Predicted proximity: clearance <= PROXIMITY_CLEARANCE in >= 2 of the first 3 steps."""
O_RANGE_SCALE_M = 0.75
O_TIME_SCALE_S = 0.35
"""Scales of the discounted proximity term O_m."""
TREND_STEPS = 3
"""Clearance trend: mean c over the last 3 steps minus the first 3, over R_MAX."""

ALPHA = np.exp(-C.FUTURE_STEPS * C.DT / O_TIME_SCALE_S)
ALPHA = ALPHA / ALPHA.sum()
"""(K,) alpha_k of O_m, normalised to sum 1."""



# --- The paper's equations ------------------------------------------------------------------------
def safe_speed(c_m: ArrayLike) -> NDArray[np.float64]:
    """eq. safe-speed: v = -a_b t_r + sqrt((a_b t_r)^2 + 2 a_b d), d = max(c - r_robot - m_c, 0).

    c_m: any shape, radial range from the robot root (m). Returns m/s, same shape.
    """
    d = np.maximum(np.asarray(c_m, dtype=np.float64) - C.R_ROBOT - C.M_C, 0.0)
    abt = C.A_B * C.T_R
    return -abt + np.sqrt(abt * abt + 2.0 * C.A_B * d)


def corridor_clearance(fields_m: ArrayLike) -> NDArray[np.float64]:
    """eq. corridor: per heading, the minimum l over samples with l > 0 and |b| <= r_robot + m_c.

    fields_m: (..., J) range fields. Returns (..., M); an empty corridor gives R_MAX.
    """
    f = np.asarray(fields_m, dtype=np.float64)[..., None, :]
    t = _tables(0.0)
    inside = f <= t.max_range if t.all_forward else t.forward & (f <= t.max_range)
    # the mask goes to the reduction instead of a np.where copy: the same minimum, one pass less
    clearance: NDArray[np.float64] = np.minimum.reduce(f * t.cos, axis=-1, where=inside,
                                                       initial=C.R_MAX)
    return clearance



def window_minimum(fields_m: ArrayLike, *, window_half_deg: float) -> NDArray[np.float64]:
    """c: the minimum range in the radial window around each heading. (..., J) -> (..., M)."""
    f = np.asarray(fields_m, dtype=np.float64)
    index = _window_index(window_half_deg)
    if index is not None:
        # reduced along the first axis of a contiguous (J, ...) copy: one vector op per index
        rows = np.ascontiguousarray(np.moveaxis(f, -1, 0))
        runs: NDArray[np.float64] = np.moveaxis(np.minimum.reduceat(rows, index, axis=0)[::2],
                                                0, -1)
        return runs
    t = _tables(window_half_deg)
    minimum: NDArray[np.float64] = np.where(t.window, f[..., None, :], np.inf).min(axis=-1)
    return minimum


def predicted_proximity(clearance_m: ArrayLike) -> NDArray[np.bool_]:
    """Clearance <= 0.58 m in at least 2 of the first 3 steps. (..., K) -> (...) bool."""
    early = np.asarray(clearance_m)[..., :EARLY_STEPS]
    hits = (early <= C.PROXIMITY_CLEARANCE).sum(axis=-1)
    proximity: NDArray[np.bool_] = hits >= EARLY_HITS
    return proximity


def lower_quartile(values: ArrayLike) -> NDArray[np.float64]:
    """The 25th percentile over the last axis (linear interpolation, as numpy's default)."""
    v = np.sort(np.asarray(values, dtype=np.float64), axis=-1)
    lo, hi, frac = _quartile_index(v.shape[-1])
    quartile: NDArray[np.float64] = v[..., lo] + frac * (v[..., hi] - v[..., lo])
    return quartile



def discounted_proximity(c_m: ArrayLike) -> NDArray[np.float64]:
    """O_m = sum_k alpha_k exp(-c_mk / 0.75). c_m: (..., K) -> (...)."""
    near = np.exp(-np.asarray(c_m, dtype=np.float64) / O_RANGE_SCALE_M)
    weighted: NDArray[np.float64] = near @ ALPHA
    return weighted


def clearance_trend(c_m: ArrayLike) -> NDArray[np.float64]:
    """(mean c over the last 3 steps - mean over the first 3) / R_MAX. (..., K) -> (...)."""
    c = np.asarray(c_m, dtype=np.float64)
    # sum / count is what np.mean computes, without its dispatch
    late = c[..., -TREND_STEPS:].sum(axis=-1) / TREND_STEPS
    early = c[..., :TREND_STEPS].sum(axis=-1) / TREND_STEPS
    trend: NDArray[np.float64] = (late - early) / C.R_MAX
    return trend


def rate_limit(target: ArrayLike, previous: ArrayLike, *,
               config: PlannerConfig) -> NDArray[np.float64]:
    """Limit the change from the previous command over one tick (DT), then clip to the limits.

    target, previous: (3,) vx, vy (m/s), wz (rad/s). Forward speed is kept in [0, VX_MAX]:
    every candidate heading points forward.
    """
    tgt = np.asarray(target, dtype=np.float64)
    prev = np.asarray(previous, dtype=np.float64)
    rl = config.rate_limits
    down, up, lo_lim, hi_lim = _rate_tables(rl.ax_accel, rl.ax_decel, rl.ay, rl.ayaw,
                                            config.yaw.wz_max_rps, *config.command_limits)
    out = np.minimum(np.maximum(tgt, prev - down), prev + up)  # np.clip's dispatch costs more
    limited: NDArray[np.float64] = np.minimum(np.maximum(out, lo_lim), hi_lim)
    return limited



def goal_in_body(pose: ArrayLike, goal: ArrayLike) -> NDArray[np.float64]:
    """The planar goal in the body frame of pose (x, y, yaw). Returns (2,) metres."""
    x, y, yaw = np.asarray(pose, dtype=np.float64)
    dx, dy = np.asarray(goal, dtype=np.float64) - (x, y)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([c * dx + s * dy, -s * dx + c * dy])


def analytic_risk(fields_m: ArrayLike, *, config: PlannerConfig) -> NDArray[np.float32]:
    """Risk of a range field: sigmoid((ENCOUNTER_RANGE - min range) / scale).

    fields_m: (B, ..., J) -> (B,) float32 in [0, 1]; 0.5 when the minimum is the encounter range.
    The rule of persistence, kalman and oracle alike.
    """
    f = np.asarray(fields_m, dtype=np.float64)
    low = f.reshape(f.shape[0], -1).min(axis=1)
    z = (C.ENCOUNTER_RANGE - low) / config.risk.analytic_scale_m
    risk: NDArray[np.float32] = (1.0 / (1.0 + np.exp(-z))).astype(np.float32)
    return risk


# --- One decision ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlannerState:
    """What the planner carries from one tick to the next."""

    command: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    """(3,) the previous issued command vx, vy, wz."""
    heading: int = FORWARD
    """Index of the previously chosen heading."""
    side_pressure: tuple[float, float] = (0.0, 0.0)
    """(left, right) obstacle-side pressure, decaying after an obstacle leaves the field."""
    risk_level: float = 0.0
    """Held risk: the risk score, or the previous level decayed by risk_memory_s if higher."""
    slow_profile: bool = False
    """The risk speed profile is on (hysteresis: on at the threshold, off well below it)."""
    slide: float = 0.0
    """+1 / -1: the side of the last tick's braking slide; 0 when it was not braking."""


@dataclass(frozen=True)
class Decision:
    """One planner decision; `record_fields()` gives messages.planner_decision's kwargs."""

    clearance_m: NDArray[np.float64]
    """(M, K) corridor clearance (step 1 includes current geometry)."""
    window_min_m: NDArray[np.float64]
    """(M, K) c_mk, radial window minimum (step 1 includes current geometry)."""
    speed_bound_mps: NDArray[np.float64]
    """(M,) speed chosen along each heading (after every bound and the conflict test)."""
    utility: NDArray[np.float64]
    """(M,) candidate utility (the best speed along each heading)."""
    proximity: NDArray[np.bool_]
    """(M,) predicted proximity."""
    current_proximity: bool
    chosen: int
    braking: bool
    realigning: bool
    command: NDArray[np.float64]
    """(3,) vx, vy, wz issued, after component and rate limits."""
    field_source: FieldSource = FieldSource.FORECAST
    """Which field was planned on and why (forecast, persistence_far, persistence_invalid)."""
    disagreement_m: float = float("nan")
    """The learned forecast's disagreement with the auxiliary filter; NaN when not checked."""
    conflict: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(M, dtype=bool))
    """(M,) the chosen speed along each heading meets a forecast obstacle within the horizon."""
    side_pressure: tuple[float, float] = (0.0, 0.0)
    """(left, right) obstacle-side pressure carried to the next tick."""
    risk_level: float = 0.0
    slow_profile: bool = False
    slide: float = 0.0
    """+1 / -1: the side of a braking slide; 0 when not braking."""

    @property
    def used_forecast(self) -> bool:
        """The forecaster's field was planned on (not persistence)."""
        return self.field_source is FieldSource.FORECAST

    def record_fields(self) -> dict[str, Any]:
        """Keyword arguments of frtools.logs.messages.planner_decision (without t_ns)."""
        return dict(
            headings_rad=HEADINGS_RAD, clearance_m=self.clearance_m,
            speed_bound_mps=self.speed_bound_mps, utility=self.utility,
            proximity=self.proximity, current_proximity=self.current_proximity,
            chosen=self.chosen, braking=self.braking, realigning=self.realigning,
            vx=float(self.command[0]), vy=float(self.command[1]), wz=float(self.command[2]),
            field_source=self.field_source.value, disagreement_m=self.disagreement_m,
            conflict=self.conflict, risk_level=self.risk_level, slow_profile=self.slow_profile,
        )

    def next_state(self) -> PlannerState:
        """The state to pass to the next tick's decide()."""
        return PlannerState(command=self.command, heading=self.chosen,
                            side_pressure=self.side_pressure, risk_level=self.risk_level,
                            slow_profile=self.slow_profile, slide=self.slide)


SIDE_TIE_M = 0.25
"""Free corridor lengths toward the two sides closer than this count as equal when choosing a
braking slide."""
BLOCK_DEPTH_M = 0.3
"""The returns that block a corridor: those within this of its nearest one, along it."""



def speed_profile(risk: float, risk_threshold: float, state: PlannerState, *,
                  config: PlannerConfig) -> tuple[float, bool]:
    """The risk-dependent speed profile with hysteresis: (held risk level, profile on).

    The level is the risk, or the previous level decayed with risk_memory_s if that is higher;
    the profile turns on when the risk reaches its threshold and off only when the held level
    has fallen below release_fraction x threshold, so a score flickering around the threshold
    keeps it on instead of releasing the speed cap at every dip."""
    s = config.speed
    level = max(float(risk), state.risk_level * math.exp(-C.DT / s.risk_memory_s))
    if risk >= risk_threshold:
        return level, True
    return level, state.slow_profile and level >= s.risk_release_fraction * risk_threshold


def decide(*, current: ArrayLike, forecast: ArrayLike, risk: float, risk_threshold: float,
           goal_body: ArrayLike, state: PlannerState | None = None,
           config: PlannerConfig | None = None, perturbation: ArrayLike | None = None,
           speed_relax: float = 1.0, reference: ArrayLike | None = None) -> Decision:
    """One planner decision from one tick's inputs (pure).

    current: (J,) observed field; forecast: (K, J) the forecaster's field, step 1 first;
    risk in [0, 1] with the forecaster's activation threshold; goal_body: (2,) goal in the body
    frame (m); state: the previous tick's (zero command at the start); perturbation: (3,) offset
    added to the target command before limits (data collection only); speed_relax scales the
    safe-speed bound (data collection only, 1 otherwise); reference: (K, J) the auxiliary
    filter's field to check a learned forecast against (None: not checked).
    When min(current) >= 5 m, or the forecast fails the check, the current field is planned on
    (persistence) with its analytic risk.
    """
    cfg = config or default_config()
    st = state or PlannerState()
    cur = np.asarray(current, dtype=np.float64)
    win_half = cfg.speed.window_half_deg

    # --- which field: forecast, or persistence beyond the gate / where the check fails --------
    gap = float("nan")
    if reference is not None and cur.min() < C.LEARNED_RANGE_GATE:
        fc_c = window_minimum(forecast, window_half_deg=win_half)
        ref_c = window_minimum(reference, window_half_deg=win_half)
        gap = disagreement(fc_c, ref_c, cap_m=cfg.validity.cap_m)
    source, plan = select_field(cur, forecast, valid=not gap > cfg.validity.disagreement_m)
    if source is not FieldSource.FORECAST:
        risk = float(analytic_risk(cur[None], config=cfg)[0])
        risk_threshold = cfg.risk.analytic_threshold
    fields_m = np.concatenate([cur[None], plan], axis=0)  # (K + 1, J): current, then steps

    # --- corridor clearance and radial window minimum, (M, K) ---------------------------------
    corr = corridor_clearance(fields_m).T
    index = _window_index(win_half)
    if index is not None:  # window_minimum(fields_m).T, reduced along a contiguous (J, K + 1)
        win = np.minimum.reduceat(np.ascontiguousarray(fields_m.T), index, axis=0)[::2]
    else:
        win = window_minimum(fields_m, window_half_deg=win_half).T
    clearance = corr[:, 1:].copy()
    clearance[:, 0] = np.minimum(clearance[:, 0], corr[:, 0])
    c = win[:, 1:].copy()
    c[:, 0] = np.minimum(c[:, 0], win[:, 0])
    proximity = predicted_proximity(clearance)

    # --- speed per heading ---------------------------------------------------------------------
    goal = np.asarray(goal_body, dtype=np.float64)
    goal_dist = float(np.hypot(goal[0], goal[1]))
    goal_bearing = float(np.arctan2(goal[1], goal[0]))
    realigning = abs(goal_bearing) > _HALF_RAD
    level, slow = speed_profile(risk, risk_threshold, st, config=cfg)
    risk_active = risk >= risk_threshold
    speed = lower_quartile(safe_speed(c)) * speed_relax
    vx_max = cfg.command_limits[0]
    cap = min(vx_max, cfg.speed.goal_speed_gain * goal_dist)
    if slow:
        cap = min(cap, vx_max * (1.0 - cfg.speed.risk_speed_slowdown * level))
    if realigning:
        cap = min(cap, cfg.speed.realign_speed_mps)
    speed = np.minimum(np.minimum(speed, nominal_speeds(*cfg.command_limits)), cap)
    speed = np.where(proximity, speed * cfg.speed.proximity_speed_factor, speed)

    # --- utility of each heading (terms that do not depend on the speed along it) -------------
    u = cfg.utility
    bearing_in_field = min(max(goal_bearing, float(HEADINGS_RAD[0])), float(HEADINGS_RAD[-1]))
    lq_clearance = lower_quartile(clearance)
    base = u.w_clearance * np.minimum(lq_clearance, u.clearance_cap_m) / u.clearance_cap_m
    if risk_active:
        base -= u.w_risk * risk * _COS_H2
    near = np.exp(-cur / u.side_scale_m)
    keep = np.exp(-C.DT / u.side_memory_s)
    left = max(float(near[_LEFT_RUN].max()), keep * st.side_pressure[0])
    right = max(float(near[_RIGHT_RUN].max()), keep * st.side_pressure[1])
    base -= u.w_side * (left * _SIN_LEFT + right * _SIN_RIGHT) / _SIN_FWD
    base -= u.w_proximity_term * discounted_proximity(c)
    base += u.w_trend * clearance_trend(c)
    base -= u.w_proximity_flag * proximity
    # seek the gap before the wall: a heading whose corridor stays free over the horizon as far
    # as the clearance cap (or the goal) is worth a bonus over one that a wall closes earlier,
    # so the robot turns toward a staggered gate's opening while there is room to reach it
    need = min(u.open_range_m, max(goal_dist - C.R_ROBOT, 0.0))
    base += u.w_open * (clearance.min(axis=1) >= need)
    if proximity[FORWARD]:
        base += _yield_term(u.w_yield)
    heading_change, switch = _turn_terms(st.heading, u.w_heading_change, u.w_switch)
    base -= heading_change
    base -= switch

    # --- candidates: each heading at full, reduced and zero speed, tested for conflicts -------
    y = cfg.yielding
    fractions = _fractions(y.slow_fraction)
    v_mf = speed[:, None] * fractions[None, :]  # (M, F)
    vel = v_mf[..., None] * _UNIT_H[:, None, :]  # (M, F, 2)
    horizon = C.K * C.DT
    # a braking slide is possible only where some heading's current corridor is that short; its
    # two slides are then rolled out with the candidates (a candidate's conflict time does not
    # depend on the other motions tested with it)
    brake_yield = cfg.speed.brake_yield_mps
    may_brake = not realigning and float(corr[:, 0].min()) <= cfg.speed.current_proximity_m
    # no candidate's velocity exceeds |previous| + |target| (each component moves between the
    # two), which bounds how far any rollout gets
    top = max(float(speed.max()), brake_yield) if may_brake else float(speed.max())
    reach_m = (top + float(np.hypot(*st.command[:2]))) * horizon + y.conflict_radius_m
    slide_t = (np.inf, np.inf, np.inf)
    if float(plan.min()) > reach_m:
        t_conflict = np.full((M, fractions.size), np.inf)  # nothing the robot can reach
    else:
        # stopping is one motion whatever the heading: rolled out once, after the candidates
        parts = [vel[:, :2].reshape(-1, 2), np.zeros((1, 2))]
        if may_brake:
            parts.append(_slide_targets(brake_yield)[:2])
        t_all = conflict_time(rollout(np.concatenate(parts, axis=0), st.command, config=cfg),
                              plan, radius_m=y.conflict_radius_m)
        n_mf = 2 * M
        t_conflict = np.concatenate([t_all[:n_mf].reshape(M, 2), np.full((M, 1), t_all[n_mf])],
                                    axis=1)
        if may_brake:  # left, right, standing still
            slide_t = (float(t_all[n_mf + 1]), float(t_all[n_mf + 2]), float(t_all[n_mf]))
    conflict_cost = np.maximum((horizon + C.DT - t_conflict) / horizon, 0.0)
    utility_mf = base[:, None] - y.w_conflict * conflict_cost
    # goal progress that can be made along each heading within progress_horizon_s: at its speed,
    # but no further than its corridor is free (lower quartile over the horizon, less the
    # footprint), so a heading that a wall closes 2 m ahead is worth less than the gap beside it
    free = np.maximum(lq_clearance - CORRIDOR_HALF_WIDTH, 0.0)
    reach = np.minimum(v_mf * u.progress_horizon_s, free[:, None])
    utility_mf += u.w_goal * reach * np.cos(HEADINGS_RAD - bearing_in_field)[:, None] \
        / (vx_max * u.progress_horizon_s)
    utility_mf -= u.w_command_change * np.hypot(vel[..., 0] - st.command[0],
                                                vel[..., 1] - st.command[1]) / vx_max
    best_f = utility_mf.argmax(axis=1)
    rows = _ROWS
    utility = utility_mf[rows, best_f]
    chosen = int(np.argmax(utility))
    speed_chosen = v_mf[rows, best_f]
    conflict = np.isfinite(t_conflict[rows, best_f])

    # --- command ---------------------------------------------------------------------------------
    current_proximity = bool(corr[chosen, 0] <= cfg.speed.current_proximity_m)
    braking = current_proximity and not realigning
    target = np.array([*vel[chosen, best_f[chosen]], 0.0])
    slide = 0.0
    if braking:
        slide = _brake_side(cur, chosen, clearance, slide_t, st, goal_bearing=goal_bearing)
        target[:2] = (0.0, slide * brake_yield)
    # yaw: the paper's goal-alignment rule; heading_blend > 0 would also turn toward the chosen
    # heading (measured on tune: pipelines/planner.toml [yaw])
    blend = 0.0 if realigning else cfg.yaw.heading_blend
    aim = (1.0 - blend) * goal_bearing + blend * HEADINGS_RAD[chosen]
    target[2] = min(max(cfg.yaw.yaw_gain * aim, -cfg.yaw.wz_max_rps), cfg.yaw.wz_max_rps)
    if perturbation is not None:
        target = target + np.asarray(perturbation, dtype=np.float64)
    command = rate_limit(target, st.command, config=cfg)
    return Decision(clearance_m=clearance, window_min_m=c, speed_bound_mps=speed_chosen,
                    utility=utility, proximity=proximity, current_proximity=current_proximity,
                    chosen=chosen, braking=braking, realigning=realigning, command=command,
                    field_source=source, disagreement_m=gap, conflict=conflict,
                    side_pressure=(left, right), risk_level=level, slow_profile=slow,
                    slide=slide)



def _brake_side(current: NDArray[np.float64], chosen: int, clearance: NDArray[np.float64],
                t: tuple[float, float, float], st: PlannerState, *, goal_bearing: float
                ) -> float:
    """+1 (left) or -1 (right): the side of a braking slide.

    Out of a forecast obstacle's path first, where standing still would meet it (the slide
    whose rollout conflicts later); then on with the last tick's braking slide while that
    slide meets nothing (so the robot does not rock in front of a gap); then around the nearer
    end of what blocks the chosen corridor (a staggered gate closing it from the right ends on
    the left: its opening is there, not at its closed end against the corridor wall); then
    toward the side whose headings have the longer free corridor; then on in the direction of
    a sidestep under way, else toward the goal's side.

    t: the conflict times (s, inf for none) of the slides to the left, to the right and of
    standing still, rolled out from the last command (frtools/planner/motion.py)."""
    if math.isfinite(t[2]) and t[0] != t[1]:
        # standing still would be hit: slide out of the path (a static corner beside the robot,
        # which stopping does not meet, is left to the rules below)
        return 1.0 if t[0] > t[1] else -1.0
    if st.slide != 0.0 and math.isinf(t[0 if st.slide > 0 else 1]):
        # keep the braking slide of the last tick while it meets nothing: re-deciding every
        # tick from a field that changes as the robot slides makes it rock in front of a gap
        return st.slide
    side = _around_the_block(current, chosen)
    if side != 0.0:
        return side
    room = np.minimum(clearance[:, 0], clearance.min(axis=1))
    room_left, room_right = float(room[FORWARD + 1:].max()), float(room[:FORWARD].max())
    if abs(room_left - room_right) > SIDE_TIE_M:
        return 1.0 if room_left > room_right else -1.0
    if abs(st.command[1]) > 1e-6:
        return float(np.sign(st.command[1]))
    return 1.0 if goal_bearing >= 0.0 else -1.0


def _around_the_block(current: NDArray[np.float64], chosen: int) -> float:
    """+1 / -1: the side on which the surface blocking the chosen corridor ends nearer (within
    the field of view); 0 when it ends on neither side in view, or nothing blocks it.

    The blocking surface is the run of neighbouring returns, from the corridor's nearest one,
    that lie within BLOCK_DEPTH_M of it along the heading; it ends on a side where a return
    further away follows it before the edge of the field."""
    tables = _tables(0.0)
    inside = tables.forward[chosen] & (current <= tables.max_range[chosen])
    if not inside.any():
        return 0.0
    along = current * tables.cos[chosen]
    j0 = int(np.flatnonzero(inside)[np.argmin(along[inside])])
    block = (along <= along[j0] + BLOCK_DEPTH_M) & (current < C.R_MAX - 1e-3)
    across = current * np.sin(C.BEARINGS_RAD - HEADINGS_RAD[chosen])
    ends_left = np.flatnonzero(~block[j0:])
    ends_right = np.flatnonzero(~block[j0::-1])
    # the slide that takes the corridor past each end: the end's lateral offset plus half a width
    left = (float(across[j0 + ends_left[0] - 1]) + CORRIDOR_HALF_WIDTH if ends_left.size
            else np.inf)
    right = (CORRIDOR_HALF_WIDTH - float(across[j0 - ends_right[0] + 1]) if ends_right.size
             else np.inf)
    if np.isinf(left) and np.isinf(right):
        return 0.0
    return 1.0 if left < right else -1.0
