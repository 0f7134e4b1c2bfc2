"""`frtools replay-eval`: every figure of the paper's section 6 from a set of logs.

One pass over the logs: each is read once, its closed-loop outcome computed and its anchors
replayed through every forecaster (open-loop forecast metrics) and through the planner (lead
times). Then the methods are paired by scene, the bootstrap runs, and the report folder is
written to a temporary name and renamed into place, so a failed run never leaves half a report.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from functools import cache
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from frtools import constants as C
from frtools.errors import EvalError, LogError, SceneError
from frtools.evaluate import diagnostic
from frtools.evaluate.anchors import REPLAY_TOPICS, anchors_from_contents
from frtools.evaluate.collisions import CollisionCause, collision_cause
from frtools.evaluate.episodes import (
    CLOSED_LOOP_TOPICS,
    Episode,
    Skipped,
    episode_from_contents,
    episode_t0_ns,
)
from frtools.evaluate.forecast_replay import (
    Anchors,
    ForecastAccumulator,
    run_forecaster,
    run_forecaster_pair,
)
from frtools.evaluate.outcomes import EpisodeMetrics, PairedSet, episode_metrics, pair_methods
from frtools.evaluate.planner_replay import PlannerReplay
from frtools.evaluate.result import HeatmapTick, ReplayEvalConfig, ReplayEvalResult
from frtools.evaluate.seeds import SeedStudy, pool, seeds_of, study
from frtools.evaluate.tables import (
    Difference,
    MethodSummary,
    default_reference,
    differences,
    resolve_reference,
)
from frtools.evaluate.tables import summarise as summarise_methods
from frtools.logs import read_log
from frtools.logs.contract import check_log
from frtools.logs.files import find_logs
from frtools.logs.reader import LogContents
from frtools.paths import staged_folder
from frtools.planner.config import default_config
from frtools.planner.forecasters import (
    Forecaster,
    FutureRayForecaster,
    KalmanForecaster,
    as_planned,
    make_forecaster,
)

HEATMAP_TICKS = 3
"""Ticks shown as Figure 3(a) heatmaps: those where the geometry closes in the most."""
TRAJ_STRIDE = 5
"""Odometry samples kept for trajectory plots (every 5th, 10 Hz)."""


def make_forecasters(names: Sequence[str], model: Path | None) -> tuple[list[Forecaster],
                                                                          list[str]]:
    """The PLANNER's forecasters by name; futureray without a model is dropped with a note."""
    notes: list[str] = []
    out: list[Forecaster] = []
    for name in names:
        if name == "futureray" and model is None:
            notes.append("futureray left out of the replays: no --model given")
            continue
        out.append(make_forecaster(name, model_path=model))
    return out, notes


def _score_ticks(anchors: Anchors) -> np.ndarray:
    """How much the center range closes over the horizon at each anchor (m)."""
    now = anchors.current[:, C.CENTER].min(axis=1)
    later = anchors.future[:, :, C.CENTER].min(axis=(1, 2))
    return np.asarray(now - later, dtype=np.float64)


class _Run:
    """The state of one pass over the logs."""

    def __init__(self, cfg: ReplayEvalConfig, forecasters: list[Forecaster]) -> None:
        self.cfg = cfg
        self.forecasters = forecasters
        self.reasons: dict[Path, list[str]] = {}
        self.episodes: list[EpisodeMetrics] = []
        self.acc = ForecastAccumulator()
        self.planner = PlannerReplay()
        self.candidates: list[HeatmapTick] = []
        """Figure 3(a) candidates in log order: each log's best tick, or its chosen ticks."""
        self.traj: dict[tuple[int | None, str], dict[str, Any]] = {}
        """Figure 4 panels by (seed, scene id)."""
        self.rollouts: dict[str, diagnostic.Rollout] = {}
        """Figure 3 candidates: the best log per method and stratum kind (diagnostic.keep_best)."""
        self.collisions: list[CollisionCause] = []
        """Every collision of a simulation log taken apart, in log order."""
        self.replay_s = 0.0
        self.read_s = 0.0
        self.other_planner: list[str] = []
        """Planner logs recorded with other planner values than the ones replay decides with."""
        self.unverified_planner: list[str] = []
        """Older planner logs (no values' hash) whose planner file's bytes differ from it."""

    @property
    def skipped(self) -> list[Skipped]:
        """One entry per log left out of some part, with every reason."""
        return [Skipped(path=p, reason="; ".join(r)) for p, r in self.reasons.items()]

    def log(self, path: Path) -> None:
        start = time.perf_counter()
        try:
            contents = read_log(path, topics_wanted=REPLAY_TOPICS, sort_messages=False)
            # Once for both parts (each is told so): a log that breaks the contract or has a
            # damaged chunk is left out of the closed-loop tables and the replays alike, with
            # one reason.
            check_log(contents, allow_damaged=False, needs=CLOSED_LOOP_TOPICS)
        except LogError as err:
            self.reasons.setdefault(path, []).append(str(err))
            return
        self.read_s += time.perf_counter() - start
        episode: Episode | None = None
        metrics: EpisodeMetrics | None = None
        try:
            episode = episode_from_contents(contents, checked=True)
            metrics = episode_metrics(episode)
            self.episodes.append(metrics)
            self._trajectory(episode.scene_id, episode, metrics)
            if metrics.collision == 1.0:
                # pipelines/planner.toml's rate limits shape the escapes
                cause = collision_cause(episode, config=default_config())
                if cause is not None:
                    self.collisions.append(cause)
        except (EvalError, LogError, SceneError) as err:
            self.reasons.setdefault(path, []).append(str(err))
        if not (self.cfg.forecast_replay and self.forecasters):
            return
        start = time.perf_counter()
        try:
            anchors = anchors_from_contents(contents, log_name=str(path), checked=True)
        except (LogError, ValueError) as err:
            self.reasons.setdefault(path, []).append(f"forecast replay: {err}")
            return
        match = "same" if anchors.logged is None else planner_match(anchors)
        if match != "same":
            (self.other_planner if match == "other" else self.unverified_planner).append(
                Path(anchors.log).name)
        if len(anchors):
            fields, scores = self._replay(anchors)
            if episode is not None and metrics is not None:
                self._rollout(contents, episode, metrics, anchors, fields, scores)
        self.replay_s += time.perf_counter() - start

    def _trajectory(self, scene_id: str, episode: Episode, m: EpisodeMetrics) -> None:
        panel = self.traj.setdefault((m.seed, scene_id), {
            "scene_id": scene_id, "scene_json": episode.scene_json, "stratum": m.stratum,
            "start": tuple(episode.odom[0, :2]) if len(episode.odom) else (0.0, 0.0),
            "goal": _goal_of(episode),
            "runs": {}})
        outcome = ("collided" if m.collision == 1.0 else "fell" if m.fall == 1.0 else
                   "completed" if m.completion == 1.0 else "timeout" if m.timeout == 1.0
                   else "stopped")
        xy = episode.odom[::TRAJ_STRIDE, :2]
        if len(episode.odom) and (len(xy) == 0 or not np.array_equal(xy[-1],
                                                                      episode.odom[-1, :2])):
            xy = np.concatenate([xy, episode.odom[-1:, :2]])
        panel["runs"].setdefault(m.method, {"xy": xy, "t_end": m.duration_s,
                                            "outcome": outcome, "clearance_m": m.clearance_m})

    def _chosen_ticks(self, anchors: Anchors) -> list[int]:
        """Anchor indices of the hand-chosen ticks that fall in this log."""
        name = Path(anchors.log).name
        out = []
        for want, t in self.cfg.ticks:
            if want in (name, name.removesuffix(".mcap"), anchors.scene_id):
                out.append(int(np.argmin(np.abs(anchors.t_s - t))))
        return out

    def _replay(self, anchors: Anchors) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Replay every forecaster at the anchors; returns their (B, K, J) fields by name and
        each anchor's Figure 3(a) score."""
        scores = _score_ticks(anchors)
        replayed: dict[str, np.ndarray] = {}
        chosen = self._chosen_ticks(anchors)
        best = int(np.argmax(scores))
        picks = chosen if self.cfg.ticks else [best]
        per_pick: list[dict[str, np.ndarray]] = [{} for _ in picks]
        for fc in self.forecasters:
            if getattr(fc, "privileged", False) and anchors.scene_json is None:
                continue
            planned = as_planned(fc)  # kalman, futureray: the current frame in the planner
            both = None  # kalman and futureray give both frames from one pass
            if planned is not fc and isinstance(fc, KalmanForecaster | FutureRayForecaster):
                (ranges, risk), both = run_forecaster_pair(fc, anchors)
            else:
                ranges, risk = run_forecaster(fc, anchors)
            replayed[fc.name] = ranges
            self.acc.add(fc, anchors, ranges, risk)
            if getattr(fc, "privileged", False):  # the planner saw the closed-loop oracle
                online, online_risk = run_forecaster(fc, anchors, online=True)
                self.planner.add(fc, anchors, online, online_risk, goal=anchors.goal)
            elif planned is not fc:
                p_ranges, p_risk = both or run_forecaster(planned, anchors)
                self.planner.add(fc, anchors, p_ranges, p_risk, goal=anchors.goal)
            else:
                self.planner.add(fc, anchors, ranges, risk, goal=anchors.goal)
            for fields, i in zip(per_pick, picks, strict=True):
                fields[fc.name] = ranges[i]
        for fields, i in zip(per_pick, picks, strict=True):
            self.candidates.append(HeatmapTick(
                score=float(scores[i]), log=anchors.log, t_s=float(anchors.t_s[i]),
                current=anchors.current[i], future=anchors.future[i], forecasts=fields))
        return replayed, scores

    def _rollout(self, contents: LogContents, episode: Episode, m: EpisodeMetrics,
                 anchors: Anchors, fields: dict[str, np.ndarray], scores: np.ndarray) -> None:
        """Offer this planner log to Figure 3 at its most closing tick (and at the first
        --tick, if that names it); the decisions are decoded only for a log that would win."""
        if episode.decisions is None or episode.forecaster is None:
            return
        picks = [(int(np.argmax(scores)), False)]
        if self.cfg.ticks:
            want, t = self.cfg.ticks[0]
            if want in (Path(anchors.log).name, Path(anchors.log).name.removesuffix(".mcap"),
                        anchors.scene_id):
                picks.append((int(np.argmin(np.abs(anchors.t_s - t))), True))
        bank = None
        for i, by_hand in picks:
            key = f"{m.method}|{m.stratum == diagnostic.HIGH_DYNAMIC}|{by_hand}"
            order = (-float(scores[i]), m.seed is not None, m.seed or 0, anchors.log)
            if key in self.rollouts and self.rollouts[key].order <= order:
                continue
            if bank is None:
                t0 = episode_t0_ns(contents, episode.outcome, episode.run_meta)
                bank = diagnostic.heading_bank(contents, t0_ns=t0)
                if bank is None:
                    return
            own = fields.get(episode.forecaster)
            diagnostic.keep_best(self.rollouts, diagnostic.Rollout(
                log=anchors.log, seed=m.seed, method=m.method, label=m.label,
                privileged=m.privileged, forecaster=episode.forecaster,
                scene_id=m.scene_id, stratum=m.stratum, score=float(scores[i]),
                tick=HeatmapTick(score=float(scores[i]), log=anchors.log,
                                 t_s=float(anchors.t_s[i]), current=anchors.current[i],
                                 future=anchors.future[i],
                                 forecasts={n: f[i] for n, f in fields.items()}),
                t_s=anchors.t_s, center_now=diagnostic.center(anchors.current),
                center_forecast=(diagnostic.center(own[:, -1]) if own is not None
                                 else np.full(len(anchors), np.nan)),
                center_later=diagnostic.center(anchors.future[:, -1]), bank=bank,
                odom_t_s=episode.t_s, odom_vx=episode.odom[:, 3], by_hand=by_hand))

    def merge(self, other: _Run) -> None:
        """Append the results of another run over later logs (results stay in log order)."""
        for path, reasons in other.reasons.items():
            self.reasons.setdefault(path, []).extend(reasons)
        self.episodes.extend(other.episodes)
        self.collisions.extend(other.collisions)
        self.acc.merge(other.acc)
        self.planner.merge(other.planner)
        self.candidates.extend(other.candidates)
        for key, panel in other.traj.items():
            mine = self.traj.setdefault(key, {**panel, "runs": {}})
            for method, run in panel["runs"].items():
                mine["runs"].setdefault(method, run)
        for rollout in other.rollouts.values():
            diagnostic.keep_best(self.rollouts, rollout)
        self.read_s += other.read_s
        self.replay_s += other.replay_s
        self.other_planner.extend(other.other_planner)
        self.unverified_planner.extend(other.unverified_planner)

    def heatmaps(self) -> list[HeatmapTick]:
        """The chosen ticks in log order, else the HEATMAP_TICKS best (earlier logs win ties),
        one per scene: a scene's other ticks, methods and simulator seeds (the same log name
        in another seed folder) would show the same encounter again."""
        if self.cfg.ticks:
            return list(self.candidates)
        order = sorted(range(len(self.candidates)),
                       key=lambda i: (-self.candidates[i].score, i))
        shown: dict[str, HeatmapTick] = {}
        for i in order:
            scene = Path(self.candidates[i].log).name.split("__")[0]
            shown.setdefault(scene, self.candidates[i])
            if len(shown) == HEATMAP_TICKS:
                break
        return list(shown.values())


# --- worker processes ----------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(cfg: ReplayEvalConfig) -> None:
    """Build the forecasters once per worker process."""
    forecasters, _ = (make_forecasters(cfg.forecasters, cfg.model) if cfg.forecast_replay
                      else ([], []))
    _WORKER["cfg"], _WORKER["forecasters"] = cfg, forecasters


def _one_log(path: Path) -> _Run:
    """Everything replay-eval computes from one log, in a worker (forecasters not sent back)."""
    run = _Run(_WORKER["cfg"], _WORKER["forecasters"])
    run.log(path)
    run.forecasters = []
    return run


def _run_logs(cfg: ReplayEvalConfig, forecasters: list[Forecaster], logs: list[Path]) -> _Run:
    """One pass over the logs, in this process or in `cfg.workers` processes (same result)."""
    run = _Run(cfg, forecasters)
    workers = min(cfg.workers, len(logs))
    if workers <= 1:
        for path in logs:
            run.log(path)
        return run
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                             initializer=_init_worker, initargs=(cfg,)) as pool:
        for part in pool.map(_one_log, logs):
            run.merge(part)
    return run


def _goal_of(episode: Episode) -> tuple[float, float]:
    goal = episode.goal
    return (float("nan"), float("nan")) if goal is None else goal


def _input_logs(inputs: Sequence[Path]) -> list[Path]:
    """Every log under the inputs, a `.partial` too (an unfinished run: reported, replayed
    open-loop only); EvalError naming the input for a path that does not exist, or if none
    holds a log."""
    found = find_logs(inputs, keep_superseded=True)
    if found.missing:
        raise EvalError(f"{found.missing[0]}: no such file or folder")
    if not found.logs:
        names = ", ".join(str(p) for p in inputs) or "(no input)"
        raise EvalError(f"{names}: no logs (*.mcap) found; record some with `frtools record`")
    return found.logs


@cache
def _shipped_planner_sha256() -> tuple[str, str]:
    """sha256 of pipelines/planner.toml, the planner file planner replay decides with, and of
    its values (frtools.planner.config.values_sha256)."""
    from frtools.planner.config import DEFAULT_PATH, values_sha256

    return hashlib.sha256(DEFAULT_PATH.read_bytes()).hexdigest(), values_sha256(DEFAULT_PATH)


def planner_match(anchors: Anchors) -> str:
    """How a log's planner values compare with pipelines/planner.toml's: "same", "other" (its
    planner_values_sha256 differs), or "unknown" (an older log without that key, whose planner
    file's bytes differ: perhaps in its comments only). Logs of other controllers: "same"."""
    shipped_file, shipped_values = _shipped_planner_sha256()
    if anchors.planner_values_sha256 is not None:
        return "same" if anchors.planner_values_sha256 == shipped_values else "other"
    return ("same" if anchors.planner_config_sha256 in (None, shipped_file) else "unknown")


def run_replay_eval(cfg: ReplayEvalConfig) -> ReplayEvalResult:
    """Compute every table and figure from the logs and write the report folder `cfg.out`."""
    t_start = time.perf_counter()
    logs = _input_logs(cfg.inputs)
    forecasters, notes = (make_forecasters(cfg.forecasters, cfg.model)
                          if cfg.forecast_replay else ([], []))
    run = _run_logs(cfg, forecasters, logs)
    if not run.episodes and run.acc.ticks == 0:
        reasons = "; ".join(s.reason for s in run.skipped[:3])
        raise EvalError(f"none of the {len(logs)} logs could be evaluated ({reasons})")
    paired: PairedSet | None = None
    summaries: list[MethodSummary] = []
    diffs: list[Difference] = []
    reference = None
    # Logs of several simulator seeds: the tables are pooled over (scene, seed) rows, with the
    # bootstrap resampling scenes, and every seed also gets its own tables (seeds.study).
    several_seeds = len(seeds_of(run.episodes)) > 1
    clusters: np.ndarray | None = None
    seed_study: SeedStudy | None = None
    if run.episodes:
        try:
            if several_seeds:
                paired, clusters = pool(run.episodes)
            else:
                paired = pair_methods(run.episodes)
        except EvalError as err:
            if not run.acc.ticks:
                raise
            notes.append(f"{err}: closed-loop tables left out")
    if paired is not None:
        summaries = summarise_methods(paired)
        if cfg.reference is None:
            reference = default_reference(summaries)
        elif cfg.reference:
            reference = resolve_reference(paired, cfg.reference)
        if reference is not None:
            diffs = differences(paired, reference=reference, draws=cfg.bootstrap, seed=cfg.seed,
                                clusters=clusters)
        if several_seeds and clusters is not None:
            seed_study = study(run.episodes, pooled=paired, clusters=clusters,
                               pooled_summaries=summaries, pooled_diffs=diffs,
                               reference=reference, draws=cfg.bootstrap, seed=cfg.seed)
            notes.extend(seed_study.notes)
    elif not run.episodes:
        notes.append("no finished episode (no frtools.outcome): closed-loop tables left out")
    if run.other_planner:
        notes.append(f"{len(run.other_planner)} planner logs (e.g. {run.other_planner[0]}) were "
                     "recorded with other planner values than pipelines/planner.toml's (their "
                     "planner_values_sha256); the planner replay decides with "
                     "pipelines/planner.toml, so it need not reproduce their logged headings")
    if run.unverified_planner:
        notes.append(f"{len(run.unverified_planner)} planner logs (e.g. "
                     f"{run.unverified_planner[0]}) predate planner_values_sha256 and were "
                     "recorded with a planner file whose bytes differ from "
                     "pipelines/planner.toml's (perhaps in its comments only); where its values "
                     "differ, the planner replay need not reproduce their logged headings")
    heatmaps = run.heatmaps()
    if cfg.ticks and not heatmaps and run.acc.ticks:
        notes.append("no --tick matched a replayed log: "
                     + ", ".join(f"{n}@{t:g}" for n, t in cfg.ticks))
    names = [f.name for f in forecasters]
    forecasts = run.acc.result(names) if run.acc.ticks else None
    result = ReplayEvalResult(
        config=cfg, logs=logs,
        skipped=run.skipped + (paired.duplicates if paired else []), episodes=run.episodes,
        paired=paired, summaries=summaries, reference=reference, diffs=diffs,
        forecasts=forecasts, planner=run.planner if run.acc.ticks else None,
        heatmaps=heatmaps,
        trajectories=run.traj, forecasters=tuple(names), notes=notes, seeds=seed_study,
        rollout=diagnostic.choose(list(run.rollouts.values()), reference=reference),
        collisions=run.collisions)
    result.timings_s = {"read_s": run.read_s, "replay_s": run.replay_s,
                        "compute_s": time.perf_counter() - t_start}
    from frtools.evaluate.report import write_report

    with staged_folder(cfg.out) as tmp:  # renamed into place only once complete
        write_report(result, tmp)
    result.timings_s["total_s"] = time.perf_counter() - t_start
    return result
