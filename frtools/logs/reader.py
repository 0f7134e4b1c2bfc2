"""Reading contract logs: a tolerant sequential reader and numpy-view decoders.

`read_log` maps the file and walks it record by record, so a log whose recorder was killed (no
summary, a torn last chunk) is read up to its last complete chunk and reported as truncated
instead of failing. Every chunk is checked before its records are used: one whose compressed
bytes do not decode, or whose decompressed records fail the chunk's CRC, is reported as damaged
(`LogContents.damaged`, with its time range) and none of its messages are kept (the walk itself
is frtools.logs.walk). Scans, odometry and images are decoded straight from the CDR bytes with
numpy (one pass over all messages of a fixed layout); everything else goes through rosbags'
deserialiser.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
import struct
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, Channel, Metadata, Schema
from numpy.typing import NDArray

from frtools import constants as C
from frtools.errors import LogError
from frtools.logs import topics
from frtools.logs.messages import quaternion_yaw
from frtools.logs.typestore import typestore
from frtools.logs.walk import (
    MCAP_MAGIC,
    OP_ATTACHMENT,
    OP_CHANNEL,
    OP_METADATA,
    OP_SCHEMA,
    DamagedChunk,
    Sink,
    WalkState,
    summary_topics,
    walk,
)


@dataclass(frozen=True)
class ChannelInfo:
    """What one topic of a log holds."""

    topic: str
    typename: str
    encoding: str
    count: int
    first_ns: int
    last_ns: int

    @property
    def rate_hz(self) -> float:
        """Mean message rate over the topic's own span (0 for fewer than two messages)."""
        if self.count < 2 or self.last_ns <= self.first_ns:
            return 0.0
        return (self.count - 1) / ((self.last_ns - self.first_ns) / 1e9)


@dataclass
class LogContents:
    """A log read into memory: channels, metadata, attachments and the payloads asked for."""

    path: Path
    channels: dict[str, ChannelInfo]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    truncated: bool
    """The file ends before its footer (recorder killed, disk full, copy cut short)."""
    truncation_reason: str
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    """topic -> [(log_time_ns, cdr payload)] in file order, for the topics requested."""
    sha256: str = ""
    """Hex digest of the file's bytes as read (only with read_log(..., digest=True))."""
    damaged: list[DamagedChunk] = field(default_factory=list)
    """Chunks that fail their CRC or do not decompress, in file order; their messages are in
    neither `messages` nor the channel counts."""

    @property
    def last_ns(self) -> int:
        """The last message time in the file (0 if it has no message)."""
        return max((c.last_ns for c in self.channels.values() if c.count), default=0)

    @property
    def first_ns(self) -> int:
        """The first message time in the file (0 if it has no message). Channels without
        messages (none written, or all in damaged chunks) are left out: their times are 0, not
        times of the log's clock."""
        return min((c.first_ns for c in self.channels.values() if c.count), default=0)

    def run_meta(self) -> dict[str, Any]:
        """`frtools.run` metadata with JSON values decoded (raises LogError if absent)."""
        return decode_metadata(self.metadata_required(topics.META_RUN))

    def outcome(self) -> dict[str, Any] | None:
        """`frtools.outcome` metadata with JSON values decoded, or None (run did not finish)."""
        raw = self.metadata.get(topics.META_OUTCOME)
        return None if raw is None else decode_metadata(raw)

    def scene(self) -> dict[str, Any] | None:
        """The scene attachment as a dict, or None for a log without one (robot logs)."""
        data = self.attachments.get(topics.SCENE_ATTACHMENT)
        return None if data is None else json.loads(data)

    def metadata_required(self, name: str) -> dict[str, str]:
        """A metadata record that the contract requires (LogError naming the file if absent)."""
        try:
            return self.metadata[name]
        except KeyError:
            raise LogError(f"{self.path}: no '{name}' metadata; not an frtools log") from None

    def require(self, topic: str, typename: str | None = None) -> list[tuple[int, bytes]]:
        """The payloads of a required topic, checking its type (LogError naming file and topic)."""
        info = self.channels.get(topic)
        if info is None:
            raise LogError(f"{self.path}: missing required topic {topic}")
        if typename is not None and info.typename != typename:
            raise LogError(f"{self.path}: topic {topic} has type {info.typename}, "
                           f"expected {typename}")
        return self.messages.get(topic, [])


def decode_metadata(raw: dict[str, str]) -> dict[str, Any]:
    """A metadata record's values decoded as JSON; a value that is not JSON stays a string."""
    out: dict[str, Any] = {}
    for key, value in raw.items():
        try:
            out[key] = json.loads(value)
        except ValueError:  # json.JSONDecodeError included
            out[key] = value
    return out


def read_log(path: Path | str, *, topics_wanted: Iterable[str] | None = (),
             sort_messages: bool = True, digest: bool = False) -> LogContents:
    """Read a log. `topics_wanted`: topics whose payloads to keep (None keeps all, () none).

    `sort_messages=False` keeps each topic's payloads in file order (to detect timestamps that
    go backwards); by default they are sorted by log time. `digest=True` also hashes the bytes
    read (sha256, in a thread alongside the parsing), so the file is read only once.
    Raises LogError naming the file if it is not an MCAP file at all; a torn end is not an error
    (see `LogContents.truncated`), nor is a damaged chunk (see `LogContents.damaged`).
    """
    path = Path(path)
    keep_all = topics_wanted is None
    wanted = set() if topics_wanted is None else set(topics_wanted)
    schemas: dict[int, Schema] = {}
    chan_by_id: dict[int, Channel] = {}
    state = WalkState()
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    messages: dict[str, list[tuple[int, bytes]]] = {t: [] for t in wanted}
    truncated, reason = True, "no footer"
    try:
        with open(path, "rb") as stream:
            size = os.fstat(stream.fileno()).st_size
            # Mapped, not read: the file's pages are not heap memory, so reading log after log
            # does not fragment the heap (a log can be tens of MB).
            data: bytes | mmap.mmap = (mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
                                       if size >= len(MCAP_MAGIC) else stream.read())
    except OSError as err:
        raise LogError(f"{path}: cannot open ({err.strerror})") from err
    if data[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise LogError(f"{path}: not an MCAP file")
    sink: Sink = {}
    # Messages whose Channel record was in a damaged chunk wait for the summary's copy; only
    # those of topics asked for, and only if the summary defines them, are kept meanwhile.
    known = summary_topics(data)
    if known is not None:
        state.buffered = {chan for chan, topic in known.items() if keep_all or topic in wanted}

    def on_record(op: int, buf: bytes, body: int, end: int) -> None:
        # The first definition of an id wins: the data section's copy comes from a chunk that
        # passed its CRC; the summary's copy only fills in for one lost in a damaged chunk.
        if op == OP_CHANNEL:
            ch = Channel.read(ReadDataStream(BytesIO(buf[body:end])))
            if ch.id in chan_by_id:
                return
            chan_by_id[ch.id] = ch
            target = (messages.setdefault(ch.topic, [])
                      if keep_all or ch.topic in wanted else None)
            sink[ch.id] = target
            queued = state.pending.pop(ch.id, None)
            if queued is not None and target is not None:
                target.extend(queued)
        elif op == OP_SCHEMA:
            schema = Schema.read(ReadDataStream(BytesIO(buf[body:end])))
            schemas.setdefault(schema.id, schema)
        elif op == OP_METADATA:
            meta = Metadata.read(ReadDataStream(BytesIO(buf[body:end])))
            metadata[meta.name] = dict(meta.metadata)
        elif op == OP_ATTACHMENT:
            att = Attachment.read(ReadDataStream(BytesIO(buf[body:end])))
            attachments[att.name] = bytes(att.data)

    hasher = None
    if digest:  # hashlib releases the GIL on large buffers: hash while the records are parsed
        hasher = ThreadPoolExecutor(max_workers=1)
        hashed = hasher.submit(lambda: hashlib.sha256(data).hexdigest())
    try:
        truncated, reason = walk(data, on_record, sink, state)
    except Exception as err:  # a torn record ends the readable part
        truncated, reason = True, f"{type(err).__name__} after the last complete record"
    finally:
        if hasher is not None:
            hasher.shutdown(wait=True)
    sha256 = hashed.result() if hasher is not None else ""
    if isinstance(data, mmap.mmap):
        data.close()
    channels: dict[str, ChannelInfo] = {}
    for chan_id, ch in chan_by_id.items():
        schema = schemas.get(ch.schema_id)
        n, first, last = state.counts.get(chan_id, [0, 0, 0])
        prev = channels.get(ch.topic)
        if prev is not None:  # the same topic on several channels: merge
            if n:
                first = min(first, prev.first_ns) if prev.count else first
                last = max(last, prev.last_ns)
            else:
                first, last = prev.first_ns, prev.last_ns
            n += prev.count
        channels[ch.topic] = ChannelInfo(topic=ch.topic,
                                         typename=schema.name if schema else "",
                                         encoding=ch.message_encoding, count=n, first_ns=first,
                                         last_ns=last)
    if sort_messages:
        for msgs in messages.values():
            msgs.sort(key=lambda m: m[0])
    return LogContents(path=path, channels=channels, metadata=metadata, attachments=attachments,
                       truncated=truncated, truncation_reason=reason, messages=messages,
                       sha256=sha256, damaged=state.damaged)


# --- CDR decoders --------------------------------------------------------------------------------
_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")


def _align(pos: int, n: int) -> int:
    """CDR alignment is relative to the end of the 4-byte encapsulation header."""
    rel = pos - 4
    return 4 + ((rel + n - 1) // n) * n


def _header_end(data: bytes) -> tuple[int, int]:
    """(stamp_ns, offset after std_msgs/Header) of a little-endian CDR payload."""
    if len(data) < 16 or data[1] != 1:
        raise ValueError("not a little-endian CDR payload")
    sec = _I32.unpack_from(data, 4)[0]
    nsec = _U32.unpack_from(data, 8)[0]
    slen = _U32.unpack_from(data, 12)[0]
    return sec * 1_000_000_000 + nsec, _align(16 + slen, 4)


@dataclass(frozen=True)
class Scan:
    """A decoded sensor_msgs/LaserScan (the fields frtools uses)."""

    stamp_ns: int
    angle_min: float
    angle_max: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: NDArray[np.float32]
    """(N,) a read-only view into the payload."""


def decode_scan(data: bytes) -> Scan:
    """Decode a LaserScan CDR payload without copying its ranges."""
    stamp, pos = _header_end(data)
    amin, amax, ainc, _ti, _st, rmin, rmax = struct.unpack_from("<7f", data, pos)
    pos += 28
    n = _U32.unpack_from(data, pos)[0]
    ranges = np.frombuffer(data, dtype="<f4", count=n, offset=pos + 4)
    return Scan(stamp, amin, amax, ainc, rmin, rmax, ranges)


def _stacked(payloads: list[tuple[int, bytes]]) -> NDArray[np.uint8] | None:
    """(N, L) bytes of payloads that all have the same length and are little-endian CDR, else
    None. One join and one view, so that fixed-layout messages decode without a Python loop."""
    if not payloads:
        return None
    size = len(payloads[0][1])
    if size < 16 or any(len(data) != size for _, data in payloads):
        return None
    rows = np.frombuffer(b"".join([data for _, data in payloads]), dtype=np.uint8)
    rows = rows.reshape(len(payloads), size)
    if not (rows[:, 1] == 1).all() or not (rows[:, 12:16] == rows[0, 12:16]).all():
        return None  # big-endian, or header frame ids of different lengths
    return rows


def _f_columns(rows: NDArray[np.uint8], offset: int, count: int, dtype: str) -> NDArray[Any]:
    """(N, count) values of `dtype` at a fixed byte offset of every row (a copy)."""
    size = np.dtype(dtype).itemsize
    return np.ascontiguousarray(rows[:, offset: offset + count * size]).view(dtype)


def _ranges_offset(payloads: list[tuple[int, bytes]], rows: NDArray[np.uint8], *,
                   bearings: int) -> int | None:
    """Byte offset of the ranges array when every scan (stacked as `rows`, one layout) holds
    exactly `bearings` rays, else None (then each scan is decoded on its own, and one too short
    to hold a LaserScan is reported there)."""
    try:
        _stamp, pos = _header_end(payloads[0][1])
    except (ValueError, struct.error):
        return None
    count_at = pos + 28
    if count_at + 4 > rows.shape[1]:
        return None
    n = int(_U32.unpack_from(payloads[0][1], count_at)[0])
    if n == bearings and count_at + 4 + 4 * n <= rows.shape[1] and (
            rows[:, count_at: count_at + 4] == rows[0, count_at: count_at + 4]).all():
        return count_at + 4
    return None


def first_bad_scan(payloads: list[tuple[int, bytes]], *, bearings: int
                   ) -> tuple[int, str] | None:
    """(log time ns, what is wrong) of the first scan that does not decode or does not have
    `bearings` rays, or None if every scan does. Scans of one layout are checked in one pass."""
    rows = _stacked(payloads)
    if rows is not None and _ranges_offset(payloads, rows, bearings=bearings) is not None:
        return None
    for t_ns, data in payloads:
        try:
            rays = decode_scan(data).ranges.shape[0]
        except (ValueError, struct.error) as err:
            return t_ns, f"does not decode as a LaserScan ({err})"
        if rays != bearings:
            return t_ns, f"has {rays} rays, expected {bearings}"
    return None


def decode_scans(payloads: list[tuple[int, bytes]], *, bearings: int = C.J,
                 where: str = "") -> tuple[NDArray[np.int64], NDArray[np.float32]]:
    """(t_ns (N,), ranges (N, bearings) float32 metres) of a scan topic, by log time.

    Raises LogError (naming `where`) if a scan does not decode or has another number of rays.
    """
    t = np.fromiter((t_ns for t_ns, _ in payloads), dtype=np.int64, count=len(payloads))
    rows = _stacked(payloads)
    at = None if rows is None else _ranges_offset(payloads, rows, bearings=bearings)
    if rows is not None and at is not None:
        return t, _f_columns(rows, at, bearings, "<f4").astype(np.float32, copy=False)
    out = np.empty((len(payloads), bearings), dtype=np.float32)
    for i, (t_ns, data) in enumerate(payloads):
        try:
            scan = decode_scan(data)
        except (ValueError, struct.error) as err:
            raise LogError(f"{where}: scan at t={t_ns} ns does not decode as a LaserScan "
                           f"({err})") from err
        if scan.ranges.shape[0] != bearings:
            raise LogError(f"{where}: scan at t={t_ns} ns has {scan.ranges.shape[0]} rays, "
                           f"expected {bearings}")
        out[i] = scan.ranges
    return t, out


@dataclass(frozen=True)
class Image:
    """A decoded sensor_msgs/Image."""

    stamp_ns: int
    height: int
    width: int
    encoding: str
    step: int
    data: memoryview


def decode_image_raw(data: bytes) -> Image:
    """Decode an Image CDR payload header; `data` is a view of the pixel bytes."""
    stamp, pos = _header_end(data)
    height, width = struct.unpack_from("<II", data, pos)
    pos += 8
    elen = _U32.unpack_from(data, pos)[0]
    encoding = bytes(data[pos + 4: pos + 4 + elen]).rstrip(b"\0").decode()
    pos += 4 + elen
    big_endian = data[pos]
    pos = _align(pos + 1, 4)
    step = _U32.unpack_from(data, pos)[0]
    n = _U32.unpack_from(data, pos + 4)[0]
    if big_endian:
        raise ValueError("big-endian image data is not supported")
    return Image(stamp, height, width, encoding, step, memoryview(data)[pos + 8: pos + 8 + n])


def depth_metres(image: Image) -> NDArray[np.float32]:
    """(H, W) float32 metres of a 16UC1 (mm) or 32FC1 (m) depth image; no return -> 0.

    Raises ValueError for another encoding.
    """
    if image.encoding in ("16UC1", "mono16"):
        px = np.frombuffer(image.data, dtype="<u2")
        rows = px.reshape(image.height, image.step // 2)[:, : image.width]
        return rows.astype(np.float32) * np.float32(0.001)
    if image.encoding == "32FC1":
        px = np.frombuffer(image.data, dtype="<f4")
        rows = px.reshape(image.height, image.step // 4)[:, : image.width]
        metres: NDArray[np.float32] = np.nan_to_num(rows, nan=0.0, posinf=0.0,
                                                     neginf=0.0).astype(np.float32)
        return metres
    raise ValueError(f"unsupported depth encoding {image.encoding!r} (16UC1 or 32FC1)")


def decode_depth_images(payloads: list[tuple[int, bytes]], *, where: str = ""
                        ) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
    """(t_ns (N,), depth (N, H, W) float32 metres) of a depth image topic."""
    if not payloads:
        return np.zeros(0, np.int64), np.zeros((0, C.CAM_HEIGHT, C.CAM_WIDTH), np.float32)
    t = np.empty(len(payloads), dtype=np.int64)
    out: NDArray[np.float32] | None = None
    for i, (t_ns, data) in enumerate(payloads):
        try:
            frame = depth_metres(decode_image_raw(data))
        except ValueError as err:
            raise LogError(f"{where}: image at t={t_ns} ns: {err}") from err
        if out is None:  # one preallocated array, not a list of frames and a stacked copy
            out = np.empty((len(payloads), *frame.shape), dtype=np.float32)
        elif frame.shape != out.shape[1:]:
            raise LogError(f"{where}: image at t={t_ns} ns is {frame.shape[1]} x "
                           f"{frame.shape[0]}, the first was {out.shape[2]} x {out.shape[1]}")
        out[i] = frame
        t[i] = t_ns
    assert out is not None
    return t, out


def decode(data: bytes, typename: str) -> Any:
    """Any contract message through rosbags' deserialiser.

    Raises LogError naming the type when the bytes are not such a message (a message of another
    definition, or cut short); callers add the file and topic."""
    try:
        return typestore().deserialize_cdr(data, typename)
    except Exception as err:  # rosbags raises SerdeError, struct.error or IndexError here
        raise LogError(f"a {typename} message does not decode ({len(data)} bytes): "
                       f"{type(err).__name__}") from err


def decode_odometry(payloads: list[tuple[int, bytes]]) -> tuple[NDArray[np.int64],
                                                                 NDArray[np.float64]]:
    """(t_ns (N,), state (N, 6): x, y, yaw, vx, vy, wz) of an Odometry topic.

    x, y, yaw are the world-frame pose; vx, vy, wz the body-frame twist. Messages of one layout
    (the usual case) are decoded with numpy in one pass; others through rosbags.
    """
    t = np.fromiter((t_ns for t_ns, _ in payloads), dtype=np.int64, count=len(payloads))
    rows = _stacked(payloads)
    if rows is not None:
        first = payloads[0][1]
        _stamp, pos = _header_end(first)
        child_len = int(_U32.unpack_from(first, pos)[0])
        pose_at = _align(pos + 4 + child_len, 8)
        twist_at = pose_at + 8 * (7 + 36)
        same_child = (rows[:, pos: pos + 4] == rows[0, pos: pos + 4]).all()
        if twist_at + 48 <= rows.shape[1] and same_child:
            pose = _f_columns(rows, pose_at, 7, "<f8")  # x y z qx qy qz qw
            twist = _f_columns(rows, twist_at, 6, "<f8")  # vx vy vz wx wy wz
            qx, qy, qz, qw = pose[:, 3], pose[:, 4], pose[:, 5], pose[:, 6]
            yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
            state = np.stack([pose[:, 0], pose[:, 1], yaw, twist[:, 0], twist[:, 1], twist[:, 5]],
                             axis=1)
            return t, state.astype(np.float64, copy=False)
    out = np.empty((len(payloads), 6), dtype=np.float64)
    for i, (_t_ns, data) in enumerate(payloads):
        out[i] = odometry_state(decode(data, "nav_msgs/msg/Odometry"))
    return t, out


def odometry_state(msg: Any) -> tuple[float, float, float, float, float, float]:
    """(x, y, yaw, vx, vy, wz) of a decoded nav_msgs/Odometry: its pose in the parent frame and
    its twist as given (body frame under REP-105)."""
    p, tw = msg.pose.pose, msg.twist.twist
    return (p.position.x, p.position.y, quaternion_yaw(p.orientation), tw.linear.x,
            tw.linear.y, tw.angular.z)
