"""Writing perception checkpoints and best.onnx, in the predictor's formats
(frtools/models/checkpoint.py, frtools/train/export.py) with their own format tag; reading them
back is frtools.models.perception's.

A checkpoint is a plain dict that torch.load(weights_only=True) reads:
  format "frtools.perception", schema_version, frtools_version, model_state (state dict), config
  (the PerceptionConfig as a dict), seed, epoch, metrics, parameter_count;
last.pt adds the resume state: optimizer_state, best_val_loss, best_epoch, bad_epochs, best_metrics.

best.onnx takes `depth` (B, 90, 160) float32 metres (0 = no return) and returns `ranges11`
(B, 11) and `ranges90` (B, 90) in metres: the log2 preprocessing and the exp2 of the heads are in
the graph, so the file is self-contained. Metadata goes under `frtools.*` keys.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from frtools import __version__
from frtools import constants as C
from frtools.models.checkpoint import save_checkpoint
from frtools.models.perception import FORMAT, INPUT_NAMES, OUTPUT_NAMES, MetresOutput, PerceptionNet
from frtools.train.export import write_onnx


def write_checkpoint(path: Path, *, model: nn.Module, epoch: int, metrics: dict[str, Any],
                     seed: int, config: dict[str, Any], parameter_count: int,
                     extra: dict[str, Any] | None = None) -> Path:
    """Save the model's weights with the run's metadata (atomically, via save_checkpoint)."""
    payload: dict[str, Any] = {
        "format": FORMAT,
        "schema_version": C.SCHEMA_VERSION,
        "frtools_version": __version__,
        "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "config": config,
        "seed": seed,
        "epoch": epoch,
        "metrics": metrics,
        "parameter_count": parameter_count,
        **(extra or {}),
    }
    return save_checkpoint(path, payload)


def export_onnx(model: PerceptionNet, path: Path, *, opset: int = 17,
                metadata: dict[str, Any] | None = None) -> Path:
    """Write `model` (eval mode) as ONNX to `path` (temp name, then renamed); dynamic batch.

    metadata values are stored as strings (dicts and lists as JSON) under 'frtools.<key>', with
    format and schema_version always set.
    """
    was_training = model.training
    device = next(model.parameters()).device
    example = (torch.full((2, C.CAM_HEIGHT, C.CAM_WIDTH), 2.0, device=device),)
    fields = {"format": FORMAT, "schema_version": C.SCHEMA_VERSION,
              "frtools_version": __version__, **(metadata or {})}
    try:
        return write_onnx(MetresOutput(model).eval(), example, path, input_names=INPUT_NAMES,
                          output_names=OUTPUT_NAMES, opset=opset, metadata=fields)
    finally:
        model.train(was_training)


__all__ = ["export_onnx", "write_checkpoint"]
