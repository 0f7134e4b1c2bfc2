"""ONNX export of a trained predictor: inputs history, context (and base, the skip base, for a
model whose base is computed outside the graph: skip_base "kalman"); outputs ranges, risk.

`risk` in the ONNX graph is the probability sigmoid(risk_logit), so the file is self-contained
for inference (input normalisation is inside the model too). Run metadata (schema version,
risk threshold, config) goes into the model's metadata_props under `frtools.*` keys.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import nn

from frtools import constants as C

INPUT_NAMES = ("history", "context")
BASE_INPUT_NAMES = (*INPUT_NAMES, "base")
"""The inputs of a model whose skip base is computed outside the graph (needs_base)."""
OUTPUT_NAMES = ("ranges", "risk")


class _WithRiskProbability(nn.Module):
    """Wraps the predictor so that its second output is the encounter probability."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, history: torch.Tensor, context: torch.Tensor,
                base: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        ranges, risk_logit = self.model(history, context, base)
        return ranges, torch.sigmoid(risk_logit)


def export_onnx(model: nn.Module, path: Path, *, opset: int = 17,
                metadata: dict[str, Any] | None = None) -> Path:
    """Write `model` as ONNX to `path` (temp name, then renamed). Batch axis is dynamic.

    metadata values are stored as strings (dicts and lists as JSON) under 'frtools.<key>'.
    """
    device = next(model.parameters()).device
    example: tuple[torch.Tensor, ...] = (torch.zeros(2, C.HISTORY, C.J, device=device) + C.R_MAX,
                                         torch.zeros(2, C.CONTEXT_DIM, device=device))
    names: tuple[str, ...] = INPUT_NAMES
    config = getattr(model, "config", None)
    if config is not None and config.needs_base:
        example, names = (*example, torch.zeros(2, C.K, C.J, device=device) + C.R_MAX), \
            BASE_INPUT_NAMES
    # The legacy exporter warns about GRU batch sizes; the export is checked against PyTorch
    # at other batch sizes in tests/train/test_export.py.
    return write_onnx(_WithRiskProbability(model).eval(), example, path,
                      input_names=names, output_names=OUTPUT_NAMES, opset=opset,
                      metadata=metadata or {})


def write_onnx(module: nn.Module, example: tuple[torch.Tensor, ...], path: Path, *,
               input_names: tuple[str, ...], output_names: tuple[str, ...], opset: int,
               metadata: dict[str, Any]) -> Path:
    """Export `module` (in eval mode) traced on `example` to `path` with a dynamic batch axis,
    its metadata under 'frtools.<key>' (strings as they are, other values as sorted JSON);
    written under a temporary name and renamed, so a kill never leaves half a model."""
    import onnx

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    dynamic = {name: {0: "batch"} for name in (*input_names, *output_names)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter warns about itself
        torch.onnx.export(module, example, str(tmp), input_names=list(input_names),
                          output_names=list(output_names), dynamic_axes=dynamic,
                          opset_version=opset, dynamo=False)
    proto = onnx.load(str(tmp))
    for key, value in metadata.items():
        entry = proto.metadata_props.add()
        entry.key = f"frtools.{key}"
        entry.value = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
    onnx.save(proto, str(tmp))
    os.replace(tmp, path)
    return path


__all__ = ["BASE_INPUT_NAMES", "INPUT_NAMES", "OUTPUT_NAMES", "export_onnx", "write_onnx"]
