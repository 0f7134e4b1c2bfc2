"""Recording simulation runs into contract logs (docs/format.md, section 4).

`record_scene` runs one episode (episode.py) and writes every topic it produces into one MCAP
file named `<scene_id>__<controller>[-<forecaster>].mcap`, with the `frtools.run` metadata at the
start, the scene as the `scene.json` attachment, and `frtools.outcome` at the end.
`record_cohort` records a range of a cohort's split, in a process pool or on Ray if asked
(frtools.executor); each scene depends only on (cohort, split, index, robot, controller, seed),
so the logs are the same whatever the executor or the number of workers.

The hot topics (scans, depth, odometry, tf, obstacles, commands) are serialised once per episode
with sentinel values and then patched in place with numpy at every message: the payloads are the
rosbags CDR encoding, at a fraction of its cost.
"""

from __future__ import annotations

import functools
import hashlib
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.console import make_console
from frtools.core.control import Controller
from frtools.core.scene import Scene
from frtools.errors import FrtoolsError, LogError, SimError, UsageError
from frtools.executor import ExecutorSpec, check_outputs, run_tasks
from frtools.logs import messages as M
from frtools.logs import topics as T
from frtools.logs.typestore import typestore
from frtools.logs.writer import LogWriter
from frtools.paths import check_out_dir
from frtools.planner.config import values_sha256
from frtools.sim.controllers import make_controller
from frtools.sim.episode import EpisodeOptions, Frame, run_episode
from frtools.sim.locomotion import Locomotion
from frtools.sim.robots import make_robot
from frtools.sim.scenes import cohort_size, make_scene
from frtools.sim.sensors import (
    OPTICAL_QUAT_XYZW,
    RangeSource,
    camera_offset_body,
    make_range_source,
)
from frtools.sim.world import ContactEvent, World

_STAMP = (1_234_567_891, 987_654_321)
"""Sentinel header stamp (sec, nanosec) of a payload template."""
_STAMP_NS = _STAMP[0] * 1_000_000_000 + _STAMP[1]
_STAMP_STRUCT = struct.Struct("<II")
_F8_STRUCT = struct.Struct("<d")
_FEW_SLOTS = 16
"""Templates with at most this many float slots are filled with struct, larger ones (the
obstacle markers) with numpy."""


def _sentinel(k: int) -> float:
    """The k-th sentinel float64 of a template (exact in binary, never a real value)."""
    return 7.0e8 + 0.125 * k


class _Template:
    """A CDR payload serialised once with sentinels, then patched per message.

    Float64 slots are found by their sentinel values; every header stamp by the sentinel stamp.
    An optional trailing array (scan ranges, image pixels) is patched in place. A render that
    fills every slot and the trailing array patches the template's own buffer (no copy of the
    28.8 kB depth payload per frame): write it out before the next render.
    """

    def __init__(self, msg: Any, *, slots: int = 0, tail: tuple[str, int] | None = None,
                 stamped: bool = True) -> None:
        data = bytes(typestore().serialize_cdr(msg, msg.__msgtype__))
        self.typename = msg.__msgtype__
        self.base = data
        stamp = struct.pack("<iI", *_STAMP)
        pos, stamps = data.find(stamp), []
        while pos >= 0:
            stamps.append(pos)
            pos = data.find(stamp, pos + 1)
        if (stamped and not stamps) or any(p % 4 for p in stamps):
            raise LogError(f"template {self.typename}: header stamp not found")
        f8 = []
        for k in range(slots):
            p = data.find(struct.pack("<d", _sentinel(k)))
            if p < 0 or (p - 4) % 8:
                raise LogError(f"template {self.typename}: float slot {k} not found")
            f8.append((p - 4) // 8)
        self._f8_idx = np.array(f8, dtype=np.intp)
        self._stamp_off = [int(p) for p in stamps]
        self._f8_off = [4 + 8 * int(i) for i in f8]
        self._tail: tuple[int, str, int] | None = None
        if tail is not None:
            dtype, count = tail
            nbytes = np.dtype(dtype).itemsize * count
            trailing = 4 if self.typename == "sensor_msgs/msg/LaserScan" else 0  # intensities[]
            self._tail = (len(data) - trailing - nbytes, dtype, count)
        self._buf = bytearray(data)
        self._f8_view, self._tail_view = self._views(self._buf)

    def _views(self, buf: bytearray) -> tuple[NDArray[Any] | None, NDArray[Any] | None]:
        """numpy views of `buf`'s float64 words (many slots only) and of its trailing array."""
        f8 = np.frombuffer(buf, dtype="<f8", offset=4, count=(len(buf) - 4) // 8) \
            if len(self._f8_off) > _FEW_SLOTS else None
        if self._tail is None:
            return f8, None
        off, dtype, count = self._tail
        return f8, np.frombuffer(buf, dtype=dtype, count=count, offset=off)

    def render(self, t_ns: int, values: Sequence[float] | NDArray[np.float64] | None = None,
               tail: NDArray[Any] | None = None) -> bytearray:
        """The payload for time t_ns with the float slots and trailing array filled in.

        When `values` and `tail` fill everything the template varies, the result is the
        template's own buffer, valid until the next render; otherwise a fresh copy."""
        if (values is not None or not self._f8_off) and (tail is not None or self._tail is None):
            buf, (f8, pixels) = self._buf, (self._f8_view, self._tail_view)
        else:
            buf = bytearray(self.base)
            f8, pixels = self._views(buf)
        # struct.pack_into at known offsets: a few slots cost less than numpy views of the buffer.
        sec, nsec = divmod(t_ns, 1_000_000_000)
        for off in self._stamp_off:
            _STAMP_STRUCT.pack_into(buf, off, sec, nsec)
        if values is not None and self._f8_off:
            if f8 is None:
                for off, value in zip(self._f8_off, values, strict=True):
                    _F8_STRUCT.pack_into(buf, off, value)
            else:
                f8[self._f8_idx] = values
        if tail is not None and pixels is not None:
            pixels[:] = tail.reshape(-1)
        return buf


def _sentinels(n: int) -> list[float]:
    return [_sentinel(k) for k in range(n)]


class LogSink:
    """Writes an episode into a LogWriter as it runs (an EpisodeSink)."""

    def __init__(self, log: LogWriter, scene: Scene) -> None:
        self.log = log
        self.scene = scene
        s = _sentinels(16)
        self._scan90 = _Template(M.laser_scan(np.zeros(C.J), _STAMP_NS), tail=("<f4", C.J))
        self._scan11 = _Template(M.laser_scan(np.zeros(C.J11), _STAMP_NS,
                                              bearings_rad=C.BEARINGS11_RAD), tail=("<f4", C.J11))
        self._depth = _Template(M.depth_image(np.zeros((C.CAM_HEIGHT, C.CAM_WIDTH)), _STAMP_NS),
                                tail=("<u2", C.CAM_HEIGHT * C.CAM_WIDTH))
        odom = M.odometry(_STAMP_NS, x=s[0], y=s[1], z=s[2], yaw=0.0, vx=s[5], vy=s[6], wz=s[7])
        odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = s[3], s[4]
        self._odom = _Template(odom, slots=8)
        tf = M.base_tf(_STAMP_NS, x=s[0], y=s[1], z=s[2], yaw=0.0)
        tf.transforms[0].transform.rotation.z, tf.transforms[0].transform.rotation.w = s[3], s[4]
        self._tf = _Template(tf, slots=5)
        self._cmd = _Template(M.twist_stamped(_STAMP_NS, vx=s[0], vy=s[1], wz=s[2]), slots=3)
        states = scene.obstacle_states(0.0)
        for k, state in enumerate(states):
            state["x"], state["y"] = _sentinel(2 * k), _sentinel(2 * k + 1)
        # A MarkerArray has no header of its own: an empty one (no obstacles) has no stamp.
        self._markers = _Template(M.marker_array(_STAMP_NS, states), slots=2 * len(states),
                                  stamped=bool(states))
        self._write = log.write_raw

    # --- EpisodeSink --------------------------------------------------------------------------
    def begin(self, world: World) -> None:
        """Static transforms and the goal, once at t = 0."""
        off = camera_offset_body(world)
        cam = M.transform(0, parent=T.FRAME_BASE, child=T.FRAME_CAMERA, x=off[0], y=off[1],
                          z=off[2], quat_xyzw=OPTICAL_QUAT_XYZW)
        self.log.write(T.TF_STATIC, M.tf_message([cam]), 0)

    def frame(self, frame: Frame) -> None:
        """The 20 Hz topics."""
        t = frame.t_ns
        w = self._write
        if t % 1_000_000_000 == 0:
            self.log.write(T.CAMERA_INFO, M.camera_info(t), t)
            self.log.write(T.GOAL, M.pose_stamped(t, x=self.scene.goal[0], y=self.scene.goal[1]),
                           t)
        if frame.depth_m is not None:
            depth = frame.depth_m
            # depth is 0 (no return) or 0.1-6 m: whole millimetres, cast to uint16 exactly by
            # the template's copy
            mm = depth * 1000.0
            np.rint(mm, out=mm)
            w(T.DEPTH, self._depth.typename, self._depth.render(t, tail=mm), t)
        w(T.RANGES, self._scan90.typename, self._scan90.render(t, tail=frame.ranges), t)
        w(T.RANGES_GT, self._scan90.typename,
          self._scan90.render(t, tail=frame.ranges_gt.astype(np.float32)), t)
        w(T.RANGES11_GT, self._scan11.typename,
          self._scan11.render(t, tail=frame.ranges11_gt.astype(np.float32)), t)
        cmd = frame.output.command
        w(T.CMD_VEL, self._cmd.typename, self._cmd.render(t, cmd), t)
        pos = self.scene.arrays.positions(t * 1e-9)[0]
        w(T.OBSTACLES, self._markers.typename, self._markers.render(t, pos.reshape(-1)), t)
        fc = frame.output.forecast
        if fc is not None:
            self.log.write(T.FORECAST, M.range_forecast(t, forecaster=fc.forecaster,
                                                         ranges_m=fc.ranges, risk=fc.risk,
                                                         used=fc.used), t)
        dec = frame.output.decision
        if dec is not None:
            self.log.write(T.PLANNER, M.planner_decision(t, **dec.fields), t)

    def odom(self, t_ns: int, pose: NDArray[np.float64], twist: NDArray[np.float64],
             z: float) -> None:
        """/odom and /tf at 50 Hz."""
        half = pose[2] / 2
        qz, qw = np.sin(half), np.cos(half)
        self._write(T.ODOM, self._odom.typename,
                    self._odom.render(t_ns, (pose[0], pose[1], z, qz, qw, *twist)), t_ns)
        self._write(T.TF, self._tf.typename,
                    self._tf.render(t_ns, (pose[0], pose[1], z, qz, qw)), t_ns)

    def contact(self, event: ContactEvent) -> None:
        """/frtools/contact when a contact begins."""
        self.log.write(T.CONTACT, M.contact_event(event.t_ns, kind=event.kind,
                                                  robot_body=event.robot_body,
                                                  other_body=event.other_body,
                                                  force_n=event.force_n), event.t_ns)


# --- one scene -------------------------------------------------------------------------------
def record_scene(*, scene: Scene, robot: Locomotion | str, controller: Controller | str,
                 out_dir: Path | str, seed: int, ranges_source: RangeSource | str = "geometry",
                 options: EpisodeOptions = EpisodeOptions(),  # noqa: B008  (frozen)
                 ) -> Path:
    """Record one episode of `scene` into `out_dir`; returns the finished log's path."""
    return _record(scene=scene, robot=robot, controller=controller, out_dir=Path(out_dir),
                   seed=seed, ranges_source=ranges_source, options=options)[0]


def plan_within(controller: Controller, robot: Locomotion) -> bool:
    """Have a planner plan within what the robot can follow (its command limits and smallest
    walking speed); False for a controller without such limits."""
    limit = getattr(controller, "limit_commands", None)
    if limit is None:
        return False
    limit(getattr(robot, "max_command", None),
          min_walk_mps=float(getattr(robot, "min_walk_mps", 0.0)))
    return True


def _record(*, scene: Scene, robot: Locomotion | str, controller: Controller | str,
            out_dir: Path, seed: int, ranges_source: RangeSource | str,
            options: EpisodeOptions) -> tuple[Path, dict[str, Any]]:
    loco = make_robot(robot) if isinstance(robot, str) else robot
    ctrl = make_controller(controller) if isinstance(controller, str) else controller
    source = make_range_source(ranges_source) if isinstance(ranges_source, str) \
        else ranges_source
    limited = plan_within(ctrl, loco)
    path = out_dir / T.log_name(scene.scene_id, ctrl.name, ctrl.forecaster)
    run_meta = {
        "cohort": scene.cohort, "split": scene.split, "index": scene.index,
        "scene_id": scene.scene_id, "family": scene.family, "stratum": scene.stratum,
        "seed": seed, "robot": loco.name, "controller": ctrl.name,
        "forecaster": ctrl.forecaster, "privileged": bool(ctrl.privileged),
        "perturb": bool(getattr(ctrl, "perturb", False)),
        "model_checksum": getattr(ctrl, "model_checksum", None),
        "ranges_source": source.name,
        "ranges_model_checksum": getattr(source, "model_checksum", None),
        "start": list(scene.start), "goal": list(scene.goal),
        "cruise_speed_mps": scene.cruise_speed_mps,
        "stop_on_collision": options.stop_on_collision, "depth": options.depth,
    }
    config = getattr(ctrl, "config", None)
    if limited and config is not None:
        # What the planner planned within (vx, vy m/s, wz rad/s), so replay decides the same way.
        run_meta["planner_command_limits"] = [*config.command_limits, config.yaw.wz_max_rps]
        run_meta["planner_min_walk_mps"] = config.min_walk_mps
        # Which planner values drove the run (the tuner records candidates side by side).
        run_meta["planner_config_sha256"] = (
            hashlib.sha256(Path(config.source).read_bytes()).hexdigest() if config.source
            else None)
        # ... and its values alone, which replay compares (a comment edit keeps them)
        run_meta["planner_values_sha256"] = (
            values_sha256(config.source) if config.source else None)
    with LogWriter(path, run_meta=run_meta, scene_json=scene.to_json()) as log:
        result = run_episode(scene=scene, robot=loco, controller=ctrl, seed=seed,
                             ranges_source=source, sink=LogSink(log, scene), options=options)
        outcome = dict(result.outcome)
        outcome["physics_dt_s"] = float(result.world.model.opt.timestep)
        log.set_outcome(outcome)
    return path, outcome


# --- a cohort --------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordConfig:
    """What `frtools record` records."""

    cohort: str
    split: str
    out_dir: Path
    robot: str = "go2"
    scenes: tuple[int, int] | None = None
    """Half-open index range [start, stop) of the split; None records the whole split."""
    workers: int = 1
    """Worker processes (1 records in this process), or Ray's CPUs on this machine."""
    executor: str = "local"
    """'local' (this process or a process pool) or 'ray' (frtools.executor)."""
    ray_address: str | None = None
    """With executor 'ray': the cluster to connect to; None starts Ray on this machine."""
    seed: int = 0
    controller: str = "goal_seek"
    forecaster: str | None = None
    """Planner forecaster (PLANNER)."""
    model_path: Path | None = None
    """Model file for a learned forecaster (PLANNER)."""
    perturb: bool = False
    """Planner data-collection mode: seeded command perturbations (PLANNER)."""
    planner_config: Path | None = None
    """Planner TOML file instead of pipelines/planner.toml (PLANNER; the tuner's candidates)."""
    ranges: str = "geometry"
    """Online range source: 'geometry' or 'learned:PATH' (PERCEPTION)."""
    stop_on_collision: bool = False
    realtime: bool = False
    depth: bool = True


@dataclass
class SceneRecord:
    """One recorded scene."""

    index: int
    scene_id: str
    stratum: str
    path: Path
    outcome: dict[str, Any]


@dataclass
class RecordSummary:
    """What record_cohort wrote."""

    config: RecordConfig
    records: list[SceneRecord] = field(default_factory=list)
    wall_s: float = 0.0

    def count(self, flag: str) -> int:
        """Scenes whose outcome has `flag` set (completed, collided, fell, timed_out)."""
        return sum(bool(r.outcome.get(flag)) for r in self.records)

    def lines(self) -> list[str]:
        """A short human summary (the CLI prints it)."""
        n = len(self.records)
        return [f"recorded {n} log{'s' if n != 1 else ''} in {self.wall_s:.1f} s to "
                f"{self.config.out_dir}",
                f"  completed {self.count('completed')}, collided {self.count('collided')}, "
                f"fell {self.count('fell')}, timed out {self.count('timed_out')}"]


def scene_range(config: RecordConfig) -> range:
    """The indices to record; SceneError/UsageError if the range is outside the split."""
    n = cohort_size(config.cohort, config.split)
    if config.scenes is None:
        return range(n)
    start, stop = config.scenes
    if not 0 <= start < stop <= n:
        raise UsageError(f"--scenes {start}:{stop} is outside {config.cohort}/{config.split} "
                         f"(it has {n} scenes: 0:{n} at most)")
    return range(start, stop)


def _record_index(config: RecordConfig, index: int) -> SceneRecord:
    """Record one index of the config's split (runs in a worker process)."""
    scene = make_scene(config.cohort, config.split, index, robot=config.robot)
    controller = make_controller(config.controller, forecaster=config.forecaster,
                                 model_path=config.model_path, perturb=config.perturb,
                                 planner_config=config.planner_config)
    options = EpisodeOptions(stop_on_collision=config.stop_on_collision, depth=config.depth,
                             realtime=config.realtime)
    try:
        path, outcome = _record(scene=scene, robot=config.robot, controller=controller,
                                out_dir=config.out_dir, seed=config.seed,
                                ranges_source=config.ranges, options=options)
    except FrtoolsError:
        raise
    except Exception as err:  # a simulator failure: name the scene
        raise SimError(f"scene {scene.scene_id}: {type(err).__name__}: {err}") from err
    return SceneRecord(index=index, scene_id=scene.scene_id, stratum=scene.stratum, path=path,
                       outcome=outcome)


def _describe(record: SceneRecord) -> str:
    o = record.outcome
    flags = [name for name in ("completed", "collided", "fell", "timed_out") if o.get(name)]
    clear = o.get("min_clearance_m")
    clear_text = "-" if clear is None else f"{clear:+.2f} m"
    colour = "green" if o.get("completed") and not o.get("collided") else \
        ("yellow" if o.get("completed") else "red")
    return (f"[{colour}]{record.scene_id}[/] {record.stratum:<12} "
            f"{' '.join(flags) or 'ended':<22} t={o['t_end']:5.2f} s  clearance {clear_text}")


def record_cohort(config: RecordConfig, *, progress: bool = True) -> RecordSummary:
    """Record a range of a cohort's split into config.out_dir, with a progress bar."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    check_out_dir(config.out_dir)
    indices = scene_range(config)
    spec = ExecutorSpec(kind=config.executor, workers=min(config.workers, len(indices)),
                        ray_address=config.ray_address)
    spec.validate()
    make_robot(config.robot)  # fail fast on an unknown robot
    ctrl = make_controller(config.controller, forecaster=config.forecaster,
                           model_path=config.model_path, perturb=config.perturb,
                           planner_config=config.planner_config)
    make_range_source(config.ranges)
    config.out_dir.mkdir(parents=True, exist_ok=True)
    # Tasks are keyed by scene id; each writes only its own log, under a temporary name.
    keys = [make_scene(config.cohort, config.split, i, robot=config.robot).scene_id
            for i in indices]
    expected = {key: config.out_dir / T.log_name(key, ctrl.name, ctrl.forecaster)
                for key in keys}
    summary = RecordSummary(config=config)
    wall0 = time.perf_counter()
    console = make_console(stderr=True)
    bar = Progress(TextColumn("[bold]record[/] {task.description}"), BarColumn(),
                   MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                   disable=not progress, transient=False)
    with bar:
        task = bar.add_task(f"{config.cohort}/{config.split} ({config.robot})",
                            total=len(indices))

        def done(_key: str, record: SceneRecord) -> None:
            if progress:
                bar.console.print(_describe(record))
            bar.advance(task)

        records = list(run_tasks(functools.partial(_record_index, config),
                                 list(zip(keys, indices, strict=True)), spec=spec,
                                 on_done=done))
    check_outputs(expected, {r.scene_id: r.path for r in records})
    summary.records = records
    summary.wall_s = time.perf_counter() - wall0
    return summary


__all__ = ["LogSink", "RecordConfig", "RecordSummary", "SceneRecord",
           "plan_within", "record_cohort", "record_scene", "scene_range"]
