"""Sample tables into tensors, once per run (docs/format.md, section 5).

The whole split is loaded into contiguous tensors (on the training device) and minibatches are
gathered by index: there is no per-sample Python work in the training loop.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import torch

from frtools.dataset import io as dataset_io
from frtools.dataset import schema
from frtools.dataset.manifest import MANIFEST_NAME
from frtools.errors import DatasetError

MANIFEST = MANIFEST_NAME


@dataclass(frozen=True)
class SampleTensors:
    """One split as tensors. N samples; all on the same device."""

    history: torch.Tensor
    """(N, 5, 90) float32 metres, oldest first."""
    context: torch.Tensor
    """(N, 6) float32 a_t."""
    future: torch.Tensor
    """(N, 10, 90) float32 metres, step 1 first."""
    trigger: torch.Tensor
    """(N,) float32 in {0, 1}."""
    encounter: torch.Tensor
    """(N,) float32 in {0, 1}."""
    static: torch.Tensor
    """(N,) bool: the sample is from the static stratum (risk-threshold selection)."""
    target_min: torch.Tensor | None = None
    """(N, 4) soft minima of `future` per clearance region (losses.regional_soft_minima);
    they never change, so the trainer computes them once (with_target_minima)."""
    base: torch.Tensor | None = None
    """(N, 10, 90) the model's skip field (FutureRayPredictor.skip_field) where it is not the
    current field: a function of the inputs only, so the trainer computes it once (with_base)."""

    def __len__(self) -> int:
        return int(self.history.shape[0])

    def to(self, device: torch.device) -> SampleTensors:
        """The same tensors on `device`."""
        tensors = {f: getattr(self, f) for f in self.__dataclass_fields__}
        moved: dict[str, Any] = {f: None if t is None else t.to(device) for f, t in tensors.items()}
        return SampleTensors(**moved)

    def with_target_minima(self, temperature: float, *, chunk: int = 8192) -> SampleTensors:
        """A copy with target_min filled in (computed in chunks, no gradient)."""
        from frtools.train.losses import regional_soft_minima

        with torch.no_grad():
            mins = torch.cat([regional_soft_minima(self.future[i:i + chunk], temperature)
                              for i in range(0, len(self), chunk)])
        return replace(self, target_min=mins)


    def with_base(self, field: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], *,
                  chunk: int = 256) -> SampleTensors:
        """A copy with base = field(history, context), computed in chunks without gradient.

        Small chunks: the ego_warp base's yaw search holds (chunk, 37, 90) temporaries, which at
        4,096 samples page through memory (the 10,155 go1 val samples took 3.7 s against 0.9 s
        at 256). Every sample's field is its own; only torch's threaded kernels may round a
        value one float32 step differently for another split (the paper-scale go1 training
        gave bit-identical weights with 256 and 4,096)."""
        with torch.no_grad():
            base = torch.cat([field(self.history[i:i + chunk], self.context[i:i + chunk])
                              for i in range(0, len(self), chunk)])
        return replace(self, base=base)


def manifest_sha256(dataset_dir: Path) -> str:
    """sha256 (hex) of the dataset's manifest file, recorded in every checkpoint."""
    path = Path(dataset_dir) / MANIFEST
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except FileNotFoundError as err:
        raise DatasetError(f"{path}: dataset manifest not found") from err


def read_manifest(dataset_dir: Path) -> dict[str, Any]:
    """The dataset manifest (frtools.dataset.io; DatasetError naming the file)."""
    return dataset_io.read_manifest(Path(dataset_dir))


def read_split(dataset_dir: Path, split: str) -> pa.Table:
    """One split's SAMPLES table; each part is checked against the SAMPLES schema as it is read
    (DatasetError naming the part file and the column)."""
    return dataset_io.read_split(Path(dataset_dir), split)


def table_to_tensors(table: pa.Table, *, where: str) -> SampleTensors:
    """A SAMPLES table -> SampleTensors on the CPU (DatasetError on an empty table or NaNs)."""
    if table.num_rows == 0:
        raise DatasetError(f"{where}: no samples; rebuild the dataset with logs that fill this "
                           "split (`frtools build-dataset`)")
    table = table.combine_chunks()
    arrays = {name: schema.as_numpy(table, name) for name in ("history", "context", "future")}
    for name, arr in arrays.items():
        if not np.isfinite(arr).all():
            raise DatasetError(f"{where}: column '{name}' holds NaN or infinite values")
    flags = {name: table.column(name).to_numpy(zero_copy_only=False).astype(np.float32)
             for name in ("trigger", "encounter")}
    static = np.asarray(table.column("stratum").to_numpy(zero_copy_only=False)) == "static"
    with warnings.catch_warnings():
        # Arrow buffers are read-only; the tensors are never written to, so no copy is made.
        warnings.simplefilter("ignore", UserWarning)
        return _tensors(arrays, flags, static)


def _tensors(arrays: dict[str, np.ndarray], flags: dict[str, np.ndarray],
             static: np.ndarray) -> SampleTensors:
    return SampleTensors(
        history=torch.from_numpy(np.ascontiguousarray(arrays["history"])),
        context=torch.from_numpy(np.ascontiguousarray(arrays["context"])),
        future=torch.from_numpy(np.ascontiguousarray(arrays["future"])),
        trigger=torch.from_numpy(flags["trigger"]),
        encounter=torch.from_numpy(flags["encounter"]),
        static=torch.from_numpy(static),
    )


def load_split(dataset_dir: Path, split: str, *, device: torch.device) -> SampleTensors:
    """Read one split and put it on `device`."""
    table = read_split(dataset_dir, split)
    return table_to_tensors(table, where=f"{dataset_dir}/{split}").to(device)


__all__ = ["MANIFEST", "SampleTensors", "load_split", "manifest_sha256", "read_manifest",
           "read_split", "table_to_tensors"]
