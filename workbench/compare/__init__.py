"""``workbench compare``: references x scenarios in isolated processes, typed results, atomic outputs.

``references`` (resolution and declared roles), ``scheduler`` and ``children`` (the processes),
``settings`` (what the run used, captured), ``outputs`` (JSON, CSV, the atomic install),
``runner`` (the whole job).  What to run (:class:`~workbench.results.compare.CompareConfig`) and
the typed results live in :mod:`workbench.results.compare`, below this package and the report
that draws them; the names below are this package's interface (what :func:`compare` takes and
returns), loaded from their one home.

The names are loaded on first use (PEP 562): the CLI's parser reads the defaults without
importing the scheduler, the metrics or the plant.
"""

from __future__ import annotations

from workbench.lazy import lazy_exports

_FROM = {
    "workbench.compare.outputs": ("metrics_csv",),
    "workbench.compare.references": ("resolve_references",),
    "workbench.compare.runner": ("add_optimality_gaps", "compare", "run"),
    "workbench.compare.scheduler": ("EpisodeInterrupted",),
    "workbench.results.compare": ("DEFAULT_REFERENCES", "CompareConfig", "CompareResult", "EpisodeOutcome",
                                  "GainSettings", "ReferenceInfo", "RenderSummary", "RunSettings", "TrainingCurve",
                                  "default_jobs"),
}
__getattr__, __dir__, __all__ = lazy_exports(__name__, _FROM)
