"""Parallel task execution: local processes and a Dask LocalCluster give the same results; a dying
worker's task is run again; a task's own error is raised, not retried."""
import os
from pathlib import Path

import pytest

from pipeline.execute import WorkerLost, run_tasks


def square(item):
    return item * item, os.getpid()


def die_once(item):
    marker = Path(os.environ["DIE_ONCE_DIR"]) / f"{item}.died"
    if item == 2 and not marker.exists():
        marker.write_text("x")
        os._exit(9)  # a worker killed mid-task
    return item * 10


def always_die(item):
    os._exit(9)


def fail(item):
    raise ValueError(f"bad input {item}")


def collect(fn, items, **kw):
    results = {}
    run_tasks(fn, {item: (item,) for item in items}, on_done=lambda item, r: results.__setitem__(item, r), **kw)
    return results


def test_local_processes_run_every_task():
    results = collect(square, range(5), workers=2)
    assert {k: v[0] for k, v in results.items()} == {i: i * i for i in range(5)}
    assert os.getpid() not in {v[1] for v in results.values()}


def test_dead_worker_task_is_rerun(tmp_path, monkeypatch):
    monkeypatch.setenv("DIE_ONCE_DIR", str(tmp_path))
    assert collect(die_once, [1, 2, 3], workers=2) == {1: 10, 2: 20, 3: 30}
    assert (tmp_path / "2.died").exists()


def test_worker_dying_every_time_is_reported():
    with pytest.raises(WorkerLost, match="worker process died 2 times"):
        collect(always_die, [1], workers=1, retries=1)


def test_task_error_is_raised_not_retried():
    with pytest.raises(ValueError, match="bad input 1"):
        collect(fail, [1], workers=1)


def test_dask_local_cluster_equals_local_processes():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = collect(square, range(5), scheduler=cluster.scheduler_address)
    local = collect(square, range(5), workers=2)
    assert {k: v[0] for k, v in remote.items()} == {k: v[0] for k, v in local.items()}


def sleep_and_report(path):
    Path(path).write_text(str(os.getpid()))
    import time
    time.sleep(120)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split()[2] == "Z")


def test_workers_of_a_killed_run_exit(tmp_path):
    # SIGKILL the process that owns the pool: its busy worker must not live on as an orphan.
    import signal
    import subprocess
    import sys
    import time

    marker = tmp_path / "worker.pid"
    code = ("import sys; sys.path.insert(0, %r)\n"
            "from pipeline.execute import run_tasks\n"
            "from test_pipeline_execute import sleep_and_report\n"
            "run_tasks(sleep_and_report, {0: (%r,)}, on_done=lambda k, r: None, workers=1)\n"
            % (str(Path(__file__).parent), str(marker)))
    parent = subprocess.Popen([sys.executable, "-c", code])
    for _ in range(300):
        if marker.exists() and marker.read_text():
            break
        time.sleep(0.1)
    worker = int(marker.read_text())
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    for _ in range(100):
        if not _alive(worker):
            break
        time.sleep(0.1)
    assert not _alive(worker)


def test_a_kept_pool_serves_several_calls_and_replaces_a_worker_killed_while_idle():
    import signal
    import time

    from pipeline.execute import WorkerPool

    with WorkerPool(1) as pool:
        first = collect(square, [1, 2], pool=pool)
        second = collect(square, [3], pool=pool)
        assert {v[1] for v in first.values()} == {v[1] for v in second.values()}  # the same worker
        os.kill(second[3][1], signal.SIGKILL)
        time.sleep(0.5)  # the pool notices the death between the calls
        third = collect(square, [4, 5], pool=pool)
    assert {k: v[0] for k, v in third.items()} == {4: 16, 5: 25}
    assert third[4][1] != second[3][1]
