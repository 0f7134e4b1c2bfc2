"""Perception frames for training: reading the perception table of a dataset, and writing a
dataset of only perception tables (for tests and benchmarks).

The table is `perception/{train,val}/part-*.parquet` (PERCEPTION schema; docs/format.md 5.3).
"""

from __future__ import annotations

from pathlib import Path

from frtools.dataset import io, schema
from frtools.dataset.manifest import MANIFEST_NAME, new_manifest
from frtools.dataset.samples import PerceptionFrames
from frtools.errors import DatasetError

COLUMNS = ["t_ns", "depth", "ranges11", "ranges90"]


def read_perception_frames(dataset_dir: Path, split: str) -> PerceptionFrames:
    """All frames of one perception split ('train' or 'val') of a dataset folder, through the
    dataset's reader (frtools/dataset/io.py): depth (N, 90, 160) float32 metres, 0 = no return;
    ranges11 (N, 11), ranges90 (N, 90) metres. DatasetError naming the folder if it has none.

    The arrays are read-only views of the Arrow buffers (no copy of a large split).
    """
    table = io.read_perception(dataset_dir, split, columns=COLUMNS)
    if table.num_rows == 0:
        raise DatasetError(f"{dataset_dir}: no perception frames in split {split!r} "
                           "(build the dataset with `frtools build-dataset --perception`)")
    return PerceptionFrames(
        t_ns=table.column("t_ns").to_numpy(),
        depth=schema.as_numpy(table, "depth"),
        ranges11=schema.as_numpy(table, "ranges11"),
        ranges90=schema.as_numpy(table, "ranges90"),
    )


def write_perception_dataset(root: Path, splits: dict[str, PerceptionFrames], *,
                             scene_id: str = "synthetic", stratum: str = "static") -> Path:
    """A dataset folder holding only perception tables (and its dataset.json), written with the
    dataset's own writers; for tests and benchmarks, where frames come from elsewhere than
    recorded logs. `splits` maps 'train' / 'val' to frames."""
    root = Path(root)
    manifest = new_manifest(options={"perception": True, "source": "write_perception_dataset"},
                            runs_root="")
    for split, frames in splits.items():
        with io.PartWriter(root / "perception" / split, schema=schema.PERCEPTION,
                           row_group_rows=io.PERCEPTION_ROW_GROUP,
                           part_rows=io.PERCEPTION_PART_ROWS, relative_to=root) as writer:
            writer.write(io.perception_table(frames, log="", scene_id=f"{scene_id}-{split}",
                                             stratum=stratum))
        manifest.splits[split].perception_parts = writer.parts
        manifest.splits[split].perception_frames = writer.rows
    (root / MANIFEST_NAME).write_text(manifest.to_json())
    return root


__all__ = ["COLUMNS", "read_perception_frames", "write_perception_dataset"]
