"""Scenes are pure functions of (cohort, split, index), round-trip through JSON, and their
crossings really meet a robot driving the route at the cohort's cruise speed."""

from __future__ import annotations

import numpy as np
import pytest

from frtools.core.scene import Scene
from frtools.errors import SceneError
from frtools.sim.scenes import STRATA, cohort_size, get_cohort, make_scene, strata_order


def test_same_arguments_give_the_same_scene() -> None:
    a = make_scene("demo", "train", 3)
    b = make_scene("demo", "train", 3)
    assert a == b
    assert a.to_json() == b.to_json()


def test_scenes_differ_across_splits_cohorts_and_indices() -> None:
    base = make_scene("paper", "val", 1)
    others = [make_scene("paper", "train", 1), make_scene("paper", "bench", 1),
              make_scene("paper", "tune", 1),
              make_scene("demo", "val", 1), make_scene("paper", "val", 2)]
    for other in others:
        assert other.seed != base.seed
        assert other.obstacles != base.obstacles
        assert other.goal != base.goal


def test_tune_scenes_are_none_of_the_bench_or_training_scenes() -> None:
    # Planner values are chosen on tune; a tune scene equal to a bench scene would leak the bench.
    others = {make_scene("paper", split, i).obstacles for split in ("train", "val", "bench")
              for i in range(cohort_size("paper", split))}
    tune = [make_scene("paper", "tune", i) for i in range(cohort_size("paper", "tune"))]
    assert not {scene.obstacles for scene in tune} & others
    assert {scene.split for scene in tune} == {"tune"}


def test_json_round_trip_is_exact() -> None:
    for index in range(cohort_size("demo", "bench")):
        scene = make_scene("demo", "bench", index)
        again = Scene.from_json(scene.to_json())
        assert again == scene
        assert again.obstacle_states(2.5) == scene.obstacle_states(2.5)


def test_paper_cohort_sizes_and_strata_follow_the_paper() -> None:
    expected = {"train": (414, 240, 160), "val": (52, 30, 20), "tune": (20, 20, 20),
                "bench": (20, 20, 20)}
    for split, counts in expected.items():
        order = strata_order("paper", split)
        assert len(order) == cohort_size("paper", split) == sum(counts)
        assert tuple(order.count(s) for s in STRATA) == counts
    # A prefix of a split is a mixture, so `--scenes 0:20` samples every stratum.
    assert set(strata_order("paper", "train")[:20]) == set(STRATA)


def test_families_match_their_stratum_and_shapes_cover_cylinders_boxes_walls() -> None:
    roles, shapes = set(), set()
    for index in range(60):
        scene = make_scene("paper", "bench", index)
        family = {"static": ("static_sparse", "slalom"), "dynamic": ("crossing",),
                  "high_dynamic": ("high_dynamic",)}[scene.stratum]
        assert scene.family in family
        moving = [ob for ob in scene.obstacles if ob.segments]
        assert bool(moving) == (scene.stratum != "static")
        assert all(ob.role == "crossing" for ob in moving)
        roles |= {ob.role for ob in scene.obstacles}
        shapes |= {ob.shape for ob in scene.obstacles}
        start = np.array(scene.start[:2])
        for state in scene.obstacle_states(0.0):
            assert np.hypot(state["x"] - start[0], state["y"] - start[1]) > 0.8
    assert roles == {"static", "wall", "crossing"}
    assert shapes == {"cylinder", "box"}


def _route_meetings(scene: Scene) -> list[tuple[float, float]]:
    """For each crossing mover: (time it crosses the route line, nominal robot arrival there)."""
    start, goal = np.array(scene.start[:2]), np.array(scene.goal)
    u = (goal - start) / np.linalg.norm(goal - start)
    normal = np.array([-u[1], u[0]])
    out = []
    for ob in scene.obstacles:
        if ob.role != "crossing":
            continue
        (seg,) = ob.segments
        p0 = np.array([ob.x0, ob.y0]) - start
        v = np.array([seg.vx_mps, seg.vy_mps])
        t_cross = seg.t0_s + -(p0 @ normal) / (v @ normal)  # signed distance reaches 0
        along = (p0 + v * (t_cross - seg.t0_s)) @ u
        out.append((float(t_cross), float(scene.nominal_arrival_s(along))))
    return out


@pytest.mark.parametrize("robot", [None, "go2"])
def test_crossings_meet_the_nominal_robot(robot: str | None) -> None:
    cruise = get_cohort("paper").cruise_speed(robot)
    meetings = []
    for index in range(60):
        scene = make_scene("paper", "bench", index, robot=robot)
        assert scene.cruise_speed_mps == cruise
        meetings += _route_meetings(scene)
    assert len(meetings) > 40
    gaps = np.array([abs(t - nominal) for t, nominal in meetings])
    # Within the configured arrival jitter plus the small lateral offset of the crossing point.
    assert gaps.max() < 0.9
    assert np.median(gaps) < 0.35


def test_go2_cruise_speed_retimes_crossings_without_moving_the_layout() -> None:
    fast = make_scene("paper", "bench", 1)
    slow = make_scene("paper", "bench", 1, robot="go2")
    assert fast.stratum != "static"
    assert (fast.cruise_speed_mps, slow.cruise_speed_mps) == (1.8, 1.2)
    assert fast.goal == slow.goal
    assert [ob.size for ob in fast.obstacles] == [ob.size for ob in slow.obstacles]
    fast_go = [ob.segments[0].t0_s for ob in fast.obstacles if ob.segments]
    slow_go = [ob.segments[0].t0_s for ob in slow.obstacles if ob.segments]
    assert all(s > f for f, s in zip(fast_go, slow_go, strict=True) if s > 0)


@pytest.mark.parametrize(("args", "message"), [
    (("nope", "train", 0), "unknown cohort 'nope'"),
    (("demo", "test", 0), "unknown split 'test'"),
    (("demo", "train", 12), "scene index 12 out of range for demo/train (12 scenes: 0..11)"),
    (("demo", "train", -1), "scene index -1 out of range"),
])
def test_bad_scene_requests_name_the_problem(args: tuple[str, str, int], message: str) -> None:
    with pytest.raises(SceneError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_scene(*args)
