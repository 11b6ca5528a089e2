"""``workbench compare``: references x scenarios in isolated processes, typed results, atomic outputs.

``config`` (what to run), ``references`` (resolution and declared roles), ``scheduler`` and
``children`` (the processes), ``settings`` (what the run used, captured), ``results`` (the
typed results, a leaf), ``outputs`` (JSON, CSV, the atomic install), ``runner`` (the whole job).

The names below are loaded on first use (PEP 562): the CLI's parser reads the defaults of
:mod:`workbench.compare.config` without importing the scheduler, the metrics or the plant.
"""

from __future__ import annotations

from workbench.lazy import lazy_exports

_FROM = {
    "workbench.compare.config": ("DEFAULT_REFERENCES", "CompareConfig", "default_jobs"),
    "workbench.compare.outputs": ("metrics_csv", "sanitise"),
    "workbench.compare.references": ("resolve_references",),
    "workbench.compare.results": ("CompareResult", "EpisodeOutcome", "GainSettings", "ReferenceInfo", "RenderSummary",
                                  "RunSettings", "TrainingCurve"),
    "workbench.compare.runner": ("add_optimality_gaps", "compare", "run"),
    "workbench.compare.scheduler": ("EpisodeInterrupted",),
}
__getattr__, __dir__, __all__ = lazy_exports(__name__, _FROM)
