"""The planner in closed loop on the `base` robot, recorded by the real recorder into MCAP logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from frtools import constants as C
from frtools.cli import main
from frtools.core.scene import Obstacle, Scene, Segment
from frtools.errors import UsageError
from frtools.logs import read_log, topics
from frtools.logs.reader import decode
from frtools.planner.controller import PlannerController
from frtools.planner.forecasters import FORECASTERS
from frtools.planner.planner import FORWARD
from frtools.sim.episode import EpisodeOptions
from frtools.sim.record import record_scene

FAST = EpisodeOptions(depth=False)
"""No depth frames: the planner reads /frtools/ranges, which comes from geometry here."""


def route_scene(*obstacles: Obstacle, scene_id: str) -> Scene:
    return Scene(scene_id=scene_id, cohort="demo", split="train", index=0, family="crossing",
                 stratum="dynamic", start=(0.0, 0.0, 0.0), goal=(9.0, 0.0),
                 obstacles=obstacles, seed=7, cruise_speed_mps=1.8)


STATIC = route_scene(Obstacle(id=0, shape="cylinder", size=(0.3, 1.0), x0=4.0, y0=0.05),
                     scene_id="test-static-0000")
"""One cylinder on the straight route, 4 m ahead."""

CROSSING = route_scene(Obstacle(id=0, shape="cylinder", size=(0.45, 1.0), x0=4.5, y0=-3.5,
                                role="crossing",
                                segments=(Segment(t0_s=0.0, duration_s=12.0, vx_mps=0.0,
                                                  vy_mps=1.0),)),
                       scene_id="test-crossing-0000")
"""A 0.45 m cylinder crossing the route from the right at 1 m/s, reaching it about when the
robot does."""


def run(scene: Scene, forecaster: str, out: Path, **kwargs: object) -> Path:
    return record_scene(scene=scene, robot="base", out_dir=out, seed=0, options=FAST,
                        controller=PlannerController(forecaster=forecaster, **kwargs))


def decisions(path: Path) -> list:
    log = read_log(path, topics_wanted=[topics.PLANNER])
    typename = log.channels[topics.PLANNER].typename
    return [decode(p, typename) for _, p in log.require(topics.PLANNER)]


def test_planner_passes_a_static_obstacle_on_the_route(tmp_path: Path) -> None:
    path = run(STATIC, "persistence", tmp_path)
    assert path.name == "test-static-0000__planner-persistence.mcap"
    log = read_log(path, topics_wanted=[topics.FORECAST, topics.PLANNER])
    outcome = log.outcome()
    assert outcome["completed"]
    assert not outcome["collided"]
    assert outcome["min_clearance_m"] > 0.05
    meta = log.run_meta()
    assert meta["controller"] == "planner"
    assert meta["forecaster"] == "persistence"
    assert not meta["privileged"]
    assert not meta["perturb"]
    n = len(log.require(topics.FORECAST))
    assert n == len(log.require(topics.PLANNER)) == outcome["frames"]
    decs = decisions(path)
    assert len(decs[0].headings) == 11
    assert len(decs[0].clearance) == 11 * C.K
    assert any(d.chosen != FORWARD for d in decs)  # it left the straight line to pass


def test_oracle_avoids_a_crossing_that_persistence_hits(tmp_path: Path) -> None:
    hit = read_log(run(CROSSING, "persistence", tmp_path)).outcome()
    oracle_log = read_log(run(CROSSING, "oracle", tmp_path))
    avoided = oracle_log.outcome()
    assert hit["collided"]
    assert avoided["completed"]
    assert not avoided["collided"]
    assert avoided["min_clearance_m"] > 0.2
    assert oracle_log.run_meta()["privileged"]  # labelled as the privileged upper bound


def tiny_checkpoint(path: Path) -> Path:
    """An untrained, small FutureRay checkpoint in the trainer's format."""
    import torch

    from frtools.models.checkpoint import FORMAT, save_checkpoint
    from frtools.models.predictor import FutureRayPredictor, PredictorConfig

    torch.manual_seed(0)
    cfg = PredictorConfig(frame_hidden=16, frame_embed=8, gru_hidden=8, context_hidden=16,
                          range_hidden=16, risk_hidden=8)
    model = FutureRayPredictor(cfg)
    return save_checkpoint(path, {
        "format": FORMAT, "schema_version": C.SCHEMA_VERSION, "model": model.state_dict(),
        "model_config": cfg.to_dict(), "config": {}, "risk_threshold": 0.5,
    })


def test_all_four_forecasters_give_paired_logs(tmp_path: Path) -> None:
    model = tiny_checkpoint(tmp_path / "best.pt")
    logs = {}
    for name in FORECASTERS:
        extra = {"model_path": model} if name == "futureray" else {}
        path = run(CROSSING, name, tmp_path / "runs", **extra)
        assert path.name == f"test-crossing-0000__planner-{name}.mcap"
        logs[name] = read_log(path, topics_wanted=[topics.OBSTACLES, topics.FORECAST])
    scenes = {name: log.scene() for name, log in logs.items()}
    assert all(s == scenes["persistence"] for s in scenes.values())
    obstacles = {name: log.require(topics.OBSTACLES) for name, log in logs.items()}
    common = min(len(v) for v in obstacles.values())
    assert common > 40  # every run lasted more than 2 s
    for name in FORECASTERS:
        # same timestamps and byte-identical obstacle poses, tick by tick
        assert obstacles[name][:common] == obstacles["persistence"][:common], name
        meta = logs[name].run_meta()
        assert meta["seed"] == 0
        assert meta["forecaster"] == name
        fc = logs[name].require(topics.FORECAST)
        assert decode(fc[0][1], logs[name].channels[topics.FORECAST].typename).forecaster == name
    assert logs["futureray"].run_meta()["model_checksum"] is not None


def test_perturbed_data_collection_is_seeded(tmp_path: Path) -> None:
    def commands(out: Path, perturb: bool) -> np.ndarray:
        path = record_scene(scene=STATIC, robot="base", out_dir=out, seed=3, options=FAST,
                            controller=PlannerController(forecaster="persistence",
                                                         perturb=perturb))
        assert read_log(path).run_meta()["perturb"] is perturb
        return np.array([(d.vx, d.vy, d.wz) for d in decisions(path)])

    a = commands(tmp_path / "a", True)
    b = commands(tmp_path / "b", True)
    plain = commands(tmp_path / "c", False)
    n = min(len(a), len(plain))
    np.testing.assert_array_equal(a, b)  # same seed, same perturbations
    assert not np.allclose(a[:n], plain[:n])
    with pytest.raises(UsageError, match="privileged oracle"):
        PlannerController(forecaster="oracle", perturb=True)


def test_record_cli_drives_the_planner(tmp_path: Path) -> None:
    out = tmp_path / "runs"
    code = main(["record", "--cohort", "demo", "--split", "val", "--scenes", "0:1", "--robot",
                 "base", "--controller", "planner", "--forecaster", "kalman", "--out", str(out)])
    assert code == 0
    (path,) = out.iterdir()
    assert path.name == "demo-val-0000__planner-kalman.mcap"
    log = read_log(path, topics_wanted=[topics.FORECAST, topics.PLANNER])
    assert len(log.require(topics.FORECAST)) == len(log.require(topics.PLANNER)) > 0


def test_make_controller_builds_the_planner() -> None:
    from frtools.sim.controllers import make_controller

    ctl = make_controller("planner", forecaster="kalman")
    assert (ctl.name, ctl.forecaster, ctl.privileged) == ("planner", "kalman", False)
    assert make_controller("planner", forecaster="oracle").privileged
    with pytest.raises(UsageError, match="needs --forecaster"):
        make_controller("planner")
    with pytest.raises(UsageError, match="--model is for --forecaster futureray"):
        make_controller("planner", forecaster="kalman", model_path=Path("best.pt"))
    with pytest.raises(UsageError, match="need --controller planner"):
        make_controller("goal_seek", perturb=True)
