"""Benchmark of the locomotion layer for every robot (base, go2, go1) at the paper's envelope.

Prints one JSON object with, per robot:
- `tracking`: steady tracking at commands across the envelope (forward 0.5-1.9 m/s, lateral
  0.8 m/s, yaw 1.2 rad/s, combined): the mean (vx, vy, wz) over seconds 3-6 of a walk from a
  stand, and the error |mean - command| per axis against the command asked for (not the robot's
  clipped one, so a robot that cannot follow it shows it);
- `step_to_90pct_s`: seconds from a stand until the forward speed (mean over the last 0.1 s)
  first reaches 90 % of a 1.9 m/s step command (null if it never does in 4 s);
- `falls`: episodes that fell out of `--episodes` (default 50) of 15 s each, under random step
  commands held 0.25 s each, uniform over vx 0-1.9 m/s, vy +-0.8 m/s, wz +-1.2 rad/s (the seed
  gives the commands; the fall is the robot's own, through the episode's contact monitor);
- `realtime_factor`: simulated s per wall s of a goal-seeking episode (demo bench scene 3) with
  and without the depth camera, one thread.

The fall episodes run in a process pool (`--workers`, default 2). Targets for go1: 0 falls and a
steady forward error of at most 0.05 m/s at 1.9 m/s.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from frtools.core.scene import Scene
from frtools.sim.controllers import GoalSeek
from frtools.sim.episode import EpisodeOptions, run_episode
from frtools.sim.locomotion import CONTROL_DT
from frtools.sim.robots import make_robot
from frtools.sim.scenes import make_scene
from frtools.sim.sensors import GeometryRanges
from frtools.sim.world import World, build_world

ROBOTS = ("base", "go2", "go1")
COMMANDS = {
    "forward_0.5": (0.5, 0.0, 0.0), "forward_1.0": (1.0, 0.0, 0.0),
    "forward_1.5": (1.5, 0.0, 0.0), "forward_1.9": (1.9, 0.0, 0.0),
    "lateral_0.8": (0.0, 0.8, 0.0), "yaw_1.2": (0.0, 0.0, 1.2),
    "combined_1.5_0.8": (1.5, 0.8, 0.0), "combined_1.5_0.8_1.2": (1.5, 0.8, 1.2),
    "combined_1.9_0.8_1.2": (1.9, 0.8, 1.2),
}
ENVELOPE_LO = np.array([0.0, -0.8, -1.2])
ENVELOPE_HI = np.array([1.9, 0.8, 1.2])
STEPS_PER_S = round(1.0 / CONTROL_DT)
TARGETS = {"go1_falls": 0, "go1_forward_1.9_error_mps": 0.05}


def _open_world(robot: str) -> World:
    """The robot alone on the scene ground (no obstacles, the goal far away)."""
    scene = Scene(scene_id="bench-train-0000", cohort="demo", split="train", index=0,
                  family="static_sparse", stratum="static", start=(0.0, 0.0, 0.0),
                  goal=(500.0, 0.0), obstacles=(), seed=0, cruise_speed_mps=1.8)
    return build_world(scene, make_robot(robot))


def _walk(world: World, commands: np.ndarray) -> tuple[np.ndarray, bool]:
    """(N, 3) body velocity after each of the N commands (one per policy step), fell?"""
    world.reset()
    out = np.zeros((len(commands), 3))
    for i, cmd in enumerate(commands):
        world.robot.step(world.model, world.data, cmd, world.after_substep)
        out[i] = world.robot.body_velocity(world.data)
        if world.monitor.fell:
            return out[:i + 1], True
    return out, False


def _tracking(robot: str) -> dict[str, object]:
    world = _open_world(robot)
    report: dict[str, object] = {}
    for name, command in COMMANDS.items():
        vel, fell = _walk(world, np.tile(command, (6 * STEPS_PER_S, 1)))
        mean = vel[3 * STEPS_PER_S:].mean(axis=0) if not fell else vel.mean(axis=0)
        report[name] = {"command": list(command), "mean": [round(float(v), 3) for v in mean],
                        "error": [round(abs(float(m - c)), 3) for m, c in zip(mean, command,
                                                                              strict=True)],
                        "fell": fell}
    vel, _ = _walk(world, np.tile((1.9, 0.0, 0.0), (4 * STEPS_PER_S, 1)))
    smooth = np.convolve(vel[:, 0], np.ones(5) / 5, mode="full")[:len(vel)]
    reached = np.flatnonzero(smooth >= 0.9 * 1.9)
    report["step_to_90pct_s"] = round(float((reached[0] + 1) * CONTROL_DT), 3) if len(reached) \
        else None
    return report


def _fall_episode(args: tuple[str, int, float, float]) -> bool:
    """One episode of random step commands; True if it fell."""
    robot, seed, seconds, hold_s = args
    world = _open_world(robot)
    gen = np.random.default_rng(seed)
    hold = max(1, round(hold_s * STEPS_PER_S))
    n_holds = -(-round(seconds * STEPS_PER_S) // hold)
    commands = np.repeat(gen.uniform(ENVELOPE_LO, ENVELOPE_HI, (n_holds, 3)), hold, axis=0)
    return _walk(world, commands[:round(seconds * STEPS_PER_S)])[1]


def _realtime(robot: str, depth: bool) -> float:
    scene = make_scene("demo", "bench", 3, robot=robot)
    t0 = time.perf_counter()
    result = run_episode(scene=scene, robot=make_robot(robot), controller=GoalSeek(), seed=0,
                         ranges_source=GeometryRanges(), options=EpisodeOptions(depth=depth))
    return round(float(result.outcome["t_end"]) / (time.perf_counter() - t0), 2)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50, help="fall episodes per robot")
    parser.add_argument("--episode-s", type=float, default=15.0)
    parser.add_argument("--hold-s", type=float, default=0.25, help="seconds per random command")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--robots", default=",".join(ROBOTS))
    args = parser.parse_args(argv)
    robots = [r for r in args.robots.split(",") if r]
    report: dict[str, object] = {"episodes": args.episodes, "episode_s": args.episode_s,
                                 "hold_s": args.hold_s, "workers": args.workers}
    t0 = time.perf_counter()
    jobs = {robot: [(robot, seed, args.episode_s, args.hold_s) for seed in range(args.episodes)]
            for robot in robots}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:  # falls first: no other load
        falls = {robot: sum(pool.map(_fall_episode, jobs[robot])) for robot in robots}
    for robot in robots:
        entry = _tracking(robot)
        entry["realtime_factor"] = {"depth": _realtime(robot, True),
                                    "no_depth": _realtime(robot, False)}
        entry["falls"] = int(falls[robot])
        entry["max_command"] = list(getattr(make_robot(robot), "max_command", [])) or None
        report[robot] = entry
    report["wall_s"] = round(time.perf_counter() - t0, 1)
    report["targets"] = TARGETS
    json.dump(report, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
