"""Checks on the paths a command is given, shared by every verb that writes a folder."""

from __future__ import annotations

import os
from pathlib import Path

from frtools.errors import UsageError


def check_out_dir(path: Path, *, option: str = "--out") -> None:
    """UsageError naming `option` and `path` unless a folder can be made (or written) there.

    Looks at the nearest part of `path` that exists: a file there (or a link to nothing) can
    never hold the folder, and a folder this process may not write into cannot receive it.
    Creates nothing, so a verb can check before any work and fail leaving no trace.
    """
    path = Path(path)
    existing = next((p for p in (path, *path.parents) if p.exists() or p.is_symlink()), None)
    if existing is None:  # an absolute path always reaches '/'; a relative one, '.'
        return
    if not existing.exists():
        raise UsageError(f"{option} {path}: {existing} is a broken link, not a folder")
    if not existing.is_dir():
        raise UsageError(f"{option} {path}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: cannot write there ({existing} is not writable)")


__all__ = ["check_out_dir"]
