"""The default ``workbench compare`` broken down, in bare-episode units, in one run.

The unit (a *bare-episode unit*) is the wall time of 15,000 bare ``mj_step`` calls on the
plant from a swinging state -- a 15 s episode with no controller, no reference and no record --
timed in this run (median of ``--unit-repeats`` loops, a third each before, amid and after the rest),
so a slower or busier machine changes the seconds but much less the units.  Measured:

* ``start-up``: ``workbench --help`` (a fresh interpreter; ``python -c pass`` beside it);
* ``import``: in a fresh interpreter, what a comparison's parent imports, in the order it does:
  the CLI (``workbench.cli.main`` and its parser), the workbench core (``compare``, ``sim``,
  ``analysis``), the default references' classes (``sac`` brings torch and stable-baselines3)
  and the report (matplotlib);
* ``compile``: the warm-up (:func:`workbench.sim.warmup.warm_up`, the closed loop's numba
  kernels) in a fresh interpreter, ``cold`` with an empty temporary ``NUMBA_CACHE_DIR`` (a fresh
  clone) and ``warm`` with the machine's cache;
* the default comparison run here, instrumented (``compare()`` with the default
  :class:`CompareConfig`): the references' resolution, the warm-up, the scheduler's wall time
  and, per child task, its wall time in the run (episodes -- the loop itself is the episode's
  ``wall_s``, the rest the child's set-up, metrics and trace write --, the linearised
  analysis, the frames), the report by page family (building the figures and writing them into
  the PDF, attributed to the module that drew them);
* ``trace I/O``: loading each of the run's traces (what the report does) and saving it again in
  the default format, with the traces' size on disk;
* ``end to end``: ``workbench compare --out TMP`` as a user runs it (a fresh interpreter, warm
  cache); with ``--fresh`` also with an empty ``NUMBA_CACHE_DIR`` (a fresh clone, the first
  compile included), else that is estimated as end to end + (cold - warm compile).

Usage: ``python benchmarks/compare.py [--json FILE] [--fresh] [--no-cli] [--no-cold] [--unit-repeats N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

UNIT_STEPS = 15_000


# --------------------------------------------------------------------------- the unit
def bare_episode_s(repeats: int) -> list[float]:
    """Wall time [s] of ``UNIT_STEPS`` bare ``mj_step`` calls from ``q2 = 0.3`` at rest, ``repeats`` times."""
    import mujoco

    from workbench.plant.model import Q2, Plant

    plant = Plant.load()
    m = plant.model
    d = mujoco.MjData(m)
    out = []
    step, pc = mujoco.mj_step, time.perf_counter
    for _ in range(repeats):
        mujoco.mj_resetData(m, d)
        d.qpos[Q2] = 0.3
        mujoco.mj_forward(m, d)
        t0 = pc()
        for _ in range(UNIT_STEPS):
            step(m, d)
        out.append(pc() - t0)
    return out


# --------------------------------------------------------------------------- fresh interpreters
def _python(code: str, env: dict[str, str] | None = None, timeout: float = 900) -> tuple[float, str]:
    """(wall time [s], stdout) of ``python -c code`` in a fresh interpreter."""
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                       env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"python -c failed ({p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
    return wall, p.stdout


def _command(args: list[str], env: dict[str, str] | None = None, timeout: float = 900,
             expect: Path | None = None) -> float:
    """Wall time [s] of a command; it must exit 0 (or 1, an episode not ok, when it wrote ``expect``)."""
    t0 = time.perf_counter()
    p = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                       env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    ran = p.returncode == 0 or (p.returncode == 1 and expect is not None and expect.is_file())
    if not ran:
        raise RuntimeError(f"{' '.join(args)} failed ({p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
    return wall


_IMPORTS = """
import importlib, json, time
pc = time.perf_counter
T = {}
t = pc(); importlib.import_module("workbench.cli.main").build_parser(); T["cli"] = pc() - t
t = pc()
import workbench.compare.runner, workbench.sim.runner, workbench.analysis.metrics
T["core"] = pc() - t
from workbench.results.compare import DEFAULT_REFERENCES
from workbench.compare.references import resolve_references
t = pc(); resolve_references(DEFAULT_REFERENCES); T["references"] = pc() - t
t = pc(); import workbench.report.build; T["report"] = pc() - t
print(json.dumps(T))
"""

_COMPILE = """
import io, json, time
import workbench.compare.runner, workbench.sim.runner, workbench.references.builtins
from workbench.sim.warmup import warm_up
from workbench.scenario import Scenario
t = time.perf_counter(); warm_up(Scenario(), stream=io.StringIO()); print(json.dumps(time.perf_counter() - t))
"""


def startup_s(repeats: int = 3) -> dict[str, float]:
    bare = statistics.median(_python("pass")[0] for _ in range(repeats))
    help_ = statistics.median(_command(["workbench", "--help"]) for _ in range(repeats))
    return {"python": bare, "workbench --help": help_}


def import_s() -> dict[str, float]:
    _python(_IMPORTS)  # byte-compile and warm the file cache first
    return json.loads(_python(_IMPORTS)[1])


def compile_s(cold: bool) -> dict[str, float]:
    out = {"warm": json.loads(_python(_COMPILE)[1])}
    if cold:
        with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
            out["cold"] = json.loads(_python(_COMPILE, env={"NUMBA_CACHE_DIR": cache})[1])
    return out


# --------------------------------------------------------------------------- the instrumented comparison
class _Recorder:
    """Timings of the comparison's parts, collected by wrapping its functions (nothing is changed)."""

    def __init__(self) -> None:
        self.parts: dict[str, float] = {}
        self.tasks: list[dict[str, Any]] = []
        self.report: dict[str, float] = defaultdict(float)
        self.report_serial_s: float | None = None
        self.report_real_s: float | None = None
        self.t0 = 0.0

    def timed(self, name: str, fn: Any) -> Any:
        def wrapped(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.parts[name] = self.parts.get(name, 0.0) + time.perf_counter() - t0
        return wrapped


def _wrap_scheduler(rec: _Recorder) -> list[tuple[Any, str, Any]]:
    import workbench.compare.runner as runner_mod
    import workbench.compare.scheduler as sched_mod

    saved = [(runner_mod, "resolve_references", runner_mod.resolve_references),
             (runner_mod, "warm_up", runner_mod.warm_up),
             (sched_mod.Scheduler, "run", sched_mod.Scheduler.run)]
    runner_mod.resolve_references = rec.timed("resolve references", runner_mod.resolve_references)
    runner_mod.warm_up = rec.timed("warm-up (compile, warm cache)", runner_mod.warm_up)
    sched_mod.Scheduler.run = rec.timed("scheduler", sched_mod.Scheduler.run)
    finish = getattr(sched_mod.Scheduler, "_finish", None)
    if finish is not None:
        saved.append((sched_mod.Scheduler, "_finish", finish))

        def _finish(self: Any, child: Any, out: Any) -> None:
            now = time.monotonic()
            kind, key = ("analysis", "analysis") if child.analysis else ("episode", child.episode.stem)
            rec.tasks.append({"kind": kind, "key": key, "wall_s": now - child.started,
                              "end_s": time.perf_counter() - rec.t0})
            finish(self, child, out)
        sched_mod.Scheduler._finish = _finish
    return saved


def _timed_report(rec: _Recorder) -> Any:
    """``build_report`` with each page family's drawing and PDF writing timed."""
    import inspect

    from matplotlib.figure import Figure

    import workbench.report.build as build

    def family_of(obj: Any) -> str | None:
        mod = getattr(obj, "__module__", "") or ""
        if not mod.startswith("workbench.report.") or mod in ("workbench.report.build",):
            return None
        return mod.rpartition(".")[2]

    def tag(value: Any, family: str) -> Any:
        for fig in (value if isinstance(value, list) else [value]):
            if isinstance(fig, Figure):
                fig._bench_family = family  # type: ignore[attr-defined]
        return value

    def wrap(fn: Any, family: str) -> Any:
        def wrapped(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return tag(fn(*a, **k), family)
            finally:
                rec.report[family] += time.perf_counter() - t0
        return wrapped

    base_pdf = build.PdfPages

    class TimedPdf(base_pdf):  # type: ignore[misc, valid-type]
        def savefig(self, figure: Any = None, **kw: Any) -> None:
            t0 = time.perf_counter()
            try:
                super().savefig(figure, **kw)
            finally:
                rec.report[getattr(figure, "_bench_family", "other")] += time.perf_counter() - t0

    def serial_breakdown(result: Any, path: Any) -> None:
        saved = {}
        for name, obj in list(vars(build).items()):
            fam = family_of(obj) if callable(obj) and not isinstance(obj, type) else None
            if fam is not None and fam != "parallel":
                saved[name] = obj
                setattr(build, name, wrap(obj, "page footers" if fam == "format" else fam))
        build.PdfPages = TimedPdf
        try:
            build.build_report(result, path, **({"parts": 1} if "parts" in inspect.signature(
                build.build_report).parameters else {}))
        finally:
            build.PdfPages = base_pdf
            for name, obj in saved.items():
                setattr(build, name, obj)

    def build_report(result: Any, path: Any) -> Any:
        """The report as compare builds it (its time is the comparison's ``report_s``), then, for the
        breakdown, drawn again in this process alone with each page family timed (the parts of a report
        drawn by several processes are not timed apart)."""
        t0 = time.perf_counter()
        n = build.build_report(result, path)
        rec.report_real_s = time.perf_counter() - t0
        with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
            for e in result.episodes:  # load the traces again, as the report does
                e._trace = None
            t0 = time.perf_counter()
            serial_breakdown(result, Path(tmp) / "serial.pdf")
            rec.report_serial_s = time.perf_counter() - t0
        return n
    return build_report


def instrumented_compare() -> dict[str, Any]:
    from workbench.compare import CompareConfig, compare

    rec = _Recorder()
    saved = _wrap_scheduler(rec)
    try:
        with tempfile.TemporaryDirectory(prefix="bench-compare-") as tmp:
            out = Path(tmp) / "out"
            rec.t0 = time.perf_counter()
            result = compare(CompareConfig(progress=False), out, build_report=_timed_report(rec))
            total = time.perf_counter() - rec.t0
            traces = sorted((out / "traces").glob("*.npz"))
            io_ = trace_io(traces, Path(tmp))
    finally:
        for owner, name, value in saved:
            setattr(owner, name, value)
    loops = {e.stem: float(e.metrics.wall_s) for e in result.episodes}
    statuses = {e.stem: e.status for e in result.episodes}
    return {"total_s": total - (rec.report_serial_s or 0.0), "parts_s": rec.parts,
            "report_s": rec.report_real_s or result.report_s,
            "report_serial_s": rec.report_serial_s, "report_families_s": dict(rec.report),
            "tasks": rec.tasks, "episode_loop_s": loops, "statuses": statuses,
            "render_wall_s": result.render.wall_s, "render_backend": result.render.backend, "trace_io": io_}


def trace_io(traces: list[Path], tmp: Path) -> dict[str, Any]:
    """Load each trace and save it again as the comparison's children do (its default layout)."""
    import inspect

    from workbench.results.compare import CompareConfig
    from workbench.sim.trace import Trace

    # the layout compare writes by default (compact unless full_traces; older versions: the only one)
    kw = {"compact": not CompareConfig().full_traces} if "compact" in inspect.signature(Trace.save).parameters \
        else {}
    load, save, sizes = 0.0, 0.0, []
    for p in traces:
        sizes.append(p.stat().st_size)
        t0 = time.perf_counter()
        tr = Trace.load(p)
        load += time.perf_counter() - t0
        t0 = time.perf_counter()
        tr.save(tmp / p.name, **kw)
        save += time.perf_counter() - t0
    return {"n": len(traces), "load_s": load, "save_s": save, "mb_per_trace": (statistics.fmean(sizes) / 1e6
                                                                               if sizes else 0.0),
            "mb_max": max(sizes, default=0) / 1e6}


def end_to_end_s(fresh: bool) -> dict[str, float]:
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-cli-") as tmp:
        warm = Path(tmp) / "warm"
        out["warm"] = _command(["workbench", "compare", "--out", str(warm)], expect=warm / "metrics.json")
        if fresh:
            fresh_out = Path(tmp) / "fresh"
            with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
                out["fresh"] = _command(["workbench", "compare", "--out", str(fresh_out)],
                                        env={"NUMBA_CACHE_DIR": cache}, expect=fresh_out / "metrics.json")
    return out


# --------------------------------------------------------------------------- the table
def table(r: dict[str, Any]) -> list[tuple[str, float | None, str]]:
    """(row, seconds, note) rows; the units are seconds / the unit."""
    rows: list[tuple[str, float | None, str]] = []
    add = rows.append
    add(("unit: 15,000 bare mj_step", r["unit_s"], f"{r['unit_s'] / UNIT_STEPS * 1e6:.2f} us a step"))
    s = r.get("startup_s")
    if s:
        add(("start-up: workbench --help", s["workbench --help"], f"python -c pass {s['python']:.2f} s"))
    for k, v in r.get("import_s", {}).items():
        add((f"import: {k}", v, ""))
    c = r.get("compile_s", {})
    if "cold" in c:
        add(("compile: cold (empty NUMBA_CACHE_DIR)", c["cold"], "warm-up in a fresh interpreter"))
    if "warm" in c:
        add(("compile: warm (machine's cache)", c["warm"], ""))
    cmp_ = r["compare"]
    add(("compare() in-process, total", cmp_["total_s"], "everything below but imports"))
    for k, v in cmp_["parts_s"].items():
        add((f"  {k}", v, ""))
    eps = [t for t in cmp_["tasks"] if t["kind"] == "episode"]
    if eps:
        loop = sum(cmp_["episode_loop_s"].values())
        child = sum(t["wall_s"] for t in eps)
        last = max(t["end_s"] for t in eps)
        add(("  episodes: child wall, sum", child, f"{len(eps)} children; last done at {last:.1f} s"))
        add(("    of which the loop (wall_s), sum", loop, ""))
        add(("    of which set-up, metrics, trace write", child - loop, ""))
        for t in eps:
            add((f"    {t['key']}", t["wall_s"], f"loop {cmp_['episode_loop_s'].get(t['key'], float('nan')):.2f} s"))
    for t in cmp_["tasks"]:
        if t["kind"] == "analysis":
            add(("  analysis (linearised, child)", t["wall_s"], f"done at {t['end_s']:.1f} s"))
    rend = [t for t in cmp_["tasks"] if t["kind"] == "render"]
    if rend:
        add(("  frames: render children, sum", sum(t["wall_s"] for t in rend),
             f"{len(rend)} children, wall {cmp_['render_wall_s']:.1f} s, MUJOCO_GL={cmp_['render_backend']}"))
    elif cmp_.get("render_wall_s"):  # children started with the comparison, beside the episodes
        add(("  frames: render children beside the rest", cmp_["render_wall_s"],
             f"first start to last frame, MUJOCO_GL={cmp_['render_backend']}"))
    add(("  report (PDF)", cmp_["report_s"], "as compare draws it"))
    if cmp_.get("report_serial_s") is not None:
        add(("  report drawn by one process", cmp_["report_serial_s"], "by page family, drawing + writing:"))
    for k, v in sorted(cmp_["report_families_s"].items(), key=lambda kv: -kv[1]):
        add((f"    {k}", v, ""))
    io_ = cmp_["trace_io"]
    add(("trace I/O: load all", io_["load_s"], f"{io_['n']} traces, {io_['mb_per_trace']:.2f} MB each "
         f"(max {io_['mb_max']:.2f})"))
    add(("trace I/O: save all (default format)", io_["save_s"], ""))
    e = r.get("end_to_end_s", {})
    if "warm" in e:
        add(("END TO END: workbench compare, warm cache", e["warm"], "goal <= 150 units"))
    if "fresh" in e:
        add(("END TO END: fresh clone (first compile)", e["fresh"], "goal <= 300 units"))
    elif "warm" in e and "cold" in c:
        add(("END TO END: fresh clone, estimated", e["warm"] + c["cold"] - c["warm"],
             "warm + (cold - warm compile); goal <= 300 units"))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here")
    p.add_argument("--unit-repeats", type=int, default=9, help="bare loops timed for the unit (default 9)")
    p.add_argument("--fresh", action="store_true", help="also run the CLI end to end with an empty numba cache")
    p.add_argument("--no-cli", action="store_true", help="skip the end-to-end runs of the CLI")
    p.add_argument("--no-cold", action="store_true", help="skip the cold compile")
    args = p.parse_args(argv)
    if args.unit_repeats < 3:
        p.error("--unit-repeats must be >= 3")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    third = [args.unit_repeats // 3 + (k < args.unit_repeats % 3) for k in range(3)]
    units = bare_episode_s(third[0])  # a third before, between and after the rest: the machine's speed drifts
    r: dict[str, Any] = {"startup_s": startup_s(), "import_s": import_s(), "compile_s": compile_s(not args.no_cold)}
    r["compare"] = instrumented_compare()
    units += bare_episode_s(third[1])
    if not args.no_cli:
        r["end_to_end_s"] = end_to_end_s(args.fresh)
    units += bare_episode_s(third[2])
    r["unit_s"] = statistics.median(units)
    r["unit_samples_s"] = units
    r["machine"] = {"python": platform.python_version(), "cpus": os.cpu_count(), "loadavg": list(os.getloadavg())}
    rows = table(r)
    r["table"] = [{"row": a.strip(), "s": b, "units": None if b is None else b / r["unit_s"], "note": c}
                  for a, b, c in rows]
    print(f"{'':44s} {'seconds':>9s} {'units':>8s}")
    for a, b, c in rows:
        print(f"{a:44s} {b:9.3f} {b / r['unit_s']:8.1f}  {c}")
    print(f"(unit = {r['unit_s']:.3f} s, {min(units):.3f}..{max(units):.3f}: median of {len(units)} loops of "
          f"{UNIT_STEPS} bare mj_step before, amid and after the rest; "
          f"load average {r['machine']['loadavg'][0]:.2f} on {r['machine']['cpus']} CPUs)")
    if args.json:
        args.json.write_text(json.dumps(r, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
