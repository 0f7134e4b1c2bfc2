"""replay-eval over several simulator seeds, and Figure 3, on logs the recorder wrote (the `base`
robot, two demo bench scenes, the planner under persistence and Kalman, seeds 0 and 1)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from frtools.evaluate.anchors import load_anchors
from frtools.evaluate.bootstrap import paired_bootstrap
from frtools.evaluate.outcomes import ALL, METRICS, OUTCOME_METRICS
from frtools.evaluate.replay_eval import _score_ticks, run_replay_eval
from frtools.evaluate.result import ReplayEvalConfig, ReplayEvalResult
from frtools.logs import read_log, topics
from frtools.logs.files import find_logs
from frtools.sim.episode import EpisodeOptions
from frtools.sim.record import record_scene
from frtools.sim.scenes import make_scene

SCENES = (0, 1)
"""demo bench: 0 is high-dynamic, 1 an ordinary dynamic crossing."""
SEEDS = (0, 1)
METHODS = ("persistence", "kalman")
REFERENCE = "planner-persistence"


def _record(out: Path, *, index: int, forecaster: str, seed: int) -> Path:
    from frtools.planner.controller import PlannerController

    return record_scene(scene=make_scene("demo", "bench", index), robot="base",
                        controller=PlannerController(forecaster=forecaster), out_dir=out,
                        seed=seed, options=EpisodeOptions(depth=False))


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bench/seed0 and bench/seed1, as pipelines/paper.sh lays them out."""
    root = tmp_path_factory.mktemp("seeds") / "bench"
    for seed in SEEDS:
        for forecaster in METHODS:
            for index in SCENES:
                _record(root / f"seed{seed}", index=index, forecaster=forecaster, seed=seed)
    return root


@pytest.fixture(scope="module")
def pooled(bench: Path, tmp_path_factory: pytest.TempPathFactory) -> ReplayEvalResult:
    out = tmp_path_factory.mktemp("seeds-report") / "r"
    return run_replay_eval(ReplayEvalConfig(inputs=(bench,), out=out,
                                            forecasters=("persistence",),
                                            reference=REFERENCE, bootstrap=2000))


def _single(bench: Path, seed: int, out: Path) -> ReplayEvalResult:
    return run_replay_eval(ReplayEvalConfig(inputs=(bench / f"seed{seed}",), out=out,
                                            reference=REFERENCE, bootstrap=2000,
                                            forecast_replay=False, figures=False))


def test_a_seed_changes_the_sensor_noise_and_only_that(bench: Path, tmp_path: Path) -> None:
    again = _record(tmp_path, index=1, forecaster="persistence", seed=0)
    first = bench / "seed0" / again.name
    assert again.read_bytes() == first.read_bytes()  # one seed: byte-identical
    other = read_log(bench / "seed1" / again.name, topics_wanted=None)
    mine = read_log(first, topics_wanted=None)
    assert (mine.run_meta()["seed"], other.run_meta()["seed"]) == (0, 1)
    assert mine.attachments[topics.SCENE_ATTACHMENT] == other.attachments[topics.SCENE_ATTACHMENT]
    scans, scans1 = mine.messages[topics.RANGES], other.messages[topics.RANGES]
    # The same 20 Hz frame times and obstacle motion; other noise on the online range field.
    n = min(len(scans), len(scans1))
    assert [t for t, _ in scans[:n]] == [t for t, _ in scans1[:n]]
    assert mine.messages[topics.OBSTACLES][:n] == other.messages[topics.OBSTACLES][:n]
    assert scans[5][1] != scans1[5][1]


def test_per_seed_tables_are_the_single_seed_runs_and_pool_to_their_sums(
        bench: Path, pooled: ReplayEvalResult, tmp_path: Path) -> None:
    study = pooled.seeds
    assert study is not None
    assert study.seeds == SEEDS
    assert pooled.paired is not None
    assert len(pooled.paired.scene_ids) == 4  # 2 scenes x 2 seeds
    for seed in SEEDS:
        single = _single(bench, seed, tmp_path / f"s{seed}")
        mine = study.seed_result(seed)
        assert mine is not None
        assert single.seeds is None
        for s, e in zip(mine.summaries, single.summaries, strict=True):
            assert s.counts == e.counts
            for stratum, means in s.means.items():
                np.testing.assert_array_equal(list(means.values()),
                                              list(e.means[stratum].values()))
        assert len(mine.diffs) == len(single.diffs) == 1
        for d, f in zip(mine.diffs, single.diffs, strict=True):
            np.testing.assert_array_equal(d.result.overall.lo, f.result.overall.lo)
            np.testing.assert_array_equal(d.result.overall.hi, f.result.overall.hi)
    for summary in pooled.summaries:
        per = [next(s for s in r.summaries if s.method == summary.method)
               for r in study.per_seed]
        for stratum, (done, n) in summary.counts.items():
            assert done == sum(p.counts[stratum][0] for p in per)
            assert n == sum(p.counts[stratum][1] for p in per)
        assert summary.counts[ALL][1] == 4
        for metric in ("completion", "clearance_m", "vx_mps"):
            seeds = [p.means[ALL][metric] for p in per]
            assert summary.means[ALL][metric] == pytest.approx(np.mean(seeds))
            spread = next(s for s in study.spread if (s.method, s.reference, s.stratum,
                                                      s.metric) == (summary.method, "", ALL,
                                                                    metric))
            assert (spread.low, spread.high) == (min(seeds), max(seeds))
            assert spread.std == pytest.approx(np.std(seeds, ddof=1))
    # The pooled difference is the mean over (scene, seed) rows, its interval over scenes.
    (diff,) = pooled.diffs
    i = METRICS.index("clearance_m")
    per_seed = [r.diffs[0].result.overall.estimate[i] for r in study.per_seed]
    assert diff.result.overall.estimate[i] == pytest.approx(np.mean(per_seed))
    assert diff.result.overall.n == len(SCENES)
    assert diff.result.overall.lo[i] <= diff.result.overall.estimate[i] <= \
        diff.result.overall.hi[i]


def test_conclusion_changes_are_the_per_seed_signs_and_exclusions(
        pooled: ReplayEvalResult) -> None:
    study = pooled.seeds
    assert study is not None
    differences = [s for s in study.spread if s.reference]
    assert len(differences) == 3 * len(OUTCOME_METRICS)  # all, dynamic, high-dynamic
    for s in differences:
        signs = {int(np.sign(v[0])) for v in s.per_seed.values() if math.isfinite(v[0])}
        excl = {v[1] > 0 or v[2] < 0 for v in s.per_seed.values()
                if math.isfinite(v[1]) and math.isfinite(v[2])}
        assert ("sign" in s.changes) == (len(signs) > 1)
        assert ("excludes 0" in s.changes) == (len(excl) > 1)
    report = (pooled.config.out / "report.md").read_text()
    assert "## Across simulator seeds" in report
    assert "### Where a conclusion changes between seeds" in report
    for s in study.changed:
        assert f"{s.stratum} (" in report


def test_seed_files_hold_every_seed_and_the_pool(pooled: ReplayEvalResult) -> None:
    out = pooled.config.out
    with open(out / "seeds_methods.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["seed"] for r in rows} == {"0", "1", "pooled"}
    done = {(r["seed"], r["method"]): float(r["completion"]) for r in rows
            if r["stratum"] == ALL}
    for method in (f"planner-{m}" for m in METHODS):
        assert done[("pooled", method)] == pytest.approx(
            (done[("0", method)] + done[("1", method)]) / 2)
    with open(out / "seeds_differences.csv") as fh:
        diffs = list(csv.DictReader(fh))
    assert {r["seed"] for r in diffs} == {"0", "1", "pooled"}
    with open(out / "episodes.csv") as fh:
        episodes = list(csv.DictReader(fh))
    assert sorted(r["seed"] for r in episodes) == ["0"] * 4 + ["1"] * 4
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["seeds"]["seeds"] == ["0", "1"]
    assert doc["seeds"]["pooled_episodes"] == 4
    assert doc["seeds"]["scenes"] == 2
    assert set(doc["seeds"]["per_seed"]) == {"0", "1"}


def test_the_forecast_heatmaps_show_each_scene_once(pooled: ReplayEvalResult) -> None:
    # two scenes, each under two methods and two seeds: four logs per scene, several ticks each
    scenes = [Path(tick.log).name.split("__")[0] for tick in pooled.heatmaps]
    assert len(scenes) == len(set(scenes)) == len(SCENES)
    scores = [tick.score for tick in pooled.heatmaps]
    assert scores == sorted(scores, reverse=True)  # the most closing scene first


def test_a_single_seed_report_is_as_before(bench: Path, tmp_path: Path) -> None:
    result = _single(bench, 0, tmp_path / "r")
    out = tmp_path / "r"
    assert result.seeds is None
    assert not list(out.glob("seeds_*.csv"))
    assert "seed" not in (out / "episodes.csv").read_text().splitlines()[0].split(",")
    assert "seeds" not in json.loads((out / "metrics.json").read_text())
    report = (out / "report.md").read_text()
    assert "Across simulator seeds" not in report
    assert "(Table I layout, n = 2 paired scenes)" in report


def test_figure3_is_the_reference_methods_most_closing_high_dynamic_rollout(
        bench: Path, pooled: ReplayEvalResult) -> None:
    r = pooled.rollout
    assert r is not None
    assert (r.method, r.stratum, r.by_hand) == (REFERENCE, "high_dynamic", False)
    # The rule: the largest closing score over the reference method's high-dynamic logs.
    name = "demo-bench-0000__planner-persistence.mcap"
    logs = [p for p in find_logs(bench).logs if p.name == name]
    scores = {str(p): float(_score_ticks(load_anchors(p)).max()) for p in logs}
    assert r.score == max(scores.values())
    assert r.log == min((p for p, v in scores.items() if v == r.score))
    # (b) at the tick: the logged decision's chosen heading and issued speed.
    contents = read_log(r.log, topics_wanted=[topics.PLANNER])
    from frtools.evaluate.behaviour import DECISION_TYPE
    from frtools.logs.reader import decode

    _t_ns, data = min(contents.messages[topics.PLANNER],
                     key=lambda m: abs(m[0] - round(r.tick.t_s * 1e9)))
    msg = decode(data, DECISION_TYPE)
    out = pooled.config.out
    doc = json.loads((out / "metrics.json").read_text())["figures"]["fig3b_heading_bank.png"]
    assert doc["chosen_deg"] == pytest.approx(math.degrees(msg.headings[msg.chosen]), abs=1e-4)
    assert doc["speed_mps"] == pytest.approx(math.hypot(msg.vx, msg.vy), abs=1e-6)
    assert doc["flagged_headings"] == int(np.count_nonzero(msg.proximity))
    # (c): the log forecaster's +0.5 s center range was replayed, the later geometry is known.
    assert np.isfinite(r.center_forecast).all()
    assert np.isfinite(r.center_later).all()
    report = (out / "report.md").read_text()
    for name in ("fig3a_rollout.png", "fig3b_heading_bank.png", "fig3c_encounter.png"):
        assert (out / name).stat().st_size > 10_000
        assert f"]({name})" in report


def test_scene_clusters_resample_a_scene_with_all_its_seeds() -> None:
    gen = np.random.default_rng(3)
    diff = gen.normal(size=(12, 2))
    strata = np.array(["static"] * 6 + ["dynamic"] * 6)
    alone = paired_bootstrap(diff, strata, draws=4000)
    # The same scenes twice over (two seeds that happen to agree): nothing new is learnt.
    twice = paired_bootstrap(np.concatenate([diff, diff]), np.concatenate([strata, strata]),
                             draws=4000, clusters=np.array([f"s{i}" for i in range(12)] * 2))
    np.testing.assert_allclose(twice.overall.estimate, alone.overall.estimate)
    np.testing.assert_allclose(twice.overall.lo, alone.overall.lo)
    np.testing.assert_allclose(twice.overall.hi, alone.overall.hi)
    assert twice.overall.n == 12
    # Treated as independent rows, the copies would narrow the interval.
    naive = paired_bootstrap(np.concatenate([diff, diff]), np.concatenate([strata, strata]),
                             draws=4000)
    assert (naive.overall.hi - naive.overall.lo < alone.overall.hi - alone.overall.lo).all()


def test_the_cli_says_the_tables_are_pooled_over_seeds(
        bench: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from frtools.cli import main

    assert main(["replay-eval", str(bench), "--out", str(tmp_path / "r"), "--no-replay",
                 "--bootstrap", "200", "--reference", REFERENCE]) == 0
    out = capsys.readouterr().out
    assert "pooled over simulator seeds 0, 1 (" in out
    assert "8 episodes from 8 logs" in out
