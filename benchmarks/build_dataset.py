"""Benchmark of `frtools build-dataset` against the bare minimum, printing JSON.

The logs are synthetic 60 s contract logs written by LogWriter with every topic a simulation
recorder writes at its contract rate (depth images, three range topics, odometry, tf, commands,
camera info). The bare minimum is what any tool needs to get the same inputs out of the same
logs: open each file with `mcap`, iterate the messages of the topics the builder uses, and decode
their scans and odometry with numpy, nothing else. Both run in this process on warm files; the
ratio is the figure to watch (goal: at most 1.5). Peak memory is measured in a fresh subprocess
per log count (VmHWM), to show that it does not grow with the number of logs.

    .venv/bin/python benchmarks/build_dataset.py [--logs 8] [--seconds 60] [--perception]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from frtools import constants as C
from frtools.logs import LogWriter, topics
from frtools.logs import messages as M

ODOM_DT_NS = 20_000_000
RAYS11 = np.linspace(0, C.J - 1, C.J11).round().astype(int)
"""Stand-in 11-ray field: the 90-ray field at 11 evenly spread bearings."""


def write_synthetic_log(path: Path, *, seconds: float, seed: int) -> None:
    """A 20 Hz / 50 Hz contract log of a robot driving past obstacles (values are smooth
    synthetic fields; what matters here is the message mix and sizes)."""
    rng = np.random.default_rng(seed)
    frames = int(seconds * C.FRAME_HZ)
    odoms = int(seconds * 1e9 / ODOM_DT_NS)
    base = 2.0 + 3.5 * np.abs(np.sin(np.linspace(0, 3, C.J) + rng.uniform(0, 3)))
    ys, xs = np.mgrid[0:C.CAM_HEIGHT, 0:C.CAM_WIDTH]
    meta = {"scene_id": f"bench-{seed:04d}", "stratum": "dynamic", "cohort": "bench",
            "seed": seed, "robot": "base", "controller": "goal_seek"}
    events: list[tuple[int, int]] = [(i * C.DT_NS, 0) for i in range(frames)]
    events += [(j * ODOM_DT_NS, 1) for j in range(odoms)]
    events.sort()
    with LogWriter(path, run_meta=meta) as log:
        for t, kind in events:
            s = t / 1e9
            if kind == 1:
                x, yaw = 1.2 * s, 0.1 * np.sin(s)
                log.write(topics.ODOM, M.odometry(t, x=x, y=0.0, yaw=yaw, vx=1.2, vy=0.0,
                                                  wz=0.1 * np.cos(s)), t)
                log.write(topics.TF, M.base_tf(t, x=x, y=0.0, yaw=yaw), t)
                continue
            field = np.clip(base - 0.8 * np.sin(s + np.arange(C.J) / 15.0) ** 2, 0.3, C.R_MAX)
            log.write(topics.RANGES, M.laser_scan(field + rng.normal(0, 0.01, C.J), t), t)
            log.write(topics.RANGES_GT, M.laser_scan(field, t), t)
            log.write(topics.RANGES11_GT, M.laser_scan(field[RAYS11], t,
                                                       bearings_rad=C.BEARINGS11_RAD), t)
            depth = (1.0 + 4.0 * (ys / C.CAM_HEIGHT) + 0.5 * np.sin(xs / 20.0 + s)
                     + rng.normal(0.0, 0.003, ys.shape))  # ~3 mm sensor noise
            log.write(topics.DEPTH, M.depth_image(depth, t), t)
            log.write(topics.CMD_VEL, M.twist_stamped(t, vx=1.2, vy=0.0, wz=0.0), t)
            if t % 1_000_000_000 == 0:
                log.write(topics.CAMERA_INFO, M.camera_info(t), t)


# --- The bare minimum ----------------------------------------------------------------------------
def _scan_ranges(data: bytes) -> np.ndarray:
    frame_len = struct.unpack_from("<I", data, 12)[0]
    pos = 4 + ((16 + frame_len - 4 + 3) // 4) * 4 + 28
    n = struct.unpack_from("<I", data, pos)[0]
    return np.frombuffer(data, "<f4", n, pos + 4)


def _odom_state(data: bytes) -> np.ndarray:
    frame_len = struct.unpack_from("<I", data, 12)[0]
    pos = 4 + ((16 + frame_len - 4 + 3) // 4) * 4
    child_len = struct.unpack_from("<I", data, pos)[0]
    pose = 4 + ((pos + 4 + child_len - 4 + 7) // 8) * 8
    return np.frombuffer(data, "<f8", 7, pose), np.frombuffer(data, "<f8", 6, pose + 344)


def bare_minimum(paths: list[Path], *, perception: bool) -> int:
    """Read and decode the builder's topics with mcap and numpy; returns scans decoded."""
    from mcap.reader import make_reader

    wanted = [topics.RANGES, topics.RANGES_GT, topics.ODOM]
    if perception:
        wanted += [topics.DEPTH, topics.RANGES11_GT]
    count = 0
    for path in paths:
        scans: dict[str, list[np.ndarray]] = {t: [] for t in wanted}
        with open(path, "rb") as stream:
            for _schema, channel, message in make_reader(stream).iter_messages(topics=wanted):
                topic = channel.topic
                if topic == topics.ODOM:
                    scans[topic].append(np.concatenate(_odom_state(message.data)))
                elif topic == topics.DEPTH:
                    scans[topic].append(np.frombuffer(message.data, "<u2",
                                                      C.CAM_WIDTH * C.CAM_HEIGHT,
                                                      len(message.data) - 2 * C.CAM_WIDTH
                                                      * C.CAM_HEIGHT) * np.float32(0.001))
                else:
                    scans[topic].append(_scan_ranges(message.data))
        arrays = {t: np.stack(v) for t, v in scans.items() if v}
        count += len(arrays[topics.RANGES])
    return count


def frtools_reader_floor(paths: list[Path], *, perception: bool) -> int:
    """The same reading with frtools' own reader and decoders (read_log, decode_*), nothing
    else: shows what the builder adds on top of its reading."""
    from frtools.logs.reader import decode_depth_images, decode_odometry, decode_scans, read_log

    wanted = [topics.RANGES, topics.RANGES_GT, topics.ODOM]
    if perception:
        wanted += [topics.DEPTH, topics.RANGES11_GT]
    count = 0
    for path in paths:
        log = read_log(path, topics_wanted=wanted, sort_messages=False)
        count += len(decode_scans(log.messages[topics.RANGES])[0])
        decode_scans(log.messages[topics.RANGES_GT])
        decode_odometry(log.messages[topics.ODOM])
        if perception:
            decode_depth_images(log.messages[topics.DEPTH])
            decode_scans(log.messages[topics.RANGES11_GT], bearings=C.J11)
    return count


# --- Measurements --------------------------------------------------------------------------------
def _build(folder: Path, out: Path, *, perception: bool, workers: int = 1) -> int:
    from frtools.dataset.build import BuildOptions, build_dataset

    manifest = build_dataset(BuildOptions(out=out, train=folder, perception=perception,
                                          workers=workers))
    return manifest.splits["train"].labels.samples


def _best_of(n: int, fn: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _peak_rss_mb() -> float:
    """This process's peak resident memory: VmHWM (Linux; unlike ru_maxrss it is not inherited
    from the parent across fork + exec), else ru_maxrss."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _child(args: argparse.Namespace) -> None:
    """Subprocess mode: one build (or the bare minimum) over the first N logs; print maxrss."""
    folder = Path(args.child_folder)
    import pyarrow as pa

    import frtools.dataset.build  # noqa: F401  (count the imports before the baseline)

    pa.table({"warm": [0]})  # pyarrow imports pandas lazily, on first use: count it as imports

    before = _peak_rss_mb()
    if args.child_bare:
        bare_minimum(sorted(folder.glob("*.mcap")), perception=args.perception)
    else:
        _build(folder, Path(args.child_out), perception=args.perception)
    after = _peak_rss_mb()
    print(json.dumps({"maxrss_mb": after, "above_imports_mb": after - before}))


def _peak_mb(folder: Path, out: Path, *, perception: bool, bare: bool) -> dict[str, float]:
    cmd = [sys.executable, __file__, "--child-folder", str(folder), "--child-out", str(out)]
    cmd += ["--perception"] if perception else []
    cmd += ["--child-bare"] if bare else []
    done = subprocess.run(cmd, check=True, capture_output=True, text=True)
    found = json.loads(done.stdout.strip().splitlines()[-1])
    return {k: round(float(v), 1) for k, v in found.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--logs", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--perception", action="store_true")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--child-folder")
    parser.add_argument("--child-out")
    parser.add_argument("--child-bare", action="store_true")
    args = parser.parse_args()
    if args.child_folder:
        _child(args)
        return
    work = Path(tempfile.mkdtemp(prefix="frtools-bench-"))
    try:
        t0 = time.perf_counter()
        logs = work / "logs"
        for i in range(args.logs):
            write_synthetic_log(logs / f"bench-{i:04d}__goal_seek.mcap", seconds=args.seconds,
                                seed=i)
        write_s = time.perf_counter() - t0
        paths = sorted(logs.glob("*.mcap"))
        size_mb = sum(p.stat().st_size for p in paths) / 2**20
        bare_minimum(paths, perception=args.perception)  # warm the page cache
        samples = _build(logs, work / "ds", perception=args.perception)
        # Alternate the two, best of each: on a shared machine load comes and goes.
        bare_s = build_s = floor_s = float("inf")
        for _ in range(args.rounds):
            bare_s = min(bare_s, _best_of(1, lambda: bare_minimum(paths,
                                                                  perception=args.perception)))
            floor_s = min(floor_s, _best_of(1, lambda: frtools_reader_floor(
                paths, perception=args.perception)))
            build_s = min(build_s, _best_of(1, lambda: _build(logs, work / "ds",
                                                              perception=args.perception)))
        # Peak memory with 2 logs, all logs and twice as many (hard links), each in a fresh
        # interpreter: it must not grow with the count.
        folders = {2: work / "two", 2 * len(paths): work / "double"}
        for n, folder in folders.items():
            folder.mkdir()
            for i in range(n):
                src = paths[i % len(paths)]
                os.link(src, folder / f"{i:04d}-{src.name}")
        folders[len(paths)] = logs
        peaks = {str(n): _peak_mb(folder, work / f"peak{n}", perception=args.perception,
                                  bare=False) for n, folder in sorted(folders.items())}
        bare_peak = _peak_mb(logs, work / "unused", perception=args.perception, bare=True)
        print(json.dumps({
            "benchmark": "build_dataset",
            "logs": len(paths), "log_seconds": args.seconds, "perception": args.perception,
            "log_mb_total": round(size_mb, 1), "samples": samples,
            "write_logs_s": round(write_s, 2),
            "bare_minimum_s": round(bare_s, 3), "build_dataset_s": round(build_s, 3),
            "ratio_to_bare_minimum": round(build_s / bare_s, 3),
            "frtools_read_decode_s": round(floor_s, 3),
            "ratio_to_frtools_read_decode": round(build_s / floor_s, 3),
            "samples_per_s": round(samples / build_s, 1),
            "log_mb_per_s": round(size_mb / build_s, 1),
            "peak_rss_mb_by_logs": peaks,
            "peak_rss_mb_bare_minimum_all_logs": bare_peak,
            "peak_growth_mb_2_to_max": round(peaks[str(2 * len(paths))]["maxrss_mb"]
                                             - peaks["2"]["maxrss_mb"], 1),
        }, indent=2))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
