"""The bad-input corpus: every verb, `inspect` and `--from-bag`, fed what users really get wrong.

Each case builds its input in a temporary folder (real logs recorded by `frtools record`, real
datasets, real bags written with rosbags), runs the CLI in-process and checks one of three
outcomes, never a fourth:
- usage: exit 2, the usage line, and the option or argument named;
- error: exit 1 (or 2 for a config or option that frtools itself rejects) and exactly one line on
  stderr, `frtools: error: ...`, that names the file, topic or field;
- recorded: exit 0 and the bad input skipped with its reason written where a user reads it back
  (`dataset.json`, `metrics.json`), never used.
No case may exit 70 (an internal error) or print a traceback.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as BagWriter

from frtools import constants as C
from frtools.cli import main
from frtools.logs import LogWriter, topics
from frtools.logs import messages as msgs
from frtools.logs.reader import decode_metadata, decode_scans, read_log
from frtools.logs.typestore import typestore


# --- the outcomes -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Usage:
    """Exit 2 with the framework's usage line; `names` must appear in the message."""

    names: tuple[str, ...]


@dataclass(frozen=True)
class Error:
    """One `frtools: error:` line naming `names`; exit `code`."""

    names: tuple[str, ...]
    code: int = 1


@dataclass(frozen=True)
class Recorded:
    """Exit 0, and `check` reads the recorded skip back from the outputs."""

    check: Callable[[], None]


Outcome = Usage | Error | Recorded


def _listing(root: Path) -> set[tuple[str, int]]:
    """Every path under `root` (hidden ones too) with its size (0 for folders)."""
    return {(str(p.relative_to(root)), p.stat().st_size if p.is_file() else 0)
            for p in root.rglob("*")}


@dataclass
class Run:
    code: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        return [line for line in self.err.splitlines() if line.strip()]


# --- inputs: real logs, a real dataset ---------------------------------------------------------
@dataclass
class Inputs:
    """Logs and a dataset recorded once for the module; cases copy what they damage."""

    root: Path
    train_log: Path
    val_log: Path
    bench_log: Path
    dataset: Path
    damage: Any = None
    """The `damage` fixture (tests/conftest.py): flips bytes inside a log's chunks."""


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> Run:
    capsys.readouterr()
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return Run(code, captured.out, captured.err)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Inputs:
    root = tmp_path_factory.mktemp("corpus")
    common = ["--cohort", "demo", "--robot", "base", "--scenes", "0:1"]
    for split in ("train", "val"):
        assert main(["record", *common, "--split", split, "--out", str(root / split)]) == 0
    assert main(["record", *common, "--split", "bench", "--controller", "planner",
                 "--forecaster", "persistence", "--out", str(root / "bench")]) == 0
    assert main(["build-dataset", "--train", str(root / "train"), "--val", str(root / "val"),
                 "--out", str(root / "dataset")]) == 0
    (log_train,), (log_val,), (log_bench,) = (sorted((root / s).glob("*.mcap"))
                                              for s in ("train", "val", "bench"))
    return Inputs(root, log_train, log_val, log_bench, root / "dataset")


def copy_log(src: Path, dst: Path, *, run_meta: dict[str, Any] | None = None,
             scan: Callable[[Any], Any] | None = None) -> Path:
    """A copy of `src` written anew by the project's LogWriter, with `run_meta` fields replaced
    and `scan` applied to every /frtools/ranges message (ROS 2 LaserScan dataclass in, out)."""
    contents = read_log(src)
    meta = {**decode_metadata(contents.metadata["frtools.run"]), **(run_meta or {})}
    outcome = decode_metadata(contents.metadata["frtools.outcome"])
    scene = contents.attachments.get("scene.json")
    store = typestore()
    dst.parent.mkdir(parents=True, exist_ok=True)
    with src.open("rb") as f, LogWriter(dst, run_meta=meta,
                                        scene_json=scene.decode() if scene else None) as log:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None
            data: bytes = message.data
            if scan is not None and channel.topic == topics.RANGES:
                msg = scan(store.deserialize_cdr(data, schema.name))
                data = bytes(store.serialize_cdr(msg, schema.name))
            log.write_raw(channel.topic, schema.name, data, message.log_time)
        log.set_outcome(outcome)
    return dst


SCAN_MAP = Path(__file__).resolve().parents[1] / "pipelines" / "import" / "laser_scan.toml"
"""The shipped map for a LaserScan robot: /scan, /odom, /cmd_vel."""
BAG_T0_NS = 1_700_000_000_000_000_000
"""Log times of the corpus bags: epoch nanoseconds, as a recorder writes them."""


def write_scan_bag(path: Path, *, duration_s: float = 3.0, stamp_offset_ns: int = 0,
                   ranges_m: float = 3.0, child_frame: str = topics.FRAME_BASE,
                   skip: tuple[str, ...] = ()) -> Path:
    """A ROS 2 (mcap) bag of a robot driving at 0.5 m/s with a forward 90-ray laser at 20 Hz,
    odometry at 50 Hz and commands at 20 Hz. Header stamps are log time + stamp_offset_ns."""
    store = typestore()
    rows: list[tuple[int, str, Any]] = []
    for t in range(0, int(duration_s * 1e9), C.DT_NS):
        rows.append((t, "/scan", msgs.laser_scan(np.full(C.J, ranges_m, np.float32),
                                                 BAG_T0_NS + t + stamp_offset_ns)))
        rows.append((t, "/cmd_vel", msgs.twist_stamped(BAG_T0_NS + t + stamp_offset_ns,
                                                       vx=0.5, vy=0.0, wz=0.0)))
    for t in range(0, int(duration_s * 1e9), 20_000_000):
        odom = msgs.odometry(BAG_T0_NS + t + stamp_offset_ns, x=0.5 * t / 1e9, y=0.0, yaw=0.0,
                             vx=0.5, vy=0.0, wz=0.0)
        odom.child_frame_id = child_frame
        rows.append((t, "/odom", odom))
    rows.sort(key=lambda r: r[0])
    with BagWriter(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        conns: dict[str, Any] = {}
        for t, topic, msg in rows:
            if topic in skip:
                continue
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=store)
            writer.write(conns[topic], BAG_T0_NS + t, store.serialize_cdr(msg, msg.__msgtype__))
    return path


def _from_bag(bag: Path, out: Path, map_path: Path = SCAN_MAP) -> list[Any]:
    return ["record", "--from-bag", bag, "--map", map_path, "--out", out]


def _imported_run_meta(out: Path) -> dict[str, Any]:
    (log,) = sorted(out.glob("*.mcap"))
    return decode_metadata(read_log(log).metadata["frtools.run"])


# --- the cases --------------------------------------------------------------------------------
CaseFn = Callable[[Inputs, Path], tuple[list[Any], Outcome]]
CASES: dict[str, tuple[str, CaseFn]] = {}
"""case name -> (the verb it feeds, the function that builds its input and expectation)"""


def case(verb: str) -> Callable[[CaseFn], CaseFn]:
    def register(fn: CaseFn) -> CaseFn:
        CASES[fn.__name__.removeprefix("case_")] = (verb, fn)
        return fn
    return register


# Usage errors: the CLI framework's usage line, exit 2, the option or argument named.
@case("frtools")
def case_no_verb(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return [], Usage(("Usage: frtools", "COMMAND"))


@case("frtools")
def case_unknown_verb(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["evaluate"], Usage(("No such command", "evaluate"))


@case("inspect")
def case_inspect_without_path(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["inspect"], Usage(("Missing argument", "path"))


@case("record")
def case_unknown_option(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["record", "--cohort", "demo", "--split", "train", "--colour"], Usage(("--colour",))


@case("record")
def case_workers_zero(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "demo", "--split", "train", "--out", tmp, "--workers", "0"],
            Usage(("--workers",)))


@case("record")
def case_seed_not_a_number(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "demo", "--split", "train", "--out", tmp, "--seed", "abc"],
            Usage(("--seed",)))


@case("replay-eval")
def case_bootstrap_negative(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["replay-eval", i.bench_log.parent, "--out", tmp / "r", "--bootstrap", "-5"],
            Usage(("--bootstrap",)))


@case("train")
def case_train_epochs_not_a_number(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["train", i.dataset, "--out", tmp, "--epochs", "many"], Usage(("--epochs",))


# Options frtools itself rejects: one line naming the option, exit 2.
@case("record")
def case_unknown_cohort(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "lunar", "--split", "train", "--out", tmp],
            Error(("lunar",), code=2))


@case("record")
def case_unknown_split(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "demo", "--split", "holdout", "--out", tmp],
            Error(("holdout",), code=2))


@case("record")
def case_scenes_not_a_range(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "demo", "--split", "train", "--out", tmp, "--scenes", "two"],
            Error(("--scenes",), code=2))


@case("record")
def case_scenes_out_of_range(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "demo", "--split", "train", "--out", tmp,
             "--scenes", "0:999"], Error(("999",), code=2))


@case("record")
def case_unknown_robot(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "demo", "--split", "train", "--out", tmp, "--robot", "spot"],
            Error(("spot",), code=2))


@case("record")
def case_futureray_without_model(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "demo", "--split", "bench", "--out", tmp, "--controller",
             "planner", "--forecaster", "futureray"], Error(("--model",), code=2))


@case("record")
def case_model_missing(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["record", "--cohort", "demo", "--split", "bench", "--out", tmp, "--controller",
             "planner", "--forecaster", "futureray", "--model", tmp / "best.pt"],
            Error(("--model", "best.pt"), code=2))


@case("from-bag")
def case_from_bag_without_map(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["record", "--from-bag", i.train_log, "--out", tmp / "runs"], Error(("--map",), 2)


@case("replay-eval")
def case_unknown_forecaster(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["replay-eval", i.bench_log.parent, "--out", tmp / "r", "--forecasters",
             "persistence,crystal_ball"], Error(("crystal_ball",), code=2))


@case("train")
def case_train_unknown_device(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["train", i.dataset, "--out", tmp / "m", "--device", "tpu"], Error(("tpu",), code=2)


@case("train")
def case_train_unknown_model(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["train", i.dataset, "--out", tmp / "m", "--model", "transformer"],
            Error(("transformer",), code=2))


# Files that are not what they claim: one line naming the file.
@case("inspect")
def case_inspect_missing_file(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["inspect", tmp / "run.mcap"], Error(("run.mcap",))


@case("inspect")
def case_inspect_text_named_mcap(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    path = tmp / "notes.mcap"
    path.write_text("not a log\n")
    return ["inspect", path], Error(("notes.mcap",))


@case("inspect")
def case_inspect_unknown_kind(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    path = tmp / "run.bag.gz"
    path.write_bytes(b"\x1f\x8b")
    return ["inspect", path], Error(("run.bag.gz",), code=2)


@case("build-dataset")
def case_build_dataset_no_logs(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    (tmp / "empty").mkdir()
    return (["build-dataset", "--train", tmp / "empty", "--val", i.val_log.parent, "--out",
             tmp / "ds"], Error(("empty",)))


@case("train")
def case_train_missing_dataset(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["train", tmp / "nowhere", "--out", tmp / "m"], Error(("nowhere",))


@case("replay-eval")
def case_replay_eval_no_logs(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    (tmp / "empty").mkdir()
    return ["replay-eval", tmp / "empty", "--out", tmp / "r"], Error(("empty",))


# Logs that are damaged or off the contract: every verb refuses them or leaves out what is bad,
# and says so; none uses a damaged chunk's messages.
def _damaged(i: Inputs, src: Path, dst: Path, mode: str) -> Path:
    """A copy of `src` at `dst` with chunk 2 of its 1 s chunks damaged ('bit' or 'bytes16')."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(src, dst)
    i.damage.chunk(dst, 2, mode=mode)
    return dst


OFF_CONTRACT: dict[str, tuple[dict[str, Any], tuple[str, ...]]] = {
    "45_rays": ({"scan": lambda m: replace_ranges(m, m.ranges[::2])},
                ("/frtools/ranges", "45 rays")),
    "schema_999": ({"run_meta": {"schema_version": "999"}}, ("schema_version 999",)),
    "stratum_lunar": ({"run_meta": {"stratum": "lunar"}}, ("stratum 'lunar'",)),
}
"""Logs that break the contract: copy_log's changes, and the words every verb's message holds."""


def replace_ranges(msg: Any, ranges: Any) -> Any:
    msg.ranges = np.ascontiguousarray(ranges, dtype=np.float32)
    msg.angle_increment *= 2
    return msg


def _off_contract(i: Inputs, src: Path, dst: Path, kind: str) -> Path:
    return copy_log(src, dst, **OFF_CONTRACT[kind][0])


def _bench_with(i: Inputs, tmp: Path, make: Callable[[Path], Path]) -> Path:
    """A bench folder holding the good bench log and a bad copy of it under another name."""
    bench = tmp / "bench"
    bench.mkdir()
    shutil.copy(i.bench_log, bench / i.bench_log.name)
    make(bench / i.bench_log.name.replace("__", "-copy__"))
    return bench


def _metrics_skip(out: Path, *words: str) -> None:
    skipped = json.loads((out / "metrics.json").read_text())["skipped"]
    assert len(skipped) == 1, skipped
    assert "copy" in skipped[0]["log"], skipped
    for word in words:
        assert word in skipped[0]["reason"], (word, skipped)
    tables = [line for line in (out / "report.md").read_text().splitlines() if "|" in line]
    assert tables
    assert not any("lunar" in line for line in tables)  # no 'lunar' column


for _mode in ("bit", "bytes16"):
    def _inspect_damaged(i: Inputs, tmp: Path, mode: str = _mode) -> tuple[list[Any], Outcome]:
        bad = _damaged(i, i.train_log, tmp / "run.mcap", mode)
        return ["inspect", bad], Error(("run.mcap", "damaged chunk", "s of log time"))

    def _build_damaged(i: Inputs, tmp: Path, mode: str = _mode) -> tuple[list[Any], Outcome]:
        bad = _damaged(i, i.train_log, tmp / "train" / i.train_log.name, mode)

        def check() -> None:
            manifest = json.loads((tmp / "ds" / "dataset.json").read_text())
            (record,) = manifest["logs"][:1]
            (damaged,) = manifest["damaged_logs"]
            assert record["damaged_chunks"]
            assert damaged.endswith(bad.name)
            assert record["samples"]["skipped"]["log:damaged_chunk"] > 0
        return (["build-dataset", "--train", bad.parent, "--val", i.val_log.parent, "--out",
                 tmp / "ds"], Recorded(check))

    def _replay_damaged(i: Inputs, tmp: Path, mode: str = _mode) -> tuple[list[Any], Outcome]:
        bench = _bench_with(i, tmp, lambda dst: _damaged(i, i.bench_log, dst, mode))
        return (["replay-eval", bench, "--out", tmp / "r", "--bootstrap", "100"],
                Recorded(lambda: _metrics_skip(tmp / "r", "damaged chunk")))

    for _verb, _fn in (("inspect", _inspect_damaged), ("build-dataset", _build_damaged),
                       ("replay-eval", _replay_damaged)):
        _fn.__name__ = f"case_{_verb.replace('-', '_')}_chunk_damaged_{_mode}"
        case(_verb)(_fn)

for _kind, (_changes, _words) in OFF_CONTRACT.items():
    def _inspect_off(i: Inputs, tmp: Path, kind: str = _kind,
                     words: tuple[str, ...] = _words) -> tuple[list[Any], Outcome]:
        return ["inspect", _off_contract(i, i.train_log, tmp / "run.mcap", kind)], Error(words)

    def _build_off(i: Inputs, tmp: Path, kind: str = _kind,
                   words: tuple[str, ...] = _words) -> tuple[list[Any], Outcome]:
        bad = _off_contract(i, i.train_log, tmp / "train" / i.train_log.name, kind)
        return (["build-dataset", "--train", bad.parent, "--val", i.val_log.parent, "--out",
                 tmp / "ds"], Error((bad.name, *words)))

    def _replay_off(i: Inputs, tmp: Path, kind: str = _kind,
                    words: tuple[str, ...] = _words) -> tuple[list[Any], Outcome]:
        bench = _bench_with(i, tmp, lambda dst: _off_contract(i, i.bench_log, dst, kind))
        return (["replay-eval", bench, "--out", tmp / "r", "--bootstrap", "100"],
                Recorded(lambda: _metrics_skip(tmp / "r", *words)))

    for _verb, _fn in (("inspect", _inspect_off), ("build-dataset", _build_off),
                       ("replay-eval", _replay_off)):
        _fn.__name__ = f"case_{_verb.replace('-', '_')}_{_kind}"
        case(_verb)(_fn)


# Datasets that are damaged or off the contract: one line naming the part file or the field.
def _dataset_copy(i: Inputs, tmp: Path) -> Path:
    return Path(shutil.copytree(i.dataset, tmp / "dataset"))


def _manifest_edit(i: Inputs, tmp: Path, edit: Callable[[dict[str, Any]], None]) -> Path:
    ds = _dataset_copy(i, tmp)
    manifest = json.loads((ds / "dataset.json").read_text())
    edit(manifest)
    (ds / "dataset.json").write_text(json.dumps(manifest))
    return ds


def _part(ds: Path, split: str = "train") -> Path:
    return sorted((ds / split).glob("part-*.parquet"))[0]


@case("inspect")
def case_inspect_part_not_parquet(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    ds = _dataset_copy(i, tmp)
    part = _part(ds)
    part.write_bytes(np.random.default_rng(0).bytes(part.stat().st_size))
    return ["inspect", ds], Error((part.name, "damaged Parquet part"))


@case("train")
def case_train_part_cut_in_half(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    ds = _dataset_copy(i, tmp)
    part = _part(ds)
    part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    return ["train", ds, "--out", tmp / "m", "--epochs", "1"], Error((part.name, "damaged"))


@case("train")
def case_train_part_with_flipped_bytes(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    ds = _dataset_copy(i, tmp)
    part = _part(ds, "val")
    data = bytearray(part.read_bytes())
    for k in range(8):   # inside the data pages, far from the footer
        data[len(data) // 3 + k] ^= 0xFF
    part.write_bytes(bytes(data))

    return ["train", ds, "--out", tmp / "m", "--epochs", "1"], Error((part.name,))


@case("inspect")
def case_inspect_part_empty(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    ds = _dataset_copy(i, tmp)
    _part(ds).write_bytes(b"")
    return ["inspect", ds], Error((_part(ds).name, "0 bytes"))


@case("inspect")
def case_inspect_manifest_without_splits(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    ds = _manifest_edit(i, tmp, lambda m: m.pop("splits"))
    return ["inspect", ds], Error(("dataset.json", "splits"))


@case("train")
def case_train_manifest_not_json(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    ds = _dataset_copy(i, tmp)
    (ds / "dataset.json").write_text('{"schema_version": 1, "splits": ')
    return ["train", ds, "--out", tmp / "m"], Error(("dataset.json", "not valid JSON"))


@case("inspect")
def case_inspect_manifest_other_schema_version(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    ds = _manifest_edit(i, tmp, lambda m: m.update(schema_version=7))
    return ["inspect", ds], Error(("dataset.json", "schema_version"))


@case("inspect")
def case_inspect_part_path_outside(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    ds = _manifest_edit(i, tmp, lambda m: m["splits"]["train"].update(
        parts=["../elsewhere.parquet"]))
    return ["inspect", ds], Error(("dataset.json", "splits.train.parts[0]"))


@case("train")
def case_train_folder_without_manifest(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    (tmp / "folder").mkdir()
    return ["train", tmp / "folder", "--out", tmp / "m"], Error(("dataset.json", "missing"))


@case("train")
def case_train_epochs_zero(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return ["train", i.dataset, "--out", tmp / "m", "--epochs", "0"], Error(("epochs",), code=2)


@case("train")
def case_train_out_is_a_file(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    (tmp / "model.txt").write_text("keep me\n")
    return ["train", i.dataset, "--out", tmp / "model.txt"], Error(("--out",), code=2)


@case("build-dataset")
def case_build_train_and_val_share_logs(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["build-dataset", "--train", i.train_log.parent, "--val", i.train_log.parent,
             "--out", tmp / "ds"], Error(("share 1 log", "scene-disjoint"), code=2))


@case("build-dataset")
def case_build_val_fraction_leaves_val_empty(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["build-dataset", "--train", i.train_log.parent, "--val-fraction", "0.2",
             "--out", tmp / "ds"], Error(("val split is empty", "--val-fraction")))


@case("build-dataset")
def case_build_val_fraction_above_one(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["build-dataset", "--train", i.train_log.parent, "--val-fraction", "1.5",
             "--out", tmp / "ds"], Error(("--val-fraction 1.5",), code=2))


@case("build-dataset")
def case_build_samples_per_log_zero(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["build-dataset", "--train", i.train_log.parent, "--val", i.val_log.parent,
             "--samples-per-log", "0", "--out", tmp / "ds"],
            Error(("--samples-per-log 0",), code=2))


@case("build-dataset")
def case_build_train_is_a_file(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return (["build-dataset", "--train", i.train_log, "--out", tmp / "ds"],
            Error(("--train", "not a folder"), code=2))


@case("build-dataset")
def case_build_from_one_short_bag(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    # 0.6 s of robot data: fewer frames than one sample's history and horizon need.
    assert main(_from_bag(write_scan_bag(tmp / "bag", duration_s=0.6), tmp / "imported")) == 0
    return (["build-dataset", "--train", tmp / "imported", "--out", tmp / "ds"],
            Error(("train split is empty",)))


@case("build-dataset")
def case_build_val_fraction_of_one_bag(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    assert main(_from_bag(write_scan_bag(tmp / "bag"), tmp / "imported")) == 0
    return (["build-dataset", "--train", tmp / "imported", "--val-fraction", "0.2", "--out",
             tmp / "ds"], Error(("val split is empty", "--episode-s")))


@case("replay-eval")
def case_replay_model_not_a_checkpoint(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    (tmp / "best.pt").write_bytes(np.random.default_rng(1).bytes(500))
    return (["replay-eval", i.bench_log.parent, "--out", tmp / "r", "--model", tmp / "best.pt"],
            Error(("best.pt", "not a readable checkpoint")))


@case("record")
def case_record_model_not_a_checkpoint(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    (tmp / "best.pt").write_bytes(b"")
    return (["record", "--cohort", "demo", "--split", "bench", "--robot", "base", "--scenes",
             "0:1", "--controller", "planner", "--forecaster", "futureray", "--model",
             tmp / "best.pt", "--out", tmp / "runs"], Error(("best.pt", "not a readable")))


# Robot bags: named errors, and no mapped topic or reading lost without a word.
@case("from-bag")
def case_bag_missing(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    return _from_bag(tmp / "run.bag", tmp / "runs"), Error(("run.bag", "no such bag"))


@case("from-bag")
def case_bag_empty_folder(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    (tmp / "bag").mkdir()
    return _from_bag(tmp / "bag", tmp / "runs"), Error(("bag", "not a ROS 1 bag or ROS 2 bag"))


@case("from-bag")
def case_bag_is_a_text_file(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    (tmp / "notes.bag").write_text("hello\n")
    return _from_bag(tmp / "notes.bag", tmp / "runs"), Error(("notes.bag",))


@case("from-bag")
def case_map_not_toml(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    bad = tmp / "robot.toml"
    bad.write_text('robot = "x"\n[topics\n')
    bag = write_scan_bag(tmp / "bag")
    return _from_bag(bag, tmp / "runs", bad), Error(("robot.toml", "TOML"), code=2)


@case("from-bag")
def case_map_unknown_field(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    bad = tmp / "robot.toml"
    bad.write_text(SCAN_MAP.read_text() + "\nwheels = 4\n")
    bag = write_scan_bag(tmp / "bag")
    return _from_bag(bag, tmp / "runs", bad), Error(("robot.toml", "wheels"), code=2)


@case("from-bag")
def case_bag_without_the_scan_topic(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    bag = write_scan_bag(tmp / "bag", skip=("/scan",))
    return _from_bag(bag, tmp / "deeper" / "runs"), Error(("/scan",))


@case("from-bag")
def case_bag_odometry_without_child_frame(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    bag = write_scan_bag(tmp / "bag", child_frame="")
    return _from_bag(bag, tmp / "runs"), Error(("/odom", "child_frame_id"))


@case("from-bag")
def case_bag_out_is_a_file(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    bag = write_scan_bag(tmp / "bag")
    (tmp / "runs.txt").write_text("keep me\n")
    return _from_bag(bag, tmp / "runs.txt"), Error(("--out",), code=2)


@case("from-bag")
def case_bag_stamped_in_simulation_time(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    # Header stamps count from 0 (use_sim_time) while the log times are epoch time.
    bag = write_scan_bag(tmp / "bag", stamp_offset_ns=-BAG_T0_NS + 300 * 10**9)

    def check() -> None:
        meta = _imported_run_meta(tmp / "runs")
        warnings = " ".join(meta["import_warnings"])
        assert "sync.clock" in warnings, warnings
        assert "/cmd_vel" in warnings, warnings
        assert "/cmd_vel" in meta["source_topics"].values()
        commands = read_log(next((tmp / "runs").glob("*.mcap")), topics_wanted=[topics.CMD_VEL])
        assert len(commands.messages[topics.CMD_VEL]) > 40   # 3 s at 20 Hz, none dropped
    return _from_bag(bag, tmp / "runs"), Recorded(check)


@case("from-bag")
def case_bag_no_return_reported_as_range_max(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    bag = write_scan_bag(tmp / "bag", ranges_m=C.R_MAX)  # Stage: no return reads range_max

    def check() -> None:
        log = next((tmp / "runs").glob("*.mcap"))
        scans = read_log(log, topics_wanted=[topics.RANGES]).messages[topics.RANGES]
        ranges = decode_scans(scans)[1]
        assert np.all(ranges == C.R_MAX)   # no return, not a 6 m obstacle ring
    return _from_bag(bag, tmp / "runs"), Recorded(check)


@case("replay-eval")
def case_reference_not_in_the_logs(i: Inputs, tmp: Path) -> tuple[list[Any], Outcome]:
    assert main(_from_bag(write_scan_bag(tmp / "bag"), tmp / "imported")) == 0
    return (["replay-eval", tmp / "imported", "--out", tmp / "r", "--reference", "futureray"],
            Error(("--reference futureray", "teleop"), code=2))


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input(name: str, inputs: Inputs, tmp_path: Path, damage: Any,
                   capsys: pytest.CaptureFixture[str]) -> None:
    argv, expected = CASES[name][1](replace(inputs, damage=damage), tmp_path)
    before = _listing(tmp_path)
    run = _cli(argv, capsys)
    text = run.out + run.err
    assert run.code != 70, text
    assert "Traceback" not in text, text
    assert "internal error" not in text, text
    if isinstance(expected, Usage):
        assert run.code == 2, text
        assert "Usage: frtools" in text, text
        for name_ in expected.names:
            assert name_ in text, (name_, text)
    elif isinstance(expected, Error):
        assert run.code == expected.code, text
        assert len(run.err_lines) == 1, run.err
        line = run.err_lines[0]
        assert line.startswith("frtools: error: "), line
        for name_ in expected.names:
            assert str(name_) in line, (name_, line)
        # A failed verb leaves nothing behind: no output folder, no temporary, no parent made.
        assert _listing(tmp_path) == before, sorted(_listing(tmp_path) ^ before)
    else:
        assert run.code == 0, text
        expected.check()


def test_the_corpus_covers_every_verb_with_at_least_40_cases() -> None:
    verbs = {verb for verb, _ in CASES.values()}
    assert {"record", "build-dataset", "train", "replay-eval", "inspect", "from-bag"} <= verbs
    assert len(CASES) >= 40
