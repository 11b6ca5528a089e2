"""Run references x scenarios, each episode in its own process, and write the comparison.

:func:`compare` is what ``workbench compare`` calls: it resolves the references
(:mod:`~workbench.compare.references`), runs every episode, the analysis and the frames
(:mod:`~workbench.compare.scheduler`), captures the settings it ran with
(:mod:`~workbench.compare.settings`) and its provenance into a :class:`CompareResult`, and
writes the outputs atomically (:mod:`~workbench.compare.outputs`).  A reference that cannot
be loaded at all is marked on every scenario without running.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from workbench.analysis.metrics import finite
from workbench.analysis.provenance import provenance
from workbench.compare.config import CompareConfig
from workbench.compare.outputs import (
    WORK_DIR,
    OutputError,
    check_outputs,
    metrics_csv,
    os_reason,
    publish,
    robustness_scores,
    sanitise,
    staging_folder,
    with_robustness,
)
from workbench.compare.references import resolve_references
from workbench.compare.results import CompareResult, EpisodeOutcome
from workbench.compare.scheduler import Scheduler
from workbench.compare.settings import capture_settings
from workbench.compare.warmup import warm_up


def add_optimality_gaps(episodes: Sequence[EpisodeOutcome]) -> None:
    """``optimality_gap`` = peak |q2| / the optimum reference's peak on the same scenario.

    The optimum is the reference that declares ``is_optimum``; ``None`` where it did not run or
    did not finish ``ok``, or the peak is not finite.
    """
    optimum: dict[float, float] = {}
    for e in episodes:
        peak = e.metrics.peak_q2_rad
        if e.reference.is_optimum and e.status == "ok" and finite(peak) and peak > 0:
            optimum.setdefault(e.scenario.q2_0, peak)
    for e in episodes:
        peak = e.metrics.peak_q2_rad
        best = optimum.get(e.scenario.q2_0)
        gap = float(peak / best) if best is not None and finite(peak) else None
        e.metrics = e.metrics.with_comparison(optimality_gap=gap)


def _import_report() -> None:
    import workbench.report.build  # noqa: F401  (matplotlib: ~0.4 s)


def run(config: CompareConfig, staging: Path) -> CompareResult:
    """Run every episode (and the analysis and frames) with outputs under ``staging``."""
    t0 = time.perf_counter()
    renders = Scheduler.render_pool(config, staging)  # its start-up runs beside this process's own
    try:
        import workbench.analysis.metrics  # noqa: F401
        import workbench.sim  # noqa: F401  (imported here once, inherited by the forked children)

        refs = resolve_references(config.references)
        if any(r.error is None for r in refs):
            warm_up(config.base)  # compile here, once: the forked episodes inherit it and time none of it
        # while the episodes run: their traces read (the report reads them all), the report's modules imported
        scheduler = Scheduler(config, staging, refs, renders, load_traces=True, idle=[_import_report])
        scheduler.run()
    finally:
        renders.kill()
    add_optimality_gaps(scheduler.episodes)
    for e in scheduler.episodes:
        e.metrics = e.metrics.with_comparison(reference_spec=e.reference.spec,
                                              trace=f"traces/{e.stem}.npz" if e.has_trace else None)
    wall = time.perf_counter() - t0
    return CompareResult(config=config, references=refs, episodes=scheduler.episodes, analysis=scheduler.analysis,
                         render=scheduler.render, provenance=provenance(), settings=capture_settings(config.base),
                         wall_s=wall)


def compare(config: CompareConfig, out: str | Path = "reports", json_path: str | Path | None = None,
            build_report: Callable[[CompareResult, Path], None] | None = None,
            sweep: str | Path | None = None) -> CompareResult:
    """Run the comparison and write its outputs under ``out`` (all of them, or nothing).

    ``out`` and ``json_path`` are checked before anything runs; a file-system error while
    writing or installing is an :class:`~workbench.compare.outputs.OutputError` (one line).
    ``sweep``: the robustness sweep whose scores the table and the metrics carry (default: the
    one :func:`~workbench.compare.outputs.find_sweep` finds beside ``out``, if it applies).
    """
    from workbench.io import dumps

    out, json_file = check_outputs(out, json_path)
    with staging_folder(out) as staging:
        result = run(config, staging)
        result.robustness = robustness_scores(out, config.base, sweep)
        records = with_robustness(sanitise(result.records()), result.robustness)
        if build_report is None:
            from workbench.report import build_report
        try:
            (staging / "metrics.json").write_text(dumps(records))
            (staging / "metrics.csv").write_text(metrics_csv(result.metrics(), result.robustness))
            if config.progress and sys.stderr.isatty():
                sys.stderr.write("compare: writing the report ...\n")
            t0 = time.perf_counter()
            build_report(result, staging / "report.pdf")
            result.report_s = time.perf_counter() - t0
        except OSError as exc:
            raise OutputError(f"--out {str(out)!r}: cannot write the outputs: {os_reason(exc)}") from None
        shutil.rmtree(staging / WORK_DIR, ignore_errors=True)
        publish(staging, out, json_file, dumps(records))
        for e in result.episodes:
            if e.trace_path is not None:
                e.trace_path = out / "traces" / e.trace_path.name
                e._trace = None
        return result
