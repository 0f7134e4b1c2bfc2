"""Builders for the contract's messages from numpy values, so no caller assembles ROS types by hand.

Time is always `t_ns`, integer nanoseconds of log time. Poses are planar (x, y, yaw) in the world
(`odom`) frame; twists are body-frame (REP-103: x forward, y left, yaw counter-clockwise).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Nodetype

from frtools import constants as C
from frtools.logs import topics
from frtools.logs.typestore import msg_class

if TYPE_CHECKING:
    from rosbags.typesys.store import MsgType

_ZERO36 = np.zeros(36, dtype=np.float64)


def stamp(t_ns: int) -> Any:
    """builtin_interfaces/Time for a log time."""
    return msg_class("builtin_interfaces/msg/Time")(sec=int(t_ns // 1_000_000_000),
                                                     nanosec=int(t_ns % 1_000_000_000))


def header(t_ns: int, frame_id: str) -> Any:
    """std_msgs/Header."""
    return msg_class("std_msgs/msg/Header")(stamp=stamp(t_ns), frame_id=frame_id)


def stamp_ns(hdr: Any) -> int:
    """Log time of a decoded std_msgs/Header."""
    return int(hdr.stamp.sec) * 1_000_000_000 + int(hdr.stamp.nanosec)


def yaw_quaternion(yaw: float) -> Any:
    """geometry_msgs/Quaternion of a rotation about z."""
    return msg_class("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                     w=math.cos(yaw / 2))


def quaternion_yaw(q: Any) -> float:
    """Yaw (rad) of a geometry_msgs/Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _vec3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return msg_class("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def _point(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return msg_class("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=float(z))


def laser_scan(ranges_m: NDArray[np.floating], t_ns: int, *, bearings_rad: NDArray[np.floating]
               = C.BEARINGS_RAD, frame_id: str = topics.FRAME_BASE) -> Any:
    """sensor_msgs/LaserScan of a planar range field at evenly spaced ascending bearings.

    ranges_m: (J,) metres in (0, R_MAX]; R_MAX means no return within the clip.
    """
    n = len(bearings_rad)
    inc = float(bearings_rad[1] - bearings_rad[0]) if n > 1 else 0.0
    return msg_class("sensor_msgs/msg/LaserScan")(
        header=header(t_ns, frame_id),
        angle_min=float(bearings_rad[0]), angle_max=float(bearings_rad[-1]),
        angle_increment=inc, time_increment=0.0, scan_time=C.DT,
        range_min=0.0, range_max=C.R_MAX,
        ranges=np.ascontiguousarray(ranges_m, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )


def depth_image(depth_m: NDArray[np.floating], t_ns: int, *,
                frame_id: str = topics.FRAME_CAMERA) -> Any:
    """sensor_msgs/Image, 16UC1 millimetres, of a z-depth image (H, W) in metres.

    Values outside the depth clip become 0 (no return), the ROS convention for 16UC1.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    mm = np.where((depth >= C.DEPTH_MIN) & (depth <= C.DEPTH_MAX), np.rint(depth * 1000.0), 0)
    h, w = depth.shape
    return msg_class("sensor_msgs/msg/Image")(
        header=header(t_ns, frame_id), height=h, width=w, encoding="16UC1", is_bigendian=0,
        step=w * 2, data=mm.astype("<u2").reshape(-1).view(np.uint8),
    )


def camera_intrinsics(width: int = C.CAM_WIDTH, height: int = C.CAM_HEIGHT,
                      hfov_deg: float = C.CAM_HFOV_DEG) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) of a pinhole camera with square pixels and the given horizontal FOV."""
    fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return fx, fx, (width - 1) / 2.0, (height - 1) / 2.0


def camera_info(t_ns: int, *, width: int = C.CAM_WIDTH, height: int = C.CAM_HEIGHT,
                hfov_deg: float = C.CAM_HFOV_DEG, frame_id: str = topics.FRAME_CAMERA) -> Any:
    """sensor_msgs/CameraInfo of the ideal pinhole depth camera."""
    fx, fy, cx, cy = camera_intrinsics(width, height, hfov_deg)
    k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
    p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = msg_class("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0,
                                                        width=0, do_rectify=False)
    return msg_class("sensor_msgs/msg/CameraInfo")(
        header=header(t_ns, frame_id), height=height, width=width, distortion_model="plumb_bob",
        d=np.zeros(5, dtype=np.float64), k=k, r=np.eye(3).reshape(-1), p=p, binning_x=0,
        binning_y=0, roi=roi,
    )


def _pose(x: float, y: float, yaw: float, z: float = 0.0) -> Any:
    return msg_class("geometry_msgs/msg/Pose")(position=_point(x, y, z),
                                               orientation=yaw_quaternion(yaw))


def odometry(t_ns: int, *, x: float, y: float, yaw: float, vx: float, vy: float, wz: float,
             z: float = 0.0) -> Any:
    """nav_msgs/Odometry: world-frame pose, body-frame twist (child frame base_link)."""
    pose = msg_class("geometry_msgs/msg/PoseWithCovariance")(pose=_pose(x, y, yaw, z),
                                                            covariance=_ZERO36.copy())
    twist = msg_class("geometry_msgs/msg/Twist")(linear=_vec3(vx, vy), angular=_vec3(0, 0, wz))
    twist_cov = msg_class("geometry_msgs/msg/TwistWithCovariance")(twist=twist,
                                                                  covariance=_ZERO36.copy())
    return msg_class("nav_msgs/msg/Odometry")(header=header(t_ns, topics.FRAME_WORLD),
                                              child_frame_id=topics.FRAME_BASE, pose=pose,
                                              twist=twist_cov)


def transform(t_ns: int, *, parent: str, child: str, x: float, y: float, z: float,
              quat_xyzw: Sequence[float]) -> Any:
    """geometry_msgs/TransformStamped."""
    q = msg_class("geometry_msgs/msg/Quaternion")(x=float(quat_xyzw[0]), y=float(quat_xyzw[1]),
                                                  z=float(quat_xyzw[2]), w=float(quat_xyzw[3]))
    tr = msg_class("geometry_msgs/msg/Transform")(translation=_vec3(x, y, z), rotation=q)
    return msg_class("geometry_msgs/msg/TransformStamped")(header=header(t_ns, parent),
                                                           child_frame_id=child, transform=tr)


def tf_message(transforms: Sequence[Any]) -> Any:
    """tf2_msgs/TFMessage."""
    return msg_class("tf2_msgs/msg/TFMessage")(transforms=list(transforms))


def base_tf(t_ns: int, *, x: float, y: float, yaw: float, z: float = 0.0) -> Any:
    """/tf message odom -> base_link."""
    return tf_message([transform(t_ns, parent=topics.FRAME_WORLD, child=topics.FRAME_BASE, x=x,
                                 y=y, z=z, quat_xyzw=(0.0, 0.0, math.sin(yaw / 2),
                                                      math.cos(yaw / 2)))])


def twist_stamped(t_ns: int, *, vx: float, vy: float, wz: float) -> Any:
    """geometry_msgs/TwistStamped body-frame command."""
    twist = msg_class("geometry_msgs/msg/Twist")(linear=_vec3(vx, vy), angular=_vec3(0, 0, wz))
    return msg_class("geometry_msgs/msg/TwistStamped")(header=header(t_ns, topics.FRAME_BASE),
                                                       twist=twist)


def pose_stamped(t_ns: int, *, x: float, y: float, yaw: float = 0.0) -> Any:
    """geometry_msgs/PoseStamped in the world frame (the goal)."""
    return msg_class("geometry_msgs/msg/PoseStamped")(header=header(t_ns, topics.FRAME_WORLD),
                                                      pose=_pose(x, y, yaw))


def _color(r: float, g: float, b: float, a: float = 1.0) -> Any:
    return msg_class("std_msgs/msg/ColorRGBA")(r=r, g=g, b=b, a=a)


def marker_array(t_ns: int, obstacles: Sequence[dict[str, Any]]) -> Any:
    """visualization_msgs/MarkerArray of obstacles, each a dict with
    `id`, `shape` ('cylinder' | 'box'), `x`, `y`, `yaw`, `size` (cylinder: [radius, height];
    box: [length, width, height] full extents)."""
    marker_cls = msg_class("visualization_msgs/msg/Marker")
    duration = msg_class("builtin_interfaces/msg/Duration")(sec=0, nanosec=200_000_000)
    markers = []
    for ob in obstacles:
        size = [float(v) for v in ob["size"]]
        if ob["shape"] == "cylinder":
            kind, scale, z = marker_cls.CYLINDER, _vec3(2 * size[0], 2 * size[0], size[1]), size[1]
        else:
            kind, scale, z = marker_cls.CUBE, _vec3(size[0], size[1], size[2]), size[2]
        markers.append(replace(
            _empty_marker(), header=header(t_ns, topics.FRAME_WORLD), ns="obstacles",
            id=int(ob["id"]), type=kind, action=marker_cls.ADD,
            pose=_pose(ob["x"], ob["y"], ob.get("yaw", 0.0), z / 2.0), scale=scale,
            color=_color(0.9, 0.4, 0.1, 0.9), lifetime=duration))
    return msg_class("visualization_msgs/msg/MarkerArray")(markers=markers)


@functools.cache
def _empty_marker() -> Any:
    """A Marker with every field empty or zero, whatever fields this typestore's definition has
    (newer ones add texture fields); marker_array replaces the ones it sets."""
    return _default_instance(msg_class("visualization_msgs/msg/Marker"))


def _default_instance(cls: type[MsgType]) -> Any:
    from frtools.logs.typestore import typestore

    store = typestore()
    values: dict[str, Any] = {}
    for name, desc in store.fielddefs[cls.__msgtype__][1]:
        if desc[0] == Nodetype.BASE:
            base = desc[1][0]
            values[name] = "" if base == "string" else (False if base == "bool" else 0)
        elif desc[0] == Nodetype.NAME:  # nested message
            values[name] = _default_instance(store.types[desc[1]])
        elif desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            uint8 = desc[1][0] == (Nodetype.BASE, ("uint8", 0))
            values[name] = np.zeros(0, dtype=np.uint8) if uint8 else []
    return cls(**values)


def range_forecast(t_ns: int, *, forecaster: str, ranges_m: NDArray[np.floating], risk: float,
                   used: bool) -> Any:
    """frtools_msgs/RangeForecast. ranges_m: (K, J) metres, step 1 first."""
    ranges = np.ascontiguousarray(ranges_m, dtype=np.float32)
    steps, bearings = ranges.shape
    return msg_class("frtools_msgs/msg/RangeForecast")(
        header=header(t_ns, topics.FRAME_BASE), forecaster=forecaster, steps=steps,
        bearings=bearings, dt=C.DT, ranges=ranges.reshape(-1), risk=float(risk), used=bool(used),
    )


def planner_decision(t_ns: int, *, headings_rad: NDArray[np.floating],
                     clearance_m: NDArray[np.floating], speed_bound_mps: NDArray[np.floating],
                     utility: NDArray[np.floating], proximity: NDArray[np.bool_],
                     current_proximity: bool, chosen: int, braking: bool, realigning: bool,
                     vx: float, vy: float, wz: float, field_source: str = "forecast",
                     disagreement_m: float = float("nan"),
                     conflict: NDArray[np.bool_] | None = None, risk_level: float = 0.0,
                     slow_profile: bool = False) -> Any:
    """frtools_msgs/PlannerDecision. clearance_m: (M, K) per heading and step; field_source:
    forecast, persistence_far or persistence_invalid; conflict: (M,) per heading."""
    def f32(a: NDArray[np.floating]) -> NDArray[np.float32]:
        return np.ascontiguousarray(a, dtype=np.float32).reshape(-1)

    return msg_class("frtools_msgs/msg/PlannerDecision")(
        header=header(t_ns, topics.FRAME_BASE), headings=f32(headings_rad),
        clearance=f32(clearance_m), speed_bound=f32(speed_bound_mps), utility=f32(utility),
        proximity=np.ascontiguousarray(proximity, dtype=np.bool_).reshape(-1),
        current_proximity=bool(current_proximity), chosen=int(chosen), braking=bool(braking),
        realigning=bool(realigning), vx=float(vx), vy=float(vy), wz=float(wz),
        field_source=str(field_source), disagreement=float(disagreement_m),
        conflict=np.ascontiguousarray(np.zeros(0, dtype=bool) if conflict is None else conflict,
                                      dtype=np.bool_).reshape(-1),
        risk_level=float(risk_level), slow_profile=bool(slow_profile),
    )


def contact_event(t_ns: int, *, kind: str, robot_body: str, other_body: str,
                  force_n: float) -> Any:
    """frtools_msgs/ContactEvent (kind: 'obstacle' or 'base')."""
    return msg_class("frtools_msgs/msg/ContactEvent")(
        header=header(t_ns, topics.FRAME_BASE), kind=kind, robot_body=robot_body,
        other_body=other_body, force=float(force_n),
    )
