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
from frtools.features import encounter_risk
from frtools.planner.braking import block_drift, brake_side
from frtools.planner.config import PlannerConfig, default_config
from frtools.planner.geometry import CORRIDOR_HALF_WIDTH as CORRIDOR_HALF_WIDTH
from frtools.planner.geometry import COS_H as _COS_H
from frtools.planner.geometry import FORWARD as FORWARD
from frtools.planner.geometry import HALF_RAD as _HALF_RAD
from frtools.planner.geometry import HEADINGS_DEG as HEADINGS_DEG
from frtools.planner.geometry import HEADINGS_RAD as HEADINGS_RAD
from frtools.planner.geometry import LEFT_RUN as _LEFT_RUN
from frtools.planner.geometry import RIGHT_RUN as _RIGHT_RUN
from frtools.planner.geometry import ROWS as _ROWS
from frtools.planner.geometry import SIN_H as _SIN_H
from frtools.planner.geometry import M as M
from frtools.planner.geometry import backoff_speed as _backoff_speed
from frtools.planner.geometry import decision_tables
from frtools.planner.geometry import nominal_speeds as nominal_speeds
from frtools.planner.geometry import quartile_index as _quartile_index
from frtools.planner.geometry import rate_tables as _rate_tables
from frtools.planner.geometry import slide_targets as _slide_targets
from frtools.planner.geometry import tables as _tables
from frtools.planner.geometry import window_index as _window_index
from frtools.planner.hysteresis import NO_PENDING, commit_heading, speed_profile
from frtools.planner.memory import NO_POINTS, remembered_clearance, unseen_conflicts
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

    target, previous: (3,) vx, vy (m/s), wz (rad/s). Forward speed is kept in [-backoff,
    VX_MAX]: every candidate heading points forward, and only a braking robot backs away.
    """
    tgt = np.asarray(target, dtype=np.float64)
    prev = np.asarray(previous, dtype=np.float64)
    rl = config.rate_limits
    down, up, lo_lim, hi_lim = _rate_tables(rl.ax_accel, rl.ax_decel, rl.ay, rl.ayaw,
                                            config.yaw.wz_max_rps, *config.command_limits,
                                            _backoff_speed(config))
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
    risk: NDArray[np.float32] = encounter_risk(
        low, scale_m=config.risk.analytic_scale_m).astype(np.float32)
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
    """+1 / -1: the side of the last tick's braking slide; 0 when it was not braking or backed
    away."""
    pending: int = NO_PENDING
    """A heading that was the best on the last tick without being taken (hysteresis.py)."""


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
    """+1 / -1: the side of a braking slide; 0 when not braking, or backing away."""
    pending: int = NO_PENDING
    """The best heading of this tick where it was not yet taken (carried to the next)."""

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
                            slow_profile=self.slow_profile, slide=self.slide,
                            pending=self.pending)


def decide(*, current: ArrayLike, forecast: ArrayLike, risk: float, risk_threshold: float,
           goal_body: ArrayLike, state: PlannerState | None = None,
           config: PlannerConfig | None = None, perturbation: ArrayLike | None = None,
           speed_relax: float = 1.0, reference: ArrayLike | None = None,
           checked: ArrayLike | None = None, history: ArrayLike | None = None,
           history_poses: ArrayLike | None = None,
           remembered: ArrayLike | None = None) -> Decision:
    """One planner decision from one tick's inputs (pure).

    current: (J,) observed field; forecast: (K, J) the forecaster's field, step 1 first;
    risk in [0, 1] with the forecaster's activation threshold; goal_body: (2,) goal in the body
    frame (m); state: the previous tick's (zero command at the start); perturbation: (3,) offset
    added to the target command before limits (data collection only); speed_relax scales the
    safe-speed bound (data collection only, 1 otherwise); reference: (K, J) the auxiliary
    filter's field to check a learned forecast against (None: not checked); checked: (K, J) the
    forecast in the reference's frame, compared in its place (None: forecast itself);
    history, history_poses: (H, J) observed fields, oldest first, and the (H, 3) odometry poses
    they were taken at, from which a braking slide sees a blocking surface move (None: unseen);
    remembered: (P, 2) body-frame points seen earlier that have left the field of view
    (frtools.planner.memory), static obstacles in every forecast step's corridors (None: none).
    When min(current) >= 5 m, or the forecast fails the check, the current field is planned on
    (persistence) with its analytic risk.
    """
    cfg = config or default_config()
    st = state or PlannerState()
    tab = decision_tables(cfg)
    cur = np.asarray(current, dtype=np.float64)
    win_half = cfg.speed.window_half_deg

    # --- which field: forecast, or persistence beyond the gate / where the check fails --------
    gap = float("nan")
    if reference is not None and cur.min() < C.LEARNED_RANGE_GATE:
        fc_c = window_minimum(forecast if checked is None else checked, window_half_deg=win_half)
        ref_c = window_minimum(reference, window_half_deg=win_half)
        gap = disagreement(fc_c, ref_c, cap_m=cfg.validity.cap_m)
    source, plan = select_field(cur, forecast, valid=not gap > cfg.validity.disagreement_m)
    if source is not FieldSource.FORECAST:
        risk = float(analytic_risk(cur[None], config=cfg)[0])
        risk_threshold = cfg.risk.analytic_threshold
    fields_m = np.concatenate([cur[None], plan], axis=0)  # (K + 1, J): current, then steps

    # --- corridor clearance and radial window minimum, (M, K) ---------------------------------
    tables_mk = _clearance_tables(fields_m, tab.window_index, window_half_deg=win_half)
    memory = (NO_POINTS if remembered is None
              else np.asarray(remembered, dtype=np.float64).reshape(-1, 2))
    corr_now = tables_mk[0, :, 0]  # (M,) the current field's corridor clearance
    # step 1 takes in the current geometry: both tables at once, in place
    np.minimum(tables_mk[:, :, 1], tables_mk[:, :, 0], out=tables_mk[:, :, 1])
    if len(memory):
        # what has left the field stays where it was: every step's corridor meets it (the
        # current corridor, which requests braking, is the field's alone)
        np.minimum(tables_mk[0, :, 1:],
                   remembered_clearance(memory, half_width_m=cfg.yielding.conflict_radius_m
                                        )[:, None], out=tables_mk[0, :, 1:])
    clearance, c = tables_mk[0, :, 1:], tables_mk[1, :, 1:]
    proximity = predicted_proximity(clearance)
    # lower quartiles from one sort of both tables; safe_speed is monotone, so the quartile of
    # the speeds is the speed curve between the two sorted neighbours of the quartile
    ordered = np.sort(tables_mk[:, :, 1:], axis=-1)
    lo, hi, frac = _quartile_index(C.K)
    lq_clearance = ordered[0, :, lo] + frac * (ordered[0, :, hi] - ordered[0, :, lo])
    v_lo, v_hi = safe_speed(ordered[1, :, lo:hi + 1]).T

    # --- speed per heading ---------------------------------------------------------------------
    goal_x, goal_y = np.asarray(goal_body, dtype=np.float64).tolist()  # (2,) body frame
    goal_dist = math.hypot(goal_x, goal_y)
    goal_bearing = math.atan2(goal_y, goal_x)
    realigning = abs(goal_bearing) > _HALF_RAD
    level, slow = speed_profile(risk, risk_threshold, st.risk_level, st.slow_profile, config=cfg)
    risk_active = risk >= risk_threshold
    speed = v_lo + frac * (v_hi - v_lo)
    if speed_relax != 1.0:
        speed *= speed_relax
    vx_max = cfg.command_limits[0]
    cap = min(vx_max, cfg.speed.goal_speed_gain * goal_dist)
    if slow:
        cap = min(cap, vx_max * (1.0 - cfg.speed.risk_speed_slowdown * level))
    walk = cfg.min_walk_mps
    if realigning:
        cap = min(cap, max(cfg.speed.realign_speed_mps, walk))
    np.minimum(speed, tab.nominal, out=speed)
    np.minimum(speed, cap, out=speed)
    speed[proximity] *= cfg.speed.proximity_speed_factor

    # --- utility of each heading (terms that do not depend on the speed along it) -------------
    u = cfg.utility
    bearing_in_field = min(max(goal_bearing, float(HEADINGS_RAD[0])), float(HEADINGS_RAD[-1]))
    base = np.minimum(lq_clearance, u.clearance_cap_m) * tab.clearance_scale
    if risk_active:
        base -= risk * tab.risk_cos
    # the side pressure is exp(-R / scale) of the side's nearest return (exp is decreasing)
    left = max(math.exp(-float(cur[_LEFT_RUN].min()) / u.side_scale_m),
               tab.side_keep * st.side_pressure[0])
    right = max(math.exp(-float(cur[_RIGHT_RUN].min()) / u.side_scale_m),
                tab.side_keep * st.side_pressure[1])
    base -= left * tab.side_left + right * tab.side_right
    base -= u.w_proximity_term * discounted_proximity(c)
    base += u.w_trend * clearance_trend(c)
    base -= u.w_proximity_flag * proximity
    # seek the gap before the wall: a heading whose corridor stays free over the horizon as far
    # as the clearance cap (or the goal) is worth a bonus over one that a wall closes earlier,
    # so the robot turns toward a staggered gate's opening while there is room to reach it
    need = min(u.open_range_m, max(goal_dist - C.R_ROBOT, 0.0))
    base += u.w_open * (ordered[0, :, 0] >= need)  # the sorted clearances' first: their minimum
    if proximity[FORWARD]:
        base += tab.yield_bonus
    base -= tab.turn[st.heading]

    # --- candidates: each heading at full, reduced and zero speed, tested for conflicts -------
    y = cfg.yielding
    fractions = tab.fractions
    n_f = fractions.size
    v_mf = speed[:, None] * fractions  # (M, F)
    if walk > 0.0:
        # a legged robot stands at a slower command: each candidate speed goes to the nearer
        # of standing and its walking speed
        slower = v_mf < walk
        v_mf[slower] = np.where(v_mf[slower] < 0.5 * walk, 0.0, walk)
    vel_x, vel_y = v_mf * _COS_H[:, None], v_mf * _SIN_H[:, None]  # (M, F) each
    horizon = C.K * C.DT
    # a braking slide is possible only where some heading's current corridor is that short; its
    # two slides are then rolled out with the candidates (a candidate's conflict time does not
    # depend on the other motions tested with it)
    brake_yield = min(max(cfg.speed.brake_yield_mps, walk), cfg.command_limits[1])
    backoff = _backoff_speed(cfg)
    may_brake = not realigning and float(corr_now.min()) <= cfg.speed.current_proximity_m
    # no candidate's velocity exceeds |previous| + |target| (each component moves between the
    # two), which bounds how far any rollout gets
    top = float(speed.max())
    if may_brake:
        top = max(top, brake_yield, backoff)
    prev_x, prev_y = float(st.command[0]), float(st.command[1])
    reach_m = (top + math.hypot(prev_x, prev_y)) * horizon + y.conflict_radius_m
    slide_t = (math.inf, math.inf, math.inf)
    t_back = None if backoff == 0.0 else math.inf
    if float(fields_m[1:].min()) > reach_m:
        t_conflict = None  # nothing the robot can reach
    else:
        # stopping is one motion whatever the heading: rolled out once, after the moving
        # candidates (full speed of every heading, then reduced speed), then the two slides and
        # backing away
        n_mf = 2 * M
        targets = np.zeros((n_mf + 4 if may_brake else n_mf + 1, 2))
        targets[:n_mf, 0] = vel_x[:, :2].T.reshape(-1)
        targets[:n_mf, 1] = vel_y[:, :2].T.reshape(-1)
        if may_brake:
            targets[n_mf + 1:n_mf + 3] = _slide_targets(brake_yield)[:2]
            targets[n_mf + 3, 0] = -backoff
        t_all = conflict_time(rollout(targets, st.command, config=cfg), plan,
                              radius_m=y.conflict_radius_m)
        t_conflict = np.empty((M, n_f))
        t_conflict[:, :2] = t_all[:n_mf].reshape(2, M).T
        t_conflict[:, 2:] = t_all[n_mf]
        if may_brake:  # left, right, standing still
            slide_t = (float(t_all[n_mf + 1]), float(t_all[n_mf + 2]), float(t_all[n_mf]))
            if t_back is not None:
                t_back = float(t_all[n_mf + 3])
    unseen = (False, False)
    if may_brake and len(memory):
        # a slide or backing away that would meet what the robot passed and can no longer see
        unseen, t_unseen = unseen_conflicts(memory, st.command, brake_yield=brake_yield,
                                            backoff=backoff, config=cfg)
        if t_back is not None:
            t_back = min(t_back, t_unseen)
    # goal progress that can be made along each heading within progress_horizon_s: at its speed,
    # but no further than its corridor is free (lower quartile over the horizon, less the
    # footprint), so a heading that a wall closes 2 m ahead is worth less than the gap beside it
    free = np.maximum(lq_clearance - CORRIDOR_HALF_WIDTH, 0.0)
    reach = np.minimum(v_mf * u.progress_horizon_s, free[:, None])
    goal_gain = np.cos(HEADINGS_RAD - bearing_in_field) * tab.goal_scale
    utility_mf = reach * goal_gain[:, None]
    utility_mf += base[:, None]
    utility_mf -= np.hypot(vel_x - prev_x, vel_y - prev_y) * tab.command_scale
    if t_conflict is not None:
        conflict_cost = np.maximum((horizon + C.DT - t_conflict) / horizon, 0.0)
        utility_mf -= y.w_conflict * conflict_cost
    best_f = utility_mf.argmax(axis=1)
    rows = _ROWS
    utility = utility_mf[rows, best_f]
    speed_chosen = v_mf[rows, best_f]
    conflict = (np.zeros(M, dtype=bool) if t_conflict is None
                else np.isfinite(t_conflict[rows, best_f]))
    prev = st.heading
    chosen, pending = commit_heading(
        int(utility.argmax()), prev, st.pending, confirm=u.confirm_switch > 0.0,
        leave_now=bool(proximity[prev] or conflict[prev]
                       or corr_now[prev] <= cfg.speed.current_proximity_m))

    # --- command ---------------------------------------------------------------------------------
    current_proximity = bool(corr_now[chosen] <= cfg.speed.current_proximity_m)
    braking = current_proximity and not realigning
    f_chosen = int(best_f[chosen])
    target = [float(vel_x[chosen, f_chosen]), float(vel_y[chosen, f_chosen]), 0.0]
    slide = 0.0
    if braking:
        drift = (math.nan if history is None or history_poses is None else
                 block_drift(np.asarray(history), np.asarray(history_poses), chosen))
        slide = brake_side(cur, chosen, clearance, slide_t, last_slide=st.slide,
                           lateral_mps=float(st.command[1]), goal_bearing=goal_bearing,
                           drift_mps=drift, unseen=unseen, t_back=t_back,
                           leave_following=cfg.speed.leave_following_slide > 0.0)
        target[:2] = (0.0, slide * brake_yield) if slide != 0.0 else (-backoff, 0.0)
    # yaw: the paper's goal-alignment rule; heading_blend > 0 would also turn toward the chosen
    # heading (measured on tune: pipelines/planner.toml [yaw])
    blend = 0.0 if realigning else cfg.yaw.heading_blend
    aim = (1.0 - blend) * goal_bearing + blend * float(HEADINGS_RAD[chosen])
    target[2] = min(max(cfg.yaw.yaw_gain * aim, -cfg.yaw.wz_max_rps), cfg.yaw.wz_max_rps)
    if perturbation is not None:
        target = [t + float(p) for t, p in zip(target, np.asarray(perturbation, dtype=np.float64),
                                               strict=True)]
    command = rate_limit(target, st.command, config=cfg)
    return Decision(clearance_m=clearance, window_min_m=c, speed_bound_mps=speed_chosen,
                    utility=utility, proximity=proximity, current_proximity=current_proximity,
                    chosen=chosen, braking=braking, realigning=realigning, command=command,
                    field_source=source, disagreement_m=gap, conflict=conflict,
                    side_pressure=(left, right), risk_level=level, slow_profile=slow,
                    slide=slide, pending=pending)


def _clearance_tables(fields_m: NDArray[np.float64], index: NDArray[np.intp] | None, *,
                      window_half_deg: float) -> NDArray[np.float64]:
    """(K + 1, J) fields -> (2, M, K + 1): corridor clearance, then radial window minimum, per
    heading and field (corridor_clearance and window_minimum, transposed, in one array)."""
    out = np.empty((2, M, fields_m.shape[0]))
    t = _tables(0.0)
    inside = fields_m <= t.max_range[:, None, :]  # (M, K + 1, J)
    if not t.all_forward:
        inside &= t.forward[:, None, :]
    np.minimum.reduce(fields_m * t.cos[:, None, :], axis=-1, where=inside, initial=C.R_MAX,
                      out=out[0])
    if index is not None:  # reduced along a contiguous (J, K + 1) copy: one vector op per index
        out[1] = np.minimum.reduceat(np.ascontiguousarray(fields_m.T), index, axis=0)[::2]
    else:
        out[1] = window_minimum(fields_m, window_half_deg=window_half_deg).T
    return out
