"""LogWriter: one MCAP file per run, ROS 2 profile, CDR messages, zstd chunks.

The file is written as `<name>.mcap.partial` and renamed to `<name>.mcap` only when the run
finished cleanly, so a file without the suffix is always complete. Chunks are flushed at least
once per second of log time, so a recorder killed mid-run loses at most about one second.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import struct
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

import mcap.writer as mcap_writer
import zstandard
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from frtools import __version__
from frtools.constants import SCHEMA_VERSION
from frtools.errors import LogError
from frtools.logs import topics
from frtools.logs.typestore import typestore

PARTIAL_SUFFIX = ".partial"
FLUSH_EVERY_NS = 1_000_000_000
CHUNK_BYTES = 8 * 1024 * 1024
"""Big enough that chunks close on the one-second flush, not on size."""
ZSTD_LEVEL = 1
"""zstd level of the chunks. mcap's Writer compresses at zstd's default level 3 with a fresh
context per chunk; level 1 with one context per log compresses a recorded go1 episode's chunks
(7.7 s, 5.2 MB of messages, mostly depth images) in 9 ms instead of 17 ms, about an eighth of
what logging costs, for a file 7 % larger (0.89 against 0.83 MB)."""


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""A Message record's opcode, length, channel id, sequence, log time and publish time."""
_MESSAGE_FIELDS_BYTES = 2 + 4 + 8 + 8


class _Compressor:
    """Stands in for the zstandard module inside mcap.writer while a _Writer finishes a chunk
    (mcap.writer calls `zstandard.compress(data)`, with no option for the level)."""

    def __init__(self, level: int) -> None:
        self._compressor = zstandard.ZstdCompressor(level=level)

    def compress(self, data: bytes) -> bytes:
        return self._compressor.compress(data)


class _Writer(Writer):
    """mcap's Writer with a cheaper add_message for chunked files: the same bytes, the same
    statistics and message indexes, without a Message object and five small stream writes per
    message (most of the Python cost of writing a log), and chunks compressed at ZSTD_LEVEL.

    It reaches into the Writer's chunk builder and statistics; if an mcap release names them
    differently, `fast` is False and messages go through the public add_message. If mcap.writer
    no longer compresses through its `zstandard` module global, chunks keep mcap's own level.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._compressor = _Compressor(ZSTD_LEVEL)
        self._stats: Any = getattr(self, "_Writer__statistics", None)
        self._builder: Any = getattr(self, "_Writer__chunk_builder", None)
        self._chunk_bytes: int = getattr(self, "_Writer__chunk_size", 0)
        self._finalize: Any = getattr(self, "_Writer__finalize_chunk", None)
        buffer = getattr(getattr(self._builder, "record_writer", None), "_buffer", None)
        self.fast = None not in (self._stats, self._builder, self._finalize, buffer) and all(
            hasattr(self._builder, name) for name in (
                "num_messages", "message_start_time", "message_end_time", "message_indices")) \
            and hasattr(self._stats, "channel_message_counts")

    @contextlib.contextmanager
    def _compressing(self) -> Iterator[None]:
        """mcap.writer compresses with this writer's compressor inside the block."""
        if getattr(mcap_writer, "zstandard", None) is not zstandard:
            yield
            return
        setattr(mcap_writer, "zstandard", self._compressor)  # noqa: B010  (not exported)
        try:
            yield
        finally:
            setattr(mcap_writer, "zstandard", zstandard)  # noqa: B010

    def flush(self) -> None:
        """Writer.flush (finishes the chunk in progress) at ZSTD_LEVEL."""
        with self._compressing():
            super().flush()  # type: ignore[no-untyped-call]  # mcap's Writer is unannotated

    def finish(self) -> None:
        """Writer.finish (the last chunk and the summary) at ZSTD_LEVEL."""
        with self._compressing():
            super().finish()  # type: ignore[no-untyped-call]  # mcap's Writer is unannotated

    def add_message(self, channel_id: int, log_time: int, data: bytes | bytearray,
                    publish_time: int, sequence: int = 0) -> None:
        """What Writer.add_message does for a chunked file, in fewer Python steps."""
        if not self.fast:
            with self._compressing():
                super().add_message(channel_id=channel_id, log_time=log_time, data=bytes(data),
                                    publish_time=publish_time, sequence=sequence)
            return
        stats, chunk = self._stats, self._builder
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        # The buffer is replaced when a chunk ends: look it up per message.
        buffer = chunk.record_writer._buffer
        offset = buffer.tell()
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = MessageIndex(channel_id=channel_id,
                                                                     records=[])
        index.records.append((log_time, offset))
        chunk.num_messages += 1
        buffer.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS_BYTES + len(data),
                                        channel_id, sequence, log_time, publish_time))
        buffer.write(data)
        if buffer.tell() > self._chunk_bytes:
            with self._compressing():
                self._finalize()


@functools.cache
def _schema_text(typename: str) -> tuple[bytes, str]:
    """(ros2msg definition, RIHS01 type hash) of a message type: the same for every log, and
    generating them costs more per log than a second of its messages."""
    store = typestore()
    msgdef, _ = store.generate_msgdef(typename, ros_version=2)
    return msgdef.encode(), store.hash_rihs01(typename)


def _meta_value(value: Any) -> str:
    """MCAP metadata values are strings; structured values are JSON."""
    if isinstance(value, str):
        return value
    return json.dumps(value, sort_keys=True)


class LogWriter:
    """Context manager writing one contract log.

    >>> with LogWriter(path, run_meta={...}, scene_json=text) as log:
    ...     log.write(topics.ODOM, messages.odometry(...), t_ns)
    ...     log.set_outcome({...})

    On a clean exit the file is finished and renamed into place. If the block raises, the MCAP
    is still finished (readable) but keeps its `.partial` name so nothing mistakes it for a
    complete run.
    """

    def __init__(self, path: Path | str, *, run_meta: dict[str, Any],
                 scene_json: str | None = None, flush_every_ns: int = FLUSH_EVERY_NS) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise LogError(f"{self.path}: a log must be named *.mcap")
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self._run_meta = {"schema_version": SCHEMA_VERSION, "frtools_version": __version__,
                          **run_meta}
        self._scene_json = scene_json
        self._flush_every_ns = flush_every_ns
        self._outcome: dict[str, Any] | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._last_flush_ns: int | None = None
        self._writer: _Writer | None = None
        self._stream: Any = None
        self._store = typestore()
        self.counts: dict[str, int] = {}

    # --- lifecycle ------------------------------------------------------------------------------
    def __enter__(self) -> LogWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(complete=exc_type is None)

    def open(self) -> None:
        """Create the `.partial` file and write the header, run metadata and scene attachment."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.partial_path, "wb")  # noqa: SIM115  (closed in close())
        except OSError as err:
            raise LogError(f"{self.path.parent}: cannot write log ({err.strerror})") from err
        self._writer = _Writer(self._stream, chunk_size=CHUNK_BYTES,
                               compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=f"frtools {__version__}")
        self._writer.add_metadata(topics.META_RUN,
                                  {k: _meta_value(v) for k, v in self._run_meta.items()})
        if self._scene_json is not None:
            # create_time 0 (not the wall clock), so that recording is byte-for-byte repeatable.
            self._writer.add_attachment(create_time=0, log_time=0,
                                        name=topics.SCENE_ATTACHMENT, media_type="application/json",
                                        data=self._scene_json.encode())
        self._writer.flush()

    def close(self, *, complete: bool = True) -> Path:
        """Write the outcome metadata and the summary; rename into place if `complete`."""
        if self._writer is None:
            return self.path if complete else self.partial_path
        if self._outcome is not None:
            self._writer.add_metadata(topics.META_OUTCOME,
                                      {k: _meta_value(v) for k, v in self._outcome.items()})
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self._writer = None
        if complete:
            os.replace(self.partial_path, self.path)
            return self.path
        return self.partial_path

    # --- content -------------------------------------------------------------------------------
    def set_outcome(self, outcome: dict[str, Any]) -> None:
        """The `frtools.outcome` metadata, written when the log is closed."""
        self._outcome = dict(outcome)

    def _channel(self, topic: str, typename: str) -> int:
        channel = self._channels.get(topic)
        if channel is not None:
            return channel
        assert self._writer is not None
        msgdef, type_hash = _schema_text(typename)
        schema = self._schemas.get(typename)
        if schema is None:
            schema = self._writer.register_schema(name=typename, encoding="ros2msg",
                                                  data=msgdef)
            self._schemas[typename] = schema
        qos = ""
        if topic == topics.TF_STATIC:
            # Latched, so that late-joining ROS tools see the static transforms.
            qos = ("- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
                   "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
                   "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n"
                   "  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n"
                   "    nsec: 4294967295\n  avoid_ros_namespace_conventions: false\n")
        channel = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=schema,
            metadata={"offered_qos_profiles": qos,
                      "topic_type_hash": type_hash},
        )
        self._channels[topic] = channel
        return channel

    def write(self, topic: str, msg: Any, t_ns: int, *, typename: str | None = None) -> None:
        """Serialise `msg` (a typestore dataclass) and write it at log time `t_ns`."""
        if self._writer is None:
            raise LogError(f"{self.path}: write after close")
        typename = typename or msg.__msgtype__
        spec = topics.BY_TOPIC.get(topic)
        if spec is not None and spec.typename != typename:
            raise LogError(f"{self.path}: topic {topic} must be {spec.typename}, not {typename}")
        data = self._store.serialize_cdr(msg, typename)
        self.write_raw(topic, typename, data, t_ns)

    def write_raw(self, topic: str, typename: str, data: bytes | bytearray | memoryview,
                  t_ns: int) -> None:
        """Write an already serialised CDR payload."""
        writer = self._writer
        assert writer is not None
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channel(topic, typename)
        t_ns = int(t_ns)
        writer.add_message(channel, t_ns, data if isinstance(data, bytes | bytearray)
                           else bytes(data), t_ns)
        counts = self.counts
        counts[topic] = counts.get(topic, 0) + 1
        if self._last_flush_ns is None:
            self._last_flush_ns = t_ns
        elif t_ns - self._last_flush_ns >= self._flush_every_ns:
            writer.flush()
            self._last_flush_ns = t_ns
