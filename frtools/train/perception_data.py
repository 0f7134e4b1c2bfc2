"""Perception frames for training: reading the perception table and label-consistent augmentation.

The table is DESIGN.md section 5's `perception/{train,val}/part-*.parquet` (PERCEPTION schema).
Augmentations run batched in torch on the training device, drawn from one seeded generator, and
each keeps the depth image and its range targets consistent:

- left-right flip: the image mirrored about the optical axis and both ray orders reversed. Exact
  because the bearings are symmetric (BEARINGS_DEG[j] = -BEARINGS_DEG[J-1-j]) and the principal
  point sits at the image centre (cx = (W-1)/2).
- blur: a Gaussian blur of the depth image (soft edges of real stereo depth); ranges unchanged.
- depth noise: multiplicative Gaussian noise plus pixel dropout to "no return".
- random erasing: a small rectangle set to "no return" (holes on dark or shiny surfaces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
import torch.nn.functional as F
from numpy.typing import NDArray
from torch import Tensor

from frtools import constants as C
from frtools.dataset import schema
from frtools.errors import DatasetError
from frtools.models.perception import fill_no_return

COLUMNS = ("depth", "ranges11", "ranges90")


@dataclass(frozen=True)
class PerceptionFrames:
    """Frames of one split. depth (N, 90, 160) float32 metres (0 = no return); ranges11 (N, 11)
    and ranges90 (N, 90) float32 metres, index 0 the rightmost bearing."""

    depth: NDArray[np.float32]
    ranges11: NDArray[np.float32]
    ranges90: NDArray[np.float32]

    def __len__(self) -> int:
        return int(self.depth.shape[0])


def perception_files(dataset_dir: Path, split: str) -> list[Path]:
    """The Parquet parts of `dataset_dir/perception/<split>/`, sorted; DatasetError if none."""
    folder = Path(dataset_dir) / "perception" / split
    files = sorted(folder.glob("part-*.parquet"))
    if not files:
        raise DatasetError(f"{folder}: no perception part-*.parquet files "
                           "(build the dataset with `frtools build-dataset --perception`)")
    return files


def _check_schema(path: Path, found: pa.Schema) -> None:
    meta = found.metadata or {}
    table_kind = meta.get(b"frtools.table", b"").decode()
    if table_kind != "perception":
        raise DatasetError(f"{path}: not a perception table (frtools.table={table_kind!r})")
    version = meta.get(b"frtools.schema_version", b"").decode()
    if version != str(C.SCHEMA_VERSION):
        raise DatasetError(f"{path}: schema_version {version!r}, this frtools reads "
                           f"{C.SCHEMA_VERSION}")
    for name in COLUMNS:
        want = schema.PERCEPTION.field(name).type
        if name not in found.names:
            raise DatasetError(f"{path}: missing column {name!r}")
        if found.field(name).type != want:
            raise DatasetError(f"{path}: column {name!r} is {found.field(name).type}, "
                               f"expected {want}")


def read_perception_frames(dataset_dir: Path, split: str) -> PerceptionFrames:
    """All frames of one perception split (train or val) of a dataset folder."""
    tables = []
    for path in perception_files(dataset_dir, split):
        try:
            _check_schema(path, pq.read_schema(path))
            tables.append(pq.read_table(path, columns=list(COLUMNS)))
        except (OSError, pa.ArrowException) as err:
            raise DatasetError(f"{path}: cannot read perception table: {err}") from err
    table = pa.concat_tables(tables)
    if table.num_rows == 0:
        raise DatasetError(f"{Path(dataset_dir) / 'perception' / split}: no frames")
    # Copies: Arrow's buffers are read-only, and torch wants writable arrays.
    return PerceptionFrames(
        depth=np.array(schema.as_numpy(table, "depth")),
        ranges11=np.array(schema.as_numpy(table, "ranges11")),
        ranges90=np.array(schema.as_numpy(table, "ranges90")),
    )


def write_perception_part(path: Path, *, depth: NDArray[np.float32],
                          ranges11: NDArray[np.float32], ranges90: NDArray[np.float32],
                          scene_id: str = "synthetic", stratum: str = "static",
                          log: str = "") -> Path:
    """One PERCEPTION-schema Parquet part from arrays (depth (N, 90, 160) m, ranges11 (N, 11) m,
    ranges90 (N, 90) m), written to a temporary name and renamed. For tests and benchmarks; the
    dataset builder writes the real tables."""
    n = depth.shape[0]

    def fixed(values: NDArray[np.float32], width: int) -> pa.FixedSizeListArray:
        flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
        return pa.FixedSizeListArray.from_arrays(flat, width)

    table = pa.table({
        "log": pa.array([log] * n, pa.string()),
        "scene_id": pa.array([scene_id] * n, pa.string()),
        "stratum": pa.array([stratum] * n, pa.string()),
        "t_ns": pa.array(np.arange(n, dtype=np.int64) * C.DT_NS),
        "depth": fixed(depth, C.CAM_HEIGHT * C.CAM_WIDTH),
        "ranges11": fixed(ranges11, C.J11),
        "ranges90": fixed(ranges90, C.J),
    }, schema=schema.PERCEPTION)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    pq.write_table(table, partial)
    partial.replace(path)
    return path


# --- Augmentation ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class AugmentConfig:
    """Which label-consistent augmentations run, and how strongly (pipelines/perception.toml)."""

    flip: bool = True
    """Mirror left-right with both ray orders reversed."""
    flip_p: float = 0.5
    blur: bool = True
    """Gaussian blur of the depth image."""
    blur_p: float = 0.3
    blur_sigma_px: float = 1.0
    noise: bool = True
    """Multiplicative depth noise and pixel dropout to no-return."""
    noise_p: float = 0.5
    noise_rel_sigma: float = 0.02
    """Relative depth noise (stereo depth error grows with range)."""
    dropout_p: float = 0.01
    """Fraction of pixels set to no-return in a noisy frame."""
    erase: bool = True
    """A rectangle set to no-return."""
    erase_p: float = 0.25
    erase_area: tuple[float, float] = (0.02, 0.08)
    """Fraction of the image one erased rectangle covers (min, max)."""

    @property
    def any(self) -> bool:
        """Whether any augmentation is switched on."""
        return self.flip or self.blur or self.noise or self.erase


def flip_lr(depth: Tensor, ranges11: Tensor, ranges90: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Mirror (B, 90, 160) depth left-right and reverse the (B, 11) and (B, 90) ray orders."""
    return depth.flip(-1), ranges11.flip(-1), ranges90.flip(-1)


def _chosen(batch: int, p: float, generator: torch.Generator, device: torch.device) -> Tensor:
    """(B, 1, 1) bool: which frames of the batch an augmentation touches."""
    return (torch.rand(batch, generator=generator, device=device) < p).view(batch, 1, 1)


def gaussian_blur(depth: Tensor, sigma_px: float) -> Tensor:
    """(B, H, W) depth blurred by a separable Gaussian of `sigma_px` (edge-replicated)."""
    radius = max(1, math.ceil(2.0 * sigma_px))
    offsets = torch.arange(-radius, radius + 1, dtype=depth.dtype, device=depth.device)
    kernel = torch.exp(-0.5 * (offsets / sigma_px) ** 2)
    kernel = kernel / kernel.sum()
    x = depth.unsqueeze(1)
    x = F.conv2d(F.pad(x, (radius, radius, 0, 0), mode="replicate"), kernel.view(1, 1, 1, -1))
    x = F.conv2d(F.pad(x, (0, 0, radius, radius), mode="replicate"), kernel.view(1, 1, -1, 1))
    return x.squeeze(1)


def _erase_mask(batch: int, area: tuple[float, float], generator: torch.Generator,
                device: torch.device) -> Tensor:
    """(B, H, W) bool: one random rectangle per frame covering `area` of the image."""
    h_img, w_img = C.CAM_HEIGHT, C.CAM_WIDTH
    u = torch.rand(batch, 4, generator=generator, device=device)
    frac = area[0] + (area[1] - area[0]) * u[:, 0]
    aspect = torch.exp((u[:, 1] - 0.5) * 2.0 * math.log(3.0))  # width / height in [1/3, 3]
    h = (torch.sqrt(frac * h_img * w_img / aspect)).clamp(1, h_img)
    w = (h * aspect).clamp(1, w_img)
    top = u[:, 2] * (h_img - h)
    left = u[:, 3] * (w_img - w)
    rows = torch.arange(h_img, device=device).view(1, -1, 1)
    cols = torch.arange(w_img, device=device).view(1, 1, -1)
    in_rows = (rows >= top.view(-1, 1, 1)) & (rows < (top + h).view(-1, 1, 1))
    in_cols = (cols >= left.view(-1, 1, 1)) & (cols < (left + w).view(-1, 1, 1))
    return in_rows & in_cols


def augment(depth: Tensor, ranges11: Tensor, ranges90: Tensor, *, config: AugmentConfig,
            generator: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
    """Augment a batch: depth (B, 90, 160) metres, ranges11 (B, 11), ranges90 (B, 90) metres.

    Returns new tensors (the inputs are not modified). No-return pixels are filled with
    DEPTH_MAX first, so that blur and noise never mix a 0 into a real depth.
    """
    batch, device = depth.shape[0], depth.device
    depth = fill_no_return(depth)
    if config.flip:
        pick = _chosen(batch, config.flip_p, generator, device)
        f_depth, f11, f90 = flip_lr(depth, ranges11, ranges90)
        depth = torch.where(pick, f_depth, depth)
        ranges11 = torch.where(pick[:, :, 0], f11, ranges11)
        ranges90 = torch.where(pick[:, :, 0], f90, ranges90)
    if config.blur:
        pick = _chosen(batch, config.blur_p, generator, device)
        depth = torch.where(pick, gaussian_blur(depth, config.blur_sigma_px), depth)
    if config.noise:
        pick = _chosen(batch, config.noise_p, generator, device)
        scale = 1.0 + config.noise_rel_sigma * torch.randn(depth.shape, generator=generator,
                                                           device=device)
        dropped = torch.rand(depth.shape, generator=generator, device=device) < config.dropout_p
        noisy = torch.where(dropped, torch.zeros_like(depth), depth * scale)
        depth = torch.where(pick, noisy, depth)
    if config.erase:
        pick = _chosen(batch, config.erase_p, generator, device)
        mask = _erase_mask(batch, config.erase_area, generator, device) & pick
        depth = torch.where(mask, torch.zeros_like(depth), depth)
    return depth, ranges11, ranges90


__all__ = [
    "AugmentConfig",
    "PerceptionFrames",
    "augment",
    "flip_lr",
    "gaussian_blur",
    "perception_files",
    "read_perception_frames",
    "write_perception_part",
]
