"""Predictor checkpoints: atomic writes, safe loads, and `load_predictor` for inference.

The writer and readers every checkpoint of frtools goes through live here too, beside the
models they rebuild: `save_checkpoint` (atomic), `read_tagged_checkpoint` (weights-only load,
format tag and schema version checked) and `open_onnx` (an exported model's session and
metadata). The perception checkpoints use them with their own format tag, and a planner that
runs a trained predictor needs nothing from the trainer.

A predictor checkpoint is a plain dict (torch.save) that torch.load(weights_only=True) reads:
  format "frtools.predictor", schema_version, model (state dict), model_config, config (the
  TrainConfig as a dict), risk_threshold, dataset_sha256, seed, epoch, metrics;
last.pt adds the resume state: optimizer, rng_state, best_val_loss, best_epoch, bad_epochs.
"""

from __future__ import annotations

import json
import os
import pickle
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.errors import ModelError
from frtools.models.predictor import (
    FutureRayPredictor,
    Poses,
    PredictorConfig,
    ego_warp,
    kalman_base,
)

FORMAT = "frtools.predictor"

_WEIGHTS_ONLY = "Weights only load failed"
"""How torch.load(weights_only=True) starts its message for a file holding other objects."""
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_REFUSED = re.compile(
    r"WeightsUnpickler error: (Unsupported (?:global|class)\b[^\n]*?)(?:\. |\.?$)", re.MULTILINE)
"""The object weights_only refused ('Unsupported global: GLOBAL numpy...' in torch 2.4 and
later, 'Unsupported class numpy...' before)."""


def save_checkpoint(path: Path, payload: dict[str, Any]) -> Path:
    """torch.save `payload` to `path` through a temporary name, so a kill never leaves half a
    file under the real name."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        torch.save(payload, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def read_checkpoint(path: Path) -> dict[str, Any]:
    """Load a checkpoint dict with weights_only=True; ModelError naming the file if it is not
    an frtools predictor checkpoint of this schema version."""
    return read_tagged_checkpoint(path, fmt=FORMAT, kind="predictor")


def read_tagged_checkpoint(path: Path, *, fmt: str, kind: str) -> dict[str, Any]:
    """Load a checkpoint dict with weights_only=True and check its `format` tag and schema
    version; ModelError naming the file if it is missing, unreadable, not an frtools `kind`
    checkpoint, or of another schema version."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: checkpoint not found")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # unpickling errors come in many types
        raise ModelError(f"{path}: not a readable checkpoint ({_first_line(err)})") from err
    if not isinstance(data, dict) or data.get("format") != fmt:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ModelError(f"{path}: not an frtools {kind} checkpoint (format {found!r})")
    version = data.get("schema_version")
    if version != C.SCHEMA_VERSION:
        raise ModelError(f"{path}: checkpoint schema_version {version!r}, this frtools reads "
                         f"{C.SCHEMA_VERSION}; retrain with this version")
    return data


def _first_line(err: BaseException) -> str:
    """Why torch.load failed, on one line: torch's unpickling errors run to a dozen lines of
    advice about weights_only that does not apply to a file that is not a checkpoint at all.

    A torch.save file that holds more than tensors and plain values (a numpy array, a class)
    is refused by weights_only with "Weights only load failed ... Unsupported global": that is
    said, with the object refused, since the file is neither garbage nor damaged. (Garbage gets
    "Weights only load failed" too, but for an unsupported pickle opcode.)
    """
    text = _ANSI.sub("", str(err))
    refused = _REFUSED.search(text)
    if isinstance(err, pickle.UnpicklingError) and text.lstrip().startswith(_WEIGHTS_ONLY) \
            and refused:
        return f"{type(err).__name__}: {_WEIGHTS_ONLY} ({refused.group(1)})"
    if isinstance(err, pickle.UnpicklingError):
        return f"{type(err).__name__}: not a torch.save file, or a damaged one"
    if isinstance(err, EOFError):
        return "EOFError: empty or cut-short file"
    lines = str(err).strip().splitlines()
    return f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__


def model_from_checkpoint(data: dict[str, Any], *, where: str) -> FutureRayPredictor:
    """Rebuild the model of a checkpoint dict (CPU, eval mode)."""
    model = FutureRayPredictor(PredictorConfig.from_dict(data.get("model_config", {})))
    try:
        model.load_state_dict(data["model"])
    except (KeyError, RuntimeError) as err:
        raise ModelError(f"{where}: weights do not fit the predictor ({err})") from err
    return model.eval()


def threshold_level(risk_threshold: float, scores: Sequence[float] | NDArray[np.float64],
                    risks: Sequence[float] | NDArray[np.float64]) -> float:
    """A risk threshold (a score) in the calibrated risk's units, rounded to float32 as the
    forecaster hands risks to the planner: np.interp over the calibration's knots."""
    return float(np.float32(np.interp(risk_threshold, scores, risks)))


@dataclass
class LoadedPredictor:
    """A trained predictor ready for inference, from best.pt or best.onnx."""

    model: Any
    """FutureRayPredictor (from .pt) or onnxruntime.InferenceSession (from .onnx)."""
    risk_threshold: float
    """Risk probability at or above which the encounter score counts as positive."""
    config: dict[str, Any]
    """The training config the model came from."""
    schema_version: int
    path: Path
    model_config: PredictorConfig = field(default_factory=PredictorConfig)
    """The architecture, with its skip base (what the forecaster's frame conversion assumes)."""
    risk_calibration: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    """(score knots, risk knots) from validation (frtools.train.metrics.risk_calibration);
    None for a model trained before it: its probability is used as it is."""
    calibration_scale_m: float | None = None
    """The analytic risk scale the calibration was fitted in (None: not recorded)."""

    @property
    def level_threshold(self) -> float:
        """risk_threshold in the calibrated risk's units (itself without a calibration)."""
        if self.risk_calibration is None:
            return self.risk_threshold
        return threshold_level(self.risk_threshold, *self.risk_calibration)

    def calibrated(self, risk: ArrayLike) -> NDArray[np.float32]:
        """The risk head's probability in the analytic risk's units (identity without a
        calibration), float32, same shape as `risk`. A score at or above risk_threshold is at
        or above level_threshold and one below it below, whatever the float32 rounding of the
        interpolation (a threshold above every score stays out of reach)."""
        r = np.asarray(risk, dtype=np.float64)
        if self.risk_calibration is None:
            return r.astype(np.float32)
        xs, ys = self.risk_calibration
        level = np.interp(r, xs, ys).astype(np.float32)
        at = np.float32(self.level_threshold)
        below = np.nextafter(at, np.float32(-np.inf))
        kept: NDArray[np.float32] = np.where(r >= self.risk_threshold, np.maximum(level, at),
                                             np.minimum(level, below)).astype(np.float32)
        return kept

    def skip_field(self, history: NDArray[np.floating],
                   context: NDArray[np.floating]) -> NDArray[np.float32] | None:
        """(B, 10, 90) the skip base that predict() would compute outside the graph ("kalman"
        models), None for a model that computes its own inside."""
        cfg = self.model_config
        if not cfg.needs_base or cfg.kalman is None:
            return None
        h = torch.from_numpy(np.ascontiguousarray(history, dtype=np.float32))
        c = torch.from_numpy(np.ascontiguousarray(context, dtype=np.float32))
        return kalman_base(h, c, cfg.kalman).numpy()

    def warp_base(self, history: torch.Tensor, context: torch.Tensor,
                  poses: Poses) -> NDArray[np.float32] | None:
        """(B, 10, 90) the ego_warp / translate skip base from later poses already computed
        (later_poses(history, context, rotate=model_config.rotates): the poses the model's own
        base assumes), for predict() to hand a torch model (the same field its forward would
        compute); None for every other base and for an ONNX graph, which computes its own."""
        cfg = self.model_config
        if not (cfg.skip and cfg.skip_base in ("ego_warp", "translate")
                and isinstance(self.model, torch.nn.Module)):
            return None
        return ego_warp(history, context, poses=poses).numpy()

    def predict(self, history: NDArray[np.floating], context: NDArray[np.floating],
                base: NDArray[np.floating] | None = None
                ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """history (B, 5, 90) metres, context (B, 6) -> ranges (B, 10, 90) metres, risk (B,)
        probability. Unbatched (5, 90) and (6,) inputs give (10, 90) and a 0-d risk. base: the
        batched skip_field of the same inputs where the caller has it already."""
        h = np.ascontiguousarray(history, dtype=np.float32)
        c = np.ascontiguousarray(context, dtype=np.float32)
        single = h.ndim == 2
        if single:
            h, c = h[None], c[None]
        if h.shape[1:] != (C.HISTORY, C.J) or c.shape != (h.shape[0], C.CONTEXT_DIM):
            raise ModelError(f"{self.path}: predict() wants history (B, {C.HISTORY}, {C.J}) "
                             f"and context (B, {C.CONTEXT_DIM}); got {h.shape} and {c.shape}")
        b = self.skip_field(h, c) if base is None \
            else np.ascontiguousarray(base, dtype=np.float32).reshape(len(h), C.K, C.J)
        if isinstance(self.model, torch.nn.Module):
            with torch.no_grad():
                ranges_t, logit = self.model(torch.from_numpy(h), torch.from_numpy(c),
                                             None if b is None else torch.from_numpy(b))
            ranges = ranges_t.numpy()
            risk = torch.sigmoid(logit).numpy()
        else:
            feed = {"history": h, "context": c}
            if b is not None:  # the base is an input of the graph
                feed["base"] = b
            ranges, risk = self.model.run(None, feed)
        ranges = np.asarray(ranges, dtype=np.float32)
        risk = np.asarray(risk, dtype=np.float32)
        return (ranges[0], risk[0]) if single else (ranges, risk)


def load_predictor(path: Path | str) -> LoadedPredictor:
    """Load best.pt / last.pt (torch) or best.onnx (onnxruntime) for inference."""
    path = Path(path)
    if path.suffix == ".onnx":
        return _load_onnx(path)
    data = read_checkpoint(path)
    model = model_from_checkpoint(data, where=str(path))
    table, scale = _calibration(data.get("risk_calibration"), where=path)
    return LoadedPredictor(model=model,
                           risk_threshold=float(data.get("risk_threshold", 0.5)),
                           config=dict(data.get("config", {})),
                           schema_version=int(data["schema_version"]), path=path,
                           model_config=model.config, risk_calibration=table,
                           calibration_scale_m=scale)


def open_onnx(path: Path, *, input_names: tuple[tuple[str, ...], ...], threads: int = 1
              ) -> tuple[Any, dict[str, str], int]:
    """(onnxruntime session, frtools metadata, schema version) of an exported model; ModelError
    naming the file if it is missing, not loadable, has other inputs or another schema version.

    input_names: the input-name tuples the graph may have (one of them must match).
    threads: intra-op threads (0 = onnxruntime's default of one per core). One is the default:
    inference runs beside the simulator, and more threads spin-wait for the same cores."""
    import onnxruntime as ort

    if not path.is_file():
        raise ModelError(f"{path}: ONNX model not found")
    try:
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        session = ort.InferenceSession(str(path), sess_options=options,
                                       providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own untyped errors
        raise ModelError(f"{path}: not a loadable ONNX model ({err})") from err
    meta = dict(session.get_modelmeta().custom_metadata_map)
    names = tuple(i.name for i in session.get_inputs())
    if names not in input_names:
        expected = " or ".join(str(list(a)) for a in input_names)
        raise ModelError(f"{path}: inputs {list(names)}, expected {expected}")
    try:
        version = int(meta.get("frtools.schema_version", "-1"))
    except ValueError:
        version = -1
    if version != C.SCHEMA_VERSION:
        raise ModelError(f"{path}: model schema_version {version}, this frtools reads "
                         f"{C.SCHEMA_VERSION}; retrain with this version")
    return session, meta, version


def _load_onnx(path: Path) -> LoadedPredictor:
    session, meta, version = open_onnx(path, input_names=(("history", "context"),
                                                          ("history", "context", "base")))
    config = json.loads(meta.get("frtools.config", "{}"))
    stored = meta.get("frtools.model_config")  # exports before it: the training config's base
    model_config = PredictorConfig.from_dict(json.loads(stored)) if stored is not None \
        else PredictorConfig(skip_base=str(config.get("skip_base", "current")))
    with_base = len(session.get_inputs()) == 3
    if with_base != model_config.needs_base:
        raise ModelError(f"{path}: a model with skip base {model_config.skip_base!r} "
                         f"{'does not take' if with_base else 'needs'} a 'base' input")
    table, scale = _calibration(meta.get("frtools.risk_calibration"), where=path)
    return LoadedPredictor(model=session,
                           risk_threshold=float(meta.get("frtools.risk_threshold", "0.5")),
                           config=config, schema_version=version, path=path,
                           model_config=model_config, risk_calibration=table,
                           calibration_scale_m=scale)


def _calibration(stored: Any, *, where: Path
                 ) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64]] | None, float | None]:
    """A stored {"score": [...], "risk": [...], "scale_m": ...} calibration (a dict in best.pt,
    its JSON in the ONNX metadata) as LoadedPredictor's (risk_calibration, calibration_scale_m):
    the arrays and the scale (None where not recorded); (None, None) without one. ModelError
    naming the file where it is malformed."""
    if stored is None:
        return None, None
    try:
        table = json.loads(stored) if isinstance(stored, str) else stored
        xs = np.asarray(table["score"], dtype=np.float64)
        ys = np.asarray(table["risk"], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as err:  # JSONDecodeError is a ValueError
        raise ModelError(f"{where}: risk_calibration is not a score / risk table ({err})"
                         ) from err
    if (xs.ndim != 1 or xs.shape != ys.shape or len(xs) < 2
            or not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys)))
            or np.any(np.diff(xs) <= 0) or np.any(np.diff(ys) < 0)
            or ys[0] < 0.0 or ys[-1] > 1.0):
        raise ModelError(f"{where}: risk_calibration needs two or more increasing score knots "
                         "with non-decreasing risks in [0, 1]")
    scale = table.get("scale_m")
    return (xs, ys), float(scale) if isinstance(scale, int | float) else None


__all__ = ["FORMAT", "LoadedPredictor", "load_predictor", "model_from_checkpoint", "open_onnx",
           "read_checkpoint", "read_tagged_checkpoint", "save_checkpoint", "threshold_level"]
