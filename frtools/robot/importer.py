"""`frtools record --from-bag`: robot bags become contract logs (docs/format.md, section 4).

Per bag (one log, or one per episode when `episode_s` cuts it):

1. read the mapped topics (`bag.read_streams`), with tf for the sensors' poses on the base;
2. motion: odometry (or the /tf chain) to world pose and body-frame twist (`motion.py`);
3. ranges: a 20 Hz grid over the span where the range source and odometry overlap; each grid
   frame takes the nearest range-source message within `sync.tolerance_s` (a frame without one
   is skipped and counted) and becomes a 90-ray field by the laser resampling
   (`scan_to_range.py`), the geometric depth conversion (`depth_to_range.py`) or the learned
   perception net;
4. write /frtools/ranges (20 Hz), /odom and /tf (50 Hz, nearest odometry within
   `sync.odom_tolerance_s`), /tf_static, /cmd_vel (20 Hz from the first command: the last
   command, or zero once it is older than `sync.command_hold_s`), /camera/depth/* when the bag
   has depth, /goal_pose when a goal is known. Log times start at 0 at the first grid frame;
   `time_offset_ns` in the run metadata is the bag time of that frame. Robot logs have no
   /frtools/ranges_gt: labels come from the later observed ranges (label_source = observed).
5. warnings (a topic read at log time because its stamps were on another clock, a mapped topic
   most of whose messages lie outside the span, a world-frame twist) are printed and written
   into the run metadata as `import_warnings`; a mapped topic none of whose messages lies in
   the span is a BagError, or for the optional command topic a warning, the log then having
   no /cmd_vel.

All logs of one call are written into a temporary folder beside the output folder and moved into
place only when every bag has imported: a bad bag leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import math
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.core.geometry import path_length_m
from frtools.errors import BagError, UsageError
from frtools.logs import messages, topics
from frtools.logs.writer import LogWriter
from frtools.paths import check_out_dir, missing_parents, remove_empty, staging_dir
from frtools.robot import bag as B
from frtools.robot import motion as M
from frtools.robot import sources as S
from frtools.robot.depth_image import COMPRESSED_TYPE, IMAGE_TYPE
from frtools.robot.frames import matrix_quat
from frtools.robot.mapping import BagMap, load_map

COHORT = "robot"
LOG_CONTROLLER = "robot"
"""Log names are `<scene_id>__robot.mcap`; who drove (teleop or the robot) is in the metadata."""
ODOM_DT_NS = 1_000_000_000 // C.CONTROL_HZ
TYPES = {
    "depth": {IMAGE_TYPE, COMPRESSED_TYPE},
    "camera_info": {"sensor_msgs/msg/CameraInfo"},
    "odometry": {"nav_msgs/msg/Odometry"},
    "command": {"geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"},
    "scan": {"sensor_msgs/msg/LaserScan"},
    "goal": {"geometry_msgs/msg/PoseStamped"},
    "tf": {"tf2_msgs/msg/TFMessage"},
    "tf_static": {"tf2_msgs/msg/TFMessage"},
}
OPTIONAL = {"command", "goal", "tf", "tf_static", "camera_info"}
"""Roles whose topic may be absent from a bag even when mapped (camera_info unless the map has
no intrinsics; tf unless odometry comes from it)."""
RANGE_METHODS = {
    "laser_scan": "LaserScan returns moved into the base frame via tf, minimum per 1-deg sector "
                  "about the base's forward axis; no return (inf, 0, NaN, < range_min, "
                  ">= range_max) = R_MAX",
    "depth_geometry": "depth pixels back-projected with the intrinsics and the camera pose, kept "
                      "within the height band above the floor, nearest planar distance per 1-deg "
                      "sector about the base's forward axis (frtools/robot/depth_to_range.py)",
    "perception": "learned depth-to-range net (frtools.models.perception) on 160x90 depth",
}


@dataclass(frozen=True)
class ImportConfig:
    """What `frtools record --from-bag` was asked to do."""

    bags: tuple[Path, ...]
    """ROS 1 .bag files, ROS 2 bag folders, or .db3 / .mcap storage files."""
    map_path: Path
    """Import map (pipelines/import/*.toml)."""
    out_dir: Path
    perception: Path | None = None
    """Learned depth-to-range net (best.pt / best.onnx); None = geometric conversion."""
    episode_s: float | None = None
    """Overrides the map's `episode_s` when given."""


@dataclass
class ImportSummary:
    """What was written, one entry per log."""

    out_dir: Path
    logs: list[dict[str, Any]] = field(default_factory=list)

    def lines(self) -> list[str]:
        """Human-readable lines for the CLI."""
        out = []
        for log in self.logs:
            out.append(f"{log['log']}: {log['frames']} frames ({log['duration_s']:.1f} s, "
                       f"{log['frames_skipped']} skipped), ranges from {log['ranges_source']}, "
                       f"source {log['source']}")
            out.extend(f"  warning: {w}" for w in log["warnings"])
        out.append(f"{len(self.logs)} log(s) in {self.out_dir}")
        return out


def scene_id_of(path: Path) -> str:
    """A scene id from a bag's name: its stem with anything but [A-Za-z0-9_-] turned into '-'."""
    name = path.name
    for suffix in (".bag", ".db3", ".mcap"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-") or "bag"


def import_bags(config: ImportConfig) -> ImportSummary:
    """Import every bag; all logs appear in `out_dir` together, or none (BagError, ConfigError)."""
    if not config.bags:
        raise UsageError("--from-bag needs at least one bag")
    check_out_dir(config.out_dir)
    bag_map = load_map(config.map_path)
    episode_s = bag_map.episode_s if config.episode_s is None else config.episode_s
    perception = None
    if config.perception is not None:
        if not bag_map.topics.depth:
            raise UsageError(f"--perception needs depth images, but {config.map_path} maps no "
                             "depth topic")
        from frtools.models.perception import load_perception

        perception = load_perception(config.perception)
    ids = [scene_id_of(p) for p in config.bags]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise UsageError(f"several bags would become scene {dupes[0]}; rename one")
    out = config.out_dir
    # Staged beside the output folder (same file system, so the final moves are renames), not
    # inside it: a killed import must not leave .partial logs where build-dataset looks. The
    # output folder itself (and any missing parent) is made only once every bag has imported.
    made = missing_parents(out)
    staging = staging_dir(out, label="import")
    summary = ImportSummary(out_dir=out)
    done = False
    try:
        for bag_path, scene_id in zip(config.bags, ids, strict=True):
            summary.logs.extend(import_bag(bag_path, scene_id=scene_id, bag_map=bag_map,
                                           out_dir=staging, perception=perception,
                                           perception_path=config.perception,
                                           episode_s=episode_s))
        out.mkdir(exist_ok=True)
        for log in summary.logs:
            (staging / log["log"]).replace(out / log["log"])
        done = True
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if not done:
            remove_empty(made)
    return summary


# --- one bag -------------------------------------------------------------------------------------
def _wanted(bag: B.Bag, bag_map: BagMap) -> dict[str, str]:
    """role -> topic for every mapped role; BagError listing the bag's topics if one is missing."""
    roles: dict[str, str] = {}
    t = bag_map.topics
    needed = {"odometry": t.odometry if bag_map.odometry.source == "topic" else "",
              "depth": t.depth, "camera_info": t.camera_info, "command": t.command,
              "scan": t.scan if bag_map.range_source == "scan" else "", "goal": t.goal,
              "tf": t.tf, "tf_static": t.tf_static}
    if bag_map.range_source == "scan":
        needed["depth"] = needed["camera_info"] = ""
    for role, topic in needed.items():
        if not topic:
            continue
        if topic not in bag.topics or bag.counts.get(topic, 0) == 0:
            required = role not in OPTIONAL or (
                role == "camera_info" and bag_map.camera.intrinsics is None) or (
                role == "tf" and bag_map.odometry.source == "tf")
            if not required:
                continue
            state = "has no messages" if topic in bag.topics else "is not in the bag"
            raise BagError(f"{bag.path}: topic {topic} (map {bag_map.path.name}: topics.{role}) "
                           f"{state}; the bag has: {bag.topic_list()}")
        wrong = sorted(set(bag.topics[topic]) - TYPES[role])
        if wrong:
            raise BagError(f"{bag.path}: topic {topic} has type {wrong[0]}, expected "
                           f"{' or '.join(sorted(TYPES[role]))} (map {bag_map.path.name}: "
                           f"topics.{role})")
        roles[role] = topic
    return roles


def import_bag(path: Path, *, scene_id: str, bag_map: BagMap, out_dir: Path,
               perception: Any = None, perception_path: Path | None = None,
               episode_s: float = 0.0) -> list[dict[str, Any]]:
    """Import one bag into `out_dir` (one log, or one per episode); returns their summaries."""
    path = Path(path)
    with B.open_bag(path) as bag:
        roles = _wanted(bag, bag_map)
        lazy = frozenset({roles["depth"]}) if "depth" in roles else frozenset()
        streams = B.read_streams(
            bag, {roles[r]: TYPES[r] for r in roles}, lazy=lazy, clock=bag_map.sync.clock,
            max_backward_jump_ns=int(bag_map.sync.max_backward_jump_s * 1e9))
        fmt = bag.format
        where = str(path)
        tree = B.tf_tree(streams, tf=bag_map.topics.tf, tf_static=bag_map.topics.tf_static)
        notes = [n for r in sorted(roles) for n in streams[roles[r]].clock_notes]
        motion = _motion(streams, roles, bag_map=bag_map, tree=tree, where=where, notes=notes)
        if bag_map.range_source == "scan":
            source = S.scan_source(streams[roles["scan"]], bag_map=bag_map, tree=tree,
                                  where=where)
        else:
            source = S.depth_source(bag, streams, roles, bag_map=bag_map, tree=tree,
                                   where=where)
        grid, pick = _grid(source.t_ns, motion.t_ns, bag_map=bag_map, where=where)
        coverage, dropped = _coverage(streams, roles, motion, grid, bag_map=bag_map,
                                      where=where)
        notes += coverage
        roles = {role: topic for role, topic in roles.items() if role not in dropped}
        if perception is not None and source.kind == "depth":
            ranges = S.perception_ranges(source, pick, perception)
            ranges_source = "perception"
        else:
            ranges = source.ranges(pick)
            ranges_source = "laser_scan" if source.kind == "scan" else "depth_geometry"
        command = _commands(streams.get(roles.get("command", "")))
        goal = _goal(streams.get(roles.get("goal", "")), bag_map)
    sha = B.source_sha256(path)
    map_sha = hashlib.sha256(bag_map.path.read_bytes()).hexdigest()
    frames_ok = pick >= 0
    warnings = notes + _warnings(motion, bag_map)
    episodes = _episodes(grid, episode_s)
    results = []
    for index, (lo, hi) in enumerate(episodes):
        ep_id = scene_id if len(episodes) == 1 else f"{scene_id}-e{index:03d}"
        sel = slice(lo, hi)
        if not frames_ok[sel].any():
            continue
        meta = {
            "cohort": COHORT, "scene_id": ep_id, "split": "robot", "stratum": bag_map.stratum,
            "seed": None, "robot": bag_map.robot, "controller": bag_map.controller,
            "forecaster": None,
            "model_checksum": _sha(perception_path) if ranges_source == "perception" else None,
            "source_file": str(path), "source_name": path.name, "source_sha256": sha,
            "source_format": fmt, "map": str(bag_map.path), "map_sha256": map_sha,
            "source_topics": roles, "ranges_source": ranges_source,
            "ranges_method": RANGE_METHODS[ranges_source],
            "clock": bag_map.sync.clock, "time_offset_ns": int(grid[lo]),
            "episode": index, "episodes": len(episodes),
            "episode_start_s": (grid[lo] - grid[0]) / 1e9,
            "twist_check": motion.twist_check, "goal": list(goal) if goal else None,
            "import_warnings": warnings,
        }
        name = topics.log_name(ep_id, LOG_CONTROLLER)
        written = _write_log(out_dir / name, meta=meta, grid=grid[sel], pick=pick[sel],
                             ranges=ranges[sel], motion=motion, source=source, command=command,
                             goal=goal, bag_map=bag_map)
        written.update(log=name, source=path.name, ranges_source=ranges_source,
                       warnings=warnings)
        results.append(written)
    if not results:
        raise BagError(f"{path}: no 20 Hz frame has both {bag_map.range_source} data and "
                       "odometry within the sync tolerance")
    return results


def _sha(path: Path | None) -> str | None:
    """sha256 of a model file (None without one)."""
    if path is None or not path.is_file():
        return None
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _warnings(motion: M.Motion, bag_map: BagMap) -> list[str]:
    check = motion.twist_check
    out = []
    child, world = check.get("child_rms_mps"), check.get("world_rms_mps")
    if bag_map.odometry.twist == "child" and child is not None and world is not None and \
            child > 0.1 and world < 0.5 * child:
        out.append(f"the odometry twist looks world-frame (RMS {world} m/s against {child} m/s "
                   "as body frame): set odometry.twist = \"world\" in the map")
    return out


def _episodes(grid: NDArray[np.int64], episode_s: float) -> list[tuple[int, int]]:
    """[lo, hi) grid index ranges of the episodes."""
    if episode_s <= 0:
        return [(0, len(grid))]
    per = max(1, round(episode_s / C.DT))
    return [(lo, min(lo + per, len(grid))) for lo in range(0, len(grid), per)]


# --- motion and grid -----------------------------------------------------------------------------
def _motion(streams: dict[str, B.Stream], roles: dict[str, str], *, bag_map: BagMap,
            tree: Any, where: str, notes: list[str]) -> M.Motion:
    if bag_map.odometry.source == "tf":
        edges = B.tf_edges(streams.get(roles.get("tf", "")), clock=bag_map.sync.clock,
                           notes=notes)
        return M.from_tf(edges, cfg=bag_map.odometry, tree=tree, where=where)
    odom = streams[roles["odometry"]]
    return M.from_odometry(odom.t_ns, odom.msgs, cfg=bag_map.odometry, tree=tree,
                           where=f"{where}: {odom.topic}")


def _grid(source_t: NDArray[np.int64], odom_t: NDArray[np.int64], *, bag_map: BagMap,
          where: str) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """20 Hz grid over the overlap, and per grid frame the source index (-1: skipped)."""
    start, end = max(source_t[0], odom_t[0]), min(source_t[-1], odom_t[-1])
    if end < start:
        raise BagError(f"{where}: the range source and the odometry do not overlap in time "
                       f"(source {source_t[0]}..{source_t[-1]} ns, odometry "
                       f"{odom_t[0]}..{odom_t[-1]} ns): check sync.clock in the map")
    grid = start + C.DT_NS * np.arange((end - start) // C.DT_NS + 1, dtype=np.int64)
    idx, ok = M.nearest(source_t, grid, tolerance_ns=int(bag_map.sync.tolerance_s * 1e9))
    _, odom_ok = M.nearest(odom_t, grid, tolerance_ns=int(bag_map.sync.odom_tolerance_s * 1e9))
    return grid, np.where(ok & odom_ok, idx, -1)


def _coverage(streams: dict[str, B.Stream], roles: dict[str, str], motion: M.Motion,
              grid: NDArray[np.int64], *, bag_map: BagMap, where: str
              ) -> tuple[list[str], set[str]]:
    """No mapped stream is dropped silently: a warning for a topic most of whose messages lie
    outside the imported span; for one with none inside (another clock) a BagError, or, for the
    optional command topic, a warning and its role in the returned set (to be left out)."""
    sync = bag_map.sync
    src = "scan" if bag_map.range_source == "scan" else "depth"
    checks = [(src, roles[src], streams[roles[src]].t_ns, sync.tolerance_s, 0.0)]
    odom_role = "odometry" if bag_map.odometry.source == "topic" else "tf"
    checks.append((odom_role, roles[odom_role], motion.t_ns, sync.odom_tolerance_s, 0.0))
    if "command" in roles:  # a command shortly before the span still holds into it
        checks.append(("command", roles["command"], streams[roles["command"]].t_ns, 0.0,
                       sync.command_hold_s))
    lo, hi = int(grid[0]), int(grid[-1])
    span = f"{lo / 1e9:.1f}..{hi / 1e9:.1f} s"
    out: list[str] = []
    dropped: set[str] = set()
    for role, topic, t, tol_s, hold_s in checks:
        inside = int(((t >= lo - (tol_s + hold_s) * 1e9) & (t <= hi + tol_s * 1e9)).sum())
        times = f"{t[0] / 1e9:.1f}..{t[-1] / 1e9:.1f} s"
        none_inside = (f"none of its {len(t)} messages ({times}) lies in the imported span "
                       f"({span})")
        if inside == 0 and role == "command":
            out.append(f"{topic}: {none_inside}, so the log has no commands (map "
                       f"{bag_map.path.name}: topics.command); if its clock differs from the "
                       f"{src} topic's, check sync.clock in the map")
            dropped.add(role)
        elif inside == 0:
            raise BagError(f"{where}: topic {topic} (map {bag_map.path.name}: topics.{role}): "
                           f"{none_inside}: its clock differs from the {src} topic's; check "
                           "sync.clock in the map")
        elif 2 * inside < len(t):
            out.append(f"{topic}: only {inside} of {len(t)} messages ({times}) lie in the "
                       f"imported span ({span}); the others are dropped")
    return out, dropped


# --- commands and goal ---------------------------------------------------------------------------
def _commands(stream: B.Stream | None) -> tuple[NDArray[np.int64], NDArray[np.float64]] | None:
    """(t_ns (N,), (N, 3) vx, vy, wz) of Twist / TwistStamped messages, or None."""
    if stream is None or not len(stream):
        return None
    values = np.empty((len(stream), 3))
    for i, msg in enumerate(stream.msgs):
        tw = msg.twist if hasattr(msg, "twist") else msg
        values[i] = (tw.linear.x, tw.linear.y, tw.angular.z)
    return stream.t_ns, values


def _goal(stream: B.Stream | None, bag_map: BagMap) -> tuple[float, float] | None:
    if stream is not None and len(stream):
        p = stream.msgs[-1].pose.position
        return float(p.x), float(p.y)
    return bag_map.goal


# --- writing -------------------------------------------------------------------------------------
def _write_log(path: Path, *, meta: dict[str, Any], grid: NDArray[np.int64],
               pick: NDArray[np.int64], ranges: NDArray[np.float32], motion: M.Motion,
               source: S.RangeSource, command: Any, goal: tuple[float, float] | None,
               bag_map: BagMap) -> dict[str, Any]:
    """One contract log over the grid frames `grid` (bag times); returns its summary."""
    t0 = int(grid[0])
    ok = pick >= 0
    odom_grid = np.arange(t0, int(grid[-1]) + 1, ODOM_DT_NS, dtype=np.int64)
    o_idx, o_ok = M.nearest(motion.t_ns, odom_grid,
                            tolerance_ns=int(bag_map.sync.odom_tolerance_s * 1e9))
    odom_state = motion.state[o_idx[o_ok]]
    odom_t = odom_grid[o_ok]
    f_idx, _ = M.nearest(motion.t_ns, grid, tolerance_ns=0)
    start = motion.state[f_idx[np.flatnonzero(ok)[0]]]
    meta = {**meta, "start": [float(start[0]), float(start[1]), float(start[2])]}
    with LogWriter(path, run_meta=meta) as log:
        for child, rigid in source.static:
            q = matrix_quat(rigid.rot)
            log.write(topics.TF_STATIC, messages.tf_message([messages.transform(
                0, parent=topics.FRAME_BASE, child=child, x=rigid.trans[0], y=rigid.trans[1],
                z=rigid.trans[2], quat_xyzw=q)]), 0)
        if goal is not None:
            for t in range(0, int(grid[-1] - t0) + 1, 1_000_000_000):
                log.write(topics.GOAL, messages.pose_stamped(t, x=goal[0], y=goal[1]), t)
        depth_frames = source.depth is not None
        cam_intr = (0.0, 0.0, 0.0, 0.0)
        if depth_frames and source.intrinsics is not None:
            first = source.depth(pick[ok][:1])
            _, cam_intr = S.fit_contract_camera(first, source.intrinsics)
            log.write(topics.CAMERA_INFO, _camera_info(0, cam_intr), 0)
        events = _merge_times(grid[ok], odom_t)
        cmd_iter = None
        if command is not None:
            c_idx, c_ok = M.hold_last(command[0], grid,
                                      hold_ns=int(bag_map.sync.command_hold_s * 1e9))
            started = np.searchsorted(command[0], grid, side="right") > 0
            cmd_iter = (c_idx, c_ok, started)
        ranges_rows = {int(t): i for i, t in enumerate(grid) if ok[i]}
        odom_rows = {int(t): i for i, t in enumerate(odom_t)}
        depth_cache: dict[int, NDArray[np.float32]] = {}
        for t_bag in events:
            t = int(t_bag - t0)
            row = odom_rows.get(int(t_bag))
            if row is not None:
                x, y, yaw, vx, vy, wz = (float(v) for v in odom_state[row])
                log.write(topics.ODOM, messages.odometry(t, x=x, y=y, yaw=yaw, vx=vx, vy=vy,
                                                         wz=wz), t)
                log.write(topics.TF, messages.base_tf(t, x=x, y=y, yaw=yaw), t)
            frame = ranges_rows.get(int(t_bag))
            if frame is None:
                continue
            log.write(topics.RANGES, messages.laser_scan(ranges[frame], t), t)
            if cmd_iter is not None and cmd_iter[2][frame]:
                # A command older than command_hold_s has timed out: the base is told to stop,
                # as a base driver's command timeout does; so /cmd_vel keeps its 20 Hz.
                vx, vy, wz = ((float(v) for v in command[1][cmd_iter[0][frame]])
                              if cmd_iter[1][frame] else (0.0, 0.0, 0.0))
                log.write(topics.CMD_VEL, messages.twist_stamped(t, vx=vx, vy=vy, wz=wz), t)
            if depth_frames:
                if frame not in depth_cache:
                    depth_cache.clear()
                    block = np.flatnonzero(ok)
                    block = block[block >= frame][:64]
                    assert source.intrinsics is not None
                    imgs, _ = S.fit_contract_camera(source.depth(pick[block]), source.intrinsics)
                    depth_cache.update({int(b): img for b, img in zip(block, imgs, strict=True)})
                log.write(topics.DEPTH, messages.depth_image(depth_cache[frame], t), t)
                if frame % C.FRAME_HZ == 0 and frame > 0:
                    log.write(topics.CAMERA_INFO, _camera_info(t, cam_intr), t)
        used = motion.state[f_idx[ok]]
        final = used[-1]
        duration_s = (int(grid[-1]) - t0) / 1e9
        completed = None if goal is None else bool(
            math.hypot(final[0] - goal[0], final[1] - goal[1]) <= C.GOAL_RADIUS)
        outcome = {
            "completed": completed, "collided": None, "fell": None, "timed_out": None,
            "t_end": duration_s, "duration_s": duration_s,
            "path_length_m": round(path_length_m(odom_state), 4),
            "frames": int(ok.sum()), "frames_skipped": int((~ok).sum()),
            "unknown": ["collided", "fell", "timed_out"] + ([] if goal else ["completed"]),
            "note": "robot log: contacts and falls are not observed; completion needs a goal",
        }
        log.set_outcome(outcome)
    return {"frames": int(ok.sum()), "frames_skipped": int((~ok).sum()),
            "duration_s": duration_s, "path_length_m": outcome["path_length_m"],
            "odom": len(odom_t)}


def _merge_times(a: NDArray[np.int64], b: NDArray[np.int64]) -> NDArray[np.int64]:
    return np.unique(np.concatenate([a, b]))


def _camera_info(t: int, intrinsics: tuple[float, float, float, float]) -> Any:
    """CameraInfo of the 160 x 90 frames written (intrinsics after `fit_contract_camera`)."""
    fx, fy, cx, cy = intrinsics
    msg = messages.camera_info(t)
    msg.k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
    msg.p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
    return msg


__all__ = ["ImportConfig", "ImportSummary", "import_bag", "import_bags", "scene_id_of"]
