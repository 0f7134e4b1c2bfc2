"""Runtime depth-to-range perception: a trained net (best.pt or best.onnx) as a batched function
from depth images to the 11-ray and 90-ray range fields.

Used by `frtools record --ranges learned:PATH` (simulation) and `record --from-bag --perception
PATH` (robot logs). Both file kinds give the same numbers within float32 rounding.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from frtools import constants as C
from frtools.errors import ModelError

DEFAULT_BATCH = 64
"""Frames per inference call inside predict(); bounds memory on long robot logs."""
MIN_RANGE_M = 1e-3
"""LearnedRanges keeps ranges above this, so a range field stays positive (contract: (0, R_MAX])."""


@dataclass
class LoadedPerception:
    """A trained perception net ready for inference."""

    model: Any
    """MetresOutput (torch, from .pt) or onnxruntime.InferenceSession (from .onnx)."""
    config: dict[str, Any]
    """The training config the net came from."""
    schema_version: int
    path: Path
    batch_size: int = DEFAULT_BATCH
    metadata: dict[str, Any] = field(default_factory=dict)
    """Epoch, seed and validation metrics where the file records them."""

    def predict(self, depth: NDArray[np.floating]) -> tuple[NDArray[np.float32],
                                                           NDArray[np.float32]]:
        """depth (B, 90, 160) metres (0 = no return) -> (ranges11 (B, 11), ranges90 (B, 90))
        metres. An unbatched (90, 160) frame gives (11,) and (90,)."""
        d = np.ascontiguousarray(depth, dtype=np.float32)
        single = d.ndim == 2
        if single:
            d = d[None]
        if d.ndim != 3 or d.shape[1:] != (C.CAM_HEIGHT, C.CAM_WIDTH):
            raise ModelError(f"{self.path}: predict() wants depth (B, {C.CAM_HEIGHT}, "
                             f"{C.CAM_WIDTH}) metres; got {d.shape}")
        out11 = np.empty((d.shape[0], C.J11), np.float32)
        out90 = np.empty((d.shape[0], C.J), np.float32)
        for start in range(0, d.shape[0], self.batch_size):
            sl = slice(start, start + self.batch_size)
            out11[sl], out90[sl] = self._run(d[sl])
        return (out11[0], out90[0]) if single else (out11, out90)

    def _run(self, depth: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        import torch

        if isinstance(self.model, torch.nn.Module):
            with torch.inference_mode():
                r11, r90 = self.model(torch.from_numpy(depth))
            return r11.numpy(), r90.numpy()
        r11, r90 = self.model.run(None, {"depth": depth})
        return np.asarray(r11, np.float32), np.asarray(r90, np.float32)


def load_perception(path: Path | str, *, batch_size: int = DEFAULT_BATCH,
                    threads: int = 0) -> LoadedPerception:
    """Load a perception best.pt / last.pt (torch) or best.onnx (onnxruntime) for inference.

    `threads`: onnxruntime's intra-op threads (0 = its default, all cores); torch uses the
    process's torch.get_num_threads().

    ModelError naming the file when it is missing, is not a perception model, or was written
    under another schema version.
    """
    path = Path(path)
    if path.suffix == ".onnx":
        return _load_onnx(path, batch_size=batch_size, threads=threads)
    from frtools.train.perception_checkpoint import (MetresOutput, model_from_checkpoint,
                                                     read_checkpoint)

    data = read_checkpoint(path)
    model = MetresOutput(model_from_checkpoint(data, where=str(path))).eval()
    return LoadedPerception(model=model, config=dict(data.get("config", {})),
                            schema_version=int(data["schema_version"]), path=path,
                            batch_size=batch_size,
                            metadata={"epoch": data.get("epoch"), "seed": data.get("seed"),
                                      "metrics": data.get("metrics", {})})


def _load_onnx(path: Path, *, batch_size: int, threads: int) -> LoadedPerception:
    from frtools.logs.reader import decode_metadata
    from frtools.models.checkpoint import open_onnx
    from frtools.train.perception_checkpoint import FORMAT, INPUT_NAMES

    session, meta, version = open_onnx(path, input_names=tuple(INPUT_NAMES), threads=threads)
    if meta.get("frtools.format") != FORMAT:
        raise ModelError(f"{path}: not an frtools perception model "
                         f"(format {meta.get('frtools.format')!r})")
    extra = decode_metadata({k.removeprefix("frtools."): v for k, v in meta.items()
                             if k.startswith("frtools.") and k != "frtools.format"})
    return LoadedPerception(model=session, config=extra.pop("config", {}),
                            schema_version=version, path=path, batch_size=batch_size,
                            metadata=extra)


class LearnedRanges:
    """The online range source `learned:PATH` of `frtools record` (frtools.sim.sensors'
    RangeSource): the 90-ray head of a trained net on each 20 Hz depth frame.

    The recorder runs one episode per process and asks for one frame at a time, so inference
    here is per frame (batch 1); `predict` on a LoadedPerception is the batched path.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.net = load_perception(self.path)
        self.name = f"learned:{self.path}"
        self.model_checksum = hashlib.sha256(self.path.read_bytes()).hexdigest()
        """sha256 of the model file (the run metadata's ranges_model_checksum)."""

    def reset(self, *, seed: int) -> None:
        """Start an episode (the net is stateless and deterministic; the seed is unused)."""

    def observe(self, *, depth_m: NDArray[np.float32] | None,
                ranges_gt: NDArray[np.float64]) -> NDArray[np.float32]:
        """(90,) float32 metres in (0, R_MAX] from this frame's depth (90, 160) metres; the
        geometric field is not looked at."""
        if depth_m is None:
            raise ModelError(f"{self.name}: learned ranges need depth frames (depth is off)")
        _, ranges90 = self.net.predict(depth_m)
        return np.clip(ranges90, MIN_RANGE_M, C.R_MAX).astype(np.float32)


__all__ = ["DEFAULT_BATCH", "LearnedRanges", "LoadedPerception", "load_perception"]
