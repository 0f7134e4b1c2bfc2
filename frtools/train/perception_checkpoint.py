"""Perception checkpoints and ONNX export, in the predictor's formats
(frtools/models/checkpoint.py, frtools/train/export.py), with their own format tag.

A checkpoint is a plain dict that torch.load(weights_only=True) reads:
  format "frtools.perception", schema_version, frtools_version, model_state (state dict), config
  (the PerceptionConfig as a dict), seed, epoch, metrics, parameter_count;
last.pt adds the resume state: optimizer_state, best_val_loss, best_epoch, bad_epochs, best_metrics.

best.onnx takes `depth` (B, 90, 160) float32 metres (0 = no return) and returns `ranges11`
(B, 11) and `ranges90` (B, 90) in metres: the log2 preprocessing and the exp2 of the heads are in
the graph, so the file is self-contained. Metadata goes under `frtools.*` keys.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from frtools import __version__
from frtools import constants as C
from frtools.errors import ModelError
from frtools.models.checkpoint import read_tagged_checkpoint, save_checkpoint
from frtools.models.perception import PerceptionNet, ranges_from_log

FORMAT = "frtools.perception"
INPUT_NAMES = ("depth",)
OUTPUT_NAMES = ("ranges11", "ranges90")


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


def read_checkpoint(path: Path) -> dict[str, Any]:
    """Load a perception checkpoint with weights_only=True; ModelError naming the file if it is
    missing, unreadable, not a perception checkpoint, or of another schema version."""
    return read_tagged_checkpoint(path, fmt=FORMAT, kind="perception")


def model_from_checkpoint(data: dict[str, Any], *, where: str) -> PerceptionNet:
    """Rebuild the net of a checkpoint dict (CPU, eval mode)."""
    model = PerceptionNet()
    try:
        model.load_state_dict(data["model_state"])
    except (KeyError, RuntimeError) as err:
        raise ModelError(f"{where}: weights do not fit the perception net ({err})") from err
    return model.eval()


class MetresOutput(nn.Module):
    """The net with its log2 heads turned into metres: depth (B, 90, 160) m -> (ranges11 (B, 11),
    ranges90 (B, 90)) m. What best.onnx computes, and what load_perception runs from a .pt."""

    def __init__(self, model: PerceptionNet) -> None:
        super().__init__()
        self.model = model

    def forward(self, depth_m: Tensor) -> tuple[Tensor, Tensor]:
        """(B, 90, 160) metres -> ranges in metres."""
        log11, log90 = self.model(depth_m)
        return ranges_from_log(log11), ranges_from_log(log90)


def export_onnx(model: PerceptionNet, path: Path, *, opset: int = 17,
                metadata: dict[str, Any] | None = None) -> Path:
    """Write `model` (eval mode) as ONNX to `path` (temp name, then renamed); dynamic batch.

    metadata values are stored as strings (dicts and lists as JSON) under 'frtools.<key>', with
    format and schema_version always set.
    """
    import onnx

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    was_training = model.training
    wrapper = MetresOutput(model).eval()
    device = next(model.parameters()).device
    example = (torch.full((2, C.CAM_HEIGHT, C.CAM_WIDTH), 2.0, device=device),)
    dynamic = {name: {0: "batch"} for name in (*INPUT_NAMES, *OUTPUT_NAMES)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter warns about itself
        torch.onnx.export(wrapper, example, str(tmp), input_names=list(INPUT_NAMES),
                          output_names=list(OUTPUT_NAMES), dynamic_axes=dynamic,
                          opset_version=opset, dynamo=False)
    model.train(was_training)
    proto = onnx.load(str(tmp))
    fields = {"format": FORMAT, "schema_version": C.SCHEMA_VERSION,
              "frtools_version": __version__, **(metadata or {})}
    for key, value in fields.items():
        entry = proto.metadata_props.add()
        entry.key = f"frtools.{key}"
        entry.value = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
    onnx.save(proto, str(tmp))
    os.replace(tmp, path)
    return path


__all__ = ["FORMAT", "INPUT_NAMES", "OUTPUT_NAMES", "MetresOutput", "export_onnx",
           "model_from_checkpoint", "read_checkpoint", "write_checkpoint"]
