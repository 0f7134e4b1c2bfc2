"""Import maps: a TOML file saying which topics of a robot's bags hold what (pipelines/import/).

`load_map(path)` parses and checks the file into a frozen `BagMap`. Every problem is a
ConfigError naming the file and the field (`laser_scan.toml: topics.odometry: must be a string`).
The shipped maps document every field with a comment; this module is the one definition.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from frtools import constants as C
from frtools.errors import ConfigError

RANGE_SOURCES = ("depth", "scan")
ODOM_SOURCES = ("topic", "tf")
TWIST_FRAMES = ("child", "world", "differentiate")
CLOCKS = ("header", "log")
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class TopicsMap:
    """Source topic names; an empty string means the bag does not have that stream."""

    depth: str = ""
    """sensor_msgs/Image (16UC1 millimetres or 32FC1 metres) or sensor_msgs/CompressedImage in
    image_transport's compressedDepth format (16UC1 or 32FC1, PNG)."""
    camera_info: str = ""
    """sensor_msgs/CameraInfo of the depth camera ('' = `camera.intrinsics`)."""
    odometry: str = ""
    """nav_msgs/Odometry ('' with `odometry.source = "tf"`: the /tf chain world -> base)."""
    command: str = ""
    """geometry_msgs/Twist or TwistStamped, optional."""
    scan: str = ""
    """sensor_msgs/LaserScan, optional."""
    goal: str = ""
    """geometry_msgs/PoseStamped, optional (the last one counts)."""
    tf: str = "/tf"
    tf_static: str = "/tf_static"


@dataclass(frozen=True)
class OdometryMap:
    """How the robot's motion is read."""

    source: str = "topic"
    """'topic' (nav_msgs/Odometry) or 'tf' (the /tf chain world_frame -> base_frame)."""
    world_frame: str = "odom"
    base_frame: str = "base_link"
    child_frame: str = ""
    """Frame the Odometry messages describe ('' = their child_frame_id, which must then be set:
    an empty one is an error naming the topic, as for a sensor frame tf does not know)."""
    twist: str = "child"
    """Frame of the Odometry twist: 'child' (REP-105, the usual), 'world', or 'differentiate'
    (ignore it; body velocity from the pose sequence)."""


@dataclass(frozen=True)
class CameraMap:
    """The depth camera's geometry."""

    frame: str = ""
    """tf frame of the camera ('' = the image header's frame_id); looked up on the base in
    /tf_static, then in unchanging /tf edges. Optical frames (`*_optical_frame`) are handled."""
    pose: tuple[float, ...] | None = None
    """(x, y, z, roll, pitch, yaw) of the camera LINK on the base (m, rad); used when the frame is
    not in the tf tree. z forward optical axis = the link's x axis."""
    intrinsics: tuple[float, ...] | None = None
    """(fx, fy, cx, cy) pixels, when the bag has no camera_info."""
    base_height_m: float = 0.0
    """Height of the base frame's origin above the floor."""
    band_m: tuple[float, float] = (0.1, 1.0)
    """Heights above the floor (m) whose pixels count as obstacles."""


@dataclass(frozen=True)
class ScanMap:
    """The laser's geometry."""

    frame: str = ""
    """tf frame of the laser ('' = the scan header's frame_id)."""
    pose: tuple[float, ...] | None = None
    """(x, y, z, roll, pitch, yaw) of the laser on the base, when tf does not have it."""


@dataclass(frozen=True)
class SyncMap:
    """How streams at other rates meet the 20 Hz grid."""

    clock: str = "header"
    """'header': message header stamps (the sensor's time; log time where a message has none, a
    stamp of 0, or stamps more than a year from the log times: simulation time, with a
    warning); 'log': the recorder's receive time."""
    tolerance_s: float = 0.1
    """A grid frame takes the nearest message within this; a frame without one is skipped."""
    odom_tolerance_s: float = 0.1
    command_hold_s: float = 0.5
    """A command holds until the next one, for at most this long; then it reads zero (the
    base driver's command timeout)."""
    max_backward_jump_s: float = 0.05
    """Header stamps of one topic going back by more than this is a clock jump (BagError)."""


@dataclass(frozen=True)
class BagMap:
    """One import map (pipelines/import/*.toml)."""

    path: Path
    robot: str = "robot"
    stratum: str = "robot"
    controller: str = "teleop"
    """Who drove the run: 'teleop' (a person) or the robot's own navigation stack ('robot')."""
    ranges: str = ""
    """'depth' or 'scan' ('' = depth when a depth topic is mapped, else scan)."""
    goal: tuple[float, float] | None = None
    """Planar goal (x, y) in the odometry world frame, when the bag has no goal topic."""
    episode_s: float = 0.0
    """Cut bags longer than this into episodes (0 = one log per bag)."""
    topics: TopicsMap = TopicsMap()
    odometry: OdometryMap = OdometryMap()
    camera: CameraMap = CameraMap()
    scan: ScanMap = ScanMap()
    sync: SyncMap = SyncMap()

    @property
    def range_source(self) -> str:
        """'depth' or 'scan': which stream becomes /frtools/ranges."""
        if self.ranges:
            return self.ranges
        return "depth" if self.topics.depth else "scan"


_TOP = {"robot", "stratum", "controller", "ranges", "goal", "episode_s", "topics", "odometry",
        "camera", "scan", "sync"}


class _Fields:
    """Typed access to one TOML table, raising ConfigError that names file and field."""

    def __init__(self, path: Path, table: dict[str, Any], prefix: str, known: set[str]) -> None:
        self.path, self.table, self.prefix = path, table, prefix
        for key in table:
            if key not in known:
                raise self.error(key, f"unknown field (known: {', '.join(sorted(known))})")

    def error(self, key: str, why: str) -> ConfigError:
        return ConfigError(f"{self.path}: {self.prefix}{key}: {why}")

    def string(self, key: str, default: str, choices: tuple[str, ...] | None = None) -> str:
        value = self.table.get(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"must be a string, not {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}, not {value!r}")
        return value

    def number(self, key: str, default: float, *, minimum: float = 0.0) -> float:
        value = self.table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float) or \
                not math.isfinite(value) or value < minimum:
            raise self.error(key, f"must be a number >= {minimum}, not {value!r}")
        return float(value)

    def numbers(self, key: str, n: int) -> tuple[float, ...] | None:
        value = self.table.get(key)
        if value is None:
            return None
        if not isinstance(value, list) or len(value) != n or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            raise self.error(key, f"must be a list of {n} numbers, not {value!r}")
        return tuple(float(v) for v in value)

    def sub(self, key: str, known: set[str]) -> _Fields:
        value = self.table.get(key, {})
        if not isinstance(value, dict):
            raise self.error(key, "must be a table")
        return _Fields(self.path, value, f"{self.prefix}{key}.", known)


def load_map(path: Path | str) -> BagMap:
    """Parse and check an import map. ConfigError naming the file and field on any problem."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as err:
        raise ConfigError(f"{path}: cannot read map ({err.strerror})") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML ({err})") from err
    top = _Fields(path, raw, "", _TOP)
    t = top.sub("topics", set(TopicsMap.__dataclass_fields__))
    topics_map = TopicsMap(**{k: t.string(k, getattr(TopicsMap, k))
                              for k in TopicsMap.__dataclass_fields__})
    o = top.sub("odometry", set(OdometryMap.__dataclass_fields__))
    odom = OdometryMap(source=o.string("source", "topic", ODOM_SOURCES),
                       world_frame=o.string("world_frame", "odom"),
                       base_frame=o.string("base_frame", "base_link"),
                       child_frame=o.string("child_frame", ""),
                       twist=o.string("twist", "child", TWIST_FRAMES))
    c = top.sub("camera", set(CameraMap.__dataclass_fields__))
    band = c.numbers("band_m", 2) or CameraMap.band_m
    if band[1] <= band[0]:
        raise c.error("band_m", f"needs min < max, not {list(band)}")
    intr = c.numbers("intrinsics", 4)
    if intr is not None and (intr[0] <= 0 or intr[1] <= 0):
        raise c.error("intrinsics", "fx and fy must be positive")
    camera = CameraMap(frame=c.string("frame", ""), pose=c.numbers("pose", 6), intrinsics=intr,
                       base_height_m=c.number("base_height_m", 0.0, minimum=-10.0),
                       band_m=(band[0], band[1]))
    s = top.sub("scan", set(ScanMap.__dataclass_fields__))
    scan = ScanMap(frame=s.string("frame", ""), pose=s.numbers("pose", 6))
    y = top.sub("sync", set(SyncMap.__dataclass_fields__))
    sync = SyncMap(clock=y.string("clock", "header", CLOCKS),
                   tolerance_s=y.number("tolerance_s", SyncMap.tolerance_s),
                   odom_tolerance_s=y.number("odom_tolerance_s", SyncMap.odom_tolerance_s),
                   command_hold_s=y.number("command_hold_s", SyncMap.command_hold_s),
                   max_backward_jump_s=y.number("max_backward_jump_s",
                                                SyncMap.max_backward_jump_s))
    goal = top.numbers("goal", 2)
    bag_map = BagMap(
        path=path, robot=top.string("robot", "robot"),
        stratum=top.string("stratum", "robot", C.STRATA),
        controller=top.string("controller", "teleop"),
        ranges=top.string("ranges", "", ("", *RANGE_SOURCES)),
        goal=None if goal is None else (goal[0], goal[1]),
        episode_s=top.number("episode_s", 0.0),
        topics=topics_map, odometry=odom, camera=camera, scan=scan, sync=sync)
    for key in ("robot", "controller"):
        if not _NAME.match(getattr(bag_map, key)):
            raise top.error(key, "use letters, digits, '_', '-' or '.' only")
    _check_consistent(bag_map, top)
    return bag_map


def _check_consistent(m: BagMap, top: _Fields) -> None:
    """Cross-field rules: a range source that exists, odometry that can be read."""
    if m.range_source == "depth" and not m.topics.depth:
        raise top.error("topics.depth", "ranges come from depth but no depth topic is mapped")
    if m.range_source == "scan" and not m.topics.scan:
        raise top.error("topics.scan", "map a depth or a scan topic: ranges need one")
    if m.odometry.source == "topic" and not m.topics.odometry:
        raise top.error("topics.odometry", "needed with odometry.source = \"topic\" "
                        "(or set odometry.source = \"tf\")")
    if m.topics.depth and not m.topics.camera_info and m.camera.intrinsics is None:
        raise top.error("camera.intrinsics", "needed when topics.camera_info is empty")
