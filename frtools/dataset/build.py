"""`frtools build-dataset`: a folder of MCAP logs -> Parquet sample tables and dataset.json.

The phases: find the logs of each split (or split one pool by scene), turn each log into rows
in a worker (one log in memory per worker), write the rows in a fixed order into a temporary
folder next to the output, write the manifest last, and rename the folder into place. A build
that fails or is killed leaves no folder under the output name, and a failed one removes the
parent folders it created.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from frtools.dataset import io
from frtools.dataset.manifest import (
    MANIFEST_NAME,
    SUPERSEDED,
    LabelCounts,
    LogRecord,
    Manifest,
    SkippedLog,
    TableCounts,
    new_manifest,
)
from frtools.dataset.options import BuildOptions
from frtools.dataset.samples import (
    PerceptionFrames,
    Samples,
    draw,
    extract_perception,
    extract_samples,
    odom_stream,
    scan_stream,
)
from frtools.dataset.schema import PERCEPTION, SAMPLES
from frtools.dataset.splits import check_filled, check_shared_logs
from frtools.errors import DatasetError, LogError
from frtools.executor import ExecutorSpec, run_tasks
from frtools.logs import topics
from frtools.logs.contract import CHECK_TOPICS, check_log, check_run_meta
from frtools.logs.files import find_logs
from frtools.logs.reader import decode_metadata, read_log
from frtools.logs.walk import MCAP_MAGIC
from frtools.paths import staged_folder

VAL_SPLIT_SALT = "frtools.val-split"
"""Scenes are ranked by derive_seed(VAL_SPLIT_SALT, scene_id): stable, seed-independent."""

ProgressFn = Callable[[int, int, str], None]
"""progress(logs_done, logs_total, last_log)."""


# --- Finding logs ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class LogTask:
    """One log to turn into rows (picklable: sent to a worker)."""

    path: Path
    rel: str
    split: str
    samples_per_log: int | None
    perception: bool
    seed: int
    tolerance_ns: int


def peek_run_meta(path: Path) -> dict[str, Any]:
    """The `frtools.run` metadata, read from the start of the file only (it is written first)."""
    try:
        with open(path, "rb") as stream:
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise LogError(f"{path}: not an MCAP file")
            stream.seek(0)
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Metadata) and record.name == topics.META_RUN:
                    return decode_metadata(record.metadata)
                if isinstance(record, Message | Channel | Schema):
                    break
    except LogError:
        raise
    except Exception as err:
        raise LogError(f"{path}: unreadable start of file ({type(err).__name__})") from err
    raise LogError(f"{path}: no '{topics.META_RUN}' metadata; not an frtools log")


def assign_val_scenes(scenes: dict[str, str], fraction: float) -> set[str]:
    """Scene ids that go to val: per stratum the first round(fraction * n) scenes (at least one
    of a stratum with two or more) in a stable hash order of the scene id."""
    from frtools.seeding import derive_seed

    by_stratum: dict[str, list[str]] = {}
    for scene_id, stratum in scenes.items():
        by_stratum.setdefault(stratum, []).append(scene_id)
    val: set[str] = set()
    for ids in by_stratum.values():
        ranked = sorted(ids, key=lambda s: (derive_seed(VAL_SPLIT_SALT, s), s))
        n_val = round(fraction * len(ranked))
        if len(ranked) >= 2:
            n_val = min(max(n_val, 1), len(ranked) - 1)
        val.update(ranked[:n_val])
    return val


# --- One log --------------------------------------------------------------------------------------
@dataclass
class LogResult:
    """What a worker sends back for one log."""

    task: LogTask
    record: LogRecord | None = None
    samples: Samples | None = None
    frames: PerceptionFrames | None = None
    error: LogError | None = None


def process_log(task: LogTask) -> LogResult:
    """Read one log and build its rows; a LogError is returned, not raised (the parent decides
    whether it is fatal)."""
    try:
        return _process(task)
    except LogError as err:
        return LogResult(task=task, error=err)


def _process(task: LogTask) -> LogResult:
    wanted = [*CHECK_TOPICS, topics.ODOM] + ([topics.DEPTH] if task.perception else [])
    contents = read_log(task.path, topics_wanted=wanted, sort_messages=False, digest=True)
    # The shared contract check (inspect and replay-eval apply the same); a damaged chunk
    # is no reason to refuse the log: the anchors near it are skipped below.
    scene_id, stratum = check_log(contents, allow_damaged=True)
    damaged_ns = np.array([(c.start_ns, c.end_ns) for c in contents.damaged],
                          dtype=np.int64).reshape(-1, 2)
    has_gt = topics.RANGES_GT in contents.channels
    observed = scan_stream(contents, topics.RANGES)
    labels = scan_stream(contents, topics.RANGES_GT) if has_gt else observed
    source = "geometry" if has_gt else "observed"
    samples = extract_samples(observed=observed, labels=labels, odom=odom_stream(contents),
                              label_source=source, tolerance_ns=task.tolerance_ns,
                              damaged_ns=damaged_ns)
    samples = samples.take(draw(len(samples), task.samples_per_log, seed=task.seed,
                                log=task.rel, table="samples"))
    frames: PerceptionFrames | None = None
    perception: TableCounts | None = None
    if task.perception:
        missing = [t for t in (topics.DEPTH, topics.RANGES11_GT, topics.RANGES_GT)
                   if t not in contents.channels]
        if missing:
            n_depth = len(contents.messages.get(topics.DEPTH, []))
            perception = TableCounts(candidates=n_depth,
                                     skipped={f"{missing[0]}:missing_topic": n_depth})
        else:
            # /frtools/ranges11_gt's type and rays were checked with the other scan topics.
            contents.require(topics.DEPTH, topics.BY_TOPIC[topics.DEPTH].typename)
            frames = extract_perception(contents, ranges90=labels, tolerance_ns=task.tolerance_ns,
                                        damaged_ns=damaged_ns)
            frames = frames.take(draw(len(frames), task.samples_per_log, seed=task.seed,
                                      log=task.rel, table="perception"))
            perception = TableCounts(candidates=frames.candidates, valid=frames.valid,
                                     written=len(frames), skipped=frames.skipped)
    record = LogRecord(
        path=task.rel, split=task.split, scene_id=scene_id, stratum=stratum,
        sha256=contents.sha256,
        size_bytes=task.path.stat().st_size, label_source=source, truncated=contents.truncated,
        truncation_reason=contents.truncation_reason,
        samples=TableCounts(candidates=samples.candidates, valid=samples.valid,
                            written=len(samples), skipped=samples.skipped),
        perception=perception, damaged_chunks=[c.describe() for c in contents.damaged],
    )
    return LogResult(task=task, record=record, samples=samples, frames=frames)


def _results(tasks: list[LogTask], spec: ExecutorSpec,
             on_done: Callable[[str, LogResult], None] | None) -> Iterator[LogResult]:
    """Results in task order; at most 2 x workers logs in flight, so memory stays bounded.
    A worker that dies is replaced and its log read again (frtools.executor)."""
    spec = replace(spec, workers=max(1, min(spec.workers, len(tasks))))  # one log: in-process
    return run_tasks(process_log, [(task.rel, task) for task in tasks], spec=spec,
                     on_done=on_done, window=2 * spec.workers)


# --- The build ------------------------------------------------------------------------------------
@dataclass
class _Split:
    samples: io.PartWriter
    perception: io.PartWriter | None
    scenes: set[str] = field(default_factory=set)


def _relative(path: Path, root: Path) -> str:
    """A log's name in the tables and the manifest: relative to the runs root, POSIX."""
    return Path(os.path.abspath(path)).relative_to(root).as_posix()


def _plan(options: BuildOptions) -> tuple[Path, list[LogTask], list[SkippedLog]]:
    """The runs root, the tasks in output order, and the logs left out before reading."""
    folders = [options.train] + ([options.val] if options.val is not None else [])
    root = Path(os.path.commonpath([os.path.abspath(f) for f in folders]))
    sources: list[tuple[str, Path]] = [("train", options.train)]
    if options.val is not None:
        sources.append(("val", options.val))
    found: list[tuple[str, Path]] = []
    skipped: list[SkippedLog] = []
    for split, folder in sources:
        logs = find_logs(folder)  # a partial next to its complete log is left out
        if not logs.logs:
            raise DatasetError(f"{folder}: no logs (*.mcap) found")
        found += [(split, p) for p in logs.logs]
        skipped += [SkippedLog(path=_relative(p, root), split=split, reason=SUPERSEDED)
                    for p in logs.superseded]
    check_shared_logs(options, found)
    if options.val_fraction is not None:
        scenes: dict[str, str] = {}
        scene_of: dict[Path, str] = {}
        kept: list[tuple[str, Path]] = []
        for split, path in found:
            try:
                scene_id, stratum = check_run_meta(path, peek_run_meta(path))
            except LogError as err:
                if not options.skip_bad:
                    raise
                skipped.append(SkippedLog(path=_relative(path, root), split=split,
                                          reason=str(err)))
                continue
            scenes.setdefault(scene_id, stratum)
            scene_of[path] = scene_id
            kept.append((split, path))
        val = assign_val_scenes(scenes, options.val_fraction)
        found = [("val" if scene_of[p] in val else "train", p) for _, p in kept]
    found.sort(key=lambda sp: (sp[0] != "train", sp[1]))
    tasks = [LogTask(path=p, rel=_relative(p, root), split=s,
                     samples_per_log=options.samples_per_log, perception=options.perception,
                     seed=options.seed, tolerance_ns=options.tolerance_ns) for s, p in found]
    return root, tasks, skipped


def _add(total: dict[str, int], more: dict[str, int]) -> None:
    for key, n in more.items():
        total[key] = total.get(key, 0) + n


def _absorb(result: LogResult, *, options: BuildOptions, splits: dict[str, _Split],
            manifest: Manifest, scene_split: dict[str, tuple[str, str]]) -> None:
    """Write one log's rows and count them into the manifest (or record why it was left out)."""
    task = result.task
    if result.error is not None:
        if not options.skip_bad:
            raise result.error
        manifest.skipped_logs.append(SkippedLog(path=task.rel, split=task.split,
                                                reason=str(result.error)))
        return
    assert result.record is not None
    assert result.samples is not None
    record, samples = result.record, result.samples
    other = scene_split.setdefault(record.scene_id, (task.split, task.rel))
    if other[0] != task.split:
        raise DatasetError(f"{task.path}: scene {record.scene_id} is also in "
                           f"{other[0]} ({other[1]}); splits must be scene-disjoint")
    split = splits[task.split]
    summary = manifest.splits[task.split]
    split.samples.write(io.samples_table(samples, log=record.path, scene_id=record.scene_id,
                                         stratum=record.stratum))
    if result.frames is not None and split.perception is not None:
        split.perception.write(io.perception_table(result.frames, log=record.path,
                                                   scene_id=record.scene_id,
                                                   stratum=record.stratum))
        summary.perception_frames += len(result.frames)
    counts = {"samples": len(samples), "encounter": int(samples.encounter.sum()),
              "trigger": int(samples.trigger.sum())}
    summary.labels.add(**counts)
    summary.strata.setdefault(record.stratum, LabelCounts()).add(**counts)
    summary.label_sources[record.label_source] = (
        summary.label_sources.get(record.label_source, 0) + len(samples))
    summary.logs += 1
    split.scenes.add(record.scene_id)
    manifest.logs.append(record)
    if record.truncated:
        manifest.truncated_logs.append(record.path)
    if record.damaged_chunks:
        manifest.damaged_logs.append(record.path)
    _add(manifest.skipped_anchors, record.samples.skipped)
    if record.perception is not None:
        _add(manifest.skipped_perception, record.perception.skipped)


def _write_all(options: BuildOptions, tmp: Path, root: Path, tasks: list[LogTask],
               manifest: Manifest, progress: ProgressFn | None) -> None:
    splits: dict[str, _Split] = {}
    for name in manifest.splits:
        perception = None
        if options.perception:
            perception = io.PartWriter(tmp / "perception" / name, schema=PERCEPTION,
                                       row_group_rows=io.PERCEPTION_ROW_GROUP,
                                       part_rows=io.PERCEPTION_PART_ROWS, relative_to=tmp)
        splits[name] = _Split(samples=io.PartWriter(tmp / name, schema=SAMPLES,
                                                    row_group_rows=io.SAMPLES_ROW_GROUP,
                                                    part_rows=io.SAMPLES_PART_ROWS,
                                                    relative_to=tmp),
                              perception=perception)
    for split in splits.values():
        split.samples.__enter__()
        if split.perception is not None:
            split.perception.__enter__()
    scene_split: dict[str, tuple[str, str]] = {}
    finished = 0

    def on_done(rel: str, _result: LogResult) -> None:
        # The bar follows finished logs; the rows are written in task order below.
        nonlocal finished
        finished += 1
        if progress is not None:
            progress(finished, len(tasks), rel)

    try:
        absorbed = 0
        for result in _results(tasks, options.executor_spec, on_done):
            _absorb(result, options=options, splits=splits, manifest=manifest,
                    scene_split=scene_split)
            del result  # before the next log is read: one log in memory, not two
            absorbed += 1
        if absorbed != len(tasks):  # run_tasks yields each task once; never write a short set
            raise DatasetError(f"{absorbed} of {len(tasks)} logs came back from the workers")
    finally:
        for split in splits.values():
            split.samples.close()
            if split.perception is not None:
                split.perception.close()
    for name, split in splits.items():
        summary = manifest.splits[name]
        summary.scenes = len(split.scenes)
        summary.parts = list(split.samples.parts)
        summary.perception_parts = [] if split.perception is None else list(split.perception.parts)
        summary.strata = dict(sorted(summary.strata.items()))
    manifest.skipped_anchors = dict(sorted(manifest.skipped_anchors.items()))
    manifest.skipped_perception = dict(sorted(manifest.skipped_perception.items()))
    check_filled(options, manifest)


def _check_replaceable(out: Path) -> None:
    """DatasetError unless `out` is absent, empty or a dataset (which a new build replaces)."""
    if out.exists() and not (out / MANIFEST_NAME).is_file() and any(out.iterdir()):
        raise DatasetError(f"{out}: exists and is not a dataset; not overwriting it")


def build_dataset(options: BuildOptions, *, progress: ProgressFn | None = None) -> Manifest:
    """Build the dataset folder `options.out` and return its manifest.

    Raises UsageError for bad options, LogError naming the file and topic for a bad log (unless
    `skip_bad`), DatasetError for splits that share a scene or an output that is not a dataset.
    """
    options.validate()
    out = options.out
    _check_replaceable(out)
    root, tasks, skipped = _plan(options)
    manifest = new_manifest(options=options.recorded(), runs_root=str(root))
    manifest.skipped_logs.extend(skipped)
    # Built in .<name>.building-<pid> beside `out`, renamed into place when complete; a failed
    # build leaves neither it nor the parent folders made for it.
    with staged_folder(out) as tmp:
        _write_all(options, tmp, root, tasks, manifest, progress)
        manifest.skipped_logs.sort(key=lambda s: (s.split != "train", s.path))
        # The manifest is written last: a folder without it is not a finished dataset.
        (tmp / MANIFEST_NAME).write_text(manifest.to_json())
        _check_replaceable(out)  # again: something may have appeared there meanwhile
    return manifest
