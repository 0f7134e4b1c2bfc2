"""Synthetic sample tables of approaching obstacles, for the trainer's tests and benchmark.

Each sample is its own small world, analytic and seeded: the robot drives straight ahead at
vx from the origin (yaw 0) towards a wall across its path, and one cylinder either stands still
(stratum static) or moves towards the robot (stratum dynamic). Range fields come from planar
ray casts at the 20 Hz frame times t - 0.20 ... t (history) and t + 0.05 ... t + 0.50 (future,
from the later robot position, as docs/format.md section 3 says); context and labels come from
frtools.features, and the table has the SAMPLES schema. Not a substitute for recorded data.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from frtools import constants as C
from frtools.dataset import schema
from frtools.features import context_features, encounter_label, trigger_label
from frtools.seeding import rng

_MIN_RANGE = 0.05
"""Ranges are floored here (the robot root never enters an obstacle in these worlds)."""


def _ray_cast(px: NDArray[np.float64], *, wall_x: NDArray[np.float64],
              cx: NDArray[np.float64], cy: NDArray[np.float64],
              radius: NDArray[np.float64]) -> NDArray[np.float64]:
    """Ranges (N, T, J) from robot positions (px, 0), yaw 0, to a wall x = wall_x and a circle
    at (cx, cy) (all (N, T) or (N, 1)), clipped to [_MIN_RANGE, R_MAX]."""
    cos = np.cos(C.BEARINGS_RAD)
    sin = np.sin(C.BEARINGS_RAD)
    wall = (wall_x - px)[..., None] / cos                                  # (N, T, J)
    rx, ry = (cx - px)[..., None], cy[..., None]
    along = rx * cos + ry * sin
    disc = along**2 - (rx**2 + ry**2 - radius[..., None] ** 2)
    hit = along - np.sqrt(np.maximum(disc, 0.0))
    circle = np.where((disc >= 0.0) & (along > 0.0), hit, np.inf)
    fields: NDArray[np.float64] = np.clip(np.minimum(wall, circle), _MIN_RANGE, C.R_MAX)
    return fields


def synthetic_samples(n: int, *, seed: int) -> dict[str, NDArray[Any]]:
    """n samples as numpy columns of the SAMPLES table (history, context, future, ...)."""
    g = rng("synthetic-approach", seed, n)
    vx = g.uniform(0.0, 1.8, n)
    wall_x = g.uniform(2.0, 5.0, n)
    moving = g.random(n) < 0.5
    radius = g.uniform(0.2, 0.5, n)
    cy0 = g.uniform(-1.5, 1.5, n)
    vox = np.where(moving, g.uniform(-2.5, -0.5, n), 0.0)
    voy = np.where(moving, -np.sign(cy0) * g.uniform(0.0, 0.5, n), 0.0)
    # Far enough that the cylinder stays 0.3 m clear of the root over the whole window.
    closest_x = radius + 0.3 + (vx - vox) * C.K * C.DT
    cx0 = closest_x + g.uniform(0.0, 3.0, n)
    t = np.concatenate([C.HISTORY_STEPS, C.FUTURE_STEPS]) * C.DT            # (T,) s
    px = vx[:, None] * t[None, :]
    cx = cx0[:, None] + vox[:, None] * t[None, :]
    cy = cy0[:, None] + voy[:, None] * t[None, :]
    fields = _ray_cast(px, wall_x=wall_x[:, None], cx=cx, cy=cy, radius=radius[:, None])
    history = fields[:, :C.HISTORY].astype(np.float32)
    future = fields[:, C.HISTORY:].astype(np.float32)
    context = context_features(history, vx=vx, vy=np.zeros(n), yaw=np.zeros(n))
    return {
        "history": history, "context": context, "future": future,
        "encounter": encounter_label(future), "trigger": trigger_label(future),
        "stratum": np.where(moving, "dynamic", "static"),
        "pose": np.zeros((n, 3), np.float32),
    }


def samples_table(columns: dict[str, NDArray[Any]], *, scene_prefix: str) -> pa.Table:
    """The columns of synthetic_samples as a SAMPLES table."""
    n = len(columns["history"])

    def fixed(name: str) -> pa.Array:
        flat = np.ascontiguousarray(columns[name], dtype=np.float32).reshape(n, -1)
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel()), flat.shape[1])

    ids = [f"{scene_prefix}-{i:05d}" for i in range(n)]
    return pa.Table.from_arrays([
        pa.array([f"synthetic/{s}.mcap" for s in ids]), pa.array(ids),
        pa.array(columns["stratum"].tolist()),
        pa.array(np.arange(n, dtype=np.int64) * C.DT_NS),
        fixed("history"), fixed("context"), fixed("future"),
        pa.array(columns["encounter"]), pa.array(columns["trigger"]),
        pa.array(["geometry"] * n), fixed("pose"),
    ], schema=schema.SAMPLES)


def write_synthetic_dataset(out: Path, *, n_train: int, n_val: int, seed: int = 0,
                            val_is_train: bool = False) -> Path:
    """A dataset folder (dataset.json, train/, val/) of synthetic samples; returns `out`.

    val_is_train=True writes the training rows as the validation split too (overfit checks).
    """
    out = Path(out)
    splits = {"train": synthetic_samples(n_train, seed=seed)}
    splits["val"] = splits["train"] if val_is_train else synthetic_samples(n_val, seed=seed + 1)
    entries = {}
    for split, columns in splits.items():
        (out / split).mkdir(parents=True, exist_ok=True)
        part = f"{split}/part-00000.parquet"
        pq.write_table(samples_table(columns, scene_prefix=f"synthetic-{split}"), out / part,
                       write_page_checksum=True)  # as the dataset builder writes them
        entries[split] = {"samples": len(columns["history"]), "parts": [part],
                          "perception_parts": []}
    # The manifest fields that frtools.dataset.io's readers use; not a full build manifest.
    manifest = {"schema_version": C.SCHEMA_VERSION, "source": "frtools.train.synthetic",
                "seed": seed, "splits": entries}
    (out / "dataset.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return out


__all__ = ["samples_table", "synthetic_samples", "write_synthetic_dataset"]
