"""Reading and writing a dataset folder: manifest, sample tables, perception tables.

Writing is deterministic: rows arrive in a fixed order, row groups have a fixed size (the last
of a part excepted), compression is zstd at a fixed level, and nothing time-dependent goes into
the file, so the same logs and options give byte-identical Parquet files. Every page carries a
CRC32 that the readers verify, so a damaged part is an error, not silently different ranges.

Reading returns one-chunk Arrow tables, so that `frtools.dataset.schema.as_numpy(table,
"history")` is a zero-copy (N, 5, 90) float32 view.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path, PurePosixPath
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from frtools import constants as C
from frtools.dataset.manifest import MANIFEST_NAME, SPLITS, Manifest
from frtools.dataset.schema import PERCEPTION, SAMPLES
from frtools.errors import DatasetError

if TYPE_CHECKING:  # the readers below must not pull in the log reading stack
    from frtools.dataset.samples import PerceptionFrames, Samples

COMPRESSION = "zstd"
COMPRESSION_LEVEL = 1
"""Fast and deterministic for a given library version; ranges compress about 2x at any level."""
SAMPLES_ROW_GROUP = 1024
"""Rows per row group of a sample table (~5.6 MB uncompressed)."""
SAMPLES_PART_ROWS = 64 * SAMPLES_ROW_GROUP
PERCEPTION_ROW_GROUP = 128
"""Rows per row group of a perception table (~7.5 MB uncompressed: a depth image is 57.6 kB)."""
PERCEPTION_PART_ROWS = 32 * PERCEPTION_ROW_GROUP
STRING_COLUMNS = ["log", "scene_id", "stratum", "label_source"]
BYTE_STREAM_SPLIT = {"perception": ["depth.list.element", "ranges11.list.element",
                                    "ranges90.list.element"]}
"""Float columns stored byte-stream-split: for depth images it halves the zstd time and saves
~30%; the sample table's overlapping fields compress better without it."""


def _fixed(values: np.ndarray[Any, Any], size: int) -> pa.FixedSizeListArray:
    """(N, ...) float32 -> fixed_size_list<float32, size> without copying."""
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, size)


def samples_table(samples: Samples, *, log: str, scene_id: str, stratum: str) -> pa.Table:
    """The SAMPLES rows of one log."""
    n = len(samples)
    return pa.Table.from_arrays([
        pa.array([log] * n, pa.string()), pa.array([scene_id] * n, pa.string()),
        pa.array([stratum] * n, pa.string()), pa.array(samples.t_ns, pa.int64()),
        _fixed(samples.history, C.HISTORY * C.J), _fixed(samples.context, C.CONTEXT_DIM),
        _fixed(samples.future, C.K * C.J), pa.array(samples.encounter, pa.bool_()),
        pa.array(samples.trigger, pa.bool_()), pa.array([samples.label_source] * n, pa.string()),
        _fixed(samples.pose, 3),
    ], schema=SAMPLES)


def perception_table(frames: PerceptionFrames, *, log: str, scene_id: str, stratum: str
                     ) -> pa.Table:
    """The PERCEPTION rows of one log."""
    n = len(frames)
    return pa.Table.from_arrays([
        pa.array([log] * n, pa.string()), pa.array([scene_id] * n, pa.string()),
        pa.array([stratum] * n, pa.string()), pa.array(frames.t_ns, pa.int64()),
        _fixed(frames.depth, C.CAM_HEIGHT * C.CAM_WIDTH), _fixed(frames.ranges11, C.J11),
        _fixed(frames.ranges90, C.J),
    ], schema=PERCEPTION)


class PartWriter:
    """Writes one table as `part-00000.parquet`, `part-00001.parquet`, ... in a folder.

    Rows are buffered until a full row group is available, so row groups have exactly
    `row_group_rows` rows whatever the sizes of the pieces written; memory stays below one
    row group plus the piece being written.
    """

    def __init__(self, folder: Path, *, schema: pa.Schema, row_group_rows: int,
                 part_rows: int, relative_to: Path) -> None:
        self.folder = folder
        self.schema = schema
        self.row_group_rows = row_group_rows
        self.part_rows = part_rows
        self.relative_to = relative_to
        self.parts: list[str] = []
        self.rows = 0
        self._pending: list[pa.Table] = []
        self._pending_rows = 0
        self._writer: pq.ParquetWriter | None = None
        self._part_rows = 0
        self._encoder: ThreadPoolExecutor | None = None
        self._inflight: Future[None] | None = None

    def __enter__(self) -> PartWriter:
        self.folder.mkdir(parents=True, exist_ok=True)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(flush=exc_type is None)

    def write(self, table: pa.Table) -> None:
        """Queue rows; full row groups are written at once."""
        if table.num_rows == 0:
            return
        self._pending.append(table)
        self._pending_rows += table.num_rows
        if self._pending_rows >= self.row_group_rows:
            merged = pa.concat_tables(self._pending)
            full = (merged.num_rows // self.row_group_rows) * self.row_group_rows
            for start in range(0, full, self.row_group_rows):
                self._write_group(merged.slice(start, self.row_group_rows))
            # A copy of the remainder, so that it does not keep the whole piece's buffers alive
            # (a log's depth images are ~70 MB).
            rest = merged.slice(full).take(np.arange(merged.num_rows - full))
            self._pending = [rest] if rest.num_rows else []
            self._pending_rows = rest.num_rows

    def _write_group(self, group: pa.Table) -> None:
        if self._writer is None:
            path = self.folder / f"part-{len(self.parts):05d}.parquet"
            self._writer = pq.ParquetWriter(
                path, self.schema, compression=COMPRESSION, compression_level=COMPRESSION_LEVEL,
                use_dictionary=[c for c in STRING_COLUMNS if c in self.schema.names],
                write_statistics=["t_ns", *STRING_COLUMNS],
                use_byte_stream_split=BYTE_STREAM_SPLIT.get(
                    (self.schema.metadata or {}).get(b"frtools.table", b"").decode(), False),
                write_page_checksum=True,
            )
            self.parts.append(path.relative_to(self.relative_to).as_posix())
            self._part_rows = 0
        self._part_rows += group.num_rows
        self.rows += group.num_rows
        finish = self._part_rows >= self.part_rows
        # Encoding and compressing a row group releases the GIL: do it on one background thread
        # while the next log is read. One group in flight at most (memory), and one thread, so
        # the groups reach the file in order.
        self._wait()
        if self._encoder is None:
            self._encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="parquet")
        self._inflight = self._encoder.submit(_encode, self._writer, group, self.row_group_rows,
                                              finish)
        if finish:
            self._writer = None

    def _wait(self) -> None:
        if self._inflight is not None:
            inflight, self._inflight = self._inflight, None
            inflight.result()  # re-raises an encoding error here

    def close(self, *, flush: bool = True) -> None:
        """Write the last, shorter row group and finish the open part."""
        try:
            if flush and self._pending_rows:
                self._write_group(pa.concat_tables(self._pending))
            self._pending, self._pending_rows = [], 0
            self._wait()
        finally:
            if self._encoder is not None:
                self._encoder.shutdown(wait=True)
                self._encoder = None
            if self._writer is not None:
                self._writer.close()
                self._writer = None


def _encode(writer: pq.ParquetWriter, group: pa.Table, row_group_rows: int, finish: bool) -> None:
    """Write one row group (and close the part after its last)."""
    writer.write_table(group, row_group_size=row_group_rows)
    if finish:
        writer.close()
    # The encoder's page buffers are freed, but the allocator keeps them for reuse; hand them
    # back so that a long build's memory stays at one row group's worth.
    pa.default_memory_pool().release_unused()


# --- Reading -------------------------------------------------------------------------------------
def read_manifest(dataset_dir: Path | str) -> dict[str, Any]:
    """dataset.json as a dict, checked as far as the table readers use it: DatasetError naming
    the file and the field if it is missing, unreadable, of another schema version, or its
    `splits` do not list each split's parts (the full check is `load_manifest`)."""
    root = Path(dataset_dir)
    if root.exists() and not root.is_dir():
        raise DatasetError(f"{root}: a file, not a dataset folder (one holding "
                           f"{MANIFEST_NAME}, as `frtools build-dataset` writes)")
    path = root / MANIFEST_NAME
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing; not a finished dataset") from None
    except (OSError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path}: unreadable manifest ({_cause(err)})") from err
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path}: not valid JSON ({err})") from err
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: not a manifest (a JSON {type(data).__name__}, "
                           "expected an object)")
    if "schema_version" not in data:
        raise DatasetError(f"{path}: field 'schema_version' missing")
    version = data["schema_version"]
    if isinstance(version, bool) or version != C.SCHEMA_VERSION:
        raise DatasetError(f"{path}: schema_version {version!r}, this frtools reads "
                           f"{C.SCHEMA_VERSION}")
    check_split_entries(data, where=path)
    return data


def check_split_entries(data: dict[str, Any], *, where: Path) -> None:
    """DatasetError naming `where` and the field unless data['splits'] maps each split to an
    object whose `parts` and `perception_parts` are lists of paths inside the dataset."""
    splits = data.get("splits")
    if not isinstance(splits, dict):
        problem = "missing" if splits is None else f"is a {type(splits).__name__}, expected " \
                                                    "an object"
        raise DatasetError(f"{where}: field 'splits' {problem}")
    for split in SPLITS:
        entry = splits.get(split)
        if not isinstance(entry, dict):
            problem = "missing" if entry is None else "is not an object"
            raise DatasetError(f"{where}: field 'splits.{split}' {problem}")
        for key in ("parts", "perception_parts"):
            parts = entry.get(key)
            name = f"splits.{split}.{key}"
            if not isinstance(parts, list):
                problem = "missing" if parts is None else "is not a list"
                raise DatasetError(f"{where}: field '{name}' {problem}")
            for i, part in enumerate(parts):
                inside = isinstance(part, str) and part and not PurePosixPath(part).is_absolute() \
                    and ".." not in PurePosixPath(part).parts
                if not inside:
                    raise DatasetError(f"{where}: field '{name}[{i}]' = {part!r} is not a "
                                       "relative path inside the dataset folder")


def load_manifest(dataset_dir: Path | str) -> Manifest:
    """dataset.json as the typed Manifest (DatasetError naming the file and the field)."""
    data = read_manifest(dataset_dir)
    return Manifest.from_dict(data, where=str(Path(dataset_dir) / MANIFEST_NAME))


def _split_entry(manifest: dict[str, Any], split: str, where: Path) -> dict[str, Any]:
    if split not in SPLITS:
        raise DatasetError(f"{where}: unknown split {split!r} (train or val)")
    entry: dict[str, Any] = manifest["splits"][split]
    return entry


def read_split(dataset_dir: Path | str, split: str, *,
               columns: list[str] | None = None) -> pa.Table:
    """The SAMPLES table of a split ('train' or 'val') as one-chunk columns."""
    root = Path(dataset_dir)
    entry = _split_entry(read_manifest(root), split, root)
    return read_parts(root, entry["parts"], schema=SAMPLES, columns=columns)


def read_perception(dataset_dir: Path | str, split: str, *,
                    columns: list[str] | None = None) -> pa.Table:
    """The PERCEPTION table of a split as one-chunk columns (empty without --perception)."""
    root = Path(dataset_dir)
    entry = _split_entry(read_manifest(root), split, root)
    return read_parts(root, entry["perception_parts"], schema=PERCEPTION, columns=columns)


def _cause(err: BaseException) -> str:
    """An exception as one line (Arrow's and Thrift's messages can span several)."""
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def open_part(path: Path, *, schema: pa.Schema) -> pq.ParquetFile:
    """A Parquet part of a dataset, opened and its schema checked against the contract `schema`;
    DatasetError naming the file and the cause if it is missing, empty, damaged or of another
    layout. Close it after use (it is a context manager)."""
    if not path.is_file():
        raise DatasetError(f"{path}: missing part of the dataset")
    if path.stat().st_size == 0:
        raise DatasetError(f"{path}: empty file (0 bytes), not a Parquet part; rebuild the "
                           "dataset")
    try:
        part = pq.ParquetFile(path, page_checksum_verification=True)
        found = part.schema_arrow
    except (OSError, pa.ArrowException) as err:
        raise DatasetError(f"{path}: damaged Parquet part ({_cause(err)}); rebuild the "
                           "dataset") from err
    try:
        check_part_schema(path, found, schema)
    except DatasetError:
        part.close()
        raise
    return part


def check_part_schema(path: Path, found: pa.Schema, schema: pa.Schema) -> None:
    """DatasetError naming the file and the column unless `found` holds every column of the
    contract `schema` with its type (fixed-size lists of its size) and its schema version."""
    version = (found.metadata or {}).get(b"frtools.schema_version")
    if version != str(C.SCHEMA_VERSION).encode():
        shown = "missing" if version is None else version.decode(errors="replace")
        raise DatasetError(f"{path}: table schema_version {shown}, this frtools reads "
                           f"{C.SCHEMA_VERSION}")
    table = (schema.metadata or {}).get(b"frtools.table", b"frtools").decode()
    for want in schema:
        if want.name not in found.names:
            raise DatasetError(f"{path}: column '{want.name}' missing (not a {table} table)")
        got = found.field(want.name).type
        if pa.types.is_fixed_size_list(want.type) and pa.types.is_fixed_size_list(got) \
                and got.value_type.equals(want.type.value_type):
            if got.list_size != want.type.list_size:
                raise DatasetError(f"{path}: column '{want.name}' holds lists of "
                                   f"{got.list_size} values, expected {want.type.list_size}")
        elif not got.equals(want.type):
            raise DatasetError(f"{path}: column '{want.name}' has type {got}, expected "
                               f"{want.type}")


def _check_nulls(path: Path, data: pa.Table | pa.RecordBatch) -> None:
    """DatasetError naming the file and column if a column holds nulls (the contract's columns
    are never null; a null list would shift every row after it)."""
    for name, column in zip(data.column_names, data.columns, strict=True):
        if column.null_count:
            raise DatasetError(f"{path}: column '{name}' holds {column.null_count} null "
                               "value(s)")


def iter_part_batches(path: Path, *, schema: pa.Schema,
                      columns: list[str] | None = None) -> Iterator[pa.RecordBatch]:
    """The row groups of one part as record batches of `columns` (default: all of `schema`),
    checked like `read_parts`; DatasetError naming the file if it is damaged."""
    with open_part(path, schema=schema) as part:
        batches = part.iter_batches(columns=list(schema.names) if columns is None else columns)
        while True:
            try:
                batch = next(batches)
            except StopIteration:
                return
            except (OSError, pa.ArrowException) as err:
                raise DatasetError(f"{path}: damaged Parquet part ({_cause(err)}); rebuild "
                                   "the dataset") from err
            _check_nulls(path, batch)
            yield batch


def read_parts(root: Path, parts: list[str], *, schema: pa.Schema,
               columns: list[str] | None = None) -> pa.Table:
    """Concatenate Parquet parts into a table whose columns are single chunks.

    Fixed-size-list columns are copied part by part into one preallocated buffer, so peak memory
    is the table plus one part, and numpy views of the result need no further copy. Every part
    is checked against `schema` first (DatasetError naming the file and the column).
    """
    names = list(schema.names) if columns is None else list(columns)
    unknown = [n for n in names if n not in schema.names]
    if unknown:
        raise DatasetError(f"{root}: unknown column(s) {', '.join(unknown)}")
    fields = [schema.field(n) for n in names]
    files = [root / p for p in parts]
    footers: list[pq.FileMetaData] = []
    for path in files:
        with open_part(path, schema=schema) as part:
            footers.append(part.metadata)  # read once: the second pass reuses it
    rows = [footer.num_rows for footer in footers]
    total = sum(rows)
    buffers: dict[str, np.ndarray[Any, Any]] = {
        f.name: np.empty(total * f.type.list_size, dtype=np.float32)
        for f in fields if pa.types.is_fixed_size_list(f.type)}
    others: dict[str, list[pa.Array]] = {f.name: [] for f in fields if f.name not in buffers}
    row = 0
    for path, footer, expected in zip(files, footers, rows, strict=True):
        try:
            with pq.ParquetFile(path, metadata=footer, page_checksum_verification=True) as file:
                part = file.read(columns=names)
        except (OSError, pa.ArrowException) as err:
            raise DatasetError(f"{path}: damaged Parquet part ({_cause(err)}); rebuild the "
                               "dataset") from err
        n = part.num_rows
        if n != expected:
            raise DatasetError(f"{path}: {n} rows read, its footer says {expected}")
        _check_nulls(path, part)
        for name, buf in buffers.items():
            at = row * schema.field(name).type.list_size
            for chunk in part.column(name).chunks:
                values = chunk.flatten().to_numpy(zero_copy_only=False)
                buf[at: at + len(values)] = values
                at += len(values)
        for name, chunks in others.items():
            chunks.extend(part.column(name).chunks)
        row += n
    arrays: list[pa.Array] = []
    for f in fields:
        if f.name in buffers:
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(buffers[f.name]),
                                                            f.type.list_size))
        elif others[f.name]:
            arrays.append(pa.concat_arrays(others[f.name]))
        else:
            arrays.append(pa.array([], f.type))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=schema.metadata))
