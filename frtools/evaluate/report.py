"""Writing a replay-eval result: report.md, metrics.json, CSV files and the PNG figures.

Every number in report.md is also in metrics.json and in a CSV file. Nothing here depends on the
wall clock, so the same logs, options and seed give the same report.md, metrics.json and CSVs.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from frtools import __version__
from frtools.constants import SCHEMA_VERSION
from frtools.evaluate import collisions as collision_causes
from frtools.evaluate import diagnostic, plots
from frtools.evaluate.episodes import DISPLAY_NAMES
from frtools.evaluate.forecast_replay import METRIC_TITLES
from frtools.evaluate.outcomes import (
    ALL,
    METRICS,
    OUTCOME_METRICS,
    STUCK_PROGRESS_M,
    STUCK_WINDOW_S,
    stratum_sort_key,
)
from frtools.evaluate.result import ReplayEvalResult
from frtools.evaluate.seed_report import seed_json, seed_markdown, write_seed_csvs
from frtools.evaluate.seeds import seed_label
from frtools.evaluate.tables import (
    BASELINE_FORECASTER,
    COLUMN_TITLES,
    behaviour_markdown,
    counts_markdown,
    difference_json,
    differences_markdown,
    markdown_table,
    outcome_counts_markdown,
    stratum_differences_markdown,
    table1_markdown,
    table2_markdown,
)

TRAJECTORY_SCENES = 8
"""Scenes in the Figure 4 panel (the paper shows eight)."""
PRIVILEGED_NOTE = ("\u2020 privileged: the oracle reads the simulator's future obstacle "
                   "positions. It is an upper bound for diagnostics, never an online method, "
                   "and is left out of the bests.")


def _clean(value: Any) -> Any:
    """JSON-safe values: NaN/inf -> None, numpy scalars and arrays -> Python."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        for row in rows:
            writer.writerow(["" if isinstance(v, float) and not math.isfinite(v) else
                             (f"{v:.6g}" if isinstance(v, float) else v) for v in row])


def _fmt(value: float, digits: int = 3) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _forecaster_label(name: str, privileged: bool) -> str:
    label = DISPLAY_NAMES.get(name, name)
    return label + (" \u2020" if privileged and "privileged" not in label else "")


# --- the pieces -----------------------------------------------------------------------------------
def _figures(result: ReplayEvalResult, out: Path) -> dict[str, Any]:
    """Write every figure there is data for; returns {file: plotted data summary}."""
    figs: dict[str, Any] = {}
    if result.summaries and result.paired is not None:
        strata = sorted({k for s in result.summaries for k in s.counts if k != ALL},
                        key=stratum_sort_key)
        labels = [s.label + (" \u2020" if s.privileged else "") for s in result.summaries]
        data = plots.plot_stratum_completion(
            out / "fig5b_stratum_completion.png", labels=labels, strata=strata,
            counts=[[s.counts.get(k, (0, 0)) for k in strata] for s in result.summaries])
        figs["fig5b_stratum_completion.png"] = {"completed": data["completed"].tolist(),
                                                "scenes": data["scenes"].tolist()}
        data = plots.plot_completion_speed(
            out / "fig5a_completion_speed.png", methods=[s.method for s in result.summaries],
            labels=labels, completion_pct=[s.means[ALL]["completion"] for s in result.summaries],
            path_speed_mps=[s.means[ALL]["path_speed_mps"] for s in result.summaries],
            privileged=[s.privileged for s in result.summaries])
        figs["fig5a_completion_speed.png"] = {"frontier": data["frontier"]}
        panels = _trajectory_panels(result)
        if panels:
            data = plots.plot_trajectories(out / "fig4_trajectories.png", scenes=panels,
                                           methods=list(result.paired.methods),
                                           labels=result.paired.labels)
            figs["fig4_trajectories.png"] = {"scenes": sorted(data["scenes"])}
    figs.update(_figure3(result, out))
    for i, tick in enumerate(result.heatmaps):
        name = f"fig3a_heatmap_{i}.png"
        data = plots.plot_heatmaps(
            out / name, current=tick.current, forecasts=tick.forecasts, future=tick.future,
            title=f"{Path(tick.log).name}  t = {tick.t_s:.2f} s")
        figs[name] = {"log": tick.log, "t_s": tick.t_s, "center_min_m": data["center_min"]}
    return figs


def _figure3(result: ReplayEvalResult, out: Path) -> dict[str, Any]:
    """Figure 3 (a), (b) and (c) of the chosen rollout (frtools.evaluate.diagnostic)."""
    r = result.rollout
    if r is None:
        return {}
    where = f"{Path(r.log).name} (seed {seed_label(r.seed)}, {r.stratum})"
    tick = r.tick
    a = plots.plot_heatmaps(out / "fig3a_rollout.png", current=tick.current,
                            forecasts=tick.forecasts, future=tick.future,
                            title=f"{where}  t = {tick.t_s:.2f} s")
    b = plots.plot_heading_bank(out / "fig3b_heading_bank.png", t_s=r.bank.t_s,
                                headings_deg=r.bank.headings_deg, speed_bound=r.bank.speed_bound,
                                proximity=r.bank.proximity, chosen=r.bank.chosen,
                                command=r.bank.command, tick_s=tick.t_s,
                                title=f"logged heading bank, {where}")
    c = plots.plot_encounter(out / "fig3c_encounter.png", t_s=r.t_s, center_now=r.center_now,
                             center_forecast=r.center_forecast, center_later=r.center_later,
                             forecaster=r.forecaster, command_t_s=r.bank.t_s,
                             command=r.bank.command, odom_t_s=r.odom_t_s, odom_vx=r.odom_vx,
                             tick_s=tick.t_s, title=f"center range and issued command, {where}")
    summary = {"log": r.log, "seed": r.seed, "method": r.method, "scene_id": r.scene_id,
               "stratum": r.stratum, "score_m": r.score, "by_hand": r.by_hand,
               **diagnostic.tick_summary(r)}
    return {"fig3a_rollout.png": {**summary, "center_min_m": a["center_min"]},
            "fig3b_heading_bank.png": {**summary, "crosses": b["crosses"], "tick": b["tick"]},
            "fig3c_encounter.png": {**summary, "tick": c["tick"]}}


def _trajectory_panels(result: ReplayEvalResult) -> list[dict[str, Any]]:
    """Up to TRAJECTORY_SCENES paired scenes, preferring those where the outcomes differ (of
    the first simulator seed when there are several)."""
    assert result.paired is not None
    paired, seed = result.paired, (result.episodes[0].seed if result.episodes else None)
    if result.seeds is not None and result.seeds.per_seed:
        paired, seed = result.seeds.per_seed[0].paired, result.seeds.per_seed[0].seed
    candidates = [result.trajectories[(seed, s)] for s in paired.scene_ids
                  if (seed, s) in result.trajectories]

    def key(panel: dict[str, Any]) -> tuple[int, int, str]:
        outcomes = {r["outcome"] for r in panel["runs"].values()}
        return (-len(outcomes), stratum_sort_key(panel["stratum"])[0] * -1, panel["scene_id"])

    chosen = sorted(candidates, key=key)[:TRAJECTORY_SCENES]
    return sorted(chosen, key=lambda p: (stratum_sort_key(p["stratum"]), p["scene_id"]))


def _forecast_rows(result: ReplayEvalResult) -> list[list[Any]]:
    rows: list[list[Any]] = []
    if result.forecasts is None:
        return rows
    for name in result.forecasts.forecasters:
        for group, m in sorted(result.forecasts.metrics.get(name, {}).items()):
            rows.append([name, result.forecasts.privileged.get(name, False), group,
                         *[m.get(k, float("nan")) for k in FORECAST_COLUMNS]])
    return rows


FORECAST_COLUMNS = ("n", "mae_all_m", "mae_first3_m", "mae_center_min_m",
                    "overestimation_rate_1p2", "trigger_sensitivity", "trigger_specificity",
                    "trigger_positive_rate", "risk_auroc", "risk_threshold", "risk_sensitivity",
                    "risk_specificity", "encounter_rate")
PLANNER_COLUMNS = ("events", "detected", "mean_lead_s", "median_lead_s", "false_alarms",
                   "false_alarms_per_min", "replayed_s", "ticks", "flag_rate", "braking_rate",
                   "heading_switch_rate", "mean_command_vx_mps", "logged_heading_agreement")


def metrics_json(result: ReplayEvalResult, figures: dict[str, Any]) -> dict[str, Any]:
    """Every number of the result as one JSON document."""
    cfg = result.config
    doc: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION, "frtools_version": __version__,
        "config": {"inputs": [str(p) for p in cfg.inputs],
                   "model": None if cfg.model is None else str(cfg.model),
                   "forecasters": list(result.forecasters), "reference": cfg.reference,
                   "bootstrap": cfg.bootstrap, "seed": cfg.seed},
        "logs": len(result.logs), "episodes": len(result.episodes),
        "skipped": [{"log": str(s.path), "reason": s.reason} for s in result.skipped],
        "notes": result.notes, "figures": figures,
    }
    if result.seeds is not None:
        doc["seeds"] = seed_json(result.seeds)
    if result.paired is not None:
        p = result.paired
        doc["closed_loop"] = {
            "paired_scenes": len(p.scene_ids), "scene_ids": list(p.scene_ids),
            "unpaired": p.unpaired, "reference": result.reference,
            "methods": {s.method: {"label": s.label, "privileged": s.privileged,
                                   "means": s.means,
                                   "counts": {k: list(v) for k, v in s.counts.items()},
                                   "flag_counts": {f: {k: list(v) for k, v in by.items()}
                                                   for f, by in s.flags.items()}}
                        for s in result.summaries},
            "differences": [difference_json(d) for d in result.diffs],
            "stuck_rule": {"window_s": STUCK_WINDOW_S, "min_progress_m": STUCK_PROGRESS_M},
            "behaviour_baseline": BASELINE_FORECASTER,
        }
    if result.collisions:
        doc["collisions"] = {
            "rule": _COLLISION_RULE, "lookback_s": collision_causes.LOOKBACK_S,
            "escape_horizon_s": collision_causes.ESCAPE_HORIZON_S,
            "in_view_window_s": collision_causes.IN_VIEW_WINDOW_S,
            "early_s": collision_causes.EARLY_S,
            "by_method": [dataclasses.asdict(c)
                          for c in collision_causes.summarise(result.collisions)]}
    if result.forecasts is not None:
        doc["forecast_replay"] = {"anchors": result.forecasts.anchors,
                                  "logs": result.forecasts.logs,
                                  "forecaster_ticks": result.forecasts.ticks,
                                  "privileged": result.forecasts.privileged,
                                  "metrics": result.forecasts.metrics}
    if result.planner is not None:
        doc["planner_replay"] = {"rule": "forward-heading predicted proximity vs the proximity "
                                 "rule on the logged geometry",
                                 "privileged": result.planner.privileged,
                                 "forecasters": result.planner.summary()}
    cleaned: dict[str, Any] = _clean(doc)
    return cleaned


def _csvs(result: ReplayEvalResult, out: Path) -> None:
    drop = () if result.seeds is not None else ("seed",)  # one seed: the columns as before
    rows_ep = [{k: v for k, v in e.row().items() if k not in drop} for e in result.episodes]
    _write_csv(out / "episodes.csv", list(rows_ep[0]) if rows_ep else ["method"],
               [list(r.values()) for r in rows_ep])
    if result.seeds is not None:
        write_seed_csvs(result.seeds, out, pooled=result.summaries, diffs=result.diffs,
                        write_csv=_write_csv)
    rows = [[s.method, s.label, s.privileged, stratum, s.counts.get(stratum, (0, 0))[1],
             *[s.means[stratum][m] for m in METRICS]]
            for s in result.summaries for stratum in s.means]
    _write_csv(out / "methods.csv", ["method", "label", "privileged", "stratum", "scenes",
                                     *METRICS], rows)
    rows = []
    for d in result.diffs:
        groups = {ALL: d.result.overall, **d.result.strata}
        for group, iv in groups.items():
            for i, m in enumerate(METRICS):
                rows.append([d.method, d.reference, group, iv.n, m, float(iv.estimate[i]),
                             float(iv.lo[i]), float(iv.hi[i])])
    _write_csv(out / "differences.csv", ["method", "reference", "stratum", "scenes", "metric",
                                         "estimate", "lo", "hi"], rows)
    _write_csv(out / "forecast_replay.csv", ["forecaster", "privileged", "group",
                                             *FORECAST_COLUMNS], _forecast_rows(result))
    rows = []
    if result.planner is not None:
        for name, by_group in result.planner.summary().items():
            for group, row in sorted(by_group.items()):
                rows.append([name, result.planner.privileged.get(name, False), group,
                             *[row.get(k, float("nan")) for k in PLANNER_COLUMNS]])
    _write_csv(out / "planner_replay.csv", ["forecaster", "privileged", "group",
                                            *PLANNER_COLUMNS], rows)
    _write_csv(out / "collisions.csv", list(collision_causes.COLUMNS),
               [list(c.row().values()) for c in result.collisions])


def report_markdown(result: ReplayEvalResult, figures: dict[str, Any]) -> str:
    """report.md: the tables and figures together."""
    cfg = result.config
    lines = ["# replay-eval report", "",
             f"Inputs: {', '.join(str(p) for p in cfg.inputs)}; {len(result.logs)} logs, "
             f"{len(result.episodes)} finished episodes. Bootstrap: {cfg.bootstrap} draws, "
             f"seed {cfg.seed}, within-stratum paired over scenes, 95% marginal intervals.", ""]
    lines += [f"- {n}" for n in result.notes]
    if result.summaries and result.paired is not None:
        p = result.paired
        n_rows = f"{len(p.scene_ids)} paired scenes"
        if result.seeds is not None:
            seeds = result.seeds
            n_rows = (f"{len(p.scene_ids)} paired episodes: {len(set(seeds.clusters.tolist()))} "
                    f"scenes under simulator seeds {', '.join(map(seed_label, seeds.seeds))}, "
                    "pooled; per seed in 'Across simulator seeds' below")
        lines += ["", f"## Closed loop: shared-planner comparison (Table I layout, n = "
                  f"{n_rows})", "",
                  "S/C: completion/collision (%); d: mean minimum clearance (m, footprint "
                  "subtracted); vx: body-forward speed after 2 s (whole episode if shorter). "
                  "Bold: best among non-privileged methods, ties included.", "",
                  table1_markdown(result.summaries), "",
                  *([PRIVILEGED_NOTE, ""] if any(s.privileged for s in result.summaries)
                    else []),
                  "### All outcome columns", "",
                  table1_markdown(result.summaries, columns=OUTCOME_METRICS), "",
                  "T/F: timeout/fall (%); stuck: the best distance to the goal so far "
                  f"improved by less than {STUCK_PROGRESS_M:g} m within some "
                  f"{STUCK_WINDOW_S:g} s window (flagged whatever the episode's end, so an "
                  "episode stuck and then timed out counts as both); path speed: distance "
                  "over duration, failures included. Flags may overlap.", "",
                  "### Outcome counts per stratum", "",
                  outcome_counts_markdown(result.summaries), "",
                  "### Decision behaviour (logged /frtools/planner, means per episode)", "",
                  behaviour_markdown(result.summaries), "",
                  "Heading switches: decisions whose chosen heading differs from the previous "
                  "one; toggles: changes of the logged braking and risk-profile states "
                  "(n/a where the log does not carry the state); braking share: share of "
                  "decisions that braked.", "",
                  *_collisions_markdown(result),
                  "### Table II layout", "", table2_markdown(result.summaries), "",
                  "S_HD: completion in the high-dynamic stratum.", "",
                  "### Completion per stratum (Figure 5(b))", "", counts_markdown(result.summaries),
                  ""]
        if "fig5b_stratum_completion.png" in figures:
            lines += ["![completion per stratum](fig5b_stratum_completion.png)", ""]
        if result.reference is not None:
            lines += [f"### Differences to {p.labels[result.reference]} (method - reference; "
                      "rates in percentage points)", "",
                      differences_markdown(result.diffs, p.labels), "",
                      "Per stratum:", "", stratum_differences_markdown(result.diffs, p.labels),
                      "", "Every interval is also in differences.csv and metrics.json.", ""]
        if "fig5a_completion_speed.png" in figures:
            frontier = (", ".join(figures["fig5a_completion_speed.png"]["frontier"])
                        or "none (no method has both a known completion and a speed)")
            lines += ["### Completion against mean path speed (Figure 5(a))", "",
                      "Dashed: observed Pareto frontier (both axes maximised; privileged methods "
                      f"excluded): {frontier}.",
                      "", "![completion vs path speed](fig5a_completion_speed.png)", ""]
        unpaired = {m: s for m, s in p.unpaired.items() if s}
        if unpaired:
            lines += ["### Unpaired scenes (left out of every paired number)", ""]
            lines += [f"- {p.labels[m]}: {', '.join(s)}" for m, s in unpaired.items()]
            lines.append("")
        if result.seeds is not None:
            lines += ["", *seed_markdown(result.seeds, pooled=result.summaries,
                                         diffs=result.diffs, labels=p.labels)]
        if "fig4_trajectories.png" in figures:
            fig4_seed = ("" if result.seeds is None or not result.seeds.per_seed else
                         f" Simulator seed {seed_label(result.seeds.per_seed[0].seed)}.")
            lines += ["### Trajectories (Figure 4)", "",
                      "Executed root trajectories of every method over the obstacle paths "
                      "(fading early to late); end markers: o completed, X collided, "
                      f"v fell, s timeout.{fig4_seed}", "",
                      "![trajectories](fig4_trajectories.png)", ""]
    if result.forecasts is not None:
        fr = result.forecasts
        keys = list(METRIC_TITLES)
        rows = [[_forecaster_label(n, fr.privileged.get(n, False))]
                + [_fmt(fr.metrics[n]["all"].get(k, float("nan"))) for k in keys]
                for n in fr.forecasters if "all" in fr.metrics.get(n, {})]
        lines += ["## Open-loop forecast replay", "",
                  f"{fr.anchors} anchors from {fr.logs} logs; labels are the later logged "
                  "geometry (simulation) or the later observed ranges (robot logs). Rates in "
                  "[0, 1]; risk at each forecaster's own threshold. Here the oracle casts the "
                  "future obstacle positions from the later logged poses, the labels' own "
                  "definition, so its error checks the labelling chain (near zero); in closed "
                  "loop and in the planner replay below it casts from the current pose.", "",
                  markdown_table(["Forecaster"] + [METRIC_TITLES[k] for k in keys], rows), "",
                  "Per stratum and label source: forecast_replay.csv.", ""]
    if result.planner is not None:
        summary = result.planner.summary()
        rows = [[_forecaster_label(n, result.planner.privileged.get(n, False)),
                 f"{int(g['all']['detected'])}/{int(g['all']['events'])}",
                 _fmt(g["all"]["mean_lead_s"], 2), _fmt(g["all"]["median_lead_s"], 2),
                 _fmt(g["all"]["false_alarms_per_min"], 2), _fmt(g["all"]["flag_rate"], 3),
                 _fmt(g["all"]["braking_rate"], 3), _fmt(g["all"]["heading_switch_rate"], 3),
                 _fmt(g["all"]["logged_heading_agreement"], 3)] for n, g in summary.items()]
        lines += ["## Planner replay", "",
                  "The planner decides at every logged tick under each forecaster. Lead time: "
                  "how early predicted proximity on the forward heading precedes the logged "
                  "geometry meeting the proximity rule (look-back 1 s). Each tick starts from "
                  "the logged previous command and heading; 'switch rate' is the share of ticks "
                  "whose replayed heading differs from that previous heading (the same states "
                  "for every forecaster: a paired view of the closed-loop heading switches "
                  "above); 'agreement' is the share of ticks where the replay under the log's "
                  "own forecaster reproduces the logged heading.", "",
                  markdown_table(["Forecaster", "detected/events", "mean lead (s)",
                                  "median lead (s)", "false alarms/min", "flag rate",
                                  "braking rate", "switch rate", "agreement"], rows), ""]
    lines += _figure3_markdown(figures)
    heat = [k for k in figures if k.startswith("fig3a_heatmap")]
    if heat:
        lines += ["## Forecast heatmaps (Figure 3(a))", "",
                  "Current persistence, each forecast and the later logged geometry on shared "
                  "bearing-time axes, at the ticks where the center range closes the most.", ""]
        for k in heat:
            cm = figures[k]["center_min_m"]
            lines += [f"- {Path(figures[k]['log']).name} at t = {figures[k]['t_s']:.2f} s: "
                      "center minimum " + ", ".join(f"{n} {v:.2f} m" for n, v in cm.items()),
                      "", f"![heatmap]({k})", ""]
    if result.skipped:
        lines += ["## Logs left out", ""] + [f"- {s.reason}" for s in result.skipped] + [""]
    lines += ["Every number above is in metrics.json and the CSV files next to this report "
              f"({', '.join(COLUMN_TITLES)} per episode in episodes.csv).", ""]
    return "\n".join(lines)


_COLLISION_RULE = (
    "the obstacle hit: the first logged obstacle contact's, else the nearest surface at the "
    "first contact; in view: some ray of the 90-ray field, cast from the pose through the true "
    "geometry, meets it first; escape: a constant command within the robot's limits (each "
    f"heading at {min(collision_causes.ESCAPE_FRACTIONS):g}-"
    f"{max(collision_causes.ESCAPE_FRACTIONS):g} of the forward limit, standing, backing, "
    "sliding) that, rolled out from the robot's velocity under the planner's rate limits for "
    f"the escape horizon, keeps the root {collision_causes.FOOTPRINT_M:g} m from the obstacle "
    "hit and no nearer to the others than that or than it was")


def _collisions_markdown(result: ReplayEvalResult) -> list[str]:
    """The 'Collisions taken apart' table (nothing without a collision of a simulation log)."""
    if not result.collisions:
        return []
    early = collision_causes.EARLY_S
    order = {m.method: i for i, m in enumerate(result.summaries)}
    by_method = sorted(collision_causes.summarise(result.collisions),
                       key=lambda c: (order.get(c.method, len(order)), c.method))
    rows = [[s.label, str(s.collisions), str(s.in_view), str(s.escape_early), str(s.planner),
             str(s.no_escape), _fmt(s.median_lead_s, 2)] for s in by_method]
    return ["### Collisions taken apart (privileged: the scene geometry)", "",
            markdown_table(["Method", "collisions", "obstacle in view",
                            f"escape >= {early:g} s before", "both", "no escape",
                            "median escape lead (s)"], rows), "",
            f"In view: on at least half of the ticks of the last "
            f"{collision_causes.IN_VIEW_WINDOW_S:g} s before contact, some ray of the field met "
            "the obstacle hit before anything else. Escape: some constant command (a heading at "
            "up to the forward limit, standing, backing or sliding), rolled out for "
            f"{collision_causes.ESCAPE_HORIZON_S:g} s from the robot's velocity under the "
            "planner's rate limits, kept the root "
            f"{collision_causes.FOOTPRINT_M:g} m from the obstacle hit (and no nearer to the "
            "others than that or than it was); 'no escape': none "
            f"on any tick of the last {collision_causes.LOOKBACK_S:g} s. Both: seen, with a way "
            "out at least a forecast horizon before contact, so the planner's to avoid. One row "
            "per collision in collisions.csv; escape lead: how long before contact the last "
            "tick with an escape was.", ""]


FIGURE3_RULE = ("The rollout: among the planner logs of the reference method in the "
                "high-dynamic stratum, the one whose most closing tick closes the center range "
                "the most (current center range minus the later geometry's minimum over the "
                "center bearings and the 0.5 s horizon); that tick is the figure's tick. Without "
                "one: the reference method in any stratum, then any non-privileged planner "
                "method, high-dynamic first; ties: the lower seed, then the log path. "
                "`--tick LOG@T` picks the rollout and tick by hand.")


def _figure3_markdown(figures: dict[str, Any]) -> list[str]:
    """The Figure 3 section: the rollout, the rule and the numbers at the tick."""
    if "fig3b_heading_bank.png" not in figures:
        return []
    f = figures["fig3b_heading_bank.png"]
    rule = "Chosen by hand with --tick." if f["by_hand"] else FIGURE3_RULE
    method = DISPLAY_NAMES.get(f["method"].rsplit("-", 1)[-1], f["method"])
    return ["## Forecast to control: one rollout (Figure 3)", "",
            f"{Path(f['log']).name}: {method}, scene {f['scene_id']} ({f['stratum']}), "
            f"simulator seed {seed_label(f['seed'])}, at t = {f['t_s']:.2f} s. {rule}", "",
            f"(a) Current persistence, every replayed forecast and the later geometry on shared "
            f"bearing-time axes at the tick: the center range is {f['center_now_m']:.2f} m; its "
            f"+0.50 s forecast and the later geometry are {_fmt(f['center_forecast_m'], 2)} m "
            f"and {f['center_later_m']:.2f} m.", "", "![Figure 3(a)](fig3a_rollout.png)", "",
            f"(b) The logged heading bank (colour: each heading's safe-speed bound; crosses: "
            f"early proximity; line: the chosen heading): at the tick {f['flagged_headings']} "
            f"of {f['headings']} headings flag proximity and the planner selects "
            f"{f['chosen_deg']:+.0f} deg at {f['speed_mps']:.2f} m/s.", "",
            "![Figure 3(b)](fig3b_heading_bank.png)", "",
            "(c) Synchronised center-range traces (now, the log forecaster's +0.5 s forecast and "
            "the later geometry at +0.5 s, each at the time the forecast is made) and the issued "
            "body commands (after the component and rate limits) with the measured forward "
            "speed; shaded: the tick's 0.5 s horizon. The later geometry is evaluation-only, "
            "cast from the executed later poses.", "", "![Figure 3(c)](fig3c_encounter.png)", ""]


def write_report(result: ReplayEvalResult, out: Path) -> None:
    """Write figures, CSVs, metrics.json and report.md into the folder `out`."""
    out.mkdir(parents=True, exist_ok=True)
    figures = _figures(result, out) if result.config.figures else {}
    _csvs(result, out)
    doc = metrics_json(result, figures)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    (out / "report.md").write_text(report_markdown(result, figures))
