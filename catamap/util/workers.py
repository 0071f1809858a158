"""Independent tasks shared with one worker process on the machine's other
core: the worker takes them from the front of the batch, this process from
the back, so the two meet wherever the work balances.

The worker is a fresh interpreter (spawned: the compiled kernels' GNU
OpenMP runtime is not fork-safe), started once per process and kept. A
task gives the same result wherever it runs (the fits run their kernels on
one thread). A worker that cannot start or dies leaves its tasks to this
process; ``CATAMAP_WORKERS=0`` (or a single core) runs everything here.

The worker is used only once :func:`enable` is called, as the command
line does: a spawned interpreter re-imports the parent's main script, which
a user's script without a ``__main__`` guard would run again.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

_POOL: list = []          # the executor once made; [None] when there is none to have
_ENABLED: list = [False]


def enable() -> None:
    """Let batches use the worker process (the command line's entry does)."""
    _ENABLED[0] = True


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:      # not on Linux
        return os.cpu_count() or 1


def _pool():
    if not _ENABLED[0]:
        return None
    if not _POOL:
        pool = None
        if os.environ.get("CATAMAP_WORKERS", "1") != "0" and _cores() >= 2:
            import multiprocessing  # deferred: only a command that enabled the worker needs it
            from concurrent.futures import ProcessPoolExecutor  # deferred: as above

            pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
        _POOL.append(pool)
    return _POOL[0]


def release() -> None:
    """Let the worker exit now, beside this process's remaining work,
    rather than at interpreter exit (a command with no more batches)."""
    if _POOL and _POOL[0] is not None:
        _POOL[0].shutdown(wait=False)
        _POOL[:] = []


def _drop_pool() -> None:
    if _POOL and _POOL[0] is not None:
        _POOL[0].shutdown(wait=False, cancel_futures=True)
    _POOL[:] = [None]


def warm(fn: Callable[[], Any]) -> None:
    """Start the worker now and have it run ``fn`` (a module-level function
    that imports and compiles what its tasks need), so that its start-up
    overlaps this process's own work."""
    pool = _pool()
    if pool is not None:
        try:
            pool.submit(fn)
        except Exception:       # noqa: BLE001 - a worker that cannot start: the tasks run here
            _drop_pool()


class _Task:
    __slots__ = ("fn", "args", "future", "value", "done")

    def __init__(self, fn, args):
        self.fn, self.args, self.future, self.value, self.done = fn, args, None, None, False

    def run_here(self) -> None:
        self.value, self.done = self.fn(*self.args), True


class Batch:
    """Tasks handed to the worker as they are added; :meth:`gather` runs
    what the worker has not started, from the back, and collects the rest.

    ``fn`` must be a module-level function and its arguments picklable.
    """

    def __init__(self) -> None:
        self.tasks: list[_Task] = []

    def add(self, fn: Callable[..., Any], *args: Any) -> int:
        """Queue ``fn(*args)``; returns its index in :meth:`gather`'s list."""
        task = _Task(fn, args)
        pool = _pool()
        if pool is not None:
            try:
                task.future = pool.submit(fn, *args)
            except Exception:       # noqa: BLE001 - a broken worker: this task runs here
                _drop_pool()
        self.tasks.append(task)
        return len(self.tasks) - 1

    def gather(self) -> list[Any]:
        """Every task's value, in the order added."""
        from concurrent.futures.process import BrokenProcessPool  # deferred: as multiprocessing above

        for task in reversed(self.tasks):
            if task.future is None or task.future.cancel():
                task.run_here()
        for task in self.tasks:
            if task.done:
                continue
            try:
                task.value, task.done = task.future.result(), True
            except BrokenProcessPool:       # the worker died: what it had runs here
                _drop_pool()
                task.run_here()
        return [t.value for t in self.tasks]
