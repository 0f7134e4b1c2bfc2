"""The log contract's hard rules, checked in one place for every verb.

A log that breaks one of these cannot be used at all: `frtools inspect` lists the breaks,
`build-dataset` refuses the log (or skips it with --skip-bad) and `replay-eval` leaves it out,
all from `usability_problems`, so the three verbs always agree. The rules: `frtools.run` metadata
of this schema version with a scene id and a known stratum, the required topics with their
types (a verb that needs fewer, like replay-eval's closed-loop metrics, says which), and scans
with the contract's number of rays. Damaged chunks (`LogContents.damaged`) are
reported beside them; whether the rest of such a log is used is each verb's choice
(`check_log(..., allow_damaged=...)`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from frtools import constants as C
from frtools.errors import LogError
from frtools.logs import topics as T
from frtools.logs.reader import LogContents, decode_metadata, first_bad_scan

SCAN_RAYS: dict[str, int] = {T.RANGES: C.J, T.RANGES_GT: C.J, T.RANGES11_GT: C.J11}
"""The scan topics and the number of rays each scan of them must have."""
CHECK_TOPICS: tuple[str, ...] = tuple(SCAN_RAYS)
"""Topics whose payloads `usability_problems` reads: every verb reads at least these."""
LASER_SCAN = T.BY_TOPIC[T.RANGES].typename
"""The type of every scan topic."""
REQUIRED_TOPICS: tuple[str, ...] = tuple(spec.topic for spec in T.CONTRACT if spec.required)
"""Topics every log must have (/frtools/ranges, /odom)."""


def run_meta_problems(meta: dict[str, Any]) -> list[str]:
    """What makes decoded `frtools.run` metadata unusable, one line each (empty: usable)."""
    problems: list[str] = []
    version = meta.get("schema_version")
    if version != C.SCHEMA_VERSION:
        problems.append(f"{T.META_RUN}.schema_version {version!r} is unknown; this frtools "
                        f"reads {C.SCHEMA_VERSION}")
    scene_id, stratum = meta.get("scene_id"), meta.get("stratum")
    if not isinstance(scene_id, str) or not scene_id:
        problems.append(f"{T.META_RUN}.scene_id missing")
    if stratum not in C.STRATA:
        problems.append(f"{T.META_RUN}.stratum {stratum!r} is not one of "
                        f"{', '.join(C.STRATA)}")
    return problems


def check_run_meta(path: Path, meta: dict[str, Any]) -> tuple[str, str]:
    """(scene_id, stratum) of a log's decoded run metadata; LogError naming the file and the
    field if it is unusable."""
    problems = run_meta_problems(meta)
    if problems:
        raise LogError(f"{path}: {problems[0]}")
    return str(meta["scene_id"]), str(meta["stratum"])


def usability_problems(contents: LogContents, *,
                       needs: tuple[str, ...] = REQUIRED_TOPICS) -> list[str]:
    """Every hard rule the log breaks, one line each (empty: usable). `contents` must have
    been read with at least CHECK_TOPICS. needs: the required topics whose absence is a
    problem (the others, when present, must still have the contract's type)."""
    return _problems(contents, needs=needs, meta=_run_meta_or_none(contents))


def _run_meta_or_none(contents: LogContents) -> dict[str, Any] | None:
    raw = contents.metadata.get(T.META_RUN)
    return None if raw is None else decode_metadata(raw)


def _problems(contents: LogContents, *, needs: tuple[str, ...],
              meta: dict[str, Any] | None) -> list[str]:
    """`usability_problems` with the run metadata already decoded (None: the log has none)."""
    unread = [t for t in CHECK_TOPICS if t in contents.channels and t not in contents.messages]
    if unread:  # a caller's mistake, not the log's: the check would silently pass
        raise ValueError(f"read_log(...) without the payloads of {', '.join(unread)}")
    problems: list[str] = []
    if meta is None:
        problems.append(f"no '{T.META_RUN}' metadata; not an frtools log")
    else:
        problems += run_meta_problems(meta)
    typed = {topic: T.BY_TOPIC[topic].typename for topic in REQUIRED_TOPICS}
    typed.update({topic: LASER_SCAN for topic in SCAN_RAYS if topic in contents.channels})
    for topic, typename in typed.items():
        info = contents.channels.get(topic)
        if info is None:
            if topic in needs:
                problems.append(f"missing required topic {topic} ({typename})")
        elif info.typename != typename:
            problems.append(f"topic {topic} has type {info.typename}, expected {typename}")
        elif topic in SCAN_RAYS:
            bad = first_bad_scan(contents.messages[topic], bearings=SCAN_RAYS[topic])
            if bad is not None:
                problems.append(f"topic {topic}: scan at t={bad[0]} ns {bad[1]}")
    return problems


def check_log(contents: LogContents, *, allow_damaged: bool,
              needs: tuple[str, ...] = REQUIRED_TOPICS) -> tuple[str, str]:
    """(scene_id, stratum) of a usable log; else LogError naming the file and the first problem.

    allow_damaged: a log with damaged chunks passes (the caller leaves out what they held);
    otherwise the first damaged chunk, with its time range, is the error. needs: as in
    `usability_problems`.
    """
    meta = _run_meta_or_none(contents)  # decoded once, for the check and the result
    problems = _problems(contents, needs=needs, meta=meta)
    if not allow_damaged:
        problems = [chunk.describe() for chunk in contents.damaged] + problems
    if problems:
        raise LogError(f"{contents.path}: {problems[0]}")
    assert meta is not None  # its absence is a problem
    return str(meta["scene_id"]), str(meta["stratum"])


__all__ = ["CHECK_TOPICS", "LASER_SCAN", "REQUIRED_TOPICS", "SCAN_RAYS", "check_log",
           "check_run_meta", "run_meta_problems", "usability_problems"]
