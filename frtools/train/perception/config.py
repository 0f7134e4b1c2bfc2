"""The perception trainer's config: one frozen dataclass with a docstring per field, read from
a TOML file's `[train]`, `[perception]` and `[augment]` tables (pipelines/perception.toml) by the
one config loader (frtools/config.py), or taken over from the trainer's TrainConfig.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from frtools.config import Wording, coerce, read_toml, table
from frtools.errors import ConfigError
from frtools.train.config import DEVICES, LR_SCHEDULES
from frtools.train.perception.augment import AugmentConfig

PERCEPTION_WORDING = Wording(unknown="{source}: unknown perception config field(s) {fields}",
                             wrong="{source}: field '{field}' = {value} is not a {type}",
                             not_table="{source}: '{field}' must be a table")
"""How the perception config's errors read (as the trainer's, frtools.train.config)."""


@dataclass(frozen=True)
class PerceptionConfig:
    """Everything a perception training run depends on; written as config.json next to it."""

    dataset: Path = Path("datasets/demo")
    """Dataset folder holding perception/{train,val}/part-*.parquet."""
    out: Path = Path("models/perception-demo")
    """Output folder: config.json, metrics.jsonl, best.pt, last.pt, best.onnx."""
    epochs: int = 40
    """Maximum epochs."""
    patience: int = 8
    """Early stopping: epochs without a lower validation loss before stopping."""
    batch_size: int = 128
    """Minibatch size (paper: 128 for perception)."""
    lr: float = 1e-3
    """Adam learning rate (paper: 1e-3 for perception)."""
    lr_schedule: str = "constant"
    """constant (the paper) or cosine, as for the predictor (frtools.train.config.TrainConfig);
    each epoch's rate is metrics.jsonl's "lr"."""
    device: str = "auto"
    """auto (cuda when available), cpu or cuda; the data is held on this device."""
    seed: int = 0
    """Seeds the initial weights and, with the epoch, each epoch's shuffle and augmentation."""
    resume: bool = False
    """Continue from out/last.pt instead of starting over."""
    eval_batch_size: int = 256
    """Minibatch size of validation passes."""
    steps_per_epoch: int = 0
    """Optimiser steps per epoch (0 = one pass over the training frames, the last batch
    filled from the next shuffle); a small fixed number for tests and smoke runs."""
    onnx_opset: int = 17
    """ONNX opset of best.onnx."""
    threads: int = 0
    """torch CPU threads (0 = leave torch's default)."""
    progress: bool = True
    """Show the rich progress display."""
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    """Label-consistent augmentations of the training frames (none on validation)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (paths as strings, the augment table nested)."""
        data = asdict(self)
        data["dataset"], data["out"] = str(self.dataset), str(self.out)
        data["augment"]["erase_area"] = list(self.augment.erase_area)
        return data

    def to_json(self) -> str:
        """The config as sorted, indented JSON."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"

    def validate(self) -> PerceptionConfig:
        """Raise ConfigError naming the field on a value that cannot be used; returns self."""
        a = self.augment
        checks = [
            ("device", self.device in DEVICES, f"one of {', '.join(DEVICES)}"),
            ("epochs", self.epochs >= 1, ">= 1"),
            ("patience", self.patience >= 1, ">= 1"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("eval_batch_size", self.eval_batch_size >= 1, ">= 1"),
            ("steps_per_epoch", self.steps_per_epoch >= 0, ">= 0"),
            ("lr", self.lr > 0, "> 0"),
            ("lr_schedule", self.lr_schedule in LR_SCHEDULES, f"one of {', '.join(LR_SCHEDULES)}"),
            ("threads", self.threads >= 0, ">= 0"),
            ("augment.flip_p", 0 <= a.flip_p <= 1, "in [0, 1]"),
            ("augment.blur_p", 0 <= a.blur_p <= 1, "in [0, 1]"),
            ("augment.blur_sigma_px", a.blur_sigma_px > 0, "> 0"),
            ("augment.noise_p", 0 <= a.noise_p <= 1, "in [0, 1]"),
            ("augment.noise_rel_sigma", a.noise_rel_sigma >= 0, ">= 0"),
            ("augment.dropout_p", 0 <= a.dropout_p <= 1, "in [0, 1]"),
            ("augment.erase_p", 0 <= a.erase_p <= 1, "in [0, 1]"),
            ("augment.erase_area", 0 < a.erase_area[0] <= a.erase_area[1] <= 1,
             "two fractions 0 < min <= max <= 1"),
        ]
        for name, ok, want in checks:
            if not ok:
                value = getattr(a, name.split(".")[1]) if "." in name else getattr(self, name)
                raise ConfigError(f"perception config field '{name}' = {value!r}: must be {want}")
        return self

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "config") -> PerceptionConfig:
        """Build from a plain dict (as read from TOML or config.json); ConfigError naming
        `source` and the field on unknown keys or wrong types."""
        return coerce(cls, data, source=source, wording=PERCEPTION_WORDING).validate()


SHARED_FIELDS = ("dataset", "out", "epochs", "patience", "batch_size", "lr", "lr_schedule",
                 "device", "seed", "resume", "onnx_opset", "threads", "progress")
"""Fields taken over from the trainer's TrainConfig (frtools/train/config.py)."""


def read_perception_toml(path: Path) -> dict[str, Any]:
    """The perception settings of a TOML file: its `[train]` table merged with `[perception]`,
    and `[augment]` as the nested augment table (pipelines/perception.toml)."""
    data = read_toml(path)
    merged: dict[str, Any] = {}
    for name in ("train", "perception"):
        merged.update(table(data, name, source=str(path)))
    merged.pop("model", None)
    if "augment" in data:
        merged["augment"] = data["augment"]
    return merged


def perception_config(*, dataset: Path, out: Path, toml_path: Path | None = None,
                      overrides: dict[str, Any] | None = None) -> PerceptionConfig:
    """Defaults < TOML (`[train]`, `[perception]`, `[augment]`) < explicit overrides (None values
    are skipped)."""
    merged: dict[str, Any] = {}
    source = "config"
    if toml_path is not None:
        merged.update(read_perception_toml(toml_path))
        source = str(toml_path)
    merged.update({k: v for k, v in (overrides or {}).items() if v is not None})
    merged.update(dataset=dataset, out=out)
    return PerceptionConfig.from_dict(merged, source=source)


def from_train_config(config: Any, *, toml_path: Path | None = None) -> PerceptionConfig:
    """A PerceptionConfig from the trainer's TrainConfig (its shared fields win), plus the
    perception-only settings of `toml_path` if given."""
    base = read_perception_toml(toml_path) if toml_path is not None else {}
    base.update({name: getattr(config, name) for name in SHARED_FIELDS if hasattr(config, name)})
    if hasattr(config, "eval_batch_size"):
        base.setdefault("eval_batch_size", min(int(config.eval_batch_size), 256))
    source = str(toml_path) if toml_path is not None else "train config"
    return PerceptionConfig.from_dict(base, source=source)


def with_updates(config: PerceptionConfig, **changes: Any) -> PerceptionConfig:
    """A copy with some fields changed (validated)."""
    return replace(config, **changes).validate()


__all__ = ["PERCEPTION_WORDING", "SHARED_FIELDS", "PerceptionConfig", "from_train_config",
           "perception_config", "read_perception_toml", "with_updates"]
