"""Benchmark of the perception net on the CPU, printing one JSON object.

- Inference: milliseconds per 160 x 90 frame through `load_perception(...).predict` at batch 1
  and batch 16, from best.pt (torch) and best.onnx (onnxruntime), and the ratio to a bare
  `model(depth)` call under torch.inference_mode at the same batch (the wrapper's overhead).
- Training: images per second of `train_perception`'s optimiser loop (train/images_per_s in
  metrics.jsonl: batches gathered on the device, augmentation, forward, backward, Adam step),
  with and without augmentation, and the ratio of a bare forward/backward/Adam loop on
  preallocated tensors to it (goal: at most 1.2 without augmentation).

Figures are the best of a few repeats, so that load from other processes on the machine does
not inflate one side of a ratio. Weights are untrained: speed does not depend on them.

    .venv/bin/python benchmarks/perception.py [--threads 1] [--steps 6] [--batch 16]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from frtools import constants as C
from frtools.dataset.samples import PerceptionFrames
from frtools.models.perception import PerceptionNet, load_perception
from frtools.train.perception import (
    AugmentConfig,
    PerceptionConfig,
    export_onnx,
    perception_loss,
    train_perception,
    write_checkpoint,
    write_perception_dataset,
)

REPEATS = 3


def _frames(n: int, seed: int) -> PerceptionFrames:
    g = np.random.default_rng(seed)
    depth = g.uniform(0.3, 7.0, (n, C.CAM_HEIGHT, C.CAM_WIDTH)).astype(np.float32)
    depth[depth > C.DEPTH_MAX] = 0.0
    return PerceptionFrames(t_ns=np.arange(n, dtype=np.int64) * C.DT_NS, depth=depth,
                            ranges11=g.uniform(0.3, 6.0, (n, C.J11)).astype(np.float32),
                            ranges90=g.uniform(0.3, 6.0, (n, C.J)).astype(np.float32))


def _best_ms_per_frame(fn: Callable[[], object], frames: int, calls: int) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / (calls * frames))
    return best * 1e3


def inference(tmp: Path, *, threads: int) -> dict[str, float]:
    """ms per frame at batch 1 and 16, torch and ONNX, with the bare-forward ratio."""
    model = PerceptionNet().eval()
    write_checkpoint(tmp / "best.pt", model=model, epoch=0, metrics={}, seed=0, config={},
                     parameter_count=0)
    export_onnx(model, tmp / "best.onnx")
    nets = {"torch": load_perception(tmp / "best.pt"),
            "onnx": load_perception(tmp / "best.onnx", threads=threads)}
    out: dict[str, float] = {}
    for batch, calls in ((1, 20), (16, 3)):
        depth = _frames(batch, 1).depth
        x = torch.from_numpy(depth)

        def bare(x: torch.Tensor = x) -> None:
            with torch.inference_mode():
                model(x)

        bare_ms = _best_ms_per_frame(bare, batch, calls)
        out[f"bare_torch_ms_per_frame_b{batch}"] = round(bare_ms, 3)
        for name, net in nets.items():
            ms = _best_ms_per_frame(lambda net=net, depth=depth: net.predict(depth), batch,
                                    calls)
            out[f"{name}_ms_per_frame_b{batch}"] = round(ms, 3)
            out[f"{name}_vs_bare_b{batch}"] = round(ms / bare_ms, 3)
    return out


def bare_training(batch: int, steps: int) -> float:
    """Images per second of a bare forward/backward/Adam loop on fixed tensors."""
    model = PerceptionNet().train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    f = _frames(batch, 2)
    d, r11, r90 = (torch.from_numpy(a) for a in (f.depth, f.ranges11, f.ranges90))

    def step() -> None:
        p11, p90 = model(d)
        loss = perception_loss(p11, p90, r11, r90)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()
    best = 0.0
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        best = max(best, steps * batch / (time.perf_counter() - t0))
    return best


def training(tmp: Path, *, batch: int, steps: int) -> dict[str, float]:
    """train_perception's loop rate with and without augmentation, and the bare ratio."""
    root = write_perception_dataset(tmp / "ds", {"train": _frames(4 * batch, 3),
                                                 "val": _frames(batch, 4)})
    rates: dict[str, float] = {}
    for label, aug in (("plain", AugmentConfig(flip=False, blur=False, noise=False,
                                               erase=False)),
                       ("augmented", AugmentConfig())):
        config = PerceptionConfig(dataset=root, out=tmp / f"m-{label}", epochs=REPEATS,
                                  patience=REPEATS, batch_size=batch, steps_per_epoch=steps,
                                  eval_batch_size=batch, device="cpu", progress=False,
                                  augment=aug)
        train_perception(config)
        lines = [json.loads(x) for x in (config.out / "metrics.jsonl").read_text().splitlines()]
        rates[label] = max(m["train/images_per_s"] for m in lines[1:] or lines)
    bare = bare_training(batch, steps)
    return {
        "bare_images_per_s": round(bare, 2),
        "train_images_per_s": round(rates["plain"], 2),
        "train_images_per_s_augmented": round(rates["augmented"], 2),
        "bare_over_train": round(bare / rates["plain"], 3),
        "bare_over_train_augmented": round(bare / rates["augmented"], 3),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--batch", type=int, default=16)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    report: dict[str, object] = {"threads": args.threads, "batch": args.batch,
                                 "steps": args.steps, "repeats": REPEATS,
                                 "torch": torch.__version__, "cpu_count": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        report["inference"] = inference(Path(tmp), threads=args.threads)
        report["training"] = training(Path(tmp), batch=args.batch, steps=args.steps)
    json.dump(report, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
