"""`frtools record`: record simulation runs of a cohort's split (frtools.sim.record)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from frtools.cli import command
from frtools.cli.options import Executor, OutDir, RayAddress, Seed, Workers
from frtools.errors import UsageError


def parse_scene_range(text: str | None) -> tuple[int, int] | None:
    """'A:B' (half-open), 'A:' or ':B' or a single index 'A' -> (start, stop); None for all.

    An open end is resolved against the split later (stop -1 means 'to the end').
    """
    if text is None:
        return None
    try:
        if ":" in text:
            a, b = text.split(":", 1)
            start = int(a) if a.strip() else 0
            stop = int(b) if b.strip() else -1
        else:
            start = int(text)
            stop = start + 1
    except ValueError:
        raise UsageError(f"--scenes {text!r}: expected START:STOP, e.g. 0:20") from None
    return start, stop


@command("record")
def record_command(
    out: OutDir,
    cohort: Annotated[str | None, typer.Option("--cohort", help="Scene cohort: paper or demo.")]
    = None,
    split: Annotated[str | None, typer.Option(
        "--split", help="train, val, tune (where planner values are chosen) or bench "
        "(evaluated only).")] = None,
    robot: Annotated[str, typer.Option("--robot", help="go1 (the paper's legged robot: "
                                       "follows 1.9 / 0.8 m/s), go2 (legged, within 1.2 / "
                                       "0.5 m/s) or base (a fast planar body).")]
    = "go1",
    scenes: Annotated[str | None, typer.Option(
        "--scenes", help="Index range START:STOP of the split (half-open); default all.")]
    = None,
    workers: Workers = 1,
    executor: Executor = "local",
    ray_address: RayAddress = None,
    seed: Seed = 0,
    controller: Annotated[str, typer.Option(
        "--controller", help="goal_seek, or planner (with --forecaster).")] = "goal_seek",
    forecaster: Annotated[str | None, typer.Option(
        "--forecaster", help="Planner forecaster: persistence, kalman, futureray, oracle.")]
    = None,
    model: Annotated[Path | None, typer.Option(
        "--model", help="Model file for a learned forecaster.")] = None,
    perturb: Annotated[bool, typer.Option(
        "--perturb", help="Planner data collection: seeded command perturbations, so "
        "training logs hold near misses (pipelines/planner.toml [perturb]).")] = False,
    planner_config: Annotated[Path | None, typer.Option(
        "--planner-config", help="Planner values (TOML) instead of pipelines/planner.toml; "
        "every key required (pipelines/tune.py records its candidates with it).")] = None,
    ranges: Annotated[str, typer.Option(
        "--ranges", help="Online ranges: geometry (with the noise model) or learned:PATH.")]
    = "geometry",
    from_bag: Annotated[list[Path] | None, typer.Option(
        "--from-bag", help="Import robot bags instead of simulating (with --map).")] = None,
    map_file: Annotated[Path | None, typer.Option(
        "--map", help="Topic map (TOML) for --from-bag.")] = None,
    more_bags: Annotated[list[Path] | None, typer.Argument(
        help="More bags after --from-bag PATH (--from-bag a.bag b.bag ...).",
        show_default=False)] = None,
    perception: Annotated[Path | None, typer.Option(
        "--perception", help="With --from-bag: learned depth-to-range net (best.pt/.onnx) "
        "instead of the geometric conversion.")] = None,
    episode_s: Annotated[float | None, typer.Option(
        "--episode-s", help="With --from-bag: cut longer bags into episodes of this many "
        "seconds (default: the map's episode_s).")] = None,
    stop_on_collision: Annotated[bool, typer.Option(
        "--stop-on-collision", help="End an episode at the first obstacle contact.")] = False,
    realtime: Annotated[bool, typer.Option(
        "--realtime", help="Pace simulation to the wall clock (to watch a log grow live).")]
    = False,
) -> None:
    """Record one MCAP log per scene: depth, range fields, odometry, commands, obstacles,
    contacts, with run metadata, outcome and the scene description."""
    # --- BAGS: `--from-bag PATHS --map TOML` dispatches to the robot-bag importer here. ----------
    if from_bag or map_file is not None or more_bags:
        from frtools.robot.importer import ImportConfig, import_bags

        bags = tuple(from_bag or ()) + tuple(more_bags or ())
        if not from_bag or map_file is None:
            raise UsageError("--from-bag PATH [PATH ...] and --map TOML go together")
        if planner_config is not None:
            raise UsageError("--planner-config is for simulated planner runs, not --from-bag")
        bag_summary = import_bags(ImportConfig(bags=bags, map_path=map_file, out_dir=out,
                                               perception=perception, episode_s=episode_s))
        for line in bag_summary.lines():
            typer.echo(line)
        return
    if perception is not None or episode_s is not None:
        raise UsageError("--perception and --episode-s apply to --from-bag imports only")
    if cohort is None or split is None:
        raise UsageError("record needs --cohort and --split (or --from-bag PATH --map TOML)")
    # --- PLANNER: `--controller planner --forecaster NAME [--model PATH]` is validated in
    # frtools.sim.controllers.make_controller, which builds the PlannerController. -------------
    if model is not None and not model.exists():
        raise UsageError(f"--model {model}: no such file")
    # --- PERCEPTION: `--ranges learned:PATH` is resolved in frtools.sim.sensors.make_range_source.

    from frtools.sim.record import RecordConfig, record_cohort
    from frtools.sim.scenes import cohort_size

    scene_range = parse_scene_range(scenes)
    if scene_range is not None and scene_range[1] == -1:
        scene_range = (scene_range[0], cohort_size(cohort, split))
    config = RecordConfig(cohort=cohort, split=split, out_dir=out, robot=robot,
                          scenes=scene_range, workers=workers, executor=executor,
                          ray_address=ray_address, seed=seed, controller=controller,
                          forecaster=forecaster, model_path=model, perturb=perturb,
                          planner_config=planner_config, ranges=ranges,
                          stop_on_collision=stop_on_collision, realtime=realtime)
    summary = record_cohort(config)
    for line in summary.lines():
        typer.echo(line)
