"""The render pool (:mod:`workbench.compare.rendering`): frames while the comparison runs, backends that cannot
render, children that die or overrun, and a report that says why there are no frames."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

import workbench.sim.render as rendermod
from tests.support.comparison_outputs import pdf_pages, tiny_config
from workbench.analysis.metrics import EpisodeMetrics
from workbench.compare.rendering import RenderPool
from workbench.paper import PAPER_AMPLITUDE
from workbench.references import Hold
from workbench.results.compare import CompareConfig, EpisodeOutcome, ReferenceInfo, RenderSummary
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


def test_no_gl_backend_still_gives_a_report_saying_why(tmp_path, monkeypatch) -> None:
    import workbench.sim.render
    from workbench.compare import compare

    monkeypatch.setattr(workbench.sim.render, "candidate_backends", lambda: ["nonexistent"])
    result = compare(tiny_config(render=True), tmp_path / "out")
    assert result.render.unavailable and "nonexistent" in result.render.unavailable
    pages = pdf_pages(tmp_path / "out" / "report.pdf")
    film = next(p for p in pages if any(t.startswith("Filmstrip") for t in p))
    assert any("could not be rendered" in t for t in film) and any("nonexistent" in t for t in film)


TIMES = (0.0, 0.3)


@pytest.fixture(scope="module")
def trace_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("render") / "t.npz"
    Episode(Scenario(q2_0=0.4, duration_s=0.4)).run(Hold(), "hold").save(path, compact=True)
    return path


@pytest.fixture(scope="module")
def backend(trace_file) -> str:
    job = rendermod.RenderJob(trace=str(trace_file), times=[0.0], frames_out=str(trace_file.with_name("probe.npz")),
                              width=32, height=24)
    try:
        return rendermod.render_job(job, timeout_s=120)
    except rendermod.RenderUnavailable as exc:
        pytest.skip(f"no offscreen GL backend here: {exc}")


def _config() -> CompareConfig:
    return CompareConfig(references=("hold",), q2_0=(0.4,), base=Scenario(duration_s=0.4), render=True,
                         filmstrip_times=TIMES, progress=False)


def _episode(trace: Path, stem: str) -> EpisodeOutcome:
    sc = Scenario(q2_0=0.4, duration_s=0.4)
    e = EpisodeOutcome(ReferenceInfo(name="hold", spec="hold"), sc, 0, stem,
                       EpisodeMetrics.failed("hold", sc, "not run", "", PAPER_AMPLITUDE))
    e.trace_path = trace
    return e


def _pool(tmp_path: Path) -> tuple[RenderPool, list[tuple[int | None, str]]]:
    seen: list[tuple[int | None, str]] = []
    pool = RenderPool(_config(), tmp_path / "work", RenderSummary(requested=True), lambda code, what: seen.append(
        (code, what)))
    return pool, seen


def _until(pred, pool: RenderPool, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        pool.poll()
        time.sleep(0.01)


def _finish(pool: RenderPool) -> None:
    pool.close()
    _until(lambda: not pool.busy, pool)
    pool.kill()


def _with_backends(monkeypatch, backends: list[str]) -> None:
    monkeypatch.setattr(rendermod, "candidate_backends", lambda: backends)


def test_frames_come_while_the_comparison_runs_and_each_job_goes_as_it_is_submitted(
        trace_file, backend, tmp_path, monkeypatch) -> None:
    _with_backends(monkeypatch, [backend])
    pool, _ = _pool(tmp_path)
    pool.start()
    first, second = _episode(trace_file, "a"), _episode(trace_file, "b")
    pool.submit(first)
    _until(lambda: first.frames is not None, pool)  # rendered before the pool is told there is no more
    assert not pool.closed and pool.children and pool.children[0].worker.is_ready  # the same child waits
    pool.submit(second)
    _finish(pool)
    for e in (first, second):
        assert e.render_error is None and e.frames["frames"].shape == (len(TIMES), 360, 480, 3)
        assert e.frames["frames"][0].std() > 5  # a picture, not a blank
    assert np.array_equal(first.frames["frames"], second.frames["frames"])  # the same trace, the same scene
    assert pool.summary.backend == backend and not pool.summary.failures and pool.spawned == 1  # one child for both


def test_a_backend_that_cannot_render_hands_its_jobs_to_the_next(trace_file, backend, tmp_path, monkeypatch) -> None:
    _with_backends(monkeypatch, ["nonexistent", backend])
    pool, _ = _pool(tmp_path)
    pool.start()
    e = _episode(trace_file, "a")
    pool.submit(e)
    _finish(pool)
    assert e.frames is not None and pool.summary.backend == backend
    assert "nonexistent" in pool.summary.failures and not pool.summary.unavailable


def test_a_child_that_dies_takes_only_the_job_it_was_on(trace_file, backend, tmp_path, monkeypatch) -> None:
    _with_backends(monkeypatch, [backend])
    pool, seen = _pool(tmp_path)
    pool.start()
    _until(lambda: pool.confirmed is not None, pool)
    os.kill(pool.children[0].worker.pid, signal.SIGKILL)
    lost, kept = _episode(trace_file, "lost"), _episode(trace_file, "kept")
    pool.submit(lost)  # sent to the child before its death is seen: the job it was on
    pool.submit(kept)
    _finish(pool)
    assert lost.frames is None and "SIGKILL" in lost.render_error
    assert kept.frames is not None and kept.render_error is None  # by a new child
    assert seen and seen[0][0] == -signal.SIGKILL  # the scheduler was asked whether that was an interrupt


def test_a_job_past_its_time_limit_is_stopped_and_marked(trace_file, backend, tmp_path, monkeypatch) -> None:
    _with_backends(monkeypatch, [backend])
    pool, _ = _pool(tmp_path)
    pool.start()
    _until(lambda: pool.confirmed is not None, pool)
    monkeypatch.setattr(CompareConfig, "helper_limit_s", lambda self, sc: 0.001)
    e = _episode(trace_file, "slow")
    pool.submit(e)
    time.sleep(0.01)
    _finish(pool)
    assert e.frames is None and e.render_error == "rendering took longer than 0.001 s (stopped)"


def test_a_child_without_a_context_in_time_is_a_backend_failure_not_a_loop(trace_file, backend, tmp_path,
                                                                           monkeypatch) -> None:
    _with_backends(monkeypatch, [backend])
    monkeypatch.setattr(CompareConfig, "helper_limit_s", lambda self, sc: 0.001)
    pool, _ = _pool(tmp_path)
    pool.start()
    e = _episode(trace_file, "a")
    pool.submit(e)
    time.sleep(0.01)
    _finish(pool)
    assert pool.summary.unavailable and "did not start within 0.001 s" in pool.summary.unavailable
    assert e.frames is None and pool.spawned == 1  # one child tried, not one after another


def test_a_closed_pool_ends_its_child_at_once_though_forked_children_run(trace_file, backend, tmp_path,
                                                                         monkeypatch) -> None:
    from workbench.worker import WorkerProcess

    _with_backends(monkeypatch, [backend])
    pool, _ = _pool(tmp_path)
    pool.start()
    holder = WorkerProcess("workbench.compare.children", None, fork=True)  # as the episode children are
    holder.start()
    try:
        _until(lambda: pool.confirmed is not None, pool)
        pid = pool.children[0].worker.pid
        t0 = time.monotonic()
        pool.close()
        _until(lambda: not pool.busy, pool, timeout=8.0)
        assert not pool.children and time.monotonic() - t0 < 1.5  # it saw its pipe hang up: no kill
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)  # reaped
    finally:
        holder.kill()
        pool.kill()
