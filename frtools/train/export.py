"""ONNX export of a trained predictor: inputs history, context; outputs ranges, risk.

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
OUTPUT_NAMES = ("ranges", "risk")


class _WithRiskProbability(nn.Module):
    """Wraps the predictor so that its second output is the encounter probability."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, history: torch.Tensor,
                context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        ranges, risk_logit = self.model(history, context)
        return ranges, torch.sigmoid(risk_logit)


def export_onnx(model: nn.Module, path: Path, *, opset: int = 17,
                metadata: dict[str, Any] | None = None) -> Path:
    """Write `model` as ONNX to `path` (temp name, then renamed). Batch axis is dynamic.

    metadata values are stored as strings (dicts and lists as JSON) under 'frtools.<key>'.
    """
    import onnx

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    wrapper = _WithRiskProbability(model).eval()
    device = next(model.parameters()).device
    example = (torch.zeros(2, C.HISTORY, C.J, device=device) + C.R_MAX,
               torch.zeros(2, C.CONTEXT_DIM, device=device))
    dynamic = {name: {0: "batch"} for name in (*INPUT_NAMES, *OUTPUT_NAMES)}
    with warnings.catch_warnings():
        # The legacy exporter warns about itself and about GRU batch sizes; the export is
        # checked against PyTorch at other batch sizes in tests/train/test_export.py.
        warnings.simplefilter("ignore")
        torch.onnx.export(wrapper, example, str(tmp), input_names=list(INPUT_NAMES),
                          output_names=list(OUTPUT_NAMES), dynamic_axes=dynamic,
                          opset_version=opset, dynamo=False)
    proto = onnx.load(str(tmp))
    for key, value in (metadata or {}).items():
        entry = proto.metadata_props.add()
        entry.key = f"frtools.{key}"
        entry.value = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
    onnx.save(proto, str(tmp))
    os.replace(tmp, path)
    return path


__all__ = ["INPUT_NAMES", "OUTPUT_NAMES", "export_onnx"]
