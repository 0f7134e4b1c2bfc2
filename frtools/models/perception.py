"""The depth-to-range perception net (paper, section 4, eq. perception-loss).

A standard ResNet-18 (BasicBlock, [2, 2, 2, 2], 64-512 channels; He et al. 2016) with a
one-channel stem reads the clipped log2 depth image and two linear heads predict log2 ranges
for the 11-ray (ABS-compatible) and the 90-ray fields. Written in plain PyTorch because
torchvision cannot be installed beside the tested torch.

Input convention (one place, `log_depth`): z-depth in metres, 0 (or any non-finite value) means
"no return" and reads as DEPTH_MAX, the way a ray that hits nothing reads R_MAX; everything is
then clipped to [DEPTH_MIN, DEPTH_MAX] and mapped through log2. The preprocessing is part of
`PerceptionNet.forward`, so a checkpoint and its ONNX export both take metres.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from frtools import constants as C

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
        return self.relu(out + self.downsample(x))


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


__all__ = [
    "PARAMETER_COUNT",
    "RANGE_FLOOR_M",
    "BasicBlock",
    "PerceptionNet",
    "count_parameters",
    "fill_no_return",
    "log_depth",
    "log_ranges",
    "ranges_from_log",
]
