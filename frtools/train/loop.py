"""`frtools train --model predictor`: the FutureRay predictor from Parquet tables.

Read top to bottom: seeding and device, data, model and optimizer, resume, the epoch loop
(train, validate, early stopping, checkpoints, metrics.jsonl with the epoch's learning rate as
"lr"), then the best model's ONNX export.

Exact resume: the initial weights come from the seed, each epoch's shuffle from (seed, epoch),
and last.pt holds the weights, the Adam state and the early-stopping state at the end of an
epoch. So on the CPU a run that is killed and resumed ends with the same weights as one that
was not.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from frtools import constants as C
from frtools.console import make_console
from frtools.errors import TrainError
from frtools.models.checkpoint import FORMAT, read_checkpoint, save_checkpoint, threshold_level
from frtools.models.predictor import FutureRayPredictor, PredictorConfig, count_parameters
from frtools.planner.config import default_config as default_planner_config
from frtools.seeding import derive_seed, seed_torch
from frtools.train.config import TrainConfig, scheduled_lr
from frtools.train.data import SampleTensors, load_split, manifest_sha256, read_manifest
from frtools.train.export import export_onnx
from frtools.train.losses import LOSS_KEYS, LossSettings, predictor_loss
from frtools.train.metrics import ForecastAccumulator, risk_calibration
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

EpochHook = Callable[[int, dict[str, Any]], None]


def epoch_lr(config: TrainConfig, epoch: int) -> float:
    """The learning rate of 1-based `epoch` under config.lr_schedule (see TrainConfig)."""
    return scheduled_lr(config.lr, schedule=config.lr_schedule, epoch=epoch,
                        epochs=config.epochs)

# Fields that must match between a run and its resume, or the resumed run is another run.
_RESUME_FIELDS = ("model", "batch_size", "lr", "lr_schedule", "seed", "softmin_temperature",
                  "overestimation_factor", "trigger_smoothing", "clearance_weight",
                  "trigger_weight", "risk_weight", "curriculum_static_epochs", "skip_base",
                  "ray_weighting")
PHASES = ("static", "mixture")
"""Curriculum phases (TrainConfig.curriculum_static_epochs), in the order a run goes through."""


@dataclass(frozen=True)
class TrainResult:
    """What a finished run reports."""

    out: Path
    best_epoch: int
    """1-based epoch of best.pt."""
    epochs_run: int
    stopped_early: bool
    metrics: dict[str, float]
    """The best epoch's validation figures (val/*)."""
    risk_threshold: float
    files: dict[str, str] = field(default_factory=dict)


def epoch_order(seed: int, epoch: int, n: int, device: torch.device) -> torch.Tensor:
    """The shuffle of epoch `epoch` (0-based): a pure function of (seed, epoch)."""
    gen = torch.Generator().manual_seed(derive_seed(seed, "shuffle", epoch))
    return torch.randperm(n, generator=gen).to(device)


def curriculum_phase(config: TrainConfig, epoch: int) -> str:
    """The PHASES entry of 1-based `epoch`: static for the first curriculum_static_epochs."""
    return "static" if epoch <= config.curriculum_static_epochs else "mixture"


def curriculum_order(seed: int, epoch: int, static: torch.Tensor, *, phase: str) -> torch.Tensor:
    """The train-sample indices of 0-based `epoch`, shuffled: only the static-stratum ones
    (`static`, (N,) bool) in the static phase, all of them in the mixture phase. The shuffle
    is epoch_order's, a pure function of (seed, epoch), over the phase's samples."""
    if phase == "mixture":
        return epoch_order(seed, epoch, len(static), static.device)
    pool = torch.nonzero(static, as_tuple=False).squeeze(1)
    return pool[epoch_order(seed, epoch, len(pool), static.device)]


def _rows(t: torch.Tensor, idx: torch.Tensor | slice) -> torch.Tensor:
    # index_select is about twice as fast as t[idx] for a gather of rows.
    return t[idx] if isinstance(idx, slice) else t.index_select(0, idx)


def train_epoch(model: FutureRayPredictor, optimizer: torch.optim.Optimizer,
                data: SampleTensors, *, order: torch.Tensor, batch_size: int,
                settings: LossSettings, on_batch: Callable[[], None] | None = None
                ) -> dict[str, float]:
    """One pass over `data` in `order`; returns the sample-weighted mean of each loss term."""
    model.train()
    sums = torch.zeros(len(LOSS_KEYS), device=data.history.device)
    for start in range(0, len(order), batch_size):
        idx = order[start:start + batch_size]
        ranges, risk_logit = model(_rows(data.history, idx), _rows(data.context, idx),
                                   None if data.base is None else _rows(data.base, idx))
        terms = predictor_loss(ranges, risk_logit, target=_rows(data.future, idx),
                               trigger=_rows(data.trigger, idx),
                               encounter=_rows(data.encounter, idx), settings=settings,
                               target_min=None if data.target_min is None
                               else _rows(data.target_min, idx))
        optimizer.zero_grad(set_to_none=True)
        terms["losses/total"].backward()  # type: ignore[no-untyped-call]  # torch: unannotated
        optimizer.step()
        sums += torch.stack([terms[k].detach() for k in LOSS_KEYS]) * len(idx)
        if on_batch is not None:
            on_batch()
    means = (sums / len(order)).tolist()
    return dict(zip(LOSS_KEYS, means, strict=True))


@torch.no_grad()
def evaluate(model: FutureRayPredictor | None, data: SampleTensors, *, batch_size: int,
             settings: LossSettings, static_fp_rate: float) -> dict[str, float]:
    """Validation loss (val/loss and its terms val/ray, val/clr, val/trig, val/risk,
    sample-weighted over minibatches) and the val/* figures.

    model=None scores persistence (the current field repeated, risk 0.5): the baseline that the
    same figures are set beside.
    """
    if model is not None:
        model.eval()
    acc = ForecastAccumulator()
    sums = dict.fromkeys(LOSS_KEYS, 0.0)
    for start in range(0, len(data), batch_size):
        sl = slice(start, start + batch_size)
        if model is None:
            ranges = data.history[sl, -1:, :].expand(-1, C.K, -1)
            risk_logit = torch.zeros(ranges.shape[0], device=ranges.device)
        else:
            ranges, risk_logit = model(data.history[sl], data.context[sl],
                                       None if data.base is None else data.base[sl])
        terms = predictor_loss(ranges, risk_logit, target=data.future[sl],
                               trigger=data.trigger[sl], encounter=data.encounter[sl],
                               settings=settings, target_min=None if data.target_min is None
                               else _rows(data.target_min, sl))
        for key in LOSS_KEYS:
            sums[key] += float(terms[key]) * len(ranges)
        acc.update(pred=ranges.cpu().numpy(), target=data.future[sl].cpu().numpy(),
                   trigger=data.trigger[sl].cpu().numpy() > 0.5,
                   risk=torch.sigmoid(risk_logit).cpu().numpy(),
                   encounter=data.encounter[sl].cpu().numpy() > 0.5,
                   static=data.static[sl].cpu().numpy())
    losses = {"val/" + key.split("/")[1]: total / len(data) for key, total in sums.items()}
    losses["val/loss"] = losses.pop("val/total")
    return {**losses, **acc.result(static_fp_rate=static_fp_rate)}


def calibrate_risk(model: FutureRayPredictor, data: SampleTensors, *,
                   batch_size: int) -> dict[str, Any]:
    """The risk head's calibration on `data` (frtools.train.metrics.risk_calibration), as stored
    in best.pt and the ONNX metadata: {"score": [...], "risk": [...], "scale_m": ...}, the
    analytic risk's scale taken from the planner's settings."""
    model.eval()
    scores = []
    with torch.no_grad():
        for start in range(0, len(data), batch_size):
            sl = slice(start, start + batch_size)
            _, logit = model(data.history[sl], data.context[sl],
                             None if data.base is None else data.base[sl])
            scores.append(torch.sigmoid(logit).cpu().numpy())
    low = data.future.reshape(len(data), -1).min(dim=1).values.cpu().numpy()
    scale = default_planner_config().risk.analytic_scale_m
    xs, ys = risk_calibration(np.concatenate(scores) if scores else np.zeros(0), low,
                              scale_m=scale)
    return {"score": xs.tolist(), "risk": ys.tolist(), "scale_m": scale}


def persistence_mae(data: SampleTensors) -> float:
    """MAE over all entries of repeating the current field (the baseline to beat), metres."""
    return float((data.future - data.history[:, -1:, :]).abs().mean())


def _epoch_line(record: dict[str, Any]) -> str:
    def cm(key: str) -> str:
        return f"{record[key]:.3f}"

    def pct(key: str) -> str:
        v = record[key]
        return "  n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:5.1%}"

    return (f"epoch {record['epoch']:3d}  loss {record['losses/total']:.4f}  "
            f"ray {cm('losses/ray')}  clr {cm('losses/clr')}  trig {cm('losses/trig')}  "
            f"risk {cm('losses/risk')}\n"
            f"  val loss {record['val/loss']:.4f}  ray {cm('val/ray')}  MAE {cm('val/mae_all')}"
            f"  first3 "
            f"{cm('val/mae_first3')}  center-min {cm('val/mae_center_min')} m"
            f"{'  (best)' if record['best'] else ''}"
            f"{'  (static phase)' if record.get('phase') == 'static' else ''}\n"
            f"  trigger sens {pct('val/trigger_sens')}  spec {pct('val/trigger_spec')}  "
            f"risk AUROC {cm('val/risk_auroc')}")


def _json_safe(record: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in record.items()}


def train_predictor(config: TrainConfig, *, on_epoch_end: EpochHook | None = None,
                    console: Any = None) -> TrainResult:
    """Train the FutureRay predictor as `config` says; see the module docstring.

    on_epoch_end(epoch, record) runs after each epoch's checkpoints are on disk (1-based epoch).
    """
    config = config.validate()
    out = Path(config.out)
    if console is None:
        console = make_console(quiet=not config.progress)

    # --- Seeding and device ---------------------------------------------------------------------
    if config.threads:
        torch.set_num_threads(config.threads)
    device = resolve_device(config.device)
    seed_torch(config.seed)

    # --- Data -----------------------------------------------------------------------------------
    manifest = read_manifest(config.dataset)
    dataset_sha = manifest_sha256(config.dataset)
    temperature = config.softmin_temperature
    train = load_split(config.dataset, "train", device=device).with_target_minima(temperature)
    val = load_split(config.dataset, "val", device=device).with_target_minima(temperature)
    console.print(f"dataset {config.dataset}: {len(train)} train / {len(val)} val samples, "
                  f"manifest sha256 {dataset_sha[:12]}")
    out.mkdir(parents=True, exist_ok=True)  # only once the data loaded: a bad dataset leaves none
    settings = LossSettings.from_config(config)
    baseline = evaluate(None, val, batch_size=config.eval_batch_size, settings=settings,
                        static_fp_rate=config.static_fp_rate)
    console.print(f"persistence on val: MAE {baseline['val/mae_all']:.3f}  first3 "
                  f"{baseline['val/mae_first3']:.3f}  center-min "
                  f"{baseline['val/mae_center_min']:.3f} m  ray loss {baseline['val/ray']:.3f}  "
                  f"trigger sens {baseline['val/trigger_sens']:.1%}  spec "
                  f"{baseline['val/trigger_spec']:.1%}; device {device}")

    # --- Model and optimizer --------------------------------------------------------------------
    model_config = PredictorConfig(
        skip_base=config.skip_base,
        kalman=asdict(default_planner_config().kalman) if config.skip_base == "kalman" else None)
    model = FutureRayPredictor(model_config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    console.print(f"FutureRayPredictor: {count_parameters(model):,} trainable parameters")
    if config.skip_base != "current":  # a function of the inputs: computed once, not per epoch
        train, val = train.with_base(model.skip_field), val.with_base(model.skip_field)
    n_static = int(train.static.sum())
    if config.curriculum_static_epochs and n_static == 0:
        raise TrainError(f"{config.dataset}/train: curriculum_static_epochs = "
                         f"{config.curriculum_static_epochs}, but the split has no "
                         "static-stratum samples")

    # --- Resume ---------------------------------------------------------------------------------
    # Epochs are 1-based here, and best_epoch 0 means "none yet".
    start_epoch, stopper, stopped = 0, EarlyStopping(config.patience, best_epoch=0), False
    last_path, best_path = out / "last.pt", out / "best.pt"
    metrics_log = MetricsLog(out / "metrics.jsonl")
    if config.resume and last_path.exists():
        state = read_checkpoint(last_path)
        _check_resumable(state, config=config, dataset_sha=dataset_sha, where=last_path)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng_state"])
        start_epoch = int(state["epoch"])
        stopper = EarlyStopping(config.patience, best_loss=float(state["best_val_loss"]),
                                best_epoch=int(state["best_epoch"]),
                                bad_epochs=int(state["bad_epochs"]))
        stopped = bool(state["stopped_early"])
        metrics_log.keep_until(start_epoch)
        console.print(f"resuming from {last_path} after epoch {start_epoch}")
    else:
        if config.resume:
            console.print(f"no {last_path} to resume from; starting a new run")
        remove_stale(out, ("best.pt", "last.pt", "best.onnx", "summary.json"))
        metrics_log.restart()
    (out / "config.json").write_text(config.to_json())

    def payload(epoch: int, metrics: dict[str, Any], *, resume_state: bool) -> dict[str, Any]:
        data: dict[str, Any] = {
            "format": FORMAT, "schema_version": C.SCHEMA_VERSION,
            "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            "model_config": model_config.to_dict(), "config": config.to_dict(),
            "risk_threshold": float(metrics["val/risk_threshold"]),
            "dataset_sha256": dataset_sha,
            "dataset_schema_version": manifest.get("schema_version"),
            "seed": config.seed, "epoch": epoch,
            "metrics": _json_safe({k: v for k, v in metrics.items() if k.startswith("val/")}),
        }
        if resume_state:
            data.update(optimizer=optimizer.state_dict(), rng_state=torch.get_rng_state(),
                        best_val_loss=stopper.best_loss, best_epoch=stopper.best_epoch,
                        bad_epochs=stopper.bad_epochs, stopped_early=stopped)
        return data

    # --- Epoch loop -----------------------------------------------------------------------------
    epoch = start_epoch
    last_epoch = start_epoch if stopped else config.epochs
    with progress_display(enabled=config.progress, console=console, remaining=True,
                          transient=True) as progress:
        for epoch in range(start_epoch + 1, last_epoch + 1):
            phase = curriculum_phase(config, epoch)
            order = curriculum_order(config.seed, epoch - 1, train.static, phase=phase)
            task = progress.add_task(f"epoch {epoch}/{config.epochs} ({phase})",
                                     total=math.ceil(len(order) / config.batch_size))
            t0 = time.perf_counter()
            set_epoch_lr(optimizer, config, epoch)
            losses = train_epoch(model, optimizer, train, order=order,
                                 batch_size=config.batch_size, settings=settings,
                                 on_batch=functools.partial(progress.advance, task))
            train_s = time.perf_counter() - t0
            if not math.isfinite(losses["losses/total"]):
                raise TrainError(f"{out}: epoch {epoch}: the training loss is not finite "
                                 f"(lr {config.lr} too high, or bad values in the dataset)")
            progress.remove_task(task)
            val_metrics = evaluate(model, val, batch_size=config.eval_batch_size,
                                   settings=settings, static_fp_rate=config.static_fp_rate)
            # Static-phase epochs are not candidates, so they neither improve nor count as bad.
            improved = (phase == "mixture"
                        and stopper.update(val_metrics["val/loss"], epoch=epoch))
            stopped = stopper.stop
            # The rate the optimizer used this epoch (set above), so a log shows the schedule.
            record = {"epoch": epoch, "lr": optimizer.param_groups[0]["lr"], "phase": phase,
                      "train_samples": len(order), **losses, **val_metrics, "best": improved,
                      "time/train_s": train_s, "time/samples_per_s": len(order) / train_s}
            if improved:
                save_checkpoint(best_path, payload(epoch, record, resume_state=False))
            metrics_log.append(_json_safe(record))
            save_checkpoint(last_path, payload(epoch, record, resume_state=True))
            console.print(_epoch_line(record))
            if on_epoch_end is not None:
                on_epoch_end(epoch, record)
            if stopped:
                console.print(f"early stop: no lower validation loss for {config.patience} "
                              f"epochs")
                break

    # --- Best model: ONNX export ----------------------------------------------------------------
    if not best_path.exists():
        raise TrainError(f"{out}: no epoch finished, so there is no best.pt")
    best = read_checkpoint(best_path)
    model.load_state_dict(best["model"])
    best["risk_calibration"] = calibrate_risk(model, val, batch_size=config.eval_batch_size)
    save_checkpoint(best_path, best)
    knots = best["risk_calibration"]
    console.print(f"risk calibration on val ({len(knots['score'])} knots): the threshold "
                  f"{best['risk_threshold']:.3f} is level "
                  f"{threshold_level(best['risk_threshold'], knots['score'], knots['risk']):.3f} "
                  "of the analytic risk")
    model.eval()
    export_onnx(model.cpu(), out / "best.onnx", opset=config.onnx_opset, metadata={
        "schema_version": C.SCHEMA_VERSION, "risk_threshold": best["risk_threshold"],
        "risk_calibration": best["risk_calibration"],
        "config": config.to_dict(), "dataset_sha256": dataset_sha, "epoch": best["epoch"],
        "seed": config.seed, "model_config": model.config.to_dict()})
    result = TrainResult(out=out, best_epoch=int(best["epoch"]), epochs_run=epoch,
                         stopped_early=stopped, metrics=dict(best["metrics"]),
                         risk_threshold=float(best["risk_threshold"]),
                         files={name: str(out / name) for name in
                                ("config.json", "metrics.jsonl", "best.pt", "last.pt",
                                 "best.onnx")})
    (out / "summary.json").write_text(json.dumps({
        "best_epoch": result.best_epoch, "epochs_run": result.epochs_run,
        "stopped_early": result.stopped_early, "risk_threshold": result.risk_threshold,
        "metrics": result.metrics, "persistence_val_mae": persistence_mae(val),
        "persistence": _json_safe({k: v for k, v in baseline.items()
                                   if not k.startswith("val/risk")})},
        indent=2, sort_keys=True) + "\n")
    return result


def _check_resumable(state: dict[str, Any], *, config: TrainConfig, dataset_sha: str,
                     where: Path) -> None:
    if state.get("dataset_sha256") != dataset_sha:
        raise TrainError(f"{where}: trained on another dataset (manifest sha256 "
                         f"{str(state.get('dataset_sha256'))[:12]}, now {dataset_sha[:12]}); "
                         "resume needs the same dataset")
    # Runs saved before these fields existed trained without a curriculum, from the current
    # field, with the paper's ray weights.
    check_same_settings(state.get("config", {}), config, names=_RESUME_FIELDS, where=where,
                        defaults={"curriculum_static_epochs": 0, "skip_base": "current",
                                  "ray_weighting": "paper"})
    require_keys(state, ("optimizer", "rng_state", "best_val_loss", "best_epoch", "bad_epochs"),
                 where=where)


__all__ = ["PHASES", "TrainResult", "curriculum_order", "curriculum_phase", "epoch_lr",
           "epoch_order", "evaluate", "persistence_mae",
           "train_epoch", "train_predictor"]
