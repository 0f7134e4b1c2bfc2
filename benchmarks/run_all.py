"""Run every benchmark (benchmarks/*.py) and write one JSON summary.

Each benchmark script prints one JSON object on stdout. This runner starts each in its own
interpreter (one after the other: they time themselves against a bare baseline in the same
run, so they must not share the cores), collects the objects and writes

    {"frtools_version", "started_utc", "host": {...}, "quick", "wall_s",
     "benchmarks": {NAME: {"ok", "returncode", "wall_s", "argv", "result" | "error"}}}

to benchmarks/results.json (or --out). With --quick a script gets `--quick` if it declares that
option, else the smallest settings listed in QUICK_ARGS below, so the whole set finishes in
minutes: a check that every benchmark runs, not figures to report. Exit status 1 if any failed.

    .venv/bin/python benchmarks/run_all.py [--quick] [--only record,train] [--out PATH]
        [--timeout 1800]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

QUICK_ARGS: dict[str, list[str]] = {
    # Smallest settings that still exercise every code path of the script.
    "build_dataset": ["--logs", "2", "--seconds", "10", "--rounds", "1"],
    "locomotion": ["--episodes", "2", "--episode-s", "3"],
    "perception": ["--steps", "2", "--batch", "4"],
    "replay_eval": ["--scenes", "1"],
    "train": ["--blocks", "2", "--block-batches", "2"],
}


def find_benchmarks(only: list[str] | None = None) -> list[Path]:
    """The benchmark scripts, sorted by name (this runner excluded); `only` filters by name."""
    scripts = sorted(p for p in HERE.glob("*.py")
                     if p.name != Path(__file__).name and not p.name.startswith("_"))
    if only:
        names = {p.stem for p in scripts}
        unknown = sorted(set(only) - names)
        if unknown:
            raise SystemExit(f"--only: no benchmark named {', '.join(unknown)} "
                             f"(have {', '.join(sorted(names))})")
        scripts = [p for p in scripts if p.stem in only]
    return scripts


def quick_args(script: Path) -> list[str]:
    """`--quick` if the script declares it, else its QUICK_ARGS entry (none if unlisted)."""
    if '"--quick"' in script.read_text():
        return ["--quick"]
    return list(QUICK_ARGS.get(script.stem, []))


def last_json_object(text: str) -> dict[str, Any]:
    """The last JSON object printed on stdout (a script may print progress lines before it)."""
    text = text.strip()
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        value = None
        lines = text.splitlines()
        for i in range(len(lines) - 1, -1, -1):
            if lines[i].startswith("{"):
                try:
                    value = json.loads("\n".join(lines[i:]))
                    break
                except json.JSONDecodeError:
                    continue
    if not isinstance(value, dict):
        raise ValueError("no JSON object on stdout")
    return value


def run_one(script: Path, *, quick: bool, timeout_s: float) -> dict[str, Any]:
    """Run one benchmark script; its JSON result or the tail of its error output."""
    argv = [sys.executable, str(script.relative_to(ROOT))] + (quick_args(script) if quick
                                                             else [])
    start = time.perf_counter()
    entry: dict[str, Any] = {"argv": argv[1:]}
    try:
        done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True,
                              timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        entry.update(ok=False, returncode=None, error=f"timed out after {timeout_s:.0f} s")
    else:
        entry["returncode"] = done.returncode
        if done.returncode == 0:
            try:
                entry.update(ok=True, result=last_json_object(done.stdout))
            except ValueError as err:
                entry.update(ok=False, error=f"{err}; stdout ends: {done.stdout[-500:]!r}")
        else:
            tail = (done.stderr.strip() or done.stdout.strip()).splitlines()[-8:]
            entry.update(ok=False, error="\n".join(tail))
    entry["wall_s"] = round(time.perf_counter() - start, 2)
    return entry


def host() -> dict[str, Any]:
    """What machine the figures come from."""
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "machine": platform.machine()}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks and write the summary; 0 if every one succeeded."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="smallest settings: checks that each benchmark runs")
    parser.add_argument("--only", help="comma-separated benchmark names (e.g. record,train)")
    parser.add_argument("--out", type=Path, default=HERE / "results.json",
                        help="summary JSON (default benchmarks/results.json)")
    parser.add_argument("--timeout", type=float, default=1800.0,
                        help="seconds per benchmark before it counts as failed")
    args = parser.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else None
    scripts = find_benchmarks(only)
    try:
        from frtools import __version__ as version
    except ImportError:
        version = None
    summary: dict[str, Any] = {
        "frtools_version": version,
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "host": host(), "quick": args.quick, "benchmarks": {},
    }
    start = time.perf_counter()
    for script in scripts:
        print(f"benchmark {script.stem} ...", file=sys.stderr, flush=True)
        entry = run_one(script, quick=args.quick, timeout_s=args.timeout)
        summary["benchmarks"][script.stem] = entry
        status = "ok" if entry["ok"] else "FAILED"
        print(f"  {status} in {entry['wall_s']:.1f} s", file=sys.stderr, flush=True)
    summary["wall_s"] = round(time.perf_counter() - start, 2)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".partial")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(args.out)
    failed = [name for name, e in summary["benchmarks"].items() if not e["ok"]]
    print(f"wrote {args.out}: {len(scripts) - len(failed)} of {len(scripts)} benchmarks ok"
          + (f"; failed: {', '.join(failed)}" if failed else ""), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
