"""The planner's memory of returns that have left the +-45 deg field (frtools.planner.memory) and
the corridors it closes: a box corner the robot passes diagonally is out of sight but not cut."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from frtools import constants as C
from frtools.planner.config import default_config
from frtools.planner.controller import PlannerController
from frtools.planner.memory import FieldMemory, remembered_clearance
from frtools.planner.motion import conflict_time, rollout
from frtools.planner.planner import HEADINGS_DEG, PlannerState, decide

EMPTY = np.full(C.J, C.R_MAX)



def field_with(bearing_deg: float, range_m: float) -> np.ndarray:
    """(J,) an empty field with one return on the ray nearest `bearing_deg`."""
    f = EMPTY.copy()
    f[int(np.argmin(np.abs(C.BEARINGS_DEG - bearing_deg)))] = range_m
    return f


def seen_point(bearing_deg: float, range_m: float) -> np.ndarray:
    """The body-frame end point of field_with's return (on its ray's own bearing)."""
    b = math.radians(C.BEARINGS_DEG[int(np.argmin(np.abs(C.BEARINGS_DEG - bearing_deg)))])
    return np.array([range_m * math.cos(b), range_m * math.sin(b)])


def test_a_return_that_leaves_the_field_is_recalled_where_it_is() -> None:
    memory = FieldMemory(horizon_s=1.5, range_m=2.0)
    memory.update(field_with(-40.0, 0.8), (0.0, 0.0, 0.0), 0.0)
    assert memory.recall().shape == (0, 2)  # still in the field: the field itself sees it
    point = seen_point(-40.0, 0.8)  # (0.61, -0.51), odometry frame = first body frame
    # walk 0.5 m forward and turn 0.3 rad left: the point is now at about -82 deg, out of view
    pose = (0.5, 0.0, 0.3)
    memory.update(EMPTY, pose, 0.1)
    c, s = math.cos(0.3), math.sin(0.3)
    dx, dy = point - (0.5, 0.0)
    expected = np.array([[c * dx + s * dy, -s * dx + c * dy]])
    np.testing.assert_allclose(memory.recall(), expected, atol=1e-12)
    assert abs(math.degrees(math.atan2(expected[0, 1], expected[0, 0]))) > C.FIELD_HALF_DEG


def test_a_remembered_point_is_forgotten_back_in_view_out_of_range_or_after_its_horizon() -> None:
    memory = FieldMemory(horizon_s=1.0, range_m=2.0)
    memory.update(field_with(-40.0, 0.8), (0.0, 0.0, 0.0), 0.0)
    memory.update(EMPTY, (0.5, 0.0, 0.0), 0.1)
    assert len(memory.recall()) == 1
    # turning back toward it brings it inside the field, where the field sees past it: gone
    memory.update(EMPTY, (0.5, 0.0, -1.2), 0.2)
    memory.update(EMPTY, (0.5, 0.0, 0.0), 0.3)
    assert len(memory.recall()) == 0

    memory.reset()
    memory.update(field_with(-40.0, 0.8), (0.0, 0.0, 0.0), 0.0)
    memory.update(EMPTY, (0.5, 0.0, 0.0), 0.1)
    memory.update(EMPTY, (0.5, 0.0, 0.0), 1.0)  # 1.0 s after it was last seen: kept
    assert len(memory.recall()) == 1
    memory.update(EMPTY, (0.5, 0.0, 0.0), 1.05)  # later: forgotten
    assert len(memory.recall()) == 0

    memory.reset()
    memory.update(field_with(-40.0, 2.5), (0.0, 0.0, 0.0), 0.0)  # beyond range_m: not kept
    memory.update(EMPTY, (2.0, 0.0, 0.0), 0.1)
    assert len(memory.recall()) == 0


def test_remembered_points_close_the_corridors_they_lie_in() -> None:
    # a box corner ahead and to the right, 0.48 m away at -67 deg: outside the field
    corner = np.array([[0.19, -0.44]])
    clearance = remembered_clearance(corner, half_width_m=0.40)
    diagonal = int(np.flatnonzero(HEADINGS_DEG == -45.0)[0])
    # along the -45 deg heading it lies 0.445 m ahead, 0.177 m off the line
    assert clearance[diagonal] == pytest.approx((0.19 + 0.44) * math.sqrt(0.5))
    # straight ahead it is 0.44 m off the line, beyond the half-width: that corridor is open
    assert clearance[HEADINGS_DEG == 0.0][0] == C.R_MAX
    # a point behind the robot closes no corridor
    assert (remembered_clearance(np.array([[-0.3, -0.3]]), half_width_m=0.40) == C.R_MAX).all()


def test_a_remembered_corner_turns_the_heading_away_from_it() -> None:
    goal = 8.0 * np.array([math.cos(math.radians(-45.0)), math.sin(math.radians(-45.0))])
    state = PlannerState(command=np.array([0.6, -0.6, 0.0]), heading=0)  # moving at -45 deg
    forecast = np.tile(EMPTY, (C.K, 1))
    kwargs = dict(current=EMPTY, forecast=forecast, risk=0.0, risk_threshold=0.5,
                  goal_body=goal, state=state)
    blind = decide(**kwargs)  # type: ignore[arg-type]
    seen = decide(**kwargs, remembered=np.array([[0.19, -0.44]]))  # type: ignore[arg-type]
    assert HEADINGS_DEG[blind.chosen] < -20.0  # toward the goal, through the corner
    assert HEADINGS_DEG[seen.chosen] > HEADINGS_DEG[blind.chosen]  # turned away from it
    hit = remembered_clearance(np.array([[0.19, -0.44]]), half_width_m=0.40) < C.R_MAX
    assert not hit[seen.chosen]  # the chosen corridor is one the corner does not lie in
    assert seen.proximity[hit].all()
    assert not seen.proximity[~hit].any()
    # the current corridor, which requests braking, is the field's alone
    assert not seen.braking


def test_the_shipped_config_keeps_the_memory_off_and_a_config_can_turn_it_on() -> None:
    config = default_config()
    assert FieldMemory.of(config) is None
    assert PlannerController(forecaster="persistence").memory is None
    on = dataclasses.replace(config, memory=dataclasses.replace(config.memory, horizon_s=1.5))
    memory = PlannerController(forecaster="persistence", config=on).memory
    assert memory is not None
    assert memory.horizon_s == 1.5


def test_a_remembered_point_conflicts_only_with_a_motion_that_closes_on_it() -> None:
    cfg = default_config()
    radius = cfg.yielding.conflict_radius_m
    plan = np.tile(EMPTY, (C.K, 1))  # nothing in the forecast
    targets = np.array([[0.0, -0.4], [0.0, 0.4], [0.0, 0.0], [1.0, 0.0]])  # right, left, stop, on
    pos = rollout(targets, [0.0, 0.0, 0.0], config=cfg)  # (4, K, 2)
    beside = np.array([[0.0, -0.5]])  # 0.5 m to the right, outside the field
    times = conflict_time(pos, plan, radius_m=radius, static_points=beside)
    # brute force: the first step at which the robot is within the radius of it
    d = np.hypot(pos[..., 0] - beside[0, 0], pos[..., 1] - beside[0, 1])
    first = int(np.argmax(d[0] <= radius))
    assert times[0] == pytest.approx(C.FUTURE_STEPS[first] * C.DT)
    assert np.isinf(times[1:]).all()  # sliding away, standing, walking on past it
    # a point already inside the radius (a wall brushed alongside) conflicts only with closing in
    brushed = np.array([[0.0, -0.38]])
    times = conflict_time(pos, plan, radius_m=radius, static_points=brushed)
    assert np.isfinite(times[0])
    assert np.isinf(times[1:3]).all()
    assert np.isinf(conflict_time(pos, plan, radius_m=radius)).all()  # without it: nothing

