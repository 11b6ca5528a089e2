"""What a Dask worker runs: one episode per task, sent to a child process of its own (never run in the worker).

A Dask worker process is daemonic (it may not have multiprocessing children) and multi-threaded
(forking it is unsafe), and a reference may crash the interpreter or block: so no episode runs
in the worker's own process.  :class:`Preload` (a Dask worker plugin) starts, when the worker
starts (or the sweep joins it), one :class:`~workbench.worker.WorkerProcess` per worker thread,
serving :mod:`workbench.sweep.server`: a fresh interpreter that imports the simulator, loads the
compiled kernels and constructs every reference of the sweep once, while the worker goes on.

:func:`run_episode` (the task) sends its episode to an idle child of its worker and waits, under
the episode's time limit, for the result: an episode that finished (``ok``, ``diverged``,
``singular``) is a function of its key and may be cached; one whose reference raised
(``failed``) may not be (a missing artefact the user may add).  A child that dies makes its
episode ``crashed`` (the reason says ``exit code N`` or ``killed by SIGNAME``); one past the limit
is killed and its episode is ``timeout``; neither is cached (it runs again next time), and the
next episode gets a new child.
"""

from __future__ import annotations

import logging
import math
import os
import queue
import socket
import threading
from dataclasses import replace
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from workbench.sweep.server import SERVER
from workbench.worker import DIED, FINISHED, TIMEOUT, Outcome, WorkerProcess

#: statuses of an episode that ran to its end or stopped on its own (deterministic given the key)
CACHEABLE = ("ok", "diverged", "singular")
#: the loggers of Dask a quiet (local) worker silences
DASK_LOGGERS = ("distributed", "tornado", "bokeh", "asyncio")


class _Pool:
    """This worker process's episode children: one per worker thread, each serving one task at a time."""

    def __init__(self, specs: tuple[str, ...], size: int) -> None:
        from workbench.sweep.server import Setup

        self.setup = Setup(tuple(specs), warm=True, construct=True)
        self.idle: queue.SimpleQueue[WorkerProcess] = queue.SimpleQueue()
        self.all: list[WorkerProcess] = []
        self.lock = threading.Lock()
        for _ in range(max(1, size)):
            child = WorkerProcess(SERVER, self.setup)
            try:
                child.start()  # it sets itself up while the worker joins the sweep
            except OSError:  # the first task reports it
                pass
            self.all.append(child)
            self.idle.put(child)

    def take(self) -> WorkerProcess:
        try:
            return self.idle.get_nowait()
        except queue.Empty:  # more tasks at once than threads were counted: one more child
            with self.lock:
                child = WorkerProcess(SERVER, self.setup)
                self.all.append(child)
            return child

    def give(self, child: WorkerProcess) -> None:
        self.idle.put(child)

    def stop(self) -> None:
        for child in list(self.all):
            child.stop(grace_s=1.0)


_POOL: _Pool | None = None
_POOL_LOCK = threading.Lock()


def _pool(specs: tuple[str, ...] = (), size: int = 1) -> _Pool:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = _Pool(specs, size)
        return _POOL


def start_pool(specs: tuple[str, ...], size: int) -> None:
    """(Re)start this process's episode children for a sweep of ``specs`` (a new sweep: new children, so that
    a long-lived worker of a cluster given by address never keeps references constructed from older files)."""
    global _POOL
    with _POOL_LOCK:
        old, _POOL = _POOL, None
    if old is not None:
        old.stop()
    _pool(specs, size)


def preload(specs: tuple[str, ...] = (), size: int = 1) -> None:
    """Start this process's episode children for ``specs`` and wait until they are set up (the plugin's
    setup without the wait; for running :func:`run_episode` outside Dask, e.g. ``benchmarks/sweep.py``)."""
    start_pool(specs, size)
    for child in _pool().all:
        child.ready()


def stop_pool() -> None:
    """Stop this process's episode children."""
    global _POOL
    with _POOL_LOCK:
        old, _POOL = _POOL, None
    if old is not None:
        old.stop()


class Preload(WorkerPlugin):
    """Dask worker plugin: start the episode children of a sweep of ``specs`` when a worker starts (or joins).

    ``quiet``: silence Dask's loggers in the worker (the sweep's own local workers: their shutdown
    must not print heartbeat errors; a cluster given by address keeps its logging).
    """

    name = "workbench-sweep-preload"

    def __init__(self, specs: tuple[str, ...], quiet: bool = False) -> None:
        self.specs = tuple(specs)
        self.quiet = quiet

    def setup(self, worker: Any) -> None:
        if self.quiet:
            for name in DASK_LOGGERS:
                logging.getLogger(name).setLevel(logging.CRITICAL + 1)
        threads = getattr(getattr(worker, "state", None), "nthreads", None) or getattr(worker, "nthreads", 1)
        start_pool(self.specs, int(threads or 1))

    def teardown(self, worker: Any) -> None:
        stop_pool()


def outcome_metrics(outcome: Outcome) -> tuple[str, str] | None:
    """``(status, reason)`` of an episode whose child did not answer (``None`` where it did)."""
    where = " while it was starting" if outcome.starting else ""
    if outcome.end == DIED:
        return "crashed", f"its process died{where} ({outcome.detail})"
    if outcome.end == TIMEOUT:
        return "timeout", f"{outcome.detail}{where}"
    if outcome.end != FINISHED:
        return "failed", f"the sweep's child could not run it: {outcome.detail}"
    return None


def run_episode(spec: str, name: str, scenario: dict[str, Any], limit_s: float = math.inf) -> dict[str, Any]:
    """Run one episode of reference ``spec`` on ``scenario`` (``Scenario.to_dict``) in a child, within ``limit_s``.

    Returns ``{"metrics": EpisodeMetrics.to_dict(), "cacheable": bool, "ran_on": "host:pid", "process": pid}``
    (``ran_on``: this Dask worker; ``process``: the child that ran it).  A child that died gives status
    ``crashed``, one past the limit ``timeout``, with the exit code, the signal or the limit in the reason.
    """
    from workbench.sweep.server import RunEpisode

    pool = _pool()
    child = pool.take()
    try:
        outcome = child.run(RunEpisode(spec, name, scenario), limit_s)
        if outcome.end == DIED and outcome.starting and child.setup.construct:
            # it died constructing the references up front: the next child constructs each on its first episode,
            # so that the one that kills its process takes only its own episodes with it
            child.setup = replace(child.setup, construct=False)
    finally:
        pool.give(child)
    ran_on = f"{socket.gethostname()}:{os.getpid()}"
    ended = outcome_metrics(outcome)
    if ended is None:
        return {**outcome.value, "ran_on": ran_on, "process": outcome.pid}
    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.paper import PAPER_AMPLITUDE
    from workbench.scenario import Scenario

    status, reason = ended
    m = EpisodeMetrics.failed(name, Scenario.from_dict(scenario), status, reason, PAPER_AMPLITUDE)
    return {"metrics": m.to_dict(), "cacheable": False, "ran_on": ran_on, "process": outcome.pid}
