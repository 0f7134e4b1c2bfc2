"""Finding log files: the one walk over folders that build-dataset and replay-eval share.

A log is a `*.mcap` file, or a `*.mcap.partial` one that a recorder killed mid-run leaves (the
writer renames it to `*.mcap` only when the log is complete). A partial next to the complete
log of the same name is superseded: a later run finished what it started.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from frtools.logs.writer import PARTIAL_SUFFIX

LOG_SUFFIX = ".mcap"
"""The file name ending of a complete log."""


@dataclass(frozen=True)
class FoundLogs:
    """What find_logs found, each list sorted and each path once."""

    logs: list[Path]
    """The logs to read: complete logs and partials (superseded ones only if kept)."""
    superseded: list[Path]
    """Partials next to their complete log (left out of `logs` unless kept)."""
    missing: list[Path]
    """Inputs that are neither a file nor a folder, in the order given (the caller's error)."""


def find_logs(inputs: Path | str | Sequence[Path | str], *,
              keep_superseded: bool = False) -> FoundLogs:
    """Every `*.mcap` and `*.mcap.partial` under the given folders (searched recursively), and
    the given files themselves.

    keep_superseded: also read a partial next to its complete log (replay-eval reports every
    file it was given); by default it is only listed in `superseded` (build-dataset).
    """
    paths = [Path(inputs)] if isinstance(inputs, Path | str) else [Path(p) for p in inputs]
    found: list[Path] = []
    missing: list[Path] = []
    for path in paths:
        if path.is_file():
            found.append(path)
        elif path.is_dir():
            found += [*path.rglob("*" + LOG_SUFFIX),
                      *path.rglob("*" + LOG_SUFFIX + PARTIAL_SUFFIX)]
        else:
            missing.append(path)
    unique = sorted(dict.fromkeys(found))
    complete = {p for p in unique if not p.name.endswith(PARTIAL_SUFFIX)}
    superseded = [p for p in unique if p.name.endswith(PARTIAL_SUFFIX)
                  and p.with_name(p.name.removesuffix(PARTIAL_SUFFIX)) in complete]
    dropped = set() if keep_superseded else set(superseded)
    logs = [p for p in unique if p not in dropped]
    return FoundLogs(logs=logs, superseded=superseded, missing=missing)


__all__ = ["LOG_SUFFIX", "FoundLogs", "find_logs"]
