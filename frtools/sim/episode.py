"""One closed-loop episode: physics, sensors, controller and the episode's outcome.

Timing (all on integer nanoseconds of episode time, counted in physics substeps):
- physics at the robot's step (200 Hz for base, 400 Hz for go2, 250 Hz for go1); obstacles move
  and contacts are checked after every substep;
- locomotion commands at 50 Hz (Locomotion.step covers 0.02 s); odometry sampled after each;
- frames at 20 Hz, stamped exactly every 0.05 s: depth, range fields, then the controller. A
  frame that falls inside a locomotion step (0.05 s is 2.5 steps) is taken at its substep, and
  the new command is used from the next locomotion step (at most 0.02 s of latency, as on a
  robot). Where the frame time falls between two substeps (go1's 4 ms step: 0.05 s is 12.5
  substeps), the frame is the state of the last substep before it (sample and hold: 2 ms old at
  most, never ahead of its stamp).

The episode ends on completion (within GOAL_RADIUS of the goal), a fall, or EPISODE_S; a
collision is a flag, and ends the episode only with `stop_on_collision`. What happens is passed
to an EpisodeSink (the log writer of record.py; nothing for a bare run).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.core.control import Controller, ControlOutput, Observation, Privileged
from frtools.core.geometry import path_length_m, surface_distance
from frtools.core.scene import Scene
from frtools.errors import SimError
from frtools.seeding import derive_seed
from frtools.sim.locomotion import CONTROL_DT, Locomotion
from frtools.sim.sensors import DepthCamera, PlanarRays, RangeSource
from frtools.sim.world import ContactEvent, World, build_world

CONTROL_DT_NS = round(CONTROL_DT * 1e9)
VX_AFTER_S = 2.0
"""Body-forward speed is averaged after this time (docs/format.md, section 8)."""


@dataclass(frozen=True)
class EpisodeOptions:
    """How an episode runs."""

    stop_on_collision: bool = False
    """End the episode at the first obstacle contact instead of only flagging it."""
    depth: bool = True
    """Render the depth camera (off only for benchmarks or geometry-only studies)."""
    realtime: bool = False
    """Pace simulation time to the wall clock (watching live; tests of a killed recorder)."""
    limit_s: float = C.EPISODE_S


@dataclass(frozen=True)
class Frame:
    """What happened at one 20 Hz tick."""

    t_ns: int
    pose: NDArray[np.float64]
    """(3,) x, y, yaw of the root, world frame."""
    twist: NDArray[np.float64]
    """(3,) vx, vy, wz body frame."""
    depth_m: NDArray[np.float32] | None
    """(H, W) z-depth metres, 0 = no return."""
    ranges: NDArray[np.float32]
    """(J,) online field (/frtools/ranges)."""
    ranges_gt: NDArray[np.float64]
    """(J,) geometric field."""
    ranges11_gt: NDArray[np.float64]
    """(11,) geometric 11-ray field."""
    output: ControlOutput
    """The controller's answer; output.command is clipped to the contract limits."""


class EpisodeSink(Protocol):
    """Receives an episode as it runs (the recorder writes it to a log)."""

    def begin(self, world: World) -> None:
        """Called once, after the world is built and reset, before the first frame."""

    def frame(self, frame: Frame) -> None: ...

    def odom(self, t_ns: int, pose: NDArray[np.float64], twist: NDArray[np.float64],
             z: float) -> None: ...

    def contact(self, event: ContactEvent) -> None: ...


@dataclass
class EpisodeResult:
    """The outcome of an episode (the `frtools.outcome` metadata) and its world."""

    outcome: dict[str, Any]
    world: World
    frames: int = 0
    odom_t_ns: list[int] = field(default_factory=list)


def clip_command(command: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3,) command within the contract's forward and lateral limits."""
    cmd = np.asarray(command, dtype=np.float64).copy()
    cmd[0] = min(max(cmd[0], -C.VX_MAX), C.VX_MAX)
    cmd[1] = min(max(cmd[1], -C.VY_MAX), C.VY_MAX)
    return cmd


def run_episode(*, scene: Scene, robot: Locomotion, controller: Controller, seed: int,
                ranges_source: RangeSource, sink: EpisodeSink | None = None,
                options: EpisodeOptions = EpisodeOptions(),
                ) -> EpisodeResult:
    """Run `scene` with `robot` driven by `controller`; return the outcome.

    Seeds: the controller and the range source get seeds derived from (seed, scene_id), so an
    episode depends only on its inputs.
    """
    world = build_world(scene, robot)
    model, data = world.model, world.data
    step_ns = world.timestep_ns
    if CONTROL_DT_NS % step_ns or step_ns > C.DT_NS:
        raise SimError(f"robot {robot.name}: physics step {step_ns} ns does not divide the "
                       f"50 Hz control period")
    next_frame_ns = C.DT_NS
    camera = DepthCamera(world) if options.depth else None
    rays90 = PlanarRays(world, C.BEARINGS_RAD)
    rays11 = PlanarRays(world, C.BEARINGS11_RAD)
    controller.reset(scene=scene, seed=derive_seed(seed, scene.scene_id, "controller"))
    ranges_source.reset(seed=derive_seed(seed, scene.scene_id, "ranges"))
    goal = np.array(scene.goal, dtype=np.float64)
    history = np.zeros((C.HISTORY, C.J), dtype=np.float32)
    command = np.zeros(3)
    n_frames = 0
    if sink is not None:
        sink.begin(world)

    def take_frame(t_ns: int) -> None:
        """The frame stamped t_ns, from the state now (t_ns or at most one substep before)."""
        nonlocal n_frames
        # mj_step leaves body and geom poses at the start of the substep; bring them (and the
        # obstacles just moved to t) up to date so that every sensor sees the scene at t.
        mujoco.mj_kinematics(model, data)
        pose = robot.pose(data)
        twist = robot.body_velocity(data)
        depth = camera.render() if camera is not None else None
        gt = rays90.cast(pose)
        gt11 = rays11.cast(pose)
        observed = ranges_source.observe(depth_m=depth, ranges_gt=gt)
        if n_frames == 0:
            history[:] = observed  # before the first frame, the robot has seen only this
        else:
            history[:-1] = history[1:]
            history[-1] = observed
        obs = Observation(t_s=t_ns * 1e-9, history=history.copy(), pose=pose, twist=twist,
                          goal=goal)
        privileged = Privileged(scene=scene, t_s=t_ns * 1e-9) if controller.privileged else None
        out = controller.act(obs, privileged)
        command[:] = clip_command(out.command)
        out = ControlOutput(command=command.copy(), forecast=out.forecast,
                            decision=out.decision)
        n_frames += 1
        if sink is not None:
            sink.frame(Frame(t_ns=t_ns, pose=pose, twist=twist, depth_m=depth,
                             ranges=observed, ranges_gt=gt, ranges11_gt=gt11, output=out))

    def on_substep() -> None:
        nonlocal next_frame_ns
        events = world.after_substep()
        if events and sink is not None:
            for event in events:
                sink.contact(event)
        if world.t_ns + step_ns > next_frame_ns:  # the next substep would pass the frame time
            take_frame(next_frame_ns)
            next_frame_ns += C.DT_NS

    odom_t: list[int] = []
    odom_state: list[NDArray[np.float64]] = []

    def sample_odom() -> NDArray[np.float64]:
        pose = robot.pose(data)
        twist = robot.body_velocity(data)
        odom_t.append(world.t_ns)
        odom_state.append(np.concatenate([pose, twist]))
        if sink is not None:
            sink.odom(world.t_ns, pose, twist, float(world.root_pos()[2]))
        return pose

    sample_odom()
    take_frame(0)
    limit_ns = round(options.limit_s * 1e9)
    monitor = world.monitor
    wall0 = time.perf_counter()
    completed = timed_out = False
    while True:
        robot.step(model, data, command.copy(), on_substep)
        pose = sample_odom()
        if math.hypot(goal[0] - pose[0], goal[1] - pose[1]) <= C.GOAL_RADIUS:
            completed = True
            break
        if monitor.fell or (options.stop_on_collision and monitor.collided):
            break
        if world.t_ns >= limit_ns:
            timed_out = True
            break
        if options.realtime:
            ahead = world.t_ns * 1e-9 - (time.perf_counter() - wall0)
            if ahead > 0:
                time.sleep(ahead)
    outcome = _outcome(scene, world, np.array(odom_t), np.array(odom_state),
                       completed=completed, timed_out=timed_out)
    outcome["frames"] = n_frames
    return EpisodeResult(outcome=outcome, world=world, frames=n_frames, odom_t_ns=odom_t)


def _outcome(scene: Scene, world: World, t_ns: NDArray[np.int64], state: NDArray[np.float64],
             *, completed: bool, timed_out: bool) -> dict[str, Any]:
    """frtools.outcome: flags and the numbers replay-eval needs (docs/format.md, section 4.6)."""
    monitor = world.monitor
    t_s = t_ns * 1e-9
    xy = state[:, :2]
    path_length = path_length_m(xy)
    t_end = float(t_s[-1])
    clearance = surface_distance(scene, t_s, xy) - C.R_ROBOT
    after = t_s > VX_AFTER_S
    vx = state[after, 3] if after.any() else state[:, 3]
    goal_dist = math.hypot(scene.goal[0] - xy[-1, 0], scene.goal[1] - xy[-1, 1])
    min_clear = float(clearance.min()) if np.isfinite(clearance).any() else None
    return {
        "completed": completed,
        "collided": monitor.collided,
        "fell": monitor.fell,
        "timed_out": timed_out,
        "t_end": round(t_end, 9),
        "min_clearance_m": min_clear,
        "path_length_m": path_length,
        "path_speed_mps": path_length / t_end if t_end > 0 else 0.0,
        "mean_vx_after_2s": float(vx.mean()),
        "first_collision_s": None if monitor.first_collision_ns is None
        else monitor.first_collision_ns * 1e-9,
        "first_fall_s": None if monitor.first_fall_ns is None else monitor.first_fall_ns * 1e-9,
        "collision_substeps": monitor.collision_substeps,
        "max_contact_force_n": monitor.max_force_n,
        "final_goal_distance_m": goal_dist,
    }


__all__ = ["EpisodeOptions", "EpisodeResult", "EpisodeSink", "Frame", "clip_command",
           "run_episode"]
