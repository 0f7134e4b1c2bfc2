"""`frtools inspect LOG`: what a log holds, and what in it breaks the log contract.

Reads even a truncated file (a killed recorder's `.mcap.partial`): everything up to the last
complete chunk is summarised and the truncation is reported as a problem. A damaged chunk (bad
CRC, undecodable compressed data) is reported with its time range, and its messages are not
counted. The rules that make a log unusable are frtools.logs.contract's, the same that
build-dataset and replay-eval apply.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from frtools.console import make_console
from frtools.logs import topics as T
from frtools.logs.contract import CHECK_TOPICS, usability_problems
from frtools.logs.reader import LogContents, read_log
from frtools.logs.walk import DamagedChunk

RATE_TOLERANCE = 0.2
"""A topic whose mean rate is off its nominal rate by more than this fraction is a problem."""
AT_LEAST_RATE = frozenset({T.CAMERA_INFO, T.GOAL})
"""Topics whose contract rate is a minimum ('1 Hz or more')."""
MIN_MESSAGES_FOR_RATE = 3


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a log."""

    topic: str
    typename: str
    count: int
    rate_hz: float
    nominal_hz: float | None
    """The contract's rate (None: event or latched topic, or not a contract topic)."""
    in_contract: bool


@dataclass
class LogSummary:
    """What `frtools inspect` prints about a log."""

    path: Path
    size_bytes: int
    truncated: bool
    truncation_reason: str
    duration_s: float
    """Span of the readable messages."""
    topics: list[TopicSummary]
    run_meta: dict[str, Any] | None
    outcome: dict[str, Any] | None
    attachments: list[str]
    problems: list[str] = field(default_factory=list)
    """Contract violations; empty for a good log."""
    damaged: list[DamagedChunk] = field(default_factory=list)
    """Chunks left out because their bytes are damaged."""
    unusable: list[str] = field(default_factory=list)
    """The problems for which build-dataset and replay-eval refuse the log."""

    @property
    def ok(self) -> bool:
        return not self.problems


def inspect_log(path: Path | str) -> LogSummary:
    """Summarise a log and check it against the contract (LogError if it is not an MCAP file)."""
    path = Path(path)
    log = read_log(path, topics_wanted=CHECK_TOPICS)
    run_meta = log.run_meta() if T.META_RUN in log.metadata else None
    outcome = log.outcome()
    topics = [TopicSummary(topic=c.topic, typename=c.typename, count=c.count,
                           rate_hz=c.rate_hz,
                           nominal_hz=T.BY_TOPIC[c.topic].rate_hz if c.topic in T.BY_TOPIC
                           else None, in_contract=c.topic in T.BY_TOPIC)
              for c in sorted(log.channels.values(), key=lambda c: c.topic)]
    duration = (log.last_ns - log.first_ns) / 1e9 if log.channels else 0.0
    summary = LogSummary(path=path, size_bytes=path.stat().st_size, truncated=log.truncated,
                         truncation_reason=log.truncation_reason, duration_s=duration,
                         topics=topics, run_meta=run_meta, outcome=outcome,
                         attachments=sorted(log.attachments), damaged=list(log.damaged),
                         unusable=usability_problems(log))
    summary.problems = contract_problems(summary, log)
    return summary


def contract_problems(summary: LogSummary, log: LogContents) -> list[str]:
    """Every way the log breaks the log contract, one line each: damage and truncation, then
    what makes it unusable (`summary.unusable`), then rates, outcome and optional topics."""
    problems = [chunk.describe() for chunk in summary.damaged]
    if summary.truncated:
        problems.append(f"truncated ({summary.truncation_reason}): readable up to "
                        f"{summary.duration_s:.2f} s")
    problems += summary.unusable
    meta = summary.run_meta
    is_sim = T.SCENE_ATTACHMENT in log.attachments
    if summary.outcome is None:
        problems.append(f"no '{T.META_OUTCOME}' metadata (the run did not finish)")
    present = {t.topic: t for t in summary.topics}
    closed_loop = bool(meta and meta.get("controller") == "planner")
    depth_on = not (meta and meta.get("depth") is False)
    for spec in T.CONTRACT:
        info = present.get(spec.topic)
        expected = spec.required or (is_sim and not spec.closed_loop_only) or \
            (closed_loop and spec.closed_loop_only)
        if spec.topic == T.CONTACT or (spec.topic in (T.DEPTH, T.CAMERA_INFO) and not depth_on):
            expected = False  # contacts are events; a run may be recorded without depth
        if info is None:
            if expected and not spec.required:  # required topics: in summary.unusable
                problems.append(f"missing topic {spec.topic} ({spec.typename})")
            continue
        if info.typename != spec.typename and not (spec.required or spec.topic in CHECK_TOPICS):
            problems.append(f"topic {spec.topic} has type {info.typename}, expected "
                            f"{spec.typename}")
        if spec.rate_hz is None or info.count < MIN_MESSAGES_FOR_RATE:
            continue
        low = info.rate_hz < spec.rate_hz * (1 - RATE_TOLERANCE)
        high = info.rate_hz > spec.rate_hz * (1 + RATE_TOLERANCE)
        if low or (high and spec.topic not in AT_LEAST_RATE):
            problems.append(f"topic {spec.topic} runs at {info.rate_hz:.2f} Hz, contract "
                            f"{'at least ' if spec.topic in AT_LEAST_RATE else ''}"
                            f"{spec.rate_hz:g} Hz")
    if is_sim and meta is not None:
        for key in ("seed", "robot", "controller"):  # the others: in summary.unusable
            if key not in meta:
                problems.append(f"'{T.META_RUN}' has no field {key!r}")
    return problems


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def render_log_summary(summary: LogSummary) -> None:
    """Print a summary with rich: topics, metadata, outcome and contract problems."""
    from rich.markup import escape
    from rich.table import Table

    console = make_console()
    state = "[red]truncated[/]" if summary.truncated else "[green]complete[/]"
    if summary.damaged:
        state += f", [red]{len(summary.damaged)} damaged chunk(s)[/]"
    console.print(f"[bold]{summary.path}[/]  {summary.size_bytes / 1e6:.2f} MB, {state}, "
                  f"{summary.duration_s:.2f} s of messages")
    table = Table(title="topics", title_justify="left")
    for col in ("topic", "type", "count", "rate Hz", "contract Hz"):
        table.add_column(col, justify="right" if "Hz" in col or col == "count" else "left")
    for t in summary.topics:
        nominal = "-" if t.nominal_hz is None else f"{t.nominal_hz:g}"
        if not t.in_contract:
            nominal = "(extra)"
        table.add_row(t.topic, t.typename, str(t.count), f"{t.rate_hz:.2f}", nominal)
    console.print(table)
    for title, values in (("frtools.run", summary.run_meta), ("frtools.outcome", summary.outcome)):
        if values is None:
            continue
        meta = Table(title=title, title_justify="left", show_header=False)
        meta.add_column("key")
        meta.add_column("value", overflow="fold")  # a sha256 folds, never cut short
        for key in sorted(values):
            meta.add_row(key, escape(_fmt(values[key])))  # values hold '[...]': not markup
        console.print(meta)
    if summary.attachments:
        console.print(f"attachments: {', '.join(summary.attachments)}")
    warnings = (summary.run_meta or {}).get("import_warnings") or []
    if warnings:  # a robot import's own warnings (frtools.robot.importer)
        console.print(f"[bold yellow]import warnings ({len(warnings)}):[/]")
        for warning in warnings:
            console.print(f"  [yellow]-[/] {escape(str(warning))}")
    if summary.problems:
        console.print(f"[bold red]contract problems ({len(summary.problems)}):[/]")
        for problem in summary.problems:
            console.print(f"  [red]-[/] {escape(problem)}")
        if summary.unusable:
            console.print("[bold red]build-dataset and replay-eval refuse this log[/]")
        elif summary.damaged:
            console.print("[bold red]build-dataset leaves out the damaged time ranges; "
                          "replay-eval refuses this log[/]")
    else:
        console.print("[bold green]contract: ok[/]")


__all__ = ["LogSummary", "TopicSummary", "contract_problems", "inspect_log",
           "render_log_summary"]
