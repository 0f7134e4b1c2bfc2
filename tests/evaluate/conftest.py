"""Hand-built contract logs for the replay-eval tests, written with the project's own LogWriter."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from frtools import constants as C
from frtools.logs import LogWriter, messages, topics

ODOM_HZ = 50


def straight_odom(*, duration_s: float, vx: float | Callable[[np.ndarray], np.ndarray],
                  start: tuple[float, float] = (0.0, 0.0), vy: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(t_s (N,), state (N, 6)) of a robot driving along +x at 50 Hz from `start`.

    vx: a constant or a function of t_s; positions integrate the body velocity exactly
    (rectangle rule, which is what a 50 Hz odometry log of such a robot reads).
    """
    t = np.arange(round(duration_s * ODOM_HZ) + 1) / ODOM_HZ
    v = np.full_like(t, vx) if not callable(vx) else np.asarray(vx(t), dtype=np.float64)
    x = start[0] + np.concatenate([[0.0], np.cumsum(v[:-1]) / ODOM_HZ])
    y = start[1] + vy * t
    state = np.stack([x, y, np.zeros_like(t), v, np.full_like(t, vy), np.zeros_like(t)], axis=1)
    return t, state


def write_log(directory: Path, *, scene_id: str, forecaster: str | None = "persistence",
              controller: str = "planner", stratum: str = "static",
              outcome: dict[str, Any] | None = None, odom: tuple[np.ndarray, np.ndarray],
              ranges: np.ndarray | None = None, ranges_gt: np.ndarray | None = None,
              scene_json: str | None = None, name: str | None = None, t0_ns: int = 0,
              extra_meta: dict[str, Any] | None = None,
              extra_messages: list[tuple[int, str, Any]] | None = None) -> Path:
    """Write one log: /odom at 50 Hz, optional /frtools/ranges(_gt) at 20 Hz from log time
    t0_ns (0, or a bag's epoch time as robot logs may carry); extra_meta adds to frtools.run,
    extra_messages (t_ns, topic, message) are written as they are."""
    path = directory / (name or topics.log_name(scene_id, controller, forecaster))
    run_meta = {"cohort": "test", "scene_id": scene_id, "stratum": stratum, "seed": 0,
                "robot": "base", "controller": controller, "forecaster": forecaster or "",
                **(extra_meta or {})}
    with LogWriter(path, run_meta=run_meta, scene_json=scene_json) as log:
        t_s, state = odom
        events: list[tuple[int, str, Any]] = list(extra_messages or [])
        for ti, s in zip(t_s, state, strict=True):
            t_ns = t0_ns + round(ti * 1e9)
            events.append((t_ns, topics.ODOM, messages.odometry(
                t_ns, x=s[0], y=s[1], yaw=s[2], vx=s[3], vy=s[4], wz=s[5])))
        for topic, field in ((topics.RANGES, ranges), (topics.RANGES_GT, ranges_gt)):
            if field is None:
                continue
            for i, row in enumerate(field):
                t_ns = t0_ns + i * C.DT_NS
                events.append((t_ns, topic, messages.laser_scan(row, t_ns)))
        for t_ns, topic, msg in sorted(events, key=lambda e: (e[0], e[1])):
            log.write(topic, msg, t_ns)
        if outcome is not None:
            log.set_outcome(outcome)
    return path


def outcome(*, completed: bool = False, collided: bool = False, fell: bool = False,
            timed_out: bool = False, t_end: float) -> dict[str, Any]:
    """An frtools.outcome dict."""
    return {"completed": completed, "collided": collided, "fell": fell,
            "timed_out": timed_out, "t_end": t_end}




def crossing_scene(*, scene_id: str = "t-crossing-0", speed_mps: float = 1.0) -> Any:
    """A tiny scene: one cylinder (r = 0.3 m) crossing the route at x = 3 m from y = -3 m
    (it passes y = 0 at t = 3 s), and one static box (1 x 1 m) centred at (6, 2)."""
    from frtools.core.scene import Obstacle, Scene, Segment

    mover = Obstacle(id=0, shape="cylinder", size=(0.3, 1.0), x0=3.0, y0=-3.0 * speed_mps,
                     role="crossing", segments=(Segment(0.0, 20.0, 0.0, speed_mps),))
    box = Obstacle(id=1, shape="box", size=(1.0, 1.0, 1.0), x0=6.0, y0=2.0, role="static")
    return Scene(scene_id=scene_id, cohort="test", split="bench", index=0, family="crossing",
                 stratum="dynamic", start=(0.0, 0.0, 0.0), goal=(8.0, 0.0),
                 obstacles=(mover, box), seed=0, cruise_speed_mps=1.8)


def geometry_fields(scene: Any, *, duration_s: float, pose_at: Callable[[np.ndarray], np.ndarray]
                    ) -> np.ndarray:
    """(N, 90) planar ranges at the 20 Hz ticks 0 .. duration_s from the poses pose_at(t)."""
    from frtools.core.geometry import planar_ranges

    t = np.arange(round(duration_s / C.DT) + 1) * C.DT
    return planar_ranges(scene, t, pose_at(t)).astype(np.float32)


@pytest.fixture
def logs() -> Any:
    """The builders, as a namespace: logs.write(...), logs.odom(...), logs.crossing_scene(), ...."""

    class _Builders:
        write = staticmethod(write_log)
        odom = staticmethod(straight_odom)
        outcome = staticmethod(outcome)
        crossing_scene = staticmethod(crossing_scene)
        geometry_fields = staticmethod(geometry_fields)

    return _Builders
