"""The planner's failure modes of issue 15, each on a hand-built scene or field: a staggered gate
passed without pinning, a crossing mover yielded to instead of waited for, a flickering risk that
does not toggle the speed profile, and the validity check of a learned forecast."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from frtools import constants as C
from frtools.core.scene import Obstacle, Scene, Segment
from frtools.logs import read_log, topics
from frtools.logs.reader import decode, decode_odometry
from frtools.planner.config import PlannerConfig, default_config
from frtools.planner.controller import PlannerController
from frtools.planner.motion import conflict_time, rollout
from frtools.planner.planner import FORWARD, PlannerState, decide
from frtools.planner.validity import FieldSource
from frtools.sim.episode import EpisodeOptions
from frtools.sim.record import record_scene

FAST = EpisodeOptions(depth=False)


def disc_ranges(centre: tuple[float, float], radius_m: float) -> np.ndarray:
    """(J,) ranges from the origin along the 90 bearings to a disc; R_MAX where a ray misses."""
    cx, cy = centre
    d = np.stack([np.cos(C.BEARINGS_RAD), np.sin(C.BEARINGS_RAD)], axis=-1)
    along = d @ np.array([cx, cy])
    miss2 = cx * cx + cy * cy - along**2
    inside = radius_m**2 - miss2
    hit = (inside >= 0.0) & (along > 0.0)
    r = along - np.sqrt(np.maximum(inside, 0.0))
    return np.where(hit, np.clip(r, 0.05, C.R_MAX), C.R_MAX)


def mover_forecast(start: tuple[float, float], velocity: tuple[float, float],
                   radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(current (J,), forecast (K, J)) of a disc moving at `velocity` from `start`, as the
    oracle casts it from the current pose."""
    cur = disc_ranges(start, radius_m)
    steps = [disc_ranges((start[0] + velocity[0] * k * C.DT, start[1] + velocity[1] * k * C.DT),
                         radius_m) for k in C.FUTURE_STEPS]
    return cur, np.stack(steps)


def run(scene: Scene, forecaster: str, out: Path) -> Path:
    return record_scene(scene=scene, robot="base", out_dir=out, seed=0, options=FAST,
                        controller=PlannerController(forecaster=forecaster))


def decisions(path: Path) -> list:
    log = read_log(path, topics_wanted=[topics.PLANNER])
    return [decode(p, "frtools_msgs/msg/PlannerDecision") for _, p in log.require(topics.PLANNER)]


# --- a staggered gate ----------------------------------------------------------------------------
def gate_scene() -> Scene:
    """A 3.6 m corridor with two staggered walls, each closing 2.1 m of it: the first from the
    right at x = 3 m (gap on the left), the second from the left at x = 5.8 m."""
    half, block, thick = 1.8, 2.1, 0.2
    walls = [Obstacle(id=i, shape="box", size=(13.0, thick, 1.0), x0=4.5, y0=s * (half + thick / 2),
                      role="wall") for i, s in enumerate((-1.0, 1.0))]
    gates = [Obstacle(id=2 + i, shape="box", size=(block, thick, 1.0), x0=x,
                      y0=s * (half - block / 2), yaw=math.pi / 2, role="wall")
             for i, (x, s) in enumerate(((3.0, -1.0), (5.8, 1.0)))]
    return Scene(scene_id="test-gate-0000", cohort="demo", split="train", index=0,
                 family="slalom", stratum="static", start=(0.0, 0.0, 0.0), goal=(9.0, 0.0),
                 obstacles=(*walls, *gates), seed=7, cruise_speed_mps=1.8)


@pytest.mark.parametrize("forecaster", ["persistence", "oracle"])
def test_a_staggered_gate_is_passed_without_pinning(tmp_path: Path, forecaster: str) -> None:
    path = run(gate_scene(), forecaster, tmp_path)
    log = read_log(path, topics_wanted=[topics.ODOM])
    outcome = log.outcome()
    assert outcome["completed"]
    assert not outcome["collided"]
    assert outcome["t_end"] < 11.0
    decs = decisions(path)
    # it seeks the gap before the wall: braking (stopped forward motion) on few ticks, never for
    # a second in a row, so the robot is not pinned against a wall
    braking = np.array([d.braking for d in decs])
    assert braking.mean() < 0.1
    longest = max((len(run) for run in "".join("b" if b else "." for b in braking).split(".")),
                  default=0)
    assert longest < 20
    # and it keeps moving: the goal distance falls by at least 0.5 m in every 2 s (a pinned robot
    # makes none)
    _, odom = decode_odometry(log.require(topics.ODOM))
    dist = np.hypot(odom[:, 0] - 9.0, odom[:, 1])
    every_2s = dist[:-100] - dist[100:]
    assert every_2s.min() > 0.5


# --- a crossing mover ----------------------------------------------------------------------------
def test_stopping_in_a_movers_path_is_a_conflict_and_leaving_it_is_not() -> None:
    cfg = default_config()
    # a 0.25 m disc 1.3 m to the front left, walking at 1.2 m/s toward where the robot is
    cur, fc = mover_forecast((0.9, 0.9), (-0.72, -0.96), 0.25)
    previous = np.array([1.0, 0.0, 0.0])
    stop, ahead = rollout(np.array([[0.0, 0.0], [1.0, 0.0]]), previous, config=cfg)
    times = conflict_time(np.stack([stop, ahead]), fc, radius_m=cfg.yielding.conflict_radius_m)
    np.testing.assert_allclose(times, [0.45, 0.35])  # stopping and going on both meet it
    right = rollout(np.array([0.707, -0.707]), previous, config=cfg)
    assert np.isinf(conflict_time(right, fc, radius_m=cfg.yielding.conflict_radius_m))
    d = decide(current=cur, forecast=fc, risk=1.0, risk_threshold=0.5, goal_body=(8.0, 0.0),
               state=PlannerState(command=previous), config=cfg)
    assert d.chosen < FORWARD  # it leaves the path to the right, away from the mover
    assert not d.conflict[d.chosen]
    assert d.command[1] < 0.0
    assert not d.braking


def crossing_scene() -> Scene:
    """A 0.45 m cylinder crossing the route from the right at 1 m/s, reaching it about when the
    robot does (the planner's closed-loop test scene)."""
    mover = Obstacle(id=0, shape="cylinder", size=(0.45, 1.0), x0=4.5, y0=-3.5, role="crossing",
                     segments=(Segment(t0_s=0.0, duration_s=12.0, vx_mps=0.0, vy_mps=1.0),))
    return Scene(scene_id="test-crossing-0000", cohort="demo", split="train", index=0,
                 family="crossing", stratum="dynamic", start=(0.0, 0.0, 0.0), goal=(9.0, 0.0),
                 obstacles=(mover,), seed=7, cruise_speed_mps=1.8)


def test_a_crossing_mover_is_yielded_to_without_being_hit(tmp_path: Path) -> None:
    path = run(crossing_scene(), "oracle", tmp_path)
    outcome = read_log(path).outcome()
    assert outcome["completed"]
    assert not outcome["collided"]
    assert outcome["min_clearance_m"] > 0.2
    decs = decisions(path)
    stopped = [d.vx < 0.05 and abs(d.vy) < 0.05 for d in decs[20:]]
    assert not any(stopped)  # it never waited in the mover's path
    assert not any(d.braking for d in decs)


# --- a flickering risk ---------------------------------------------------------------------------
def test_a_flickering_risk_does_not_toggle_the_speed_profile() -> None:
    cfg = default_config()
    field = np.full(C.J, 4.0)  # inside the 5 m gate, nothing near
    fc = np.repeat(field[None], C.K, axis=0)
    state = PlannerState()
    on, vx = [], []
    risks = [0.2] * 10 + [0.55, 0.45, 0.4, 0.58, 0.3, 0.52, 0.44, 0.35] * 5
    for risk in risks:
        d = decide(current=field, forecast=fc, risk=risk, risk_threshold=0.5,
                   goal_body=(20.0, 0.0), state=state, config=cfg)
        on.append(d.slow_profile)
        vx.append(d.command[0])
        state = d.next_state()
    on_arr = np.array(on)
    assert not on_arr[:10].any()
    assert on_arr[10:].all()  # one switch on, no release at the dips
    assert int(np.abs(np.diff(on_arr.astype(int))).sum()) == 1
    # the cap holds through every dip (the held level never falls below 0.4 here): no
    # re-acceleration toward the open-field 1.9 m/s
    cap = cfg.command_limits[0] * (1 - cfg.speed.risk_speed_slowdown * 0.4)
    assert max(vx[20:]) <= cap < cfg.command_limits[0] - 0.4
    # a risk that stays low releases it within half a second
    for _ in range(10):
        d = decide(current=field, forecast=fc, risk=0.0, risk_threshold=0.5,
                   goal_body=(20.0, 0.0), state=state, config=cfg)
        state = d.next_state()
    assert not state.slow_profile


# --- the validity check --------------------------------------------------------------------------
def wall(distance_m: float) -> np.ndarray:
    return np.minimum(distance_m / np.cos(C.BEARINGS_RAD), C.R_MAX)


def test_the_validity_check_rejects_a_forecast_that_disagrees_with_the_filter() -> None:
    cur = wall(2.0)
    filter_field = np.repeat(wall(1.9)[None], C.K, axis=0)  # the filter: the wall stays
    vanished = np.full((C.K, C.J), C.R_MAX)  # a forecast that loses the wall
    bad = decide(current=cur, forecast=vanished, risk=0.0, risk_threshold=0.5,
                 goal_body=(8.0, 0.0), reference=filter_field)
    assert bad.field_source is FieldSource.PERSISTENCE_INVALID
    assert not bad.used_forecast
    assert bad.disagreement_m > default_config().validity.disagreement_m
    # planned on the current field: the same decision as persistence
    persistence = decide(current=cur, forecast=np.repeat(cur[None], C.K, axis=0), risk=0.0,
                         risk_threshold=0.5, goal_body=(8.0, 0.0))
    np.testing.assert_allclose(bad.speed_bound_mps, persistence.speed_bound_mps)
    assert bad.record_fields()["field_source"] == "persistence_invalid"
    # an agreeing forecast is used, and beyond the gate nothing is checked
    good = decide(current=cur, forecast=filter_field, risk=0.0, risk_threshold=0.5,
                  goal_body=(8.0, 0.0), reference=filter_field)
    assert good.field_source is FieldSource.FORECAST
    assert good.disagreement_m == 0.0
    far = decide(current=np.full(C.J, C.R_MAX), forecast=vanished, risk=0.0, risk_threshold=0.5,
                 goal_body=(8.0, 0.0), reference=filter_field)
    assert far.field_source is FieldSource.PERSISTENCE_FAR
    assert math.isnan(far.disagreement_m)
    # unchecked forecasters (no reference) are planned on as they are
    unchecked = decide(current=cur, forecast=vanished, risk=0.0, risk_threshold=0.5,
                       goal_body=(8.0, 0.0))
    assert unchecked.field_source is FieldSource.FORECAST


# --- a crosser in front of a braking robot ------------------------------------------------------
def test_a_braking_slide_goes_behind_a_crosser_the_history_sees_moving() -> None:
    # persistence's forecast is static, so without the history the slide went around the
    # blocker's nearer end: the end it moves toward, and the robot slid along with it
    from frtools.planner.braking import DRIFT_MPS, block_drift

    poses = np.zeros((C.HISTORY, 3))
    for vy in (1.0, -1.0):
        # a 0.3 m disc 0.75 m ahead crossing at 1 m/s; the newest frame has it at y = 0
        history = np.stack([disc_ranges((0.75, vy * (k - C.HISTORY + 1) * C.DT), 0.3)
                            for k in range(C.HISTORY)])
        cur = history[-1]
        drift = block_drift(history, poses, FORWARD)
        # (the visible face's centre moves less than the disc's: the estimate reads 0.66 m/s)
        assert np.sign(drift) == np.sign(vy)
        assert DRIFT_MPS < abs(drift) <= 1.0
        d = decide(current=cur, forecast=np.repeat(cur[None], C.K, axis=0), risk=1.0,
                   risk_threshold=0.5, goal_body=(8.0, 0.0), history=history,
                   history_poses=poses)
        assert d.braking
        assert d.slide == -np.sign(vy)  # against its motion: behind it
    # a static wall seen while the robot walks forward, sidesteps and turns does not read as
    # a crosser (its own motion is taken out; what is left is the field's edge sweeping the wall)
    wall_x = 0.8
    walk = np.array([[0.08 * k, -0.02 * k, 0.01 * k] for k in range(C.HISTORY)])
    frames = []
    for x, _y, yaw in walk:  # an infinite wall: the sidestep does not change it
        ray = C.BEARINGS_RAD + yaw
        frames.append(np.minimum((wall_x + 0.32 - x) / np.cos(ray), C.R_MAX))
    assert abs(block_drift(np.stack(frames), walk, FORWARD)) < DRIFT_MPS / 2
    # nothing in the corridor: nothing to drift
    assert math.isnan(block_drift(np.full((C.HISTORY, C.J), C.R_MAX), poses, FORWARD))


def test_a_slide_that_follows_a_crosser_is_given_up_when_asked() -> None:
    # sliding left last tick while the blocker ahead drifts left too: kept by default (the
    # slide meets nothing), given up for the side behind it with leave_following_slide
    cfg = default_config()
    leave = dataclasses.replace(cfg, speed=dataclasses.replace(cfg.speed,
                                                               leave_following_slide=1.0))
    poses = np.zeros((C.HISTORY, 3))
    state = PlannerState(command=np.array([0.0, 0.8, 0.0]), slide=1.0)
    for vy, kept, left_alone in ((1.0, 1.0, -1.0), (-1.0, 1.0, 1.0)):
        history = np.stack([disc_ranges((0.75, vy * (k - C.HISTORY + 1) * C.DT), 0.3)
                            for k in range(C.HISTORY)])
        cur = history[-1]
        args = {"current": cur, "forecast": np.repeat(cur[None], C.K, axis=0), "risk": 1.0,
                "risk_threshold": 0.5, "goal_body": (8.0, 0.0), "history": history,
                "history_poses": poses, "state": state}
        by_default, asked = decide(**args, config=cfg), decide(**args, config=leave)
        assert by_default.braking
        assert asked.braking
        assert by_default.slide == kept
        # drifting left (vy > 0): the left slide follows it and goes; drifting right it is
        # already behind it and stays
        assert asked.slide == left_alone


def test_a_braking_slide_does_not_go_into_what_the_robot_passed() -> None:
    # a disc ahead brakes the robot; with nothing else the slide goes right (its rules' tie-break)
    ahead = disc_ranges((0.75, 0.0), 0.3)
    kwargs = dict(current=ahead, forecast=np.repeat(ahead[None], C.K, axis=0), risk=1.0,
                  risk_threshold=0.5, goal_body=(8.0, 0.0))
    free = decide(**kwargs)  # type: ignore[arg-type]
    assert free.braking
    assert free.slide == -1.0
    # a post remembered 0.5 m to the right, out of view: the slide goes left instead
    assert decide(**kwargs, remembered=np.array([[0.0, -0.5]])).slide == 1.0  # type: ignore[arg-type]
    # one on the left changes nothing, and with both sides taken the rules' side stands
    assert decide(**kwargs, remembered=np.array([[0.0, 0.5]])).slide == -1.0  # type: ignore[arg-type]
    both = np.array([[0.0, 0.5], [0.0, -0.5]])
    assert decide(**kwargs, remembered=both).slide == -1.0  # type: ignore[arg-type]


def test_a_braking_robot_backs_away_from_what_would_hit_it_whichever_way_it_slid() -> None:
    # a wide front (a crowd, a door) 0.55 m ahead, coming at the robot at 1 m/s: standing is hit
    # at 0.15 s and a slide as soon; backing away meets it later
    def front(x: float) -> np.ndarray:
        along = x / np.cos(C.BEARINGS_RAD)
        return np.where(np.abs(x * np.tan(C.BEARINGS_RAD)) <= 1.0, along, C.R_MAX)

    cur = front(0.55)
    forecast = np.stack([front(0.55 - 1.0 * k * C.DT) for k in C.FUTURE_STEPS])
    cfg = default_config()
    assert cfg.speed.backoff_mps > 0.0
    d = decide(current=cur, forecast=forecast, risk=1.0, risk_threshold=0.5,
               goal_body=(8.0, 0.0), config=cfg)
    assert d.braking
    assert d.slide == 0.0
    assert d.command[0] < 0.0  # backing, as fast as the rate limit allows from a stand
    assert d.command[0] == pytest.approx(-cfg.rate_limits.ax_decel * C.DT)
    assert d.command[1] == 0.0
    # it keeps backing, down to its backoff speed and no faster
    state = d.next_state()
    for _ in range(5):
        d = decide(current=cur, forecast=forecast, risk=1.0, risk_threshold=0.5,
                   goal_body=(8.0, 0.0), config=cfg, state=state)
        state = d.next_state()
    assert d.command[0] == pytest.approx(-cfg.speed.backoff_mps)
    # a planner that never backs away slides instead
    never = dataclasses.replace(cfg, speed=dataclasses.replace(cfg.speed, backoff_mps=0.0))
    d = decide(current=cur, forecast=forecast, risk=1.0, risk_threshold=0.5,
               goal_body=(8.0, 0.0), config=never)
    assert d.braking
    assert d.slide != 0.0
    assert d.command[0] == 0.0
    # a static wall at the same distance does not come nearer: the robot slides, it does not back
    d = decide(current=cur, forecast=np.repeat(cur[None], C.K, axis=0), risk=1.0,
               risk_threshold=0.5, goal_body=(8.0, 0.0), config=cfg)
    assert d.braking
    assert d.slide != 0.0
    assert d.command[0] >= 0.0


# --- a legged robot's smallest walking speed ----------------------------------------------------
def test_a_braking_slide_is_never_slower_than_the_robot_walks() -> None:
    # go1's policy stands still at a planar command below about 0.3 m/s: a 0.3 m/s braking
    # slide left it in front of the wall (frtools/sim/go1.py MIN_WALK_MPS)
    from frtools.sim.go1 import COMMAND_LIMIT, MIN_WALK_MPS

    limits = (float(COMMAND_LIMIT[0]), float(COMMAND_LIMIT[1]), float(COMMAND_LIMIT[2]))
    shipped = default_config()
    # a slide slower than the robot walks (the shipped one is faster)
    paper = dataclasses.replace(shipped,
                                speed=dataclasses.replace(shipped.speed, brake_yield_mps=0.3))
    go1 = paper.for_robot(limits, min_walk_mps=MIN_WALK_MPS)
    assert go1.min_walk_mps == MIN_WALK_MPS > paper.speed.brake_yield_mps
    cur = wall(0.45)  # a wall across the field, inside the 0.58 m braking distance
    fc = np.repeat(cur[None], C.K, axis=0)
    slides = []
    for cfg in (paper, go1):
        state = PlannerState()
        for _ in range(10):  # the rate limits reach the slide within 0.2 s
            d = decide(current=cur, forecast=fc, risk=1.0, risk_threshold=0.5,
                       goal_body=(8.0, 0.0), state=state, config=cfg)
            assert d.braking
            state = d.next_state()
        assert d.command[0] == 0.0
        slides.append(abs(float(d.command[1])))
        # every candidate speed is standing still or at least the walking speed
        bounds = d.speed_bound_mps
        assert ((bounds == 0.0) | (bounds >= cfg.min_walk_mps)).all()
    assert slides == pytest.approx([paper.speed.brake_yield_mps, MIN_WALK_MPS])
    # a slide faster than the walking speed is left as it is
    assert shipped.speed.brake_yield_mps > MIN_WALK_MPS
    state = PlannerState()
    fast = shipped.for_robot(limits, min_walk_mps=MIN_WALK_MPS)
    for _ in range(10):
        d = decide(current=cur, forecast=fc, risk=1.0, risk_threshold=0.5, goal_body=(8.0, 0.0),
                   state=state, config=fast)
        state = d.next_state()
    assert abs(float(d.command[1])) == pytest.approx(shipped.speed.brake_yield_mps)
    # and a robot that cannot sidestep that fast slides at its own lateral limit (go2: 0.5 m/s),
    # the speed its slides are rolled out at too
    narrow = shipped.for_robot((1.2, 0.5, 1.0))
    state = PlannerState()
    for _ in range(10):
        d = decide(current=cur, forecast=fc, risk=1.0, risk_threshold=0.5, goal_body=(8.0, 0.0),
                   state=state, config=narrow)
        state = d.next_state()
    assert abs(float(d.command[1])) == pytest.approx(0.5)


def test_a_candidate_slower_than_the_robot_walks_is_planned_standing_or_walking() -> None:
    go1 = default_config().for_robot(None, min_walk_mps=0.4)
    # a wall 0.7 m ahead: the speed it leaves is below walking pace on every heading
    cur = wall(0.7)
    fc = np.repeat(cur[None], C.K, axis=0)
    plain = decide(current=cur, forecast=fc, risk=0.0, risk_threshold=0.5, goal_body=(8.0, 0.0))
    legged = decide(current=cur, forecast=fc, risk=0.0, risk_threshold=0.5,
                    goal_body=(8.0, 0.0), config=go1)
    # (the speed of each heading's best candidate: its bound, half of it, or standing)
    bound = plain.speed_bound_mps
    assert ((bound > 0.0) & (bound < 0.4)).all()
    assert set(np.round(legged.speed_bound_mps, 9)) == {0.0, 0.4}
    assert legged.speed_bound_mps[FORWARD] == 0.4  # 0.33 m/s goes up to walking pace
    # further away nothing is below walking pace, and nothing changes
    far = wall(1.3)
    fc = np.repeat(far[None], C.K, axis=0)
    np.testing.assert_array_equal(
        decide(current=far, forecast=fc, risk=0.0, risk_threshold=0.5, goal_body=(8.0, 0.0),
               config=go1).command,
        decide(current=far, forecast=fc, risk=0.0, risk_threshold=0.5,
               goal_body=(8.0, 0.0)).command)


# --- normalisers from the robot's own limits -----------------------------------------------------
def test_goal_progress_is_normalised_by_the_robots_own_speed_limit() -> None:
    open_field = np.full(C.J, C.R_MAX)
    fc = np.repeat(open_field[None], C.K, axis=0)
    paper = default_config()
    slow = paper.for_robot((1.2, 0.5, 1.0))
    utilities = []
    for cfg in (paper, slow):
        cruising = PlannerState(command=np.array([cfg.command_limits[0], 0.0, 0.0]))
        d = decide(current=open_field, forecast=fc, risk=0.0, risk_threshold=0.5,
                   goal_body=(20.0, 0.0), state=cruising, config=cfg)
        assert d.chosen == FORWARD
        assert d.command[0] == pytest.approx(cfg.command_limits[0])
        utilities.append(d.utility[FORWARD])
    # full speed toward the goal is worth the same to a 1.2 m/s robot as to a 1.9 m/s one
    assert utilities[1] == pytest.approx(utilities[0])


def test_conflict_time_is_the_first_step_whose_points_reach_the_footprint() -> None:
    # the pairwise test after the reach pruning and the first-step argmax equals the brute-force
    # definition: every candidate against every obstacle point at its own step
    cfg = default_config()
    radius = cfg.yielding.conflict_radius_m
    rng = np.random.default_rng(5)
    plan = rng.uniform(0.6, 2.0, size=(C.K, C.J))
    plan[rng.random((C.K, C.J)) < 0.9] = C.R_MAX
    targets = np.concatenate([rng.uniform(-1.0, 1.9, size=(30, 2)), np.zeros((1, 2))])
    pos = rollout(targets, [0.8, 0.0, 0.0], config=cfg)  # (31, K, 2)
    px = plan * np.cos(C.BEARINGS_RAD)
    py = plan * np.sin(C.BEARINGS_RAD)
    d2 = (px[None] - pos[..., 0:1]) ** 2 + (py[None] - pos[..., 1:2]) ** 2  # (31, K, J)
    hit = ((d2 <= radius * radius) & (plan < C.R_MAX - 1e-3)).any(axis=-1)  # (31, K)
    brute = np.where(hit.any(axis=1), (hit.argmax(axis=1) + 1) * C.DT, np.inf)
    times = conflict_time(pos, plan, radius_m=radius)
    assert np.isinf(times).any()
    assert len(set(times[np.isfinite(times)])) > 1
    np.testing.assert_allclose(times, brute, rtol=0, atol=1e-12)


# --- a jittering rollout -------------------------------------------------------------------------
def test_a_rollout_jittering_at_its_late_steps_does_not_switch_heading_every_tick() -> None:
    # a static wall 3 m ahead whose forecast's steps 4-10 jitter by 0.2 m tick to tick (a Kalman
    # rollout's five-frame velocity noise): the switch cost keeps the heading; with the old,
    # smaller cost the same jitter switches it every few ticks
    base = default_config()
    wall = np.minimum(3.0 / np.maximum(np.cos(C.BEARINGS_RAD), 1e-3), C.R_MAX)

    def switches(cfg: PlannerConfig) -> int:
        rng = np.random.default_rng(3)
        state, count = PlannerState(command=np.array([1.0, 0.0, 0.0])), 0
        for _ in range(60):
            fc = np.tile(wall, (C.K, 1))
            fc[3:] += rng.normal(0.0, 0.2, size=(C.K - 3, C.J))
            d = decide(current=wall, forecast=np.clip(fc, 0.05, C.R_MAX), risk=0.0,
                       risk_threshold=0.5, goal_body=(8.0, 0.5), state=state, config=cfg)
            count += d.chosen != state.heading
            state = d.next_state()
        return count

    old = dataclasses.replace(base, utility=dataclasses.replace(base.utility, w_switch=0.05))
    assert switches(base) <= 1
    assert switches(old) >= 8
