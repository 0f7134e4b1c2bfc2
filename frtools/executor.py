"""Running independent tasks in parallel: in this process, a local process pool, or Ray.

`record` and `build-dataset` both split their work into tasks that are pure functions of their
inputs (one scene, one log). `run_tasks` runs such tasks on the executor an `ExecutorSpec`
names and yields the results in task order, never in completion order, so the outputs are the
same byte for byte whatever the executor or the number of workers. A callback sees each task as
it finishes (the progress bars).

A worker that dies (killed, out of memory) loses only the tasks it was running: the local pool
resubmits every unfinished task in a fresh pool, Ray retries the task on another worker
(`max_retries`), both a bounded number of times. Tasks that write files must write them under a
temporary name and rename them into place (the log writer does), so that a retried task
replaces its own partial output; `check_outputs` then verifies that every expected file is there
exactly once.

Ray is imported only for `kind="ray"`; it is the optional extra `pip install -e '.[ray]'`.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from frtools.errors import FrtoolsError, UsageError

T = TypeVar("T")
R = TypeVar("R")

KINDS = ("local", "ray")
RAY_INSTALL = "pip install -e '.[ray]'"
FAULT_ENV = "FRTOOLS_FAULT_KILL"
"""Fault injection, `MARKER_DIR:KEY[,KEY...][@DELAY_S]`: see FaultPlan."""
PARTIAL_SUFFIX = ".partial"
"""The temporary suffix of a file being written (frtools.logs.writer uses the same)."""


class ExecutorError(FrtoolsError):
    """Tasks that could not be run: a worker died too often, or an output is missing."""


@dataclass(frozen=True)
class ExecutorSpec:
    """Where tasks run."""

    kind: str = "local"
    """'local' (this process for one worker, else a spawn process pool) or 'ray'."""
    workers: int = 1
    """Tasks run at once; for Ray on this machine also its `num_cpus`."""
    ray_address: str | None = None
    """An existing Ray cluster to connect to (e.g. 'auto', 'HOST:6379'); None starts Ray on
    this machine. On a cluster, every path must be absolute and on a shared filesystem."""
    max_retries: int = 2
    """How often a task whose worker died is run again before the run fails."""

    def validate(self) -> None:
        """UsageError naming the option that cannot be used."""
        if self.kind not in KINDS:
            raise UsageError(f"--executor {self.kind!r}: expected one of {', '.join(KINDS)}")
        if self.workers < 1:
            raise UsageError(f"--workers {self.workers}: must be at least 1")
        if self.ray_address is not None and self.kind != "ray":
            raise UsageError("--ray-address needs --executor ray")
        if self.max_retries < 0:
            raise UsageError(f"max_retries {self.max_retries}: must be at least 0")
        if self.kind == "ray":
            import_ray()  # the install hint before any work starts

    @property
    def in_process(self) -> bool:
        """True when tasks run in the calling process (no isolation, no retries)."""
        return self.kind == "local" and self.workers == 1


@dataclass(frozen=True)
class FaultPlan:
    """Fault injection for tests and drills: the worker running a task whose key is in `keys`
    kills itself with SIGKILL on that task's first attempt, `delay_s` after the task started
    (mid-task, while it writes), so the executor's retry path runs for real. A task that ends
    before the timer fires (a busy machine can starve the timer thread) is killed right then,
    before its result is returned, so the kill happens on every planned first attempt. Marker
    files in `marker_dir` record the first attempt (`<key>.armed`) and the kill (`<key>.killed`,
    written just before it).

    `run_tasks` reads it from the FRTOOLS_FAULT_KILL environment variable
    (`MARKER_DIR:KEY[,KEY...][@DELAY_S]`) unless one is passed.
    """

    marker_dir: Path
    keys: frozenset[str]
    delay_s: float = 0.0

    @classmethod
    def from_env(cls) -> FaultPlan | None:
        """The plan in FRTOOLS_FAULT_KILL, or None."""
        text = os.environ.get(FAULT_ENV, "")
        if not text:
            return None
        body, _, delay = text.partition("@")
        folder, sep, keys = body.rpartition(":")
        try:
            delay_s = float(delay) if delay else 0.0
        except ValueError:
            delay_s = -1.0
        if not sep or not folder or not keys or delay_s < 0:
            raise UsageError(f"{FAULT_ENV}={text!r}: expected MARKER_DIR:KEY[,KEY...][@DELAY_S]")
        return cls(marker_dir=Path(folder), keys=frozenset(keys.split(",")), delay_s=delay_s)

    def arm(self, key: str) -> threading.Timer | None:
        """Start the kill if `key` is planned and this is its first attempt."""
        if key not in self.keys:
            return None
        armed = self.marker_dir / f"{key}.armed"
        if armed.exists():
            return None
        armed.parent.mkdir(parents=True, exist_ok=True)
        armed.write_text(f"{os.getpid()}\n")
        killed = self.marker_dir / f"{key}.killed"
        if self.delay_s <= 0:
            _kill_self(killed)
        timer = threading.Timer(self.delay_s, _kill_self, args=(killed,))
        timer.daemon = True
        timer.start()
        return timer


def _kill_self(marker: Path) -> None:
    marker.write_text(f"{os.getpid()}\n")
    os.kill(os.getpid(), signal.SIGKILL)


def _attempt(fn: Callable[[T], R], key: str, task: T, fault: FaultPlan | None) -> R:
    """One attempt at one task (runs in a worker)."""
    timer = fault.arm(key) if fault is not None else None
    result = fn(task)
    if timer is not None:  # the task beat the planned kill: die now, before returning
        timer.cancel()
        _kill_self(*timer.args)
    return result


def _init_worker() -> None:
    # One intra-op thread per worker, as Ray gives its workers: the parallelism is the pool,
    # and torch/onnxruntime results do not depend on which executor ran the task.
    os.environ["OMP_NUM_THREADS"] = "1"


# --- the entry point ------------------------------------------------------------------------
def run_tasks(fn: Callable[[T], R], tasks: Sequence[tuple[str, T]], *, spec: ExecutorSpec,
              on_done: Callable[[str, R], None] | None = None, window: int | None = None,
              fault: FaultPlan | None = None) -> Iterator[R]:
    """Run `fn(task)` for each `(key, task)` and yield the results in the order of `tasks`.

    fn: a module-level function (pickled by reference to the workers); tasks: unique keys
    (a scene id, a log path) with picklable inputs; on_done(key, result): called in the
    calling process as each task finishes, in completion order (progress); window: at most
    this many tasks submitted and not yet yielded (bounds memory; default all at once);
    fault: fault injection (default FaultPlan.from_env()). A task's own exception is raised
    as is; a worker that died more than spec.max_retries times is an ExecutorError.
    """
    spec.validate()
    keys = [key for key, _ in tasks]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ExecutorError(f"duplicate task keys: {', '.join(dup[:5])}")
    fault = fault if fault is not None else FaultPlan.from_env()
    if fault is not None and spec.in_process:
        raise UsageError(f"{FAULT_ENV} needs worker processes (--workers 2 or --executor ray)")
    if window is not None and window < 1:
        raise UsageError(f"window {window}: must be at least 1")
    if spec.in_process or not tasks:
        return _in_process(fn, tasks, on_done)
    if spec.kind == "ray":
        return _ray(import_ray(), fn, tasks, spec=spec, on_done=on_done, window=window,
                    fault=fault)
    return _pool(fn, tasks, spec=spec, on_done=on_done, window=window, fault=fault)


def _in_process(fn: Callable[[T], R], tasks: Sequence[tuple[str, T]],
                on_done: Callable[[str, R], None] | None) -> Iterator[R]:
    for key, task in tasks:
        result = fn(task)
        if on_done is not None:
            on_done(key, result)
        yield result


def _died(key_list: list[str], attempts: int) -> ExecutorError:
    return ExecutorError(f"a worker died {attempts} times while running {', '.join(key_list)}; "
                         "giving up (out of memory? see the system log)")


# --- local process pool ---------------------------------------------------------------------
def _pool(fn: Callable[[T], R], tasks: Sequence[tuple[str, T]], *, spec: ExecutorSpec,
          on_done: Callable[[str, R], None] | None, window: int | None,
          fault: FaultPlan | None) -> Iterator[R]:
    """Spawn pool; a BrokenProcessPool resubmits the unfinished tasks in a fresh pool."""
    n = len(tasks)
    limit = n if window is None else window
    workers = min(spec.workers, n)
    ctx = multiprocessing.get_context("spawn")
    pending = list(range(n))  # submission order, retried tasks first
    pending.reverse()  # pop() from the end
    attempts = [0] * n
    results: dict[int, R] = {}
    inflight: dict[int, cf.Future[R]] = {}
    next_out = 0

    def new_pool() -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                      initializer=_init_worker)

    def finish(i: int, result: R) -> None:
        results[i] = result
        if on_done is not None:
            on_done(tasks[i][0], result)

    pool = new_pool()
    try:
        while next_out < n:
            while pending and len(inflight) + len(results) < limit:
                i = pending.pop()
                attempts[i] += 1
                key, task = tasks[i]
                inflight[i] = pool.submit(_attempt, fn, key, task, fault)
            done, _ = cf.wait(inflight.values(), return_when=cf.FIRST_COMPLETED)
            ready = [i for i, f in inflight.items() if f in done]
            del done  # hold no result longer than `results` does (memory is bounded by window)
            broken = False
            for i in ready:
                try:
                    result = inflight[i].result()
                except BrokenProcessPool:
                    broken = True
                    continue
                del inflight[i]
                finish(i, result)
                del result
            if broken:
                # Every task still in flight died with the pool: collect the ones that
                # finished just before, resubmit the rest in a fresh pool.
                pool.shutdown(wait=True, cancel_futures=True)
                lost = []
                for i, future in sorted(inflight.items()):
                    gone = not future.done() or future.cancelled()
                    err = BrokenProcessPool() if gone else future.exception()
                    if err is None:
                        finish(i, future.result())
                    elif isinstance(err, BrokenProcessPool):
                        lost.append(i)
                    else:
                        raise err
                inflight.clear()
                over = [i for i in lost if attempts[i] > spec.max_retries]
                if over:
                    raise _died([tasks[i][0] for i in over], attempts[over[0]])
                pending.extend(reversed(lost))
                pool = new_pool()
            while next_out in results:
                yield results.pop(next_out)
                next_out += 1
    finally:
        for future in inflight.values():
            future.cancel()
        pool.shutdown(wait=True, cancel_futures=True)


# --- Ray ------------------------------------------------------------------------------------
def import_ray() -> Any:
    """The ray module, or a UsageError naming the install command."""
    try:
        import ray
    except ImportError:
        raise UsageError(f"--executor ray needs Ray: {RAY_INSTALL}") from None
    return ray


def _ray(ray: Any, fn: Callable[[T], R], tasks: Sequence[tuple[str, T]], *,
         spec: ExecutorSpec, on_done: Callable[[str, R], None] | None, window: int | None,
         fault: FaultPlan | None) -> Iterator[R]:
    """Ray tasks (max_retries on worker death); joins a running Ray session if there is one."""
    started = False
    if not ray.is_initialized():
        common = {"log_to_driver": False, "logging_level": logging.WARNING}
        try:
            if spec.ray_address is not None:
                ray.init(address=spec.ray_address, **common)
            else:
                ray.init(num_cpus=spec.workers, include_dashboard=False, **common)
        except (ConnectionError, RuntimeError, ValueError) as err:
            where = spec.ray_address or "this machine"
            raise ExecutorError(f"--executor ray: cannot start Ray on {where}: {err}") from err
        started = True
    remote = ray.remote(_attempt).options(num_cpus=1, max_retries=spec.max_retries,
                                          retry_exceptions=False)
    n = len(tasks)
    limit = n if window is None else window
    refs: dict[Any, int] = {}
    results: dict[int, R] = {}
    submitted = next_out = 0
    try:
        while next_out < n:
            while submitted < n and len(refs) + len(results) < limit:
                key, task = tasks[submitted]
                refs[remote.remote(fn, key, task, fault)] = submitted
                submitted += 1
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                i = refs.pop(ref)
                results[i] = _ray_get(ray, ref, key=tasks[i][0], spec=spec)
                if on_done is not None:
                    on_done(tasks[i][0], results[i])
            while next_out in results:
                yield results.pop(next_out)
                next_out += 1
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def _ray_get(ray: Any, ref: Any, *, key: str, spec: ExecutorSpec) -> Any:
    """ray.get, with the task's own exception raised as is."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as err:
        cause = getattr(err, "cause", None)
        if isinstance(cause, Exception):
            raise cause from None
        raise ExecutorError(f"task {key}: {err}") from err
    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError) as err:
        raise _died([key], spec.max_retries + 1) from err
    except ray.exceptions.RayError as err:
        raise ExecutorError(f"task {key}: {type(err).__name__}: {err}") from err


# --- outputs --------------------------------------------------------------------------------
def check_outputs(expected: Mapping[str, Path], produced: Mapping[str, Path]) -> None:
    """ExecutorError unless every task key produced its expected file, exactly once.

    expected: key -> the file the task must write; produced: key -> the file it reported.
    A file still under its temporary name means a task was lost or is still writing.
    """
    missing = sorted(k for k in expected if k not in produced)
    extra = sorted(k for k in produced if k not in expected)
    wrong = sorted(k for k, p in produced.items() if k in expected
                   and Path(p).resolve() != Path(expected[k]).resolve())
    absent = sorted(k for k, p in expected.items() if not Path(p).is_file())
    partial = sorted(k for k, p in expected.items()
                     if Path(p).with_name(Path(p).name + PARTIAL_SUFFIX).exists())
    problems = [(missing, "no result"), (extra, "unexpected result"),
                (wrong, "wrote another file"), (absent, "file missing"),
                (partial, "a .partial file left over")]
    text = [f"{what} for {', '.join(keys[:5])}{' ...' if len(keys) > 5 else ''}"
            for keys, what in problems if keys]
    if text:
        raise ExecutorError("; ".join(text))


__all__ = ["FAULT_ENV", "KINDS", "RAY_INSTALL", "ExecutorError", "ExecutorSpec", "FaultPlan",
           "check_outputs", "import_ray", "run_tasks"]
