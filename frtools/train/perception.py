"""Training the depth-to-range perception net (paper, section 4, eq. perception-loss; section 5).

    L_per = MSE(y11_hat, log2 y11) + MSE(y90_hat, log2 y90)

Adam at 1e-3 (constant, or annealed with lr_schedule = "cosine"), batch 128, early stopping on
the validation loss. A run writes into its output folder: config.json, metrics.jsonl (one line
per epoch, metres for both heads, the epoch's learning rate as "lr"), best.pt, last.pt and
best.onnx. The same code runs on CUDA, with the whole split held on the device.
"""

from __future__ import annotations

import json
import math
import time
import tomllib
import warnings
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from frtools import constants as C
from frtools.errors import ConfigError, TrainError
from frtools.models.perception import PerceptionNet, count_parameters, log_ranges, ranges_from_log
from frtools.seeding import derive_seed, seed_torch
from frtools.train import perception_checkpoint as ckpt
from frtools.train.config import DEVICES, LR_SCHEDULES, scheduled_lr
from frtools.train.loop import resolve_device
from frtools.train.perception_data import AugmentConfig, augment, read_perception_frames

NEAR_RANGE_M = 1.5
"""Targets below this (m) count as near for the `*_near_m` metrics."""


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
        values = _typed(cls, {k: v for k, v in data.items() if k != "augment"}, source=source)
        aug = data.get("augment", {})
        if not isinstance(aug, dict):
            raise ConfigError(f"{source}: 'augment' must be a table")
        aug = dict(aug)
        if "erase_area" in aug:
            area = aug["erase_area"]
            if not (isinstance(area, list | tuple) and len(area) == 2):
                raise ConfigError(f"{source}: field 'augment.erase_area' = {area!r} is not "
                                  "a [min, max] pair")
            aug["erase_area"] = (float(area[0]), float(area[1]))
        augment_values = _typed(AugmentConfig, aug, source=source, prefix="augment.")
        return cls(**values, augment=AugmentConfig(**augment_values)).validate()


def _typed(cls: type, data: dict[str, Any], *, source: str, prefix: str = "") -> dict[str, Any]:
    """Coerce `data` to the field types of dataclass `cls`, naming unknown or mistyped fields."""
    defaults = {f.name: getattr(cls(), f.name) for f in fields(cls) if f.name != "augment"}
    unknown = sorted(set(data) - set(defaults))
    if unknown:
        raise ConfigError(f"{source}: unknown perception config field(s) "
                          f"{', '.join(prefix + u for u in unknown)}")
    values: dict[str, Any] = {}
    for key, value in data.items():
        default = defaults[key]
        try:
            if isinstance(default, Path):
                values[key] = Path(value)
            elif isinstance(default, bool):
                if not isinstance(value, bool):
                    raise TypeError
                values[key] = value
            elif isinstance(default, int):
                if isinstance(value, bool) or int(value) != value:
                    raise TypeError
                values[key] = int(value)
            elif isinstance(default, float):
                if isinstance(value, bool):
                    raise TypeError
                values[key] = float(value)
            elif isinstance(default, tuple):
                values[key] = value
            else:
                values[key] = str(value)
        except (TypeError, ValueError) as err:
            raise ConfigError(f"{source}: field '{prefix}{key}' = {value!r} is not a "
                              f"{type(default).__name__}") from err
    return values


SHARED_FIELDS = ("dataset", "out", "epochs", "patience", "batch_size", "lr", "lr_schedule",
                 "device", "seed", "resume", "onnx_opset", "threads", "progress")
"""Fields taken over from the trainer's TrainConfig (frtools/train/config.py)."""


def read_perception_toml(path: Path) -> dict[str, Any]:
    """The perception settings of a TOML file: its `[train]` table merged with `[perception]`,
    and `[augment]` as the nested augment table (pipelines/perception.toml)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError as err:
        raise ConfigError(f"{path}: config file not found") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML ({err})") from err
    merged: dict[str, Any] = {}
    for table in ("train", "perception"):
        part = data.get(table, {})
        if not isinstance(part, dict):
            raise ConfigError(f"{path}: [{table}] must be a table")
        merged.update(part)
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


# --- Helpers --------------------------------------------------------------------------------------

def perception_loss(pred11: Tensor, pred90: Tensor, ranges11_m: Tensor, ranges90_m: Tensor
                    ) -> Tensor:
    """eq. perception-loss: pred* are log2 ranges (B, 11) / (B, 90), targets in metres."""
    return (F.mse_loss(pred11, log_ranges(ranges11_m))
            + F.mse_loss(pred90, log_ranges(ranges90_m)))


@torch.no_grad()
def evaluate(model: PerceptionNet, depth: Tensor, ranges11: Tensor, ranges90: Tensor, *,
             batch_size: int) -> dict[str, float | None]:
    """Validation metrics, metres: loss, MAE of each head overall and on near targets
    (< NEAR_RANGE_M; None when the split has none). Leaves the model in eval mode."""
    model.eval()
    n = depth.shape[0]
    sums = torch.zeros(7, dtype=torch.float64, device=depth.device)
    for start in range(0, n, batch_size):
        sl = slice(start, start + batch_size)
        p11, p90 = model(depth[sl])
        t11, t90 = ranges11[sl].clamp(max=C.R_MAX), ranges90[sl].clamp(max=C.R_MAX)
        b = t11.shape[0]
        loss = perception_loss(p11, p90, t11, t90) * b
        e11 = (ranges_from_log(p11) - t11).abs()
        e90 = (ranges_from_log(p90) - t90).abs()
        near11, near90 = t11 < NEAR_RANGE_M, t90 < NEAR_RANGE_M
        sums += torch.stack([
            loss.double(), e11.double().sum(), e90.double().sum(),
            (e11 * near11).double().sum(), near11.double().sum(),
            (e90 * near90).double().sum(), near90.double().sum(),
        ])
    s = sums.tolist()

    def ratio(num: float, den: float) -> float | None:
        return num / den if den > 0 else None

    return {
        "val/loss": s[0] / n,
        "val/mae11_m": s[1] / (n * C.J11),
        "val/mae90_m": s[2] / (n * C.J),
        "val/mae11_near_m": ratio(s[3], s[4]),
        "val/mae90_near_m": ratio(s[5], s[6]),
    }


@dataclass
class EarlyStopping:
    """Early stopping on the validation loss: stop after `patience` epochs without a lower one.

    A NaN loss never counts as lower, so a diverged run stops instead of saving NaN weights.
    """

    patience: int
    best_loss: float = math.inf
    best_epoch: int = -1
    """-1 until an epoch has improved on infinity."""
    bad_epochs: int = 0

    def update(self, loss: float, *, epoch: int) -> bool:
        """Record an epoch's validation loss; True if it is the best so far."""
        if loss < self.best_loss:
            self.best_loss, self.best_epoch, self.bad_epochs = loss, epoch, 0
            return True
        self.bad_epochs += 1
        return False

    @property
    def stop(self) -> bool:
        """Whether `patience` epochs in a row have not improved."""
        return self.bad_epochs >= self.patience


def _progress(enabled: bool) -> Any:
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn)

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TextColumn("{task.fields[info]}"), disable=not enabled)


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


# --- The run --------------------------------------------------------------------------------------

def train_perception(config: Any, *, toml_path: Path | None = None) -> dict[str, Any]:
    """Train the perception net; returns a summary (best epoch, its metrics, output files).

    `config` is a PerceptionConfig, or the trainer's TrainConfig (then the perception-only
    settings come from `toml_path`, else from the defaults).
    """
    if not isinstance(config, PerceptionConfig):
        config = from_train_config(config, toml_path=toml_path)
    config.validate()
    out = Path(config.out)

    # --- Seeding and device -----------------------------------------------------------------
    if config.threads:
        torch.set_num_threads(config.threads)
    device = resolve_device(config.device)
    seed_torch(config.seed)

    # --- Data (whole splits on the device) --------------------------------------------------
    train = read_perception_frames(config.dataset, "train")
    val = read_perception_frames(config.dataset, "val")
    out.mkdir(parents=True, exist_ok=True)  # only once the data loaded: a bad dataset leaves none

    def on_device(array: np.ndarray) -> Tensor:
        with warnings.catch_warnings():
            # Arrow's buffers are read-only; nothing writes into these tensors.
            warnings.simplefilter("ignore", UserWarning)
            return torch.from_numpy(array).to(device)

    tr_depth, tr11, tr90 = on_device(train.depth), on_device(train.ranges11), on_device(
        train.ranges90)
    va_depth, va11, va90 = on_device(val.depth), on_device(val.ranges11), on_device(val.ranges90)
    n_train, n_val = len(train), len(val)
    del train, val  # on CUDA the host copies are no longer needed (11 GB at paper scale)

    # --- Model and optimiser ----------------------------------------------------------------
    model = PerceptionNet().to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    start_epoch, stopper = 0, EarlyStopping(patience=config.patience)
    best_metrics: dict[str, Any] = {}
    metrics_path = out / "metrics.jsonl"
    if config.resume and (out / "last.pt").exists():
        state = ckpt.read_checkpoint(out / "last.pt")
        _check_schedule(state, config=config, where=out / "last.pt")
        model.load_state_dict(state["model_state"])
        optimizer.load_state_dict(state["optimizer_state"])
        start_epoch = int(state["epoch"]) + 1
        stopper = EarlyStopping(patience=config.patience,
                                best_loss=float(state["best_val_loss"]),
                                best_epoch=int(state["best_epoch"]),
                                bad_epochs=int(state["bad_epochs"]))
        best_metrics = dict(state["best_metrics"])
    elif metrics_path.exists():
        metrics_path.unlink()
    (out / "config.json").write_text(config.to_json())

    # One pass over the training frames, or a fixed number of steps (reshuffling as needed).
    steps = config.steps_per_epoch or math.ceil(n_train / config.batch_size)
    meta = {"seed": config.seed, "config": config.to_dict(),
            "parameter_count": count_parameters(model)}
    stopped_early, epochs_run = False, 0

    # --- Loop ---------------------------------------------------------------------------------
    with _progress(config.progress) as progress:
        task = progress.add_task("perception", total=config.epochs, completed=start_epoch,
                                 info="")
        for epoch in range(start_epoch, config.epochs):
            if stopper.stop:
                stopped_early = True
                break
            model.train()
            for group in optimizer.param_groups:
                group["lr"] = scheduled_lr(config.lr, schedule=config.lr_schedule,
                                           epoch=epoch + 1, epochs=config.epochs)
            shuffle = torch.Generator().manual_seed(derive_seed(config.seed, "shuffle", epoch))
            aug_gen = torch.Generator(device=device).manual_seed(
                derive_seed(config.seed, "augment", epoch))
            order = torch.cat([torch.randperm(n_train, generator=shuffle)
                               for _ in range(math.ceil(steps * config.batch_size / n_train))])
            order = order.to(device)
            t0, loss_sum = time.perf_counter(), torch.zeros((), device=device)
            for step in range(steps):
                idx = order[step * config.batch_size:(step + 1) * config.batch_size]
                depth, r11, r90 = tr_depth[idx], tr11[idx], tr90[idx]
                if config.augment.any:
                    depth, r11, r90 = augment(depth, r11, r90, config=config.augment,
                                              generator=aug_gen)
                p11, p90 = model(depth)
                loss = perception_loss(p11, p90, r11, r90)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                loss_sum += loss.detach()
            if device.type == "cuda":
                torch.cuda.synchronize()  # CUDA runs ahead of the host; time the real work
            train_s = time.perf_counter() - t0
            epochs_run += 1
            metrics: dict[str, Any] = {
                "epoch": epoch,
                "lr": optimizer.param_groups[0]["lr"],
                "train/loss": float(loss_sum) / steps,
                "train/images_per_s": steps * config.batch_size / train_s,
                **evaluate(model, va_depth, va11, va90, batch_size=config.eval_batch_size),
            }
            improved = stopper.update(metrics["val/loss"], epoch=epoch)
            if improved:
                best_metrics = metrics
                ckpt.write_checkpoint(out / "best.pt", model=model, epoch=epoch,
                                      metrics=metrics, **meta)
            metrics["best_epoch"] = stopper.best_epoch
            with metrics_path.open("a") as fh:
                fh.write(json.dumps(metrics, sort_keys=True) + "\n")
            ckpt.write_checkpoint(
                out / "last.pt", model=model, epoch=epoch, metrics=metrics,
                extra={"optimizer_state": optimizer.state_dict(),
                       "best_val_loss": stopper.best_loss, "best_epoch": stopper.best_epoch,
                       "bad_epochs": stopper.bad_epochs, "best_metrics": best_metrics},
                **meta)
            info = (f"loss {metrics['train/loss']:.4f}/{metrics['val/loss']:.4f}  "
                    f"mae90 {_fmt(metrics['val/mae90_m'])} m  "
                    f"near {_fmt(metrics['val/mae90_near_m'])} m")
            progress.update(task, advance=1, info=info)
            if config.progress:
                progress.console.print(f"epoch {epoch:3d}  {info}{'  *' if improved else ''}",
                                       highlight=False)

    # --- Export --------------------------------------------------------------------------------
    best_epoch = stopper.best_epoch
    if best_epoch < 0:
        raise TrainError(f"{out}: no epoch finished; nothing to export")
    best = ckpt.read_checkpoint(out / "best.pt")
    model.load_state_dict(best["model_state"])
    ckpt.export_onnx(model, out / "best.onnx", opset=config.onnx_opset,
                     metadata={"epoch": best_epoch, "seed": config.seed,
                               "config": config.to_dict(), "metrics": best_metrics})
    return {
        "out": str(out),
        "device": str(device),
        "best_epoch": best_epoch,
        "epochs_run": epochs_run,
        "stopped_early": stopped_early,
        "best": best_metrics,
        "train_frames": n_train,
        "val_frames": n_val,
        "files": sorted(p.name for p in out.iterdir() if p.is_file()),
    }


def _check_schedule(state: dict[str, Any], *, config: PerceptionConfig, where: Path) -> None:
    """TrainError unless a resumed run keeps the learning-rate schedule of the one it resumes
    (a cosine rate is a function of the epoch count too)."""
    saved = state.get("config", {})
    names = ("lr", "lr_schedule") + (("epochs",) if config.lr_schedule == "cosine" else ())
    for name in names:
        was = saved.get(name, "constant" if name == "lr_schedule" else None)
        if was is not None and was != getattr(config, name):
            raise TrainError(f"{where}: was trained with {name} = {was!r}, this run has "
                             f"{getattr(config, name)!r}; resume needs the same value")


def with_updates(config: PerceptionConfig, **changes: Any) -> PerceptionConfig:
    """A copy with some fields changed (validated)."""
    return replace(config, **changes).validate()


__all__ = [
    "NEAR_RANGE_M",
    "EarlyStopping",
    "PerceptionConfig",
    "evaluate",
    "from_train_config",
    "perception_config",
    "perception_loss",
    "read_perception_toml",
    "resolve_device",
    "train_perception",
    "with_updates",
]
