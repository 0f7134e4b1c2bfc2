"""Benchmark of `frtools record`: simulated seconds per wall second with depth on, for the
`base`, `go2` and `go1` robots, and the cost of logging as the ratio of a recorded episode to a
bare episode doing the same stepping, ray casting and control without writing a log.

Runs in one process on one thread (one core; not pinned, since pinning to a busy core of a
shared machine measures the other load). Prints one JSON object. Targets (issue 2): base >= 30x
real time, go2 >= 5x (go1 too), logging overhead <= 1.3x. Each figure is the best of a few
interleaved repeats, so that load from other processes on the machine inflates neither side of a
ratio.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from frtools.sim.controllers import GoalSeek
from frtools.sim.episode import EpisodeOptions, run_episode
from frtools.sim.record import record_scene
from frtools.sim.robots import make_robot
from frtools.sim.scenes import make_scene
from frtools.sim.sensors import GeometryRanges

SCENES = {"base": [("demo", "bench", 0), ("demo", "bench", 1)], "go2": [("demo", "bench", 3)],
          "go1": [("demo", "bench", 3)]}
REPEATS = 3
TARGETS = {"base_realtime_factor": 30.0, "go2_realtime_factor": 5.0, "go1_realtime_factor": 5.0,
           "logging_overhead": 1.3}


def _bare(scene, robot: str) -> tuple[float, float]:
    """(simulated s, wall s) of an episode without a log."""
    t0 = time.perf_counter()
    result = run_episode(scene=scene, robot=make_robot(robot), controller=GoalSeek(), seed=0,
                         ranges_source=GeometryRanges(), options=EpisodeOptions(depth=True))
    return result.outcome["t_end"], time.perf_counter() - t0


def _recorded(scene, robot: str, out: Path) -> tuple[float, float]:
    """(simulated s, wall s) of the same episode recorded with every topic."""
    t0 = time.perf_counter()
    path = record_scene(scene=scene, robot=robot, controller=GoalSeek(), out_dir=out, seed=0)
    wall = time.perf_counter() - t0
    from frtools.logs import read_log

    return read_log(path).outcome()["t_end"], wall


def _depth_frame_ms() -> float:
    """Best time of one 160 x 90 depth frame with 30 cylinders in view, 1.5-6 m ahead: a
    load indicator for this run (1.7 ms was measured for a 30-obstacle scene on a quiet
    2-core machine)."""
    import numpy as np

    from frtools.core.scene import Obstacle, Scene
    from frtools.sim.sensors import DepthCamera
    from frtools.sim.world import build_world

    gen = np.random.default_rng(0)
    obstacles = tuple(Obstacle(id=i, shape="cylinder", size=(0.3, 1.0),
                               x0=float(gen.uniform(1.5, 6.0)), y0=float(gen.uniform(-3, 3)))
                      for i in range(30))
    scene = Scene(scene_id="bench-0000", cohort="demo", split="bench", index=0,
                  family="static_sparse", stratum="static", start=(0.0, 0.0, 0.0),
                  goal=(8.0, 0.0), obstacles=obstacles, seed=0, cruise_speed_mps=1.8)
    camera = DepthCamera(build_world(scene, make_robot("base")))
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(20):
            camera.render()
        best = min(best, (time.perf_counter() - t0) / 20)
    return best * 1e3


def main() -> int:
    report: dict[str, object] = {"threads": 1, "repeats": REPEATS}
    depth_ms = _depth_frame_ms()
    # The floor measured on a quiet 2-core machine was 1.7 ms; a slower frame here
    # means the machine is loaded, and the real-time factors are low by about that much.
    report["depth_frame_ms"] = round(depth_ms, 3)
    report["depth_floor_slowdown_vs_1.7ms"] = round(depth_ms / 1.7, 2)
    overheads = []
    with tempfile.TemporaryDirectory() as tmp:
        for robot, ids in SCENES.items():
            try:
                make_robot(robot)
            except Exception as err:  # a legged robot's package missing: report the rest
                report[robot] = {"skipped": f"{type(err).__name__}: {err}"}
                continue
            sim = bare_wall = rec_wall = 0.0
            for cohort, split, index in ids:
                scene = make_scene(cohort, split, index, robot=robot)
                best_bare, best_rec = float("inf"), float("inf")
                for _ in range(REPEATS):
                    s_bare, w_bare = _bare(scene, robot)
                    s_rec, w_rec = _recorded(scene, robot, Path(tmp))
                    if s_bare != s_rec:
                        raise SystemExit(f"{scene.scene_id}: recorded and bare episodes differ")
                    best_bare, best_rec = min(best_bare, w_bare), min(best_rec, w_rec)
                sim += s_bare
                bare_wall += best_bare
                rec_wall += best_rec
            overheads.append(rec_wall / bare_wall)
            report[robot] = {
                "scenes": [f"{c}-{s}-{i:04d}" for c, s, i in ids],
                "simulated_s": round(sim, 3),
                "record_realtime_factor": round(sim / rec_wall, 2),
                "bare_realtime_factor": round(sim / bare_wall, 2),
                "logging_overhead": round(rec_wall / bare_wall, 3),
            }
    report["logging_overhead"] = round(max(overheads), 3) if overheads else None
    report["targets"] = TARGETS
    json.dump(report, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
