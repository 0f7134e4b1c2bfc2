"""Choosing the planner's open values on the `tune` split, for the baselines only.

A sweep file (pipelines/tune.toml) names planner.toml keys and the values to try. Each candidate
(a full set of the swept values) is written as a planner TOML file, the tune split is recorded
under every baseline forecaster with it (`record --planner-config`), and the candidate is scored
by the mean over those forecasters of

    score = completion - collision_weight * collision - stuck_weight * stuck

(rates over the recorded episodes, in [0, 1]; stuck as replay-eval defines it), over every
(scene, simulator seed) episode when several seeds are run. Each candidate after the first is
also compared with the current values episode by episode: the paired gain of its score, with a
95 % interval from the within-stratum bootstrap over scenes (a scene drawn with all its seeds),
as replay-eval computes its differences; `[score] require_paired_gain = true` lets a candidate
replace the incumbent only where that interval against the incumbent lies above zero, so a win
within the closed loop's noise keeps the file. The best
candidate's values are written into planner.toml in place, each with its score and the scores of
the values tried beside it as comment lines; every other line of the file is kept. FutureRay is
never a tuning forecaster and the bench is never a tuning split: planner values are chosen where
the evaluation does not look.

Strategies: `coordinate` tries one key at a time, each value with the other keys at their best so
far (in the file's key order; a run per value), `grid` every combination. The current values
always run first, and a candidate must beat the incumbent to replace it, so ties keep the file.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from frtools.config import read_toml, set_toml_values
from frtools.errors import ConfigError, UsageError
from frtools.evaluate.episodes import load_episode
from frtools.evaluate.outcomes import EpisodeMetrics, episode_metrics
from frtools.evaluate.tune_scores import (
    Scored,
    episode_score,
    forecaster_scores,
    gain_text,
    paired_gain,
    scored_line,
)

TUNE_SPLIT = "tune"
BASELINES = ("persistence", "kalman")
"""The forecasters values may be tuned for."""
STRATEGIES = ("coordinate", "grid")


@dataclass(frozen=True)
class Sweep:
    """A sweep file: which keys, which values, which forecasters, how to score."""

    source: str
    strategy: str
    forecasters: tuple[str, ...]
    collision_weight: float
    stuck_weight: float
    values: dict[str, tuple[float, ...]]
    """'section.key' of planner.toml -> the values to try, in the file's order."""
    require_paired_gain: bool = False
    """A candidate beats the incumbent only if its paired gain's 95 % interval is above 0."""


def _number(value: Any, *, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def load_sweep(path: Path | str) -> Sweep:
    """Read and check a sweep file; ConfigError naming the file and the key."""
    src = str(path)
    data = read_toml(path, what="tuning sweep")
    unknown = set(data) - {"sweep", "score", "values"}
    if unknown:
        raise ConfigError(f"{src}: unknown section [{sorted(unknown)[0]}]")
    sweep, score, values = (data.get(k, {}) for k in ("sweep", "score", "values"))
    strategy = sweep.get("strategy", "coordinate")
    if strategy not in STRATEGIES:
        raise ConfigError(f"{src}: sweep.strategy must be one of {', '.join(STRATEGIES)}, got "
                          f"{strategy!r}")
    forecasters = tuple(sweep.get("forecasters", BASELINES))
    bad = [f for f in forecasters if f not in BASELINES]
    if bad or not forecasters:
        raise ConfigError(f"{src}: sweep.forecasters {list(forecasters)}: planner values are "
                          f"tuned for the baselines ({', '.join(BASELINES)}) only, never for "
                          "FutureRay or the privileged oracle")
    swept: dict[str, tuple[float, ...]] = {}
    for section, keys in values.items():
        if not isinstance(keys, dict):
            raise ConfigError(f"{src}: [values.{section}] must be a table of key = [values]")
        for key, candidates in keys.items():
            where = f"{src}: values.{section}.{key}"
            if not isinstance(candidates, list) or not candidates:
                raise ConfigError(f"{where} must be a non-empty list of numbers")
            swept[f"{section}.{key}"] = tuple(_number(v, where=where) for v in candidates)
    if not swept:
        raise ConfigError(f"{src}: no [values.SECTION] keys to sweep")
    require = score.get("require_paired_gain", False)
    if not isinstance(require, bool):
        raise ConfigError(f"{src}: score.require_paired_gain must be true or false, got "
                          f"{require!r}")
    unknown_score = set(score) - {"collision_weight", "stuck_weight", "require_paired_gain"}
    if unknown_score:
        raise ConfigError(f"{src}: unknown key score.{sorted(unknown_score)[0]}")
    return Sweep(source=src, strategy=strategy, forecasters=forecasters,
                 collision_weight=_number(score.get("collision_weight", 1.0),
                                          where=f"{src}: score.collision_weight"),
                 stuck_weight=_number(score.get("stuck_weight", 0.0),
                                      where=f"{src}: score.stuck_weight"),
                 values=swept, require_paired_gain=require)


@dataclass(frozen=True)
class TuneConfig:
    """One tuning run."""

    sweep: Path
    work: Path
    """Candidate planner files, their logs and tune.json go here (reused when rerun)."""
    planner: Path
    """The planner.toml to tune (read for the current values, rewritten at the end)."""
    cohort: str = "paper"
    split: str = TUNE_SPLIT
    robot: str = "base"
    scenes: tuple[int, int] | None = None
    """Half-open index range of the tune split (None: all of it)."""
    workers: int = 1
    seeds: tuple[int, ...] = (0,)
    """Simulator seeds: each candidate runs the split under every one (the same scenes, another
    sensor-noise stream each), and scores pool the (scene, seed) episodes."""
    table: str = "{section}"
    """Where the values go in planner.toml: the table name, with {section} (and {robot}) filled
    in; e.g. 'robots.{robot}.{section}' for a per-robot table."""

    def validate(self) -> None:
        """UsageError for a split other than tune (the bench above all) or a bad --table."""
        if self.split == "bench":
            raise UsageError("--split bench: the bench is evaluated, never tuned on; planner "
                             f"values are chosen on --split {TUNE_SPLIT}")
        if self.split != TUNE_SPLIT:
            raise UsageError(f"--split {self.split}: planner values are chosen on the "
                             f"{TUNE_SPLIT} split only")
        try:
            ok = "{section}" in self.table and bool(self.table.format(section="s", robot="r"))
        except (KeyError, IndexError, ValueError):
            ok = False
        if not ok:
            raise UsageError(f"--table {self.table!r}: expected a table name with {{section}} "
                             "(and optionally {robot}), e.g. 'robots.{robot}.{section}'")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise UsageError(f"--seeds {','.join(map(str, self.seeds))}: expected one or more "
                             "distinct simulator seeds, e.g. 0,1")

    def scene_range(self) -> tuple[int, int]:
        """The [start, stop) indices to record; UsageError outside the split."""
        from frtools.sim.scenes import cohort_size

        n = cohort_size(self.cohort, self.split)
        start, stop = self.scenes or (0, n)
        if not 0 <= start < stop <= n:
            raise UsageError(f"--scenes {start}:{stop} is outside {self.cohort}/{self.split} "
                             f"(it has {n} scenes: 0:{n} at most)")
        return start, stop

    def table_of(self, dotted: str) -> str:
        """The planner.toml dotted key a swept 'section.key' is written to."""
        section, _, key = dotted.partition(".")
        return f"{self.table.format(section=section, robot=self.robot)}.{key}"


Candidate = tuple[float, ...]
"""One value per swept key, in the sweep's key order."""


@dataclass
class TuneResult:
    """Every candidate run, the choice and what was written."""

    config: TuneConfig
    sweep: Sweep
    runs: list[Scored] = field(default_factory=list)
    chosen: Scored | None = None
    trials: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    """swept key -> (value, score) tried for it (coordinate: with the others at their best)."""
    gains: dict[str, list[tuple[float, dict[str, float] | None]]] = field(default_factory=dict)
    """swept key -> (value, that run's paired gain over the current values; None for them)."""


def current_values(config: TuneConfig, sweep: Sweep) -> Candidate:
    """The values planner.toml holds now (the target table, else the section); ConfigError
    naming the key for a swept key the file does not have."""
    data = read_toml(config.planner, what="planner config")

    def lookup(dotted: str) -> Any:
        node: Any = data
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                return None
            node = node[part]
        return node

    out = []
    for dotted in sweep.values:
        value = lookup(config.table_of(dotted))
        value = lookup(dotted) if value is None else value
        if value is None:
            raise ConfigError(f"{sweep.source}: values.{dotted}: no such key in "
                              f"{config.planner}")
        out.append(_number(value, where=f"{config.planner}: {dotted}"))
    return tuple(out)


def _record(config: TuneConfig, *, forecaster: str, planner_file: Path, out: Path,
            seed: int) -> list[Path]:
    from frtools.sim.record import RecordConfig, record_cohort

    summary = record_cohort(RecordConfig(
        cohort=config.cohort, split=config.split, out_dir=out, robot=config.robot,
        scenes=config.scenes, workers=config.workers, seed=seed, controller="planner",
        forecaster=forecaster, planner_config=planner_file, depth=False), progress=False)
    return [r.path for r in summary.records]


def _log_folder(folder: Path, forecaster: str, seed: int, seeds: tuple[int, ...]) -> Path:
    """Where a candidate's logs of one forecaster and seed go (one seed: FOLDER/FORECASTER, as
    before seeds were added, so earlier work folders are reused)."""
    return folder / forecaster if len(seeds) == 1 else folder / forecaster / f"seed{seed}"


def _candidate_key(text: str, config: TuneConfig, sweep: Sweep) -> str:
    seeds: int | list[int] = (config.seeds[0] if len(config.seeds) == 1
                              else sorted(config.seeds))
    return json.dumps([text, config.cohort, config.split, config.robot, config.scenes, seeds,
                       sweep.forecasters])


def _row(forecaster: str, seed: int, m: EpisodeMetrics, sweep: Sweep) -> dict[str, Any]:
    """One episode's row of a candidate's scores.json."""
    return {"forecaster": forecaster, "scene": m.scene_id, "seed": seed, "stratum": m.stratum,
            "score": episode_score(m, collision_weight=sweep.collision_weight,
                                   stuck_weight=sweep.stuck_weight)}


def _episode_rows(folder: Path, config: TuneConfig, sweep: Sweep) -> list[dict[str, Any]]:
    """The per-episode rows of a scored candidate, read again from its logs (for a scores.json
    written before it held them)."""
    rows = []
    for forecaster in sweep.forecasters:
        for seed in config.seeds:
            for path in sorted(_log_folder(folder, forecaster, seed, config.seeds).glob("*.mcap")):
                m = episode_metrics(load_episode(path))
                rows.append(_row(forecaster, seed, m, sweep))
    return rows


def run_candidate(config: TuneConfig, sweep: Sweep, candidate: Candidate) -> Scored:
    """Record the tune split under each baseline and seed with these values and score them; a
    folder already holding this candidate's scores (same values, split, robot, scenes, seeds)
    is reused."""
    from frtools.planner.config import load_planner_config

    values = dict(zip(sweep.values, candidate, strict=True))
    text = set_toml_values(config.planner.read_text(),
                           {config.table_of(k): v for k, v in values.items()},
                           source=str(config.planner))
    key = _candidate_key(text, config, sweep)
    folder = config.work / f"c-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
    done = folder / "scores.json"
    if done.exists():
        saved = json.loads(done.read_text())
        ordered = {f: saved["per_forecaster"][f] for f in sweep.forecasters}  # sweep order
        if "episodes" not in saved:  # written before scores.json held them: from its logs
            saved["episodes"] = _episode_rows(folder, config, sweep)
            if saved["episodes"]:
                tmp = done.with_suffix(".json.partial")
                tmp.write_text(json.dumps(saved, indent=2, sort_keys=True) + "\n")
                os.replace(tmp, done)
        return Scored(values=values, score=saved["score"], per_forecaster=ordered,
                      folder=str(folder), episodes=saved["episodes"])
    folder.mkdir(parents=True, exist_ok=True)
    planner_file = folder / "planner.toml"
    planner_file.write_text(text)
    load_planner_config(planner_file)  # the loader accepts it (else ConfigError naming it)
    per: dict[str, dict[str, float]] = {}
    episodes: list[dict[str, Any]] = []
    for forecaster in sweep.forecasters:
        metrics: list[EpisodeMetrics] = []
        for seed in config.seeds:
            paths = _record(config, forecaster=forecaster, planner_file=planner_file,
                            out=_log_folder(folder, forecaster, seed, config.seeds), seed=seed)
            for path in paths:
                m = episode_metrics(load_episode(path))
                metrics.append(m)
                episodes.append(_row(forecaster, seed, m, sweep))
        per[forecaster] = forecaster_scores(metrics, collision_weight=sweep.collision_weight,
                                            stuck_weight=sweep.stuck_weight)
    score = sum(row["score"] for row in per.values()) / len(per)
    tmp = done.with_suffix(".json.partial")
    tmp.write_text(json.dumps({"values": values, "score": score, "per_forecaster": per,
                               "episodes": episodes}, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, done)
    return Scored(values=values, score=score, per_forecaster=per, folder=str(folder),
                  episodes=episodes)


def _grid(sweep: Sweep, base: Candidate) -> Iterator[Candidate]:
    yield base
    for combo in itertools.product(*sweep.values.values()):
        if combo != base:
            yield combo


def beats(candidate: Scored, incumbent: Scored, sweep: Sweep, *, seed: int = 0) -> bool:
    """Whether the candidate replaces the incumbent: a higher score, and with
    `require_paired_gain` a paired gain whose 95 % interval lies above zero."""
    if candidate.score <= incumbent.score:
        return False
    return (not sweep.require_paired_gain
            or paired_gain(candidate, incumbent, seed=seed)["lo"] > 0.0)


def tune(config: TuneConfig, *,
         on_scored: Callable[[int, int, Scored], None] | None = None) -> TuneResult:
    """Run the sweep and choose; nothing is written into planner.toml (see `write_choice`).
    `on_scored(k, most, scored)` is called as each candidate is scored (the k-th of at most
    `most` runs), so a long sweep can report as it goes."""
    config.validate()
    config.scene_range()
    sweep = load_sweep(config.sweep)
    base = current_values(config, sweep)
    result = TuneResult(config=config, sweep=sweep)
    cache: dict[Candidate, Scored] = {}

    most = _run_count(sweep, base)

    def run(candidate: Candidate) -> Scored:
        if candidate not in cache:
            scored = run_candidate(config, sweep, candidate)
            if cache and scored.episodes and cache[base].episodes:  # the current values first
                scored.vs_current = paired_gain(scored, cache[base], seed=config.seeds[0])
            cache[candidate] = scored
            result.runs.append(scored)
            if on_scored is not None:
                on_scored(len(result.runs), most, scored)
        return cache[candidate]

    keys = list(sweep.values)
    best, best_scored = base, run(base)
    if sweep.strategy == "grid":
        for candidate in _grid(sweep, base):
            scored = run(candidate)
            if beats(scored, best_scored, sweep, seed=config.seeds[0]):
                best, best_scored = candidate, scored
        for i, key in enumerate(keys):
            tops = [max((s for c, s in cache.items() if c[i] == v), key=lambda s: s.score)
                    for v in sweep.values[key]]
            result.trials[key] = [(v, s.score) for v, s in zip(sweep.values[key], tops,
                                                                strict=True)]
            result.gains[key] = [(v, s.vs_current) for v, s in zip(sweep.values[key], tops,
                                                                   strict=True)]
    else:
        for i, key in enumerate(keys):
            incumbent = best
            kept = incumbent[i] in sweep.values[key]
            trials = [] if kept else [(incumbent[i], best_scored.score)]
            gains = [] if kept else [(incumbent[i], best_scored.vs_current)]
            for value in sweep.values[key]:
                candidate = (*incumbent[:i], value, *incumbent[i + 1:])
                scored = run(candidate)
                trials.append((value, scored.score))
                gains.append((value, scored.vs_current))
                if beats(scored, best_scored, sweep, seed=config.seeds[0]):
                    best, best_scored = candidate, scored
            result.trials[key] = trials
            result.gains[key] = gains
    result.chosen = best_scored
    return result


def _run_count(sweep: Sweep, base: Candidate) -> int:
    """The most candidate runs a sweep makes from the current values `base`."""
    if sweep.strategy == "grid":
        return len(list(_grid(sweep, base)))
    return 1 + sum(sum(v != base[i] for v in vals) for i, vals in enumerate(sweep.values.values()))


def plan_lines(config: TuneConfig) -> list[str]:
    """What `tune` would run, for --dry-run (reads the sweep and planner files only)."""
    config.validate()
    start, stop = config.scene_range()
    sweep = load_sweep(config.sweep)
    base = current_values(config, sweep)
    scenes = stop - start
    runs = _run_count(sweep, base)
    lines = [f"tune {config.planner} on {config.cohort}/{config.split} scenes {start}:{stop} "
             f"({scenes}) with robot {config.robot}, forecasters "
             f"{', '.join(sweep.forecasters)}",
             f"score = completion - {sweep.collision_weight:g} collision - "
             f"{sweep.stuck_weight:g} stuck, mean over the forecasters",
             f"simulator seeds {', '.join(map(str, config.seeds))}: "
             f"{scenes * len(config.seeds)} episodes per forecaster and candidate"
             + ("; a candidate must beat the incumbent with a paired 95 % interval above 0"
                if sweep.require_paired_gain else ""),
             f"strategy {sweep.strategy}: at most {runs} candidate runs, "
             f"{runs * scenes * len(config.seeds) * len(sweep.forecasters)} episodes, in "
             f"{config.work}",
             "run 1: the current values"]
    for i, (key, vals) in enumerate(sweep.values.items()):
        target = config.table_of(key)
        lines.append(f"  {key}" + (f" (written to {target})" if target != key else "")
                     + f": now {base[i]:g}, tries " + ", ".join(f"{v:g}" for v in vals))
    return lines


def _gain_lines(gains: list[tuple[float, dict[str, float] | None]]) -> list[str]:
    """The tried values' paired gains over the values before, as comment lines of at most
    about 90 characters; none where no tried value has one."""
    parts = [f"{v:g}: {gain_text(g)}" for v, g in gains if g is not None]
    if not parts:
        return []
    lines, line = [], "paired gains over the values before (95 %):"
    for part in parts:
        if len(line) + len(part) + 2 > 90:
            lines.append(line + ",")
            line = "  " + part
        else:
            line = f"{line} {part}" if line.endswith(":") else f"{line}, {part}"
    return [*lines, line]


def write_choice(result: TuneResult) -> Path:
    """Write the chosen values, with their scores as comment lines, into planner.toml in place
    (checked with the planner loader before it replaces the file)."""
    from frtools.planner.config import load_planner_config

    cfg, sweep, chosen = result.config, result.sweep, result.chosen
    assert chosen is not None
    scenes = f" scenes {cfg.scenes[0]}:{cfg.scenes[1]}" if cfg.scenes else ""
    seeds = f", seeds {','.join(map(str, cfg.seeds))}" if cfg.seeds != (0,) else ""
    per = ", ".join(f"{f} {row['score']:.3f}" for f, row in chosen.per_forecaster.items())
    gain = chosen.vs_current
    paired = ([] if gain is None else
              [f"paired gain over the values before {gain_text(gain)} "
               f"(95 %, {gain['scenes']:.0f} scenes)"])
    notes = {cfg.table_of(key): [
        f"{chosen.values[key]:g} chosen by pipelines/tune.py on {cfg.cohort}/{cfg.split}{scenes}, "
        f"robot {cfg.robot}{seeds}",
        *(["a value had to beat the one before with a paired 95 % interval above 0"]
          if sweep.require_paired_gain else []),
        f"score {chosen.score:.3f} ({per}); score = completion - {sweep.collision_weight:g} "
        f"collision - {sweep.stuck_weight:g} stuck", *paired,
        *_gain_lines(result.gains.get(key, [])),
        "tried " + ", ".join(f"{v:g}: {s:.3f}" for v, s in trials)]
        for key, trials in result.trials.items()}
    text = set_toml_values(cfg.planner.read_text(),
                           {cfg.table_of(k): v for k, v in chosen.values.items()},
                           source=str(cfg.planner), notes=notes)
    tmp = cfg.planner.with_name(f".{cfg.planner.name}.tune-{os.getpid()}")
    tmp.write_text(text)
    try:
        load_planner_config(tmp)
        os.replace(tmp, cfg.planner)
    finally:
        tmp.unlink(missing_ok=True)
    return cfg.planner


def result_json(result: TuneResult) -> dict[str, Any]:
    """Every run and the choice, as written to WORK/tune.json."""
    cfg = result.config
    return {"sweep": result.sweep.source, "strategy": result.sweep.strategy,
            "planner": str(cfg.planner), "cohort": cfg.cohort, "split": cfg.split,
            "robot": cfg.robot, "scenes": cfg.scenes, "seeds": list(cfg.seeds),
            "require_paired_gain": result.sweep.require_paired_gain,
            "forecasters": list(result.sweep.forecasters),
            "weights": {"collision": result.sweep.collision_weight,
                        "stuck": result.sweep.stuck_weight},
            "runs": [{"values": r.values, "score": r.score, "per_forecaster": r.per_forecaster,
                      "vs_current": r.vs_current, "folder": r.folder} for r in result.runs],
            "chosen": None if result.chosen is None else result.chosen.values,
            "trials": {k: [list(t) for t in v] for k, v in result.trials.items()},
            "gains": {k: [[value, gain] for value, gain in v] for k, v in result.gains.items()}}


__all__ = ["BASELINES", "Sweep", "TuneConfig", "TuneResult", "beats", "load_sweep", "paired_gain",
           "plan_lines", "result_json", "run_candidate", "scored_line", "tune", "write_choice"]
