"""Committing to a heading (frtools.planner.hysteresis.commit_heading): a heading that wins one
tick only is a flicker, one that must be left is left at once."""

from __future__ import annotations

import dataclasses

import numpy as np

from frtools import constants as C
from frtools.planner.config import default_config
from frtools.planner.hysteresis import NO_PENDING, commit_heading
from frtools.planner.planner import FORWARD, PlannerState, decide


def test_a_heading_that_wins_one_tick_only_is_not_taken() -> None:
    # previous 5; 8 wins one tick, then 5 again: the robot never leaves 5
    heading, pending = commit_heading(8, 5, NO_PENDING, leave_now=False, confirm=True)
    assert (heading, pending) == (5, 8)
    assert commit_heading(5, heading, pending, leave_now=False, confirm=True) == (5, NO_PENDING)
    # the second tick running that 5 is not the best, the best is taken (whichever it is now)
    assert commit_heading(7, 5, 8, leave_now=False, confirm=True) == (7, NO_PENDING)
    # a heading that must be left is left at once; without confirm always the argmax
    assert commit_heading(8, 5, NO_PENDING, leave_now=True, confirm=True) == (8, NO_PENDING)
    assert commit_heading(8, 5, NO_PENDING, leave_now=False, confirm=False) == (8, NO_PENDING)


def test_the_planner_holds_its_heading_through_a_one_tick_flicker_of_the_forecast() -> None:
    cfg = default_config()
    confirming = dataclasses.replace(
        cfg, utility=dataclasses.replace(cfg.utility, confirm_switch=1.0))
    field = np.full(C.J, 4.0)  # inside the 5 m gate, nothing near
    steady = np.repeat(field[None], C.K, axis=0)
    # for one tick the forecast's last three steps close the centre to 2 m (no proximity, no
    # conflict within reach: a late-step jitter of the kind a Kalman rollout shows)
    flicker = steady.copy()
    flicker[7:, 35:55] = 2.0
    chosen = {}
    for name, config in (("argmax", cfg), ("confirm", confirming)):
        state, out = PlannerState(), []
        for forecast in [steady] * 5 + [flicker] + [steady] * 5:
            d = decide(current=field, forecast=forecast, risk=0.0, risk_threshold=0.5,
                       goal_body=(20.0, 0.0), state=state, config=config)
            out.append(d.chosen)
            state = d.next_state()
        chosen[name] = out
    assert chosen["argmax"][:5] == [FORWARD] * 5
    assert chosen["argmax"][5] < FORWARD  # the paper's argmax turns away for the flicker
    assert chosen["confirm"] == [FORWARD] * 11  # held through it
