r"""The sweep's child process, run by a :class:`~workbench.worker.WorkerProcess` (``python -m workbench.sweep.server``).

The sweep runs every line of a reference's code here, never in its own process nor in a Dask
worker's: a reference that crashes the interpreter or blocks costs only the job it was given.
Two kinds of child serve these jobs:

* the sweep's **host** (one, beside the sweep's process, set up with ``Setup(warm=False)``):
  for a local cluster it first loads the kernels (:class:`WarmUp`: compiled once per machine,
  before the episode children start and find them in numba's cache); then it :class:`Construct`\ s
  each reference (what it resolved to, the files it read, the user's modules it imports) and
  :class:`Reset`\ s it on each scenario of the plan (what else it reads), which the cache keys
  are made of;
* an **episode child** per Dask worker thread (:class:`~workbench.sweep.tasks.Preload` starts it):
  its setup imports the simulator and the metrics, loads the compiled kernels
  (:func:`~workbench.sim.warmup.warm_up`) and constructs every reference of the sweep once
  into :data:`_MADE`; each :class:`RunEpisode` gets a deep copy of the untouched instance
  (:func:`~workbench.analysis.episode.fresh_reference`).

An exception a reference raises is part of the answer (the episode's status ``failed``, the
reset's ``error``); the child lives on.
"""

from __future__ import annotations

import inspect
import os
import sys
from dataclasses import dataclass
from typing import Any

from workbench.errors import one_line

#: statuses of an episode that ran to its end or stopped on its own (deterministic given the key)
CACHEABLE = ("ok", "diverged", "singular")

#: this child's references for the episodes, constructed once per spec (``fresh_reference``'s table)
_MADE: dict[str, Any] = {}
#: this child's references for the keys: one instance per spec, reset on scenario after scenario
_HELD: dict[str, Any] = {}


@dataclass(frozen=True)
class Setup:
    """How a child sets itself up: the references to construct now (``construct``), whether to load the
    kernels (``warm``: the episode children; the host needs none)."""

    specs: tuple[str, ...] = ()
    warm: bool = True
    construct: bool = True


@dataclass(frozen=True)
class Construct:
    """Construct the reference ``spec``: ``{"target", "source_file", "files", "modules", "is_optimum"}`` or
    ``{"error", "usage"}`` (``usage``: the spec itself is bad, exit code 2)."""

    spec: str


@dataclass(frozen=True)
class Reset:
    """Reset the reference ``spec`` on ``scenario`` (``Scenario.to_dict``): ``{"files", "modules", "error"}``
    (the data files it read, the user's modules it imported, the one-line error of its reset or ``None``)."""

    spec: str
    scenario: dict[str, Any]


@dataclass(frozen=True)
class WarmUp:
    """Load (or compile, once per machine) the closed loop's kernels on ``base`` (``Scenario.to_dict``), so
    that the episode children find them in numba's disk cache: ``None``, or the one-line error of bad
    input every episode would meet (a :class:`~workbench.errors.UsageError`: a missing or malformed model).
    The notice of a cold cache goes to this child's stderr (the sweep's)."""

    base: dict[str, Any]


@dataclass(frozen=True)
class RunEpisode:
    """Run one episode of ``spec`` (display name ``name``) on ``scenario``: ``{"metrics", "cacheable"}``."""

    spec: str
    name: str
    scenario: dict[str, Any]


#: the module a :class:`~workbench.worker.WorkerProcess` runs for the sweep (this one)
SERVER = "workbench.sweep.server"


def host_process() -> Any:
    """The sweep's host child (a :class:`~workbench.worker.WorkerProcess`, not started): constructs and resets
    the references for the keys; no kernels; ignores Ctrl-C, which the sweep handles, stopping it."""
    from workbench.worker import WorkerProcess

    return WorkerProcess(SERVER, Setup(warm=False, construct=False), ignore_sigint=True)


class _Null:
    """A stream that swallows the warm-up's notice (a child has no terminal of its own)."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        return None


def setup(s: Setup | None) -> None:
    """Set this child up once (:class:`Setup`); a reference that cannot be constructed is left to its jobs."""
    from workbench.worker import unwatched

    s = s or Setup(warm=False)
    if s.warm:
        import workbench.analysis.metrics  # noqa: F401
        import workbench.sim.runner  # noqa: F401
        from workbench.scenario import Scenario
        from workbench.sim.warmup import warm_up

        with unwatched():  # no thread of ours while it may fork its helper
            warm_up(Scenario(), stream=_Null())  # the kernels (numba's on-disk cache), once per process
    if s.construct:
        from workbench.analysis.episode import fresh_reference

        for spec in s.specs:
            try:
                fresh_reference(spec, _MADE)
            except Exception:  # its episodes will say why
                _MADE.pop(spec, None)
    _one_thread()


def _one_thread() -> None:
    torch = sys.modules.get("torch")
    if torch is not None:  # one thread per child: the sweep's processes are the parallelism
        try:
            torch.set_num_threads(1)
        except Exception:  # a torch that refuses is slower, not wrong
            pass


def handle(job: Any) -> Any:
    """Answer one job (:class:`Construct`, :class:`Reset`, :class:`WarmUp`, :class:`RunEpisode`)."""
    if isinstance(job, RunEpisode):
        return run_episode(job)
    if isinstance(job, Reset):
        return reset(job)
    if isinstance(job, Construct):
        return construct(job)
    if isinstance(job, WarmUp):
        return warm(job)
    raise TypeError(f"not a sweep job: {type(job).__name__}")


def warm(job: WarmUp) -> str | None:
    """Load the kernels here (:class:`WarmUp`); the error of bad input, else ``None``."""
    from workbench.errors import UsageError
    from workbench.scenario import Scenario
    from workbench.sim.warmup import warm_up
    from workbench.worker import unwatched

    try:
        with unwatched():  # no thread of ours: a cold cache's compile forks a helper (workbench.sim.warmup)
            warm_up(Scenario.from_dict(job.base), sys.stderr)
    except UsageError as exc:
        return one_line(exc, typed=False)
    return None


def construct(job: Construct) -> dict[str, Any]:
    """Construct ``job.spec`` once (kept for its resets), recording what it read and which user modules it imports."""
    from workbench import references as refmod
    from workbench.errors import UsageError
    from workbench.sweep.cache import FileReads, module_closure, user_module_files

    before = set(sys.modules)
    with FileReads() as reads:
        try:
            cls = refmod.resolve(job.spec)
            instance = refmod.make(job.spec)
        except UsageError as exc:
            return {"error": one_line(exc, typed=False), "usage": True}
        except Exception as exc:
            return {"error": one_line(exc, typed=False), "usage": False}
    _HELD[job.spec] = instance
    _one_thread()
    modules = user_module_files(set(sys.modules) - before)
    home = sys.modules.get(getattr(cls, "__module__", "") or "")
    if home is not None:
        modules |= module_closure(home)
    try:
        source = inspect.getsourcefile(cls) or ""
    except (TypeError, OSError):
        source = ""
    target = job.spec if ":" in job.spec else f"{cls.__module__}:{getattr(cls, '__qualname__', cls)}"
    return {"target": target, "source_file": os.path.abspath(source) if source else "", "files": reads.files,
            "modules": sorted(modules), "is_optimum": getattr(cls, "is_optimum", False) is True}


def reset(job: Reset) -> dict[str, Any]:
    """Reset the held instance of ``job.spec`` on ``job.scenario``; what it read and imported, and its error."""
    from workbench import references as refmod
    from workbench.scenario import Scenario
    from workbench.sweep.cache import FileReads, user_module_files

    before = set(sys.modules)
    error = None
    with FileReads() as reads:
        try:
            instance = _HELD.get(job.spec)
            if instance is None:  # a new child after a crash: constructed again (reading the same files)
                instance = _HELD[job.spec] = refmod.make(job.spec)
            instance.reset(Scenario.from_dict(job.scenario))
        except Exception as exc:  # its episode reports it; the key still says what it read
            error = one_line(exc, typed=False)
    return {"files": reads.files, "modules": sorted(user_module_files(set(sys.modules) - before)), "error": error}


def run_episode(job: RunEpisode) -> dict[str, Any]:
    """Run one episode (:func:`~workbench.analysis.episode.measure`); its metrics (``EpisodeMetrics.to_dict``)
    and whether they may be cached (a ``failed`` one is not: a missing artefact the user may add)."""
    from workbench.analysis.episode import measure
    from workbench.scenario import Scenario

    m, _ = measure(job.spec, job.name, Scenario.from_dict(job.scenario), _MADE)
    return {"metrics": m.to_dict(), "cacheable": m.status in CACHEABLE}


if __name__ == "__main__":  # the child: this module by its own name (its job classes are the parent's)
    from workbench.sweep import server as _server
    from workbench.worker import serve

    serve(_server.setup, _server.handle)
