"""Open-loop forecast replay: every forecaster over each log's recorded histories, scored against
the later logged geometry (paper section 4 validation metrics; docs/format.md, section 8).

Anchors are the 20 Hz ticks of `/frtools/ranges` that have a full history (t-0.20 ... t) and a
full horizon (t+0.05 ... t+0.50). The label is the 90-ray field at each later tick: the geometry
topic in a simulation log, the later observed ranges in a robot log (`label_source`). Context
features come from odometry through frtools.features, as online.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from frtools import constants as C
from frtools.core.control import Privileged
from frtools.core.scene import Scene
from frtools.errors import EvalError
from frtools.planner.forecasters import Forecaster, FutureRayForecaster, KalmanForecaster
from frtools.train.metrics import anchor_stats, metrics_from_stats, pool_stats

DEFAULT_RISK_THRESHOLD = 0.5
"""Risk threshold of a forecaster that does not carry its own (analytic baselines)."""


@dataclass(frozen=True)
class LoggedDecisions:
    """The recorded planner decision at each anchor tick and at the tick before it."""

    chosen: NDArray[np.int64]
    """(B,) heading index chosen at the anchor tick; -1 where none was logged."""
    prev_chosen: NDArray[np.int64]
    """(B,) heading chosen at the previous tick; -1 where none."""
    prev_command: NDArray[np.float64]
    """(B, 3) vx, vy, wz issued at the previous tick (NaN where none)."""


@dataclass(frozen=True)
class Anchors:
    """The replayable ticks of one log."""

    log: str
    scene_id: str
    stratum: str
    label_source: str
    """'geometry' (ranges_gt) or 'observed' (later /frtools/ranges)."""
    t_ns: NDArray[np.int64]
    """(B,) log time of each anchor."""
    t_s: NDArray[np.float64]
    """(B,) episode time of each anchor, seconds."""
    history: NDArray[np.float32]
    """(B, HISTORY, J) observed fields, oldest first, metres."""
    context: NDArray[np.float32]
    """(B, 6) a_t."""
    future: NDArray[np.float32]
    """(B, K, J) labels, step 1 first, metres."""
    history_poses: NDArray[np.float64]
    """(B, HISTORY, 3) odometry x, y, yaw at the history frames, oldest first (last = anchor)."""
    future_poses: NDArray[np.float64] | None
    """(B, K, 3) odometry x, y, yaw at t + k DT, the poses the labels are measured from (for the
    privileged oracle's replay); None where the log ends too early to know them."""
    geometry_now: NDArray[np.float32]
    """(B, J) the label source's field at the anchor tick itself (what 'actually' is there)."""
    goal: tuple[float, float] | None
    """Planar goal (run metadata or scene), None if the log has none."""
    scene_json: str | None
    log_forecaster: str | None = None
    """The forecaster the log was recorded with (frtools.run), None for other controllers."""
    command_limits: tuple[float, float, float] | None = None
    """The (vx, vy, wz) limits a planner run planned within (frtools.run), None for others."""
    min_walk_mps: float = 0.0
    """The robot's smallest walking speed the planner planned above (frtools.run), m/s."""
    planner_config_sha256: str | None = None
    """sha256 of the planner file a planner run used (frtools.run), None for other runs."""
    planner_values_sha256: str | None = None
    """sha256 of that file's values (frtools.planner.config.values_sha256), None for other runs
    and for logs recorded before it was logged."""
    logged: LoggedDecisions | None = None
    """The planner decisions the log recorded on /frtools/planner, matched to the anchors."""

    @property
    def pose(self) -> NDArray[np.float64]:
        """(B, 3) x, y, yaw of each anchor."""
        return self.history_poses[:, -1]

    @property
    def current(self) -> NDArray[np.float32]:
        """(B, J) the observed field at each anchor."""
        return self.history[:, -1]

    def __len__(self) -> int:
        return len(self.t_ns)


METRIC_TITLES = {
    "mae_all_m": "MAE all (m)", "mae_first3_m": "MAE k<=3 (m)",
    "mae_center_min_m": "MAE center min (m)", "overestimation_rate_1p2": "over. <1.2 m",
    "trigger_sensitivity": "trig. sens.", "trigger_specificity": "trig. spec.",
    "risk_auroc": "risk AUROC", "risk_sensitivity": "risk sens.",
    "risk_specificity": "risk spec.",
}


# --- replay ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ForecastReplay:
    """Forecast metrics per forecaster, over all anchors and per stratum and label source."""

    forecasters: tuple[str, ...]
    privileged: dict[str, bool]
    metrics: dict[str, dict[str, dict[str, float]]]
    """forecaster -> group ('all', a stratum, 'source:<label_source>') -> metric -> value."""
    anchors: int
    logs: int
    ticks: int
    """Forecaster evaluations made (anchors x forecasters)."""


def risk_threshold_of(forecaster: Any) -> float:
    """The forecaster's own risk threshold (the model's validation choice), else 0.5."""
    value = getattr(forecaster, "risk_threshold", None)
    return DEFAULT_RISK_THRESHOLD if value is None else float(value)


def privileged_inputs(anchors: Anchors, *, online: bool = False) -> list[Any]:
    """Privileged(scene, t_s) per anchor, for the oracle (simulation logs only); with the later
    logged poses unless `online` (what the oracle knew in closed loop: the current pose)."""
    if anchors.scene_json is None:
        raise EvalError(f"{anchors.log}: the oracle needs the scene attachment (a simulation "
                        "log); robot logs have none")
    scene = Scene.from_json(anchors.scene_json)
    future = None if online else anchors.future_poses
    return [Privileged(scene=scene, t_s=float(t),
                       future_poses=None if future is None else future[i])
            for i, t in enumerate(anchors.t_s)]


FORECAST_BATCH = 16
"""Anchors per forecaster call: large enough to vectorise, small enough that the Kalman
rollout's (batch, K, J, segments) temporaries stay in cache instead of paging."""


def run_forecaster(forecaster: Forecaster, anchors: Anchors, *, batch: int = FORECAST_BATCH,
                   online: bool = False) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(ranges (B, K, J), risk (B,)) of one forecaster over one log's anchors, in batches.

    online: give a privileged forecaster only what it had in closed loop (the planner replay);
    by default it also knows the later logged poses (the open-loop forecast figures)."""
    priv = privileged_inputs(anchors, online=online) \
        if getattr(forecaster, "privileged", False) else None
    n = len(anchors)
    ranges = np.empty((n, C.K, C.J), dtype=np.float32)
    risk = np.empty(n, dtype=np.float32)
    for start in range(0, n, batch):
        part = slice(start, min(start + batch, n))
        r, k = forecaster.forecast(anchors.history[part], anchors.context[part],
                                   anchors.current[part],
                                   privileged=None if priv is None else priv[part],
                                   poses=anchors.history_poses[part])
        ranges[part] = _checked(forecaster, anchors, part, r)
        risk[part] = np.asarray(k, dtype=np.float32).reshape(-1)
    return ranges, risk


def run_forecaster_pair(forecaster: KalmanForecaster | FutureRayForecaster, anchors: Anchors,
                        *, batch: int = FORECAST_BATCH
                        ) -> tuple[tuple[NDArray[np.float32], NDArray[np.float32]],
                                   tuple[NDArray[np.float32], NDArray[np.float32]]]:
    """run_forecaster of a kalman or futureray forecaster in the labels' frame and of
    as_planned(it), from one pass (its forecast_pair): ((ranges, risk) later, (ranges, risk)
    current). The same fields as the two runs give, at about half the cost."""
    n = len(anchors)
    out = [np.empty((n, C.K, C.J), dtype=np.float32), np.empty(n, dtype=np.float32),
           np.empty((n, C.K, C.J), dtype=np.float32), np.empty(n, dtype=np.float32)]
    for start in range(0, n, batch):
        part = slice(start, min(start + batch, n))
        pair = forecaster.forecast_pair(anchors.history[part], anchors.context[part],
                                        anchors.current[part], poses=anchors.history_poses[part])
        out[0][part] = _checked(forecaster, anchors, part, pair.later)
        out[1][part] = np.asarray(pair.later_risk, dtype=np.float32).reshape(-1)
        out[2][part] = _checked(forecaster, anchors, part, pair.current)
        out[3][part] = np.asarray(pair.current_risk, dtype=np.float32).reshape(-1)
    return (out[0], out[1]), (out[2], out[3])


def _checked(forecaster: Any, anchors: Anchors, part: slice,
             ranges: ArrayLike) -> NDArray[np.float32]:
    r = np.asarray(ranges, dtype=np.float32)
    if r.shape != (part.stop - part.start, C.K, C.J):
        raise EvalError(f"forecaster {forecaster.name}: returned ranges of shape {r.shape} "
                        f"for {part.stop - part.start} anchors of {anchors.log}, expected "
                        f"({part.stop - part.start}, {C.K}, {C.J})")
    return r


class ForecastAccumulator:
    """Pools anchor statistics per forecaster and group while logs stream past."""

    def __init__(self) -> None:
        self._stats: dict[str, dict[str, list[dict[str, NDArray[np.float64]]]]] = {}
        self._thresholds: dict[str, float] = {}
        self._privileged: dict[str, bool] = {}
        self.ticks = 0
        self.logs: set[str] = set()
        self.anchors = 0

    def add(self, forecaster: Forecaster, anchors: Anchors, ranges: NDArray[np.float32],
            risk: NDArray[np.float32]) -> None:
        """Score one forecaster's output over one log's anchors."""
        stats = anchor_stats(ranges, risk, anchors.future)
        groups = self._stats.setdefault(forecaster.name, {})
        for group in ("all", anchors.stratum, f"source:{anchors.label_source}"):
            groups.setdefault(group, []).append(stats)
        self._thresholds[forecaster.name] = risk_threshold_of(forecaster)
        self._privileged[forecaster.name] = bool(getattr(forecaster, "privileged", False))
        self.ticks += len(anchors)
        if anchors.log not in self.logs:
            self.logs.add(anchors.log)
            self.anchors += len(anchors)

    def merge(self, other: ForecastAccumulator) -> None:
        """Append another accumulator's logs after this one's (logs in the same order give the
        same pooled numbers however the work was split)."""
        for name, groups in other._stats.items():
            mine = self._stats.setdefault(name, {})
            for group, parts in groups.items():
                mine.setdefault(group, []).extend(parts)
        self._thresholds.update(other._thresholds)
        self._privileged.update(other._privileged)
        self.ticks += other.ticks
        if not other.logs & self.logs:  # workers see disjoint logs
            self.anchors += other.anchors
        self.logs |= other.logs

    def result(self, names: Sequence[str]) -> ForecastReplay:
        """The pooled metrics, forecasters in `names` order."""
        metrics = {
            name: {group: metrics_from_stats(pool_stats(parts),
                                             risk_threshold=self._thresholds[name])
                for group, parts in self._stats.get(name, {}).items()}
            for name in names}
        return ForecastReplay(forecasters=tuple(names),
                              privileged={n: self._privileged.get(n, n == "oracle")
                                          for n in names},
                              metrics=metrics, anchors=self.anchors, logs=len(self.logs),
                              ticks=self.ticks)


def replay_forecasts(anchor_sets: Sequence[Anchors], forecasters: Sequence[Forecaster]
                     ) -> ForecastReplay:
    """Run every forecaster over every log's anchors and score them (the figures of
    frtools.train.metrics.forecast_metrics).

    A privileged forecaster (oracle) is skipped on logs without a scene (robot logs).
    """
    usable = [a for a in anchor_sets if len(a)]
    if not usable:
        raise EvalError("no log has a replayable anchor (5 history fields and 10 later fields "
                        "at 20 Hz on /frtools/ranges)")
    acc = ForecastAccumulator()
    for fc in forecasters:
        for anchors in usable:
            if getattr(fc, "privileged", False) and anchors.scene_json is None:
                continue
            ranges, risk = run_forecaster(fc, anchors)
            acc.add(fc, anchors, ranges, risk)
    return acc.result([f.name for f in forecasters])
