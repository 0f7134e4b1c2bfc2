"""Bad input: faulty values and timestamps skip exactly the affected anchors, counted by reason;
truncated logs are read and reported; broken logs fail naming file and topic (or are skipped)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from frtools import constants as C
from frtools.dataset.io import read_manifest, read_split
from frtools.errors import DatasetError, LogError

Kit = type  # the `kit` fixture (tests/dataset/conftest.py)
N = 60
CLEAN_VALID = N - (C.HISTORY - 1) - C.K
EDGE = {"/frtools/ranges:before_log_start": C.HISTORY - 1, "/frtools/ranges_gt:after_log_end": C.K}


def _one_log(kit: Kit, logs: Path, out: Path, **log: object) -> tuple[object, np.ndarray]:
    log.setdefault("obs", kit.uniform(N, 3.0))
    log.setdefault("gt", kit.uniform(N, 3.0))
    kit.write_log(logs / "s__x.mcap", **log)
    manifest = kit.build(out, logs)
    record = manifest.logs[0].samples
    assert record.valid + sum(record.skipped.values()) == record.candidates
    assert record.written == record.valid
    t = read_split(out, "train").column("t_ns").to_numpy()
    assert len(t) == record.valid
    return record, t // C.DT_NS


def _without_edges(skipped: dict[str, int]) -> dict[str, int]:
    return {k: v for k, v in skipped.items() if k not in EDGE or v != EDGE[k]}


@pytest.mark.parametrize(("value", "reason"), [
    (np.nan, "nonfinite_value"), (np.inf, "nonfinite_value"), (-0.5, "negative_value"),
    (7.0, "out_of_range_value"), (0.0, "out_of_range_value"),
])
def test_bad_observed_value_skips_the_five_anchors_whose_history_holds_it(
        kit: Kit, logs_dir: Path, tmp_path: Path, value: float, reason: str) -> None:
    obs = kit.uniform(N, 3.0)
    obs[30, 17] = value
    record, frames = _one_log(kit, logs_dir, tmp_path / "ds", obs=obs)
    assert _without_edges(record.skipped) == {f"/frtools/ranges:{reason}": C.HISTORY}
    assert not np.isin(frames, np.arange(30, 35)).any()
    assert record.valid == CLEAN_VALID - C.HISTORY


def test_bad_label_value_skips_the_ten_anchors_whose_future_holds_it(
        kit: Kit, logs_dir: Path, tmp_path: Path) -> None:
    gt = kit.uniform(N, 3.0)
    gt[30, 0] = np.nan
    record, frames = _one_log(kit, logs_dir, tmp_path / "ds", gt=gt)
    assert _without_edges(record.skipped) == {"/frtools/ranges_gt:nonfinite_value": C.K}
    assert not np.isin(frames, np.arange(20, 30)).any()


def test_bad_odometry_skips_the_anchor_it_belongs_to(kit: Kit, logs_dir: Path,
                                                     tmp_path: Path) -> None:
    odom_t = kit.odom_times(N * C.DT_NS + 11 * C.DT_NS)
    odom = np.zeros((len(odom_t), 6))
    odom[odom_t == 30 * C.DT_NS, 3] = np.nan  # vx at frame 30's time
    record, frames = _one_log(kit, logs_dir, tmp_path / "ds", odom=odom, odom_t=odom_t)
    assert _without_edges(record.skipped) == {"/odom:nonfinite_value": 1}
    assert 30 not in frames


def test_timestamp_going_backwards_skips_anchors_that_use_it(kit: Kit, logs_dir: Path,
                                                             tmp_path: Path) -> None:
    t = kit.frame_times(N)
    t[[30, 31]] = t[[31, 30]]  # frame 31 written before frame 30
    record, frames = _one_log(kit, logs_dir, tmp_path / "ds", obs_t=t)
    assert _without_edges(record.skipped) == {"/frtools/ranges:nonmonotonic_timestamp": 5}
    assert not np.isin(frames, np.arange(30, 35)).any()


def test_duplicated_timestamp_skips_anchors_that_use_it(kit: Kit, logs_dir: Path,
                                                        tmp_path: Path) -> None:
    t = np.insert(kit.frame_times(N), 30, 30 * C.DT_NS)
    record, frames = _one_log(kit, logs_dir, tmp_path / "ds", obs=kit.uniform(N + 1, 3.0),
                              obs_t=t)
    # Both messages at frame 30, and the anchors 31..34 whose history reaches back to it.
    assert record.candidates == N + 1
    assert _without_edges(record.skipped) == {"/frtools/ranges:duplicate_timestamp": 6}
    assert not np.isin(frames, np.arange(30, 35)).any()


def test_time_gaps_skip_anchors_with_incomplete_history_or_future(kit: Kit, logs_dir: Path,
                                                                  tmp_path: Path) -> None:
    keep = ~np.isin(np.arange(N), [20, 21, 22])
    gt_keep = ~np.isin(np.arange(N), [40])
    record, frames = _one_log(kit, logs_dir, tmp_path / "ds", obs=kit.uniform(N, 3.0)[keep],
                              obs_t=kit.frame_times(N)[keep], gt=kit.uniform(N, 3.0)[gt_keep],
                              gt_t=kit.frame_times(N)[gt_keep])
    assert record.candidates == N - 3
    # History gap: anchors 23..26 reach back into frames 20..22. Label gap: anchors 30..39.
    assert _without_edges(record.skipped) == {"/frtools/ranges:time_gap": 4,
                                              "/frtools/ranges_gt:time_gap": 10}
    assert not np.isin(frames, [*range(23, 27), *range(30, 40)]).any()


def test_jitter_within_tolerance_is_matched_and_beyond_is_a_gap(kit: Kit, logs_dir: Path,
                                                                tmp_path: Path) -> None:
    t = kit.frame_times(N)
    t[25] += 9_000_000  # 9 ms late: still frame 25
    t[45] += 12_000_000  # 12 ms late: frame 45 is missing
    record, _ = _one_log(kit, logs_dir, tmp_path / "ds", obs_t=t)
    # Anchor 45 itself moves to t45 + 12 ms and its history misses every frame time.
    assert _without_edges(record.skipped) == {"/frtools/ranges:time_gap": 5}


def test_truncated_log_is_read_to_its_last_complete_chunk(kit: Kit, logs_dir: Path,
                                                          tmp_path: Path) -> None:
    n = 120  # 6 s: six one-second chunks
    path = kit.write_log(logs_dir / "cut__x.mcap", obs=kit.uniform(n, 3.0),
                         gt=kit.uniform(n, 3.0))
    data = path.read_bytes()
    partial = path.with_name(path.name + ".partial")  # what a killed recorder leaves
    partial.write_bytes(data[: int(len(data) * 0.6)])
    path.unlink()
    manifest = kit.build(tmp_path / "ds", logs_dir)
    assert manifest.truncated_logs == ["cut__x.mcap.partial"]
    record = manifest.logs[0]
    assert record.truncated
    assert record.truncation_reason
    assert 0 < record.samples.valid < n - 14
    on_disk = read_manifest(tmp_path / "ds")
    assert on_disk["truncated_logs"] == ["cut__x.mcap.partial"]


def test_missing_required_topic_names_file_and_topic(kit: Kit, logs_dir: Path,
                                                     tmp_path: Path) -> None:
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(N, 3.0), gt=kit.uniform(N, 3.0))
    bad = kit.write_log(logs_dir / "b__x.mcap", obs=kit.uniform(N, 3.0), skip_topics=("/odom",))
    with pytest.raises(LogError, match=f"{bad}: missing required topic /odom"):
        kit.build(tmp_path / "ds", logs_dir)
    assert not (tmp_path / "ds").exists()
    manifest = kit.build(tmp_path / "ds", logs_dir, skip_bad=True)
    assert [(s.path, s.reason) for s in manifest.skipped_logs] == [
        ("b__x.mcap", f"{bad}: missing required topic /odom (nav_msgs/msg/Odometry)")]
    assert [r.path for r in manifest.logs] == ["a__x.mcap"]


def test_wrong_message_type_names_file_and_topic(kit: Kit, logs_dir: Path,
                                                 tmp_path: Path) -> None:
    bad = kit.write_log(logs_dir / "b__x.mcap", obs=kit.uniform(N, 3.0),
                        wrong_type="/frtools/ranges")
    with pytest.raises(LogError, match=f"{bad}: topic /frtools/ranges has type "
                                       "geometry_msgs/msg/TwistStamped, expected "
                                       "sensor_msgs/msg/LaserScan"):
        kit.build(tmp_path / "ds", logs_dir)


def test_unknown_schema_version_is_refused(kit: Kit, logs_dir: Path, tmp_path: Path) -> None:
    bad = kit.write_log(logs_dir / "b__x.mcap", obs=kit.uniform(N, 3.0),
                        meta={"schema_version": 99})
    with pytest.raises(LogError, match=f"{bad}: frtools.run.schema_version 99 is unknown"):
        kit.build(tmp_path / "ds", logs_dir)
    with pytest.raises(LogError, match="schema_version 99"):
        kit.build(tmp_path / "ds", logs_dir, val_fraction=0.5)
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(N, 3.0))
    manifest = kit.build(tmp_path / "ds", logs_dir, skip_bad=True)
    assert len(manifest.skipped_logs) == 1
    assert "schema_version 99" in manifest.skipped_logs[0].reason


def test_dataset_of_another_schema_version_is_refused(kit: Kit, logs_dir: Path,
                                                      tmp_path: Path) -> None:
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(N, 3.0))
    kit.build(tmp_path / "ds", logs_dir)
    manifest_path = tmp_path / "ds" / "dataset.json"
    manifest_path.write_text(manifest_path.read_text().replace(
        f'"schema_version": {C.SCHEMA_VERSION}', '"schema_version": 99'))
    with pytest.raises(DatasetError, match=f"{manifest_path}: schema_version 99"):
        read_split(tmp_path / "ds", "train")
    with pytest.raises(DatasetError, match=r"dataset\.json: missing; not a finished dataset"):
        read_manifest(logs_dir)


def test_partial_file_next_to_its_complete_log_is_left_out(kit: Kit, logs_dir: Path,
                                                           tmp_path: Path) -> None:
    path = kit.write_log(logs_dir / "s__x.mcap", obs=kit.uniform(N, 3.0))
    (logs_dir / "s__x.mcap.partial").write_bytes(path.read_bytes()[:4000])
    manifest = kit.build(tmp_path / "ds", logs_dir)
    assert [r.path for r in manifest.logs] == ["s__x.mcap"]
    assert [(s.path, s.reason) for s in manifest.skipped_logs] == [
        ("s__x.mcap.partial", "superseded by the complete log of the same name")]
    assert manifest.truncated_logs == []
