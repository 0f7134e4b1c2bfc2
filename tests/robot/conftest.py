"""Synthetic robot bags written with rosbags' own writers (ROS 1, ROS 2 sqlite3 and mcap).

Messages are built as ROS 2 dataclasses with frtools' typestore; for a ROS 1 bag they are
migrated to the ROS 1 (Noetic) definitions first, so one scene description serves every format.
The scenes are analytic, so each test knows the true ranges and velocities:

- `wall_depth_bag`: a depth camera looking at a wall across the x axis while the robot drives
  straight at it; the image is rendered by intersecting every pixel ray with the wall plane.
- `wall_scan_bag`: a laser mounted backwards 10 cm behind the base (the Neato's mount), a
  full-circle scan of a wall segment 2 m ahead, no-return rays as inf or 0.0.
"""

from __future__ import annotations

import io
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from rosbags.convert.converter import migrate_message
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from frtools.logs import messages as msgs
from frtools.logs.typestore import msg_class, typestore
from frtools.robot.depth_to_range import pixel_rays
from frtools.robot.frames import OPTICAL_FROM_LINK, rpy_matrix

ROS1 = get_typestore(Stores.ROS1_NOETIC)
# Noetic's store lacks tf2_msgs; its ROS 1 definition is one line.
ROS1.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                 "tf2_msgs/msg/TFMessage"))
FORMATS = ("ros1", "sqlite3", "mcap")
T0_NS = 1_700_000_000_000_000_000
"""Bag epoch of the synthetic runs (a real-looking wall-clock start)."""


@dataclass
class BagSpec:
    """Messages to write: (topic, msgtype, log_ns, ROS 2 message, publisher) rows."""

    rows: list[tuple[str, str, int, Any, str]] = field(default_factory=list)

    def add(self, topic: str, msg: Any, log_ns: int, *, publisher: str = "/node") -> None:
        self.rows.append((topic, msg.__msgtype__, int(log_ns), msg, publisher))


def write_bag(path: Path, spec: BagSpec, fmt: str) -> Path:
    """Write `spec` as a ROS 1 .bag (fmt 'ros1') or a ROS 2 bag folder ('sqlite3', 'mcap')."""
    rows = sorted(spec.rows, key=lambda r: r[2])
    if fmt == "ros1":
        path = path.with_suffix(".bag")
        cache: dict[str, object] = {}
        with Writer1(path) as writer:
            conns: dict[tuple[str, str], Any] = {}
            for topic, typ, t, msg, pub in rows:
                key = (topic, pub)
                if key not in conns:
                    conns[key] = writer.add_connection(topic, typ, typestore=ROS1, callerid=pub)
                m1 = migrate_message(typestore(), ROS1, typ, typ, cache, msg)
                writer.write(conns[key], t, ROS1.serialize_ros1(m1, typ))
        return path
    plugin = StoragePlugin.SQLITE3 if fmt == "sqlite3" else StoragePlugin.MCAP
    store = typestore()
    with Writer2(path, version=8, storage_plugin=plugin) as writer:
        conns2: dict[str, Any] = {}
        for topic, typ, t, msg, _pub in rows:
            if topic not in conns2:
                conns2[topic] = writer.add_connection(topic, typ, typestore=store)
            writer.write(conns2[topic], t, store.serialize_cdr(msg, typ))
    return path


def write_map(path: Path, text: str) -> Path:
    """An import map file."""
    path.write_text(text)
    return path


# --- scene pieces ---------------------------------------------------------------------------------
def compressed_depth_msg(depth_m: np.ndarray, t_ns: int, *, fmt: str,
                         frame: str = "camera_depth_optical_frame", depth_max: float = 10.0,
                         depth_quantization: float = 100.0) -> Any:
    """sensor_msgs/CompressedImage as compressed_depth_image_transport publishes it: a 12-byte
    ConfigHeader (int32 format, float32 depthParam[2]) and a 16-bit PNG (made with Pillow).

    '16UC1; compressedDepth': millimetres. '32FC1; compressedDepth': inverse depth quantised as
    the publisher does (A = z0 (z0 + 1), B = 1 - A / depth_max, q = A / d + B, 0 beyond
    depth_max or for no return). Any other format: a JPEG of a grey colour image.
    """
    a = depth_quantization * (depth_quantization + 1.0)
    b = 1.0 - a / depth_max
    if fmt.startswith("16UC1"):
        px = np.rint(depth_m * 1000).astype(np.uint16)
        body = _png(Image.fromarray(px))
    elif fmt.startswith("32FC1"):
        with np.errstate(divide="ignore"):
            q = np.where((depth_m > 0) & (depth_m < depth_max), a / depth_m + b, 0.0)
        body = _png(Image.fromarray(q.astype(np.uint16)))  # C++ casts truncate too
    else:
        grey = np.full((*depth_m.shape, 3), 128, np.uint8)
        out = io.BytesIO()
        Image.fromarray(grey).save(out, format="JPEG")
        body = out.getvalue()
    data = struct.pack("<iff", 0, a, b) + body if "compressedDepth" in fmt else body
    return msg_class("sensor_msgs/msg/CompressedImage")(
        header=msgs.header(t_ns, frame), format=fmt, data=np.frombuffer(data, np.uint8))


def _png(img: Any) -> bytes:
    out = io.BytesIO()
    img.save(out, format="PNG")
    return bytes(out.getvalue())


def image_msg(depth_m: np.ndarray, t_ns: int, *, encoding: str = "32FC1",
              frame: str = "camera_depth_optical_frame") -> Any:
    """sensor_msgs/Image of a depth image (H, W) metres in the given encoding; an encoding with
    a ';' (`16UC1; compressedDepth`, `bgr8; jpeg compressed bgr8`) gives a CompressedImage."""
    if ";" in encoding:
        return compressed_depth_msg(depth_m, t_ns, fmt=encoding, frame=frame)
    h, w = depth_m.shape
    if encoding == "32FC1":
        data = depth_m.astype("<f4").reshape(-1).view(np.uint8)
        step = 4 * w
    elif encoding == "16UC1":
        data = np.rint(depth_m * 1000).astype("<u2").reshape(-1).view(np.uint8)
        step = 2 * w
    else:  # e.g. rgb8: three bytes a pixel, content irrelevant
        data = np.zeros(h * w * 3, np.uint8)
        step = 3 * w
    return msg_class("sensor_msgs/msg/Image")(header=msgs.header(t_ns, frame), height=h,
                                              width=w, encoding=encoding, is_bigendian=0,
                                              step=step, data=data)


def wall_depth(*, distance_m: float, intrinsics: tuple[float, float, float, float],
               height: int, width: int, cam_pose: tuple[float, ...]) -> np.ndarray:
    """(H, W) z-depth of an infinite wall at base x = distance_m (floor at base z = 0 too)."""
    rot = rpy_matrix(*cam_pose[3:]) @ OPTICAL_FROM_LINK.T
    dirs = pixel_rays(height, width, intrinsics=intrinsics) @ rot.T  # per metre of z-depth
    ox, _, oz = cam_pose[:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        d_wall = np.where(dirs[:, 0] > 0, (distance_m - ox) / dirs[:, 0], np.inf)
        d_floor = np.where(dirs[:, 2] < 0, -oz / dirs[:, 2], np.inf)
    depth = np.minimum(d_wall, d_floor)
    return np.where(np.isfinite(depth), depth, 0.0).reshape(height, width).astype(np.float32)


def odometry_msg(t_ns: int, *, x: float, y: float, yaw: float, vx: float, vy: float,
                 wz: float, child: str = "base_link") -> Any:
    """nav_msgs/Odometry with the twist as given (the caller chooses its frame)."""
    m = msgs.odometry(t_ns, x=x, y=y, yaw=yaw, vx=vx, vy=vy, wz=wz)
    m.child_frame_id = child
    return m


def static_tf(t_ns: int, *, parent: str, child: str, xyz: tuple[float, float, float],
              yaw: float) -> Any:
    """tf2_msgs/TFMessage of one transform rotated by `yaw` about z."""
    return msgs.tf_message([msgs.transform(t_ns, parent=parent, child=child, x=xyz[0],
                                           y=xyz[1], z=xyz[2],
                                           quat_xyzw=(0, 0, math.sin(yaw / 2),
                                                      math.cos(yaw / 2)))])


def scan_msg(ranges: np.ndarray, t_ns: int, *, angle_min: float, angle_increment: float,
             frame: str, range_max: float = 5.0) -> Any:
    """sensor_msgs/LaserScan as a laser driver writes it."""
    return msg_class("sensor_msgs/msg/LaserScan")(
        header=msgs.header(t_ns, frame), angle_min=angle_min,
        angle_max=angle_min + angle_increment * (len(ranges) - 1),
        angle_increment=angle_increment, time_increment=0.0, scan_time=0.2, range_min=0.02,
        range_max=range_max, ranges=np.asarray(ranges, np.float32),
        intensities=np.zeros(0, np.float32))


def laser_wall_ranges(*, angles: np.ndarray, laser_xy: tuple[float, float], laser_yaw: float,
                      wall_x: float, half_width: float, no_return: float) -> np.ndarray:
    """Ranges a laser at laser_xy (base frame), turned by laser_yaw, measures to the wall
    segment x = wall_x, |y| <= half_width; `no_return` where a ray misses it."""
    dx, dy = np.cos(angles + laser_yaw), np.sin(angles + laser_yaw)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dx > 1e-9, (wall_x - laser_xy[0]) / dx, np.inf)
    y_hit = laser_xy[1] + t * dy
    hit = np.isfinite(t) & (np.abs(y_hit) <= half_width)
    return np.where(hit, t, no_return).astype(np.float32)


# --- whole scenes ---------------------------------------------------------------------------------
CAM_POSE = (0.2, 0.0, 0.3, 0.0, 0.1, 0.0)
"""Camera link on the base: 20 cm ahead, 30 cm up, pitched 0.1 rad down."""


def camera_intrinsics(width: int, height: int) -> tuple[float, float, float, float]:
    """Pinhole intrinsics of the contract's 102 deg camera at another resolution."""
    return msgs.camera_intrinsics(width, height)


@dataclass(frozen=True)
class WallRun:
    """A robot driving straight at a wall, seen by a depth camera."""

    speed: tuple[float, float] = (0.5, 0.2)
    """Body-frame vx, vy (m/s): the wall stays square to the robot."""
    yaw: float = 0.6
    start: tuple[float, float] = (1.0, 2.0)
    wall_m: float = 4.0
    """Wall distance from the base origin at t = 0 (along the robot's x axis)."""
    duration_s: float = 3.0
    camera_hz: float = 30.0
    odom_hz: float = 100.0
    size: tuple[int, int] = (96, 54)
    encoding: str = "32FC1"
    twist_frame: str = "child"

    def distance(self, t_s: np.ndarray) -> np.ndarray:
        """Wall distance from the base origin at time t_s after the start."""
        return self.wall_m - self.speed[0] * np.asarray(t_s)


def wall_depth_bag(path: Path, fmt: str, run: WallRun = WallRun()) -> Path:
    """Depth camera + camera_info + 100 Hz odometry + 10 Hz TwistStamped commands + tf_static."""
    spec = BagSpec()
    width, height = run.size
    intr = camera_intrinsics(width, height)
    link = rpy_matrix(*CAM_POSE[3:])
    from frtools.robot.frames import matrix_quat

    q = matrix_quat(link @ OPTICAL_FROM_LINK.T)
    spec.add("/tf_static", msgs.tf_message([msgs.transform(
        T0_NS, parent="base_link", child="camera_depth_optical_frame", x=CAM_POSE[0],
        y=CAM_POSE[1], z=CAM_POSE[2], quat_xyzw=q)]), T0_NS)
    vx, vy = run.speed
    c, s = math.cos(run.yaw), math.sin(run.yaw)
    for i in range(int(run.duration_s * run.odom_hz) + 1):
        t = i / run.odom_hz
        t_ns = T0_NS + round(t * 1e9)
        x, y = run.start[0] + (c * vx - s * vy) * t, run.start[1] + (s * vx + c * vy) * t
        tw = (vx, vy) if run.twist_frame == "child" else (c * vx - s * vy, s * vx + c * vy)
        spec.add("/odom", odometry_msg(t_ns, x=x, y=y, yaw=run.yaw, vx=tw[0], vy=tw[1], wz=0.0),
                 t_ns + 2_000_000)
    for i in range(int(run.duration_s * run.camera_hz) + 1):
        t = i / run.camera_hz
        t_ns = T0_NS + round(t * 1e9)
        depth = wall_depth(distance_m=float(run.distance(t)), intrinsics=intr, height=height,
                           width=width, cam_pose=CAM_POSE)
        spec.add("/camera/depth/image_raw", image_msg(depth, t_ns, encoding=run.encoding),
                 t_ns + 5_000_000)
        if i % 10 == 0:
            info = msgs.camera_info(t_ns, width=width, height=height)
            spec.add("/camera/depth/camera_info", info, t_ns + 5_000_000)
    for i in range(int(run.duration_s * 10) + 1):
        t_ns = T0_NS + i * 100_000_000
        spec.add("/cmd_vel", msgs.twist_stamped(t_ns, vx=vx, vy=vy, wz=0.0), t_ns)
    return write_bag(path, spec, fmt)


DEPTH_MAP = """
robot = "synthetic"
[topics]
depth = "/camera/depth/image_raw"
camera_info = "/camera/depth/camera_info"
odometry = "/odom"
command = "/cmd_vel"
[odometry]
twist = "{twist}"
[camera]
band_m = [0.1, 1.0]
"""


@dataclass(frozen=True)
class ScanRun:
    """A stationary robot facing a wall segment, with a full-circle laser mounted off the base."""

    laser_xy: tuple[float, float] = (-0.1016, 0.0)
    laser_yaw: float = math.pi
    """The Neato's mount: backwards, 10 cm behind the base origin."""
    wall_m: float = 2.0
    half_width: float = 1.0
    no_return: float = 0.0
    on_tf_static: bool = False
    """The laser transform on /tf_static (TurtleBot 4) or repeated on /tf (Neato)."""
    duration_s: float = 3.0
    scan_hz: float = 5.0
    publishers: int = 2
    """Scans alternate between this many publishers (connections) of /scan (ROS 1 only)."""


def wall_scan_bag(path: Path, fmt: str, run: ScanRun = ScanRun()) -> Path:
    """Laser scans + 10 Hz odometry (standing still at the origin) + the laser's transform."""
    spec = BagSpec()
    angles = np.deg2rad(np.arange(-180.0, 181.0, 1.0))  # 361 rays, both ends at +-pi
    ranges = laser_wall_ranges(angles=angles, laser_xy=run.laser_xy, laser_yaw=run.laser_yaw,
                               wall_x=run.wall_m, half_width=run.half_width,
                               no_return=run.no_return)
    ranges[(ranges > 5.0) & np.isfinite(ranges)] = 7.5  # beyond range_max: no return too
    laser_tf = static_tf(T0_NS, parent="base_link", child="base_laser_link",
                         xyz=(run.laser_xy[0], run.laser_xy[1], 0.09), yaw=run.laser_yaw)
    if run.on_tf_static:
        spec.add("/tf_static", laser_tf, T0_NS)
    for i in range(int(run.duration_s * 10) + 1):
        t_ns = T0_NS + i * 100_000_000
        spec.add("/odom", odometry_msg(t_ns, x=0.0, y=0.0, yaw=0.0, vx=0.0, vy=0.0, wz=0.0),
                 t_ns + 1_000_000)
        if not run.on_tf_static:
            tf = static_tf(t_ns, parent="base_link", child="base_laser_link",
                           xyz=(run.laser_xy[0], run.laser_xy[1], 0.09), yaw=run.laser_yaw)
            spec.add("/tf", tf, t_ns + 1_000_000, publisher="/laser_to_base")
    for i in range(int(run.duration_s * run.scan_hz) + 1):
        t_ns = T0_NS + round(i / run.scan_hz * 1e9)
        msg = scan_msg(ranges, t_ns, angle_min=-math.pi, angle_increment=math.radians(1.0),
                       frame="base_laser_link")
        # Stamped at the start of the sweep, received 0.4 s later (the Neato does this).
        spec.add("/scan", msg, t_ns + 400_000_000, publisher=f"/laser{i % run.publishers}")
    return write_bag(path, spec, fmt)


SCAN_MAP = """
robot = "synthetic"
ranges = "scan"
[topics]
scan = "/scan"
odometry = "/odom"
[sync]
tolerance_s = 0.13
"""


@pytest.fixture
def synth() -> Any:
    """The bag builders as a namespace: synth.wall_depth_bag(path, fmt, synth.WallRun()), ..."""

    class _Synth:
        pass

    ns = _Synth()
    for name, value in {
        "BagSpec": BagSpec, "write_bag": write_bag, "write_map": write_map,
        "WallRun": WallRun, "wall_depth_bag": wall_depth_bag, "DEPTH_MAP": DEPTH_MAP,
        "ScanRun": ScanRun, "wall_scan_bag": wall_scan_bag, "SCAN_MAP": SCAN_MAP,
        "image_msg": image_msg, "compressed_depth_msg": compressed_depth_msg,
        "odometry_msg": odometry_msg, "scan_msg": scan_msg,
        "static_tf": static_tf, "wall_depth": wall_depth,
        "laser_wall_ranges": laser_wall_ranges, "camera_intrinsics": camera_intrinsics,
        "CAM_POSE": CAM_POSE, "T0_NS": T0_NS, "FORMATS": FORMATS,
    }.items():
        setattr(ns, name, value)
    return ns
