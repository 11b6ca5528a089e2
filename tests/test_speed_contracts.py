"""What the speed work promised and must keep: a light CLI, compact traces that lose nothing the
report shows, and the cheap parts of the faster comparison and optimisation.

(Timings themselves are in ``benchmarks/``: a test that asserts a wall time fails on a busy
machine, so these state the properties the timings rest on.)
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from workbench.references import Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode
from workbench.sim.trace import COLUMNS, COMPACT_FORMAT, Trace, TraceError, decode_column, encode_column

#: what starting the command line must not import (seconds of start-up each)
HEAVY = ("torch", "gymnasium", "casadi", "numba")


def _imported_by(code: str) -> dict[str, bool]:
    probe = code + f"\nimport json, sys\nprint(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))\n"
    p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_importing_the_cli_and_building_its_parser_imports_nothing_heavy() -> None:
    loaded = _imported_by("import importlib\nimportlib.import_module('workbench.cli.main').build_parser()")
    assert not any(loaded.values()), loaded


def test_every_commands_help_imports_nothing_heavy() -> None:
    code = """
import contextlib, importlib, io
main = importlib.import_module('workbench.cli.main')
names = [name for name, _ in main.command_modules()]
assert {'compare', 'simulate', 'validate', 'view', 'optimize', 'train'} <= set(names), names
for argv in [['--help']] + [[name, '--help'] for name in names]:
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            main.main(argv)
        except SystemExit as exc:
            assert exc.code == 0, (argv, exc.code)
"""
    loaded = _imported_by(code)
    assert not any(loaded.values()), loaded


# ------------------------------------------------------------------------------ compact traces
@pytest.fixture(scope="module")
def sine_trace() -> Trace:
    """A full 15 s episode of a moving reference (every column varies)."""
    return Episode(Scenario(q2_0=0.1, duration_s=15.0)).run(Sine(), "sine")


def test_compact_trace_is_float32_of_every_column_and_t_exact(sine_trace: Trace, tmp_path) -> None:
    sine_trace.save(tmp_path / "c.npz", compact=True)
    back = Trace.load(tmp_path / "c.npz")
    assert (back.status, back.reason, back.wall_s) == (sine_trace.status, sine_trace.reason, sine_trace.wall_s)
    assert np.array_equal(back.t, sine_trace.t)  # exact: instants are found by time
    for name, a in sine_trace.arrays.items():
        if name != "t":
            # exactly the float32 rounding of each value: a relative 6e-8, no other loss
            assert np.array_equal(back.arrays[name], a.astype(np.float32).astype(float)), name
    with np.load(tmp_path / "c.npz") as z:
        assert str(z["format"]) == COMPACT_FORMAT


def test_compact_trace_of_a_15_s_episode_is_under_1_mb_and_full_is_exact(sine_trace: Trace, tmp_path) -> None:
    sine_trace.save(tmp_path / "c.npz", compact=True)
    sine_trace.save(tmp_path / "f.npz")
    assert (tmp_path / "c.npz").stat().st_size <= 1_000_000
    assert (tmp_path / "f.npz").stat().st_size > 4 * (tmp_path / "c.npz").stat().st_size
    full = Trace.load(tmp_path / "f.npz")
    assert all(np.array_equal(full.arrays[k], v) for k, v in sine_trace.arrays.items())
    with np.load(tmp_path / "f.npz") as z:  # the full layout stays plain numpy
        assert z["q"].dtype == np.float64 and np.array_equal(z["q"], sine_trace.q)


def test_compact_encoding_inverts_any_bits_and_saturated_differences() -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((500, 3)) * 10.0 ** rng.integers(-30, 30, (500, 3))
    a[7, 1], a[9, 2], a[11, 0] = np.nan, np.inf, -np.inf
    back = decode_column(encode_column(a), 3)
    assert np.array_equal(back, a.astype(np.float32).astype(float), equal_nan=True)
    b = a.copy()
    b[100:110] *= 0.5  # a limit acting over a few steps: tau_applied differs from tau there
    bits_a = decode_column(encode_column(a), 3, bits=True)
    back_b = decode_column(encode_column(b, base=a), 3, bits_a)
    assert np.array_equal(back_b, b.astype(np.float32).astype(float), equal_nan=True)
    t = np.arange(15_000) * 1e-3
    assert np.array_equal(decode_column(encode_column(t, np.float64), None), t)


def test_compact_trace_refuses_a_malformed_member(sine_trace: Trace, tmp_path) -> None:
    short = sine_trace.truncated(50)
    short.save(tmp_path / "c.npz", compact=True)
    with np.load(tmp_path / "c.npz") as z:
        members = {k: z[k] for k in z.files}
    bad = dict(members, e1=members["e1"][:, :-5])  # one step short
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(TraceError, match="'e1'"):
        Trace.load(tmp_path / "bad.npz")
    bad = dict(members, q=members["q"].astype(np.float32))
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(TraceError, match="'q'"):
        Trace.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "bad.npz", **{k: v for k, v in members.items() if k != "cond"})
    with pytest.raises(TraceError, match="'cond' is missing"):
        Trace.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "bad.npz", **dict(members, format=np.array("workbench-trace-compact-99")))
    with pytest.raises(TraceError, match="unknown trace format"):
        Trace.load(tmp_path / "bad.npz")
    assert set(COLUMNS) <= set(members)


def test_compare_writes_compact_traces_unless_full_traces(tmp_path) -> None:
    from workbench.compare import CompareConfig, compare

    def stub_report(result, path) -> None:
        path.write_bytes(b"%PDF-1.4 stub")

    base = Scenario(duration_s=0.3)
    for full in (False, True):
        config = CompareConfig(references=("sine",), q2_0=(0.1,), base=base, jobs=1, render=False, progress=False,
                               analysis=False, full_traces=full)
        out = tmp_path / f"out{full}"
        compare(config, out, build_report=stub_report)
        path = next((out / "traces").iterdir())
        with np.load(path) as z:
            assert ("format" in z) is not full
        back = Trace.load(path)
        direct = Episode(base.replace(q2_0=0.1)).run(Sine(), "sine")
        for name, a in direct.arrays.items():
            want = a if full or name == "t" else a.astype(np.float32).astype(float)
            assert np.array_equal(back.arrays[name], want), (full, name)


# ------------------------------------------------------------------------------ workbench optimize
def _fake_solution(path, q2_0: float, sign: float, limits: str = "paper", n: int = 300, interval: float = 0.05,
                   **scenario) -> None:
    from dataclasses import asdict

    from baselines.trajopt.ocp import FORMAT_VERSION, OCPSettings, Solution

    X = np.zeros((n + 1, 6))
    X[:, 0] = np.linspace(q2_0, sign * 0.5, n + 1)
    sc = Scenario(q2_0=q2_0, limits=limits, duration_s=n * interval, **scenario)
    meta = {"format": FORMAT_VERSION, "key": "x", "interval_s": interval, "sign": sign, "scenario": sc.to_dict(),
            "settings": asdict(OCPSettings(interval_s=interval)), "predicted_q2_T": sign * 0.5,
            "predicted_peak_rad": 0.5, "model": "sam.xml"}
    Solution(t=np.arange(n + 1) * interval, X=X, A=np.zeros((n, 2)), meta=meta).save(path)


def test_warm_start_is_the_nearest_cached_solution_of_the_same_sign_and_nodes(tmp_path) -> None:
    from baselines.trajopt.ocp import OCPSettings, nearest_cached

    _fake_solution(tmp_path / "a.npz", 0.0, 1.0)
    _fake_solution(tmp_path / "b.npz", 0.1, -1.0)
    _fake_solution(tmp_path / "c.npz", 0.12, 1.0, limits="hardware")  # closer, but another profile
    _fake_solution(tmp_path / "d.npz", 0.1, 1.0, n=30)  # the same angle, another horizon: not a guess
    _fake_solution(tmp_path / "e.npz", -0.05, -1.0)
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 truncated")  # unreadable: skipped
    settings = OCPSettings()
    sc = Scenario(q2_0=0.1)
    assert nearest_cached(sc, settings, 1.0, tmp_path)[0].name == "a.npz"
    assert nearest_cached(sc, settings, -1.0, tmp_path)[0].name == "b.npz"  # the problem itself: distance 0
    assert nearest_cached(sc.replace(limits="hardware"), settings, 1.0, tmp_path)[0].name == "c.npz"
    assert nearest_cached(sc.replace(q2_0=-0.1), settings, -1.0, tmp_path)[0].name == "e.npz"
    assert nearest_cached(sc.replace(duration_s=1.5), settings, 1.0, tmp_path)[0].name == "d.npz"
    assert nearest_cached(sc.replace(duration_s=2.0), settings, 1.0, tmp_path) is None
    assert nearest_cached(sc, settings, 1.0, tmp_path / "nowhere") is None


def test_one_pass_of_guesses_gives_each_signs_guess() -> None:
    from baselines.trajopt.ocp import SwingUpOCP

    ocp = SwingUpOCP(Scenario(q2_0=0.2, duration_s=1.0))
    both = ocp.initial_guesses()
    for sign in (1.0, -1.0):
        X, U, info = ocp.initial_guess(sign)
        assert np.array_equal(both[sign][0], X) and np.array_equal(both[sign][1], U) and both[sign][2] == info


def test_signs_solved_in_parallel_are_the_serial_solves() -> None:
    from baselines.trajopt.ocp import SwingUpOCP

    ocp = SwingUpOCP(Scenario(q2_0=0.2, duration_s=1.0, limits="hardware"))
    a, b = ocp.solve_best(parallel=True), ocp.solve_best(parallel=False)
    assert a.meta["success"] and a.meta["sign"] == b.meta["sign"]
    assert np.array_equal(a.X, b.X) and np.array_equal(a.A, b.A)


@pytest.mark.slow
def test_optimize_a_default_scenario_within_60_s_and_exactly_the_shipped_solution(tmp_path) -> None:
    """A real 15 s solve, cold (the pumping-law guesses), both signs in parallel: the shipped file, bit for bit."""
    import time

    from baselines.trajopt.ocp import OCPSettings, Solution, cache_path
    from workbench.cli.main import main

    sc = Scenario(q2_0=0.1)
    t0 = time.perf_counter()
    assert main(["optimize", "--q2-0", "0.1", "--limits", "paper", "--cold", "--cache-dir", str(tmp_path)]) == 0
    assert time.perf_counter() - t0 <= 60.0
    new = Solution.load(cache_path(sc, OCPSettings.for_scenario(sc), tmp_path))
    shipped = Solution.load(cache_path(sc, OCPSettings.for_scenario(sc)))
    assert np.array_equal(new.X, shipped.X) and np.array_equal(new.A, shipped.A)


# ------------------------------------------------------------------------------ frames: several jobs in one child
def test_one_render_child_takes_several_jobs_and_a_failing_one_does_not_stop_the_others(sine_trace, tmp_path) -> None:
    from workbench.sim import render as rendermod

    sine_trace.save(tmp_path / "t.npz", compact=True)
    paths = []
    for name, trace in (("a", tmp_path / "t.npz"), ("bad", tmp_path / "missing.npz"), ("b", tmp_path / "t.npz")):
        job = rendermod.RenderJob(trace=str(trace), times=[0.0, 1.0], frames_out=str(tmp_path / f"{name}.frames.npz"),
                                  width=64, height=48)
        job.write(tmp_path / f"{name}.json")
        paths.append(tmp_path / f"{name}.json")
    for backend in rendermod.candidate_backends():
        proc = rendermod.start(paths, backend)
        _, err = proc.communicate(timeout=120)
        if proc.returncode != rendermod.EXIT_NO_GL:
            break
    else:
        pytest.skip("no offscreen GL backend here")
    assert proc.returncode == 1 and "missing.npz" in err
    assert "missing.npz" in rendermod.error_path(paths[1]).read_text()
    assert not (tmp_path / "bad.frames.npz").exists()
    with np.load(tmp_path / "a.frames.npz") as a, np.load(tmp_path / "b.frames.npz") as b:
        assert a["frames"].shape == (2, 48, 64, 3) and a["frames"].std() > 5
        assert np.array_equal(a["frames"], b["frames"])  # the same scene, reused, draws the same


# ------------------------------------------------------------------------------ the comparison's pool of workers
POOL_REFERENCES = '''
import os
from pathlib import Path

LOG = Path(os.environ["WB_TEST_POOL_LOG"])


class Counting:
    """Logs, at the first call of each episode, its process, its class, how many of that class the process
    has constructed and its own state."""

    def __init__(self):
        cls = type(self)
        cls.made = cls.__dict__.get("made", 0) + 1
        self.calls = 0  # not reset by reset(): a fresh instance per episode shows 0 at each start

    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        if self.calls == 0:
            with LOG.open("a") as fh:
                fh.write(f"{os.getpid()} {type(self).__name__} {type(self).made} {self.calls}\\n")
        self.calls += 1
        return 0.0, 0.0


class Later(Counting):
    pass


class Crashes(Counting):
    def __call__(self, t, q, qdot):
        if t > 0.05:
            os._exit(7)
        return 0.0, 0.0
'''


def test_a_worker_runs_many_episodes_each_on_a_fresh_reference_and_a_crash_costs_one_episode(tmp_path,
                                                                                            monkeypatch) -> None:
    import json

    from workbench.compare import CompareConfig, compare

    refs = tmp_path / "pool_refs.py"
    refs.write_text(POOL_REFERENCES)
    log = tmp_path / "log.txt"
    monkeypatch.setenv("WB_TEST_POOL_LOG", str(log))
    config = CompareConfig(references=(f"{refs}:Counting", f"{refs}:Crashes", f"{refs}:Later"),
                           q2_0=(0.1, 0.0, -0.05), base=Scenario(duration_s=0.2), jobs=1, render=False,
                           progress=False, analysis=False)
    compare(config, tmp_path / "out", build_report=lambda result, path: path.write_bytes(b"%PDF"))
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    status = [(r["reference"], r["status"]) for r in m]
    assert status == [("Counting", "ok")] * 3 + [("Crashes", "crashed")] * 3 + [("Later", "ok")] * 3
    assert all("code 7" in r["reason"] for r in m if r["status"] == "crashed")
    rows = [line.split() for line in log.read_text().splitlines()]
    assert len(rows) == 6 and all(calls == "0" for *_, calls in rows)  # every episode began afresh
    assert all(made == "1" for _, _, made, _ in rows)  # each worker constructed each reference once
    runs = Counter((pid, cls) for pid, cls, _, _ in rows)
    assert max(runs.values()) >= 2  # ... and ran several of its episodes


def test_episodes_go_longest_first_once_each_reference_has_shown_what_its_episodes_take(tmp_path) -> None:
    """The scheduler's order (one worker here): each reference's first episode in the plan's order, then the
    references whose episodes took longest, so that the run ends on its shortest episodes."""
    from workbench.compare import CompareConfig
    from workbench.compare.scheduler import Scheduler, _Worker
    from workbench.results.compare import ReferenceInfo

    took = {"a": 1.0, "b": 3.0, "c": 2.0}
    config = CompareConfig(references=tuple(took), q2_0=(0.1, 0.0), render=False, progress=False, analysis=False)
    sched = Scheduler(config, tmp_path, [ReferenceInfo(name=n, spec=n) for n in took])
    sched.plan()
    sched.workers.append(_Worker(process=None, conn=None, specs=set()))
    order = []
    while sched.pending:
        task, worker = sched._next_episode()
        assert worker is sched.workers[0]  # the idle worker, no new one
        sched.pending.remove(task)
        sched.running.append(task)
        spec = task.episode.reference.spec
        order.append(f"{spec}{task.episode.scenario_index}")
        sched.running.remove(task)
        sched.costs.setdefault(spec, []).append(took[spec])
    assert order == ["a0", "b0", "c0", "b1", "c1", "a1"]


def test_the_traces_read_while_the_episodes_run_are_the_files(tmp_path) -> None:
    """The comparison reads each finished trace while it waits on the others (the report's parts then share
    it): what it read is what the file holds, column for column."""
    from workbench.compare import CompareConfig, compare

    seen = {}

    def report(result, path) -> None:
        for e in result.episodes:
            seen[e.stem] = e._trace
            loaded = Trace.load(e.trace_path)
            if e._trace is not None:
                assert all(np.array_equal(getattr(e._trace, c), getattr(loaded, c)) for c in COLUMNS)
        path.write_bytes(b"%PDF")

    config = CompareConfig(references=("hold", "sine"), q2_0=(0.1, 0.0, -0.05), base=Scenario(duration_s=0.3),
                           jobs=1, render=False, progress=False, analysis=False)
    compare(config, tmp_path / "out", build_report=report)
    assert len(seen) == 6 and sum(t is not None for t in seen.values()) >= 4  # all but the last ones
