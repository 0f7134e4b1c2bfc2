#!/usr/bin/env python3
"""Choose the planner's open values on the tune split and write them into pipelines/planner.toml.

    python pipelines/tune.py --cohort paper --robot base --work runs/tune/base --workers 2
    python pipelines/tune.py --cohort paper --robot go1 --seeds 0,1 --workers 2
    python pipelines/tune.py --cohort demo --scenes 0:1 --dry-run

The sweep (keys, values, strategy, score weights) is pipelines/tune.toml; what is run and scored
is frtools.evaluate.tuning's docstring. Every candidate's logs and scores stay under --work, with
tune.json summing them up; a rerun reuses the candidates already scored. Only the `tune` split is
accepted: the bench is evaluated, never tuned on.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from frtools.errors import FrtoolsError, UsageError
from frtools.evaluate.tuning import (
    TuneConfig,
    plan_lines,
    result_json,
    scored_line,
    tune,
    write_choice,
)

HERE = Path(__file__).resolve().parent


def _scenes(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    start, sep, stop = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return int(start or 0), int(stop)
    except ValueError:
        raise UsageError(f"--scenes {text!r}: expected START:STOP, e.g. 0:20") from None


def _seeds(text: str | None, single: int | None) -> tuple[int, ...]:
    if text is not None and single is not None:
        raise UsageError("--seed and --seeds: give one of them")
    if text is None:
        return (0 if single is None else single,)
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise UsageError(f"--seeds {text!r}: expected comma-separated integers, e.g. 0,1") \
            from None


def parse_args(argv: list[str] | None) -> tuple[TuneConfig, bool]:
    """The tuning run the command line asks for, and whether it is a dry run."""
    p = argparse.ArgumentParser(prog="pipelines/tune.py", description=__doc__.split("\n")[0])
    p.add_argument("--sweep", type=Path, default=HERE / "tune.toml", help="sweep file")
    p.add_argument("--planner", type=Path, default=HERE / "planner.toml",
                   help="planner TOML to tune and rewrite in place")
    p.add_argument("--work", type=Path, default=None,
                   help="folder for candidate files, logs and tune.json "
                   "(default runs/tune/COHORT-ROBOT)")
    p.add_argument("--cohort", default="paper", help="paper or demo")
    p.add_argument("--split", default="tune", help="must be tune (bench is refused)")
    p.add_argument("--robot", default="base", help="base, go1 or go2")
    p.add_argument("--scenes", default=None, help="index range START:STOP of the split")
    p.add_argument("--workers", type=int, default=1, help="recording worker processes")
    p.add_argument("--seeds", default=None,
                   help="simulator seeds, comma-separated (default 0): each candidate runs the "
                   "split under every one and its score pools them")
    p.add_argument("--seed", type=int, default=None, help="one simulator seed (as --seeds N)")
    p.add_argument("--table", default="{section}",
                   help="planner.toml table the values go to, e.g. 'robots.{robot}.{section}'")
    p.add_argument("--dry-run", action="store_true", help="print the plan; record nothing")
    args = p.parse_args(argv)
    work = args.work or Path("runs") / "tune" / f"{args.cohort}-{args.robot}"
    config = TuneConfig(sweep=args.sweep, work=work, planner=args.planner, cohort=args.cohort,
                        split=args.split, robot=args.robot, scenes=_scenes(args.scenes),
                        workers=args.workers, seeds=_seeds(args.seeds, args.seed),
                        table=args.table)
    return config, bool(args.dry_run)


def main(argv: list[str] | None = None) -> int:
    """Run (or with --dry-run, print) the sweep; 0 on success, the error's exit code else."""
    try:
        config, dry_run = parse_args(argv)
        if dry_run:
            print("\n".join(plan_lines(config)))
            return 0
        result = tune(config, on_scored=lambda k, most, run: print(
            f"[{k}/{most}] {scored_line(run)}", flush=True))
        config.work.mkdir(parents=True, exist_ok=True)
        (config.work / "tune.json").write_text(json.dumps(result_json(result), indent=2,
                                                          sort_keys=True) + "\n")
        path = write_choice(result)
        assert result.chosen is not None
        print(f"wrote {path}: " + ", ".join(f"{k} = {v:g}"
                                            for k, v in result.chosen.values.items())
              + f" (score {result.chosen.score:.3f}); every run in {config.work / 'tune.json'}")
    except FrtoolsError as err:
        if os.environ.get("FRTOOLS_DEBUG"):
            raise
        print(f"tune: {err}", file=sys.stderr)
        return err.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main())
