"""The paper's figures as PNG files (matplotlib, Agg backend).

Each function writes one PNG and returns the data it plotted, so a test checks the numbers and
not only that a file exists:
- `plot_heatmaps`: bearing-time heatmaps of current persistence, forecasts and later geometry at
  one tick (Figure 3(a));
- `plot_stratum_completion`: completion counts per method and stratum (Figure 5(b));
- `plot_completion_speed`: completion against mean path speed with the Pareto frontier
  (Figure 5(a));
- `plot_trajectories`: top-down trajectories of every method per scene over the obstacle paths
  (Figure 4).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import TABLEAU_COLORS
from matplotlib.patches import Circle, Rectangle
from numpy.typing import NDArray

from frtools import constants as C
from frtools.core.scene import Scene

DPI = 120
METHOD_COLOURS = {"futureray": "#1b9e9e", "persistence": "#f28e2b", "kalman": "#d4b000",
                  "oracle": "#7f7f7f"}
"""The paper's colours: FutureRay teal, persistence orange, Kalman yellow; the oracle grey."""
_FALLBACK = list(TABLEAU_COLORS.values())  # tab10, as hex strings


def method_colour(method: str, index: int = 0) -> Any:
    """A stable colour per method (the forecaster's, else a tab10 colour)."""
    return METHOD_COLOURS.get(method.rsplit("-", 1)[-1], _FALLBACK[index % len(_FALLBACK)])


def _save(fig: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)


# --- Figure 3(a) ----------------------------------------------------------------------------------
def plot_heatmaps(path: Path, *, current: NDArray[np.floating],
                  forecasts: Mapping[str, NDArray[np.floating]], future: NDArray[np.floating],
                  title: str) -> dict[str, Any]:
    """Bearing-time heatmaps at one tick: persistence of `current` (J,), each forecast (K, J)
    and the later logged geometry `future` (K, J), on shared axes and colour scale (metres).

    Returns {"panels": {name: (K, J) array}, "center_min": {name: metres}, "title": title}.
    """
    panels: dict[str, NDArray[np.float64]] = {
        "current persistence": np.repeat(np.asarray(current, np.float64)[None], C.K, axis=0)}
    for name, f in forecasts.items():
        panels[f"forecast: {name}"] = np.asarray(f, dtype=np.float64)
    panels["later geometry"] = np.asarray(future, dtype=np.float64)
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(3.0 * n + 0.8, 2.8), sharey=True, squeeze=False)
    extent = (-C.FIELD_HALF_DEG, C.FIELD_HALF_DEG, C.HORIZON_S + C.DT / 2, C.DT / 2)
    image = None
    for ax, (name, field) in zip(axes[0], panels.items(), strict=True):
        image = ax.imshow(field, aspect="auto", extent=extent, cmap="viridis", vmin=0.0,
                          vmax=C.R_MAX, interpolation="nearest")
        ax.set_title(name, fontsize=9)
        ax.invert_xaxis()  # the robot's view: left bearings (positive) on the left
        ax.set_xlabel("bearing (deg, + left)")
        ax.axvline(C.BEARINGS_DEG[C.CENTER.start] - 0.5, color="w", lw=0.5, ls=":")
        ax.axvline(C.BEARINGS_DEG[C.CENTER.stop - 1] + 0.5, color="w", lw=0.5, ls=":")
    axes[0][0].set_ylabel("forecast time (s)")
    assert image is not None  # panels always holds the later geometry
    fig.colorbar(image, ax=axes[0].tolist(), label="range (m)", shrink=0.9)
    fig.suptitle(title, fontsize=10, y=1.06)
    _save(fig, path)
    return {"panels": panels, "title": title,
            "center_min": {k: float(v[:, C.CENTER].min()) for k, v in panels.items()}}


# --- Figure 5(b) ----------------------------------------------------------------------------------
def plot_stratum_completion(path: Path, *, labels: Sequence[str], strata: Sequence[str],
                            counts: Sequence[Sequence[tuple[int, int]]]) -> dict[str, Any]:
    """Completed / scenes per method (rows) and stratum (columns), coloured by percent.

    counts[i][j] = (completed, scenes) of method i in stratum j. Returns the plotted matrix.
    """
    done = np.array([[c[0] for c in row] for row in counts], dtype=np.float64)
    total = np.array([[c[1] for c in row] for row in counts], dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        pct = np.where(total > 0, 100.0 * done / np.maximum(total, 1), np.nan)
    fig, ax = plt.subplots(figsize=(1.6 * len(strata) + 2.5, 0.45 * len(labels) + 1.2))
    image = ax.imshow(pct, cmap="YlGnBu", vmin=0.0, vmax=100.0, aspect="auto")
    for i in range(len(labels)):
        for j in range(len(strata)):
            text = f"{int(done[i, j])}/{int(total[i, j])}" if total[i, j] else "-"
            ax.text(j, i, text, ha="center", va="center", fontsize=9,
                    color="white" if np.nan_to_num(pct[i, j]) > 60 else "black")
    ax.set_xticks(range(len(strata)), [s.replace("_", "-") for s in strata])
    ax.set_yticks(range(len(labels)), list(labels))
    fig.colorbar(image, ax=ax, label="completion (%)")
    ax.set_title("Completion per stratum", fontsize=10)
    _save(fig, path)
    return {"labels": list(labels), "strata": list(strata), "completed": done.astype(int),
            "scenes": total.astype(int), "percent": pct}


# --- Figure 5(a) ----------------------------------------------------------------------------------
def pareto_frontier(x: NDArray[np.floating], y: NDArray[np.floating]) -> NDArray[np.int64]:
    """Indices of the points no other point beats on both axes (maximising both), by x."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    ge = (x[None, :] >= x[:, None]) & (y[None, :] >= y[:, None])
    gt = (x[None, :] > x[:, None]) | (y[None, :] > y[:, None])
    dominated = (ge & gt).any(axis=1)
    idx = np.flatnonzero(~dominated & np.isfinite(x) & np.isfinite(y))
    return idx[np.argsort(x[idx], kind="stable")]


def plot_completion_speed(path: Path, *, methods: Sequence[str], labels: Sequence[str],
                          completion_pct: Sequence[float], path_speed_mps: Sequence[float],
                          privileged: Sequence[bool]) -> dict[str, Any]:
    """Completion (%) against mean path speed (m/s) per method; dashed Pareto frontier.

    The frontier is taken over non-privileged methods only (the oracle is drawn, hollow).
    Returns {"points": [(label, speed, completion)], "frontier": [labels in x order]}.
    """
    x = np.asarray(path_speed_mps, dtype=np.float64)
    y = np.asarray(completion_pct, dtype=np.float64)
    fair = np.flatnonzero(~np.asarray(privileged, dtype=bool))
    front = fair[pareto_frontier(x[fair], y[fair])] if len(fair) else np.zeros(0, int)
    fig, ax = plt.subplots(figsize=(5.2, 4.0))
    for i, (m, lab) in enumerate(zip(methods, labels, strict=True)):
        colour = method_colour(m, i)
        marker = "D" if m.endswith("futureray") else "^"
        ax.scatter(x[i], y[i], s=70, marker=marker, color=colour if not privileged[i] else "none",
                   edgecolors=colour, linewidths=1.5, zorder=3, label=lab)
    if len(front) > 1:
        ax.plot(x[front], y[front], ls="--", color="0.3", lw=1, zorder=2, label="Pareto frontier")
    ax.set_xlabel("mean path speed (m/s)")
    ax.set_ylabel("completion (%)")
    # Robot logs have no completion flag (NaN): then the axis shows the whole 0-100 % range.
    known = y[np.isfinite(y)]
    lo, hi = (float(known.min()), float(known.max())) if known.size else (0.0, 100.0)
    ax.set_ylim(max(-5.0, lo - 10.0), min(105.0, hi + 10.0))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    ax.set_title("Completion vs mean path speed (hollow: privileged)", fontsize=10)
    _save(fig, path)
    return {"points": [(lab, float(x[i]), float(y[i])) for i, lab in enumerate(labels)],
            "frontier": [labels[int(i)] for i in front]}


# --- Figure 4 -------------------------------------------------------------------------------------
def plot_trajectories(path: Path, *, scenes: Sequence[Mapping[str, Any]],
                      methods: Sequence[str], labels: Mapping[str, str]) -> dict[str, Any]:
    """Top-down trajectories of every method per scene over the obstacle paths.

    scenes: per panel {"scene_id", "scene_json" (or None), "start", "goal",
    "runs": {method: {"xy": (N, 2), "t_end": s, "outcome": str, "clearance_m": m}}}.
    Obstacle paths are drawn over [0, longest t_end], fading from early to late.
    Returns {"scenes": {scene_id: {"runs": {method: (N, 2)}, "obstacle_paths": (M, T, 2),
    "notes": [the outcome line under the panel per method]}}, "legend": [method names]}.
    """
    n = len(scenes)
    cols = min(4, max(n, 1))
    rows = max(1, math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 4.0 * rows), squeeze=False)
    fig.subplots_adjust(hspace=0.55, wspace=0.25)  # room for the outcome lines under panels
    data: dict[str, Any] = {"scenes": {}}
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax, panel in zip(axes.flat, scenes, strict=False):
        runs = panel["runs"]
        t_end = max((float(r["t_end"]) for r in runs.values()), default=0.0)
        paths = np.zeros((0, 0, 2))
        if panel.get("scene_json"):
            scene = Scene.from_json(panel["scene_json"])
            times = np.linspace(0.0, max(t_end, C.DT), 8)
            paths = scene.arrays.positions(times).transpose(1, 0, 2)  # (M, T, 2)
            for m_i, ob in enumerate(scene.obstacles):
                ax.plot(paths[m_i, :, 0], paths[m_i, :, 1], color="0.5", lw=0.8, ls=":")
                for k, (px, py) in enumerate(paths[m_i]):
                    alpha = 0.12 + 0.5 * k / max(len(times) - 1, 1)
                    if ob.shape == "cylinder":
                        patch: Any = Circle((px, py), ob.size[0], color="0.35", alpha=alpha,
                                            lw=0)
                    else:
                        lx, ly = ob.size[0], ob.size[1]
                        patch = Rectangle((px - lx / 2, py - ly / 2), lx, ly,
                                          angle=math.degrees(ob.yaw), rotation_point="center",
                                          color="0.35", alpha=alpha, lw=0)
                    ax.add_patch(patch)
        panel_runs: dict[str, NDArray[np.float64]] = {}
        for i, m in enumerate(methods):
            if m not in runs:
                continue
            xy = np.asarray(runs[m]["xy"], dtype=np.float64)
            panel_runs[m] = xy
            colour = method_colour(m, i)
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.6, label=labels.get(m, m))
            end = {"completed": "o", "collided": "X", "fell": "v"}.get(runs[m]["outcome"], "s")
            ax.plot(xy[-1, 0], xy[-1, 1], marker=end, color=colour, ms=7, mec="k", mew=0.5)
        sx, sy = panel["start"][0], panel["start"][1]
        gx, gy = panel["goal"][0], panel["goal"][1]
        ax.plot(sx, sy, marker="o", color="k", ms=4)
        ax.add_patch(Circle((gx, gy), C.GOAL_RADIUS, fill=False, ls="--", color="g", lw=1))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(panel["scene_id"], fontsize=9)
        ax.tick_params(labelsize=7)
        # Full method names, padded to the longest, so the columns line up and none is cut.
        width = max((len(labels.get(m, m)) for m in methods if m in runs), default=0)
        notes = [f"{labels.get(m, m):<{width}} {runs[m]['outcome']:<9} "
                 f"{float(runs[m]['t_end']):4.1f} s  d={float(runs[m]['clearance_m']):+.2f} m"
                 for m in methods if m in runs]
        ax.text(0.0, -0.08, "\n".join(notes), transform=ax.transAxes, fontsize=6,
                va="top", family="monospace")
        data["scenes"][panel["scene_id"]] = {"runs": panel_runs, "obstacle_paths": paths,
                                             "notes": notes}
    handles, names = axes.flat[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, names, loc="upper center", ncol=min(len(names), 5), fontsize=8,
                   bbox_to_anchor=(0.5, 1.02))
    data["legend"] = list(names)
    _save(fig, path)
    return data
