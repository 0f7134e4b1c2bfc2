"""Training the depth-to-range perception net (paper, section 4, eq. perception-loss; section 5).

    L_per = MSE(y11_hat, log2 y11) + MSE(y90_hat, log2 y90)

Adam at 1e-3 (constant, or annealed with lr_schedule = "cosine"), batch 128, early stopping on
the validation loss. A run writes into its output folder: config.json, metrics.jsonl (one line
per epoch, metres for both heads, the epoch's learning rate as "lr"), best.pt, last.pt and
best.onnx. The same code runs on CUDA, with the whole split held on the device.
"""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from frtools import constants as C
from frtools.errors import TrainError
from frtools.models.perception import (
    PerceptionNet,
    count_parameters,
    log_ranges,
    ranges_from_log,
    read_checkpoint,
)
from frtools.seeding import derive_seed, seed_torch
from frtools.train.perception.augment import augment
from frtools.train.perception.checkpoint import export_onnx, write_checkpoint
from frtools.train.perception.config import PerceptionConfig, from_train_config
from frtools.train.perception.data import read_perception_frames
from frtools.train.runner import (
    EarlyStopping,
    MetricsLog,
    check_same_settings,
    progress_display,
    remove_stale,
    require_keys,
    resolve_device,
    set_epoch_lr,
)

NEAR_RANGE_M = 1.5
"""Targets below this (m) count as near for the `*_near_m` metrics."""

RESUME_STATE = ("optimizer_state", "best_val_loss", "best_epoch", "bad_epochs", "best_metrics")
"""What last.pt adds to a checkpoint so that a run can go on from it."""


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
    metrics_log = MetricsLog(out / "metrics.jsonl")
    if config.resume and (out / "last.pt").exists():
        state = read_checkpoint(out / "last.pt")
        check_same_settings(state.get("config", {}), config, names=("lr", "lr_schedule"),
                            where=out / "last.pt", defaults={"lr_schedule": "constant"})
        require_keys(state, RESUME_STATE, where=out / "last.pt")
        model.load_state_dict(state["model_state"])
        optimizer.load_state_dict(state["optimizer_state"])
        start_epoch = int(state["epoch"]) + 1
        stopper = EarlyStopping(patience=config.patience,
                                best_loss=float(state["best_val_loss"]),
                                best_epoch=int(state["best_epoch"]),
                                bad_epochs=int(state["bad_epochs"]))
        best_metrics = dict(state["best_metrics"])
        metrics_log.keep_until(start_epoch - 1)
    else:
        remove_stale(out, ("best.pt", "last.pt", "best.onnx"))
        metrics_log.restart()
    (out / "config.json").write_text(config.to_json())

    # One pass over the training frames, or a fixed number of steps (reshuffling as needed).
    steps = config.steps_per_epoch or math.ceil(n_train / config.batch_size)
    meta = {"seed": config.seed, "config": config.to_dict(),
            "parameter_count": count_parameters(model)}
    stopped_early, epochs_run = False, 0

    # --- Loop ---------------------------------------------------------------------------------
    with progress_display(enabled=config.progress, info=True) as progress:
        task = progress.add_task("perception", total=config.epochs, completed=start_epoch,
                                 info="")
        for epoch in range(start_epoch, config.epochs):
            if stopper.stop:
                stopped_early = True
                break
            model.train()
            set_epoch_lr(optimizer, config, epoch + 1)  # epochs are 0-based here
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
                loss.backward()  # type: ignore[no-untyped-call]  # torch: unannotated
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
                write_checkpoint(out / "best.pt", model=model, epoch=epoch, metrics=metrics,
                                 **meta)
            metrics["best_epoch"] = stopper.best_epoch
            metrics_log.append(metrics, sort_keys=True)
            write_checkpoint(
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
    best = read_checkpoint(out / "best.pt")
    model.load_state_dict(best["model_state"])
    export_onnx(model, out / "best.onnx", opset=config.onnx_opset,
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


__all__ = ["NEAR_RANGE_M", "RESUME_STATE", "evaluate", "perception_loss", "train_perception"]
