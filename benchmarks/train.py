"""Benchmark of `frtools train`'s training step against a bare PyTorch loop, printing JSON.

Both sides run the same FutureRayPredictor, the same loss (frtools.train.losses) and Adam at
batch 256 on 2 threads. The bare loop iterates over minibatches already cut into contiguous
in-memory tensors; frtools' loop (frtools.train.loop.train_epoch) gathers each minibatch from
the whole 81,400-sample table by a seeded permutation, as training does. The two are measured
in interleaved blocks of batches, so that load from other processes hits both alike (wall-time
ratio of the sums, median of the per-block ratios, and the process CPU-time ratio); seconds per
epoch are extrapolated from the measured batches (the floor measured on a quiet 2-core machine:
~21 ms per batch, ~7 s per epoch). Goal: ratio at most 1.15.

    .venv/bin/python benchmarks/train.py [--blocks 12] [--block-batches 4] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import torch

from frtools.models.predictor import FutureRayPredictor
from frtools.train.data import SampleTensors
from frtools.train.loop import epoch_order, evaluate, train_epoch
from frtools.train.losses import LossSettings, predictor_loss
from frtools.train.synthetic import synthetic_samples

SAMPLES = 81_400
VAL_SAMPLES = 10_200
BATCH = 256
THREADS = 2


def synthetic_table(n: int, *, seed: int, base: int = 4_070) -> SampleTensors:
    """n samples: `base` synthetic samples tiled (timing does not depend on the values)."""
    s = synthetic_samples(base, seed=seed)
    reps = math.ceil(n / base)

    def tile(name: str) -> torch.Tensor:
        t = torch.from_numpy(s[name]).float()
        return t.repeat(reps, *([1] * (t.dim() - 1)))[:n].contiguous()

    static = torch.from_numpy(s["stratum"] == "static").repeat(reps)[:n]
    return SampleTensors(history=tile("history"), context=tile("context"),
                         future=tile("future"), trigger=tile("trigger"),
                         encounter=tile("encounter"), static=static
                         ).with_target_minima(LossSettings().softmin_temperature)


def main() -> None:
    """Run the benchmark and print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blocks", type=int, default=12)
    parser.add_argument("--block-batches", type=int, default=4)
    parser.add_argument("--threads", type=int, default=THREADS,
                        help="torch threads for both sides (the 21 ms floor is for 2)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    settings = LossSettings()
    train = synthetic_table(SAMPLES, seed=0)
    val = synthetic_table(VAL_SAMPLES, seed=1)
    n_batches = args.blocks * args.block_batches
    measured = (n_batches + args.block_batches) * BATCH
    order = epoch_order(0, 0, SAMPLES, torch.device("cpu"))[:measured]

    # Bare loop: contiguous minibatches cut in advance (distinct ones, as the frtools side sees),
    # nothing but the step itself.
    fields = ("history", "context", "future", "trigger", "encounter", "target_min")
    bare_batches = [tuple(getattr(train, f)[i * BATCH:(i + 1) * BATCH].clone() for f in fields)
                    for i in range(n_batches + args.block_batches)]
    bare_model = FutureRayPredictor()
    bare_opt = torch.optim.Adam(bare_model.parameters(), lr=2e-4)

    def bare_block(block: int) -> tuple[float, float]:
        batches = bare_batches[block * args.block_batches:(block + 1) * args.block_batches]
        t0, c0 = time.perf_counter(), time.process_time()
        for h, c, f, trig, enc, fmin in batches:
            ranges, logit = bare_model(h, c)
            loss = predictor_loss(ranges, logit, target=f, trigger=trig, encounter=enc,
                                  settings=settings, target_min=fmin)["losses/total"]
            bare_opt.zero_grad(set_to_none=True)
            loss.backward()
            bare_opt.step()
        return time.perf_counter() - t0, time.process_time() - c0

    model = FutureRayPredictor()
    opt = torch.optim.Adam(model.parameters(), lr=2e-4)

    def frtools_block(block: int) -> tuple[float, float]:
        sl = order[block * args.block_batches * BATCH:(block + 1) * args.block_batches * BATCH]
        t0, c0 = time.perf_counter(), time.process_time()
        train_epoch(model, opt, train, order=sl, batch_size=BATCH, settings=settings)
        return time.perf_counter() - t0, time.process_time() - c0

    bare_block(args.blocks)            # warm-up of both, on batches not measured
    frtools_block(args.blocks)
    bare_times, frtools_times = [], []
    for block in range(args.blocks):
        bare_times.append(bare_block(block))
        frtools_times.append(frtools_block(block))
    bare_s, bare_cpu = (sum(t[i] for t in bare_times) for i in (0, 1))
    frtools_s, frtools_cpu = (sum(t[i] for t in frtools_times) for i in (0, 1))
    block_ratios = sorted(f[0] / b[0] for f, b in zip(frtools_times, bare_times, strict=True))
    t0 = time.perf_counter()
    evaluate(model, val, batch_size=1024, settings=settings, static_fp_rate=0.01)
    val_s = time.perf_counter() - t0

    per_epoch = math.ceil(SAMPLES / BATCH)
    ms = 1000.0 * frtools_s / n_batches
    bare_ms = 1000.0 * bare_s / n_batches
    print(json.dumps({
        "benchmark": "train",
        "samples": SAMPLES, "batch_size": BATCH, "threads": args.threads,
        "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
        "batches_measured": n_batches,
        "ms_per_batch": round(ms, 2),
        "bare_ms_per_batch": round(bare_ms, 2),
        "ratio": round(ms / bare_ms, 3),
        "median_block_ratio": round(block_ratios[len(block_ratios) // 2], 3),
        "cpu_time_ratio": round(frtools_cpu / bare_cpu, 3),
        "seconds_per_epoch": round(ms * per_epoch / 1000.0, 2),
        "bare_seconds_per_epoch": round(bare_ms * per_epoch / 1000.0, 2),
        "samples_per_s": round(BATCH * 1000.0 / ms, 1),
        "val_pass_s": round(val_s, 2),
        "val_samples": VAL_SAMPLES,
        "design_floor_ms_per_batch": 21.0,
        "goal_ratio": 1.15,
    }, indent=2))


if __name__ == "__main__":
    main()
