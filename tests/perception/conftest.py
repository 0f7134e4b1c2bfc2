"""Synthetic depth frames for the perception tests, rendered analytically.

Vertical cylinders standing on a floor, seen by the contract's 160 x 90, 102 deg pinhole camera
at the robot root (0.30 m up, looking along +x). The targets are the planar ranges from the root
at the contract's bearings, so depth and labels agree the way simulated frames do. No simulator
is needed, and one frame takes well under a millisecond.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from frtools import constants as C
from frtools.dataset.samples import PerceptionFrames
from frtools.logs.messages import camera_intrinsics
from frtools.seeding import rng
from frtools.train.perception import write_perception_dataset

CAMERA_HEIGHT_M = 0.30

Cylinders = NDArray[np.float64]
"""(M, 4): x, y, radius, height in metres, in the robot frame (x forward, y left)."""


def ray_circle(bearings_rad: NDArray[np.float64], cylinders: Cylinders) -> NDArray[np.float64]:
    """(R, M) planar distance from the origin along each bearing to each circle; inf on a miss."""
    d = np.stack([np.cos(bearings_rad), np.sin(bearings_rad)], axis=-1)  # (R, 2)
    c = cylinders[:, :2]  # (M, 2)
    b = d @ c.T  # (R, M)
    disc = b**2 - ((c**2).sum(-1) - cylinders[:, 2] ** 2)
    s = b - np.sqrt(np.maximum(disc, 0.0))
    return np.where((disc >= 0) & (s > 0), s, np.inf)


def render(cylinders: Cylinders) -> tuple[NDArray[np.float32], NDArray[np.float32],
                                          NDArray[np.float32]]:
    """depth (90, 160) z-depth metres (0 = no return beyond DEPTH_MAX), ranges11 (11,), ranges90
    (90,) metres clipped to R_MAX."""
    fx, fy, cx, cy = camera_intrinsics()
    left = -(np.arange(C.CAM_WIDTH) - cx) / fx  # (W,) leftward slope of each column
    up = -(np.arange(C.CAM_HEIGHT) - cy) / fy  # (H,) upward slope of each row
    s = ray_circle(np.arctan(left), cylinders)  # (W, M) horizontal hit distance
    z = s / np.sqrt(1.0 + left[:, None] ** 2)  # (W, M) z-depth of the hit
    height = CAMERA_HEIGHT_M + z[None] * up[:, None, None]  # (H, W, M)
    on_body = (height >= 0) & (height <= cylinders[:, 3])
    z_obst = np.where(on_body, z[None], np.inf).min(-1)  # (H, W)
    z_floor = np.where(up < 0, CAMERA_HEIGHT_M / np.maximum(-up, 1e-9), np.inf)[:, None]
    depth = np.minimum(z_obst, z_floor)
    depth = np.where(depth <= C.DEPTH_MAX, np.maximum(depth, C.DEPTH_MIN), 0.0)
    r11 = np.minimum(ray_circle(C.BEARINGS11_RAD, cylinders).min(-1), C.R_MAX)
    r90 = np.minimum(ray_circle(C.BEARINGS_RAD, cylinders).min(-1), C.R_MAX)
    return depth.astype(np.float32), r11.astype(np.float32), r90.astype(np.float32)


def random_cylinders(seed: int, index: int) -> Cylinders:
    """2-5 cylinders in front of the robot, 0.6-5 m away, none around the root."""
    g = rng("perception-test", seed, index)
    m = int(g.integers(2, 6))
    dist = g.uniform(0.6, 5.0, m)
    bearing = np.deg2rad(g.uniform(-55, 55, m))
    radius = g.uniform(0.1, 0.6, m)
    dist = np.maximum(dist, radius + 0.3)
    return np.stack([dist * np.cos(bearing), dist * np.sin(bearing), radius,
                     g.uniform(0.5, 1.5, m)], axis=-1)


def synthetic_frames(n: int, seed: int = 0) -> tuple[NDArray[np.float32], NDArray[np.float32],
                                                     NDArray[np.float32]]:
    """n frames: depth (n, 90, 160), ranges11 (n, 11), ranges90 (n, 90)."""
    frames = [render(random_cylinders(seed, i)) for i in range(n)]
    depth, r11, r90 = (np.stack(parts) for parts in zip(*frames, strict=True))
    return depth, r11, r90


@pytest.fixture
def frames() -> Callable[..., tuple[NDArray[np.float32], ...]]:
    """synthetic_frames(n, seed) as a fixture."""
    return synthetic_frames


@pytest.fixture
def renderer() -> Callable[[Cylinders], tuple[NDArray[np.float32], ...]]:
    """render(cylinders) as a fixture."""
    return render


def write_dataset(root: Path, *, n_train: int, n_val: int, seed: int = 0,
                  val_is_train: bool = False) -> Path:
    """A dataset folder with only perception tables (and dataset.json)."""
    def as_frames(parts: tuple[NDArray[np.float32], ...]) -> PerceptionFrames:
        depth, r11, r90 = parts
        return PerceptionFrames(t_ns=np.arange(len(depth), dtype=np.int64) * C.DT_NS,
                                depth=depth, ranges11=r11, ranges90=r90)

    train = as_frames(synthetic_frames(n_train, seed))
    val = train if val_is_train else as_frames(synthetic_frames(n_val, seed + 1))
    return write_perception_dataset(root, {"train": train, "val": val})


@pytest.fixture(scope="session")
def overfit_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """One short training run on 16 frames (val = train), shared by the tests that need a
    trained net: augmentation off, so the net can memorise them."""
    from frtools.train.perception import AugmentConfig, PerceptionConfig, train_perception

    root = tmp_path_factory.mktemp("perception")
    dataset = write_dataset(root / "dataset", n_train=16, n_val=16, val_is_train=True)
    config = PerceptionConfig(
        dataset=dataset, out=root / "model", epochs=4, patience=4, batch_size=8,
        steps_per_epoch=15, eval_batch_size=16, device="cpu", seed=3, progress=False,
        augment=AugmentConfig(flip=False, blur=False, noise=False, erase=False),
    )
    summary = train_perception(config)
    return {"summary": summary, "dataset": dataset, "out": root / "model", "config": config}


@pytest.fixture
def dataset_writer() -> Callable[..., Path]:
    """write_dataset(root, n_train=, n_val=, seed=, val_is_train=) as a fixture."""
    return write_dataset
