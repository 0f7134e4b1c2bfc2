"""Benchmark of the planner and its forecasters on one core (issue 5). Prints one JSON object.

- planner decisions per second with a precomputed forecast (target >= 2,000/s), and the ratio
  of one decision to the bare corridor computation it contains (numpy where/min over
  (K + 1) x 11 x 90), so load from other processes shows on both sides;
- latency of each forecaster per 20 Hz tick at batch 1: persistence, kalman, oracle (scene
  geometry), futureray on CPU (target < 2 ms) with a full-size, untrained predictor (the trained
  one has the same architecture and cost), through torch (1 thread) and through its ONNX export;
  the bare model forward in torch is the baseline of the futureray ratio.
Each figure is the best of a few repeats, recorded on inputs logged from a real planner episode.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from frtools import constants as C
from frtools.core.control import Privileged
from frtools.features import context_features
from frtools.planner.controller import PlannerController
from frtools.planner.forecasters import make_forecaster
from frtools.planner.geometry import tables
from frtools.planner.planner import PlannerState, decide, goal_in_body
from frtools.sim.episode import EpisodeOptions, run_episode
from frtools.sim.robots import make_robot
from frtools.sim.scenes import make_scene
from frtools.sim.sensors import GeometryRanges

REPEATS = 3
TARGETS = {"decisions_per_s": 2000.0, "futureray_ms": 2.0}


def best_of(fn: Callable[[int], None], n: int) -> float:
    """Best seconds per call of fn(i) over REPEATS runs of n calls."""
    best = np.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, (time.perf_counter() - t0) / n)
    return float(best)


def logged_ticks(scene):  # type: ignore[no-untyped-def]  # a benchmark script, typed loosely
    """Observations of one planner (persistence) episode on the base robot."""
    ctl = PlannerController(forecaster="persistence")
    ticks = []
    act = ctl.act

    def record(obs, privileged=None):  # type: ignore[no-untyped-def]  # wraps act() as is
        ticks.append(obs)
        return act(obs, privileged)

    ctl.act = record  # type: ignore[method-assign]  # records each observation it is given
    run_episode(scene=scene, robot=make_robot("base"), controller=ctl, seed=0,
                ranges_source=GeometryRanges(), options=EpisodeOptions(depth=False))
    return ticks


def main() -> None:
    import torch

    torch.set_num_threads(1)
    scene = make_scene("demo", "bench", 1, robot="base")
    ticks = logged_ticks(scene)
    n = len(ticks)
    hist = np.stack([t.history for t in ticks]).astype(np.float32)
    ctx = np.stack([context_features(t.history, vx=t.twist[0], vy=t.twist[1], yaw=t.pose[2])
                    for t in ticks])
    poses = np.stack([t.pose for t in ticks])
    pose_hist = np.stack([poses[np.clip(np.arange(i - 4, i + 1), 0, None)] for i in range(n)])
    goals = np.stack([goal_in_body(t.pose, t.goal) for t in ticks])
    out: dict[str, object] = {"ticks": n, "scene": scene.scene_id}

    # --- planner decisions with a precomputed (kalman) forecast -------------------------------
    kalman = make_forecaster("kalman")
    fc = np.stack([kalman.forecast(hist[i:i + 1], ctx[i:i + 1], hist[i:i + 1, -1],
                                   poses=pose_hist[i:i + 1])[0][0] for i in range(n)])
    state = PlannerState()

    def one_decision(i: int) -> None:
        nonlocal state
        j = i % n
        d = decide(current=hist[j, -1], forecast=fc[j], risk=0.3, risk_threshold=0.5,
                   goal_body=goals[j], state=state)
        state = d.next_state()

    geo = tables(5.0)

    def bare_corridor(i: int) -> None:
        f = np.concatenate([hist[i % n, -1:], fc[i % n]], axis=0)[:, None, :].astype(np.float64)
        np.where(geo.forward & (f <= geo.max_range), f * geo.cos, C.R_MAX).min(axis=-1)

    per_decision = best_of(one_decision, 2000)
    per_corridor = best_of(bare_corridor, 2000)
    out["decisions_per_s"] = round(1.0 / per_decision, 1)
    out["decision_us"] = round(per_decision * 1e6, 1)
    out["bare_corridor_us"] = round(per_corridor * 1e6, 1)
    out["decision_over_bare_corridor"] = round(per_decision / per_corridor, 2)

    # --- forecasters per tick at batch 1 -------------------------------------------------------
    latency: dict[str, float] = {}
    for name in ("persistence", "kalman", "oracle"):
        f = make_forecaster(name)

        def tick(i: int, f=f) -> None:  # type: ignore[no-untyped-def]  # f=f binds the loop's forecaster
            j = i % n
            priv = [Privileged(scene=scene, t_s=ticks[j].t_s)] if f.privileged else None
            f.forecast(hist[j:j + 1], ctx[j:j + 1], hist[j:j + 1, -1], priv,
                       poses=pose_hist[j:j + 1])

        latency[name] = best_of(tick, 200)

    from frtools.models.checkpoint import FORMAT, save_checkpoint
    from frtools.models.predictor import FutureRayPredictor, PredictorConfig
    from frtools.train.export import export_onnx

    torch.manual_seed(0)
    model = FutureRayPredictor(PredictorConfig()).eval()
    params = sum(p.numel() for p in model.parameters())
    with tempfile.TemporaryDirectory() as tmp:
        pt = save_checkpoint(Path(tmp) / "best.pt", {
            "format": FORMAT, "schema_version": C.SCHEMA_VERSION,
            "model": model.state_dict(), "model_config": PredictorConfig().to_dict(),
            "config": {}, "risk_threshold": 0.5})
        onnx_path = export_onnx(model, Path(tmp) / "best.onnx",
                                metadata={"schema_version": C.SCHEMA_VERSION,
                                          "risk_threshold": 0.5})
        for label, path in (("futureray_torch", pt), ("futureray_onnx", onnx_path)):
            f = make_forecaster("futureray", model_path=path)

            def tick(i: int, f=f) -> None:  # type: ignore[no-untyped-def]  # f=f binds the loop's forecaster
                j = i % n
                f.forecast(hist[j:j + 1], ctx[j:j + 1], hist[j:j + 1, -1])

            latency[label] = best_of(tick, 200)

    h1 = torch.from_numpy(hist[:1])
    c1 = torch.from_numpy(ctx[:1])

    def bare_model(i: int) -> None:
        with torch.no_grad():
            model(h1, c1)

    bare = best_of(bare_model, 200)
    out["forecaster_ms"] = {k: round(v * 1e3, 3) for k, v in latency.items()}
    out["predictor_params"] = params
    out["bare_torch_forward_ms"] = round(bare * 1e3, 3)
    out["futureray_torch_over_bare_forward"] = round(latency["futureray_torch"] / bare, 2)
    out["closed_loop_tick_ms"] = {k: round((v + per_decision) * 1e3, 3)
                                  for k, v in latency.items()}
    out["targets"] = TARGETS
    out["meets"] = {
        "decisions_per_s": 1.0 / per_decision >= TARGETS["decisions_per_s"],
        "futureray_ms": min(latency["futureray_torch"], latency["futureray_onnx"]) * 1e3
        < TARGETS["futureray_ms"],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
