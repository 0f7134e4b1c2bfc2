"""The training run's config: one frozen dataclass, a docstring per field (CleanRL style).

Precedence: the dataclass defaults (the paper's values) < a TOML file's `[train]` table
(pipelines/train.toml) < options given on the command line.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from frtools.config import Wording, coerce, table
from frtools.config import read_toml as read_config_file
from frtools.errors import ConfigError
from frtools.models.predictor import SKIP_BASES

MODELS = ("predictor", "perception")
DEVICES = ("auto", "cpu", "cuda")
LR_SCHEDULES = ("constant", "cosine")
RAY_WEIGHTINGS = ("paper", "uniform")
"""How the ray loss weighs its entries: eq. ray-weight, or every entry alike (the MAE's own
weighting; not the paper's, there to measure what its weights cost)."""

# Paper section 5: the perception net trains with Adam at 1e-3, batch 128.
_MODEL_DEFAULTS: dict[str, dict[str, Any]] = {
    "predictor": {},
    "perception": {"lr": 1e-3, "batch_size": 128},
}


TRAIN_WORDING = Wording(unknown="{source}: unknown train config field(s) {fields}",
                        wrong="{source}: field '{field}' = {value} is not a {type}",
                        not_table="{source}: '{field}' must be a table")
"""How the trainer's config errors read (the perception trainer's say 'perception config')."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on; written as config.json next to its results."""

    dataset: Path = Path("datasets/demo")
    """Dataset folder (dataset.json, train/, val/)."""
    out: Path = Path("models/demo")
    """Output folder: config.json, metrics.jsonl, best.pt, last.pt, best.onnx."""
    model: str = "predictor"
    """Which network to train: predictor (FutureRay) or perception (depth-to-range)."""
    epochs: int = 40
    """Maximum epochs (paper: up to 40)."""
    patience: int = 8
    """Early stopping: epochs without a lower validation loss before stopping (paper: 8)."""
    batch_size: int = 256
    """Minibatch size (paper: 256 for FutureRay)."""
    lr: float = 2e-4
    """Adam learning rate (paper: 2e-4 for FutureRay)."""
    lr_schedule: str = "constant"
    """constant (the paper) or cosine: the rate of epoch e is lr * (1 + cos(pi (e-1) / epochs)) / 2,
    annealed towards 0 by the last epoch, so a run ends converged rather than mid-oscillation.
    Both trainers (predictor and perception) follow it; metrics.jsonl records each epoch's."""
    device: str = "auto"
    """auto (cuda when available), cpu or cuda."""
    seed: int = 0
    """Seeds the initial weights and, with the epoch, each epoch's shuffle (exact resume)."""
    resume: bool = False
    """Continue from out/last.pt instead of starting over."""
    eval_batch_size: int = 1024
    """Minibatch size for validation passes (no gradients, so larger is cheaper)."""
    curriculum_static_epochs: int = 0
    """The paper's curriculum ("static layouts first, then the fixed scene mixture"): epochs
    1..N train on the static-stratum train samples only, later epochs on the whole train split.
    Validation always scores the whole val split; early stopping and best.pt count mixture
    epochs only (a model that has seen no moving obstacle is not a candidate). 0: no curriculum."""
    skip_base: str = "ego_warp"
    """Output parametrisation (PredictorConfig.skip_base; the paper leaves it open): the head
    predicts the change from "ego_warp" (the current field seen from the later poses that a_t's
    body velocity and the yaw rate matched from the history's fields give), "translate" (the
    same without rotation), "current" (the current field repeated) or "kalman" (the Cartesian
    Kalman rollout of the history's end points from the model's own inputs). On go1 at the
    paper's scale the current skip sits at persistence and ego_warp reaches 0.73x
    persistence's validation MAE; kalman reaches 0.68x and forecasts better open loop, but the
    planner on it completes 47 of 60 tune scenes with 9 collisions against ego_warp's 50
    with 3 (docs/training.md)."""
    softmin_temperature: float = 0.05
    """Soft-min temperature, metres: sharp enough to track the nearest rays within a few cm,
    soft enough that gradient reaches the rays tied near the minimum."""
    ray_weighting: str = "paper"
    """How the ray loss weighs its entries (RAY_WEIGHTINGS): "paper" (eq. ray-weight:
    near-term, center and near entries more, overestimates of near targets 3x) or "uniform"
    (every entry alike, as the MAE counts them; not the paper's loss). On go1 paper-scale data
    uniform weights train to the paper's MAE while the clearance and trigger terms are on (0.352
    against 0.357 m) and to 0.309 m without them, where the planner on the model completes 44 of
    60 tune scenes against 55 (docs/training_history.md, "2026-12-25, evening")."""
    overestimation_factor: float = 3.0
    """Clearance-loss multiplier for predicted minima above the target: overestimating
    clearance is the unsafe error; 3x matches eq. ray-weight's (1 + 2) for close rays."""
    trigger_smoothing: float = 0.05
    """Width (m) of the sigmoid proximity test: ~ the validation MAE of the center minimum,
    so the test is soft where the forecast is uncertain and sharp outside it."""
    clearance_weight: float = 0.5
    """Weight of the clearance loss in eq. predictor-loss (paper: 0.5)."""
    trigger_weight: float = 0.5
    """Weight of the trigger loss in eq. predictor-loss (paper: 0.5)."""
    risk_weight: float = 0.25
    """Weight of the risk loss in eq. predictor-loss (paper: 0.25)."""
    static_fp_rate: float = 0.01
    """Largest share of static-stratum validation negatives the risk threshold may flag."""
    onnx_opset: int = 17
    """ONNX opset of best.onnx (onnxruntime 1.18+ runs it)."""
    threads: int = 0
    """torch CPU threads (0 = leave torch's default)."""
    progress: bool = True
    """Show the rich progress display."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (paths as strings)."""
        data = asdict(self)
        data["dataset"] = str(self.dataset)
        data["out"] = str(self.out)
        return data

    def to_json(self) -> str:
        """The config as sorted, indented JSON."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"

    def validate(self) -> TrainConfig:
        """Raise ConfigError naming the field on a value that cannot be used; returns self."""
        checks = [
            ("model", self.model in MODELS, f"one of {', '.join(MODELS)}"),
            ("device", self.device in DEVICES, f"one of {', '.join(DEVICES)}"),
            ("epochs", self.epochs >= 1, ">= 1"),
            ("patience", self.patience >= 1, ">= 1"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("eval_batch_size", self.eval_batch_size >= 1, ">= 1"),
            ("lr", self.lr > 0, "> 0"),
            ("lr_schedule", self.lr_schedule in LR_SCHEDULES, f"one of {', '.join(LR_SCHEDULES)}"),
            ("curriculum_static_epochs", 0 <= self.curriculum_static_epochs < self.epochs,
             ">= 0 and below epochs (the mixture needs an epoch)"),
            ("skip_base", self.skip_base in SKIP_BASES, f"one of {', '.join(SKIP_BASES)}"),
            ("softmin_temperature", self.softmin_temperature > 0, "> 0"),
            ("ray_weighting", self.ray_weighting in RAY_WEIGHTINGS,
             f"one of {', '.join(RAY_WEIGHTINGS)}"),
            ("overestimation_factor", self.overestimation_factor >= 1, ">= 1"),
            ("trigger_smoothing", self.trigger_smoothing > 0, "> 0"),
            ("static_fp_rate", 0 <= self.static_fp_rate < 1, "in [0, 1)"),
            ("threads", self.threads >= 0, ">= 0"),
        ]
        for name, ok, want in checks:
            if not ok:
                raise ConfigError(f"train config field '{name}' = {getattr(self, name)!r}: "
                                  f"must be {want}")
        return self

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "config") -> TrainConfig:
        """Build from a plain dict; ConfigError naming `source` and the field on unknown keys
        or values of the wrong type."""
        return coerce(cls, data, source=source, wording=TRAIN_WORDING)


def scheduled_lr(lr: float, *, schedule: str, epoch: int, epochs: int) -> float:
    """The learning rate of 1-based `epoch` of `epochs` under `schedule` (LR_SCHEDULES):
    constant is `lr` throughout; cosine is lr * (1 + cos(pi (epoch-1) / epochs)) / 2."""
    if schedule == "cosine":
        return lr * 0.5 * (1.0 + math.cos(math.pi * (epoch - 1) / epochs))
    return lr


def read_toml(path: Path) -> dict[str, Any]:
    """The `[train]` table of a TOML file (or the whole file if it has no such table)."""
    data = read_config_file(path)
    return table(data, "train", source=str(path)) if "train" in data else data


def build_config(*, dataset: Path, out: Path, model: str = "predictor",
                 toml_path: Path | None = None,
                 overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Defaults (per model) < TOML `[train]` < explicit overrides (None values are skipped)."""
    if model not in MODELS:
        raise ConfigError(f"--model {model!r}: must be one of {', '.join(MODELS)}")
    merged: dict[str, Any] = dict(_MODEL_DEFAULTS[model])
    source = "config"
    if toml_path is not None:
        table = read_toml(toml_path)
        if model != "predictor":
            # The other trainer reads its own settings from the same file.
            table = {k: v for k, v in table.items() if k in TrainConfig.__dataclass_fields__}
        table.pop("model", None)
        merged.update(table)
        source = str(toml_path)
    merged.update({k: v for k, v in (overrides or {}).items() if v is not None})
    merged.update(dataset=dataset, out=out, model=model)
    return TrainConfig.from_dict(merged, source=source).validate()


def with_updates(config: TrainConfig, **changes: Any) -> TrainConfig:
    """A copy with some fields changed (validated)."""
    return replace(config, **changes).validate()


__all__ = ["DEVICES", "LR_SCHEDULES", "MODELS", "RAY_WEIGHTINGS", "TRAIN_WORDING", "TrainConfig",
           "build_config", "read_toml", "scheduled_lr", "with_updates"]
