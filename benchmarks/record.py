"""Benchmark of `frtools record`: simulated seconds per second with depth on, for the `base`,
`go2` and `go1` robots (go1 also with the planner on the persistence forecaster, `go1_planner`,
what the paper's pipeline records most); the cost of logging as the ratio of a recorded episode
to a bare episode doing the same stepping, ray casting and control without writing a log; and the
cost of a depth frame against a bare `mujoco.mj_multiRay` of the same 14,400 rays in the same state.

Runs in one process on one thread (one core; not pinned, since pinning to a busy core of a
shared machine measures the other load). Prints one JSON object. Targets (issues 2 and 14):
base >= 30x real time, go2 >= 5x, go1 >= 15x with depth, logging overhead <= 1.3x, a depth frame
<= 1.5x the bare mj_multiRay of its rays. Each episode figure is the best of a few interleaved
repeats, so that load from other processes inflates neither side of a ratio; the real-time
factors are given on wall time (the targets) and on this process's CPU time (less sensitive to a
busy machine, still slowed by one sharing the core's caches). `load_average` says how busy the
machine was; the wall figures mean what the targets mean only on a quiet one. Robots, controllers
and ONNX sessions are made outside the timed region, and one untimed episode of each robot and
controller runs first (a process's first episode costs about twice a later one: the robot model
prepared once, the policy's first runs, lazy imports): the figures are the episode's.
`record_cpu_spread` is the slowest recorded repeat's CPU time over the fastest: a sustained load
(another process on the other core, sharing the caches) slows every repeat alike, so that the
best-of figures of two runs can differ by far more than this spread within one run (the same
go1 episode took 0.55 s of CPU on a quiet machine and 1.05 s at a load average of 12 on two cores).

Depth frames (`depth_frame`): every frame of the go1 episode, replayed in its own state by a sink
that renders it (the analytic caster, frtools/sim/raycast.py) and casts the same rays through
mj_multiRay, best of a few of each per frame; and the old stress frame, 30 cylinders 1.5-6 m
ahead seen by the base robot.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco
import numpy as np

from frtools.core.control import Controller
from frtools.sim.controllers import GoalSeek, make_controller
from frtools.sim.episode import EpisodeOptions, Frame, run_episode
from frtools.sim.record import plan_within, record_scene
from frtools.sim.robots import make_robot
from frtools.sim.scenes import make_scene
from frtools.sim.sensors import SCENE_GROUPS, DepthCamera, GeometryRanges
from frtools.sim.world import ContactEvent, World

SCENES = {"base": [("demo", "bench", 0), ("demo", "bench", 1)], "go2": [("demo", "bench", 3)],
          "go1": [("demo", "bench", 3)], "go1_planner": [("demo", "bench", 3)]}
"""Robots (and go1 again with the planner on the persistence forecaster, what the paper's
pipeline records most) and the scenes of each."""
ROBOT = {"go1_planner": "go1"}
CONTROLLER = {"go1_planner": ("planner", "persistence")}
REPEATS = 3
FRAME_REPEATS = 3
TARGETS = {"base_realtime_factor": 30.0, "go2_realtime_factor": 5.0, "go1_realtime_factor": 15.0,
           "logging_overhead": 1.3, "depth_frame_vs_multiray": 1.5}


def _clocks() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _controller(entry: str) -> Controller:
    name, forecaster = CONTROLLER.get(entry, ("goal_seek", None))
    return make_controller(name, forecaster=forecaster)


def _bare(scene: Any, robot: str, entry: str) -> tuple[float, float, float]:
    """(simulated s, wall s, CPU s) of an episode without a log."""
    controller = _controller(entry)
    loco = make_robot(robot)
    plan_within(controller, loco)  # as record_scene does
    w0, c0 = _clocks()
    result = run_episode(scene=scene, robot=loco, controller=controller, seed=0,
                         ranges_source=GeometryRanges(), options=EpisodeOptions(depth=True))
    w1, c1 = _clocks()
    return result.outcome["t_end"], w1 - w0, c1 - c0


def _recorded(scene: Any, robot: str, entry: str, out: Path) -> tuple[float, float, float]:
    """(simulated s, wall s, CPU s) of the same episode recorded with every topic."""
    controller = _controller(entry)
    loco = make_robot(robot)
    w0, c0 = _clocks()
    path = record_scene(scene=scene, robot=loco, controller=controller, out_dir=out, seed=0)
    w1, c1 = _clocks()
    from frtools.logs import read_log

    outcome = read_log(path).outcome()
    assert outcome is not None
    return outcome["t_end"], w1 - w0, c1 - c0


class _FrameTimer:
    """An EpisodeSink that, at every frame, times the depth frame and a bare mj_multiRay of the
    same rays in the state the frame was taken in (best of FRAME_REPEATS each)."""

    def __init__(self) -> None:
        self.render_s: list[float] = []
        self.multiray_s: list[float] = []
        self._camera: DepthCamera | None = None
        self._world: World | None = None

    def begin(self, world: World) -> None:
        self._world = world
        self._camera = DepthCamera(world)
        self._geomid = np.empty(self._camera.width * self._camera.height, dtype=np.int32)
        self._dist = np.empty(len(self._geomid))

    def frame(self, frame: Frame) -> None:
        self.time_now()

    def time_now(self) -> None:
        """Time the frame of the world's state now."""
        assert self._camera is not None
        assert self._world is not None
        camera, world = self._camera, self._world
        pnt, vec = camera.rays()
        pnt, flat = pnt.copy(), vec.reshape(-1).copy()
        best_render = best_ray = float("inf")
        for _ in range(FRAME_REPEATS):
            t0 = time.perf_counter()
            camera.render()
            t1 = time.perf_counter()
            mujoco.mj_multiRay(world.model, world.data, pnt, flat, SCENE_GROUPS, 1, -1,
                               self._geomid, self._dist, None, len(self._dist),
                               camera.cutoff_m)
            t2 = time.perf_counter()
            best_render, best_ray = min(best_render, t1 - t0), min(best_ray, t2 - t1)
        self.render_s.append(best_render)
        self.multiray_s.append(best_ray)

    def odom(self, t_ns: int, pose: Any, twist: Any, z: float) -> None:
        """Not timed."""

    def contact(self, event: ContactEvent) -> None:
        """Not timed."""


def _episode_frames(scene: Any, robot: str) -> dict[str, Any]:
    timer = _FrameTimer()
    run_episode(scene=scene, robot=make_robot(robot), controller=GoalSeek(), seed=0,
                ranges_source=GeometryRanges(), sink=timer, options=EpisodeOptions(depth=True))
    render, ray = np.array(timer.render_s), np.array(timer.multiray_s)
    return {"frames": len(render), "render_ms_mean": round(float(render.mean()) * 1e3, 3),
            "multiray_ms_mean": round(float(ray.mean()) * 1e3, 3),
            "ratio": round(float(render.sum() / ray.sum()), 3),
            "worst_frame_ratio": round(float((render / ray).max()), 3)}


def _stress_frame() -> dict[str, Any]:
    """One 160 x 90 frame with 30 cylinders in view, 1.5-6 m ahead, of the base robot."""
    from frtools.core.scene import Obstacle, Scene
    from frtools.sim.world import build_world

    gen = np.random.default_rng(0)
    obstacles = tuple(Obstacle(id=i, shape="cylinder", size=(0.3, 1.0),
                               x0=float(gen.uniform(1.5, 6.0)), y0=float(gen.uniform(-3, 3)))
                      for i in range(30))
    scene = Scene(scene_id="bench-0000", cohort="demo", split="bench", index=0,
                  family="static_sparse", stratum="static", start=(0.0, 0.0, 0.0),
                  goal=(8.0, 0.0), obstacles=obstacles, seed=0, cruise_speed_mps=1.8)
    world = build_world(scene, make_robot("base"))
    timer = _FrameTimer()
    timer.begin(world)
    for _ in range(20):
        timer.time_now()
    render, ray = min(timer.render_s), min(timer.multiray_s)
    return {"render_ms": round(render * 1e3, 3), "multiray_ms": round(ray * 1e3, 3),
            "ratio": round(render / ray, 3)}


def main() -> int:
    report: dict[str, object] = {"threads": 1, "repeats": REPEATS,
                                 "load_average": [round(x, 2) for x in os.getloadavg()]}
    overheads = []
    with tempfile.TemporaryDirectory() as tmp:
        for entry, ids in SCENES.items():
            robot = ROBOT.get(entry, entry)
            try:
                make_robot(robot)
            except Exception as err:  # a legged robot's package missing: report the rest
                report[entry] = {"skipped": f"{type(err).__name__}: {err}"}
                continue
            sim = 0.0
            walls = {"bare": 0.0, "rec": 0.0}
            cpus = {"bare": 0.0, "rec": 0.0}
            rec_cpus: list[float] = []
            for cohort, split, index in ids:
                scene = make_scene(cohort, split, index, robot=robot)
                if not sim:  # untimed: the first episode's one-off costs
                    _bare(scene, robot, entry)
                best = {"bare": (float("inf"), float("inf")), "rec": (float("inf"), float("inf"))}
                for _ in range(REPEATS):
                    s_bare, w_bare, c_bare = _bare(scene, robot, entry)
                    s_rec, w_rec, c_rec = _recorded(scene, robot, entry, Path(tmp))
                    if s_bare != s_rec:
                        raise SystemExit(f"{scene.scene_id}: recorded and bare episodes differ")
                    best["bare"] = (min(best["bare"][0], w_bare), min(best["bare"][1], c_bare))
                    best["rec"] = (min(best["rec"][0], w_rec), min(best["rec"][1], c_rec))
                    rec_cpus.append(c_rec)
                sim += s_bare
                for kind in ("bare", "rec"):
                    walls[kind] += best[kind][0]
                    cpus[kind] += best[kind][1]
            overheads.append(walls["rec"] / walls["bare"])
            report[entry] = {
                "controller": "-".join(c for c in CONTROLLER.get(entry, ("goal_seek",)) if c),
                "scenes": [f"{c}-{s}-{i:04d}" for c, s, i in ids],
                "simulated_s": round(sim, 3),
                "record_realtime_factor": round(sim / walls["rec"], 2),
                "bare_realtime_factor": round(sim / walls["bare"], 2),
                "logging_overhead": round(walls["rec"] / walls["bare"], 3),
                "record_realtime_factor_cpu": round(sim / cpus["rec"], 2),
                "logging_overhead_cpu": round(cpus["rec"] / cpus["bare"], 3),
                "record_cpu_spread": round(max(rec_cpus) / min(rec_cpus), 3),
            }
    report["logging_overhead"] = round(max(overheads), 3) if overheads else None
    frames: dict[str, Any] = {"stress_30_cylinders": _stress_frame()}
    go1 = report.get("go1")
    if isinstance(go1, dict) and "skipped" not in go1:
        cohort, split, index = SCENES["go1"][0]
        frames["go1_episode"] = _episode_frames(make_scene(cohort, split, index, robot="go1"),
                                                "go1")
    report["depth_frame"] = frames
    report["targets"] = TARGETS
    json.dump(report, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
