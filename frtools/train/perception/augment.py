"""Label-consistent augmentation of perception training frames.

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

import torch
import torch.nn.functional as F
from torch import Tensor

from frtools import constants as C
from frtools.models.perception import fill_no_return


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


__all__ = ["AugmentConfig", "augment", "flip_lr", "gaussian_blur"]
