"""The server module of a comparison's forked children (:class:`~workbench.worker.WorkerProcess`): its jobs.

A child runs one :class:`EpisodeJob` at a time, many in its life: it constructs each reference
once (:func:`~workbench.analysis.episode.fresh_reference`) and gives every episode a fresh copy;
or the :class:`AnalysisJob`, the linearised closed loop.  Its setup payload is the comparison's
progress array (shared memory, one slot per episode), inherited through the fork.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any

from workbench.scenario import Scenario

#: this module, as :class:`~workbench.worker.WorkerProcess` names it
SERVER = "workbench.compare.children"


@dataclass(frozen=True)
class EpisodeJob:
    """Run ``spec`` (named ``name``) on ``scenario``; save its trace at ``trace_path``; progress in ``slot``."""

    spec: str
    name: str
    scenario: Scenario
    trace_path: str
    slot: int
    full_trace: bool = False


@dataclass(frozen=True)
class AnalysisJob:
    """Linearise the closed loop of ``scenario`` about the hanging equilibrium; measure the simulated period."""

    scenario: Scenario


_PROGRESS: Any = None
_MADE: dict[str, Any] = {}


def setup(progress: Any) -> None:
    """This child's progress array (``None``: none), and one thread per library (the children are the parallelism)."""
    global _PROGRESS
    _PROGRESS = progress
    torch = sys.modules.get("torch")
    if torch is not None:
        try:
            torch.set_num_threads(1)
        except Exception:  # a torch that refuses is slower, not wrong
            pass


def handle(job: EpisodeJob | AnalysisJob) -> Any:
    """An episode's ``(EpisodeMetrics, traced)`` (:func:`~workbench.analysis.episode.measure`), or the analysis."""
    if isinstance(job, AnalysisJob):
        from workbench.analysis.linearise import linearised_analysis

        return linearised_analysis(job.scenario)
    from workbench.analysis.episode import measure

    progress = None
    if _PROGRESS is not None:
        def progress(frac: float, slot: int = job.slot) -> None:
            _PROGRESS[slot] = frac
    return measure(job.spec, job.name, job.scenario, _MADE, job.trace_path, job.full_trace, progress)
