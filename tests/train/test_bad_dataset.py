"""`frtools train` (and the perception trainer's reader) on damaged or empty datasets, and
checkpoints that are not checkpoints: one line naming the file and the cause."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from frtools import constants as C
from frtools.cli import main
from frtools.dataset.samples import PerceptionFrames
from frtools.errors import DatasetError, ModelError
from frtools.models.checkpoint import FORMAT, read_checkpoint, save_checkpoint
from frtools.train.perception import read_perception_frames, write_perception_dataset
from frtools.train.synthetic import write_synthetic_dataset


def _train(dataset: Path, out: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(["train", str(dataset), "--out", str(out), "--epochs", "1", "--device", "cpu"])
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return code, err


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    return write_synthetic_dataset(tmp_path / "ds", n_train=16, n_val=8, seed=1)


@pytest.mark.parametrize(("cut", "words"), [
    (lambda b: b[: len(b) // 2], "damaged Parquet part (ArrowInvalid: Parquet magic bytes not "
                                 "found in footer."),
    (lambda b: b"", "empty file (0 bytes), not a Parquet part"),
    (lambda b: b[:4096] + bytes(x ^ 0x5A for x in b[4096:4104]) + b[4104:],
     "damaged Parquet part (OSError: could not verify page integrity, CRC checksum"),
], ids=["truncated", "zero_bytes", "flipped_page"])
def test_damaged_val_part_names_the_file(dataset: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str], cut, words) -> None:
    part = dataset / "val/part-00000.parquet"
    part.write_bytes(cut(part.read_bytes()))
    code, err = _train(dataset, tmp_path / "run", capsys)
    assert code == 1
    assert err.startswith(f"frtools: error: {part}: {words}")
    assert not (tmp_path / "run").exists()  # made only once the data has loaded


def test_manifest_without_splits_names_the_field(dataset: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    manifest = dataset / "dataset.json"
    manifest.write_text(json.dumps({"schema_version": C.SCHEMA_VERSION}))
    assert _train(dataset, tmp_path / "run", capsys) == (
        1, f"frtools: error: {manifest}: field 'splits' missing\n")


def test_empty_val_split_keeps_its_clear_error(dataset: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    # What a build without --val or --val-fraction writes: a val split with no parts.
    manifest = dataset / "dataset.json"
    data = json.loads(manifest.read_text())
    data["splits"]["val"].update(parts=[], samples=0)
    manifest.write_text(json.dumps(data))
    code, err = _train(dataset, tmp_path / "run", capsys)
    assert code == 1
    assert err.startswith(f"frtools: error: {dataset}/val: no samples; rebuild the dataset")


def test_out_that_is_a_file_is_a_usage_error(dataset: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "file").write_text("a file")
    assert _train(dataset, tmp_path / "file", capsys) == (
        2, f"frtools: error: --out {tmp_path}/file: {tmp_path}/file is a file, not a folder\n")


def test_dataset_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "file").write_text("a file")
    code, err = _train(tmp_path / "file", tmp_path / "run", capsys)
    assert code == 1
    assert err.startswith(f"frtools: error: {tmp_path}/file: a file, not a dataset folder")


def test_damaged_perception_part_names_the_file(tmp_path: Path) -> None:
    n = 4
    rng = np.random.default_rng(2)
    frames = PerceptionFrames(
        t_ns=np.arange(n, dtype=np.int64) * C.DT_NS,
        depth=rng.uniform(0.3, 5.0, (n, C.CAM_HEIGHT, C.CAM_WIDTH)).astype(np.float32),
        ranges11=rng.uniform(0.3, 5.0, (n, C.J11)).astype(np.float32),
        ranges90=rng.uniform(0.3, 5.0, (n, C.J)).astype(np.float32))
    root = write_perception_dataset(tmp_path / "ds", {"train": frames, "val": frames})
    assert len(read_perception_frames(root, "val")) == n
    part = root / "perception/val/part-00000.parquet"
    part.write_bytes(part.read_bytes()[:-100])
    with pytest.raises(DatasetError, match=f"^{part}: damaged Parquet part"):
        read_perception_frames(root, "val")


@pytest.mark.parametrize(("content", "words"), [
    (np.random.default_rng(0).bytes(500), "UnpicklingError: not a torch.save file, or a damaged "
                                          "one"),
    (b"", "EOFError: empty or cut-short file"),
], ids=["garbage", "empty"])
def test_checkpoint_that_is_not_one_is_one_line(tmp_path: Path, content: bytes,
                                                words: str) -> None:
    path = tmp_path / "best.pt"
    path.write_bytes(content)
    with pytest.raises(ModelError) as caught:
        read_checkpoint(path)
    assert str(caught.value) == f"{path}: not a readable checkpoint ({words})"


def test_checkpoint_holding_a_numpy_array_says_what_weights_only_refused(tmp_path: Path) -> None:
    # A valid torch.save file, not garbage: once reported as "not a torch.save file".
    path = save_checkpoint(tmp_path / "best.pt", {"format": FORMAT, "norm": np.zeros(3)})
    with pytest.raises(ModelError) as caught:
        read_checkpoint(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: not a readable checkpoint (UnpicklingError: Weights only "
                              "load failed (Unsupported global: GLOBAL numpy.")
    assert message.endswith("._reconstruct was not an allowed global by default))")
    assert "\n" not in message
    assert "\x1b" not in message


def test_cut_checkpoint_is_one_line(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "best.pt", {"format": FORMAT, "w": torch.zeros(1000)})
    path.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(ModelError) as caught:
        read_checkpoint(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: not a readable checkpoint (RuntimeError: ")
    assert "\n" not in message
