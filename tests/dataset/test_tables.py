"""The tables as other tools read them, determinism, splits, and the perception table."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import duckdb
import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from frtools import constants as C
from frtools.dataset import io
from frtools.dataset.io import read_manifest, read_perception, read_split
from frtools.dataset.schema import PERCEPTION, SAMPLES, as_numpy
from frtools.errors import DatasetError

Kit = type  # the `kit` fixture (tests/dataset/conftest.py)


def _pool(kit: Kit, folder: Path, *, scenes: int = 4, frames: int = 40) -> None:
    rng = np.random.default_rng(0)
    for i in range(scenes):
        stratum = ("static", "dynamic", "high_dynamic")[i % 3]
        field = rng.uniform(0.4, 6.0, size=(frames, C.J)).astype(np.float32)
        kit.write_log(folder / f"demo-{i:04d}__goal_seek.mcap", obs=field, gt=field[::-1],
                      meta={"stratum": stratum})


def test_pyarrow_and_polars_read_the_contract_types(kit: Kit, logs_dir: Path,
                                                    tmp_path: Path) -> None:
    _pool(kit, logs_dir)
    kit.build(tmp_path / "ds", logs_dir)
    table = read_split(tmp_path / "ds", "train")
    assert table.schema.equals(SAMPLES, check_metadata=True)
    part = tmp_path / "ds" / read_manifest(tmp_path / "ds")["splits"]["train"]["parts"][0]
    assert pq.read_schema(part).equals(SAMPLES)
    frame = pl.read_parquet(part)
    assert dict(frame.schema) == {
        "log": pl.String, "scene_id": pl.String, "stratum": pl.String, "t_ns": pl.Int64,
        "history": pl.Array(pl.Float32, C.HISTORY * C.J),
        "context": pl.Array(pl.Float32, C.CONTEXT_DIM),
        "future": pl.Array(pl.Float32, C.K * C.J), "encounter": pl.Boolean,
        "trigger": pl.Boolean, "label_source": pl.String, "pose": pl.Array(pl.Float32, 3),
    }
    assert frame.height == table.num_rows == 4 * (40 - 14)
    assert frame["log"].unique().sort().to_list() == [
        f"demo-{i:04d}__goal_seek.mcap" for i in range(4)]


def test_history_and_future_load_into_numpy_without_copying(kit: Kit, logs_dir: Path,
                                                            tmp_path: Path) -> None:
    _pool(kit, logs_dir)
    kit.build(tmp_path / "ds", logs_dir)
    table = read_split(tmp_path / "ds", "train")
    n = table.num_rows
    for name, shape in (("history", (n, C.HISTORY, C.J)), ("future", (n, C.K, C.J))):
        chunk = table.column(name).chunk(0)
        arr = as_numpy(table, name)
        assert arr.shape == shape
        assert arr.dtype == np.float32
        assert table.column(name).num_chunks == 1
        assert arr.ctypes.data == chunk.values.buffers()[1].address  # the Arrow buffer itself
        assert np.shares_memory(arr, as_numpy(table, name))
    # The same values as the rows read through pyarrow's own conversion.
    first = np.asarray(table.column("future")[0].as_py(), np.float32).reshape(C.K, C.J)
    np.testing.assert_array_equal(as_numpy(table, "future")[0], first)


def test_duckdb_queries_the_parquet(kit: Kit, logs_dir: Path, tmp_path: Path) -> None:
    _pool(kit, logs_dir)
    manifest = kit.build(tmp_path / "ds", logs_dir)
    glob = str(tmp_path / "ds" / "train" / "*.parquet")
    rows, enc, strata = duckdb.sql(
        f"select count(*), sum(encounter::int), count(distinct stratum) "
        f"from read_parquet('{glob}')").fetchall()[0]
    labels = manifest.splits["train"].labels
    assert (rows, enc, strata) == (labels.samples, labels.encounter, 3)
    first_future = duckdb.sql(f"select future[1] from read_parquet('{glob}') "
                              "order by log, t_ns limit 1").fetchall()[0][0]
    table = read_split(tmp_path / "ds", "train")
    assert first_future == pytest.approx(float(as_numpy(table, "future")[0, 0, 0]))


def test_rebuild_is_byte_identical_whatever_the_worker_count(kit: Kit, logs_dir: Path,
                                                             tmp_path: Path) -> None:
    _pool(kit, logs_dir, scenes=5, frames=400)  # train: 3 x 386 rows, two row groups
    one = kit.build(tmp_path / "one", logs_dir, val_fraction=0.4, perception=False)
    two = kit.build(tmp_path / "two", logs_dir, val_fraction=0.4, workers=2)
    files = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one").rglob("*.parquet"))
    assert files == sorted(p.relative_to(tmp_path / "two")
                           for p in (tmp_path / "two").rglob("*.parquet"))
    for rel in files:
        assert (tmp_path / "one" / rel).read_bytes() == (tmp_path / "two" / rel).read_bytes()
    meta = pq.read_metadata(tmp_path / "one" / "train" / "part-00000.parquet")
    sizes = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
    assert sizes[:-1] == [io.SAMPLES_ROW_GROUP] * (len(sizes) - 1)
    assert len(sizes) >= 2
    a, b = json.loads(one.to_json()), json.loads(two.to_json())
    a["options"].pop("out"), b["options"].pop("out")
    assert a == b
    assert not [p for p in tmp_path.iterdir() if ".building-" in p.name]


def test_val_fraction_splits_scenes_stratified_and_stably(kit: Kit, logs_dir: Path,
                                                          tmp_path: Path) -> None:
    _pool(kit, logs_dir, scenes=9, frames=20)  # 3 scenes per stratum
    manifest = kit.build(tmp_path / "ds", logs_dir, val_fraction=0.34)
    val = manifest.splits["val"]
    assert val.logs == 3
    assert val.scenes == 3
    assert sorted(val.strata) == ["dynamic", "high_dynamic", "static"]
    train_scenes = set(read_split(tmp_path / "ds", "train").column("scene_id").to_pylist())
    val_scenes = set(read_split(tmp_path / "ds", "val").column("scene_id").to_pylist())
    assert len(train_scenes) == 6
    assert not train_scenes & val_scenes
    again = kit.build(tmp_path / "again", logs_dir, val_fraction=0.34, seed=5)
    assert {r.scene_id for r in again.logs if r.split == "val"} == val_scenes


def test_train_and_val_folders_must_not_share_a_scene(kit: Kit, tmp_path: Path) -> None:
    field = kit.uniform(20, 3.0)
    kit.write_log(tmp_path / "runs/train/s1__a.mcap", obs=field)
    kit.write_log(tmp_path / "runs/val/s1__b.mcap", obs=field)
    with pytest.raises(DatasetError, match="scene s1 is also in train"):
        kit.build(tmp_path / "ds", tmp_path / "runs/train", val=tmp_path / "runs/val")
    kit.write_log(tmp_path / "runs/val/s1__b.mcap", obs=field, meta={"scene_id": "s2"})
    manifest = kit.build(tmp_path / "ds", tmp_path / "runs/train", val=tmp_path / "runs/val")
    assert [(r.path, r.split) for r in manifest.logs] == [("train/s1__a.mcap", "train"),
                                                         ("val/s1__b.mcap", "val")]
    digest = hashlib.sha256((tmp_path / "runs/train/s1__a.mcap").read_bytes()).hexdigest()
    assert manifest.logs[0].sha256 == digest
    assert manifest.logs[0].size_bytes == (tmp_path / "runs/train/s1__a.mcap").stat().st_size


def test_perception_table_pairs_depth_with_its_geometry(kit: Kit, logs_dir: Path,
                                                        tmp_path: Path) -> None:
    n = 12
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.2, 5.0, size=(n, C.CAM_HEIGHT, C.CAM_WIDTH))
    gt = rng.uniform(0.5, 6.0, size=(n, C.J)).astype(np.float32)
    gt11 = rng.uniform(0.5, 6.0, size=(n, C.J11)).astype(np.float32)
    kit.write_log(logs_dir / "p__x.mcap", obs=gt, gt=gt, gt11=gt11, depth=depth)
    kit.write_log(logs_dir / "q__robot.mcap", obs=gt, meta={"stratum": "robot"})
    manifest = kit.build(tmp_path / "ds", logs_dir, perception=True)
    table = read_perception(tmp_path / "ds", "train")
    assert table.schema.equals(PERCEPTION)
    assert table.num_rows == n == manifest.splits["train"].perception_frames
    np.testing.assert_allclose(as_numpy(table, "depth"), depth, atol=5e-4 + 1e-6)  # 16UC1 mm
    np.testing.assert_array_equal(as_numpy(table, "ranges11"), gt11)
    np.testing.assert_array_equal(as_numpy(table, "ranges90"), gt)
    robot = next(r for r in manifest.logs if r.path == "q__robot.mcap")
    assert robot.perception is not None
    assert robot.perception.written == 0
    assert pl.read_parquet(tmp_path / "ds" / "perception/train/part-00000.parquet").schema[
        "depth"] == pl.Array(pl.Float32, C.CAM_HEIGHT * C.CAM_WIDTH)
    part = tmp_path / "ds" / "perception/train/part-00000.parquet"
    assert "BYTE_STREAM_SPLIT" in pq.read_metadata(part).row_group(0).column(4).encodings
    first = duckdb.sql(f"select depth[1], ranges11[11] from read_parquet('{part}') "
                       "order by t_ns limit 1").fetchall()[0]
    assert first == pytest.approx((float(as_numpy(table, "depth")[0, 0, 0]), float(gt11[0, -1])))
    drawn = kit.build(tmp_path / "drawn", logs_dir, perception=True, samples_per_log=5)
    assert drawn.splits["train"].perception_frames == 5
    t = read_perception(tmp_path / "drawn", "train").column("t_ns").to_numpy()
    assert len(set(t.tolist())) == 5
    assert set(t.tolist()) <= set(table.column("t_ns").to_pylist())


def test_failed_build_leaves_no_dataset(kit: Kit, logs_dir: Path, tmp_path: Path) -> None:
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(30, 3.0))
    kit.write_log(logs_dir / "b__x.mcap", obs=kit.uniform(30, 3.0), skip_topics=("/odom",))
    with pytest.raises(Exception, match="missing required topic /odom"):
        kit.build(tmp_path / "ds", logs_dir)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]
    # An old dataset under the name survives a failed rebuild untouched.
    (logs_dir / "b__x.mcap").unlink()
    kit.build(tmp_path / "ds", logs_dir)
    before = (tmp_path / "ds" / "dataset.json").read_text()
    kit.write_log(logs_dir / "c__x.mcap", obs=kit.uniform(30, 3.0), skip_topics=("/odom",))
    with pytest.raises(Exception, match="missing required topic /odom"):
        kit.build(tmp_path / "ds", logs_dir, seed=3)
    assert (tmp_path / "ds" / "dataset.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "runs"]


def test_output_that_is_not_a_dataset_is_not_overwritten(kit: Kit, logs_dir: Path,
                                                         tmp_path: Path) -> None:
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(30, 3.0))
    with pytest.raises(DatasetError, match="exists and is not a dataset"):
        kit.build(logs_dir, logs_dir)
    assert (logs_dir / "a__x.mcap").is_file()


def test_read_split_names_a_missing_part(kit: Kit, logs_dir: Path, tmp_path: Path) -> None:
    kit.write_log(logs_dir / "a__x.mcap", obs=kit.uniform(30, 3.0))
    kit.build(tmp_path / "ds", logs_dir)
    part = tmp_path / "ds" / "train" / "part-00000.parquet"
    part.unlink()
    with pytest.raises(DatasetError, match=f"{part}: missing part of the dataset"):
        read_split(tmp_path / "ds", "train")
    assert read_split(tmp_path / "ds", "val").num_rows == 0
    assert isinstance(read_split(tmp_path / "ds", "val", columns=["t_ns"]), pa.Table)
