"""Scheduling a comparison: up to ``jobs`` forked children busy with its episodes, its frames beside them.

The episodes run in a pool of up to ``jobs`` children (:class:`~workbench.worker.WorkerProcess`,
forked: nothing is imported twice), each running one episode at a time, many in its life
(:mod:`workbench.compare.children`): a child constructs each reference once (a policy is loaded
once per child; every episode gets a fresh copy).  The episodes go longest first
(:func:`next_episode`), each to a child that holds its reference where one is idle.  Whatever
happens in an episode -- an exception, a divergence, even a crash of the interpreter -- becomes
that episode's ``status`` and ``reason`` and the others complete: a child that dies takes only
its current episode with it.  The filmstrip frames (and ``--video`` MP4s) are rendered by
:class:`~workbench.compare.rendering.RenderPool`, each episode's as soon as it has finished; the
linearised analysis runs in a child beside the episodes.

Every episode has a wall-clock limit (:meth:`CompareConfig.episode_limit_s`) from when its child
takes it: past it the child is killed and the episode marked ``timeout``.  A child killed by an
interrupting signal (:data:`~workbench.worker.INTERRUPTS`) that the comparison did not get itself
ends the run as interrupted (:class:`EpisodeInterrupted`): nothing is installed over the previous
outputs.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import re
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.analysis.metrics import EpisodeMetrics
from workbench.compare.children import SERVER, AnalysisJob, EpisodeJob
from workbench.compare.outputs import WORK_DIR
from workbench.compare.rendering import RenderPool
from workbench.paper import PAPER_AMPLITUDE
from workbench.results.compare import CompareConfig, EpisodeOutcome, ReferenceInfo, RenderSummary
from workbench.sim.render import describe_backend
from workbench.worker import DIED, FINISHED, TIMEOUT, Outcome, WorkerProcess, interrupted, signal_name, wait


def slug(text: str) -> str:
    """A file-name-safe form of ``text``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "reference"


class EpisodeInterrupted(KeyboardInterrupt):
    """A child was killed by an interrupting signal the comparison did not get: the run is not trusted."""


def check_interrupted(returncode: int | None, what: str) -> None:
    """A child killed by an interrupting signal we did not send ends the run (nothing is installed)."""
    if interrupted(returncode):
        raise EpisodeInterrupted(f"{what} was killed by {signal_name(-returncode)}")  # type: ignore[operator]


def angle_text(q2_0: float) -> str:
    """``+0.100`` where three decimals are exact, else every digit the float needs (``+0.1004``).

    Distinct angles get distinct names; the usual ones keep their short name.
    """
    text = f"{q2_0:+.3f}"
    return text if float(text) == q2_0 else f"{q2_0:+}"


def episode_stem(name: str, q2_0: float) -> str:
    return f"{slug(name)}_q2_{angle_text(q2_0)}"


def next_episode(pending: Sequence[str], costs: Mapping[str, Sequence[float]], running: Sequence[str]) -> int:
    """Which of the ``pending`` episodes (their references' specs, in the plan's order) to start next.

    Longest first, so that the comparison ends on short episodes with every core busy: first the
    first episode of each reference not yet seen (in the plan's order: its cost is learnt), then
    those of the references whose finished episodes (``costs``: wall times [s]) took longest on
    average; a reference with one ``running`` and none finished waits until its cost is known.
    """
    def expected(spec: str) -> float:
        done = costs.get(spec)
        if done:
            return sum(done) / len(done)
        return -1.0 if spec in running else math.inf

    return max(range(len(pending)), key=lambda i: (expected(pending[i]), -i))


@dataclass
class _Child:
    """A child of the pool, the references it holds and what it runs (an episode, the analysis, nothing)."""

    worker: WorkerProcess
    specs: set[str] = field(default_factory=set)
    episode: EpisodeOutcome | None = None
    analysis: bool = False
    started: float = 0.0

    @property
    def idle(self) -> bool:
        return self.episode is None and not self.analysis


class Scheduler:
    """Keeps up to ``jobs`` children busy with the episodes and the analysis; the frames beside them.

    ``renders``: the comparison's render children, started before the references were resolved
    (:meth:`render_pool`); by default started here.
    """

    def __init__(self, config: CompareConfig, staging: Path, refs: list[ReferenceInfo],
                 renders: RenderPool | None = None) -> None:
        self.config = config
        self.staging = staging
        (staging / "traces").mkdir(parents=True, exist_ok=True)
        if config.video and config.render:
            (staging / "videos").mkdir(exist_ok=True)
        self.refs = refs
        self.episodes: list[EpisodeOutcome] = []
        self.pending: list[EpisodeOutcome] = []
        self.children: list[_Child] = []
        self.costs: dict[str, list[float]] = {}  # each reference's finished episodes' wall times [s]
        self.analysis: dict[str, Any] | None = None
        self._analysis_due = False
        self.renders = renders if renders is not None else self.render_pool(config, staging)
        self.render = self.renders.summary
        self.slots: dict[int, int] = {}  # id(episode) -> its progress slot
        self.progress: Any = None
        self.done_sim = 0.0
        self.total_sim = 0.0
        self.bar: Any = None
        self._last_draw = 0.0

    @classmethod
    def render_pool(cls, config: CompareConfig, staging: Path) -> RenderPool:
        """The render children of a comparison with outputs under ``staging``, the first one started."""
        pool = RenderPool(config, staging / WORK_DIR, RenderSummary(requested=config.render), check_interrupted)
        pool.start()
        return pool

    # ---- the plan
    def plan(self) -> None:
        stems: set[str] = set()
        for ref in self.refs:
            for i, sc in enumerate(self.config.scenarios()):
                stem = base = episode_stem(ref.name, sc.q2_0)
                n = 1
                while stem in stems:  # names that slug alike ("a b", "a_b")
                    n += 1
                    stem = f"{base}-{n}"
                stems.add(stem)
                status, reason = ("failed", ref.error) if ref.error is not None else ("not run", "")
                e = EpisodeOutcome(ref, sc, i, stem, EpisodeMetrics.failed(ref.name, sc, status, reason,
                                                                            PAPER_AMPLITUDE))
                self.episodes.append(e)
                if ref.error is None:
                    self.slots[id(e)] = len(self.pending)
                    self.pending.append(e)
        self.progress = mp.get_context("fork").Array("d", max(1, len(self.pending)), lock=False)
        self.total_sim = sum(e.scenario.duration_s for e in self.pending)
        self._analysis_due = bool(self.pending) and self.config.analysis

    # ---- starting
    def _child_for(self, spec: str | None) -> _Child:
        """An idle child holding ``spec`` (constructed there once), else the idle one holding least, or a new one."""
        idle = sorted((c for c in self.children if c.idle), key=lambda c: (spec not in c.specs, len(c.specs)))
        if idle:
            return idle[0]
        child = _Child(WorkerProcess(SERVER, self.progress, fork=True))
        self.children.append(child)
        return child

    def _start_next(self) -> None:
        if self._analysis_due:  # first: it is short and nothing waits on it
            self._analysis_due = False
            child = self._child_for(None)
            child.analysis = True
            child.worker.submit(AnalysisJob(self.config.base), self.config.helper_limit_s(self.config.base))
        else:
            running = [c.episode.reference.spec for c in self.children if c.episode is not None]
            e = self.pending.pop(next_episode([p.reference.spec for p in self.pending], self.costs, running))
            child = self._child_for(e.reference.spec)
            child.specs.add(e.reference.spec)
            child.episode = e
            job = EpisodeJob(e.reference.spec, e.reference.name, e.scenario,
                             str(self.staging / "traces" / f"{e.stem}.npz"), self.slots[id(e)],
                             self.config.full_traces)
            child.worker.submit(job, self.config.episode_limit_s(e.scenario))
        child.started = time.monotonic()

    @property
    def _running(self) -> int:
        return sum(not c.idle for c in self.children)

    # ---- finishing
    def _finish(self, child: _Child, out: Outcome) -> None:
        if child.analysis:
            child.analysis = False
            if out.end != FINISHED:
                check_interrupted(out.returncode, "the analysis")
            self.analysis = out.value if out.finished else {"error": out.detail}
            return
        e = child.episode
        assert e is not None
        child.episode = None
        if out.finished:
            e.metrics, traced = out.value
            if traced:
                e.trace_path = self.staging / "traces" / f"{e.stem}.npz"
                self.renders.submit(e)
        else:
            if out.end == DIED:
                check_interrupted(out.returncode, f"episode {e.stem}")
            status = {DIED: "crashed", TIMEOUT: "timeout"}.get(out.end, "failed")
            reason = {DIED: f"its process died ({out.detail})",
                      TIMEOUT: f"no result within {self.config.episode_limit_s(e.scenario):g} s "
                               "(the episode's time limit, --episode-timeout)"}.get(out.end, out.detail)
            e.metrics = EpisodeMetrics.failed(e.reference.name, e.scenario, status, reason, PAPER_AMPLITUDE)
        self.costs.setdefault(e.reference.spec, []).append(time.monotonic() - child.started)
        self.done_sim += e.scenario.duration_s
        self.progress[self.slots[id(e)]] = 0.0

    def _retire_idle(self) -> None:
        """Once no episode is left to start, the idle children stop (what they hold is freed)."""
        if not self.pending and not self._analysis_due:
            for c in [c for c in self.children if c.idle]:
                c.worker.stop()
                self.children.remove(c)

    # ---- the loop
    def _update_bar(self) -> None:
        if self.bar is None or self.bar.disable:
            return
        now = time.perf_counter()
        if now - self._last_draw < 0.1 and self._running:
            return
        self._last_draw = now
        running = sum(float(self.progress[self.slots[id(c.episode)]]) * c.episode.scenario.duration_s
                      for c in self.children if c.episode is not None)
        self.bar.n = round(min(self.done_sim + running, self.total_sim), 1)
        self.bar.set_postfix_str(f"{sum(c.episode is not None for c in self.children)} running", refresh=False)
        self.bar.refresh()

    def run(self) -> None:
        self.plan()
        from tqdm import tqdm

        tqdm.monitor_interval = 0
        self.bar = tqdm(total=round(self.total_sim, 1), unit="sim s", desc="compare", file=sys.stderr,
                        disable=None if self.config.progress else True, leave=True, dynamic_ncols=True,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim s "
                                   "[{elapsed}<{remaining}{postfix}]")
        renders = self.renders
        try:
            while True:
                while self._running < self.config.jobs and (self.pending or self._analysis_due):
                    self._start_next()
                if not self.pending and not any(c.episode is not None for c in self.children):
                    renders.close()  # no episode is left to give it a job
                elif not self.pending:  # the free slots can take render children for a long queue
                    renders.grow(1 + self.config.jobs - self._running)
                if not self._running and not renders.busy:
                    break
                busy = [c.worker for c in self.children if not c.idle]
                wait(busy + renders.workers, timeout=0.25 if self.bar is not None and not self.bar.disable else 1.0)
                for c in [c for c in self.children if not c.idle]:
                    if (out := c.worker.poll()) is not None:
                        self._finish(c, out)
                renders.poll()
                self._retire_idle()
                self._update_bar()
        finally:
            for c in self.children:
                if c.idle:
                    c.worker.stop()
                else:
                    c.worker.kill()
            self.children.clear()
            renders.kill()
            self.bar.close()
        self.render.wall_s = renders.wall_s
        if self.render.backend:
            self.render.backend_description = describe_backend(self.render.backend)


__all__ = ["EpisodeInterrupted", "Scheduler", "angle_text", "episode_stem", "next_episode", "slug"]
