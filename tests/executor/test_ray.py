"""`--executor ray` against the local executor on a small cohort: the same logs and the same
dataset byte for byte, and a worker killed mid-task still gives every log exactly once (and the
same dataset), for both executors.

One Ray session (2 CPUs, no dashboard) serves the whole module: starting Ray takes seconds.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import pytest

from frtools.dataset.build import build_dataset
from frtools.dataset.options import BuildOptions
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
    """relative path -> sha256 of every file under `folder`."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def logs_dir(tmp_path_factory) -> Path:
    """The reference: the local process pool's logs of the small cohort."""
    out = tmp_path_factory.mktemp("local")
    summary = record_cohort(_config(out, "local"), progress=False)
    assert [r.scene_id for r in summary.records] == KEYS
    return out


@pytest.fixture(scope="module")
def local_logs(logs_dir) -> dict[str, str]:
    return _digests(logs_dir)


def _build(logs: Path, out: Path, executor: str) -> dict[str, str]:
    manifest = build_dataset(BuildOptions(out=out, train=logs, samples_per_log=40, seed=2,
                                          workers=2, executor=executor))
    assert manifest.splits["train"].labels.samples == 3 * 40
    return _digests(out)


@pytest.fixture(scope="module")
def local_dataset(logs_dir, tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The local pool's dataset of the reference logs, and where it was built (the output path
    is part of dataset.json, so every build of a test goes to the same place)."""
    out = tmp_path_factory.mktemp("dataset") / "ds"
    return out, _build(logs_dir, out, "local")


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


def test_ray_builds_the_same_dataset_byte_for_byte(ray_session, logs_dir, local_dataset) -> None:
    out, reference = local_dataset
    assert {"dataset.json", "train/part-00000.parquet"} <= set(reference)
    assert _build(logs_dir, out, "ray") == reference


@pytest.mark.parametrize("executor", ["local", "ray"])
def test_a_worker_killed_while_reading_a_log_still_gives_the_same_dataset(
        executor, logs_dir, local_dataset, tmp_path, monkeypatch, request) -> None:
    if executor == "ray":
        request.getfixturevalue("ray_session")
    out, reference = local_dataset
    monkeypatch.setenv(FAULT_ENV, f"{tmp_path}:demo-val-0001__goal_seek.mcap")
    assert _build(logs_dir, out, executor) == reference
    assert (tmp_path / "demo-val-0001__goal_seek.mcap.killed").is_file()
