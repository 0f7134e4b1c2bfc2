"""Import maps: a TOML file saying which topics of a robot's bags hold what (pipelines/import/).

`load_map(path)` parses and checks the file into a frozen `BagMap`. Every problem is a
ConfigError naming the file and the field (`laser_scan.toml: topics.odometry: must be a string`).
The shipped maps document every field with a comment; this module is the one definition.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from frtools import constants as C
from frtools.config import FIELD_WORDING, coerce, read_toml, spec
from frtools.errors import ConfigError

RANGE_SOURCES = ("depth", "scan")
ODOM_SOURCES = ("topic", "tf")
TWIST_FRAMES = ("child", "world", "differentiate")
CLOCKS = ("header", "log")
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
_AT_LEAST_0 = spec(minimum=0.0)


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

    source: str = field(default="topic", metadata=spec(choices=ODOM_SOURCES))
    """'topic' (nav_msgs/Odometry) or 'tf' (the /tf chain world_frame -> base_frame)."""
    world_frame: str = "odom"
    base_frame: str = "base_link"
    child_frame: str = ""
    """Frame the Odometry messages describe ('' = their child_frame_id, which must then be set:
    an empty one is an error naming the topic, as for a sensor frame tf does not know)."""
    twist: str = field(default="child", metadata=spec(choices=TWIST_FRAMES))
    """Frame of the Odometry twist: 'child' (REP-105, the usual), 'world', or 'differentiate'
    (ignore it; body velocity from the pose sequence)."""


@dataclass(frozen=True)
class CameraMap:
    """The depth camera's geometry."""

    frame: str = ""
    """tf frame of the camera ('' = the image header's frame_id); looked up on the base in
    /tf_static, then in unchanging /tf edges. Optical frames (`*_optical_frame`) are handled."""
    pose: tuple[float, ...] | None = field(default=None, metadata=spec(length=6))
    """(x, y, z, roll, pitch, yaw) of the camera LINK on the base (m, rad); used when the frame is
    not in the tf tree. z forward optical axis = the link's x axis."""
    intrinsics: tuple[float, ...] | None = field(default=None, metadata=spec(length=4))
    """(fx, fy, cx, cy) pixels, when the bag has no camera_info."""
    base_height_m: float = field(default=0.0, metadata=spec(minimum=-10.0))
    """Height of the base frame's origin above the floor."""
    band_m: tuple[float, float] = (0.1, 1.0)
    """Heights above the floor (m) whose pixels count as obstacles."""


@dataclass(frozen=True)
class ScanMap:
    """The laser's geometry."""

    frame: str = ""
    """tf frame of the laser ('' = the scan header's frame_id)."""
    pose: tuple[float, ...] | None = field(default=None, metadata=spec(length=6))
    """(x, y, z, roll, pitch, yaw) of the laser on the base, when tf does not have it."""


@dataclass(frozen=True)
class SyncMap:
    """How streams at other rates meet the 20 Hz grid."""

    clock: str = field(default="header", metadata=spec(choices=CLOCKS))
    """'header': message header stamps (the sensor's time; log time where a message has none, a
    stamp of 0, or stamps more than a year from the log times: simulation time, with a
    warning); 'log': the recorder's receive time."""
    tolerance_s: float = field(default=0.1, metadata=_AT_LEAST_0)
    """A grid frame takes the nearest message within this; a frame without one is skipped."""
    odom_tolerance_s: float = field(default=0.1, metadata=_AT_LEAST_0)
    command_hold_s: float = field(default=0.5, metadata=_AT_LEAST_0)
    """A command holds until the next one, for at most this long; then it reads zero (the
    base driver's command timeout)."""
    max_backward_jump_s: float = field(default=0.05, metadata=_AT_LEAST_0)
    """Header stamps of one topic going back by more than this is a clock jump (BagError)."""


@dataclass(frozen=True)
class BagMap:
    """One import map (pipelines/import/*.toml)."""

    path: Path
    robot: str = "robot"
    stratum: str = field(default="robot", metadata=spec(choices=C.STRATA))
    controller: str = "teleop"
    """Who drove the run: 'teleop' (a person) or the robot's own navigation stack ('robot')."""
    ranges: str = field(default="", metadata=spec(choices=("", *RANGE_SOURCES)))
    """'depth' or 'scan' ('' = depth when a depth topic is mapped, else scan)."""
    goal: tuple[float, float] | None = None
    """Planar goal (x, y) in the odometry world frame, when the bag has no goal topic."""
    episode_s: float = field(default=0.0, metadata=_AT_LEAST_0)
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


def load_map(path: Path | str) -> BagMap:
    """Parse and check an import map. ConfigError naming the file and field on any problem."""
    path = Path(path)
    bag_map = coerce(BagMap, read_toml(path, what="map"), source=str(path),
                     wording=FIELD_WORDING, given={"path": path})
    c = bag_map.camera
    if c.band_m[1] <= c.band_m[0]:
        raise _error(path, "camera.band_m", f"needs min < max, not {list(c.band_m)}")
    if c.intrinsics is not None and (c.intrinsics[0] <= 0 or c.intrinsics[1] <= 0):
        raise _error(path, "camera.intrinsics", "fx and fy must be positive")
    for key in ("robot", "controller"):
        if not _NAME.match(getattr(bag_map, key)):
            raise _error(path, key, "use letters, digits, '_', '-' or '.' only")
    _check_consistent(bag_map)
    return bag_map


def _error(path: Path, key: str, why: str) -> ConfigError:
    return ConfigError(f"{path}: {key}: {why}")


def _check_consistent(m: BagMap) -> None:
    """Cross-field rules: a range source that exists, odometry that can be read."""
    if m.range_source == "depth" and not m.topics.depth:
        raise _error(m.path, "topics.depth", "ranges come from depth but no depth topic is mapped")
    if m.range_source == "scan" and not m.topics.scan:
        raise _error(m.path, "topics.scan", "map a depth or a scan topic: ranges need one")
    if m.odometry.source == "topic" and not m.topics.odometry:
        raise _error(m.path, "topics.odometry", "needed with odometry.source = \"topic\" "
                     "(or set odometry.source = \"tf\")")
    if m.topics.depth and not m.topics.camera_info and m.camera.intrinsics is None:
        raise _error(m.path, "camera.intrinsics", "needed when topics.camera_info is empty")
