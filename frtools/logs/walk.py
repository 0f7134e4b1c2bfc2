"""The MCAP record walker under `read_log`: chunks checked (CRC, decompression) and opened,
messages dispatched to per-channel lists, every other record handed to a callback.

It parses only what frtools needs and skips message indexes, which makes it several times
faster than mcap's StreamReader. A chunk whose compressed bytes do not decode, or whose records
fail its CRC, is recorded as a `DamagedChunk` and none of its records are used.
"""

from __future__ import annotations

import mmap
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class DamagedChunk:
    """A chunk whose bytes are not what was written (bit rot, a bad copy): left out whole."""

    offset: int
    """Byte offset of the chunk record in the file."""
    start_ns: int
    end_ns: int
    """The chunk's message_start_time .. message_end_time (log time), from its header."""
    reason: str

    def describe(self) -> str:
        """One line: where the chunk is, the log time it spans, and what is wrong with it."""
        return (f"damaged chunk at byte {self.offset} ({self.start_ns / 1e9:.2f}.."
                f"{self.end_ns / 1e9:.2f} s of log time): {self.reason}; its messages are "
                "left out")



OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
OP_ATTACHMENT, OP_METADATA = 0x09, 0x0C
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQ")
_MESSAGE_HEAD_SIZE = 22  # channel u16, sequence u32, log_time u64, publish_time u64
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_FOOTER = struct.Struct("<QQI")  # summary_start, summary_offset_start, summary_crc
_CHANNEL_HEAD = struct.Struct("<HHI")  # id, schema id, topic length (the topic follows)
Sink = dict[int, list[tuple[int, bytes]] | None]
"""channel id -> the payload list its messages go to (None: not kept)."""


def _decompress(compression: str, payload: bytes | memoryview, size: int) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        data: bytes = lz4.frame.decompress(payload)  # lz4 ships no type hints
        return data
    if compression == "":
        return bytes(payload)
    raise ValueError(f"unsupported chunk compression {compression!r}")


@dataclass
class WalkState:
    """What the walk fills besides the sink: counts, damage, and messages of unknown channels."""

    counts: dict[int, list[int]] = field(default_factory=dict)
    """channel id -> [count, first log time, last log time]."""
    damaged: list[DamagedChunk] = field(default_factory=list)
    pending: dict[int, list[tuple[int, bytes]]] = field(default_factory=dict)
    """Messages of channels not defined yet: their Channel record was in a damaged chunk. They
    go to the sink when the summary's copy of the Channel record comes."""
    buffered: set[int] | None = None
    """The channel ids whose messages go to `pending` while undefined (None: every id). A copy
    of every payload of a channel that no record will define, or of a topic not asked for,
    would only be thrown away at the end."""


def walk(data: bytes | mmap.mmap, on_record: Any, sink: Sink, state: WalkState
          ) -> tuple[bool, str]:
    """Walk the records of an MCAP file held in memory; returns (truncated, reason).

    Messages (inside chunks or not) are counted per channel and appended to their `sink` list;
    other records go to on_record(opcode, buffer, body_start, body_end). Message indexes and the
    summary's index records are skipped without parsing: the walk only needs the data section.
    A record that runs past the end of the file ends the walk (the readable part ends there),
    and so does a summary section that fails the footer's CRC (the data before it is whole).
    """
    pos, n = len(MCAP_MAGIC), len(data)
    try:
        while pos + 9 <= n:
            _op, length = _RECORD_HEAD.unpack_from(data, pos)
            end = pos + 9 + length
            if end > n:
                return True, "the last record is cut off (file ends inside it)"
            _walk_block(data, pos, end, on_record, sink, state)
            pos = end
    except _Footer as footer:
        summary_start, _offsets, crc = _FOOTER.unpack_from(data, footer.body)
        if crc and summary_start and summary_start <= footer.body and crc != zlib.crc32(
                data[summary_start: footer.body + 16]):
            return True, "the summary section fails its CRC check (damaged after the data)"
        return False, ""
    return True, "no footer"


def summary_topics(data: bytes | mmap.mmap) -> dict[int, str] | None:
    """channel id -> topic of the Channel records in the file's summary section, read before
    the walk (a damaged chunk's channels are defined only there); {} for a file without a
    summary (no footer: a `.partial` log, or none written); None when the summary cannot be
    trusted (it fails its CRC or does not parse)."""
    n = len(data)
    footer_at = n - len(MCAP_MAGIC) - 9 - _FOOTER.size
    if footer_at < len(MCAP_MAGIC) or data[n - len(MCAP_MAGIC):] != MCAP_MAGIC:
        return {}
    op, length = _RECORD_HEAD.unpack_from(data, footer_at)
    if op != OP_FOOTER or length != _FOOTER.size:
        return {}
    start, _offsets, crc = _FOOTER.unpack_from(data, footer_at + 9)
    if not start:
        return {}
    if not len(MCAP_MAGIC) <= start <= footer_at or (
            crc and crc != zlib.crc32(data[start: footer_at + 9 + 16])):
        return None
    topics: dict[int, str] = {}
    pos = start
    try:
        while pos < footer_at:
            op, length = _RECORD_HEAD.unpack_from(data, pos)
            if op == OP_CHANNEL:
                chan, _schema, tlen = _CHANNEL_HEAD.unpack_from(data, pos + 9)
                at = pos + 9 + _CHANNEL_HEAD.size
                topics[chan] = bytes(data[at: at + tlen]).decode()
            pos += 9 + length
    except (struct.error, UnicodeDecodeError):
        return None
    return topics if pos == footer_at else None


def _open_chunk(buf: bytes | mmap.mmap, pos: int, body: int, end: int
                ) -> tuple[bytes | None, DamagedChunk | None]:
    """(decompressed records, None) of the chunk record at buf[pos:end], or (None, what is
    wrong) if its compressed data does not decode or its records fail the chunk's CRC."""
    start_ns, end_ns, size, crc, clen = _CHUNK_HEAD.unpack_from(buf, body)
    try:
        at = body + _CHUNK_HEAD.size
        compression = bytes(buf[at: at + clen]).decode()
        at += clen
        rlen = struct.unpack_from("<Q", buf, at)[0]
        if at + 8 + rlen > end:
            raise ValueError(f"its records length {rlen} runs past the chunk")
        with memoryview(buf) as view:
            inner = _decompress(compression, view[at + 8: at + 8 + rlen], size)
    except Exception as err:  # any decoder's error means damaged bytes
        return None, DamagedChunk(pos, start_ns, end_ns, "its compressed data does not decode "
                                  f"({type(err).__name__}: {err})")
    if len(inner) != size:
        return None, DamagedChunk(pos, start_ns, end_ns, f"it decompresses to {len(inner)} "
                                  f"bytes, its header says {size}")
    if crc and zlib.crc32(inner) != crc:  # crc 0: the writer did not set one
        return None, DamagedChunk(pos, start_ns, end_ns, "its records fail the chunk's CRC "
                                  "check")
    return inner, None


def _walk_block(buf: bytes | mmap.mmap, pos: int, stop: int, on_record: Any, sink: Sink,
                state: WalkState) -> None:
    """The records in buf[pos:stop], descending into chunks. A plain function, not a closure:
    a recursive closure is a reference cycle that would keep the payloads alive until the
    cyclic garbage collector happens to run."""
    head, msg_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    counts = state.counts
    while pos < stop:
        op, length = head(buf, pos)
        body, end = pos + 9, pos + 9 + length
        if op == OP_MESSAGE:
            chan, _seq, log_time = msg_head(buf, body)
            c = counts.get(chan)
            if c is None:
                counts[chan] = [1, log_time, log_time]
            else:
                c[0] += 1
                if log_time < c[1]:
                    c[1] = log_time
                if log_time > c[2]:
                    c[2] = log_time
            target = sink.get(chan)
            if target is not None:
                target.append((log_time, buf[body + _MESSAGE_HEAD_SIZE: end]))
            elif chan not in sink and (state.buffered is None or chan in state.buffered):
                state.pending.setdefault(chan, []).append(
                    (log_time, buf[body + _MESSAGE_HEAD_SIZE: end]))
        elif op == OP_CHUNK:
            inner, damage = _open_chunk(buf, pos, body, end)
            if inner is None:
                assert damage is not None
                state.damaged.append(damage)
            else:
                _walk_block(inner, 0, len(inner), on_record, sink, state)
        elif op == OP_FOOTER:
            raise _Footer(body)
        else:
            on_record(op, buf, body, end)
        pos = end


class _Footer(Exception):  # noqa: N818  not an error: it stops the walk at the footer
    """The footer record: the file is complete (if the summary's CRC agrees)."""

    def __init__(self, body: int) -> None:
        super().__init__(body)
        self.body = body
        """Offset of the footer's fields."""


__all__ = ["MCAP_MAGIC", "OP_ATTACHMENT", "OP_CHANNEL", "OP_METADATA", "OP_SCHEMA",
           "DamagedChunk", "Sink", "WalkState", "summary_topics", "walk"]
