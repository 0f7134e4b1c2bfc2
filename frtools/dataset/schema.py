"""Arrow schemas of the sample and perception tables (docs/format.md, section 5).

Fixed-size lists of float32 load into numpy and torch without copies; `as_numpy` shows how.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from frtools import constants as C

SAMPLES = pa.schema([
    pa.field("log", pa.string(), nullable=False),
    pa.field("scene_id", pa.string(), nullable=False),
    pa.field("stratum", pa.string(), nullable=False),
    pa.field("t_ns", pa.int64(), nullable=False),
    pa.field("history", pa.list_(pa.float32(), C.HISTORY * C.J), nullable=False),
    pa.field("context", pa.list_(pa.float32(), C.CONTEXT_DIM), nullable=False),
    pa.field("future", pa.list_(pa.float32(), C.K * C.J), nullable=False),
    pa.field("encounter", pa.bool_(), nullable=False),
    pa.field("trigger", pa.bool_(), nullable=False),
    pa.field("label_source", pa.string(), nullable=False),
    pa.field("pose", pa.list_(pa.float32(), 3), nullable=False),
], metadata={b"frtools.table": b"samples",
             b"frtools.schema_version": str(C.SCHEMA_VERSION).encode()})
"""One row per anchor time t."""

PERCEPTION = pa.schema([
    pa.field("log", pa.string(), nullable=False),
    pa.field("scene_id", pa.string(), nullable=False),
    pa.field("stratum", pa.string(), nullable=False),
    pa.field("t_ns", pa.int64(), nullable=False),
    pa.field("depth", pa.list_(pa.float32(), C.CAM_HEIGHT * C.CAM_WIDTH), nullable=False),
    pa.field("ranges11", pa.list_(pa.float32(), C.J11), nullable=False),
    pa.field("ranges90", pa.list_(pa.float32(), C.J), nullable=False),
], metadata={b"frtools.table": b"perception",
             b"frtools.schema_version": str(C.SCHEMA_VERSION).encode()})
"""One row per 20 Hz depth frame: depth (90 x 160, metres, 0 = no return) and its geometric
11-ray and 90-ray targets (metres)."""

SHAPES: dict[str, tuple[int, ...]] = {
    "history": (C.HISTORY, C.J),
    "context": (C.CONTEXT_DIM,),
    "future": (C.K, C.J),
    "pose": (3,),
    "depth": (C.CAM_HEIGHT, C.CAM_WIDTH),
    "ranges11": (C.J11,),
    "ranges90": (C.J,),
}


def as_numpy(table: pa.Table, column: str) -> NDArray[np.float32]:
    """A fixed-size-list column as an (N, *shape) float32 array; zero-copy for a one-chunk
    column without nulls (e.g. `history` -> (N, 5, 90))."""
    col = table.column(column)
    chunk = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
    values = chunk.flatten().to_numpy(zero_copy_only=chunk.null_count == 0)
    shaped: NDArray[np.float32] = values.reshape((len(chunk), *SHAPES[column]))  # pyarrow: Any
    return shaped
