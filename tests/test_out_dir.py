"""Every verb that writes a folder checks --out the same way, before any work: one line naming
the option and the path, exit 2, and nothing left behind."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from frtools.cli import main
from frtools.errors import UsageError
from frtools.paths import check_out_dir


def _argv(verb: str, tmp: Path, out: Path) -> list[str]:
    # Inputs that need not exist (or are empty): the --out check comes before they are read.
    (tmp / "logs").mkdir(exist_ok=True)
    return {
        "record": ["record", "--cohort", "demo", "--split", "val", "--robot", "base"],
        "record --from-bag": ["record", "--from-bag", str(tmp / "a.bag"), "--map",
                              str(tmp / "map.toml")],
        "build-dataset": ["build-dataset", "--train", str(tmp / "logs")],
        "train": ["train", str(tmp / "dataset")],
        "replay-eval": ["replay-eval", str(tmp / "logs")],
    }[verb] + ["--out", str(out)]


VERBS = ["record", "record --from-bag", "build-dataset", "train", "replay-eval"]


@pytest.mark.parametrize("verb", VERBS)
@pytest.mark.parametrize("below", ["", "runs", "runs/deeper"])
def test_out_at_or_under_a_file_is_one_line_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], verb: str, below: str) -> None:
    blocker = tmp_path / "file.txt"
    blocker.write_text("keep")
    out = blocker / below if below else blocker
    argv = _argv(verb, tmp_path, out)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.splitlines() == [f"frtools: error: --out {out}: {blocker} is a file, not a folder"]
    assert blocker.read_text() == "keep"
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_a_link_to_nothing_is_named(tmp_path: Path) -> None:
    link = tmp_path / "gone"
    link.symlink_to(tmp_path / "nowhere")
    with pytest.raises(UsageError) as err:
        check_out_dir(link / "runs")
    assert str(err.value) == f"--out {link / 'runs'}: {link} is a broken link, not a folder"


def test_new_folders_and_existing_ones_pass_and_nothing_is_made(tmp_path: Path) -> None:
    check_out_dir(tmp_path / "new" / "deeper")
    check_out_dir(tmp_path)
    check_out_dir(Path("relative/out"))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_a_folder_without_write_permission(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(UsageError, match=r"--out .*locked/runs: cannot write there \(.*"
                                             r"locked is not writable\)"):
            check_out_dir(locked / "runs", option="--out")
    finally:
        locked.chmod(0o700)
