"""Scheduling a comparison: up to ``jobs`` child processes busy with its episodes, its frames beside them.

The episodes run in a pool of up to ``jobs`` worker processes (forked where the platform
allows, so nothing is imported twice), each running one episode at a time, many in its life
(:func:`~workbench.compare.children.worker_main`): a worker imports once and constructs each
reference once (a policy is loaded once per worker; every episode gets a fresh copy).  The
episodes go longest first, as measured in the run (:meth:`Scheduler._next_episode`), to a worker
that holds their reference where one is idle.  Whatever happens
in an episode -- an exception, a divergence, even a crash of the interpreter -- becomes that
episode's ``status`` and ``reason`` and the others complete: a worker that dies takes only its
current episode with it and the next episode gets a new worker.  The filmstrip frames (and
``--video`` MP4s) are rendered by render children started with the comparison
(:mod:`workbench.compare.rendering`), each episode's as soon as it has finished; the linearised
analysis runs in a child beside the episodes.

Every episode has a wall-clock limit (:meth:`CompareConfig.episode_limit_s`) from when its
worker takes it: past it the worker is killed and the episode marked ``timeout``.  The children
keep the comparison's signal dispositions: where it ignores Ctrl-C (``trap '' INT``), so do they.
A child killed by an interrupting signal (:data:`INTERRUPTS`) that the comparison did not get
itself ends the run as interrupted (:class:`EpisodeInterrupted`): nothing is installed over the
previous outputs.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait as mp_wait
from pathlib import Path
from typing import Any

from workbench.analysis.metrics import EpisodeMetrics
from workbench.compare.children import analysis_child, worker_main
from workbench.compare.outputs import WORK_DIR
from workbench.compare.rendering import RenderPool
from workbench.paper import PAPER_AMPLITUDE
from workbench.results.compare import CompareConfig, EpisodeOutcome, ReferenceInfo, RenderSummary
from workbench.sim.render import describe_backend


def slug(text: str) -> str:
    """A file-name-safe form of ``text``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "reference"


#: signals that stop a run from outside (Ctrl-C, kill, a closed terminal, Ctrl-\\), not a crash of its own
INTERRUPTS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


class EpisodeInterrupted(KeyboardInterrupt):
    """A child was killed by an interrupting signal the comparison did not get: the run is not trusted."""


def angle_text(q2_0: float) -> str:
    """``+0.100`` where three decimals are exact, else every digit the float needs (``+0.1004``).

    Distinct angles get distinct names; the usual ones keep their short name.
    """
    text = f"{q2_0:+.3f}"
    return text if float(text) == q2_0 else f"{q2_0:+}"


def episode_stem(name: str, q2_0: float) -> str:
    return f"{slug(name)}_q2_{angle_text(q2_0)}"


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


@dataclass
class _Worker:
    """A worker process of the pool, its end of the pipe, the references it holds and its episode."""

    process: Any
    conn: Any
    specs: set[str]
    task: _Task | None = None


@dataclass
class _Task:
    kind: str  # "episode" | "analysis"
    key: str
    start: Callable[[], Any]
    handle: Any = None  # the process (analysis) or the _Worker (episode)
    episode: EpisodeOutcome | None = None
    slot: int = 0
    started: float = 0.0  # time.monotonic() at its start
    limit_s: float = math.inf  # wall-clock limit
    killed: bool = False  # by us (its time limit)


class _Background:
    """Jobs run one after the other by a thread of this process while it waits on its children.

    Stopped (:meth:`stop`: its jobs run to the end, the thread joined) before this process forks,
    and started again by the next :meth:`put`.  A job that raises is dropped (the report reads a
    trace again where one could not be read here).
    """

    _STOP = object()

    def __init__(self) -> None:
        self.jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.thread: threading.Thread | None = None

    def put(self, job: Callable[[], Any]) -> None:
        if self.thread is None:
            self.thread = threading.Thread(target=self._run, name="compare-background", daemon=True)
            self.thread.start()
        self.jobs.put(job)

    def _run(self) -> None:
        while (job := self.jobs.get()) is not self._STOP:
            try:
                job()
            except Exception:  # dropped: see the class docstring
                pass

    def stop(self, wait: bool = True) -> None:
        """The queued jobs done and the thread ended (``wait=False``: told to end, not waited for)."""
        if self.thread is None:
            return
        self.jobs.put(self._STOP)
        if wait:
            self.thread.join()
        self.thread = None


class Scheduler:
    """Keeps up to ``jobs`` child processes busy with the episodes and the analysis; the frames beside them.

    ``renders``: the comparison's render children, started before the references were resolved
    (:meth:`render_pool`); by default started here.  ``load_traces``: read each finished episode's
    trace into its :class:`EpisodeOutcome` while the children run (this process waits on them
    meanwhile), so that the report's forked parts share it instead of each reading it again.
    ``idle``: more to do in this process while it waits (say, importing what comes after).  Both
    run in one background thread (:class:`_Background`), so that a child that finishes meanwhile
    gets its next episode at once; it is stopped before any fork and when the run ends.
    """

    def __init__(self, config: CompareConfig, staging: Path, refs: list[ReferenceInfo],
                 renders: RenderPool | None = None, load_traces: bool = False,
                 idle: Sequence[Callable[[], Any]] = ()) -> None:
        self.config = config
        self.staging = staging
        self.work = staging / WORK_DIR
        self.work.mkdir(parents=True, exist_ok=True)
        (staging / "traces").mkdir(exist_ok=True)
        if config.video and config.render:
            (staging / "videos").mkdir(exist_ok=True)
        self.refs = refs
        methods = mp.get_all_start_methods()
        self.ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        self.episodes: list[EpisodeOutcome] = []
        self.pending: list[_Task] = []
        self.running: list[_Task] = []
        self.workers: list[_Worker] = []
        self.costs: dict[str, list[float]] = {}  # each reference's finished episodes' wall times [s]
        self.load_traces = load_traces
        self._idle = list(idle)
        self.background = _Background()
        self.analysis: dict[str, Any] | None = None
        self.renders = renders if renders is not None else self.render_pool(config, staging)
        self.render = self.renders.summary
        self.progress = None
        self.done_sim = 0.0
        self.total_sim = 0.0
        self.bar: Any = None
        self._last_draw = 0.0

    @classmethod
    def render_pool(cls, config: CompareConfig, staging: Path) -> RenderPool:
        """The render children of a comparison with outputs under ``staging``, the first one started."""
        pool = RenderPool(config, staging / WORK_DIR, RenderSummary(requested=config.render), cls._check_interrupted)
        pool.start()
        return pool

    # ---- building the task list
    def plan(self) -> None:
        scenarios = self.config.scenarios()
        runnable: list[tuple[EpisodeOutcome, int]] = []
        stems: set[str] = set()
        for ref in self.refs:
            for i, sc in enumerate(scenarios):
                stem = base = episode_stem(ref.name, sc.q2_0)
                n = 1
                while stem in stems:  # names that slug alike ("a b", "a_b")
                    n += 1
                    stem = f"{base}-{n}"
                stems.add(stem)
                if ref.error is not None:
                    m = EpisodeMetrics.failed(ref.name, sc, "failed", ref.error, PAPER_AMPLITUDE)
                    self.episodes.append(EpisodeOutcome(ref, sc, i, stem, m))
                else:
                    e = EpisodeOutcome(ref, sc, i, stem, EpisodeMetrics.failed(ref.name, sc, "not run", "",
                                                                                PAPER_AMPLITUDE))
                    self.episodes.append(e)
                    runnable.append((e, len(runnable)))
        self.progress = self.ctx.Array("d", max(1, len(runnable)), lock=False)
        self.total_sim = sum(e.scenario.duration_s for e, _ in runnable)
        if runnable and self.config.analysis:
            self.pending.append(_Task("analysis", "analysis", self._start_analysis,
                                      limit_s=self.config.helper_limit_s(self.config.base)))
        for e, slot in runnable:
            self.pending.append(_Task("episode", e.stem, lambda: None, episode=e, slot=slot,
                                      limit_s=self.config.episode_limit_s(e.scenario)))

    # ---- the pool
    def _spawn_worker(self) -> _Worker:
        self.background.stop()  # no fork while another thread runs (it may hold a lock the child would copy)
        ours, theirs = self.ctx.Pipe()
        p = self.ctx.Process(target=worker_main, name=f"compare-worker-{len(self.workers)}", daemon=True,
                             args=(theirs, self.progress))
        p.start()
        theirs.close()
        w = _Worker(p, ours, set())
        self.workers.append(w)
        return w

    def _expected_s(self, spec: str) -> float:
        """What an episode of ``spec`` is expected to take [s]: the mean of its finished ones; ``inf`` where
        none has started (its first is run early, to learn it), ``-1`` where one runs but none finished."""
        done = self.costs.get(spec)
        if done:
            return sum(done) / len(done)
        started = any(t.episode is not None and t.episode.reference.spec == spec for t in self.running)
        return -1.0 if started else math.inf

    def _next_episode(self) -> tuple[_Task, _Worker]:
        """The pending episode to start and the worker for it (there is room for one more task).

        Longest first (the comparison then ends on short episodes, both cores busy to the end): the
        first episode of each reference in the plan's order, to learn what its episodes take, then
        those of the references whose episodes took longest (:meth:`_expected_s`).  It goes to an
        idle worker that holds its reference (constructed there once), else to the idle one holding
        least, or to a new one.
        """
        episodes = [t for t in self.pending if t.kind == "episode"]
        expected = {spec: self._expected_s(spec) for spec in {t.episode.reference.spec for t in episodes
                                                              if t.episode is not None}}
        order = {id(t): i for i, t in enumerate(episodes)}
        task = max(episodes, key=lambda t: (expected[t.episode.reference.spec] if t.episode else -1.0,
                                            -order[id(t)]))
        spec = task.episode.reference.spec if task.episode is not None else None
        idle = sorted((w for w in self.workers if w.task is None), key=lambda w: (spec not in w.specs, len(w.specs)))
        return task, (idle[0] if idle else self._spawn_worker())

    def _start_episode(self) -> _Task:
        task, w = self._next_episode()
        self.pending.remove(task)
        e = task.episode
        assert e is not None
        w.task = task
        w.specs.add(e.reference.spec)
        task.handle = w
        w.conn.send((e.reference.spec, e.reference.name, e.scenario.to_dict(),
                     str(self.staging / "traces" / f"{e.stem}.npz"), str(self.work / f"{e.stem}.json"),
                     task.slot, self.config.full_traces))
        return task

    def _retire(self, w: _Worker) -> None:
        """Drop a worker from the pool (a dead one is joined; a live one told to stop)."""
        if w in self.workers:
            self.workers.remove(w)
        if w.process.is_alive():
            try:
                w.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        else:
            w.process.join()
        w.conn.close()

    def _retire_idle(self) -> None:
        """Once no episode is left to start, the idle workers stop (what they hold is freed)."""
        if not any(t.kind == "episode" for t in self.pending):
            for w in [w for w in self.workers if w.task is None]:
                self._retire(w)

    def _start_analysis(self) -> Any:
        self.background.stop()  # (no fork beside another thread; see _spawn_worker)
        p = self.ctx.Process(target=analysis_child, name="analysis", daemon=True,
                             args=(self.config.base.to_dict(), str(self.work / "analysis.json")))
        p.start()
        return p

    # ---- finishing tasks
    def _finish_episode(self, task: _Task) -> None:
        e = task.episode
        assert e is not None
        w = task.handle
        slot = task.slot
        answered = False
        if not task.killed and w.conn.poll():
            try:
                w.conn.recv()
                answered = True
            except (EOFError, OSError):  # the worker died: its pipe closed
                pass
        w.task = None
        if not answered:  # dead (or killed by us): out of the pool
            w.process.join()
            self._retire(w)
        result_file = self.work / f"{e.stem}.json"
        if result_file.exists():  # written atomically, after the trace: complete (even if it ran out of time just then)
            res = json.loads(result_file.read_text())
        elif task.killed:
            res = {"ok": False, "status": "timeout",
                   "reason": f"no result within {task.limit_s:g} s (the episode's time limit, --episode-timeout)"}
        else:
            code = w.process.exitcode
            self._check_interrupted(code, f"episode {e.stem}")
            if code is not None and code < 0:
                why = f"killed by signal {_signal_name(-code)}"
            else:
                why = f"exited with code {code}"
            res = {"ok": False, "status": "crashed", "reason": f"the episode's process {why}"}
        if res.get("ok"):
            e.metrics = EpisodeMetrics.from_dict(res["metrics"])
            e.trace_path = self.staging / "traces" / f"{e.stem}.npz"
            self.renders.submit(e)
            if self.load_traces:
                self.background.put(e.trace)
        else:
            e.metrics = EpisodeMetrics.failed(e.reference.name, e.scenario, res.get("status", "failed"),
                                              res.get("reason", ""), PAPER_AMPLITUDE)
        self.costs.setdefault(e.reference.spec, []).append(time.monotonic() - task.started)
        self.done_sim += e.scenario.duration_s
        if self.progress is not None:
            self.progress[slot] = 0.0

    @staticmethod
    def _check_interrupted(code: int | None, what: str) -> None:
        """A child killed by an interrupting signal we did not send ends the run (nothing is installed)."""
        if code is not None and code < 0 and -code in INTERRUPTS:
            raise EpisodeInterrupted(f"{what} was killed by {_signal_name(-code)}")

    def _finish(self, task: _Task) -> None:
        if task.kind == "episode":
            self._finish_episode(task)
        elif task.kind == "analysis":
            f = self.work / "analysis.json"
            if f.exists():
                res = json.loads(f.read_text())
            elif task.killed:
                res = {"ok": False, "reason": f"no result within {task.limit_s:g} s (stopped)"}
            else:
                self._check_interrupted(task.handle.exitcode, "the analysis")
                res = {"ok": False, "reason": f"the analysis process exited with code {task.handle.exitcode}"}
            self.analysis = res.get("analysis") if res.get("ok") else {"error": res.get("reason", "")}

    # ---- the loop
    def _done(self, task: _Task) -> bool:
        h = task.handle
        if task.kind == "episode":  # answered (or its pipe closed), or the worker is gone
            return h.conn.poll() or h.process.exitcode is not None
        return h.exitcode is not None

    def _update_bar(self) -> None:
        if self.bar is None or self.bar.disable:
            return
        now = time.perf_counter()
        if now - self._last_draw < 0.1 and self.running:
            return
        self._last_draw = now
        running = 0.0
        for t in self.running:
            if t.kind == "episode" and t.episode is not None and self.progress is not None:
                running += float(self.progress[t.slot]) * t.episode.scenario.duration_s
        self.bar.n = round(min(self.done_sim + running, self.total_sim), 1)
        self.bar.set_postfix_str(f"{sum(1 for t in self.running if t.kind == 'episode')} running", refresh=False)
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
            while self.pending or self.running or renders.busy:
                while len(self.running) < self.config.jobs and self.pending:
                    if self.pending[0].kind == "episode":
                        task = self._start_episode()
                    else:
                        task = self.pending.pop(0)
                        task.handle = task.start()
                    task.started = time.monotonic()
                    self.running.append(task)
                if self._idle and any(t.kind == "episode" for t in self.running):  # the workers forked
                    for job in self._idle:
                        self.background.put(job)
                    self._idle.clear()
                if not any(t.kind == "episode" for t in self.pending + self.running):
                    renders.close()  # no episode is left to give it a job
                if not self.pending:  # the free slots can take render children for a long queue
                    renders.grow(1 + self.config.jobs - len(self.running))
                if not self.running and not renders.busy:
                    break
                now = time.monotonic()
                wait_s = min([0.25] + [max(0.0, t.started + t.limit_s - now) for t in self.running])
                handles: list[Any] = renders.handles()
                for t in self.running:
                    if t.kind == "episode":
                        handles += [t.handle.conn, t.handle.process.sentinel]
                    else:
                        handles.append(t.handle.sentinel)
                if handles:
                    mp_wait(handles, timeout=wait_s)
                else:
                    time.sleep(min(wait_s, 0.05))
                self._stop_overdue()
                for task in [t for t in self.running if self._done(t)]:
                    self.running.remove(task)
                    if task.kind != "episode":
                        task.handle.join()
                    self._finish(task)
                renders.poll()
                self._retire_idle()
                self._update_bar()
        except BaseException:
            self.background.stop(wait=False)
            raise
        finally:
            self._kill_all(self.running)
            self._stop_workers()
            renders.kill()
            self.bar.close()
        self.background.stop()  # what it was given is done (the report forks next)
        self.render.wall_s = renders.wall_s
        if self.render.backend:
            self.render.backend_description = describe_backend(self.render.backend)

    def _stop_overdue(self) -> None:
        """Kill every child past its time limit (an episode's worker); it is then finished as ``timeout``."""
        now = time.monotonic()
        for task in self.running:
            if not task.killed and now - task.started > task.limit_s and not self._done(task):
                task.killed = True
                proc = task.handle.process if task.kind == "episode" else task.handle
                try:
                    proc.kill()  # SIGKILL: a reference may ignore or handle anything gentler
                except Exception:  # already gone
                    pass
                proc.join()

    def _stop_workers(self) -> None:
        """At the end (or on an error): the idle workers are told to stop, any still there after 5 s killed."""
        workers = list(self.workers)
        for w in workers:
            self._retire(w)
        deadline = time.monotonic() + 5.0
        for w in workers:
            w.process.join(timeout=max(0.0, deadline - time.monotonic()))
            if w.process.exitcode is None:
                w.process.kill()
                w.process.join()

    @staticmethod
    def _kill_all(tasks: list[_Task]) -> None:
        """Stop the children still running: SIGTERM, then SIGKILL for those still there after 5 s."""
        for task in tasks:
            try:
                (task.handle.process if task.kind == "episode" else task.handle).terminate()
            except Exception:  # already gone
                pass
        deadline = time.monotonic() + 5.0
        for task in tasks:
            h = task.handle.process if task.kind == "episode" else task.handle
            try:
                h.join(timeout=max(0.0, deadline - time.monotonic()))
                if h.exitcode is None:
                    h.kill()
                    h.join()
            except Exception:  # already gone
                pass
