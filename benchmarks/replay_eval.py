"""Benchmark of `frtools replay-eval`, printing JSON.

A small bench is recorded first with the simulator (the `base` robot, geometry ranges, no depth
camera: the demo bench scenes under the planner with two forecasters). Then, on warm files:
- bare: what any tool needs to get the inputs out of the same logs (read each log's range and
  odometry topics and decode them with numpy), the floor;
- closed loop: replay-eval without the replays (outcomes, pairing, bootstrap, tables, figures);
- full: replay-eval with the forecast and planner replays;
- per forecaster: forecast-replay ticks per second (forecaster calls over every anchor) and the
  planner replay's decisions per second.
Ratios are to the bare floor measured in the same run.

    .venv/bin/python benchmarks/replay_eval.py [--scenes 6] [--methods persistence,oracle]
        [--forecasters persistence,kalman,oracle] [--seeds 1]

With --seeds N the bench is recorded under simulator seeds 0 .. N-1 (one folder each, as
pipelines/paper.sh does), so the per-seed and pooled tables are part of the timings.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from frtools.logs import read_log
from frtools.logs.reader import decode_odometry, decode_scans


def record_bench(out: Path, *, scenes: int, methods: tuple[str, ...], seeds: int = 1
                 ) -> list[Path]:
    """Record `scenes` demo bench scenes per planner forecaster in `methods` and seed (one
    folder per seed when there are several)."""
    from frtools.planner.controller import PlannerController
    from frtools.sim.episode import EpisodeOptions
    from frtools.sim.record import record_scene
    from frtools.sim.scenes import cohort_size, make_scene

    n = min(scenes, cohort_size("demo", "bench"))
    paths = []
    for seed in range(seeds):
        folder = out / f"seed{seed}" if seeds > 1 else out
        for forecaster in methods:
            for i in range(n):
                paths.append(record_scene(scene=make_scene("demo", "bench", i), robot="base",
                                          controller=PlannerController(forecaster=forecaster),
                                          out_dir=folder, seed=seed,
                                          options=EpisodeOptions(depth=False)))
    return paths


def bare_read(paths: list[Path]) -> tuple[float, int]:
    """Seconds to read and decode the replay topics of every log; number of range frames."""
    from frtools.evaluate.anchors import REPLAY_TOPICS
    from frtools.logs import topics

    start = time.perf_counter()
    frames = 0
    for p in paths:
        contents = read_log(p, topics_wanted=REPLAY_TOPICS, sort_messages=False)
        _, r = decode_scans(contents.messages.get(topics.RANGES, []))
        decode_scans(contents.messages.get(topics.RANGES_GT, []))
        decode_odometry(contents.messages.get(topics.ODOM, []))
        frames += len(r)
    return time.perf_counter() - start, frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=6)
    parser.add_argument("--methods", default="persistence,oracle",
                        help="planner forecasters the bench is recorded with")
    parser.add_argument("--forecasters", default="persistence,kalman,oracle",
                        help="forecasters replayed")
    parser.add_argument("--seeds", type=int, default=1,
                        help="simulator seeds the bench is recorded under (0 .. N-1)")
    args = parser.parse_args()
    from frtools.evaluate.anchors import load_anchors
    from frtools.evaluate.forecast_replay import run_forecaster
    from frtools.evaluate.planner_replay import replay_decisions
    from frtools.evaluate.replay_eval import run_replay_eval
    from frtools.evaluate.result import ReplayEvalConfig
    from frtools.planner.forecasters import make_forecaster

    tmp = Path(tempfile.mkdtemp(prefix="frtools-bench-replay-"))
    try:
        t0 = time.perf_counter()
        paths = record_bench(tmp / "bench", scenes=args.scenes,
                             methods=tuple(args.methods.split(",")), seeds=args.seeds)
        record_s = time.perf_counter() - t0
        bare_read(paths)  # warm the page cache
        bare_s, frames = bare_read(paths)
        names = tuple(args.forecasters.split(","))
        cfg = ReplayEvalConfig(inputs=(tmp / "bench",), out=tmp / "report-cl",
                               forecasters=names, reference=args.methods.split(",")[0],
                               forecast_replay=False)
        t0 = time.perf_counter()
        run_replay_eval(cfg)
        closed_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        result = run_replay_eval(ReplayEvalConfig(**{**cfg.__dict__, "out": tmp / "report",
                                                      "forecast_replay": True}))
        full_s = time.perf_counter() - t0
        anchors = [load_anchors(p) for p in paths]
        ticks = sum(len(a) for a in anchors)
        per: dict[str, dict[str, float]] = {}
        for name in names:
            fc = make_forecaster(name)
            t0 = time.perf_counter()
            outs = [run_forecaster(fc, a) for a in anchors]
            fc_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            for a, (r, k) in zip(anchors, outs, strict=True):
                replay_decisions(a, r, k, risk_threshold=fc.risk_threshold, goal=a.goal)
            plan_s = time.perf_counter() - t0
            per[name] = {"forecast_ticks_per_s": round(ticks / fc_s, 1),
                         "planner_decisions_per_s": round(ticks / plan_s, 1)}
        print(json.dumps({
            "benchmark": "replay_eval",
            "logs": len(paths), "seeds": args.seeds, "range_frames": frames, "anchors": ticks,
            "record_s": round(record_s, 3),
            "bare_read_decode_s": round(bare_s, 4),
            "closed_loop_eval_s": round(closed_s, 3),
            "closed_loop_ratio_to_bare": round(closed_s / bare_s, 1),
            "full_replay_eval_s": round(full_s, 3),
            "full_ratio_to_bare": round(full_s / bare_s, 1),
            "full_timings_s": {k: round(v, 3) for k, v in result.timings_s.items()},
            "forecast_replay_ticks_per_s": round(result.forecasts.ticks / result.timings_s[
                "replay_s"], 1) if result.forecasts else None,
            "per_forecaster": per,
        }, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
