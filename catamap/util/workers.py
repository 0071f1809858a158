"""Independent tasks shared with one worker process on the machine's other
core: the worker is handed them one at a time from the front of the newest
open batch (the one this process waits on), and only once it has warmed;
this process takes them from the back, so the two meet wherever the work
balances and this process never waits on a worker still starting.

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
import threading
from collections.abc import Callable
from contextlib import contextmanager
from typing import Any

_POOL: list = []          # the executor once made; [None] when there is none to have
_ENABLED: list = [False]
_READY: list = []          # [False] while the worker starts, [True] once it has warmed
_LOCK = threading.RLock()
_OPEN: list = []           # the batches not yet gathered, oldest first
_WITH_WORKER: list = []    # the one task the worker has, if any


def enable() -> None:
    """Let batches use the worker process (the command line's entry does)."""
    _ENABLED[0] = True


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:      # not on Linux
        return os.cpu_count() or 1


def _one_thread() -> None:
    # the worker's kernels on one thread: two processes of two threads each on two cores spin-wait
    os.environ["NUMBA_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"
    # its exit without the interpreter's tear-down (part of the half second the command's exit waited
    # on): multiprocessing has released what it holds before the interpreter's exit handlers run
    import atexit  # deferred: the worker's only

    atexit.register(os._exit, 0)


def _pool():
    if not _ENABLED[0]:
        return None
    if not _POOL:
        pool = None
        if os.environ.get("CATAMAP_WORKERS", "1") != "0" and _cores() >= 2:
            import multiprocessing  # deferred: only a command that enabled the worker needs it
            from concurrent.futures import ProcessPoolExecutor  # deferred: as above

            pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                       initializer=_one_thread)
        _POOL.append(pool)
    return _POOL[0]


def release() -> None:
    """Let the worker exit now, beside this process's remaining work,
    rather than at interpreter exit (a command with no more batches)."""
    pool = _POOL[0] if _POOL else None
    _POOL[:], _READY[:], _WITH_WORKER[:] = [], [], []
    if pool is not None:
        pool.shutdown(wait=False)


def _drop_pool() -> None:
    # marked gone first: the futures it cancels call _feed, which must not submit to it again
    pool = _POOL[0] if _POOL else None
    _POOL[:], _READY[:], _WITH_WORKER[:] = [None], [], []
    if pool is not None:
        pool.shutdown(wait=False, cancel_futures=True)


def warm(fn: Callable[[], Any] = os.getpid) -> None:
    """Start the worker now and have it run ``fn`` (a module-level function
    that imports and compiles what its tasks need), so that its start-up
    overlaps this process's own work.  The worker is handed tasks only
    once ``fn`` has returned: this process never waits on one still
    starting."""
    pool = _pool()
    if pool is None or _READY:
        return
    try:
        future = pool.submit(fn)
    except Exception:       # noqa: BLE001 - a worker that cannot start: the tasks run here
        _drop_pool()
        return
    _READY.append(False)
    future.add_done_callback(_ready)


def _ready(future) -> None:
    with _LOCK:
        if _READY and future.exception() is None:
            _READY[0] = True
    _feed()


def value_or_message(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, or the message of the ValueError that stopped it: a
    task whose failure is an answer (a field that explains nothing), which
    crosses back from the worker whatever the error's type."""
    try:
        return fn(*args)
    except ValueError as exc:
        return str(exc)


@contextmanager
def _one_thread_here(shared: bool):
    """This process's kernels on one thread while the worker works beside it."""
    if not shared:
        yield
        return
    from catamap.util.jit import get_num_threads, set_num_threads  # deferred: numba, loaded by the tasks already

    old = get_num_threads()
    set_num_threads(1)
    try:
        yield
    finally:
        set_num_threads(old)


class _Task:
    __slots__ = ("fn", "args", "kwargs", "where", "future", "value")

    def __init__(self, fn, args, kwargs):
        self.fn, self.args, self.kwargs, self.where, self.future, self.value = fn, args, kwargs, None, None, None

    def run_here(self) -> None:
        self.value, self.where = self.fn(*self.args, **self.kwargs), "here"


def _feed(done=None) -> None:
    """Hand the worker its next task, if it has none: the first that no one
    has taken in the newest open batch that has one (the newest is the one
    this process waits on).  Called again as each task finishes."""
    with _LOCK:
        if done is not None and _WITH_WORKER and _WITH_WORKER[0].future is done:
            _WITH_WORKER.clear()
        pool = _pool()
        if pool is None or _WITH_WORKER or not (_READY and _READY[0]):
            return
        task = next((t for b in reversed(_OPEN) for t in b.tasks if t.where is None), None)
        if task is None:
            return
        try:
            task.future = pool.submit(task.fn, *task.args, **task.kwargs)
        except Exception:       # noqa: BLE001 - a broken worker: the tasks run here
            _drop_pool()
            return
        task.where = "worker"
        _WITH_WORKER.append(task)
    task.future.add_done_callback(_feed)


class Batch:
    """Tasks shared with the worker: it is handed one at a time, from the
    front, each time it finishes one; :meth:`gather` runs the others here,
    from the back, then collects the worker's.

    ``fn`` must be a module-level function and its arguments picklable.
    """

    def __init__(self) -> None:
        self.tasks: list[_Task] = []

    def add(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> int:
        """Queue ``fn(*args, **kwargs)``; returns its index in :meth:`gather`'s list."""
        with _LOCK:
            if self not in _OPEN:
                _OPEN.append(self)
            self.tasks.append(_Task(fn, args, kwargs))
        warm()      # the worker starts now if nothing warmed it
        _feed()
        return len(self.tasks) - 1

    def _take_last(self) -> _Task | None:
        with _LOCK:
            task = next((t for t in reversed(self.tasks) if t.where is None), None)
            if task is not None:
                task.where = "taken"
            return task

    def done(self, index: int) -> bool:
        """Whether task ``index`` has its value (here or from the worker)."""
        t = self.tasks[index]
        return t.where == "here" or (t.where == "worker" and t.future.done())

    def value(self, index: int) -> Any:
        """Task ``index``'s value, once :meth:`done`."""
        t = self.tasks[index]
        return t.value if t.where == "here" else t.future.result()

    def gather(self, idle: Callable[[], None] | None = None) -> list[Any]:
        """Every task's value, in the order added; ``idle()`` is run here
        when only the worker's tasks are left (speculative work that stops
        itself once it sees their values, :meth:`done` and :meth:`value`;
        or work that follows from them, which it adds to this batch and
        which then runs here and there like the rest)."""
        from concurrent.futures.process import BrokenProcessPool  # deferred: as multiprocessing above

        try:
            with _one_thread_here(_pool() is not None):
                while True:
                    while (task := self._take_last()) is not None:
                        task.run_here()
                    if idle is None or not any(t.where == "worker" and not t.future.done() for t in self.tasks):
                        break
                    idle()
                    if not any(t.where is None for t in self.tasks):
                        break
            for task in self.tasks:
                if task.where != "worker":
                    continue
                try:
                    task.value = task.future.result()
                except BrokenProcessPool:       # the worker died: its task runs here, the others did
                    _drop_pool()
                    task.run_here()
        finally:
            with _LOCK:
                if self in _OPEN:
                    _OPEN.remove(self)
        return [t.value for t in self.tasks]
