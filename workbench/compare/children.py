"""What runs in a comparison's child processes: episodes (a pool of workers), or the linearised analysis.

Each episode's result (or its failure, on one line) is written as JSON to a file the parent
reads; a process that dies without writing is reported by the parent from its exit code.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import traceback
from pathlib import Path
from typing import Any

from workbench.paper import PAPER_AMPLITUDE
from workbench.scenario import Scenario

_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def one_line(exc: BaseException) -> str:
    """``Type: message (file:line)`` of an exception, on one line."""
    msg = " ".join(str(exc).split())
    where = ""
    tb = traceback.extract_tb(exc.__traceback__)
    if tb:
        frame = tb[-1]
        where = f" ({Path(frame.filename).name}:{frame.lineno})"
    return f"{type(exc).__name__}: {msg}{where}" if msg else f"{type(exc).__name__}{where}"


def _quiet_child() -> None:
    """In a child: the parent's signal dispositions, death with the parent, one thread per library.

    A signal the parent ignores (``trap '' INT``) stays ignored; one it handles in Python (Ctrl-C
    raising ``KeyboardInterrupt``, SIGTERM while comparing) gets the default action, so the child
    stops quietly while the parent cleans up.  A crash is reported by the parent from the exit
    signal, so the fault handler's dump is off.
    """
    import faulthandler

    faulthandler.disable()
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, signal.SIG_DFL)
    _die_with_parent()
    torch = sys.modules.get("torch")
    if torch is not None:
        try:
            torch.set_num_threads(1)
        except Exception:  # a torch that refuses is slower, not wrong
            pass


def _die_with_parent() -> None:
    """Linux: SIGKILL this child when the comparison dies (a killed run leaves no episode running)."""
    if not sys.platform.startswith("linux"):
        return
    parent = mp.parent_process()
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # no prctl: the child runs on to its end, as before
        return
    if parent is not None and os.getppid() != parent.pid:  # the parent died before prctl took effect
        os._exit(1)


def _write_result(path: str, obj: dict[str, Any]) -> None:
    from workbench.io import atomic_write_text, dumps

    atomic_write_text(path, dumps(obj))


def episode_child(spec: str, name: str, scenario: dict[str, Any], trace_path: str, result_path: str,
                  progress: Any, slot: int, full_trace: bool = False) -> None:
    """Run one episode in this process (its own); see :func:`run_episode`."""
    _quiet_child()
    run_episode(spec, name, scenario, trace_path, result_path, progress, slot, full_trace)


def run_episode(spec: str, name: str, scenario: dict[str, Any], trace_path: str, result_path: str,
                progress: Any, slot: int, full_trace: bool = False, made: dict[str, Any] | None = None) -> None:
    """Run one episode; write its metrics (``EpisodeMetrics.to_dict``) or its failure to ``result_path``.

    The metrics come from the float64 trace in memory; the trace is saved compact (float32, what
    the report needs) unless ``full_trace``.  ``made``: a worker's references, constructed once
    per ``spec`` (:func:`fresh_reference`).
    """
    try:
        import inspect

        from workbench.analysis.metrics import episode_metrics
        from workbench.sim.runner import Episode

        sc = Scenario(**scenario)
        try:
            ref = fresh_reference(spec, made)
        except Exception as exc:  # its constructor raised: where, in the reference's own file
            why = construction_failure(exc, spec, name)
            _write_result(result_path, {"ok": False, "status": "failed", "reason": why})
            return
        episode = Episode(sc)
        kw: dict[str, Any] = {}
        if progress is not None and "progress" in inspect.signature(episode.run).parameters:
            def report(frac: float) -> None:
                progress[slot] = frac
            kw["progress"] = report
        trace = episode.run(ref, name, **kw)
        if not len(trace.t):  # it ended before its first step (the reference raised at once): no trace, no numbers
            _write_result(result_path, {"ok": False, "status": trace.status, "reason": trace.reason})
            return
        metrics = episode_metrics(trace, sc, name, episode.plant.dt, amplitude=PAPER_AMPLITUDE)
        trace.save(trace_path, compact=not full_trace)
        _write_result(result_path, {"ok": True, "metrics": metrics.to_dict()})
    except Exception as exc:  # the reference may fail in any way: record it, let the others run
        _write_result(result_path, {"ok": False, "status": "failed", "reason": one_line(exc)})


def construction_failure(exc: BaseException, spec: str, name: str) -> str:
    """One line for a reference whose construction raised: the registry's own message where it refused
    (a :class:`~workbench.errors.UsageError`), else the exception with the line of the reference's file
    (:func:`~workbench.sim.runner.reference_failure`)."""
    from workbench.errors import UsageError
    from workbench.references.registry import resolve
    from workbench.sim.runner import reference_failure

    if isinstance(exc, UsageError):
        return " ".join(str(exc).split())
    try:
        cls = resolve(spec)
    except Exception:  # not even its class: the exception where it was raised
        return one_line(exc)
    return reference_failure(exc, cls, name, "its constructor")


#: in ``made``: a reference that cannot be deep-copied (it is constructed for each episode)
_NOT_COPIED = object()


def fresh_reference(spec: str, made: dict[str, Any] | None = None) -> Any:
    """A reference of ``spec`` as just constructed, for one episode.

    With ``made`` (a worker's), it is constructed once per ``spec`` and each episode gets a
    deep copy of that untouched instance (a policy is loaded once per worker, not per episode);
    one that cannot be deep-copied is constructed for every episode.  A constructor that raises
    is not remembered: every episode of it reports the failure.
    """
    import copy

    from workbench import references as refmod

    if made is None:
        return refmod.make(spec)
    proto = made.get(spec)
    if proto is None:
        proto = refmod.make(spec)
        try:
            ref = copy.deepcopy(proto)
        except Exception:  # e.g. a handle or a lock inside: constructed anew each time
            made[spec] = _NOT_COPIED
            return proto
        made[spec] = proto
        return ref
    if proto is _NOT_COPIED:
        return refmod.make(spec)
    return copy.deepcopy(proto)


def worker_main(conn: Any, progress: Any) -> None:
    """A comparison's worker process: runs the episodes it is sent, one at a time, until told to stop.

    Each message is the argument tuple of :func:`run_episode` (without ``made``), answered, once
    its result file is written, by the same tuple's result path; ``None`` (or the comparison
    closing the pipe) ends the worker.  It imports once and keeps each reference it constructed
    (:func:`fresh_reference`); a crash ends only it (the comparison starts another).
    """
    _quiet_child()
    made: dict[str, Any] = {}
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        spec, name, scenario, trace_path, result_path, slot, full_trace = task
        run_episode(spec, name, scenario, trace_path, result_path, progress, slot, full_trace, made)
        try:
            conn.send(result_path)
        except (BrokenPipeError, OSError):
            return


def analysis_child(scenario: dict[str, Any], result_path: str) -> None:
    """Linearise the closed loop about the hanging equilibrium; measure the simulated period."""
    _quiet_child()
    try:
        from workbench.analysis.linearise import linearised_analysis

        result = linearised_analysis(Scenario(**scenario))
        _write_result(result_path, {"ok": True, "analysis": result})
    except Exception as exc:
        _write_result(result_path, {"ok": False, "reason": one_line(exc)})
