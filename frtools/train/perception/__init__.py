"""Training the depth-to-range perception net: its config, frames, augmentation, checkpoint
writing and the run (`frtools train --model perception`). The net itself, and the reading of
what this writes, are frtools.models.perception's."""

from frtools.train.perception.augment import AugmentConfig, augment, flip_lr, gaussian_blur
from frtools.train.perception.checkpoint import export_onnx, write_checkpoint
from frtools.train.perception.config import (
    SHARED_FIELDS,
    PerceptionConfig,
    from_train_config,
    perception_config,
    read_perception_toml,
    with_updates,
)
from frtools.train.perception.data import read_perception_frames, write_perception_dataset
from frtools.train.perception.loop import NEAR_RANGE_M, evaluate, perception_loss, train_perception

__all__ = [
    "NEAR_RANGE_M",
    "SHARED_FIELDS",
    "AugmentConfig",
    "PerceptionConfig",
    "augment",
    "evaluate",
    "export_onnx",
    "flip_lr",
    "from_train_config",
    "gaussian_blur",
    "perception_config",
    "perception_loss",
    "read_perception_frames",
    "read_perception_toml",
    "train_perception",
    "with_updates",
    "write_checkpoint",
    "write_perception_dataset",
]
