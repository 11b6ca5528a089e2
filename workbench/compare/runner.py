"""Run references x scenarios, each episode in its own process, and write the comparison.

:func:`compare` is what ``workbench compare`` calls.  Every episode runs in a child process
(forked where the platform allows, so nothing is imported twice), up to ``jobs`` at a time;
whatever happens in one of them — an exception, a singular Jacobian, a divergence, a missing
artefact, even a crash of the interpreter — is recorded as that episode's ``status`` and
``reason`` and the others complete.  A reference that cannot be loaded at all is marked on
every scenario without running.

The filmstrip frames (and ``--video`` MP4s) are rendered by :mod:`workbench.sim.render` in child
processes as soon as the episode they show has finished; the linearised analysis runs in a
child beside the episodes.

Outputs (under ``out``): ``report.pdf``, ``metrics.json`` (a list of the per-episode objects of
:func:`workbench.analysis.metrics.episode_metrics`, each plus ``optimality_gap``, ``time_to_reach``,
``reference_spec`` and ``trace``), ``metrics.csv`` (the same, flattened), ``traces/*.npz`` and,
with ``video``, ``videos/*.mp4``.  Everything is built in a hidden staging folder inside ``out``
and moved into place only when all of it is complete: an error or Ctrl-C leaves the previous
outputs untouched and no partial file behind.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import io
import json
import math
import multiprocessing as mp
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from multiprocessing.connection import wait as mp_wait
from pathlib import Path
from typing import Any

import numpy as np

import workbench.sim.render as rendermod
from workbench.paths import MODELS_DIR, PROJECT_ROOT  # noqa: F401
from workbench.scenario import Scenario

DEFAULT_REFERENCES = ("sac", "energy", "trajopt")
#: the paper's initial swing angles (section 5) [rad]
DEFAULT_Q2_0 = (0.1, 0.0, -0.05)
#: the swing amplitude the paper's SAC agent reached in 15 s [rad]
PAPER_AMPLITUDE = 0.32
#: the reference whose peak is the optimum of the optimality gap
OPTIMUM_REFERENCE = "trajopt"
PACKAGES = ("mujoco", "numpy", "scipy", "control", "casadi", "gymnasium", "stable-baselines3", "torch",
            "matplotlib", "imageio", "imageio-ffmpeg")


def default_jobs() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


# ------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class CompareConfig:
    """What to compare and how.  ``base`` carries every scenario setting except ``q2_0``."""

    references: tuple[str, ...] = DEFAULT_REFERENCES
    q2_0: tuple[float, ...] = DEFAULT_Q2_0
    base: Scenario = field(default_factory=Scenario)
    jobs: int = field(default_factory=default_jobs)
    render: bool = True
    video: bool = False
    progress: bool = True
    analysis: bool = True
    filmstrip_times: tuple[float, ...] = rendermod.FILMSTRIP_TIMES

    def __post_init__(self) -> None:
        if not self.references:
            raise ValueError("no reference to compare")
        if not self.q2_0:
            raise ValueError("no initial angle to compare")
        if self.jobs < 1:
            raise ValueError(f"jobs = {self.jobs}: need at least 1")
        self.scenarios()  # validates every q2_0

    def scenarios(self) -> list[Scenario]:
        """One scenario per initial angle (validated)."""
        return [self.base.replace(q2_0=float(q)) for q in self.q2_0]


@dataclass
class ReferenceInfo:
    """A reference as the comparison knows it."""

    name: str  # display name, unique within a comparison
    spec: str  # what the user passed
    target: str = ""  # module:Class it resolved to
    error: str | None = None  # why it could not be loaded
    is_optimum: bool = False
    is_sac: bool = False
    rate_hz: float | None = None


@dataclass
class EpisodeOutcome:
    """One reference on one scenario: its metrics object and where its trace lies."""

    reference: ReferenceInfo
    scenario: Scenario
    scenario_index: int
    stem: str
    metrics: dict[str, Any]
    trace_path: Path | None = None
    frames: dict[str, np.ndarray] | None = None
    render_error: str | None = None
    _trace: Any = None

    @property
    def status(self) -> str:
        return str(self.metrics.get("status", "failed"))

    @property
    def has_trace(self) -> bool:
        return self.trace_path is not None and self.trace_path.exists()

    def trace(self) -> Any:
        """The :class:`~workbench.sim.trace.Trace` (loaded on first use), or ``None``."""
        if self._trace is None and self.has_trace:
            from workbench.sim.trace import Trace

            self._trace = Trace.load(self.trace_path)  # type: ignore[arg-type]
        return self._trace


@dataclass
class RenderSummary:
    """How the frames came about: the backend that worked, or why none did."""

    requested: bool
    backend: str | None = None
    failures: dict[str, str] = field(default_factory=dict)
    unavailable: str | None = None
    wall_s: float = 0.0


@dataclass
class CompareResult:
    """Everything the report and the JSON/CSV are made of."""

    config: CompareConfig
    references: list[ReferenceInfo]
    episodes: list[EpisodeOutcome]
    analysis: dict[str, Any] | None
    render: RenderSummary
    provenance: dict[str, Any]
    wall_s: float
    report_s: float = 0.0

    def metrics(self) -> list[dict[str, Any]]:
        """The per-episode metrics objects, in reference-then-scenario order."""
        return [e.metrics for e in self.episodes]

    def by_reference(self) -> dict[str, list[EpisodeOutcome]]:
        out: dict[str, list[EpisodeOutcome]] = {r.name: [] for r in self.references}
        for e in self.episodes:
            out[e.reference.name].append(e)
        return out

    def filmstrip_episodes(self) -> list[EpisodeOutcome]:
        """The episodes the filmstrip shows: every reference on the first scenario."""
        return [e for e in self.episodes if e.scenario_index == 0]

    @property
    def ok(self) -> bool:
        return all(e.status == "ok" for e in self.episodes)


# ------------------------------------------------------------------------------- helpers
def slug(text: str) -> str:
    """A file-name-safe form of ``text``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "reference"


def episode_stem(name: str, q2_0: float) -> str:
    return f"{slug(name)}_q2_{q2_0:+.3f}"


def one_line(exc: BaseException) -> str:
    """``Type: message (file:line)`` of an exception, on one line."""
    msg = " ".join(str(exc).split())
    where = ""
    tb = traceback.extract_tb(exc.__traceback__)
    if tb:
        frame = tb[-1]
        where = f" ({Path(frame.filename).name}:{frame.lineno})"
    return f"{type(exc).__name__}: {msg}{where}" if msg else f"{type(exc).__name__}{where}"


def sanitise(obj: Any) -> Any:
    """JSON-safe copy: NaN and infinities become ``None``, numpy scalars Python numbers."""
    if isinstance(obj, dict):
        return {k: sanitise(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [sanitise(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return sanitise(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def flatten(obj: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out: dict[str, Any] = {}
    for k, v in obj.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def get_path(obj: dict[str, Any], path: str) -> Any:
    """``get_path(m, "task1.y_e_max_mm")``; ``None`` where a key is missing."""
    cur: Any = obj
    for part in path.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def empty_trace(status: str, reason: str) -> Any:
    """A zero-length trace, so a failed episode gets a metrics object with the usual keys."""
    from workbench.plant.model import NV
    from workbench.sim.trace import Trace

    widths = {"q": NV, "qdot": NV, "tau": NV, "tau_applied": NV, "e1": 5, "euler": 3, "ref_raw": 2,
              "ref": 2, "u_p": 3, "u_p_applied": 3}
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(Trace):
        if f.name in ("status", "reason", "wall_s", "meta"):
            continue
        kw[f.name] = np.zeros((0, widths[f.name])) if f.name in widths else np.zeros(0)
    return Trace(status=status, reason=reason, **kw)


def failed_metrics(name: str, scenario: Scenario, status: str, reason: str) -> dict[str, Any]:
    """The metrics object of an episode that produced no trace (every number NaN)."""
    from workbench.analysis.metrics import episode_metrics

    def blank(obj: Any) -> Any:
        if isinstance(obj, dict):
            return {k: blank(v) for k, v in obj.items()}
        return float("nan") if isinstance(obj, float) else obj

    m = episode_metrics(empty_trace(status, reason), scenario, name)
    m.update({k: blank(v) for k, v in m.items() if k not in ("scenario", "wall_s")})
    m["time_to_reach"] = {"amplitude_rad": PAPER_AMPLITUDE, "t_s": float("nan")}
    return m


def _entry_targets() -> dict[str, str]:
    from workbench.references.registry import ENTRY_POINT_GROUP

    return {ep.name: ep.value for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def resolve_references(specs: Sequence[str]) -> list[ReferenceInfo]:
    """Load every reference class (in this process, so the children inherit the imports).

    A reference that cannot be loaded is kept with its ``error``; it is marked, not fatal.
    """
    from workbench import references as refmod

    targets = _entry_targets()
    infos: list[ReferenceInfo] = []
    used: dict[str, int] = {}
    for spec in specs:
        base = refmod.reference_name(spec)
        used[base] = used.get(base, 0) + 1
        name = base if used[base] == 1 else f"{base}-{used[base]}"
        info = ReferenceInfo(name=name, spec=spec)
        try:
            cls = refmod.resolve(spec)
            info.target = (spec if spec.rpartition(":")[0].endswith(".py")
                           else f"{cls.__module__}:{getattr(cls, '__qualname__', cls)}")
            rate = getattr(cls, "rate_hz", None)
            info.rate_hz = float(rate) if isinstance(rate, (int, float)) and not isinstance(rate, bool) else None
        except Exception as exc:  # unknown name, missing module, broken file: marked, not fatal
            info.error = " ".join(str(exc).split()) or type(exc).__name__
            info.target = targets.get(spec, "")
        info.is_optimum = spec == OPTIMUM_REFERENCE or (
            bool(info.target) and info.target == targets.get(OPTIMUM_REFERENCE))
        info.is_sac = spec == "sac" or (bool(info.target) and info.target == targets.get("sac"))
        infos.append(info)
    return infos


def add_optimality_gaps(episodes: Sequence[EpisodeOutcome]) -> None:
    """``optimality_gap`` = peak |q2| / the optimum reference's peak on the same scenario.

    ``None`` where the optimum did not run or did not finish ``ok``, or the peak is not finite.
    """
    optimum: dict[float, float] = {}
    for e in episodes:
        if e.reference.is_optimum and e.status == "ok":
            peak = e.metrics.get("peak_q2_rad")
            if isinstance(peak, float) and math.isfinite(peak) and peak > 0:
                optimum.setdefault(e.scenario.q2_0, peak)
    for e in episodes:
        peak = e.metrics.get("peak_q2_rad")
        best = optimum.get(e.scenario.q2_0)
        ok = best is not None and isinstance(peak, float) and math.isfinite(peak)
        e.metrics["optimality_gap"] = float(peak / best) if ok else None  # type: ignore[operator]


# ------------------------------------------------------------------------------- provenance
def _git(*args: str) -> str | None:
    try:
        r = subprocess.run(["git", *args], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance() -> dict[str, Any]:
    """Project version and commit, package versions, machine, date."""
    from workbench import __version__

    versions = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "project_version": __version__,
        "git_commit": commit or "not available",
        "git_dirty": bool(dirty) if dirty is not None else None,
        "packages": versions,
        "machine": {"host": platform.node(), "platform": platform.platform(), "cpu": _cpu_model(),
                    "cpus": default_jobs()},
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "command": " ".join(["workbench", *sys.argv[1:]]) if sys.argv and "workbench" in sys.argv[0] else "",
    }


# ------------------------------------------------------------------------------- child processes
def _quiet_child() -> None:
    """In a child: default Ctrl-C handling (the parent cleans up) and one thread per library.

    A crash is reported by the parent from the exit signal, so the fault handler's dump is off.
    """
    import faulthandler

    faulthandler.disable()
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    torch = sys.modules.get("torch")
    if torch is not None:
        try:
            torch.set_num_threads(1)
        except Exception:  # a torch that refuses is slower, not wrong
            pass


def _write_result(path: str, obj: dict[str, Any]) -> None:
    from workbench.io import atomic_write_text, dumps

    atomic_write_text(path, dumps(obj))


def episode_child(spec: str, name: str, scenario: dict[str, Any], trace_path: str, result_path: str,
                  progress: Any, slot: int) -> None:
    """Run one episode; write its metrics (or its failure) to ``result_path``."""
    _quiet_child()
    try:
        import inspect

        from workbench import references as refmod
        from workbench.analysis.metrics import episode_metrics, time_to_reach
        from workbench.sim.runner import Episode

        sc = Scenario(**scenario)
        ref = refmod.make(spec)
        episode = Episode(sc)
        kw: dict[str, Any] = {}
        if progress is not None and "progress" in inspect.signature(episode.run).parameters:
            def report(frac: float) -> None:
                progress[slot] = frac
            kw["progress"] = report
        trace = episode.run(ref, name, **kw)
        metrics = episode_metrics(trace, sc, name, episode.plant.dt)
        metrics["time_to_reach"] = {"amplitude_rad": PAPER_AMPLITUDE, "t_s": time_to_reach(trace, PAPER_AMPLITUDE)}
        trace.save(trace_path)
        _write_result(result_path, {"ok": True, "metrics": metrics})
    except Exception as exc:  # the reference may fail in any way: record it, let the others run
        _write_result(result_path, {"ok": False, "status": "failed", "reason": one_line(exc)})


def analysis_child(scenario: dict[str, Any], result_path: str) -> None:
    """Linearise the closed loop about the hanging equilibrium; measure the simulated period."""
    _quiet_child()
    try:
        from workbench.analysis.linearise import linearised_analysis

        result = linearised_analysis(Scenario(**scenario))
        _write_result(result_path, {"ok": True, "analysis": result})
    except Exception as exc:
        _write_result(result_path, {"ok": False, "reason": one_line(exc)})


# ------------------------------------------------------------------------------- scheduler
@dataclass
class _Task:
    kind: str  # "episode" | "analysis" | "render"
    key: str
    start: Callable[[], Any]
    handle: Any = None
    backend: str | None = None
    episode: EpisodeOutcome | None = None
    job_path: Path | None = None
    slot: int = 0


class _Runner:
    """Keeps up to ``jobs`` child processes busy: episodes first, then frames."""

    def __init__(self, config: CompareConfig, staging: Path, refs: list[ReferenceInfo]) -> None:
        self.config = config
        self.staging = staging
        self.work = staging / ".work"
        self.work.mkdir(parents=True, exist_ok=True)
        (staging / "traces").mkdir(exist_ok=True)
        if config.video and config.render:
            (staging / "videos").mkdir(exist_ok=True)
        self.refs = refs
        methods = mp.get_all_start_methods()
        self.ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        self.episodes: list[EpisodeOutcome] = []
        self.pending: list[_Task] = []
        self.render_pending: list[_Task] = []
        self.running: list[_Task] = []
        self.analysis: dict[str, Any] | None = None
        self.render = RenderSummary(requested=config.render)
        self.backends = rendermod.candidate_backends()
        self.progress = None
        self.done_sim = 0.0
        self.total_sim = 0.0
        self.bar: Any = None
        self._last_draw = 0.0

    # ---- building the task list
    def plan(self) -> None:
        scenarios = self.config.scenarios()
        runnable: list[tuple[EpisodeOutcome, int]] = []
        for ref in self.refs:
            for i, sc in enumerate(scenarios):
                stem = episode_stem(ref.name, sc.q2_0)
                if ref.error is not None:
                    m = failed_metrics(ref.name, sc, "failed", ref.error)
                    self.episodes.append(EpisodeOutcome(ref, sc, i, stem, m))
                else:
                    e = EpisodeOutcome(ref, sc, i, stem, {})
                    self.episodes.append(e)
                    runnable.append((e, len(runnable)))
        self.progress = self.ctx.Array("d", max(1, len(runnable)), lock=False)
        self.total_sim = sum(e.scenario.duration_s for e, _ in runnable)
        if runnable and self.config.analysis:
            self.pending.append(_Task("analysis", "analysis", self._start_analysis))
        for e, slot in runnable:
            self.pending.append(_Task("episode", e.stem, self._starter(e, slot), episode=e, slot=slot))

    def _starter(self, e: EpisodeOutcome, slot: int) -> Callable[[], Any]:
        def start() -> Any:
            p = self.ctx.Process(target=episode_child, name=f"episode-{e.stem}", daemon=True,
                                 args=(e.reference.spec, e.reference.name, e.scenario.to_dict(),
                                       str(self.staging / "traces" / f"{e.stem}.npz"),
                                       str(self.work / f"{e.stem}.json"), self.progress, slot))
            p.start()
            return p
        return start

    def _start_analysis(self) -> Any:
        p = self.ctx.Process(target=analysis_child, name="analysis", daemon=True,
                             args=(self.config.base.to_dict(), str(self.work / "analysis.json")))
        p.start()
        return p

    # ---- finishing tasks
    def _finish_episode(self, task: _Task) -> None:
        e = task.episode
        assert e is not None
        p = task.handle
        slot = task.slot
        result_file = self.work / f"{e.stem}.json"
        if result_file.exists():
            res = json.loads(result_file.read_text())
        else:
            code = p.exitcode
            if code is not None and code < 0:
                try:
                    why = f"killed by signal {signal.Signals(-code).name}"
                except ValueError:
                    why = f"killed by signal {-code}"
            else:
                why = f"exited with code {code}"
            res = {"ok": False, "status": "crashed", "reason": f"the episode's process {why}"}
        if res.get("ok"):
            e.metrics = res["metrics"]
            e.trace_path = self.staging / "traces" / f"{e.stem}.npz"
            self._queue_render(e)
        else:
            e.metrics = failed_metrics(e.reference.name, e.scenario, res.get("status", "failed"),
                                       res.get("reason", ""))
        self.done_sim += e.scenario.duration_s
        if self.progress is not None:
            self.progress[slot] = 0.0

    def _queue_render(self, e: EpisodeOutcome) -> None:
        cfg = self.config
        if not cfg.render or self.render.unavailable:
            return
        want_stills = e.scenario_index == 0
        if not (want_stills or cfg.video):
            return
        job = rendermod.RenderJob(
            trace=str(e.trace_path),
            times=list(cfg.filmstrip_times) if want_stills else [],
            frames_out=str(self.work / f"{e.stem}.frames.npz") if want_stills else None,
            video_out=str(self.staging / "videos" / f"{e.stem}.mp4") if cfg.video else None)
        job_path = self.work / f"{e.stem}.render.json"
        job.write(job_path)
        self.render_pending.append(_Task("render", e.stem, lambda: None, episode=e, job_path=job_path))

    def _start_render(self, task: _Task) -> bool:
        if self.render.unavailable:
            return False
        backend = self.render.backend or next((b for b in self.backends if b not in self.render.failures), None)
        if backend is None:
            return False
        task.backend = backend
        task.handle = rendermod.start(task.job_path, backend)  # type: ignore[arg-type]
        return True

    def _finish_render(self, task: _Task) -> None:
        proc = task.handle
        err = proc.stderr.read() if proc.stderr else ""
        proc.stderr and proc.stderr.close()
        e = task.episode
        assert e is not None and task.backend is not None
        if proc.returncode == 0:
            self.render.backend = task.backend
            frames_out = self.work / f"{e.stem}.frames.npz"
            if frames_out.exists():
                with np.load(frames_out) as z:
                    e.frames = {k: np.asarray(z[k]) for k in z.files}
        elif proc.returncode == rendermod.EXIT_NO_GL and self.render.backend is None:
            self.render.failures[task.backend] = rendermod.last_line(err)
            if all(b in self.render.failures for b in self.backends):
                self.render.unavailable = "; ".join(f"{b}: {why}" for b, why in self.render.failures.items())
                self.render_pending.clear()
            else:
                self.render_pending.insert(0, task)  # again, with the next backend
        else:
            e.render_error = rendermod.last_line(err)

    def _finish(self, task: _Task) -> None:
        if task.kind == "episode":
            self._finish_episode(task)
        elif task.kind == "analysis":
            f = self.work / "analysis.json"
            res = json.loads(f.read_text()) if f.exists() else {"ok": False, "reason": "the analysis process "
                                                                f"exited with code {task.handle.exitcode}"}
            self.analysis = res.get("analysis") if res.get("ok") else {"error": res.get("reason", "")}
        else:
            self._finish_render(task)

    # ---- the loop
    def _done(self, task: _Task) -> bool:
        h = task.handle
        if task.kind == "render":
            return h.poll() is not None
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
        render_t0: float | None = None
        try:
            while self.pending or self.render_pending or self.running:
                while len(self.running) < self.config.jobs and (self.pending or self.render_pending):
                    if self.pending:
                        task = self.pending.pop(0)
                        task.handle = task.start()
                    else:
                        task = self.render_pending.pop(0)
                        if not self._start_render(task):
                            continue
                        render_t0 = render_t0 or time.perf_counter()
                    self.running.append(task)
                if not self.running:
                    break
                handles = [t.handle.sentinel for t in self.running if t.kind != "render"]
                if handles:
                    mp_wait(handles, timeout=0.25)
                else:
                    time.sleep(0.05)
                for task in [t for t in self.running if self._done(t)]:
                    self.running.remove(task)
                    if task.kind != "render":
                        task.handle.join()
                    self._finish(task)
                self._update_bar()
        finally:
            for task in self.running:
                self._kill(task)
            self.bar.close()
        if render_t0 is not None:
            self.render.wall_s = time.perf_counter() - render_t0

    @staticmethod
    def _kill(task: _Task) -> None:
        h = task.handle
        try:
            if task.kind == "render":
                h.kill()
                h.wait(timeout=5)
            else:
                h.terminate()
                h.join(timeout=5)
                if h.exitcode is None:
                    h.kill()
                    h.join()
        except Exception:  # already gone
            pass


# ------------------------------------------------------------------------------- the whole job
def run(config: CompareConfig, staging: Path) -> CompareResult:
    """Run every episode (and the analysis and frames) with outputs under ``staging``."""
    import workbench.analysis.metrics  # noqa: F401
    import workbench.sim  # noqa: F401  (imported here once, inherited by the forked children)

    t0 = time.perf_counter()
    refs = resolve_references(config.references)
    runner = _Runner(config, staging, refs)
    runner.run()
    add_optimality_gaps(runner.episodes)
    for e in runner.episodes:
        e.metrics["reference_spec"] = e.reference.spec
        e.metrics["trace"] = f"traces/{e.stem}.npz" if e.has_trace else None
    return CompareResult(config, refs, runner.episodes, runner.analysis, runner.render, provenance(),
                         time.perf_counter() - t0)


def metrics_csv(records: Iterable[dict[str, Any]]) -> str:
    """The metrics objects flattened to CSV (``task1.y_e_max_mm`` ...); empty cells for ``None``."""
    rows = [flatten(sanitise(r)) for r in records]
    keys: list[str] = []
    for r in rows:
        keys.extend(k for k in r if k not in keys)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    return buf.getvalue()


OUTPUT_FILES = ("report.pdf", "metrics.json", "metrics.csv")
OUTPUT_DIRS = ("traces", "videos")


def compare(config: CompareConfig, out: str | Path = "reports", json_path: str | Path | None = None,
            build_report: Callable[[CompareResult, Path], None] | None = None) -> CompareResult:
    """Run the comparison and write its outputs under ``out`` (all of them, or nothing)."""
    from workbench.io import dumps

    out = Path(out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".compare-", dir=out))
    previous_term = _term_as_interrupt()
    try:
        result = run(config, staging)
        records = sanitise(result.metrics())
        (staging / "metrics.json").write_text(dumps(records))
        (staging / "metrics.csv").write_text(metrics_csv(records))
        if build_report is None:
            from workbench.report import build_report
        if config.progress and sys.stderr.isatty():
            sys.stderr.write("compare: writing the report ...\n")
        t0 = time.perf_counter()
        build_report(result, staging / "report.pdf")
        result.report_s = time.perf_counter() - t0
        shutil.rmtree(staging / ".work", ignore_errors=True)
        if json_path is not None:
            from workbench.io import atomic_write_text

            atomic_write_text(json_path, dumps(records))
        _install(staging, out)
        for e in result.episodes:
            if e.trace_path is not None:
                e.trace_path = out / "traces" / e.trace_path.name
                e._trace = None
        return result
    except BaseException:
        if created and out.exists() and not any(p for p in out.iterdir() if p != staging):
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)


def _term_as_interrupt() -> Any:
    """While comparing, SIGTERM cleans up like Ctrl-C; returns the handler to restore (or ``None``)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def _install(staging: Path, out: Path) -> None:
    """Move the finished outputs from ``staging`` into ``out`` (folders first, the PDF last).

    Temporary files are created private (0600); the outputs get the usual ``0666 & ~umask``.
    """
    mask = os.umask(0)
    os.umask(mask)
    for f in staging.rglob("*"):
        if f.is_file():
            f.chmod(0o666 & ~mask)
    for name in OUTPUT_DIRS:
        src = staging / name
        if not src.exists():
            continue
        dst = out / name
        if dst.exists():
            old = staging / f".old-{name}"
            os.replace(dst, old)
        os.replace(src, dst)
    for name in ("metrics.csv", "metrics.json", "report.pdf"):
        os.replace(staging / name, out / name)
