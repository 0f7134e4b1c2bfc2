"""Range sources of a bag: LaserScan or depth images, and how chosen messages become 90-ray
fields (`RangeSource.ranges`).

The sensor's pose on the base comes from tf (/tf_static, then unchanging /tf edges), else from
the map (`scan.pose`, `camera.pose`). Depth sources also keep a decoder of their raw frames, for
the /camera/depth/* topics of the log and for the learned perception net.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.errors import BagError
from frtools.logs import topics
from frtools.robot import bag as B
from frtools.robot.depth_image import decode_depth
from frtools.robot.depth_to_range import depth_to_ranges
from frtools.robot.frames import OPTICAL_FROM_LINK, Rigid
from frtools.robot.mapping import BagMap
from frtools.robot.scan_to_range import scan_to_ranges


@dataclass
class RangeSource:
    """The range source: its times and how to turn chosen messages into 90-ray fields."""

    kind: str
    t_ns: NDArray[np.int64]
    convert: Any
    """f(indices (N,)) -> (N, J) ranges."""
    depth: Any = None
    """f(indices) -> (N, H, W) metres (depth sources only)."""
    intrinsics: tuple[float, float, float, float] | None = None
    cam_on_base: Rigid | None = None
    frame: str = ""
    static: list[tuple[str, Rigid]] = field(default_factory=list)
    """(child frame, T_base_child) to write on /tf_static."""

    def ranges(self, pick: NDArray[np.int64]) -> NDArray[np.float32]:
        out = np.full((len(pick), C.J), C.R_MAX, dtype=np.float32)
        ok = pick >= 0
        if ok.any():
            out[ok] = self.convert(pick[ok])
        return out


def _sensor_pose(tree: Any, *, base: str, frame: str, pose: tuple[float, ...] | None,
                 what: str, field_name: str, where: str) -> Rigid:
    found: Rigid | None = tree.lookup(base, frame, moving=(base,)) if frame else None
    if found is not None:
        return found
    if pose is not None:
        return Rigid.from_pose(pose)
    raise BagError(f"{where}: the {what} frame '{frame}' is not connected to '{base}' in "
                   f"/tf_static or /tf, and the map has no {field_name}; tf frames: "
                   f"{', '.join(tree.frames()) or 'none'}")


def scan_source(stream: B.Stream, *, bag_map: BagMap, tree: Any, where: str) -> RangeSource:
    base = bag_map.odometry.base_frame
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, msg in enumerate(stream.msgs):
        frame = bag_map.scan.frame or msg.header.frame_id.lstrip("/")
        key = (frame, float(msg.angle_min), float(msg.angle_increment), len(msg.ranges),
               float(msg.range_min), float(msg.range_max))
        groups.setdefault(key, []).append(i)
    poses = {}
    for key in groups:
        frame = key[0]
        if frame not in poses:
            poses[frame] = _sensor_pose(tree, base=base, frame=frame, pose=bag_map.scan.pose,
                                        what="laser", field_name="scan.pose", where=where)
    group_of = np.empty(len(stream.msgs), dtype=np.int64)
    keys = list(groups)
    for g, key in enumerate(keys):
        group_of[groups[key]] = g

    def convert(idx: NDArray[np.int64]) -> NDArray[np.float32]:
        out = np.empty((len(idx), C.J), dtype=np.float32)
        for g, key in enumerate(keys):
            rows = np.flatnonzero(group_of[idx] == g)
            if not len(rows):
                continue
            scans = np.stack([np.asarray(stream.msgs[int(i)].ranges, dtype=np.float32)
                              for i in idx[rows]])
            frame, amin, ainc, _n, rmin, rmax = key
            out[rows] = scan_to_ranges(scans, angle_min=amin, angle_increment=ainc,
                                       range_min=rmin, range_max=rmax,
                                       laser_on_base=poses[frame])
        return out

    return RangeSource(kind="scan", t_ns=stream.t_ns, convert=convert,
                   static=[(f, p) for f, p in sorted(poses.items(), key=lambda x: x[0])])


def depth_source(bag: B.Bag, streams: dict[str, B.Stream], roles: dict[str, str], *,
                  bag_map: BagMap, tree: Any, where: str) -> RangeSource:
    stream = streams[roles["depth"]]
    topic = stream.topic
    first = bag.decode(stream.msgs[0], stream.types[0])
    decode_depth(first, where=f"{where}: {topic}")  # encoding check before any work
    info = streams.get(roles.get("camera_info", ""))
    if info is not None and len(info):
        k = np.asarray(info.msgs[0].k, dtype=np.float64)
        intrinsics = (float(k[0]), float(k[4]), float(k[2]), float(k[5]))
        if intrinsics[0] <= 0 or intrinsics[1] <= 0:
            raise BagError(f"{where}: {info.topic} has no intrinsics (K is zero); set "
                           "camera.intrinsics in the map")
    else:
        assert bag_map.camera.intrinsics is not None
        fx, fy, cx, cy = bag_map.camera.intrinsics
        intrinsics = (fx, fy, cx, cy)
    frame = bag_map.camera.frame or first.header.frame_id.lstrip("/")
    base = bag_map.odometry.base_frame
    found = tree.lookup(base, frame, moving=(base,)) if frame else None
    if found is not None:
        # A tf frame of a camera is usually its optical frame (z forward); a link frame
        # (x forward) is recognised by its name not ending in "optical_frame".
        cam_link = found if not frame.endswith("optical_frame") else Rigid(
            found.rot @ OPTICAL_FROM_LINK, found.trans)
    else:
        cam_link = _sensor_pose(tree, base=base, frame="", pose=bag_map.camera.pose,
                                what="camera", field_name="camera.pose", where=where)
    zmin, zmax = (b - bag_map.camera.base_height_m for b in bag_map.camera.band_m)
    cam_pose = cam_link.pose()

    def depth(idx: NDArray[np.int64]) -> NDArray[np.float32]:
        frames = [decode_depth(bag.decode(stream.msgs[int(i)], stream.types[int(i)]),
                               where=f"{where}: {topic}") for i in idx]
        shapes = {f.shape for f in frames}
        if len(shapes) > 1:
            raise BagError(f"{where}: {topic} changes image size ({sorted(shapes)})")
        return np.stack(frames)

    def convert(idx: NDArray[np.int64]) -> NDArray[np.float32]:
        out = np.empty((len(idx), C.J), dtype=np.float32)
        for lo in range(0, len(idx), 64):
            out[lo:lo + 64] = depth_to_ranges(depth(idx[lo:lo + 64]), intrinsics=intrinsics,
                                              cam_pose_on_base=cam_pose, band=(zmin, zmax))
        return out

    optical = Rigid(cam_link.rot @ OPTICAL_FROM_LINK.T, cam_link.trans)
    return RangeSource(kind="depth", t_ns=stream.t_ns, convert=convert, depth=depth,
                   intrinsics=intrinsics, cam_on_base=cam_link, frame=frame,
                   static=[(topics.FRAME_CAMERA, optical)])


def fit_contract_camera(depth: NDArray[np.float32], intrinsics: tuple[float, ...]
                        ) -> tuple[NDArray[np.float32], tuple[float, float, float, float]]:
    """Centre-crop to 16:9 and resample (nearest) to the contract's 160 x 90 camera.

    depth: (B, H, W) metres. Returns ((B, 90, 160), adjusted (fx, fy, cx, cy)).
    """
    _, h, w = depth.shape
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    if (h, w) == (C.CAM_HEIGHT, C.CAM_WIDTH):
        return depth, (fx, fy, cx, cy)
    aspect = C.CAM_WIDTH / C.CAM_HEIGHT
    cw, ch = (round(h * aspect), h) if w / h > aspect else (w, round(w / aspect))
    ox, oy = (w - cw) // 2, (h - ch) // 2
    sx, sy = C.CAM_WIDTH / cw, C.CAM_HEIGHT / ch
    us = ox + np.minimum(((np.arange(C.CAM_WIDTH) + 0.5) / sx).astype(np.int64), cw - 1)
    vs = oy + np.minimum(((np.arange(C.CAM_HEIGHT) + 0.5) / sy).astype(np.int64), ch - 1)
    out = depth[:, vs][:, :, us]
    return out, (fx * sx, fy * sy, (cx - ox + 0.5) * sx - 0.5, (cy - oy + 0.5) * sy - 0.5)


def perception_ranges(source: RangeSource, pick: NDArray[np.int64], net: Any
                       ) -> NDArray[np.float32]:
    out = np.full((len(pick), C.J), C.R_MAX, dtype=np.float32)
    rows = np.flatnonzero(pick >= 0)
    for lo in range(0, len(rows), 64):
        sel = rows[lo:lo + 64]
        assert source.intrinsics is not None
        depth, _ = fit_contract_camera(source.depth(pick[sel]), source.intrinsics)
        clipped = np.where((depth >= C.DEPTH_MIN) & (depth <= C.DEPTH_MAX), depth, 0.0)
        _, r90 = net.predict(clipped.astype(np.float32))
        out[sel] = np.clip(r90, 1e-3, C.R_MAX)
    return out

__all__ = ["RangeSource", "depth_source", "fit_contract_camera", "perception_ranges",
           "scan_source"]
