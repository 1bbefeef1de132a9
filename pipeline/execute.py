"""Run independent tasks (one stress path each) on local worker processes or a Dask cluster.

Both back ends call ``fn(*args)`` for every ``key: args`` of ``tasks`` and hand each result to
``on_done(key, result)``
in the calling process as soon as it arrives, so the caller can persist finished work at once and
an interruption loses only the tasks still running. A worker that dies (killed, out of memory) is
replaced and its task run again, up to ``retries`` times; an exception raised *by* a task is not
retried (it is a property of the input, not of the machine) and is re-raised.

A :class:`WorkerPool` keeps the local worker processes from one ``run_tasks`` call to the next:
a spawned worker imports the package and loads the compiled kernels from Numba's cache before its
first task (about 2.5 CPU s each, docs/performance.md), which a pool started per stage paid
once per stage and worker.
"""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Hashable, Mapping


class WorkerLost(RuntimeError):
    """Workers kept dying on the same tasks."""


def exit_with_parent(parent_pid: int, interval: float = 0.5) -> None:
    """Worker initializer: end this worker when the process that started it is gone.

    A run killed with SIGKILL cannot stop its pool; its workers would go on computing paths nobody
    will store (measured: an orphan of a killed test run still alive minutes later). A daemon thread
    polls the parent and exits the worker at once (nothing of a worker is stored but by the parent).
    """
    import threading
    import time

    def watch():
        while True:
            time.sleep(interval)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


class WorkerPool:
    """Local worker processes shared by several :func:`run_tasks` calls; close it when done
    (``with WorkerPool(2) as pool: ...``).

    Workers start on demand (at most ``workers``; spawned, not forked: forking a process that
    holds OpenMP/Numba threads can deadlock the child) and live until :meth:`close`. A pool
    whose worker died is replaced before the next task.
    """

    def __init__(self, workers: int | None = None):
        self.workers = workers or default_workers()
        self._executor: ProcessPoolExecutor | None = None

    def executor(self) -> ProcessPoolExecutor:
        if self._executor is None:
            self._executor = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=exit_with_parent, initargs=(os.getpid(),))
        return self._executor

    def start(self, tasks: int) -> None:
        """Start the workers that ``tasks`` tasks will use now (each imports the package on its
        own), not at the first task."""
        executor = self.executor()
        for future in [executor.submit(os.getpid) for _ in range(min(self.workers, tasks))]:
            future.add_done_callback(lambda f: f.exception())  # a worker lost here shows at the next task

    def close(self, *, cancel: bool = False) -> None:
        """Wait for the running tasks and end the workers (``cancel``: drop the queued tasks)."""
        if self._executor is not None:
            executor, self._executor = self._executor, None
            executor.shutdown(wait=False, cancel_futures=cancel)
            executor.shutdown(wait=True)

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close(cancel=exc[0] is not None)


def run_tasks(fn: Callable, tasks: Mapping[Hashable, tuple], *, on_done: Callable, workers: int | None = None,
              scheduler: str | None = None, retries: int = 2, pool: WorkerPool | None = None) -> None:
    """Run ``fn(*args)`` for each ``key: args`` of ``tasks`` in parallel; see the module docstring.

    The local workers are ``pool``'s (kept after the call), or a pool of ``workers`` for this call.
    """
    if not tasks:
        return
    if scheduler:
        _run_dask(fn, tasks, on_done, scheduler)
    elif pool is not None:
        _run_local(fn, tasks, on_done, pool, retries)
    else:
        with WorkerPool(min(workers or default_workers(), len(tasks))) as own:
            _run_local(fn, tasks, on_done, own, retries)


def _run_local(fn, tasks, on_done, pool: WorkerPool, retries: int):
    pending = list(tasks)
    attempts = {key: 0 for key in tasks}
    idle_losses = 0
    while pending:
        lost = []
        executor = pool.executor()
        try:
            futures = {executor.submit(fn, *tasks[key]): key for key in pending}
        except BrokenProcessPool:  # a worker of the kept pool died while idle: start new ones
            pool.close()
            idle_losses += 1
            if idle_losses > retries:
                raise WorkerLost("the worker processes died before any task; check memory (dmesg) or run "
                                 "with --workers 1") from None
            continue
        try:
            remaining = set(futures)
            while remaining:
                done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                for future in done:
                    key = futures[future]
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        lost.append(key)
                        continue
                    on_done(key, result)
        except BaseException:
            pool.close(cancel=True)
            raise
        if lost:
            pool.close()  # broken: its workers are gone or going; the next round starts new ones
        for key in lost:
            attempts[key] += 1
            if attempts[key] > retries:
                raise WorkerLost(f"task {key!r}: its worker process died {attempts[key]} times; "
                                 "check memory (dmesg) or run with --workers 1")
        pending = lost


def _run_dask(fn, tasks, on_done, scheduler):
    from distributed import Client, as_completed

    with Client(scheduler) as client:
        # The scheduler reruns the tasks of a worker that dies (up to its ``allowed-failures``); Dask's
        # own ``retries`` would also rerun tasks that raised, which is not wanted here.
        futures = {client.submit(fn, *args, key=f"task-{key}-{os.getpid()}", pure=False): key
                   for key, args in tasks.items()}
        try:
            for future in as_completed(futures):
                on_done(futures[future], future.result())
        except BaseException:
            client.cancel(list(futures))
            raise
