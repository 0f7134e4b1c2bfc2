"""`frtools replay-eval` end to end on a small hand-built bench."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools.cli import main
from frtools.evaluate.replay_eval import run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig

DURATION_S = 3.0


def _bench(root: Path, logs: Any) -> Path:
    """Persistence and Kalman planner runs on three scenes, plus an unpaired Kalman scene and a
    persistence log that never finished (no outcome)."""
    bench = root / "bench"
    plan = {  # scene: (stratum, {forecaster: (completed, collided, speed)})
        "b-0": ("static", {"persistence": (True, False, 1.0), "kalman": (True, False, 0.8)}),
        "b-1": ("static", {"persistence": (False, True, 1.2), "kalman": (True, False, 0.9)}),
        "b-2": ("dynamic", {"persistence": (False, True, 1.4), "kalman": (False, False, 0.6)}),
        "b-9": ("dynamic", {"kalman": (True, False, 1.0)}),
    }
    for scene_id, (stratum, runs) in plan.items():
        scene = logs.crossing_scene(scene_id=scene_id)
        for forecaster, (done, hit, vx) in runs.items():

            def pose(t: np.ndarray, vx: float = vx) -> np.ndarray:
                return np.stack([vx * t, np.zeros_like(t), np.zeros_like(t)], axis=1)

            fields = logs.geometry_fields(scene, duration_s=DURATION_S, pose_at=pose)
            logs.write(bench, scene_id=scene_id, stratum=stratum, forecaster=forecaster,
                       odom=logs.odom(duration_s=DURATION_S, vx=vx), ranges=fields,
                       ranges_gt=fields, scene_json=scene.to_json(),
                       outcome=logs.outcome(completed=done, collided=hit,
                                            timed_out=not (done or hit), t_end=DURATION_S))
    logs.write(bench, scene_id="b-3", stratum="static", forecaster="persistence",
               odom=logs.odom(duration_s=1.0, vx=1.0), outcome=None)
    return bench




def _config(bench: Path, out: Path, **kw: Any) -> ReplayEvalConfig:
    kw = {"reference": "kalman", **kw}
    return ReplayEvalConfig(inputs=(bench,), out=out, forecasters=("persistence", "oracle"),
                            bootstrap=2000, seed=5, **kw)


def test_report_numbers_pairing_and_left_out_logs(tmp_path: Path, logs: Any) -> None:
    bench = _bench(tmp_path, logs)
    out = tmp_path / "report"
    result = run_replay_eval(_config(bench, out, ticks=(("b-1", 1.0),)))
    by = {s.method: s for s in result.summaries}
    p, k = by["planner-persistence"], by["planner-kalman"]
    assert p.means["all"]["completion"] == pytest.approx(100 / 3)
    assert p.means["all"]["collision"] == pytest.approx(200 / 3)
    assert k.means["all"]["completion"] == pytest.approx(200 / 3)
    assert k.means["all"]["timeout"] == pytest.approx(100 / 3)
    assert p.means["all"]["path_speed_mps"] == pytest.approx((1.0 + 1.2 + 1.4) / 3)
    assert k.counts == {"static": (2, 2), "dynamic": (0, 1), "all": (2, 3)}
    doc = json.loads((out / "metrics.json").read_text())
    cl = doc["closed_loop"]
    assert cl["paired_scenes"] == 3
    assert cl["unpaired"] == {"planner-persistence": [], "planner-kalman": ["b-9"]}
    (diff,) = cl["differences"]
    assert diff["method"] == "planner-persistence"
    assert diff["reference"] == "planner-kalman"
    assert diff["overall"]["completion"]["estimate"] == pytest.approx(-100 / 3)
    assert diff["overall"]["vx_mps"]["estimate"] == pytest.approx(
        (0.2 + 0.3 + 0.8) / 3)
    lo, hi = diff["overall"]["vx_mps"]["lo"], diff["overall"]["vx_mps"]["hi"]
    assert lo <= diff["overall"]["vx_mps"]["estimate"] <= hi
    (skipped,) = doc["skipped"]
    assert "b-3__planner-persistence.mcap" in skipped["log"]
    assert "frtools.outcome" in skipped["reason"]
    fr = doc["forecast_replay"]["metrics"]
    assert fr["oracle"]["all"]["n"] > 0
    assert doc["forecast_replay"]["privileged"]["oracle"]
    assert set(doc["planner_replay"]["forecasters"]) == {"persistence", "oracle"}
    report = (out / "report.md").read_text()
    assert "Unpaired scenes" in report
    assert "b-9" in report
    assert "Oracle (privileged)" in report  # in the forecast replay
    assert "\u2020 privileged" not in report  # no privileged method in the closed-loop tables
    assert "| Reactive persistence | 33.3 | 66.7 |" in report
    assert "### Table II layout" in report
    assert "S_HD" in report
    for name in ("episodes.csv", "methods.csv", "differences.csv", "forecast_replay.csv",
                 "planner_replay.csv", "fig4_trajectories.png", "fig5a_completion_speed.png",
                 "fig5b_stratum_completion.png", "fig3a_heatmap_0.png"):
        assert (out / name).stat().st_size > 0, name
    heat = {k: v for k, v in doc["figures"].items() if k.startswith("fig3a_")}
    assert sorted(Path(v["log"]).name for v in heat.values()) == [
        "b-1__planner-kalman.mcap", "b-1__planner-persistence.mcap"]
    assert {v["t_s"] for v in heat.values()} == {1.0}
    episodes_csv = (out / "episodes.csv").read_text().splitlines()
    assert len(episodes_csv) == 1 + 7  # header + every finished episode, paired or not


def test_same_inputs_and_seed_give_identical_files_with_any_workers(tmp_path: Path,
                                                                   logs: Any) -> None:
    bench = _bench(tmp_path, logs)
    a, b = tmp_path / "a", tmp_path / "b"
    run_replay_eval(_config(bench, a, figures=False))
    run_replay_eval(_config(bench, b, figures=False, workers=2))  # split over processes
    for name in ("differences.csv", "methods.csv", "episodes.csv", "report.md",
                 "metrics.json", "forecast_replay.csv", "planner_replay.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # Rerun into an existing folder: replaced whole, no temporary folder left behind.
    (a / "stale.txt").write_text("old")
    run_replay_eval(_config(bench, a, forecast_replay=False, figures=False))
    assert not (a / "stale.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "bench"]


def test_cli_prints_the_headline_table(tmp_path: Path, logs: Any,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    bench = _bench(tmp_path, logs)
    code = main(["replay-eval", str(bench), "--out", str(tmp_path / "r"), "--no-replay",
                 "--reference", "persistence", "--bootstrap", "500"])
    captured = capsys.readouterr()
    assert code == 0
    assert "Reactive persistence" in captured.out
    assert "Kalman rollout" in captured.out
    assert "1 logs left out" in captured.err
    assert "unpaired: planner-kalman ran 1 scenes another method did not (b-9)" in captured.err
    assert (tmp_path / "r" / "report.md").exists()


def test_privileged_footnote_only_with_a_privileged_method(tmp_path: Path, logs: Any) -> None:
    bench = _bench(tmp_path, logs)
    for scene_id in ("b-0", "b-1", "b-2"):
        logs.write(bench, scene_id=scene_id, forecaster="oracle",
                   odom=logs.odom(duration_s=DURATION_S, vx=1.0),
                   outcome=logs.outcome(completed=True, t_end=DURATION_S))
    result = run_replay_eval(_config(bench, tmp_path / "r", forecast_replay=False,
                                     figures=False))
    assert [s.privileged for s in result.summaries].count(True) == 1
    report = (tmp_path / "r" / "report.md").read_text()
    assert "| Oracle (privileged) \u2020 |" in report
    assert report.count("\u2020 privileged: the oracle") == 1


def test_default_reference_is_futureray_else_the_best_completion(tmp_path: Path,
                                                                 logs: Any) -> None:
    bench = _bench(tmp_path, logs)
    result = run_replay_eval(_config(bench, tmp_path / "r", reference=None,
                                     forecast_replay=False, figures=False))
    assert result.reference == "planner-kalman"  # 66.7 % completion against 33.3 %
    assert not [n for n in result.notes if "reference" in n]
    for scene_id in ("b-0", "b-1", "b-2"):
        logs.write(bench, scene_id=scene_id, forecaster="futureray",
                   odom=logs.odom(duration_s=DURATION_S, vx=1.0),
                   outcome=logs.outcome(timed_out=True, t_end=DURATION_S))
    result = run_replay_eval(_config(bench, tmp_path / "r", reference=None,
                                     forecast_replay=False, figures=False))
    assert result.reference == "planner-futureray"  # the paper's reference, whatever it scored
    assert {d.method for d in result.diffs} == {"planner-persistence", "planner-kalman"}
    # '' asks for no differences at all.
    result = run_replay_eval(_config(bench, tmp_path / "r", reference="",
                                     forecast_replay=False, figures=False))
    assert result.reference is None
    assert result.diffs == []


def test_cli_bad_input_messages(tmp_path: Path, logs: Any,
                                capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["replay-eval", str(empty), "--out", str(tmp_path / "r")]) == 1
    assert "no logs (*.mcap) found" in capsys.readouterr().err
    assert main(["replay-eval", str(empty), "--out", str(tmp_path / "r"),
                 "--forecasters", "persistence,crystal-ball"]) == 2
    assert "unknown crystal-ball" in capsys.readouterr().err
    only_unfinished = tmp_path / "unfinished"
    logs.write(only_unfinished, scene_id="u-0", odom=logs.odom(duration_s=0.5, vx=1.0),
               outcome=None)
    assert main(["replay-eval", str(only_unfinished), "--out", str(tmp_path / "r"),
                 "--no-replay"]) == 1
    err = capsys.readouterr().err
    assert "none of the 1 logs could be evaluated" in err
    assert "frtools.outcome" in err
    assert not (tmp_path / "r").exists()


def test_futureray_from_a_checkpoint_uses_the_models_threshold(tmp_path: Path,
                                                               logs: Any) -> None:
    import torch

    from frtools import constants as C
    from frtools.models.checkpoint import FORMAT, save_checkpoint
    from frtools.models.predictor import FutureRayPredictor, PredictorConfig

    torch.manual_seed(0)
    config = PredictorConfig()
    model = FutureRayPredictor(config)
    ckpt = save_checkpoint(tmp_path / "best.pt", {
        "format": FORMAT, "schema_version": C.SCHEMA_VERSION, "model": model.state_dict(),
        "model_config": config.to_dict(), "config": {}, "risk_threshold": 0.37})
    bench = _bench(tmp_path, logs)
    result = run_replay_eval(ReplayEvalConfig(
        inputs=(bench,), out=tmp_path / "r", model=ckpt,
        forecasters=("persistence", "futureray"), reference="kalman", bootstrap=500,
        figures=False))
    assert result.forecasts is not None
    fr = result.forecasts.metrics["futureray"]["all"]
    assert fr["risk_threshold"] == pytest.approx(0.37)
    assert fr["n"] == result.forecasts.metrics["persistence"]["all"]["n"] > 0
    # Without --model, futureray is left out of the replays with a note, not an error.
    result = run_replay_eval(ReplayEvalConfig(
        inputs=(bench,), out=tmp_path / "r2", forecasters=("futureray",),
        reference="kalman", bootstrap=500, figures=False))
    assert result.forecasters == ()
    assert result.forecasts is None
    assert any("no --model" in n for n in result.notes)


def test_cli_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay-eval", "--help"]) == 0
    out = capsys.readouterr().out
    for option in ("--out", "--model", "--forecasters", "--reference", "--bootstrap", "--seed",
                   "--workers", "--tick"):
        assert option in out
