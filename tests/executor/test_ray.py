"""`--executor ray` against the local executor on a small cohort: the same logs byte for byte,
and a worker killed mid-task still gives every log exactly once, for both executors.

One Ray session (2 CPUs, no dashboard) serves the whole module: starting Ray takes seconds.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import pytest

from frtools.executor import FAULT_ENV, ExecutorError, ExecutorSpec, FaultPlan, run_tasks
from frtools.sim.record import RecordConfig, record_cohort

ray = pytest.importorskip("ray")

SCENES = (0, 3)
KEYS = ["demo-val-0000", "demo-val-0001", "demo-val-0002"]


@pytest.fixture(scope="module")
def ray_session():
    """Ray on this machine for the module; run_tasks joins it instead of starting its own."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING)
    yield ray
    ray.shutdown()


def _config(out_dir: Path, executor: str) -> RecordConfig:
    # The base robot without depth frames: about 0.3 s a scene, and still every sample topic.
    return RecordConfig(cohort="demo", split="val", out_dir=out_dir, robot="base",
                        scenes=SCENES, workers=2, seed=5, executor=executor, depth=False)


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def local_logs(tmp_path_factory) -> dict[str, str]:
    """The reference: the local process pool's logs of the small cohort."""
    out = tmp_path_factory.mktemp("local")
    summary = record_cohort(_config(out, "local"), progress=False)
    assert [r.scene_id for r in summary.records] == KEYS
    return _digests(out)


def test_ray_records_the_same_logs_byte_for_byte(ray_session, local_logs, tmp_path) -> None:
    summary = record_cohort(_config(tmp_path, "ray"), progress=False)
    assert [r.scene_id for r in summary.records] == KEYS
    assert [r.path for r in summary.records] == [tmp_path / f"{k}__goal_seek.mcap"
                                                 for k in KEYS]
    assert _digests(tmp_path) == local_logs
    assert len(local_logs) == 3


@pytest.mark.parametrize("executor", ["local", "ray"])
def test_a_worker_killed_mid_task_still_gives_every_log_once(executor, local_logs, tmp_path,
                                                             monkeypatch, request) -> None:
    if executor == "ray":
        request.getfixturevalue("ray_session")
    out, markers = tmp_path / "logs", tmp_path / "markers"
    out.mkdir()
    # What an earlier crash leaves behind: the retried task must replace it.
    (out / "demo-val-0001__goal_seek.mcap.partial").write_bytes(b"half a log")
    # A task takes 0.3-0.6 s; the kill comes 0.15 s into its first attempt. (The local pool
    # loses every task in flight with it, Ray only the killed worker's.)
    monkeypatch.setenv(FAULT_ENV, f"{markers}:demo-val-0001@0.15")
    summary = record_cohort(_config(out, executor), progress=False)
    assert sorted(p.name for p in markers.iterdir()) == ["demo-val-0001.armed",
                                                         "demo-val-0001.killed"]
    assert [r.scene_id for r in summary.records] == KEYS
    assert _digests(out) == local_logs  # three logs, no .partial, identical to a clean run


def test_a_ray_task_dying_past_max_retries_is_a_clear_error(ray_session, tmp_path) -> None:
    fault = FaultPlan(marker_dir=tmp_path, keys=frozenset({"b"}))
    spec = ExecutorSpec(kind="ray", workers=2, max_retries=0)
    with pytest.raises(ExecutorError, match="a worker died 1 times while running b"):
        list(run_tasks(abs, [("a", -1), ("b", -2)], spec=spec, fault=fault))


def test_a_task_error_on_ray_is_raised_as_itself(ray_session) -> None:
    with pytest.raises(TypeError, match="bad operand type for abs"):
        list(run_tasks(abs, [("a", "text")], spec=ExecutorSpec(kind="ray", workers=1)))
