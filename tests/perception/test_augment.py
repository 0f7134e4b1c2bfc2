"""Augmentations keep the depth image and its range targets consistent."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from frtools import constants as C
from frtools.train.perception import AugmentConfig, augment, flip_lr, gaussian_blur

OFF = AugmentConfig(flip=False, blur=False, noise=False, erase=False)

Frames = Callable[..., tuple[Any, ...]]
"""synthetic_frames / render from tests/perception/conftest.py."""



def _batch(frames: Frames, n: int = 4, seed: int = 0) -> tuple[torch.Tensor, ...]:
    return tuple(torch.from_numpy(a) for a in frames(n, seed))


def test_flip_reverses_the_ray_order_exactly(frames: Frames) -> None:
    depth, r11, r90 = _batch(frames)
    f_depth, f11, f90 = flip_lr(depth, r11, r90)
    assert torch.equal(f11, r11[:, torch.arange(C.J11 - 1, -1, -1)])
    assert torch.equal(f90, r90[:, torch.arange(C.J - 1, -1, -1)])
    assert torch.equal(f_depth, depth[:, :, torch.arange(C.CAM_WIDTH - 1, -1, -1)])
    # Through augment() with the flip forced on: the same, frame by frame.
    g = torch.Generator().manual_seed(0)
    a_depth, a11, a90 = augment(depth, r11, r90, config=AugmentConfig(
        flip=True, flip_p=1.0, blur=False, noise=False, erase=False), generator=g)
    assert torch.equal(a11, f11)
    assert torch.equal(a90, f90)
    assert torch.equal(a_depth, torch.where(f_depth > 0, f_depth, C.DEPTH_MAX))


def test_flipped_frame_equals_the_mirrored_scene(renderer: Frames) -> None:
    """Mirroring the world (y -> -y) and flipping the frame give the same image and labels: the
    flip is label-consistent with the contract's bearing order, not just self-consistent."""
    scene = np.array([[2.0, 0.8, 0.3, 1.0], [3.5, -1.2, 0.5, 1.2], [1.2, 0.1, 0.15, 0.6]])
    mirrored = scene * np.array([1.0, -1.0, 1.0, 1.0])
    depth, r11, r90 = (torch.from_numpy(a)[None] for a in renderer(scene))
    m_depth, m11, m90 = (torch.from_numpy(a)[None] for a in renderer(mirrored))
    f_depth, f11, f90 = flip_lr(depth, r11, r90)
    assert torch.allclose(f11, m11, atol=1e-5)
    assert torch.allclose(f90, m90, atol=1e-5)
    assert torch.allclose(f_depth, m_depth, atol=1e-4)
    assert (r90 < C.R_MAX).sum() > 10  # the scene is really in view


def test_photometric_augmentations_leave_targets_alone_and_are_seeded(frames: Frames) -> None:
    depth, r11, r90 = _batch(frames, n=8)
    config = AugmentConfig(flip=False, blur=True, blur_p=1.0, noise=True, noise_p=1.0,
                           erase=True, erase_p=1.0)
    out1 = augment(depth, r11, r90, config=config, generator=torch.Generator().manual_seed(5))
    out2 = augment(depth, r11, r90, config=config, generator=torch.Generator().manual_seed(5))
    out3 = augment(depth, r11, r90, config=config, generator=torch.Generator().manual_seed(6))
    assert torch.equal(out1[1], r11)
    assert torch.equal(out1[2], r90)
    assert all(torch.equal(a, b) for a, b in zip(out1, out2, strict=True))
    assert not torch.equal(out1[0], out3[0])
    assert not torch.equal(out1[0], depth)


def test_random_erasing_covers_the_configured_share_of_the_image(frames: Frames) -> None:
    depth, r11, r90 = _batch(frames, n=16)
    depth = torch.where(depth > 0, depth, 1.0)  # no holes before erasing
    config = AugmentConfig(flip=False, blur=False, noise=False, erase=True, erase_p=1.0,
                           erase_area=(0.05, 0.10))
    out, _, _ = augment(depth, r11, r90, config=config, generator=torch.Generator().manual_seed(1))
    share = (out == 0).float().mean(dim=(1, 2))
    assert bool(((share > 0.03) & (share < 0.12)).all()), share


def test_noise_drops_pixels_to_no_return_and_stays_relative(frames: Frames) -> None:
    depth = torch.full((4, C.CAM_HEIGHT, C.CAM_WIDTH), 3.0)
    r11, r90 = torch.ones(4, C.J11), torch.ones(4, C.J)
    config = AugmentConfig(flip=False, blur=False, noise=True, noise_p=1.0, noise_rel_sigma=0.02,
                           dropout_p=0.05, erase=False)

    out, _, _ = augment(depth, r11, r90, config=config, generator=torch.Generator().manual_seed(2))
    dropped = out == 0
    assert 0.03 < dropped.float().mean() < 0.07
    kept = out[~dropped]
    assert abs(float(kept.std()) / 3.0 - 0.02) < 0.002
    assert abs(float(kept.mean()) - 3.0) < 0.01


def test_blur_preserves_constant_depth_and_softens_an_edge() -> None:
    depth = torch.full((1, C.CAM_HEIGHT, C.CAM_WIDTH), 5.0)
    assert torch.allclose(gaussian_blur(depth, 1.0), depth)
    depth[:, :, 80:] = 1.0
    row = gaussian_blur(depth, 1.0)[0, 45]
    assert abs(float(row[70]) - 5.0) < 1e-5
    assert abs(float(row[90]) - 1.0) < 1e-5
    assert 1.0 < float(row[79]) < 5.0
    assert 1.0 < float(row[80]) < 5.0


def test_everything_off_only_fills_no_return(frames: Frames) -> None:
    depth, r11, r90 = _batch(frames)
    out, o11, o90 = augment(depth, r11, r90, config=OFF, generator=torch.Generator())
    assert torch.equal(out, torch.where(depth > 0, depth, C.DEPTH_MAX))
    assert torch.equal(o11, r11)
    assert torch.equal(o90, r90)
