"""``workbench compare``: references x scenarios in isolated processes, typed results, atomic outputs.

``config`` (what to run), ``references`` (resolution and declared roles), ``scheduler`` and
``children`` (the processes), ``settings`` (what the run used, captured), ``results`` (the
typed results, a leaf), ``outputs`` (JSON, CSV, the atomic install), ``runner`` (the whole job).
"""

from workbench.compare.config import DEFAULT_REFERENCES, CompareConfig, default_jobs
from workbench.compare.outputs import metrics_csv, sanitise
from workbench.compare.references import resolve_references
from workbench.compare.results import (
    CompareResult,
    EpisodeOutcome,
    GainSettings,
    ReferenceInfo,
    RenderSummary,
    RunSettings,
    TrainingCurve,
)
from workbench.compare.runner import add_optimality_gaps, compare, run
from workbench.compare.scheduler import EpisodeInterrupted

__all__ = ["DEFAULT_REFERENCES", "CompareConfig", "default_jobs", "metrics_csv", "sanitise", "resolve_references",
           "CompareResult", "EpisodeOutcome", "GainSettings", "ReferenceInfo", "RenderSummary", "RunSettings",
           "TrainingCurve", "add_optimality_gaps", "compare", "run", "EpisodeInterrupted"]
