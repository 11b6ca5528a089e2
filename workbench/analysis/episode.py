"""One episode of a reference, run and measured: what a comparison's and a sweep's children do for each job.

:func:`measure` constructs the reference (once per child, :func:`fresh_reference`), runs the
episode, computes its :class:`~workbench.analysis.metrics.EpisodeMetrics` from the float64 trace
in memory and, where asked, saves the trace.  Whatever the reference does -- raise in its
constructor, at its first step or later -- becomes the metrics' ``status`` and one-line ``reason``
(its file and line), never an exception here.
"""

from __future__ import annotations

import copy
import inspect
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from workbench.analysis.metrics import EpisodeMetrics, episode_metrics
from workbench.errors import one_line
from workbench.paper import PAPER_AMPLITUDE
from workbench.scenario import Scenario

#: in ``made``: a reference that cannot be deep-copied (it is constructed for each episode)
_NOT_COPIED = object()


def fresh_reference(spec: str, made: dict[str, Any] | None = None) -> Any:
    """A reference of ``spec`` as just constructed, for one episode.

    With ``made`` (a child's), it is constructed once per ``spec`` and each episode gets a deep
    copy of that untouched instance (a policy is loaded once per child, not per episode); one that
    cannot be deep-copied is constructed for every episode.  A constructor that raises is not
    remembered: every episode of it reports the failure.
    """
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
        return one_line(exc, where=True)
    return reference_failure(exc, cls, name, "its constructor")


def reference_stats(ref: Any) -> dict[str, Any] | None:
    """What a reference reports of its episode: its ``episode_stats()`` (a mapping of JSON values), or ``None``.

    A reference without one, or whose ``episode_stats`` raises or returns something else, reports nothing
    (the episode's numbers do not depend on it)."""
    stats = getattr(ref, "episode_stats", None)
    if not callable(stats):
        return None
    try:
        value = stats()
        return json.loads(json.dumps(dict(value), allow_nan=True))
    except Exception:  # a reference's own record: never a reason to lose its episode
        return None


def measure(spec: str, name: str, scenario: Scenario, made: dict[str, Any] | None = None,
            trace_path: str | Path | None = None, full_trace: bool = False,
            progress: Callable[[float], None] | None = None) -> tuple[EpisodeMetrics, bool]:
    """Run ``spec`` (named ``name``) on ``scenario``: its metrics, and whether they come from a trace.

    The trace is saved at ``trace_path`` (compact: float32, what the report needs, unless
    ``full_trace``) where it has at least one step; ``progress(fraction)`` is called as it runs.
    """
    from workbench.sim.runner import Episode

    try:
        try:
            ref = fresh_reference(spec, made)
        except Exception as exc:  # its constructor raised: where, in the reference's own file
            return EpisodeMetrics.failed(name, scenario, "failed", construction_failure(exc, spec, name),
                                         PAPER_AMPLITUDE), False
        episode = Episode(scenario)
        kw: dict[str, Any] = {}
        if progress is not None and "progress" in inspect.signature(episode.run).parameters:
            kw["progress"] = progress
        trace = episode.run(ref, name, **kw)
        if not len(trace.t):  # it ended before its first step (the reference raised at once): no numbers
            return EpisodeMetrics.failed(name, scenario, trace.status, trace.reason, PAPER_AMPLITUDE), False
        metrics = episode_metrics(trace, scenario, name, episode.plant.dt, amplitude=PAPER_AMPLITUDE)
        metrics = replace(metrics, reference_stats=reference_stats(ref))
        if trace_path is not None:
            trace.save(trace_path, compact=not full_trace)
        return metrics, True
    except Exception as exc:  # the reference may fail in any way: recorded, the others run on
        return EpisodeMetrics.failed(name, scenario, "failed", one_line(exc, where=True), PAPER_AMPLITUDE), False


__all__ = ["construction_failure", "fresh_reference", "measure"]
