"""Fixtures for the dataset tests: contract logs with hand-chosen ranges and motion, written by
the project's own LogWriter into tmp_path."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from frtools import constants as C
from frtools.logs import LogWriter, topics
from frtools.logs import messages as M

ODOM_DT_NS = 20_000_000
"""/odom at 50 Hz."""


def frame_times(n: int, start_ns: int = 0) -> NDArray[np.int64]:
    """(n,) 20 Hz frame times."""
    return start_ns + np.arange(n, dtype=np.int64) * C.DT_NS


def odom_times(span_ns: int) -> NDArray[np.int64]:
    """50 Hz odometry times covering [0, span_ns]."""
    return np.arange(0, span_ns + ODOM_DT_NS, ODOM_DT_NS, dtype=np.int64)


def write_log(path: Path, *, obs: NDArray[np.floating], obs_t: NDArray[np.int64] | None = None,
              gt: NDArray[np.floating] | None = None, gt_t: NDArray[np.int64] | None = None,
              odom: NDArray[np.floating] | Callable[[NDArray[np.float64]], NDArray[np.float64]]
              | None = None, odom_t: NDArray[np.int64] | None = None,
              gt11: NDArray[np.floating] | None = None,
              depth: NDArray[np.floating] | None = None,
              meta: dict[str, Any] | None = None, skip_topics: tuple[str, ...] = (),
              wrong_type: str | None = None) -> Path:
    """A contract log. obs/gt: (N, 90) metres at obs_t/gt_t (default 20 Hz from 0). odom: (P, 6)
    rows x, y, yaw, vx, vy, wz at odom_t (default 50 Hz), or a function of time in seconds;
    default a robot standing at the origin. Messages are written in the order given per topic
    (so a caller can write timestamps that go backwards), topics interleaved by time."""
    obs = np.asarray(obs, dtype=np.float32)
    obs_t = frame_times(len(obs)) if obs_t is None else np.asarray(obs_t, np.int64)
    span = int(obs_t.max()) + 11 * C.DT_NS
    if odom_t is None:
        odom_t = odom_times(span)
    if odom is None:
        odom_rows = np.zeros((len(odom_t), 6))
    elif callable(odom):
        odom_rows = odom(odom_t / 1e9)
    else:
        odom_rows = np.asarray(odom, dtype=np.float64)
    scene_id = path.name.split("__")[0].removesuffix(".mcap")
    run_meta = {"scene_id": scene_id, "stratum": "static", "cohort": "test", "seed": 7,
                "robot": "base", "controller": "scripted", **(meta or {})}
    entries: list[tuple[int, int, str, Any]] = []

    def add(topic: str, times: NDArray[np.int64], make: Callable[[int, int], Any]) -> None:
        if topic in skip_topics:
            return
        key = np.maximum.accumulate(times) if len(times) else times
        for i, t in enumerate(times.tolist()):
            entries.append((int(key[i]), len(entries), topic, make(i, t)))

    add(topics.RANGES, obs_t, lambda i, t: M.laser_scan(obs[i], t))
    if gt is not None:
        gt_arr = np.asarray(gt, dtype=np.float32)
        gt_times = frame_times(len(gt_arr)) if gt_t is None else np.asarray(gt_t, np.int64)
        add(topics.RANGES_GT, gt_times, lambda i, t: M.laser_scan(gt_arr[i], t))
    if gt11 is not None:
        g11 = np.asarray(gt11, dtype=np.float32)
        add(topics.RANGES11_GT, frame_times(len(g11)),
            lambda i, t: M.laser_scan(g11[i], t, bearings_rad=C.BEARINGS11_RAD))
    if depth is not None:
        d = np.asarray(depth)
        add(topics.DEPTH, frame_times(len(d)), lambda i, t: M.depth_image(d[i], t))
    add(topics.ODOM, odom_t, lambda i, t: M.odometry(
        t, x=odom_rows[i, 0], y=odom_rows[i, 1], yaw=odom_rows[i, 2], vx=odom_rows[i, 3],
        vy=odom_rows[i, 4], wz=odom_rows[i, 5]))
    entries.sort(key=lambda e: (e[0], e[1]))
    with LogWriter(path, run_meta=run_meta) as log:
        for _key, _n, topic, msg in entries:
            t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if topic == wrong_type:
                log.write_raw(topic, "geometry_msgs/msg/TwistStamped",
                              log._store.serialize_cdr(M.twist_stamped(t, vx=0, vy=0, wz=0),
                                                       "geometry_msgs/msg/TwistStamped"), t)
            else:
                log.write(topic, msg, t)
    return path


@pytest.fixture
def logs_dir(tmp_path: Path) -> Path:
    """An empty runs folder."""
    folder = tmp_path / "runs"
    folder.mkdir()
    return folder


def build(out: Path, train: Path, **options: Any) -> Any:
    """build_dataset with BuildOptions(out=out, train=train, **options); returns the Manifest."""
    from frtools.dataset.build import build_dataset
    from frtools.dataset.options import BuildOptions

    return build_dataset(BuildOptions(out=out, train=train, **options))


def uniform(n: int, value: float) -> NDArray[np.float32]:
    """(n, 90) fields of one range everywhere."""
    return np.full((n, C.J), value, dtype=np.float32)


class Kit:
    """The helpers above, handed to tests as the `kit` fixture (importlib mode cannot import
    conftest modules by name)."""

    write_log = staticmethod(write_log)
    build = staticmethod(build)
    uniform = staticmethod(uniform)
    frame_times = staticmethod(frame_times)
    odom_times = staticmethod(odom_times)


@pytest.fixture
def kit() -> type[Kit]:
    """Log writing and dataset building helpers."""
    return Kit
