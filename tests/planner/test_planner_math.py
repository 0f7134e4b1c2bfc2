"""The planner's equations with exact values (paper, "Querying Future Sensor Space for Control")."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from frtools import constants as C
from frtools.errors import ConfigError
from frtools.logs import messages
from frtools.planner.config import DEFAULT_PATH, default_config, load_planner_config
from frtools.planner.planner import (
    ALPHA,
    FORWARD,
    HEADINGS_DEG,
    PlannerState,
    analytic_risk,
    clearance_trend,
    corridor_clearance,
    decide,
    discounted_proximity,
    lower_quartile,
    predicted_proximity,
    rate_limit,
    safe_speed,
    window_minimum,
)

OPEN = np.full(C.J, C.R_MAX)


def wall_ahead(distance_m: float) -> np.ndarray:
    """(J,) ranges to an infinite flat wall `distance_m` ahead, perpendicular to x."""
    return np.minimum(distance_m / np.cos(C.BEARINGS_RAD), C.R_MAX)


# --- eq. safe-speed -------------------------------------------------------------------------------
@pytest.mark.parametrize(("c_m", "v_mps"), [
    (0.30, 0.0),                   # inside the footprint + margin: d = 0
    (0.47, 0.0),                   # exactly r_robot + m_c
    (0.97, 1.099314907756376),     # d = 0.5: -0.36 + sqrt(0.1296 + 2)
    (1.47, 1.672141727340886),     # d = 1:   -0.36 + sqrt(0.1296 + 4)
    (2.47, 2.491245341951478),     # d = 2:   -0.36 + sqrt(0.1296 + 8)
])
def test_safe_speed_exact(c_m: float, v_mps: float) -> None:
    assert float(safe_speed(c_m)) == pytest.approx(v_mps, abs=1e-12)


def test_safe_speed_lets_the_robot_stop_within_the_usable_distance() -> None:
    d = np.linspace(0.0, 5.0, 51)
    v = safe_speed(d + C.R_ROBOT + C.M_C)
    stop = v * C.T_R + v**2 / (2 * C.A_B)
    np.testing.assert_allclose(stop, d, atol=1e-12)


# --- eq. corridor ---------------------------------------------------------------------------------
def test_corridor_clearance_of_a_wall_two_metres_ahead() -> None:
    clear = corridor_clearance(wall_ahead(2.0))
    assert HEADINGS_DEG[FORWARD] == 0.0
    # forward: every corridor sample lies on the wall, l = 2 exactly
    assert clear[FORWARD] == pytest.approx(2.0, abs=1e-12)
    # 45 deg: the nearest wall sample with |b| <= 0.47 is the ray at 34.5 deg
    # (the 33.5 deg ray has |b| = 2 (tan 45 - tan 33.5) cos 45 = 0.478 > 0.47)
    expect = 2.0 * np.cos(np.deg2rad(34.5 - 45.0)) / np.cos(np.deg2rad(34.5))
    assert clear[-1] == pytest.approx(expect, abs=1e-12)
    assert clear[0] == pytest.approx(expect, abs=1e-12)  # mirror image
    assert expect == pytest.approx(2.3861756151882783, abs=1e-12)


def test_empty_corridor_reads_r_max_and_batches_broadcast() -> None:
    fields = np.stack([OPEN, wall_ahead(2.0)])
    out = corridor_clearance(fields)
    assert out.shape == (2, len(HEADINGS_DEG))
    # open field: the samples are the no-hit rays themselves, l = 6 cos(delta) <= 6
    assert np.all(out[0] <= C.R_MAX)
    assert np.all(out[0] > 5.9)
    one_ray = np.full(C.J, 100.0)  # nothing inside any corridor within 6 m
    assert np.all(corridor_clearance(one_ray) == C.R_MAX)


def test_window_minimum_sees_only_its_window() -> None:
    field = OPEN.copy()
    field[45] = 1.0  # bearing +0.5 deg
    c = window_minimum(field, window_half_deg=5.0)
    assert c[FORWARD] == 1.0
    assert np.all(np.delete(c, FORWARD) == C.R_MAX)


# --- predicted proximity --------------------------------------------------------------------------
@pytest.mark.parametrize(("first3", "flag"), [
    ((0.50, 0.50, 6.0), True),
    ((0.50, 6.0, 0.50), True),
    ((0.58, 0.58, 6.0), True),     # "at most 0.58 m": inclusive
    ((0.59, 0.59, 0.50), False),   # only one step at or below
    ((6.0, 6.0, 6.0), False),
])
def test_predicted_proximity_rule(first3: tuple[float, float, float], flag: bool) -> None:
    seq = np.concatenate([first3, np.full(C.K - 3, 0.1)])  # late steps never count
    assert bool(predicted_proximity(seq)) is flag


def test_proximity_ignores_steps_after_the_third() -> None:
    seq = np.array([6.0, 6.0, 6.0] + [0.1] * (C.K - 3))
    assert not predicted_proximity(seq)
    assert predicted_proximity(np.stack([seq, np.full(C.K, 0.2)])).tolist() == [False, True]


# --- O_m, trend, quartile -------------------------------------------------------------------------
def test_discount_weights_and_proximity_term() -> None:
    assert ALPHA.sum() == pytest.approx(1.0, abs=1e-15)
    assert ALPHA[1] / ALPHA[0] == pytest.approx(np.exp(-C.DT / 0.35))
    assert discounted_proximity(np.full(C.K, 0.75)) == pytest.approx(np.exp(-1.0))


def test_clearance_trend_and_lower_quartile() -> None:
    c = np.array([3.0, 3.0, 3.0, 2.5, 2.0, 1.5, 1.0, 0.6, 0.6, 0.6])
    assert clearance_trend(c) == pytest.approx((0.6 - 3.0) / C.R_MAX)
    v = np.arange(10.0)
    assert lower_quartile(v) == pytest.approx(np.quantile(v, 0.25))


def test_analytic_risk_is_one_half_at_the_encounter_range() -> None:
    field = OPEN.copy()
    field[10] = C.ENCOUNTER_RANGE
    risk = analytic_risk(np.stack([field, OPEN]), config=default_config())
    assert risk[0] == pytest.approx(0.5)
    assert risk[1] < 1e-6


# --- limits ---------------------------------------------------------------------------------------
def test_rate_limits_hold_on_a_step_command() -> None:
    cfg = default_config()
    rl = cfg.rate_limits
    cmd = np.zeros(3)
    trace = []
    for _ in range(30):
        cmd = rate_limit([5.0, 5.0, 5.0], cmd, config=cfg)
        trace.append(cmd)
    trace = np.array(trace)
    # forward: +ax_accel * DT per tick up to VX_MAX; lateral +ay * DT to VY_MAX; yaw +ayaw * DT
    n = np.arange(1, 31)
    np.testing.assert_allclose(trace[:, 0], np.minimum(n * rl.ax_accel * C.DT, C.VX_MAX))
    np.testing.assert_allclose(trace[:, 1], np.minimum(n * rl.ay * C.DT, C.VY_MAX))
    np.testing.assert_allclose(trace[:, 2], np.minimum(n * rl.ayaw * C.DT, cfg.yaw.wz_max_rps))
    # a step down is limited by the deceleration
    down = rate_limit([0.0, -5.0, -5.0], trace[-1], config=cfg)
    assert down[0] == pytest.approx(C.VX_MAX - rl.ax_decel * C.DT)
    assert down[1] == pytest.approx(C.VY_MAX - rl.ay * C.DT)


def test_planner_ramps_up_on_an_open_field_within_limits() -> None:
    cfg = default_config()
    state = PlannerState()
    speeds = []
    for _ in range(25):
        d = decide(current=OPEN, forecast=np.tile(OPEN, (C.K, 1)), risk=0.0,
                   risk_threshold=0.5, goal_body=[20.0, 0.0], state=state)
        state = d.next_state()
        speeds.append(d.command[0])
        assert not d.used_forecast  # nothing within 5 m: persistence plans
        assert d.chosen == FORWARD
        assert not d.braking
        assert not d.realigning
    np.testing.assert_allclose(speeds[:19], np.arange(1, 20) * cfg.rate_limits.ax_accel * C.DT)
    assert speeds[-1] == pytest.approx(C.VX_MAX)


def test_planner_plans_within_a_slower_robots_limits() -> None:
    # The go2 follows at most 1.3 m/s forward and 1.5 rad/s: the planner's command must stop
    # there (not at the paper's 1.9), so its rate limits act on what the robot really does.
    cfg = default_config().for_robot((1.3, 0.6, 1.5))
    assert cfg.command_limits == (1.3, 0.6)
    assert cfg.yaw.wz_max_rps == min(default_config().yaw.wz_max_rps, 1.5)
    assert default_config().for_robot(None) is default_config()
    state = PlannerState()
    for _ in range(25):
        d = decide(current=OPEN, forecast=np.tile(OPEN, (C.K, 1)), risk=0.0,
                   risk_threshold=0.5, goal_body=[20.0, 0.0], state=state, config=cfg)
        state = d.next_state()
        assert d.command[0] <= 1.3 + 1e-12
    assert d.command[0] == pytest.approx(1.3)
    step = rate_limit([1.9, 0.8, 0.0], [1.3, 0.6, 0.0], config=cfg)
    np.testing.assert_allclose(step, [1.3, 0.6, 0.0])


def test_forecast_is_used_only_below_five_metres() -> None:
    near = OPEN.copy()
    near[:5] = 4.9
    blocked = np.tile(wall_ahead(0.5), (C.K, 1))
    far = decide(current=OPEN, forecast=blocked, risk=1.0, risk_threshold=0.5,
                 goal_body=[10.0, 0.0])
    used = decide(current=near, forecast=blocked, risk=1.0, risk_threshold=0.5,
                  goal_body=[10.0, 0.0])
    assert not far.used_forecast
    assert not far.proximity.any()
    assert used.used_forecast
    assert used.proximity.all()


def test_wall_ahead_brakes_and_goal_behind_realigns() -> None:
    wall = wall_ahead(0.5)
    moving = PlannerState(command=np.array([1.0, 0.0, 0.0]))
    d = decide(current=wall, forecast=np.tile(wall, (C.K, 1)), risk=1.0, risk_threshold=0.5,
               goal_body=[10.0, 0.0], state=moving)
    assert d.current_proximity
    assert d.braking
    assert d.command[0] == pytest.approx(1.0 - default_config().rate_limits.ax_decel * C.DT)
    behind = decide(current=OPEN, forecast=np.tile(OPEN, (C.K, 1)), risk=0.0,
                    risk_threshold=0.5, goal_body=[-3.0, 1.0])
    assert behind.realigning
    assert behind.command[2] > 0.0  # turns left toward the goal


def test_record_fields_build_a_planner_decision_message() -> None:
    d = decide(current=wall_ahead(2.0), forecast=np.tile(wall_ahead(1.8), (C.K, 1)), risk=0.3,
               risk_threshold=0.5, goal_body=[6.0, 1.0])
    msg = messages.planner_decision(123, **d.record_fields())
    assert len(msg.headings) == 11
    assert len(msg.clearance) == 11 * C.K
    assert msg.chosen == d.chosen
    assert msg.vx == pytest.approx(d.command[0])
    assert msg.field_source == "forecast"
    assert np.isnan(msg.disagreement)  # no learned forecast checked
    assert len(msg.conflict) == 11
    assert msg.risk_level == pytest.approx(0.3)
    assert not msg.slow_profile  # 0.3 is below the 0.5 threshold
    checked = decide(current=wall_ahead(2.0), forecast=np.tile(OPEN, (C.K, 1)), risk=0.3,
                     risk_threshold=0.5, goal_body=[6.0, 1.0],
                     reference=np.tile(wall_ahead(1.8), (C.K, 1)))
    back = messages.planner_decision(123, **checked.record_fields())
    assert back.field_source == "persistence_invalid"
    assert back.disagreement == pytest.approx(checked.disagreement_m, rel=1e-6)


# --- config ---------------------------------------------------------------------------------------
def test_config_rejects_unknown_and_missing_keys(tmp_path: Path) -> None:
    text = DEFAULT_PATH.read_text()
    bad = tmp_path / "typo.toml"
    bad.write_text(text.replace("w_goal =", "w_gaol ="))
    with pytest.raises(ConfigError, match=r"typo.toml: unknown key utility.w_gaol"):
        load_planner_config(bad)
    gone = tmp_path / "gone.toml"
    gone.write_text(text.replace("[perturb]", "[perturbed]"))
    with pytest.raises(ConfigError, match=r"gone.toml: unknown section \[perturbed\]"):
        load_planner_config(gone)
    with pytest.raises(ConfigError, match="not found"):
        load_planner_config(tmp_path / "nope.toml")


def test_config_is_frozen_and_complete() -> None:
    cfg = load_planner_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.speed.window_half_deg = 1.0  # type: ignore[misc]  # frozen: this must raise
    assert cfg.rate_limits.ax_decel >= C.A_B  # the braking model must be reachable


def test_corridor_and_window_tables_equal_their_definitions_bit_for_bit() -> None:
    # the reductions are rewritten for speed (masked reduce, reduceat over each window's run of
    # bearings): on fields with near walls, gaps and no-returns they give the same floats as
    # the definitions over every heading x bearing pair
    from frtools.planner.geometry import tables

    rng = np.random.default_rng(3)
    fields = rng.uniform(0.2, C.R_MAX, size=(4, 11, C.J)).astype(np.float32)
    fields[..., rng.random(fields.shape) < 0.3] = C.R_MAX
    f = fields.astype(np.float64)[..., None, :]
    t = tables(0.0)
    corridor = np.where(t.forward & (f <= t.max_range), f * t.cos, C.R_MAX).min(axis=-1)
    assert corridor_clearance(fields).tobytes() == corridor.tobytes()
    for half in (0.0, 5.0, 12.0, 60.0):
        w = tables(half).window
        window = np.where(w, f, np.inf).min(axis=-1)
        assert window_minimum(fields, window_half_deg=half).tobytes() == window.tobytes()


def test_decision_tables_equal_corridor_and_window_definitions() -> None:
    # decide() builds both tables in one (2, M, K + 1) array, step 1 folded in place: on near
    # walls, gaps, no-returns and an open field, its clearance and window minima are those of
    # corridor_clearance / window_minimum over current + forecast, bit for bit
    rng = np.random.default_rng(5)
    half = default_config().speed.window_half_deg
    for case in range(4):
        fields = rng.uniform(0.2, C.R_MAX, size=(C.K + 1, C.J))
        fields[rng.random(fields.shape) < 0.4] = C.R_MAX
        if case == 3:
            fields[:] = C.R_MAX
        d = decide(current=fields[0], forecast=fields[1:], risk=0.0, risk_threshold=0.5,
                   goal_body=[5.0, 0.0])
        corridor = corridor_clearance(fields).T
        window = window_minimum(fields, window_half_deg=half).T
        for got, table in ((d.clearance_m, corridor), (d.window_min_m, window)):
            want = table[:, 1:].copy()
            want[:, 0] = np.minimum(want[:, 0], table[:, 0])
            assert got.tobytes() == np.ascontiguousarray(want).tobytes()
