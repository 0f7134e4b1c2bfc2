"""`frtools inspect DATASET`: counts, label rates, range statistics and schema version.

The statistics are streamed over row groups, so a dataset of any size is summarised in the
memory of one row group.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from frtools import constants as C
from frtools.console import make_console
from frtools.dataset.io import iter_part_batches, load_manifest
from frtools.dataset.manifest import Manifest
from frtools.dataset.schema import SAMPLES


@dataclass
class RangeStats:
    """Statistics of range values (metres) over every entry of a column."""

    count: int = 0
    minimum: float = float("inf")
    maximum: float = float("-inf")
    total: float = 0.0
    no_return: int = 0
    """Entries at R_MAX (a ray that hit nothing)."""
    below_encounter: int = 0
    """Entries below ENCOUNTER_RANGE."""

    def add(self, values: np.ndarray[Any, Any]) -> None:
        """Fold a batch of ranges in."""
        if values.size == 0:
            return
        self.count += int(values.size)
        self.minimum = min(self.minimum, float(values.min()))
        self.maximum = max(self.maximum, float(values.max()))
        self.total += float(values.sum(dtype=np.float64))
        self.no_return += int((values >= C.R_MAX).sum())
        self.below_encounter += int((values < C.ENCOUNTER_RANGE).sum())

    @property
    def mean(self) -> float:
        return self.total / self.count if self.count else float("nan")


@dataclass
class SplitStats:
    """Range statistics of one split, read from its tables."""

    rows: int = 0
    current: RangeStats = field(default_factory=RangeStats)
    """The anchor's own observed field (the last history frame)."""
    future: RangeStats = field(default_factory=RangeStats)
    """Every label entry."""
    future_min: RangeStats = field(default_factory=RangeStats)
    """Per sample, the minimum label over the horizon and bearings."""
    speed_mps: RangeStats = field(default_factory=RangeStats)
    """Per sample, |(vx, vy)| from the context (clip included)."""


@dataclass
class DatasetSummary:
    """What `frtools inspect` shows for a dataset folder."""

    path: Path
    manifest: Manifest
    stats: dict[str, SplitStats]
    problems: list[str]
    """Row counts that disagree with the manifest, and the like."""


def inspect_dataset(path: Path | str) -> DatasetSummary:
    """Summarise a dataset folder (DatasetError naming the file, and the field or column, if it
    is not one or a part of it is damaged)."""
    root = Path(path)
    manifest = load_manifest(root)
    stats: dict[str, SplitStats] = {}
    problems: list[str] = []
    for name, split in manifest.splits.items():
        s = SplitStats()
        for part in split.parts:
            # Every column is read (one row group at a time), so that a damaged page in any
            # of them is reported, not only in the three the statistics use.
            for batch in iter_part_batches(root / part, schema=SAMPLES):
                n = batch.num_rows
                hist = batch.column("history").flatten().to_numpy().reshape(n, C.HISTORY, C.J)
                fut = batch.column("future").flatten().to_numpy().reshape(n, C.K * C.J)
                ctx = batch.column("context").flatten().to_numpy().reshape(n, C.CONTEXT_DIM)
                s.rows += n
                s.current.add(hist[:, -1])
                s.future.add(fut)
                s.future_min.add(fut.min(axis=1))
                s.speed_mps.add(np.hypot(ctx[:, 0], ctx[:, 1]))
        if s.rows != split.labels.samples:
            problems.append(f"{name}: {s.rows} rows in the tables, manifest says "
                            f"{split.labels.samples}")
        stats[name] = s
    return DatasetSummary(path=root, manifest=manifest, stats=stats, problems=problems)


def _pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def render_dataset_summary(summary: DatasetSummary) -> None:
    """Print the summary as rich tables on stdout."""
    from rich.markup import escape
    from rich.table import Table

    console = make_console()
    m = summary.manifest
    opts = m.options
    console.print(f"[bold]{summary.path}[/bold]  schema_version {m.schema_version}  "
                  f"frtools {m.frtools_version}  seed {opts.get('seed')}  samples/log "
                  f"{opts.get('samples_per_log') or 'all'}  "
                  f"tolerance {opts.get('tolerance_ms')} ms")
    counts = Table(title="samples")
    for col in ("split", "stratum", "logs", "scenes", "samples", "encounter", "trigger",
                "perception frames"):
        counts.add_column(col, justify="left" if col in ("split", "stratum") else "right")
    for name, split in m.splits.items():
        counts.add_row(name, "all", str(split.logs), str(split.scenes), str(split.labels.samples),
                       _pct(split.labels.encounter_rate), _pct(split.labels.trigger_rate),
                       str(split.perception_frames))
        for stratum, c in split.strata.items():
            counts.add_row("", stratum, "", "", str(c.samples), _pct(c.encounter_rate),
                           _pct(c.trigger_rate), "")
    console.print(counts)
    ranges = Table(title="ranges (m)")
    for col in ("split", "field", "min", "mean", "max", "no return", "< 1.65 m"):
        ranges.add_column(col, justify="left" if col in ("split", "field") else "right")
    for name, s in summary.stats.items():
        for label, r in (("current", s.current), ("future", s.future),
                         ("future min / sample", s.future_min),
                         ("speed m/s / sample", s.speed_mps)):
            if not r.count:
                continue
            ranges.add_row(name, label, f"{r.minimum:.3f}", f"{r.mean:.3f}", f"{r.maximum:.3f}",
                           _pct(r.no_return / r.count) if label != "speed m/s / sample" else "",
                           _pct(r.below_encounter / r.count)
                           if label != "speed m/s / sample" else "")
    console.print(ranges)
    if m.skipped_anchors:
        skipped = Table(title="skipped anchors")
        skipped.add_column("topic:reason")
        skipped.add_column("anchors", justify="right")
        for reason, n in m.skipped_anchors.items():
            skipped.add_row(reason, str(n))
        console.print(skipped)
    for log in m.skipped_logs:
        console.print(f"[yellow]skipped log[/yellow] {log.path}: {log.reason}")
    damaged = {r.path: r.damaged_chunks for r in m.logs if r.damaged_chunks}
    for path in m.damaged_logs:
        for chunk in damaged.get(path, []):
            console.print(f"[red]damaged log[/red] {path}: {escape(chunk)}")
    for path in m.truncated_logs:
        console.print(f"[yellow]truncated log[/yellow] {path} (read up to its last complete "
                      "chunk)")
    for problem in summary.problems:
        console.print(f"[red]problem[/red] {problem}")
