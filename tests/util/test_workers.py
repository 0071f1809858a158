"""The worker process: tasks shared between it and this process give the
values in order, a worker that breaks leaves its tasks here, and a board
fit gives the same report with the worker as without it."""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest

from catamap.cli import main
from catamap.util import workers


@pytest.fixture
def enabled(monkeypatch):
    monkeypatch.delenv("CATAMAP_WORKERS", raising=False)
    workers.release()
    workers._POOL[:] = []
    workers.enable()
    yield
    workers.release()
    workers._ENABLED[0] = False
    workers._POOL[:] = []


def test_without_enable_every_task_runs_here():
    batch = workers.Batch()
    for k in range(4):
        batch.add(pow, k, 2)
    assert batch.gather() == [0, 1, 4, 9]
    assert all(t.future is None for t in batch.tasks)


def test_a_worker_still_starting_is_handed_nothing():
    batch = workers.Batch()
    workers._ENABLED[0] = True
    try:
        batch.add(os.getpid)        # starts the worker; this process runs the task meanwhile
        assert batch.gather() == [os.getpid()]
    finally:
        workers.release()
        workers._ENABLED[0] = False
        workers._POOL[:] = []


def test_tasks_are_shared_with_the_worker_and_come_back_in_order(enabled):
    if workers._cores() < 2:
        pytest.skip("one core: no worker")
    _wait_ready()
    one = workers.Batch()
    one.add(os.getpid)                  # an idle, ready worker is handed a task at once
    assert one.gather()[0] != os.getpid()
    batch = workers.Batch()
    batch.add(time.sleep, 0.5)          # the worker's: it is busy meanwhile
    for k in range(5):
        batch.add(pow, k, 2)            # this process takes these from the back
    assert batch.gather() == [None, 0, 1, 4, 9, 16]
    assert batch.tasks[0].where == "worker" and all(t.where == "here" for t in batch.tasks[1:])


def test_work_that_idle_adds_runs_in_the_same_gather(enabled):
    # the boards' asphere: its left-out refits are queued once the worker hands it back
    if workers._cores() < 2:
        pytest.skip("one core: no worker")
    _wait_ready()
    batch = workers.Batch()
    first = batch.add(_slow_square, 3)
    batch.add(pow, 2, 2)
    added = []

    def follow():
        if not added:
            added.append(batch.add(pow, batch.value(first), 2))

    values = batch.gather(idle=follow)
    assert batch.tasks[first].where == "worker"
    assert added == [2] and values == [9, 4, 81]


def test_idle_is_not_run_without_the_worker():
    batch = workers.Batch()
    batch.add(pow, 3, 2)
    assert batch.gather(idle=lambda: pytest.fail("idle with no worker")) == [9]


def _slow_square(x):
    time.sleep(0.3)
    return x * x


def test_a_broken_worker_leaves_its_tasks_here(enabled, monkeypatch):
    class Broken:
        def submit(self, fn, *args):
            f = Future()
            f.set_running_or_notify_cancel()     # already taken: cannot be cancelled
            f.set_exception(BrokenProcessPool("killed"))
            return f

        def shutdown(self, wait=True, cancel_futures=False):
            pass

    monkeypatch.setattr(workers, "_POOL", [Broken()])
    monkeypatch.setattr(workers, "_READY", [True])
    batch = workers.Batch()
    for k in range(3):
        batch.add(pow, 2, k)
    assert batch.gather() == [1, 2, 4]
    assert workers._POOL == [None]       # dropped: later batches run here


def test_no_worker_when_switched_off(enabled, monkeypatch):
    monkeypatch.setenv("CATAMAP_WORKERS", "0")
    workers._POOL[:] = []
    batch = workers.Batch()
    batch.add(os.getpid)
    assert batch.gather() == [os.getpid()] and workers._POOL == [None]


def _wait_ready() -> None:
    workers.warm()
    deadline = time.monotonic() + 60
    while not (workers._READY and workers._READY[0]) and time.monotonic() < deadline:
        time.sleep(0.05)


def _report(tmp_path: Path, corners: Path, name: str) -> dict:
    out = tmp_path / name
    assert main(["boards", "--corners", str(corners), "--base", "reference", "-o", str(out / "o.yaml"),
                 "--json", str(out / "r.json")]) == 0
    doc = json.loads((out / "r.json").read_text())
    for d in (doc, doc.get("opencv_omnidir", {})):
        d.pop("time_s", None)
    return doc


def test_a_board_fit_is_the_same_with_the_worker(tmp_path, monkeypatch):
    assert main(["render-boards", "knocked", "--board", "7x11", "--square-mm", "30", "--count", "6",
                 "--seed", "5", "-o", str(tmp_path / "set")]) == 0
    corners = tmp_path / "set" / "corners.json"
    alone = _report(tmp_path, corners, "alone")
    workers._POOL[:] = []
    workers.enable()
    there = []
    gather = workers.Batch.gather

    def counted(self, *args, **kwargs):
        values = gather(self, *args, **kwargs)
        there.extend(t for t in self.tasks if t.future is not None and not t.future.cancelled())
        return values

    monkeypatch.setattr(workers.Batch, "gather", counted)
    _wait_ready()
    try:
        shared = _report(tmp_path, corners, "shared")
    finally:
        workers.release()
        workers._ENABLED[0] = False
        workers._POOL[:] = []
    assert shared == alone
    if workers._cores() >= 2:
        assert there        # the worker took part


def test_idle_work_runs_while_the_worker_still_has_a_task(enabled):
    if workers._cores() < 2:
        pytest.skip("one core: no worker")
    _wait_ready()
    batch = workers.Batch()
    batch.add(time.sleep, 1.0)          # handed to the worker at once
    batch.add(pow, 2, 3)                # this process's
    seen = []
    assert batch.gather(idle=lambda: seen.append((batch.done(0), batch.done(1), batch.value(1)))) == [None, 8]
    assert seen == [(False, True, 8)]
