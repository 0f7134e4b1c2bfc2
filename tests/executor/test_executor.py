"""frtools.executor without Ray: task order, worker-death retries and their limit, the output
check, fault-plan parsing, and the one-line error when Ray is not installed."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from frtools.cli import main
from frtools.errors import UsageError
from frtools.executor import (
    FAULT_ENV,
    ExecutorError,
    ExecutorSpec,
    FaultPlan,
    check_outputs,
    run_tasks,
)

TASKS = [(f"task-{i}", -i) for i in range(6)]
POOL = ExecutorSpec(kind="local", workers=2)


def test_results_come_in_task_order_and_every_task_reports_once() -> None:
    finished: list[str] = []
    out = list(run_tasks(abs, TASKS, spec=POOL, window=3,
                         on_done=lambda key, _result: finished.append(key)))
    assert out == [0, 1, 2, 3, 4, 5]
    assert sorted(finished) == [key for key, _ in TASKS]


def test_a_pool_worker_killed_twice_is_retried_and_the_run_completes(tmp_path) -> None:
    fault = FaultPlan(marker_dir=tmp_path, keys=frozenset({"task-1", "task-4"}))
    out = list(run_tasks(abs, TASKS, spec=POOL, window=4, fault=fault))
    assert out == [0, 1, 2, 3, 4, 5]
    assert sorted(p.name for p in tmp_path.glob("*.killed")) == ["task-1.killed",
                                                                 "task-4.killed"]


def test_a_worker_that_dies_more_than_max_retries_is_a_clear_error(tmp_path) -> None:
    fault = FaultPlan(marker_dir=tmp_path, keys=frozenset({"task-2"}))
    spec = ExecutorSpec(kind="local", workers=2, max_retries=0)
    with pytest.raises(ExecutorError, match=r"a worker died 1 times while running .*task-2"):
        list(run_tasks(abs, TASKS, spec=spec, fault=fault))


def test_duplicate_keys_and_bad_specs_are_refused() -> None:
    with pytest.raises(ExecutorError, match="duplicate task keys: a"):
        run_tasks(abs, [("a", 1), ("a", 2)], spec=POOL)
    with pytest.raises(UsageError, match="--executor 'dask': expected one of local, ray"):
        run_tasks(abs, TASKS, spec=ExecutorSpec(kind="dask"))
    with pytest.raises(UsageError, match="--ray-address needs --executor ray"):
        run_tasks(abs, TASKS, spec=ExecutorSpec(ray_address="auto"))
    with pytest.raises(UsageError, match=f"{FAULT_ENV} needs worker processes"):
        run_tasks(abs, TASKS, spec=ExecutorSpec(), fault=FaultPlan(Path("x"), frozenset()))


def test_fault_plan_reads_the_environment(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv(FAULT_ENV, f"{tmp_path}:demo-val-0001,demo-val-0002@0.25")
    assert FaultPlan.from_env() == FaultPlan(
        marker_dir=tmp_path, keys=frozenset({"demo-val-0001", "demo-val-0002"}), delay_s=0.25)
    monkeypatch.setenv(FAULT_ENV, "nokeys")
    with pytest.raises(UsageError, match=r"expected MARKER_DIR:KEY\[,KEY\.\.\.\]\[@DELAY_S\]"):
        FaultPlan.from_env()
    monkeypatch.delenv(FAULT_ENV)
    assert FaultPlan.from_env() is None


def test_check_outputs_names_missing_and_partial_files(tmp_path) -> None:
    good, gone, half = (tmp_path / f"{k}.mcap" for k in ("a", "b", "c"))
    good.write_bytes(b"x")
    half.write_bytes(b"x")
    (tmp_path / "c.mcap.partial").write_bytes(b"")
    check_outputs({"a": good}, {"a": good})
    with pytest.raises(ExecutorError) as err:
        check_outputs({"a": good, "b": gone, "c": half}, {"a": good, "c": half, "d": good})
    assert str(err.value) == ("no result for b; unexpected result for d; file missing for b; "
                              "a .partial file left over for c")


def test_record_without_ray_installed_names_the_install_command(monkeypatch, tmp_path,
                                                                capsys) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    code = main(["record", "--cohort", "demo", "--split", "val", "--robot", "base",
                 "--scenes", "0:1", "--out", str(tmp_path), "--executor", "ray"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err == "frtools: error: --executor ray needs Ray: pip install -e '.[ray]'"
    assert not list(tmp_path.glob("*.mcap"))


@pytest.mark.parametrize("command", ["record", "build-dataset"])
def test_help_lists_the_executor_options(command, capsys) -> None:
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert "--executor" in out
    assert "--ray-address" in out
