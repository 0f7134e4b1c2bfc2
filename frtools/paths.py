"""The folders a verb writes: checks on the paths it is given, and building an output folder
in a hidden sibling that is renamed into place only when complete (shared by every verb that
writes a folder), so a failed or killed run never leaves a half-written output that looks
finished.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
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


def staging_dir(out: Path, *, label: str = "building") -> Path:
    """A fresh, empty hidden folder `.<name>.<label>-<pid>` next to `out` (the same file system,
    so moving it into place is a rename); those that dead processes left are removed."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{out.name}.{label}-"
    for stale in out.parent.glob(prefix + "*"):
        try:
            pid = int(stale.name[len(prefix):])
            os.kill(pid, 0)
        except (ValueError, ProcessLookupError):
            shutil.rmtree(stale, ignore_errors=True)
        except PermissionError:
            pass  # a live run of another user
    tmp = out.parent / f"{prefix}{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    return tmp


def swap_in(staged: Path, out: Path) -> None:
    """Rename the finished folder `staged` to `out`. An existing `out` is moved aside first and
    removed only once the new one is in place."""
    out = Path(out)
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, old)
        os.replace(staged, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staged, out)


def missing_parents(path: Path) -> list[Path]:
    """The parent folders of `path` that do not exist yet, deepest first."""
    parent = Path(path).resolve().parent
    return [d for d in (parent, *parent.parents) if not d.exists()]


def remove_empty(folders: list[Path]) -> None:
    """Remove `folders` (deepest first: missing_parents' order) while they are empty."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:  # not empty (someone else wrote there) or already gone: leave it
            return  # and the folders above it


@contextmanager
def staged_folder(out: Path, *, label: str = "building") -> Iterator[Path]:
    """Build the folder `out` in a staging_dir: yields it, and swaps it in (swap_in) when the
    block completes. When the block raises (or the process dies), `out` is left as it was, the
    staging folder is removed (by the next run after a kill) and so are the parent folders made
    for it."""
    out = Path(out)
    made = missing_parents(out)
    tmp = staging_dir(out, label=label)
    try:
        yield tmp
        swap_in(tmp, out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if not out.exists():
            remove_empty(made)


__all__ = ["check_out_dir", "missing_parents", "remove_empty", "staged_folder", "staging_dir",
           "swap_in"]
