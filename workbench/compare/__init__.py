"""``workbench compare``: references x scenarios in isolated processes, typed results, atomic outputs.

``config`` (what to run), ``references`` (resolution and declared roles), ``scheduler`` and
``children`` (the processes), ``settings`` (what the run used, captured), ``results`` (the
typed results, a leaf), ``outputs`` (JSON, CSV, the atomic install), ``runner`` (the whole job).

The names below are loaded on first use (PEP 562): the CLI's parser reads the defaults of
:mod:`workbench.compare.config` without importing the scheduler, the metrics or the plant.
"""

from __future__ import annotations

import importlib
from typing import Any

_FROM = {
    "workbench.compare.config": ("DEFAULT_REFERENCES", "CompareConfig", "default_jobs"),
    "workbench.compare.outputs": ("metrics_csv", "sanitise"),
    "workbench.compare.references": ("resolve_references",),
    "workbench.compare.results": ("CompareResult", "EpisodeOutcome", "GainSettings", "ReferenceInfo", "RenderSummary",
                                  "RunSettings", "TrainingCurve"),
    "workbench.compare.runner": ("add_optimality_gaps", "compare", "run"),
    "workbench.compare.scheduler": ("EpisodeInterrupted",),
}
_MODULE_OF = {name: module for module, names in _FROM.items() for name in names}

__all__ = ["DEFAULT_REFERENCES", "CompareConfig", "default_jobs", "metrics_csv", "sanitise", "resolve_references",
           "CompareResult", "EpisodeOutcome", "GainSettings", "ReferenceInfo", "RenderSummary", "RunSettings",
           "TrainingCurve", "add_optimality_gaps", "compare", "run", "EpisodeInterrupted"]


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
