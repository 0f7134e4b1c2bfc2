"""dataset.json: the typed manifest of a dataset folder (docs/format.md, section 5.5).

It carries the schema version, the constants the labels were computed with, the build options,
per-split and per-stratum counts with label rates, every source log with its sha256, and what
was skipped and why. It holds no wall-clock time, so the same build writes the same manifest.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, field, fields, is_dataclass
from types import UnionType
from typing import Any, Union, get_args, get_origin, get_type_hints

from frtools import __version__
from frtools import constants as C
from frtools.errors import DatasetError

MANIFEST_NAME = "dataset.json"
SPLITS = ("train", "val")


def contract_constants() -> dict[str, Any]:
    """The constants that define the tables' contents (recorded so a reader can check them)."""
    return {
        "R_MAX": C.R_MAX, "J": C.J, "J11": C.J11, "K": C.K, "DT": C.DT, "HISTORY": C.HISTORY,
        "CONTEXT_DIM": C.CONTEXT_DIM, "CENTER": [C.CENTER.start, C.CENTER.stop],
        "BEARINGS_DEG": [float(C.BEARINGS_DEG[0]), float(C.BEARINGS_DEG[-1])],
        "BEARINGS11_DEG": [float(C.BEARINGS11_DEG[0]), float(C.BEARINGS11_DEG[-1])],
        "ENCOUNTER_RANGE": C.ENCOUNTER_RANGE, "TRIGGER_CENTER": C.TRIGGER_CENTER,
        "TRIGGER_OVERALL": C.TRIGGER_OVERALL, "VEL_CLIP": C.VEL_CLIP, "RATE_CLIP": C.RATE_CLIP,
        "TAU_CLIP": C.TAU_CLIP, "CAM_WIDTH": C.CAM_WIDTH, "CAM_HEIGHT": C.CAM_HEIGHT,
    }


@dataclass
class LabelCounts:
    """Samples and positive labels of one group (a split or a stratum)."""

    samples: int = 0
    encounter: int = 0
    trigger: int = 0
    encounter_rate: float = 0.0
    trigger_rate: float = 0.0

    def add(self, *, samples: int, encounter: int, trigger: int) -> None:
        """Add rows and refresh the rates."""
        self.samples += samples
        self.encounter += encounter
        self.trigger += trigger
        self.encounter_rate = self.encounter / self.samples if self.samples else 0.0
        self.trigger_rate = self.trigger / self.samples if self.samples else 0.0


@dataclass
class SplitSummary:
    """One split: its counts, strata and Parquet parts (paths relative to the dataset)."""

    logs: int = 0
    scenes: int = 0
    labels: LabelCounts = field(default_factory=LabelCounts)
    strata: dict[str, LabelCounts] = field(default_factory=dict)
    label_sources: dict[str, int] = field(default_factory=dict)
    parts: list[str] = field(default_factory=list)
    perception_frames: int = 0
    perception_parts: list[str] = field(default_factory=list)


@dataclass
class TableCounts:
    """What became of one log's candidates for one table."""

    candidates: int = 0
    """Anchor frames (samples) or depth frames (perception) in the log."""
    valid: int = 0
    """Candidates with complete, clean inputs and labels."""
    written: int = 0
    """Rows written (valid, or the --samples-per-log draw from them)."""
    skipped: dict[str, int] = field(default_factory=dict)
    """'<topic>:<reason>' -> candidates skipped for it; valid + sum(skipped) == candidates."""


@dataclass
class LogRecord:
    """One source log that contributed to the dataset."""

    path: str
    """Relative to `Manifest.runs_root`, POSIX separators."""
    split: str
    scene_id: str
    stratum: str
    sha256: str
    size_bytes: int
    label_source: str
    truncated: bool
    truncation_reason: str
    samples: TableCounts
    perception: TableCounts | None = None
    damaged_chunks: list[str] = field(default_factory=list)
    """Chunks of the log left out as damaged (CRC, decompression), each with its time range;
    the candidates whose windows overlap one are skipped as 'log:damaged_chunk'."""


SUPERSEDED = "superseded by the complete log of the same name"
"""`SkippedLog.reason` of a `.mcap.partial` left out because its complete log is there too (the
reason of a log skipped for bad data starts with the log's path instead)."""


@dataclass
class SkippedLog:
    """A log left out entirely (only with --skip-bad, or a superseded partial file)."""

    path: str
    split: str
    reason: str
    """Why: SUPERSEDED, or the error that --skip-bad skipped (it names the file)."""


@dataclass
class Manifest:
    """The content of dataset.json."""

    schema_version: int
    frtools_version: str
    constants: dict[str, Any]
    options: dict[str, Any]
    runs_root: str
    splits: dict[str, SplitSummary]
    logs: list[LogRecord]
    truncated_logs: list[str]
    """Paths of logs read only up to their last complete chunk (recorder killed)."""
    skipped_logs: list[SkippedLog]
    skipped_anchors: dict[str, int]
    """Totals over all logs of LogRecord.samples.skipped."""
    skipped_perception: dict[str, int]
    damaged_logs: list[str] = field(default_factory=list)
    """Paths of logs with damaged chunks (see LogRecord.damaged_chunks)."""

    def to_json(self) -> str:
        """Stable, indented JSON (sorted keys)."""
        return json.dumps(asdict(self), indent=2, sort_keys=True) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, where: str = MANIFEST_NAME) -> Manifest:
        """Rebuild the typed manifest from its JSON form; DatasetError naming `where` and the
        field (e.g. 'splits.train.labels.samples') that is of the wrong type, or missing while
        it has no default (fields added later, like `damaged_logs`, have one)."""
        manifest: Manifest = _decode(data, cls, field_name="", where=where)
        return manifest


def _decode(value: Any, kind: Any, *, field_name: str, where: str) -> Any:
    """`value` (parsed JSON) as `kind`: a dataclass above, dict[str, X], list[X], X | None, or
    a scalar. A missing field takes its default (a dataset.json written before the field was
    added still reads), or None if it may be None; a field with neither is required. Unknown
    keys are left."""
    def bad(expected: str) -> DatasetError:
        return DatasetError(f"{where}: field '{field_name}' is {type(value).__name__} "
                            f"{value!r:.40}, expected {expected}")

    def at(key: str | int) -> str:
        if isinstance(key, int):
            return f"{field_name}[{key}]"
        return f"{field_name}.{key}" if field_name else key

    if kind is Any:
        return value
    if is_dataclass(kind):
        if not isinstance(value, dict):
            raise bad("an object")
        hints = get_type_hints(kind)
        values: dict[str, Any] = {}
        for f in fields(kind):
            hint = hints[f.name]
            if f.name not in value:
                if f.default is not MISSING or f.default_factory is not MISSING:
                    continue  # the constructor fills it in
                if type(None) in get_args(hint):
                    values[f.name] = None
                    continue
                raise DatasetError(f"{where}: field '{at(f.name)}' missing")
            values[f.name] = _decode(value[f.name], hint, field_name=at(f.name), where=where)
        factory: Any = kind  # a dataclass type (is_dataclass narrows it to an instance)
        return factory(**values)
    origin, args = get_origin(kind), get_args(kind)
    if origin is dict:
        if not isinstance(value, dict):
            raise bad("an object")
        return {k: _decode(v, args[1], field_name=at(k), where=where) for k, v in value.items()}
    if origin is list:
        if not isinstance(value, list):
            raise bad("a list")
        return [_decode(v, args[0], field_name=at(i), where=where) for i, v in enumerate(value)]
    if origin in (Union, UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = (a for a in args if a is not type(None))
        return _decode(value, inner, field_name=field_name, where=where)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad("a number")
        return float(value)
    if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise bad("an integer")
    if kind in (str, bool) and not isinstance(value, kind):
        raise bad("a string" if kind is str else "true or false")
    return value


def new_manifest(*, options: dict[str, Any], runs_root: str) -> Manifest:
    """An empty manifest for a build with these options."""
    return Manifest(schema_version=C.SCHEMA_VERSION, frtools_version=__version__,
                    constants=contract_constants(), options=options, runs_root=runs_root,
                    splits={s: SplitSummary() for s in SPLITS}, logs=[], truncated_logs=[],
                    skipped_logs=[], skipped_anchors={}, skipped_perception={})
