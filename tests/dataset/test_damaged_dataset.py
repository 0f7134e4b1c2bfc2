"""A built dataset whose files were damaged afterwards: every reader (read_split, inspect) names
the part file or dataset.json and what is wrong with it, on one line, never a foreign traceback
and never a silently different table."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from frtools import constants as C
from frtools.cli import main
from frtools.dataset.io import load_manifest, read_manifest, read_split
from frtools.errors import DatasetError

Kit = type  # the `kit` fixture (tests/dataset/conftest.py)
PART = "train/part-00000.parquet"


@pytest.fixture
def dataset(kit: Kit, logs_dir: Path, tmp_path: Path) -> Path:
    """A one-log dataset built by the project's builder; random ranges, so that the data pages
    are large enough to damage in the middle."""
    rng = np.random.default_rng(4)
    obs = rng.uniform(0.5, 6.0, (60, C.J)).astype(np.float32)
    kit.write_log(logs_dir / "s__x.mcap", obs=obs, gt=obs)
    kit.build(tmp_path / "ds", logs_dir)
    return tmp_path / "ds"


def _garbage(data: bytes) -> bytes:
    return np.random.default_rng(0).bytes(len(data))


def _half(data: bytes) -> bytes:
    return data[: len(data) // 2]


def _zero(data: bytes) -> bytes:
    return b""


def _flip_middle(data: bytes) -> bytes:
    # Inside a data page: only the page's CRC tells that its values changed.
    mid = len(data) // 2
    return data[:mid] + bytes(b ^ 0xFF for b in data[mid:mid + 8]) + data[mid + 8:]


DAMAGES: list[tuple[Callable[[bytes], bytes], str]] = [
    (_garbage, "damaged Parquet part (ArrowInvalid: Parquet magic bytes not found"),
    (_half, "damaged Parquet part (ArrowInvalid: Parquet magic bytes not found"),
    (_zero, "empty file (0 bytes), not a Parquet part"),
    (_flip_middle, "damaged Parquet part (OSError: could not verify page integrity, CRC checksum"),
]


@pytest.mark.parametrize(("damage", "words"), DAMAGES,
                         ids=["garbage", "truncated", "zero_bytes", "flipped_page"])
def test_damaged_part_names_the_file_for_every_reader(
        dataset: Path, capsys: pytest.CaptureFixture[str],
        damage: Callable[[bytes], bytes], words: str) -> None:
    part = dataset / PART
    assert read_split(dataset, "train").num_rows == 60 - (C.HISTORY - 1) - C.K
    part.write_bytes(damage(part.read_bytes()))
    with pytest.raises(DatasetError) as caught:
        read_split(dataset, "train")
    message = str(caught.value)
    assert message.startswith(f"{part}: {words}")
    assert message.endswith("rebuild the dataset")
    assert "\n" not in message
    assert main(["inspect", str(dataset)]) == 1
    assert capsys.readouterr().err == f"frtools: error: {message}\n"


def _rewrite(part: Path, change: Callable[[pa.Table], pa.Table]) -> None:
    """Rewrite a part with a changed table, keeping its schema metadata (version tag)."""
    table = pq.read_table(part)
    pq.write_table(change(table).replace_schema_metadata(table.schema.metadata), part)


def _short_history(table: pa.Table) -> pa.Table:
    n = table.num_rows
    flat = np.zeros(n * (C.HISTORY * C.J - 1), np.float32)
    short = pa.FixedSizeListArray.from_arrays(pa.array(flat), C.HISTORY * C.J - 1)
    return table.set_column(table.schema.get_field_index("history"), "history", short)


def _null_history(table: pa.Table) -> pa.Table:
    column = table.column("history").combine_chunks()
    mask = np.zeros(table.num_rows, bool)
    mask[3] = True
    nulled = pa.FixedSizeListArray.from_arrays(column.flatten(), C.HISTORY * C.J,
                                               mask=pa.array(mask))
    return table.set_column(table.schema.get_field_index("history"), "history", nulled)


@pytest.mark.parametrize(("change", "words"), [
    (lambda t: t.drop_columns(["future"]), "column 'future' missing (not a samples table)"),
    (_short_history, "column 'history' holds lists of 449 values, expected 450"),
    (lambda t: t.set_column(t.schema.get_field_index("t_ns"), "t_ns",
                            t.column("t_ns").cast(pa.float64())),
     "column 't_ns' has type double, expected int64"),
    (_null_history, "column 'history' holds 1 null value(s)"),
    (lambda t: t.replace_schema_metadata({}), "table schema_version missing, this frtools "
                                              f"reads {C.SCHEMA_VERSION}"),
], ids=["missing_column", "wrong_list_size", "wrong_type", "null_row", "no_version"])
def test_part_off_the_contract_names_file_and_column(
        dataset: Path, capsys: pytest.CaptureFixture[str],
        change: Callable[[pa.Table], pa.Table], words: str) -> None:
    part = dataset / PART
    if words.startswith("table schema_version"):
        table = pq.read_table(part)
        pq.write_table(change(table), part)
    else:
        _rewrite(part, change)
    with pytest.raises(DatasetError) as caught:
        read_split(dataset, "train")
    assert str(caught.value) == f"{part}: {words}"
    assert main(["inspect", str(dataset)]) == 1
    assert capsys.readouterr().err == f"frtools: error: {part}: {words}\n"


def _edit(data: dict, path: str, value: object) -> None:
    """Set (or with value ... delete) the dotted `path` of a JSON object."""
    *head, last = path.split(".")
    for key in head:
        data = data[key]
    if value is ...:
        del data[last]
    else:
        data[last] = value


@pytest.mark.parametrize(("path", "value", "words"), [
    ("splits", ..., "field 'splits' missing"),
    ("splits", [], "field 'splits' is a list, expected an object"),
    ("splits.val", ..., "field 'splits.val' missing"),
    ("splits.train.parts", "train/part-00000.parquet", "field 'splits.train.parts' is not a "
                                                       "list"),
    ("splits.train.parts", ["../elsewhere.parquet"], "field 'splits.train.parts[0]' = "
     "'../elsewhere.parquet' is not a relative path inside the dataset folder"),
    ("splits.val.perception_parts", ..., "field 'splits.val.perception_parts' missing"),
    ("schema_version", ..., "field 'schema_version' missing"),
    ("schema_version", "1", f"schema_version '1', this frtools reads {C.SCHEMA_VERSION}"),
    ("schema_version", 7, f"schema_version 7, this frtools reads {C.SCHEMA_VERSION}"),
])
def test_bad_manifest_field_is_named_by_every_reader(
        dataset: Path, capsys: pytest.CaptureFixture[str], path: str, value: object,
        words: str) -> None:
    manifest = dataset / "dataset.json"
    data = json.loads(manifest.read_text())
    _edit(data, path, value)
    manifest.write_text(json.dumps(data))
    with pytest.raises(DatasetError) as caught:
        read_split(dataset, "train")
    assert str(caught.value) == f"{manifest}: {words}"
    assert main(["inspect", str(dataset)]) == 1
    assert capsys.readouterr().err == f"frtools: error: {manifest}: {words}\n"


@pytest.mark.parametrize(("path", "value", "words"), [
    ("logs", ..., "field 'logs' missing"),
    ("splits.train.labels.samples", "many", "field 'splits.train.labels.samples' is str "
                                            "'many', expected an integer"),
    ("splits.train.labels.encounter_rate", None, "field 'splits.train.labels.encounter_rate' "
                                                 "is NoneType None, expected a number"),
    ("skipped_anchors", [1], "field 'skipped_anchors' is list [1], expected an object"),
    ("truncated_logs", [3], "field 'truncated_logs[0]' is int 3, expected a string"),
])
def test_inspect_checks_the_whole_manifest(dataset: Path, capsys: pytest.CaptureFixture[str],
                                           path: str, value: object, words: str) -> None:
    manifest = dataset / "dataset.json"
    assert load_manifest(dataset).splits["train"].logs == 1
    data = json.loads(manifest.read_text())
    _edit(data, path, value)
    manifest.write_text(json.dumps(data))
    read_manifest(dataset)  # what the table readers need is still there
    assert main(["inspect", str(dataset)]) == 1
    assert capsys.readouterr().err == f"frtools: error: {manifest}: {words}\n"


@pytest.mark.parametrize(("text", "words"), [
    ('{"schema_version": 1, "splits": ', "not valid JSON (Expecting value: line 1 column 33"),
    ("[1, 2]", "not a manifest (a JSON list, expected an object)"),
])
def test_manifest_that_is_not_a_json_object(dataset: Path, capsys: pytest.CaptureFixture[str],
                                            text: str, words: str) -> None:
    manifest = dataset / "dataset.json"
    manifest.write_text(text)
    assert main(["inspect", str(dataset)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"frtools: error: {manifest}: {words}")
    assert err.count("\n") == 1


def test_dataset_path_that_is_a_file(tmp_path: Path) -> None:
    file = tmp_path / "ds"
    file.write_text("not a folder")
    with pytest.raises(DatasetError, match=f"^{file}: a file, not a dataset folder"):
        read_split(file, "train")


def test_a_manifest_from_before_damage_was_recorded_still_reads(
        dataset: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """dataset.json of the same schema version, written before `damaged_logs` and
    `damaged_chunks` existed: those fields take their defaults (nothing was damaged)."""
    manifest = dataset / "dataset.json"
    data = json.loads(manifest.read_text())
    del data["damaged_logs"]
    for record in data["logs"]:
        del record["damaged_chunks"]
    manifest.write_text(json.dumps(data))
    loaded = load_manifest(dataset)
    assert loaded.damaged_logs == []
    assert [(r.path, r.damaged_chunks) for r in loaded.logs] == [("s__x.mcap", [])]
    assert loaded.splits["train"].labels.samples == len(read_split(dataset, "train")) > 0
    assert main(["inspect", str(dataset)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert "damaged log" not in out
