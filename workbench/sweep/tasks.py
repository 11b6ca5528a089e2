"""What a Dask worker runs: one episode per task, on a process that imported and constructed once.

A worker process (a local one of a ``LocalCluster`` or one of any cluster given by address)
loads the heavy modules once, when :class:`Preload` (a Dask worker plugin) sets it up: the
simulator and the metrics, the compiled kernels (a few closed-loop steps, which also load
numba's cache), and every reference of the sweep, constructed once into a module-level table
(:data:`_MADE`): a policy is loaded once per process, and each episode gets a deep copy of
the untouched instance (:func:`workbench.compare.children.fresh_reference`).

:func:`run_episode` returns the episode's metrics (``EpisodeMetrics.to_dict``) and whether
the result may be cached: an episode that finished (``ok``, ``diverged``, ``singular``) is a
function of its key; one whose reference raised (``failed``) may not be (a missing artefact
the user may add), so it is run again next time.
"""

from __future__ import annotations

import sys
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from workbench.compare.children import fresh_reference, one_line
from workbench.paper import PAPER_AMPLITUDE
from workbench.scenario import Scenario

#: this process's references, constructed once per spec (``fresh_reference``'s table)
_MADE: dict[str, Any] = {}
#: statuses of an episode that ran to its end or stopped on its own (deterministic given the key)
CACHEABLE = ("ok", "diverged", "singular")


def preload(specs: tuple[str, ...] = ()) -> None:
    """Import the simulator and the metrics, load the compiled kernels, construct each reference once.

    A reference that cannot be constructed here is left for its episodes to report.
    """
    import workbench.analysis.metrics  # noqa: F401
    import workbench.sim.runner  # noqa: F401
    from workbench.compare.warmup import warm_up

    warm_up(Scenario(), stream=_Null())  # the kernels (numba's on-disk cache), once per process
    # each sweep sets its workers up anew: a long-lived worker of a cluster given by address must not
    # keep a policy constructed from an earlier sweep's files (the keys are made from today's)
    _MADE.clear()
    for spec in specs:
        try:
            fresh_reference(spec, _MADE)
        except Exception:  # its episodes will say why
            _MADE.pop(spec, None)
    torch = sys.modules.get("torch")
    if torch is not None:  # one thread per worker process: the cluster's processes are the parallelism
        try:
            torch.set_num_threads(1)
        except Exception:  # a torch that refuses is slower, not wrong
            pass


class _Null:
    """A stream that swallows the warm-up's notice (a worker has no terminal)."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        return None


class Preload(WorkerPlugin):
    """Dask worker plugin: :func:`preload` the sweep's references when a worker starts (or joins)."""

    name = "workbench-sweep-preload"

    def __init__(self, specs: tuple[str, ...]) -> None:
        self.specs = tuple(specs)

    def setup(self, worker: Any) -> None:
        preload(self.specs)


def run_episode(spec: str, name: str, scenario: dict[str, Any]) -> dict[str, Any]:
    """Run one episode of reference ``spec`` on ``scenario`` (``Scenario.to_dict``); its metrics and cacheability.

    Returns ``{"metrics": EpisodeMetrics.to_dict(), "cacheable": bool, "ran_on": "host:pid"}``; an
    exception (the reference's, or a bad scenario's) becomes status ``failed`` with a one-line reason.
    """
    import os
    import socket

    from workbench.analysis.metrics import EpisodeMetrics, episode_metrics
    from workbench.sim.runner import Episode

    sc = Scenario.from_dict(scenario)
    try:
        ref = fresh_reference(spec, _MADE)
        episode = Episode(sc)
        trace = episode.run(ref, name)
        m = episode_metrics(trace, sc, name, episode.plant.dt, amplitude=PAPER_AMPLITUDE)
    except Exception as exc:  # a reference may fail in any way: recorded, the others run on
        m = EpisodeMetrics.failed(name, sc, "failed", one_line(exc), PAPER_AMPLITUDE)
    return {"metrics": m.to_dict(), "cacheable": m.status in CACHEABLE,
            "ran_on": f"{socket.gethostname()}:{os.getpid()}"}
