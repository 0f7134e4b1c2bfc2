"""The paper's figures as PNG files (matplotlib, Agg backend).

Each function writes one PNG and returns the data it plotted, so a test checks the numbers and
not only that a file exists:
- `plot_heatmaps`: bearing-time heatmaps of current persistence, forecasts and later geometry at
  one tick (Figure 3(a));
- `plot_heading_bank`: the logged heading bank over time, early-proximity crosses, the chosen
  heading and speed (Figure 3(b));
- `plot_encounter`: synchronised center-range and issued-command traces (Figure 3(c));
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


# --- Figure 3(b) and (c) ----------------------------------------------------------------------
def plot_heading_bank(path: Path, *, t_s: NDArray[np.floating],
                      headings_deg: NDArray[np.floating], speed_bound: NDArray[np.floating],
                      proximity: NDArray[np.bool_], chosen: NDArray[np.integer],
                      command: NDArray[np.floating], tick_s: float, title: str
                      ) -> dict[str, Any]:
    """The logged heading bank over time: the safe-speed bound per heading (colour), a cross
    where a heading flagged early proximity, the chosen heading (line) and, below, the issued
    planar speed beside the chosen heading's bound. t_s (D,), headings_deg (H,), speed_bound
    and proximity (D, H), chosen (D,), command (D, 3).

    Returns {"chosen_deg": (D,), "speed_mps": (D,), "crosses": count, "tick": {...}}.
    """
    t = np.asarray(t_s, dtype=np.float64)
    heads = np.asarray(headings_deg, dtype=np.float64)
    bound = np.asarray(speed_bound, dtype=np.float64)
    prox = np.asarray(proximity, dtype=bool)
    pick = np.asarray(chosen, dtype=np.int64)
    chosen_deg = heads[pick]
    speed = np.hypot(command[:, 0], command[:, 1])
    fig, (top, low) = plt.subplots(2, 1, figsize=(7.0, 4.6), sharex=True,
                                   gridspec_kw={"height_ratios": [2.2, 1.0]})
    t_edges = np.concatenate([t, [t[-1] + C.DT]]) if len(t) else np.zeros(1)
    step = float(np.median(np.diff(heads))) if len(heads) > 1 else 1.0
    h_edges = np.concatenate([heads - step / 2, [heads[-1] + step / 2]])
    image = top.pcolormesh(t_edges, h_edges, bound.T, cmap="magma", vmin=0.0, vmax=C.VX_MAX,
                           shading="flat")
    d_idx, h_idx = np.nonzero(prox)
    top.scatter(t[d_idx] + C.DT / 2, heads[h_idx], marker="x", s=9, lw=0.7, color="w",
                label="early proximity")
    top.step(t, chosen_deg, where="post", color="#00d5ff", lw=1.6, label="chosen heading")
    top.axvline(tick_s, color="#ff4081", lw=1.0, ls="--")
    top.set_ylabel("heading (deg, + left)")
    top.legend(fontsize=7, loc="upper right", framealpha=0.6)
    fig.colorbar(image, ax=[top, low], label="safe-speed bound (m/s)", shrink=0.9)
    low.step(t, speed, where="post", color="k", lw=1.2, label="issued |v|")
    low.step(t, bound[np.arange(len(pick)), pick], where="post", color="#d62728", lw=0.9,
             ls=":", label="chosen heading's bound")
    low.axvline(tick_s, color="#ff4081", lw=1.0, ls="--")
    low.set_xlabel("episode time (s)")
    low.set_ylabel("speed (m/s)")
    low.legend(fontsize=7, loc="upper right")
    low.grid(alpha=0.3)
    i = int(np.argmin(np.abs(t - tick_s))) if len(t) else 0
    tick = {"t_s": float(t[i]), "chosen_deg": float(chosen_deg[i]), "speed_mps": float(speed[i]),
            "flagged_deg": heads[prox[i]].tolist()}
    top.set_title(f"{title}\nat {tick['t_s']:.2f} s: {tick['chosen_deg']:+.0f} deg at "
                  f"{tick['speed_mps']:.2f} m/s", fontsize=9)
    _save(fig, path)
    return {"chosen_deg": chosen_deg, "speed_mps": speed, "crosses": int(prox.sum()),
            "tick": tick}


def plot_encounter(path: Path, *, t_s: NDArray[np.floating],
                   center_now: NDArray[np.floating], center_forecast: NDArray[np.floating],
                   center_later: NDArray[np.floating], forecaster: str,
                   command_t_s: NDArray[np.floating], command: NDArray[np.floating],
                   odom_t_s: NDArray[np.floating], odom_vx: NDArray[np.floating],
                   tick_s: float, title: str) -> dict[str, Any]:
    """Synchronised traces: the center range now, its +0.5 s forecast and the later geometry at
    +0.5 s (each at the time the forecast is made), above the issued vx, vy, wz (after limits)
    and the measured forward speed; the tick's horizon is shaded. t_s (N,) with the three
    center traces (N,); command_t_s (D,) with command (D, 3); odom_t_s, odom_vx (M,).

    Returns {"center": {name: (N,)}, "command": (D, 3), "tick": {name: value at the tick}}.
    """
    t = np.asarray(t_s, dtype=np.float64)
    traces = {"current": np.asarray(center_now, dtype=np.float64),
              f"+{C.HORIZON_S:.2f} s forecast ({forecaster})":
                  np.asarray(center_forecast, dtype=np.float64),
              f"later geometry at +{C.HORIZON_S:.2f} s": np.asarray(center_later, np.float64)}
    fig, (top, low) = plt.subplots(2, 1, figsize=(7.0, 4.6), sharex=True)
    for (name, y), style in zip(traces.items(), ("-", "--", ":"), strict=True):
        if np.isfinite(y).any():
            top.plot(t, y, ls=style, lw=1.3, label=name)
    for ax in (top, low):
        ax.axvspan(tick_s, tick_s + C.HORIZON_S, color="0.85", zorder=0)
        ax.axvline(tick_s, color="g", lw=1.0, ls="--")
        ax.grid(alpha=0.3)
    top.set_ylabel("center range (m)")
    top.set_ylim(0.0, C.R_MAX + 0.2)
    top.legend(fontsize=7, loc="lower left")
    top.set_title(title, fontsize=9)
    ct = np.asarray(command_t_s, dtype=np.float64)
    cmd = np.asarray(command, dtype=np.float64)
    for k, (name, colour) in enumerate((("vx (m/s)", "k"), ("vy (m/s)", "#1f77b4"),
                                        ("wz (rad/s)", "#d62728"))):
        low.step(ct, cmd[:, k], where="post", color=colour, lw=1.2, label=f"issued {name}")
    low.plot(odom_t_s, odom_vx, color="0.5", lw=0.8, ls="--", label="measured vx")
    low.set_xlabel("episode time (s)")
    low.set_ylabel("command")
    low.legend(fontsize=7, loc="lower left", ncol=2)
    _save(fig, path)
    i = int(np.argmin(np.abs(t - tick_s))) if len(t) else 0
    return {"center": traces, "command": cmd,
            "tick": {name: float(y[i]) for name, y in traces.items()}}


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
