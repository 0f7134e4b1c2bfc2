"""pipelines/tune.py and record --planner-config: a real demo sweep on the base robot writing
planner.toml in tmp_path, the plan of the shipped sweep, and the refusals (bench, FutureRay,
unknown keys, a table the planner loader does not know)."""

from __future__ import annotations

import hashlib
import json
import shutil
import tomllib
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from frtools.cli import main as frtools_main
from frtools.config import set_toml_values
from frtools.errors import ConfigError, UsageError
from frtools.evaluate.tuning import Scored, TuneConfig, beats, load_sweep, paired_gain, write_choice
from frtools.logs import read_log
from frtools.planner.config import load_planner_config, values_sha256

PIPELINES = Path(__file__).resolve().parents[2] / "pipelines"
SCENES = "3:4"
"""One demo tune scene that both baselines finish quickly (about 8 s simulated)."""


@pytest.fixture(scope="module")
def tune(repo_script: Callable[[str], ModuleType]) -> ModuleType:
    """pipelines/tune.py as a module."""
    return repo_script("pipelines/tune.py")


def _sweep(path: Path, body: str, *, forecasters: str = '["persistence", "kalman"]') -> Path:
    path.write_text(f'[sweep]\nstrategy = "coordinate"\nforecasters = {forecasters}\n'
                    f"[score]\ncollision_weight = 1.0\nstuck_weight = 0.5\n{body}")
    return path


@pytest.fixture
def planner(tmp_path: Path) -> Path:
    """A copy of the shipped planner.toml to tune."""
    return Path(shutil.copy(PIPELINES / "planner.toml", tmp_path / "planner.toml"))


# --- a real demo run ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory, tune: ModuleType) -> dict[str, Any]:
    """brake_yield_mps of the file against 0.6 on one demo tune scene, base robot."""
    tmp = tmp_path_factory.mktemp("tune")
    planner = Path(shutil.copy(PIPELINES / "planner.toml", tmp / "planner.toml"))
    sweep = _sweep(tmp / "sweep.toml", "[values.speed]\n# the slide\nbrake_yield_mps = [0.6]\n")
    argv = ["--cohort", "demo", "--scenes", SCENES, "--sweep", str(sweep), "--planner",
            str(planner), "--work", str(tmp / "work")]
    code = tune.main(argv)
    return {"code": code, "planner": planner, "argv": argv, "work": tmp / "work",
            "doc": json.loads((tmp / "work" / "tune.json").read_text())}


def test_demo_sweep_scores_both_candidates_under_both_baselines(demo_run: dict[str, Any]
                                                                ) -> None:
    assert demo_run["code"] == 0
    doc = demo_run["doc"]
    shipped = tomllib.loads((PIPELINES / "planner.toml").read_text())["speed"]["brake_yield_mps"]
    assert shipped != 0.6
    assert [r["values"] for r in doc["runs"]] == [{"speed.brake_yield_mps": shipped},
                                                  {"speed.brake_yield_mps": 0.6}]
    for run in doc["runs"]:
        rows = run["per_forecaster"]
        assert sorted(rows) == ["kalman", "persistence"]
        for row in rows.values():
            assert row["episodes"] == 1.0
            assert row["score"] == pytest.approx(row["completion"] - row["collision"]
                                                 - 0.5 * row["stuck"])
        assert run["score"] == pytest.approx((rows["kalman"]["score"]
                                              + rows["persistence"]["score"]) / 2)
    best = max(r["score"] for r in doc["runs"])
    first_best = next(r for r in doc["runs"] if r["score"] == best)  # ties keep the file's
    assert doc["chosen"] == first_best["values"]


def test_candidates_are_recorded_with_their_own_planner_file(demo_run: dict[str, Any]) -> None:
    for run in demo_run["doc"]["runs"]:
        folder = Path(run["folder"])
        sha = hashlib.sha256((folder / "planner.toml").read_bytes()).hexdigest()
        value = tomllib.loads((folder / "planner.toml").read_text())["speed"]["brake_yield_mps"]
        assert value == run["values"]["speed.brake_yield_mps"]
        logs = sorted(folder.rglob("*.mcap"))
        assert [p.parent.name for p in logs] == ["kalman", "persistence"]
        for log in logs:
            meta = read_log(log, topics_wanted=[]).run_meta()
            assert meta["planner_config_sha256"] == sha
            assert meta["planner_values_sha256"] == values_sha256(folder / "planner.toml")
            assert meta["split"] == "tune"


def test_the_choice_is_written_in_place_with_its_scores(demo_run: dict[str, Any]) -> None:
    text = demo_run["planner"].read_text()
    original = (PIPELINES / "planner.toml").read_text().splitlines()
    lines = text.splitlines()
    # Every original line but the rewritten key is still there, in order.
    kept = [ln for ln in lines if not ln.startswith(("# tune:", "brake_yield_mps ="))]
    assert kept == [ln for ln in original if not ln.startswith(("# tune:", "brake_yield_mps ="))]
    # the other keys' notes from an earlier sweep are kept as they were
    key_line = original.index(next(ln for ln in original if ln.startswith("brake_yield_mps =")))
    own = set(range(key_line - 6, key_line))  # the rewritten key's own old notes, just above it
    old_notes = [ln for k, ln in enumerate(original) if ln.startswith("# tune:") and k not in own]
    assert all(ln in lines for ln in old_notes)
    chosen = demo_run["doc"]["chosen"]["speed.brake_yield_mps"]
    assert load_planner_config(demo_run["planner"]).speed.brake_yield_mps == chosen
    i = lines.index(f"brake_yield_mps = {chosen!r}")
    runs = {r["values"]["speed.brake_yield_mps"]: r["score"] for r in demo_run["doc"]["runs"]}
    assert lines[i - 4].startswith(f"# tune: {chosen:g} chosen by pipelines/tune.py on "
                                   f"demo/tune scenes {SCENES}, robot base")
    assert lines[i - 1] == "# tune: tried " + ", ".join(f"{v:g}: {s:.3f}"
                                                        for v, s in runs.items())
    # the tried value's paired gain over the file's value (which has none: it is the file's)
    gain = demo_run["doc"]["runs"][1]["vs_current"]
    assert lines[i - 2] == (f"# tune: paired gains over the values before (95 %): 0.6: "
                            f"{gain['gain']:+.3f} [{gain['lo']:+.3f}, {gain['hi']:+.3f}]")
    assert demo_run["doc"]["gains"]["speed.brake_yield_mps"] == [[0.8, None], [0.6, gain]]


def test_a_rerun_reuses_the_scored_candidates_and_does_not_pile_up_notes(
        demo_run: dict[str, Any], tune: ModuleType) -> None:
    before = demo_run["planner"].read_text()
    logs = {p: p.stat().st_mtime_ns for p in demo_run["work"].rglob("*.mcap")}
    assert tune.main(demo_run["argv"]) == 0
    assert demo_run["planner"].read_text() == before
    assert {p: p.stat().st_mtime_ns for p in demo_run["work"].rglob("*.mcap")} == logs


def test_each_candidate_is_reported_as_it_is_scored(demo_run: dict[str, Any], tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str],
                                                    tune: ModuleType) -> None:
    # a rerun over a copy of the work folder scores from the cache and reports every candidate
    work = Path(shutil.copytree(demo_run["work"], tmp_path / "work"))
    planner = Path(shutil.copy(PIPELINES / "planner.toml", tmp_path / "planner.toml"))
    argv = [*demo_run["argv"]]
    argv[argv.index("--planner") + 1], argv[argv.index("--work") + 1] = str(planner), str(work)
    capsys.readouterr()
    assert tune.main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    runs = demo_run["doc"]["runs"]
    assert lines[0] == (f"[1/2] score {runs[0]['score']:.3f} (persistence "
                        f"{runs[0]['per_forecaster']['persistence']['score']:.3f}, kalman "
                        f"{runs[0]['per_forecaster']['kalman']['score']:.3f}) for "
                        "speed.brake_yield_mps = 0.8")
    assert lines[1].startswith(f"[2/2] score {runs[1]['score']:.3f} (")
    assert "speed.brake_yield_mps = 0.6; paired gain over the current values " in lines[1]
    assert lines[2].startswith(f"wrote {planner}: speed.brake_yield_mps = ")


def test_a_winning_value_replaces_the_old_one(demo_run: dict[str, Any], tmp_path: Path) -> None:
    from frtools.evaluate.tuning import TuneResult

    planner = Path(shutil.copy(demo_run["planner"], tmp_path / "planner.toml"))
    config = TuneConfig(sweep=tmp_path / "unused.toml", work=tmp_path, planner=planner,
                        cohort="demo", scenes=(3, 4))
    sweep = load_sweep(_sweep(tmp_path / "s.toml", "[values.speed]\nbrake_yield_mps = [0.6]\n"))
    runs = [Scored(values=r["values"], score=r["score"], per_forecaster=r["per_forecaster"],
                   folder=r["folder"]) for r in demo_run["doc"]["runs"]]
    result = TuneResult(config=config, sweep=sweep, runs=runs, chosen=runs[1],
                        trials={"speed.brake_yield_mps": [(0.3, 0.25), (0.6, 0.75)]})
    tried_before = planner.read_text().count("# tune: tried")
    write_choice(result)
    assert load_planner_config(planner).speed.brake_yield_mps == 0.6
    assert planner.read_text().count("# tune: tried") == tried_before  # replaced, not added
    assert "# tune: tried 0.3: 0.250, 0.6: 0.750\nbrake_yield_mps = 0.6\n" in planner.read_text()


# --- several seeds and the paired gain ------------------------------------------------------------
@pytest.fixture(scope="module")
def two_seed_run(tmp_path_factory: pytest.TempPathFactory, tune: ModuleType) -> dict[str, Any]:
    """The demo sweep of demo_run under simulator seeds 0 and 1."""
    tmp = tmp_path_factory.mktemp("tune2")
    planner = Path(shutil.copy(PIPELINES / "planner.toml", tmp / "planner.toml"))
    sweep = _sweep(tmp / "sweep.toml", "[values.speed]\nbrake_yield_mps = [0.6]\n")
    code = tune.main(["--cohort", "demo", "--scenes", SCENES, "--seeds", "0,1", "--sweep",
                      str(sweep), "--planner", str(planner), "--work", str(tmp / "work")])
    return {"code": code, "planner": planner, "work": tmp / "work",
            "doc": json.loads((tmp / "work" / "tune.json").read_text())}


def test_each_candidate_runs_every_seed_and_pools_them(two_seed_run: dict[str, Any],
                                                       demo_run: dict[str, Any]) -> None:
    assert two_seed_run["code"] == 0
    doc = two_seed_run["doc"]
    assert doc["seeds"] == [0, 1]
    for run in doc["runs"]:
        for forecaster in ("persistence", "kalman"):
            assert run["per_forecaster"][forecaster]["episodes"] == 2.0  # 1 scene x 2 seeds
            seeds = {read_log(p).run_meta()["seed"]
                     for p in (Path(run["folder"]) / forecaster).glob("seed*/*.mcap")}
            assert seeds == {0, 1}
    # seed 0 alone is demo_run's recording: the same episodes, so the same seed-0 scores
    one = {r["values"]["speed.brake_yield_mps"]: r for r in demo_run["doc"]["runs"]}
    for run in doc["runs"]:
        episodes = json.loads((Path(run["folder"]) / "scores.json").read_text())["episodes"]
        seed0 = {e["forecaster"]: e["score"] for e in episodes if e["seed"] == 0}
        alone = one[run["values"]["speed.brake_yield_mps"]]["per_forecaster"]
        assert seed0 == {f: alone[f]["score"] for f in seed0}


def test_the_paired_gain_is_reported_and_written_beside_the_choice(
        two_seed_run: dict[str, Any], tmp_path: Path) -> None:
    from frtools.evaluate.tuning import TuneResult

    first, second = two_seed_run["doc"]["runs"]
    assert first["vs_current"] is None  # the current values themselves
    gain = second["vs_current"]
    assert gain["scenes"] == 1.0
    assert gain["gain"] == pytest.approx(second["score"] - first["score"])
    assert f"demo/tune scenes {SCENES}, robot base, seeds 0,1" in \
        two_seed_run["planner"].read_text()
    # a chosen candidate carries its gain into the file, beside its score
    planner = Path(shutil.copy(PIPELINES / "planner.toml", tmp_path / "planner.toml"))
    config = TuneConfig(sweep=tmp_path / "unused.toml", work=tmp_path, planner=planner,
                        cohort="demo", scenes=(3, 4), seeds=(0, 1))
    sweep = load_sweep(_sweep(tmp_path / "s.toml", "[values.speed]\nbrake_yield_mps = [0.6]\n"))
    chosen = Scored(values={"speed.brake_yield_mps": 0.6}, score=0.75, per_forecaster={},
                    folder="f", vs_current={"gain": 0.0625, "lo": 0.0125, "hi": 0.125,
                                            "scenes": 4.0})
    gains = [(0.3, {"gain": -0.34, "lo": -0.471, "hi": -0.225, "scenes": 4.0}),
             (0.5, {"gain": -0.023, "lo": -0.054, "hi": 0.006, "scenes": 4.0}),
             (0.6, chosen.vs_current), (0.8, None)]
    write_choice(TuneResult(config=config, sweep=sweep, chosen=chosen,
                            trials={"speed.brake_yield_mps": [(0.3, 0.4), (0.5, 0.7),
                                                              (0.6, 0.75), (0.8, 0.6875)]},
                            gains={"speed.brake_yield_mps": gains}))
    text = planner.read_text()
    assert ("# tune: paired gain over the values before +0.062 [+0.013, +0.125] (95 %, 4 scenes)\n"
            "# tune: paired gains over the values before (95 %): 0.3: -0.340 [-0.471, -0.225],\n"
            "# tune:   0.5: -0.023 [-0.054, +0.006], 0.6: +0.062 [+0.013, +0.125]\n"
            "# tune: tried 0.3: 0.400, 0.5: 0.700, 0.6: 0.750, 0.8: 0.688\n"
            "brake_yield_mps = 0.6\n") in text


def test_one_seed_work_folders_keep_their_name(demo_run: dict[str, Any]) -> None:
    # the key of a one-seed candidate is the one it had before seeds came in, so a rerun of an
    # earlier work folder reuses its logs
    first = demo_run["doc"]["runs"][0]
    text = Path(first["folder"], "planner.toml").read_text()
    key = json.dumps([text, "demo", "tune", "base", [3, 4], 0, ["persistence", "kalman"]])
    assert Path(first["folder"]).name == f"c-{hashlib.sha256(key.encode()).hexdigest()[:12]}"


def _scored(scores: dict[tuple[str, int, str], float], *, strata: dict[str, str]) -> Scored:
    """A candidate's episodes from (scene, seed, forecaster) -> score."""
    rows = [{"scene": sc, "seed": seed, "forecaster": f, "stratum": strata[sc], "score": v}
            for (sc, seed, f), v in scores.items()]
    by_f: dict[str, list[float]] = {}
    for (_, _, f), v in scores.items():
        by_f.setdefault(f, []).append(v)
    mean = sum(sum(v) / len(v) for v in by_f.values()) / len(by_f)
    return Scored(values={}, score=mean, per_forecaster={}, folder="f", episodes=rows)


STRATA = {"s0": "static", "s1": "static", "d0": "dynamic", "d1": "dynamic"}


def test_paired_gain_pairs_episodes_and_resamples_scenes() -> None:
    keys = [(sc, seed, f) for sc in STRATA for seed in (0, 1) for f in ("persistence", "kalman")]
    base = {k: 1.0 for k in keys}
    # one scene collides in both seeds under Kalman with the candidate
    worse = dict(base)
    worse[("d1", 0, "kalman")] = worse[("d1", 1, "kalman")] = 0.0
    inc, cand = _scored(base, strata=STRATA), _scored(worse, strata=STRATA)
    gain = paired_gain(cand, inc, draws=4000)
    # two of the 8 (scene, seed) rows lose half a point (the mean over the two forecasters)
    assert gain["gain"] == pytest.approx(-0.125)
    assert gain["scenes"] == 4.0
    # a draw holds d1 (both its seeds) 0, 1 or 2 times among the two dynamic scenes
    assert (gain["lo"], gain["hi"]) == (-0.25, 0.0)
    # a scene drawn with all its seeds: opposite gains in its two seeds cancel in every draw
    mixed = dict(base)
    mixed[("d1", 0, "kalman")], mixed[("d1", 1, "kalman")] = 0.0, 2.0
    both = paired_gain(_scored(mixed, strata=STRATA), inc, draws=2000)
    assert both["gain"] == both["lo"] == both["hi"] == 0.0
    same = paired_gain(inc, inc, draws=500)
    assert same["gain"] == same["lo"] == same["hi"] == 0.0
    other = dict(base)
    del other[("s0", 1, "kalman")]
    with pytest.raises(UsageError, match="not the same episodes"):
        paired_gain(_scored(other, strata=STRATA), inc)


def test_a_gain_within_the_noise_keeps_the_incumbent_when_asked(tmp_path: Path) -> None:
    keys = [(sc, seed, f) for sc in STRATA for seed in (0, 1) for f in ("persistence", "kalman")]
    base = {k: 0.5 for k in keys}
    lucky = dict(base)
    lucky[("s0", 0, "persistence")] = 1.0  # one episode better: a higher score, not a sure one
    sure = {k: 1.0 for k in keys}  # every episode better
    inc = _scored(base, strata=STRATA)
    plain = load_sweep(_sweep(tmp_path / "a.toml", "[values.speed]\nbrake_yield_mps = [0.6]\n"))
    strict = load_sweep(_sweep(tmp_path / "b.toml", "require_paired_gain = true\n"
                               "[values.speed]\nbrake_yield_mps = [0.6]\n"))
    assert strict.require_paired_gain
    assert not plain.require_paired_gain
    assert beats(_scored(lucky, strata=STRATA), inc, plain)
    assert not beats(_scored(lucky, strata=STRATA), inc, strict)
    assert beats(_scored(sure, strata=STRATA), inc, strict)
    assert not beats(inc, inc, plain)


# --- plans and refusals ---------------------------------------------------------------------------
def test_dry_run_prints_the_plan_of_the_shipped_sweep(capsys: pytest.CaptureFixture[str],
                                                      tmp_path: Path, tune: ModuleType) -> None:
    assert tune.main(["--dry-run", "--work", str(tmp_path / "w")]) == 0
    out = capsys.readouterr().out
    assert "on paper/tune scenes 0:60 (60) with robot base, forecasters persistence, kalman" in out
    for key in load_sweep(PIPELINES / "tune.toml").values:
        assert f"  {key}: now " in out
    assert not (tmp_path / "w").exists()  # nothing recorded


def test_the_bench_is_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                              tune: ModuleType) -> None:
    code = tune.main(["--split", "bench", "--cohort", "demo", "--work", str(tmp_path / "w")])
    assert code == 2
    assert capsys.readouterr().err.strip() == (
        "tune: --split bench: the bench is evaluated, never tuned on; planner values are "
        "chosen on --split tune")
    assert not (tmp_path / "w").exists()


@pytest.mark.parametrize(("forecasters", "body", "message"), [
    ('["persistence", "futureray"]', "[values.speed]\nbrake_yield_mps = [0.5]\n",
     "planner values are tuned for the baselines (persistence, kalman) only"),
    ('["persistence"]', "[values.speed]\nno_such_key = [0.5]\n",
     "values.speed.no_such_key: no such key in"),
    ('["persistence"]', "[values.speed]\nbrake_yield_mps = []\n",
     "values.speed.brake_yield_mps must be a non-empty list of numbers"),
    ('["persistence"]', "require_paired_gain = 1\n[values.speed]\nbrake_yield_mps = [0.5]\n",
     "score.require_paired_gain must be true or false"),
    ('["persistence"]', "collision_weigth = 2.0\n[values.speed]\nbrake_yield_mps = [0.5]\n",
     "unknown key score.collision_weigth"),
])
def test_bad_sweeps_are_refused_naming_the_key(forecasters: str, body: str, message: str,
                                               planner: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str],
                                               tune: ModuleType) -> None:
    sweep = _sweep(tmp_path / "bad.toml", body, forecasters=forecasters)
    code = tune.main(["--cohort", "demo", "--sweep", str(sweep), "--planner", str(planner),
                      "--work", str(tmp_path / "w")])
    err = capsys.readouterr().err
    assert code == 2
    assert str(sweep) in err
    assert message in err


def test_a_table_the_planner_loader_does_not_know_is_refused_before_recording(
        planner: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        tune: ModuleType) -> None:
    before = planner.read_text()
    sweep = _sweep(tmp_path / "s.toml", "[values.speed]\nbrake_yield_mps = [0.5]\n")
    code = tune.main(["--cohort", "demo", "--scenes", SCENES, "--sweep", str(sweep),
                      "--planner", str(planner), "--work", str(tmp_path / "w"),
                      "--table", "robots.{robot}.{section}"])
    assert code == 2
    assert "unknown section [robots]" in capsys.readouterr().err
    assert planner.read_text() == before
    assert not list((tmp_path / "w").rglob("*.mcap"))


# --- the line-level rewrite ----------------------------------------------------------------------
def test_rewrite_keeps_comments_and_adds_missing_keys() -> None:
    text = "# head\n[a]\n# why x\nx = 1.0  # inline\ny = 'k#v'\n\n[b]\nz = 2\n"
    new = set_toml_values(text, {"a.x": 0.5, "a.w": 3.0, "c.q": 1.0}, source="t.toml",
                          notes={"a.x": ["tuned"]})
    assert new == ("# head\n[a]\n# why x\n# tune: tuned\nx = 0.5  # inline\ny = 'k#v'\nw = 3.0\n"
                   "\n[b]\nz = 2\n\n[c]\nq = 1.0\n")
    assert tomllib.loads(new) == {"a": {"x": 0.5, "y": "k#v", "w": 3.0}, "b": {"z": 2},
                                  "c": {"q": 1.0}}


def test_rewrite_refuses_a_value_over_several_lines() -> None:
    with pytest.raises(ConfigError, match=r"t.toml: not valid TOML after rewriting"):
        set_toml_values("[a]\nx = [\n  1,\n  2,\n]\n", {"a.x": 0.5}, source="t.toml")


# --- record --planner-config ---------------------------------------------------------------------
@pytest.mark.parametrize(("extra", "message"), [
    (["--controller", "goal_seek"], "--planner-config need --controller planner"),
    (["--controller", "planner", "--forecaster", "persistence"], "planner config not found"),
])
def test_record_planner_config_errors(extra: list[str], message: str, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    code = frtools_main(["record", "--cohort", "demo", "--split", "tune", "--robot", "base",
                         "--out", str(tmp_path / "o"), "--planner-config",
                         str(tmp_path / "missing.toml"), *extra])
    assert code == 2
    assert message in capsys.readouterr().err


def test_a_table_template_without_its_section_is_a_usage_error(
        capsys: pytest.CaptureFixture[str], tune: ModuleType) -> None:
    assert tune.main(["--dry-run", "--table", "robots.{nope}"]) == 2
    assert "--table 'robots.{nope}': expected a table name with {section}" in \
        capsys.readouterr().err
