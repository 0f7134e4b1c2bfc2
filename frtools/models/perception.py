"""The depth-to-range perception net (paper, section 4, eq. perception-loss), its checkpoints'
reading, and the runtime that turns depth images into range fields with a trained one.

A standard ResNet-18 (BasicBlock, [2, 2, 2, 2], 64-512 channels; He et al. 2016) with a
one-channel stem reads the clipped log2 depth image and two linear heads predict log2 ranges
for the 11-ray (ABS-compatible) and the 90-ray fields. Written in plain PyTorch because
torchvision cannot be installed beside the tested torch.

Input convention (one place, `log_depth`): z-depth in metres, 0 (or any non-finite value) means
"no return" and reads as DEPTH_MAX, the way a ray that hits nothing reads R_MAX; everything is
then clipped to [DEPTH_MIN, DEPTH_MAX] and mapped through log2. The preprocessing is part of
`PerceptionNet.forward`, so a checkpoint and its ONNX export both take metres.

The runtime (`load_perception`, `LearnedRanges`) runs a trained net (best.pt or best.onnx) as a
batched function from depth images to the 11-ray and 90-ray range fields, for `frtools record
--ranges learned:PATH` (simulation) and `record --from-bag --perception PATH` (robot logs). Both
file kinds give the same numbers within float32 rounding. The files are written by the trainer
(frtools/train/perception/): a checkpoint is a plain dict with format "frtools.perception",
schema_version, model_state, config, seed, epoch and metrics; best.onnx takes `depth` and
returns `ranges11` and `ranges90` in metres, with its metadata under `frtools.*` keys.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

from frtools import constants as C
from frtools.errors import ModelError
from frtools.models.checkpoint import open_onnx, read_tagged_checkpoint

STAGE_BLOCKS = (2, 2, 2, 2)
STAGE_CHANNELS = (64, 128, 256, 512)

PARAMETER_COUNT = 11_222_053
"""Trainable parameters of PerceptionNet: the ResNet-18 trunk with a one-channel stem
(11,170,240) plus the 512->11 and 512->90 heads (5,643 + 46,170). tests/perception checks it."""

RANGE_FLOOR_M = 0.05
"""Smallest range target, metres: log2 needs a positive value, and a robot root inside an
obstacle's footprint (range 0) would otherwise give -inf."""


def fill_no_return(depth_m: Tensor) -> Tensor:
    """(..., H, W) metres with 0 / non-finite (no return) replaced by DEPTH_MAX, then clipped
    to [DEPTH_MIN, DEPTH_MAX] (docs/format.md, section 1)."""
    no_return = (depth_m <= 0) | ~torch.isfinite(depth_m)
    depth = torch.where(no_return, torch.full_like(depth_m, C.DEPTH_MAX), depth_m)
    return depth.clamp(C.DEPTH_MIN, C.DEPTH_MAX)


def log_depth(depth_m: Tensor) -> Tensor:
    """Clipped log2 depth: (..., H, W) float32 metres -> same shape, log2 metres (fill_no_return,
    then log2)."""
    return torch.log2(fill_no_return(depth_m))


def log_ranges(ranges_m: Tensor) -> Tensor:
    """Training targets: (..., J) metres -> log2 metres, clipped to [RANGE_FLOOR_M, R_MAX]."""
    return torch.log2(ranges_m.clamp(RANGE_FLOOR_M, C.R_MAX))


def ranges_from_log(log2_ranges: Tensor) -> Tensor:
    """Head outputs (..., J) log2 metres -> metres, clipped to [0, R_MAX] like a range field."""
    # exp(x ln 2) rather than exp2: the ONNX exporter has no exp2.
    return torch.exp(log2_ranges * math.log(2.0)).clamp(max=C.R_MAX)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with batch norm and an identity (or 1x1 projection) shortcut."""

    def __init__(self, in_channels: int, out_channels: int, *, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )

    def forward(self, x: Tensor) -> Tensor:
        """(B, C_in, H, W) -> (B, C_out, H/stride, W/stride)."""
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        block: Tensor = self.relu(out + self.downsample(x))
        return block


class PerceptionNet(nn.Module):
    """ResNet-18 on the clipped log2 depth image with 11-ray and 90-ray log2-range heads.

    forward(depth_m (B, 90, 160) float32 metres) -> (log2 ranges11 (B, 11), log2 ranges90 (B, 90)).
    Ray order is the contract's: index 0 is the rightmost bearing (-45 deg).
    """

    def __init__(self) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(1, STAGE_CHANNELS[0], 7, stride=2, padding=3, bias=False),
            nn.BatchNorm2d(STAGE_CHANNELS[0]),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        stages: list[nn.Module] = []
        in_channels = STAGE_CHANNELS[0]
        for index, (blocks, channels) in enumerate(zip(STAGE_BLOCKS, STAGE_CHANNELS, strict=True)):
            layers = [BasicBlock(in_channels, channels, stride=1 if index == 0 else 2)]
            layers += [BasicBlock(channels, channels, stride=1) for _ in range(blocks - 1)]
            stages.append(nn.Sequential(*layers))
            in_channels = channels
        self.stages = nn.Sequential(*stages)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.head11 = nn.Linear(in_channels, C.J11)
        self.head90 = nn.Linear(in_channels, C.J)
        self._init_weights()

    def _init_weights(self) -> None:
        # torchvision's ResNet initialisation (He-normal convolutions, unit batch norm, default
        # linear heads); zeroing the residual branches instead trained several times slower
        # on the overfit test.
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)
        # Heads start near log2 of a mid-range distance (2.8 m), so the first loss is moderate.
        for head in (self.head11, self.head90):
            nn.init.constant_(head.bias, 1.5)

    def features(self, depth_m: Tensor) -> Tensor:
        """(B, 90, 160) metres -> (B, 512) pooled trunk features."""
        x = log_depth(depth_m).unsqueeze(1)
        return torch.flatten(self.pool(self.stages(self.stem(x))), 1)

    def forward(self, depth_m: Tensor) -> tuple[Tensor, Tensor]:
        """(B, 90, 160) metres -> (log2 ranges11 (B, 11), log2 ranges90 (B, 90))."""
        feats = self.features(depth_m)
        return self.head11(feats), self.head90(feats)


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters of `model`."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


# --- Checkpoints ----------------------------------------------------------------------------------

FORMAT = "frtools.perception"
"""The `format` tag of perception checkpoints and of best.onnx's metadata."""
INPUT_NAMES = ("depth",)
OUTPUT_NAMES = ("ranges11", "ranges90")


class MetresOutput(nn.Module):
    """The net with its log2 heads turned into metres: depth (B, 90, 160) m -> (ranges11 (B, 11),
    ranges90 (B, 90)) m. What best.onnx computes, and what load_perception runs from a .pt."""

    def __init__(self, model: PerceptionNet) -> None:
        super().__init__()
        self.model = model

    def forward(self, depth_m: Tensor) -> tuple[Tensor, Tensor]:
        """(B, 90, 160) metres -> ranges in metres."""
        log11, log90 = self.model(depth_m)
        return ranges_from_log(log11), ranges_from_log(log90)


def read_checkpoint(path: Path) -> dict[str, Any]:
    """Load a perception checkpoint with weights_only=True; ModelError naming the file if it is
    missing, unreadable, not a perception checkpoint, or of another schema version."""
    return read_tagged_checkpoint(path, fmt=FORMAT, kind="perception")


def model_from_checkpoint(data: dict[str, Any], *, where: str) -> PerceptionNet:
    """Rebuild the net of a checkpoint dict (CPU, eval mode)."""
    model = PerceptionNet()
    try:
        model.load_state_dict(data["model_state"])
    except (KeyError, RuntimeError) as err:
        raise ModelError(f"{where}: weights do not fit the perception net ({err})") from err
    return model.eval()


# --- Runtime --------------------------------------------------------------------------------------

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
    data = read_checkpoint(path)
    model = MetresOutput(model_from_checkpoint(data, where=str(path))).eval()
    return LoadedPerception(model=model, config=dict(data.get("config", {})),
                            schema_version=int(data["schema_version"]), path=path,
                            batch_size=batch_size,
                            metadata={"epoch": data.get("epoch"), "seed": data.get("seed"),
                                      "metrics": data.get("metrics", {})})


def _load_onnx(path: Path, *, batch_size: int, threads: int) -> LoadedPerception:
    from frtools.logs.reader import decode_metadata

    session, meta, version = open_onnx(path, input_names=(tuple(INPUT_NAMES),), threads=threads)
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


__all__ = [
    "DEFAULT_BATCH",
    "FORMAT",
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "PARAMETER_COUNT",
    "RANGE_FLOOR_M",
    "BasicBlock",
    "LearnedRanges",
    "LoadedPerception",
    "MetresOutput",
    "PerceptionNet",
    "count_parameters",
    "fill_no_return",
    "load_perception",
    "log_depth",
    "log_ranges",
    "model_from_checkpoint",
    "ranges_from_log",
    "read_checkpoint",
]
