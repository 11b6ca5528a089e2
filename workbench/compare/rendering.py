"""The comparison's frames: render children started before the episodes, fed each trace as it is written.

A render child (:func:`workbench.sim.render.serve`) spends about a second before its first frame
-- its interpreter, ``mujoco``, the GL context, the scene -- and about 0.1 s a filmstrip after
that.  Started when the comparison starts, that second runs while this process imports,
resolves the references and loads the kernels (one core idle then); each finished episode's job
is sent at once, so the frames are done a moment after the last episode rather than a second
and more after it.  :class:`RenderPool` owns those children for :class:`~.scheduler.Scheduler`:

* the backends are tried in turn (:func:`~workbench.sim.render.candidate_backends`): a child that
  cannot make a GL context exits with :data:`~workbench.sim.render.EXIT_NO_GL`, and the next
  backend gets its jobs; when none can, the comparison says why (``RenderSummary.unavailable``);
* a job has the comparison's helper time limit (:meth:`CompareConfig.helper_limit_s`) from when
  it is sent: past it the child is killed, the job marked, and the next jobs go to a new child;
* a child that dies takes only the job it was on; once no episode is left to start, free
  episode slots take extra children for a long queue (``--video``: an MP4 per episode);
* a child killed by an interrupting signal the comparison did not send ends the run
  (``interrupted``, the scheduler's check).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import workbench.sim.render as rendermod
from workbench.results.compare import CompareConfig, EpisodeOutcome, RenderSummary


@dataclass
class _Job:
    episode: EpisodeOutcome
    path: Path  # the job's JSON
    frames_out: Path | None
    limit_s: float


@dataclass
class _Child:
    proc: Any
    backend: str
    err: Path  # its stderr
    started: float
    limit_s: float  # until ready
    ready: bool = False
    job: _Job | None = None  # the job it is on
    sent_at: float = 0.0
    ending: bool = False  # told there is nothing more
    killed: bool = False  # by us (a time limit)
    buf: bytes = b""
    done: list[str] = field(default_factory=list)

    def close_pipes(self) -> None:
        """Its stdin and stdout closed here (the child has ended)."""
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except (BrokenPipeError, OSError):  # stdin's unwritten line: the child is gone
                pass

    def overdue(self, now: float) -> bool:
        if self.job is not None:
            return now - self.sent_at > self.job.limit_s
        return not self.ready and now - self.started > self.limit_s


def _exit_text(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"was killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


class RenderPool:
    """The comparison's render children: started early, fed jobs as the episodes finish."""

    def __init__(self, config: CompareConfig, work: Path, summary: RenderSummary,
                 interrupted: Callable[[int | None, str], None]) -> None:
        """``work``: the comparison's scratch folder (``WORK_DIR`` under its staging; ``videos/`` beside it);
        ``interrupted(code, what)``: raises where ``code`` says a child was interrupted from outside."""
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
        self._n = 0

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
        self.work.mkdir(parents=True, exist_ok=True)
        err = self.work / f"render-{self._n}.err"
        self._n += 1
        with open(err, "wb") as fh:
            proc = rendermod.serve(backend, fh)
        os.set_blocking(proc.stdout.fileno(), False)
        now = time.monotonic()
        self.children.append(_Child(proc, backend, err, now, self.config.helper_limit_s(self.config.base)))
        self.t0 = self.t0 or time.perf_counter()
        return True

    def start(self) -> None:
        """The first child, before any job (its start-up overlaps the comparison's own)."""
        if self.config.render and os.name != "posix":  # the scheduler waits on the pipes' file descriptors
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
        frames_out = self.work / f"{e.stem}.frames.npz" if want_stills else None
        job = rendermod.RenderJob(
            trace=str(e.trace_path), times=list(cfg.filmstrip_times) if want_stills else [],
            frames_out=str(frames_out) if frames_out else None,
            video_out=str(self.work.parent / "videos" / f"{e.stem}.mp4") if cfg.video else None)
        path = self.work / f"{e.stem}.render.json"
        job.write(path)
        self.queue.append(_Job(e, path, frames_out, cfg.helper_limit_s(e.scenario)))
        self.poll()

    def close(self) -> None:
        """No more jobs: each child ends once it has finished what it holds."""
        self.closed = True
        self.poll()

    @property
    def busy(self) -> bool:
        """A job is queued or rendering, or a child told to end has not yet ended."""
        return bool(self.queue) or any(c.proc.poll() is None and (c.job is not None or c.ending or not self.closed)
                                       for c in self.children)

    def handles(self) -> list[int]:
        """What to wait on: the children's stdout."""
        return [c.proc.stdout.fileno() for c in self.children if c.proc.poll() is None]

    def grow(self, max_children: int) -> None:
        """Start more children (up to ``max_children``) while jobs wait and every child is on one."""
        while (self.confirmed and self.queue and len(self._live()) < max_children
               and all(c.job is not None for c in self._live())):
            if not self._spawn():
                return
        self.poll()

    def _live(self) -> list[_Child]:
        return [c for c in self.children if c.proc.poll() is None and not c.ending]

    # ---- the loop
    def poll(self) -> None:
        """Read what the children said, finish the jobs they did, handle the ones that ended, send the next jobs."""
        now = time.monotonic()
        for c in list(self.children):
            self._read(c)
            if c.proc.poll() is None and c.overdue(now):
                c.killed = True
                c.proc.kill()
                c.proc.wait()
            if c.proc.poll() is not None:
                self._read(c)
                self.children.remove(c)
                self._ended(c)
        if self.queue and not self._live() and not self.summary.unavailable:
            self._spawn()
        for c in self._live():
            if c.ready and c.job is None:
                if self.queue:
                    self._send(c, self.queue.pop(0))
                elif self.closed:
                    self._end(c)
        if not self.children and not self.queue:
            self.t_end = self.t_end or time.perf_counter()

    def _send(self, c: _Child, job: _Job) -> None:
        try:
            c.proc.stdin.write(f"{job.path}\n")
            c.proc.stdin.flush()
        except (BrokenPipeError, OSError):  # it died: its exit is handled at the next poll
            self.queue.insert(0, job)
            return
        c.job, c.sent_at = job, time.monotonic()

    def _end(self, c: _Child) -> None:
        c.ending = True
        try:  # a line, not EOF: the processes forked since it started hold this pipe's end too
            c.proc.stdin.write(f"{rendermod.END}\n")
            c.proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass

    def _read(self, c: _Child) -> None:
        fd = c.proc.stdout.fileno()  # non-blocking (_spawn): read what is there, no more
        while True:
            try:
                chunk = os.read(fd, 65536)
            except (BlockingIOError, InterruptedError):
                break
            if not chunk:
                break
            c.buf += chunk
        *lines, c.buf = c.buf.split(b"\n")
        for raw in lines:
            line = raw.decode(errors="replace").strip()
            if line == rendermod.READY:
                c.ready = True
                self.confirmed = c.backend
            elif line.startswith(rendermod.DONE + " ") and c.job is not None:
                job, c.job = c.job, None
                self._finished(job, c.backend)

    def _finished(self, job: _Job, backend: str) -> None:
        e = job.episode
        failed = rendermod.error_path(job.path)
        if failed.exists():
            e.render_error = failed.read_text().strip()
            return
        if job.frames_out is not None and job.frames_out.exists():
            with np.load(job.frames_out) as z:
                e.frames = {k: np.asarray(z[k]) for k in z.files}
        self.summary.backend = backend

    def _ended(self, c: _Child) -> None:
        code = c.proc.returncode
        c.close_pipes()
        text = c.err.read_text(errors="replace") if c.err.exists() else ""
        why = rendermod.last_line(text) if text.strip() else ""
        job = c.job
        if not c.killed:
            self.interrupted(code, "the rendering" + (f" of {job.episode.stem}" if job else ""))
        if not c.ready:  # no GL context (EXIT_NO_GL), or none in time: the next backend takes the jobs
            self.summary.failures[c.backend] = (
                f"no GL context within {c.limit_s:g} s (stopped)" if c.killed
                else why or f"the render process {_exit_text(code)}")
            if self._backend() is None:
                self.summary.unavailable = "; ".join(f"{b}: {w}" for b, w in self.summary.failures.items())
                self.queue.clear()
            return
        if job is not None:  # it died on this job (or ran out of its time): the next jobs get a new child
            job.episode.render_error = (f"rendering took longer than {job.limit_s:g} s (stopped)" if c.killed
                                        else why or f"the render process {_exit_text(code)}")

    def kill(self) -> None:
        """Stop every child now (the comparison failed or was interrupted, or no job is left for it)."""
        for c in self.children:
            if c.proc.poll() is None:
                c.proc.kill()
            c.proc.wait()
            c.close_pipes()
        self.children.clear()

    @property
    def wall_s(self) -> float:
        """From the first child's start to the last job's end."""
        return 0.0 if self.t0 is None else max(0.0, (self.t_end or time.perf_counter()) - self.t0)


__all__ = ["RenderPool"]
