"""The comparison's frames: render children started before the episodes, fed each trace as it is written.

A render child (:func:`workbench.sim.render.worker`) spends far longer before its first frame
-- its interpreter, ``mujoco``, the GL context, the scene -- than on a filmstrip after it.
Started when the comparison starts, that start-up runs while this process imports, resolves
the references and loads the kernels; each finished episode's job is sent at once, so the
frames are done a moment after the last episode.  :class:`RenderPool` owns those
children for :class:`~.scheduler.Scheduler`:

* the backends are tried in turn (:func:`~workbench.sim.render.candidate_backends`): a child that
  cannot make a GL context fails its set-up, and the next backend gets its jobs; when none can,
  the comparison says why (``RenderSummary.unavailable``);
* a job has the comparison's helper time limit (:meth:`CompareConfig.helper_limit_s`): past it
  the child is killed, the job marked, and the next jobs go to a new child;
* a child that dies takes only the job it was on; once no episode is left to start, free
  episode slots take extra children for a long queue (``--video``: an MP4 per episode);
* a child killed by an interrupting signal the comparison did not send ends the run
  (``interrupted``, the scheduler's check).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import workbench.sim.render as rendermod
from workbench.results.compare import CompareConfig, EpisodeOutcome, RenderSummary
from workbench.worker import DIED, TIMEOUT, Outcome, WorkerProcess


@dataclass
class _Job:
    episode: EpisodeOutcome
    job: rendermod.RenderJob
    limit_s: float


@dataclass
class _Child:
    worker: WorkerProcess
    backend: str
    job: _Job | None = None  # the job it is on


class RenderPool:
    """The comparison's render children: started early, fed jobs as the episodes finish."""

    def __init__(self, config: CompareConfig, work: Path, summary: RenderSummary,
                 interrupted: Callable[[int | None, str], None]) -> None:
        """``work``: the comparison's scratch folder (``videos/`` beside it); ``interrupted(code, what)``:
        raises where ``code`` says a child was interrupted from outside."""
        self.config = config
        self.work = work
        self.summary = summary
        self.interrupted = interrupted
        self.backends = rendermod.candidate_backends()
        self.children: list[_Child] = []
        self.queue: list[_Job] = []
        self.closed = False  # no more jobs will come
        self.confirmed: str | None = None  # a backend whose child made a GL context
        self.t0: float | None = None
        self.t_end = 0.0
        self.spawned = 0  # children started so far

    # ---- starting
    def _backend(self) -> str | None:
        if self.summary.unavailable:
            return None
        if self.confirmed and self.confirmed not in self.summary.failures:
            return self.confirmed
        return next((b for b in self.backends if b not in self.summary.failures), None)

    def _spawn(self) -> bool:
        backend = self._backend()
        if backend is None:
            return False
        child = _Child(rendermod.worker(backend, self.config.helper_limit_s(self.config.base)), backend)
        child.worker.start()
        self.children.append(child)
        self.spawned += 1
        self.t0 = self.t0 or time.perf_counter()
        return True

    def start(self) -> None:
        """The first child, before any job (its start-up overlaps the comparison's own)."""
        if self.config.render and os.name != "posix":  # the children's pipes are waited on with select()
            self.summary.unavailable = f"offscreen frames need a POSIX system (this is {os.name!r})"
        if self.config.render and not self.children:
            self._spawn()

    # ---- jobs
    def submit(self, e: EpisodeOutcome) -> None:
        """Queue a finished episode's frames: the filmstrip's stills (its first scenario), its MP4 (``--video``)."""
        cfg = self.config
        want_stills = e.scenario_index == 0
        if not cfg.render or self.summary.unavailable or not (want_stills or cfg.video):
            return
        job = rendermod.RenderJob(
            trace=str(e.trace_path), times=list(cfg.filmstrip_times) if want_stills else [],
            video_out=str(self.work.parent / "videos" / f"{e.stem}.mp4") if cfg.video else None)
        self.queue.append(_Job(e, job, cfg.helper_limit_s(e.scenario)))
        self.poll()

    def close(self) -> None:
        """No more jobs: each child ends once it has finished what it holds."""
        self.closed = True
        self.poll()

    @property
    def busy(self) -> bool:
        """A job is queued or rendering, or more may come to a child waiting for them."""
        return bool(self.queue) or any(c.job is not None or not self.closed for c in self.children)

    @property
    def workers(self) -> list[WorkerProcess]:
        """What to wait on: the children."""
        return [c.worker for c in self.children]

    def grow(self, max_children: int) -> None:
        """Start more children (up to ``max_children``) while jobs wait and every child is on one."""
        while (self.confirmed and self.queue and len(self.children) < max_children
               and all(c.job is not None for c in self.children)):
            if not self._spawn():
                return
        self.poll()

    # ---- the loop
    def poll(self) -> None:
        """Take what the children did, handle the ones that ended, send the next jobs."""
        for c in list(self.children):
            out = c.worker.poll()
            if c.worker.is_ready:
                self.confirmed = c.backend
            if out is not None:
                self._ended(c, out)
        if self.queue and not self.children and not self.summary.unavailable:
            self._spawn()
        for c in list(self.children):
            if c.job is None:
                if self.queue:
                    c.job = self.queue.pop(0)
                    c.worker.submit(c.job.job, c.job.limit_s)
                elif self.closed:
                    c.worker.stop()
                    self.children.remove(c)
        if not self.children and not self.queue:
            self.t_end = self.t_end or time.perf_counter()

    def _ended(self, c: _Child, out: Outcome) -> None:
        job, c.job = c.job, None
        if out.end == DIED:
            self.interrupted(out.returncode, "the rendering" + (f" of {job.episode.stem}" if job else ""))
        if out.starting:  # no GL context (or none in time): the next backend takes the jobs
            self.children.remove(c)
            c.worker.kill()
            self.summary.failures[c.backend] = out.detail
            if job is not None:
                self.queue.insert(0, job)
            if self._backend() is None:
                self.summary.unavailable = "; ".join(f"{b}: {w}" for b, w in self.summary.failures.items())
                self.queue.clear()
            return
        if job is None:
            return
        if out.finished:
            if out.value is not None:
                job.episode.frames = out.value
            self.summary.backend = c.backend
        elif out.end == TIMEOUT:  # the next jobs get a new child (the worker starts one)
            job.episode.render_error = f"rendering took longer than {job.limit_s:g} s (stopped)"
        else:
            job.episode.render_error = out.detail if out.end != DIED else f"the render process died ({out.detail})"

    def kill(self) -> None:
        """Stop every child now (the comparison failed or was interrupted, or no job is left for it)."""
        for c in self.children:
            c.worker.kill()
        self.children.clear()

    @property
    def wall_s(self) -> float:
        """From the first child's start to the last job's end."""
        return 0.0 if self.t0 is None else max(0.0, (self.t_end or time.perf_counter()) - self.t0)


__all__ = ["RenderPool"]
