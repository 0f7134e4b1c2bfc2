"""Reading ROS 1 and ROS 2 bags into per-topic streams of ROS 2 messages.

rosbags' `AnyReader` opens ROS 1 `.bag` files, ROS 2 bag folders and bare `.db3` / `.mcap`
storage files. ROS 1 messages are migrated to their ROS 2 form (`CameraInfo.K` becomes `k`,
`Header.seq` goes) against frtools' ROS 2 typestore, so the rest of the importer sees one
dialect. Reader errors become BagError naming the bag; an unindexed ROS 1 bag gets the reindex
hint.

Times: each message gets the clock the map asks for: its header stamp (the sensor's time), or
the recorder's log time for a message without a header or with a zero stamp. A publisher whose
header stamps lie more than a year from their log times runs another clock (simulation time, or
time since boot, while the recorder logs wall-clock time): pairing it with log-timed topics would
drop all of one side, so that connection uses its log times and the stream carries a note saying
so (`Stream.clock_notes`). A topic may have several connections (publishers); each connection's
stamps are checked for backward jumps (a reset or stepped clock) before the connections are
merged in time order.
"""

from __future__ import annotations

import hashlib
import struct
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.convert.converter import migrate_message
from rosbags.highlevel import AnyReader, AnyReaderError

from frtools.errors import BagError
from frtools.logs.messages import stamp_ns
from frtools.logs.typestore import typestore
from frtools.robot.frames import Rigid, TfTree

REINDEX_HINT = ("reindex it first: `rosbag reindex BAG` (ROS 1), or convert it with "
                "`rosbags-convert --src BAG --dst OUT`")
_STAMP = struct.Struct("<iI")
CLOCK_MISMATCH_NS = 365 * 24 * 3600 * 1_000_000_000
"""Header stamps further than this (median) from their log times are on another clock."""


@dataclass
class Stream:
    """The messages of one source topic, merged over its connections, in time order."""

    topic: str
    t_ns: NDArray[np.int64]
    """(N,) chosen clock, nanoseconds (bag epoch)."""
    msgs: list[Any]
    """ROS 2 form messages, or raw payloads for topics read lazily (see `Bag.decode`)."""
    types: list[str]
    """(N,) message type of each entry (a topic's publishers may differ)."""
    connections: int = 1
    clock_notes: list[str] = field(default_factory=list)
    """One line per connection whose header stamps were on another clock (log time used)."""

    def __len__(self) -> int:
        return len(self.msgs)


@dataclass
class Bag:
    """An open bag: its topics and a decoder for lazily read payloads."""

    path: Path
    reader: AnyReader
    store: Any = None
    """The reader's typestore, kept: the reader drops it on close, lazy payloads still need it."""
    ros2: bool = True
    topics: dict[str, list[str]] = field(default_factory=dict)
    """topic -> message types seen on its connections."""
    counts: dict[str, int] = field(default_factory=dict)
    _cache: dict[str, object] = field(default_factory=dict)

    @property
    def is_ros2(self) -> bool:
        """True for ROS 2 (CDR) storage."""
        return self.ros2

    @property
    def format(self) -> str:
        """'rosbag1', 'rosbag2-sqlite3' or 'rosbag2-mcap'."""
        if not self.is_ros2:
            return "rosbag1"
        files = [self.path] if self.path.is_file() else sorted(self.path.iterdir())
        return "rosbag2-mcap" if any(f.suffix == ".mcap" for f in files) else "rosbag2-sqlite3"

    def topic_list(self) -> str:
        """'topic (type), ...' for error messages."""
        return ", ".join(f"{t} ({'|'.join(sorted(set(ty)))})"
                         for t, ty in sorted(self.topics.items()))

    def decode(self, raw: bytes, msgtype: str) -> Any:
        """A payload of this bag as a ROS 2 form message of frtools' typestore."""
        store = self.store
        try:
            if self.is_ros2:
                return store.deserialize_cdr(raw, msgtype)
            msg = store.deserialize_ros1(raw, msgtype)
            return migrate_message(store, typestore(), msgtype, msgtype, self._cache, msg)
        except Exception as err:  # rosbags raises several kinds here
            raise BagError(f"{self.path}: cannot decode a {msgtype} message "
                           f"({type(err).__name__}: {err})") from err


@contextmanager
def open_bag(path: Path) -> Iterator[Bag]:
    """Open a bag with AnyReader; BagError naming it if that fails."""
    if not path.exists():
        raise BagError(f"{path}: no such bag file or folder")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        inside = sorted(p.name for p in path.iterdir())
        has = f"it holds {', '.join(inside[:5])}{', ...' if len(inside) > 5 else ''}" \
            if inside else "it is empty"
        raise BagError(f"{path}: not a ROS 1 bag or ROS 2 bag folder (a ROS 2 bag folder holds "
                       f"metadata.yaml; {has})")
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
    except AnyReaderError as err:
        text = " ".join(str(a) for a in err.args) or type(err).__name__
        if "not indexed" in text or "reindex" in text:
            raise BagError(f"{path}: ROS 1 bag is not indexed (recording was cut short?); "
                           f"{REINDEX_HINT}") from err
        raise BagError(f"{path}: cannot open bag ({text})") from err
    except Exception as err:  # malformed files raise from deep inside readers
        raise BagError(f"{path}: cannot open bag ({type(err).__name__}: {err})") from err
    try:
        bag = Bag(path=path, reader=reader, store=reader.typestore, ros2=bool(reader.is2))
        for conn in reader.connections:
            bag.topics.setdefault(conn.topic, []).append(conn.msgtype)
            bag.counts[conn.topic] = bag.counts.get(conn.topic, 0) + conn.msgcount
        yield bag
    finally:
        reader.close()


def source_sha256(path: Path) -> str:
    """sha256 of a bag file, or of a bag folder's files (name and bytes, in sorted order)."""
    digest = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for file in files:
        if path.is_dir():
            digest.update(file.relative_to(path).as_posix().encode() + b"\0")
        with open(file, "rb") as stream:
            for block in iter(lambda: stream.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def raw_stamp_ns(raw: bytes, *, ros2: bool) -> int:
    """Header stamp of a payload whose message starts with std_msgs/Header, without decoding.

    CDR: 4-byte encapsulation, then sec (int32), nanosec. ROS 1: seq (uint32), then sec, nsec.
    Both put the stamp at byte 4.
    """
    sec, nsec = _STAMP.unpack_from(raw, 4)
    if not ros2 and sec < 0:
        sec += 1 << 32
    return int(sec) * 1_000_000_000 + int(nsec)


def msg_stamp_ns(msg: Any) -> int:
    """Header stamp of a decoded message (0 without a header)."""
    hdr = getattr(msg, "header", None)
    return 0 if hdr is None else stamp_ns(hdr)


def read_streams(bag: Bag, wanted: dict[str, set[str]], *, lazy: frozenset[str] = frozenset(),
                 clock: str, max_backward_jump_ns: int) -> dict[str, Stream]:
    """Read the given topics in one pass.

    wanted: topic -> accepted message types (checked per connection; BagError otherwise).
    lazy: topics kept as raw payloads (large images), decoded later with `bag.decode`.
    clock: 'header' or 'log'. Raises BagError on a backward clock jump within a connection.
    """
    conns = [c for c in bag.reader.connections if c.topic in wanted]
    for conn in conns:
        if conn.msgtype not in wanted[conn.topic]:
            raise BagError(f"{bag.path}: topic {conn.topic} has type {conn.msgtype}, expected "
                           f"{' or '.join(sorted(wanted[conn.topic]))}")
    n_conns = Counter(c.topic for c in conns)
    per_conn: dict[int, tuple[list[int], list[int], list[Any], str, str]] = {}
    for conn, log_ns, raw in bag.reader.messages(connections=conns):
        entry = per_conn.setdefault(id(conn), ([], [], [], conn.topic, conn.msgtype))
        if conn.topic in lazy:
            stamp = raw_stamp_ns(raw, ros2=bag.is_ros2)
            entry[2].append(bytes(raw))
        else:
            msg = bag.decode(raw, conn.msgtype)
            stamp = msg_stamp_ns(msg)
            entry[2].append(msg)
        entry[0].append(int(log_ns))
        entry[1].append(stamp)
    merged: dict[str, list[tuple[NDArray[np.int64], list[Any], str, str]]] = {}
    for log_list, stamp_list, msgs, topic, msgtype in per_conn.values():
        log = np.asarray(log_list, dtype=np.int64)
        stamps = np.asarray(stamp_list, dtype=np.int64)
        use_header = clock == "header" and bool(np.all(stamps > 0))
        note = ""
        if use_header and other_clock(stamps, log):
            use_header = False
            note = clock_note(topic, stamps, log, several=n_conns[topic] > 1)
        t = stamps if use_header else log
        if use_header and len(t) > 1:
            jumps = np.diff(t)
            worst = int(np.argmin(jumps))
            if jumps[worst] < -max_backward_jump_ns:
                at_s = (log[worst + 1] - bag.reader.start_time) / 1e9
                raise BagError(f"{bag.path}: clock jumps backwards by {-jumps[worst] / 1e9:.3f} s "
                               f"on {topic} at {at_s:.2f} s into the bag (header stamps); "
                               "a restarted or stepped clock: split the bag there, or set "
                               "sync.clock = \"log\" in the map")
        merged.setdefault(topic, []).append((t, msgs, msgtype, note))
    streams: dict[str, Stream] = {}
    for topic, parts in merged.items():
        t_all = np.concatenate([p[0] for p in parts])
        msgs_all = [m for p in parts for m in p[1]]
        types_all = [p[2] for p in parts for _ in p[1]]
        order = np.argsort(t_all, kind="stable")
        streams[topic] = Stream(topic=topic, t_ns=t_all[order],
                                msgs=[msgs_all[i] for i in order],
                                types=[types_all[i] for i in order], connections=len(parts),
                                clock_notes=[p[3] for p in parts if p[3]])
    return streams


def other_clock(stamps: NDArray[np.int64], log_ns: NDArray[np.int64]) -> bool:
    """Whether header stamps (N,) run on another clock than the log times (N,) they came with."""
    return bool(len(stamps)) and float(np.median(np.abs(stamps - log_ns))) > CLOCK_MISMATCH_NS


def clock_note(topic: str, stamps: NDArray[np.int64], log_ns: NDArray[np.int64], *,
               several: bool = False) -> str:
    """The note of a topic (or one of its publishers) read at log time for `other_clock`."""
    years = float(np.median(np.abs(stamps - log_ns))) / (CLOCK_MISMATCH_NS)
    first = int(stamps[0]) / 1e9
    return (f"{topic}{' (one publisher)' if several else ''}: header stamps (first "
            f"{first:.1f} s) are {years:.1f} years from the log times, another clock "
            "(simulation time?): log time used for it; set sync.clock = \"log\" in the map to "
            "use log time for every topic")


def tf_tree(streams: dict[str, Stream], *, tf: str, tf_static: str) -> TfTree:
    """Static edges of the bag: all of /tf_static, and the first value of each /tf edge."""
    tree = TfTree()
    for topic, static in ((tf_static, True), (tf, False)):
        stream = streams.get(topic)
        if stream is None:
            continue
        for msg in stream.msgs:
            for tr in msg.transforms:
                tree.add(tr.header.frame_id, tr.child_frame_id, Rigid.from_msg(tr.transform),
                         static=static)
    return tree


def tf_edges(stream: Stream | None, *, clock: str, notes: list[str] | None = None,
             ) -> dict[tuple[str, str], tuple[NDArray[np.int64], list[Rigid]]]:
    """(parent, child) -> (t_ns (N,), transforms) of a /tf stream, each transform at its own
    header stamp (clock 'header') or at the message's log time (clock 'log').

    An edge whose stamps are on another clock than the log times (`other_clock`) is placed at
    the log times, with a line appended to `notes`.
    """
    out: dict[tuple[str, str], tuple[list[int], list[int], list[Rigid]]] = {}
    if stream is None:
        return {}
    for t_msg, msg in zip(stream.t_ns, stream.msgs, strict=True):
        for tr in msg.transforms:
            key = (tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"))
            stamp = (msg_stamp_ns(tr) if clock == "header" else 0) or int(t_msg)
            times, logs, values = out.setdefault(key, ([], [], []))
            times.append(stamp)
            logs.append(int(t_msg))
            values.append(Rigid.from_msg(tr.transform))
    result = {}
    for key, (times, logs, values) in out.items():
        t, log = np.asarray(times, dtype=np.int64), np.asarray(logs, dtype=np.int64)
        if other_clock(t, log):
            if notes is not None:
                notes.append(clock_note(f"{stream.topic} {key[0]} -> {key[1]}", t, log))
            t = log
        order = np.argsort(t, kind="stable")
        result[key] = (t[order], [values[i] for i in order])
    return result
