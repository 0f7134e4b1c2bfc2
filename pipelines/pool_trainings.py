#!/usr/bin/env python3
"""Pool one method's bench episodes over several trainings and set them beside the baselines.

    python pipelines/pool_trainings.py reports/paper/episodes.csv runs/seed1/report/episodes.csv \
        runs/seed2/report/episodes.csv [--method planner-futureray] [--draws 50000] [--seed 0]

Each EPISODES.csv is a replay-eval report's episode table over the same bench scenes and
simulator seeds, one per trained model. The method's episodes of every table are pooled; the
other methods (the baselines) are read from the first table. Each pooled episode is paired with
the baseline's episode of the same scene and simulator seed, and the paired differences are
bootstrapped within stratum over scenes (replay-eval's bootstrap: a scene is drawn with all its
simulator seeds and trainings), so the interval covers the scenes, not the choice of trainings.
Prints JSON: the pooled rates and, per baseline, each metric's difference (method minus
baseline) with its interval; rates in percent, clearance in metres.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from frtools.errors import FrtoolsError, UsageError
from frtools.evaluate.bootstrap import DRAWS, paired_bootstrap

METRICS = ("completion", "collision", "timeout", "fall", "stuck", "clearance_m")
"""Episode columns pooled and compared; the first five are 0 / 1 flags (reported in percent)."""
NEEDED = ("method", "scene_id", "stratum", "seed", *METRICS)


def read_episodes(path: Path) -> list[dict[str, str]]:
    """The rows of one episodes.csv; UsageError naming the file and column when it lacks one."""
    try:
        with path.open(newline="") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as err:
        raise UsageError(f"{path}: cannot read ({err.strerror})") from err
    if not rows:
        raise UsageError(f"{path}: no episodes")
    missing = [c for c in NEEDED if c not in rows[0]]
    if missing:
        raise UsageError(f"{path}: not a replay-eval episodes.csv (no column {missing[0]})")
    return rows


def _value(row: dict[str, str], metric: str, path: Path) -> float:
    try:
        return float(row[metric])
    except ValueError as err:
        raise UsageError(f"{path}: {row['scene_id']} {row['method']}: {metric} is not a number "
                         f"({row[metric]!r})") from err


def pool(paths: list[Path], *, method: str, draws: int = DRAWS, seed: int = 0) -> dict[str, Any]:
    """The pooled comparison (see the module docstring) as a JSON-ready dict."""
    tables = [read_episodes(p) for p in paths]
    episodes: dict[tuple[str, str], dict[str, list[float]]] = {}  # (scene, seed) -> metric
    baselines: dict[str, dict[tuple[str, str], list[float]]] = defaultdict(dict)
    strata: dict[str, str] = {}
    for i, (path, rows) in enumerate(zip(paths, tables, strict=True)):
        mine = [r for r in rows if r["method"] == method]
        if not mine:
            raise UsageError(f"{path}: no episode of method {method}")
        for r in mine:
            key = (r["scene_id"], r["seed"])
            cell = episodes.setdefault(key, {m: [] for m in METRICS})
            for m in METRICS:
                cell[m].append(_value(r, m, path))
            strata[r["scene_id"]] = r["stratum"]
        if i == 0:
            for r in rows:
                if r["method"] != method:
                    baselines[r["method"]][(r["scene_id"], r["seed"])] = [
                        _value(r, m, path) for m in METRICS]
    counts = {len(episodes[k]["completion"]) for k in episodes}
    if len(counts) != 1:
        raise UsageError(f"the tables hold {method} episodes for different scenes or simulator "
                         "seeds: each must cover the same bench")
    scale = np.array([1.0 if m == "clearance_m" else 100.0 for m in METRICS])  # flags in %
    per_key = [(key, np.array([cell[m] for m in METRICS]).T)  # (trainings, metrics)
               for key, cell in sorted(episodes.items())]
    pooled_rows = np.concatenate([trained for _, trained in per_key])
    out: dict[str, Any] = {
        "method": method, "tables": [str(p) for p in paths], "episodes": len(pooled_rows),
        "draws": draws, "seed": seed,
        "pooled": dict(zip(METRICS, (np.nanmean(pooled_rows, axis=0) * scale).round(4).tolist(),
                           strict=True)),
        "differences": {},
    }
    for name, base in sorted(baselines.items()):
        diffs: list[np.ndarray] = []
        strat: list[str] = []
        clusters: list[str] = []
        for key, trained in per_key:
            if key not in base:
                raise UsageError(f"{paths[0]}: {name} has no episode for scene {key[0]} "
                                 f"seed {key[1]}")
            diffs.append(trained - np.array(base[key])[None, :])
            strat += [strata[key[0]]] * len(trained)
            clusters += [key[0]] * len(trained)
        result = paired_bootstrap(np.concatenate(diffs), np.array(strat), draws=draws,
                                  seed_parts=(seed, method, name),
                                  clusters=np.array(clusters))
        o = result.overall
        out["differences"][name] = {
            m: {"estimate": round(float(o.estimate[j] * scale[j]), 4),
                "lo": round(float(o.lo[j] * scale[j]), 4),
                "hi": round(float(o.hi[j] * scale[j]), 4)}
            for j, m in enumerate(METRICS)}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("tables", nargs="+", type=Path, help="episodes.csv of each training")
    parser.add_argument("--method", default="planner-futureray")
    parser.add_argument("--draws", type=int, default=DRAWS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        print(json.dumps(pool(args.tables, method=args.method, draws=args.draws,
                              seed=args.seed), indent=2))
    except FrtoolsError as err:
        print(f"pool_trainings: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
