"""Shared test set-up: tests run on the CPU with few threads, so the suite is steady on 2 cores."""

from __future__ import annotations

import functools
import importlib.util
import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")


# --- Damaging logs ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ChunkSpan:
    """Where one chunk of an MCAP file lies: its compressed records and its log time range."""

    offset: int
    start_ns: int
    end_ns: int
    data_at: int
    data_len: int


class Damage:
    """Bit rot for tests: find a log's chunks and change bytes inside one's compressed data."""

    @staticmethod
    def chunks(path: Path) -> list[ChunkSpan]:
        """The chunk records of an MCAP file, in file order (parsed by hand, not by frtools)."""
        data = path.read_bytes()
        out, pos = [], 8
        while pos + 9 <= len(data):
            op, length = struct.unpack_from("<BQ", data, pos)
            if op == 0x06:
                start, end, _size, _crc, clen = struct.unpack_from("<QQQII", data, pos + 9)
                at = pos + 9 + 32 + clen
                (rlen,) = struct.unpack_from("<Q", data, at)
                out.append(ChunkSpan(pos, start, end, at + 8, rlen))
            if op == 0x02:
                break
            pos += 9 + length
        return out

    @staticmethod
    def chunk(path: Path, index: int, *, mode: str = "bit", out: Path | None = None) -> ChunkSpan:
        """Damage chunk `index`'s compressed data: flip one bit in the middle ('bit'), invert
        16 bytes there ('bytes16'), or zero the compressed frame's first 4 bytes, so that it no
        longer decompresses ('frame'); written to `out` (default: in place). Returns the chunk."""
        span = Damage.chunks(path)[index]
        data = bytearray(path.read_bytes())
        mid = span.data_at + span.data_len // 2
        if mode == "bit":
            data[mid] ^= 0x10
        elif mode == "bytes16":
            data[mid: mid + 16] = bytes(b ^ 0xFF for b in data[mid: mid + 16])
        else:
            data[span.data_at: span.data_at + 4] = bytes(4)
        (out or path).write_bytes(bytes(data))
        return span


@pytest.fixture
def damage() -> type[Damage]:
    """Helpers that damage a log's chunks (tests of CRC checking)."""
    return Damage


# --- The repository's scripts as modules --------------------------------------------------------
REPO = Path(__file__).resolve().parents[1]


@functools.cache
def _load_script(relative: str) -> ModuleType:
    path = REPO / relative
    spec = importlib.util.spec_from_file_location(path.stem + "_script", path)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def repo_script() -> Callable[[str], ModuleType]:
    """Load a script of the repository that is not in the package (pipelines/tune.py,
    benchmarks/run_all.py) by its path from the repository root, once per session."""
    return _load_script
