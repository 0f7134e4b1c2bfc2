"""build-dataset refuses splits that share logs and splits that come out empty, naming the
options that would fix them, and leaves no dataset folder (nor a hidden build folder) behind."""

from __future__ import annotations

from pathlib import Path

import pytest

from frtools import constants as C
from frtools.cli import main

Kit = type  # the `kit` fixture (tests/dataset/conftest.py)
N = 40


def _nothing_left(tmp_path: Path) -> None:
    assert not (tmp_path / "ds").exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".ds.")]


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.startswith("frtools: error: ")
    assert err.count("\n") == 1
    return err


def test_same_folder_for_train_and_val_is_a_usage_error(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("a", "b"):
        kit.write_log(tmp_path / f"runs/{name}__x.mcap", obs=kit.uniform(N, 3.0))
    runs = tmp_path / "runs"
    code = main(["build-dataset", "--train", str(runs), "--val", str(runs),
                 "--out", str(tmp_path / "ds")])
    assert code == 2
    assert _error(capsys) == (
        f"frtools: error: --train {runs} and --val {runs}: the train and val splits share 2 "
        f"log(s) (e.g. {runs}/a__x.mcap); splits must be scene-disjoint: give --val a folder "
        "of other scenes' logs, or split one pool with --val-fraction\n")
    _nothing_left(tmp_path)


def test_val_folder_inside_the_train_folder_shares_its_logs(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kit.write_log(tmp_path / "runs/t__x.mcap", obs=kit.uniform(N, 3.0))
    kit.write_log(tmp_path / "runs/val/v__x.mcap", obs=kit.uniform(N, 3.0))
    code = main(["build-dataset", "--train", str(tmp_path / "runs"), "--val",
                 str(tmp_path / "runs/val"), "--out", str(tmp_path / "ds")])
    assert code == 2
    err = _error(capsys)
    assert f"share 1 log(s) (e.g. {tmp_path}/runs/val/v__x.mcap)" in err
    assert "splits must be scene-disjoint" in err
    _nothing_left(tmp_path)


def test_val_fraction_of_one_scene_leaves_val_empty(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kit.write_log(tmp_path / "runs/only__x.mcap", obs=kit.uniform(N, 3.0))
    code = main(["build-dataset", "--train", str(tmp_path / "runs"), "--val-fraction", "0.2",
                 "--out", str(tmp_path / "ds")])
    assert code == 1
    err = _error(capsys)
    assert err.startswith("frtools: error: val split is empty (0 samples): --val-fraction 0.2 "
                          "split the 1 scene(s) into 1 for train and 0 for val")
    for fix in ("add logs of more scenes", "a lower --episode-s of `frtools record --from-bag`",
                "change --val-fraction", "give --val a folder of validation logs"):
        assert fix in err
    _nothing_left(tmp_path)


def test_val_fraction_that_takes_the_only_scene_leaves_train_empty(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kit.write_log(tmp_path / "runs/only__x.mcap", obs=kit.uniform(N, 3.0))
    code = main(["build-dataset", "--train", str(tmp_path / "runs"), "--val-fraction", "0.6",
                 "--out", str(tmp_path / "ds")])
    assert code == 1
    assert "train split is empty (0 samples): --val-fraction 0.6 split the 1 scene(s) into 0 " \
           "for train and 1 for val" in _error(capsys)
    _nothing_left(tmp_path)


def test_logs_too_short_for_a_sample_leave_train_empty(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    short = C.HISTORY + C.K - 1  # one frame short of the first sample
    kit.write_log(tmp_path / "runs/short__x.mcap", obs=kit.uniform(short, 3.0),
                  gt=kit.uniform(short, 3.0))
    code = main(["build-dataset", "--train", str(tmp_path / "runs"), "--out",
                 str(tmp_path / "ds")])
    assert code == 1
    assert _error(capsys) == (
        "frtools: error: train split is empty (0 samples): its 1 log(s) gave no sample (anchors "
        "skipped: /frtools/ranges_gt:after_log_end 10, /frtools/ranges:before_log_start 4); a "
        "sample needs 15 consecutive clean frames (0.7 s) of ranges and odometry: add more or "
        "longer logs (for imported bags, a longer --episode-s of `frtools record --from-bag`)\n")
    _nothing_left(tmp_path)


def test_failed_empty_build_keeps_the_old_dataset(kit: Kit, tmp_path: Path) -> None:
    kit.write_log(tmp_path / "good/a__x.mcap", obs=kit.uniform(N, 3.0))
    kit.write_log(tmp_path / "short/b__x.mcap", obs=kit.uniform(5, 3.0))
    kit.build(tmp_path / "ds", tmp_path / "good")
    before = (tmp_path / "ds/dataset.json").read_bytes()
    assert main(["build-dataset", "--train", str(tmp_path / "short"), "--out",
                 str(tmp_path / "ds")]) == 1
    assert (tmp_path / "ds/dataset.json").read_bytes() == before
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".ds.")]


def test_val_logs_all_skipped_leave_val_empty(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    kit.write_log(tmp_path / "train/a__x.mcap", obs=kit.uniform(N, 3.0))
    bad = kit.write_log(tmp_path / "val/b__x.mcap", obs=kit.uniform(N, 3.0),
                        skip_topics=("/odom",))
    code = main(["build-dataset", "--train", str(tmp_path / "train"), "--val",
                 str(tmp_path / "val"), "--skip-bad", "--out", str(tmp_path / "ds")])
    assert code == 1
    assert _error(capsys) == ("frtools: error: val split is empty (0 samples): every one of its "
                              f"logs was skipped (--skip-bad); the first: {bad}: missing "
                              "required topic /odom (nav_msgs/msg/Odometry)\n")
    _nothing_left(tmp_path)


def test_an_empty_split_quotes_only_its_own_skipped_logs(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--val-fraction 0.6 gives the only scene to val, whose log is then skipped: train got no
    log at all, and says so instead of quoting val's skipped log as one of its own."""
    kit.write_log(tmp_path / "runs/only__x.mcap", obs=kit.uniform(N, 3.0),
                  skip_topics=("/odom",))
    code = main(["build-dataset", "--train", str(tmp_path / "runs"), "--val-fraction", "0.6",
                 "--skip-bad", "--out", str(tmp_path / "ds")])
    assert code == 1
    assert _error(capsys) == ("frtools: error: train split is empty (0 samples): no log went "
                              "to it (--val-fraction 0.6 gave every scene to val)\n")
    _nothing_left(tmp_path)


def test_a_superseded_partial_is_not_quoted_as_a_skipped_log(
        kit: Kit, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A `.partial` next to its complete log is recorded as superseded, not as a bad log."""
    bad = kit.write_log(tmp_path / "runs/a__x.mcap", obs=kit.uniform(N, 3.0),
                        skip_topics=("/odom",))
    (tmp_path / "runs/a__x.mcap.partial").write_bytes(bad.read_bytes()[:4000])
    code = main(["build-dataset", "--train", str(tmp_path / "runs"), "--skip-bad", "--out",
                 str(tmp_path / "ds")])
    assert code == 1
    assert _error(capsys) == ("frtools: error: train split is empty (0 samples): every one of "
                              f"its logs was skipped (--skip-bad); the first: {bad}: missing "
                              "required topic /odom (nav_msgs/msg/Odometry)\n")
    _nothing_left(tmp_path)


def test_a_build_without_val_may_leave_val_empty(kit: Kit, tmp_path: Path) -> None:
    kit.write_log(tmp_path / "runs/a__x.mcap", obs=kit.uniform(N, 3.0))
    manifest = kit.build(tmp_path / "ds", tmp_path / "runs")
    assert manifest.splits["train"].labels.samples == N - (C.HISTORY - 1) - C.K
    assert manifest.splits["val"].labels.samples == 0


@pytest.mark.parametrize(("args", "message"), [
    (["--val-fraction", "1.5"], "--val-fraction 1.5: must be in (0, 1)"),
    (["--val-fraction", "-0.1"], "--val-fraction -0.1: must be in (0, 1)"),
    (["--samples-per-log", "0"], "--samples-per-log 0: must be at least 1"),
    (["--out", "{tmp}/file"], "--out {tmp}/file: {tmp}/file is a file, not a folder"),
    (["--out", "{tmp}/file/ds"], "--out {tmp}/file/ds: {tmp}/file is a file, not a folder"),
    (["--train", "{tmp}/file"], "--train {tmp}/file: not a folder"),
])
def test_bad_options_are_usage_errors(kit: Kit, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str], args: list[str],
                                      message: str) -> None:
    kit.write_log(tmp_path / "runs/a__x.mcap", obs=kit.uniform(N, 3.0))
    (tmp_path / "file").write_text("a file")
    argv = {"--train": str(tmp_path / "runs"), "--out": str(tmp_path / "ds")}
    argv.update(dict(zip(args[::2], (a.format(tmp=tmp_path) for a in args[1::2]), strict=True)))
    assert main(["build-dataset", *(x for kv in argv.items() for x in kv)]) == 2
    assert _error(capsys) == f"frtools: error: {message.format(tmp=tmp_path)}\n"
    _nothing_left(tmp_path)


def test_train_folder_without_logs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs/notes.txt").write_text("no logs here")
    assert main(["build-dataset", "--train", str(tmp_path / "runs"), "--out",
                 str(tmp_path / "ds")]) == 1
    assert _error(capsys) == f"frtools: error: {tmp_path}/runs: no logs (*.mcap) found\n"
    _nothing_left(tmp_path)
