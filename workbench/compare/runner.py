"""Run references x scenarios, each episode in its own process, and write the comparison.

:func:`compare` is what ``workbench compare`` calls: it resolves the references
(:mod:`~workbench.compare.references`), runs every episode, the analysis and the frames
(:mod:`~workbench.compare.scheduler`), captures the settings it ran with
(:mod:`~workbench.compare.settings`) and its provenance into a :class:`CompareResult`, and
writes the outputs atomically (:mod:`~workbench.compare.outputs`).  A reference the user
named that does not resolve is refused before any episode runs (one line, exit code 2); one of
the defaults that cannot be loaded is marked on every scenario without running.  A run in which
every episode failed (:data:`~workbench.results.compare.NO_RESULT_STATUSES`) writes nothing: the
previous outputs stay as they were.  ``--out`` is locked (:class:`~workbench.lock.FolderLock`)
for the whole run: a second comparison on the same folder is refused, naming the first.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from workbench.analysis.metrics import finite
from workbench.analysis.provenance import provenance
from workbench.compare.outputs import (
    WORK_DIR,
    OutputError,
    check_outputs,
    load_robustness,
    metrics_csv,
    os_reason,
    publish,
    same_file,
    sanitise,
    staging_folder,
    sweep_for_controller,
    with_robustness,
)
from workbench.compare.references import resolve_references
from workbench.compare.scheduler import Scheduler
from workbench.compare.settings import capture_settings
from workbench.errors import ReferenceProtocolError, UsageError
from workbench.results.compare import CompareConfig, CompareResult, EpisodeOutcome, ReferenceInfo
from workbench.sim.warmup import warm_up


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


def refuse_unresolved(refs: Sequence[ReferenceInfo]) -> None:
    """A named reference that did not resolve: one line naming it and what is allowed (exit code 2)."""
    bad = [r for r in refs if r.error is not None]
    if bad:
        more = f" (and {len(bad) - 1} more that do not resolve)" if len(bad) > 1 else ""
        raise ReferenceProtocolError(f"{bad[0].error}{more}")


def run(config: CompareConfig, staging: Path) -> CompareResult:
    """Run every episode (and the analysis and frames) with outputs under ``staging``.

    With ``config.references_given``, a reference that does not resolve is refused
    (:func:`refuse_unresolved`) before any episode starts.
    """
    t0 = time.perf_counter()
    renders = Scheduler.render_pool(config, staging)  # its start-up runs beside this process's own
    try:
        import workbench.analysis.metrics  # noqa: F401
        import workbench.sim  # noqa: F401  (imported here once, inherited by the forked children)

        refs = resolve_references(config.references)
        if config.references_given:
            refuse_unresolved(refs)
        if any(r.error is None for r in refs):
            warm_up(config.base)  # compile here, once: the forked episodes inherit it and time none of it
        scheduler = Scheduler(config, staging, refs, renders)
        scheduler.run()
    finally:
        renders.kill()
    add_optimality_gaps(scheduler.episodes)
    for e in scheduler.episodes:
        e.metrics = e.metrics.with_comparison(reference_spec=e.reference.spec,
                                              trace=f"traces/{e.stem}.npz" if e.has_trace else None)
    wall = time.perf_counter() - t0
    return CompareResult(config=config, references=refs, episodes=scheduler.episodes, analysis=scheduler.analysis,
                         render=scheduler.render, provenance=provenance((config.base.controller,)),
                         settings=capture_settings(config.base),
                         wall_s=wall)


def _warn(text: str) -> None:
    sys.stderr.write(f"workbench compare: warning: {text}\n")
    sys.stderr.flush()


def _remove_if_only_lock(out: Path) -> None:
    """Remove a folder ``out`` this run made where it holds nothing but its lock (nothing was written)."""
    from workbench.lock import LOCK_FILE

    try:
        if [p.name for p in out.iterdir()] == [LOCK_FILE]:
            (out / LOCK_FILE).unlink()
            out.rmdir()
    except OSError:  # something appeared in it, or it is gone: leave it
        pass


def compare(config: CompareConfig, out: str | Path = "reports", json_path: str | Path | None = None,
            build_report: Callable[[CompareResult, Path], None] | None = None,
            sweep: str | Path | None = None, warn: Callable[[str], None] | None = _warn) -> CompareResult:
    """Run the comparison and write its outputs under ``out`` (all of them, or nothing).

    Before any work: ``out`` and ``json_path`` are checked, the references the user named
    (``config.references_given``) must resolve, and an explicit ``sweep`` must be a sweep result
    of this comparison's horizon, shaping, limits, mode and model (each a one-line
    :class:`~workbench.errors.UsageError`, exit code 2); ``out`` is then locked for the run
    (:class:`~workbench.lock.FolderLock`: a second run on it is refused, naming the holder).
    ``sweep``: the robustness sweep whose scores the table and the metrics carry (default: the
    one :func:`~workbench.compare.outputs.sweep_source` finds, used where it applies; one that
    does not is skipped with a one-line ``warn``).  A run whose every episode failed
    (:attr:`CompareResult.any_result` false) installs nothing and returns with ``written`` false;
    a file-system error while writing or installing is an
    :class:`~workbench.compare.outputs.OutputError` (one line).
    """
    from workbench.io import dumps
    from workbench.lock import FolderLock
    from workbench.references.registry import check_resolvable

    out, json_file = check_outputs(out, json_path)
    if config.references_given:
        for spec in config.references:  # names, files and modules that do not exist: before the lock and the pool
            check_resolvable(spec)
    sweep_file, found = load_robustness(out, config.base, sweep, warn)
    sweep_scores = None if found is None else sweep_for_controller(found, config.base.controller)
    robustness = None if sweep_scores is None else sweep_scores.scores
    if json_file is not None and sweep_file is not None and same_file(json_file, sweep_file):
        raise UsageError(f"--json {str(json_path)!r} is the sweep result this comparison reads: writing it would "
                         "destroy the sweep; give another path")
    created = not out.exists()
    written = False
    with FolderLock(out, "--out"):
        try:
            with staging_folder(out) as staging:
                result = run(config, staging)
                result.robustness, result.sweep = robustness, sweep_scores
                if not result.any_result:  # nothing to show: the previous outputs stay as they were
                    result.written = False
                    return result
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
                written = True
                for e in result.episodes:
                    if e.trace_path is not None:
                        e.trace_path = out / "traces" / e.trace_path.name
                        e._trace = None
                return result
        finally:
            if created and not written:
                _remove_if_only_lock(out)
