"""``workbench compare`` when things go wrong: hanging, failing, crashing, diverging references; bad or
unwritable output paths; signals; a killed run; the old output set; colliding names; the kernels' compile."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from workbench.cli import main

#: references that end their episode in every way an episode can end (test-only tricks: the last
#: two reach into the closed loop from the stack, which a real reference never does)
STATUS_REFERENCES = '''
import os
import signal
import sys
import threading
import time
from pathlib import Path


def _closed_loop():
    from workbench.sim.closed_loop import ClosedLoop

    f = sys._getframe(1)
    while f is not None:
        for v in list(f.f_locals.values()):
            if isinstance(v, ClosedLoop):
                return v
            if isinstance(getattr(v, "loop", None), ClosedLoop):
                return v.loop
        f = f.f_back
    raise RuntimeError("no closed loop on the stack")


class _Ref:
    def reset(self, scenario):
        pass


class Sleepy(_Ref):
    """Never returns (writes its pid to $WB_TEST_PIDFILE first, where that is set)."""

    def __call__(self, t, q, qdot):
        pidfile = os.environ.get("WB_TEST_PIDFILE")
        if pidfile:
            Path(pidfile).write_text(str(os.getpid()))
        time.sleep(3600)
        return 0.0, 0.0


class Raises(_Ref):
    def __call__(self, t, q, qdot):
        if t > 0.05:
            raise RuntimeError("raised on purpose after 0.05 s")
        return 0.0, 0.0


class Killed(_Ref):
    def __call__(self, t, q, qdot):
        if t > 0.05:
            os.kill(os.getpid(), signal.SIGKILL)
        return 0.0, 0.0


class Exits(_Ref):
    def __call__(self, t, q, qdot):
        if t > 0.05:
            os._exit(3)
        return 0.0, 0.0


class Blows(_Ref):
    """Throws the plant's velocities beyond the divergence limit at t = 0.1 s."""

    def reset(self, scenario):
        self.loop = _closed_loop()

    def __call__(self, t, q, qdot):
        if t >= 0.1:
            self.loop.data.qvel[:] = 1e3
        return 0.0, 0.0


class Singular(_Ref):
    """Makes the controller report a singular hierarchy from t = 0.1 s."""

    def reset(self, scenario):
        from workbench.control.types import SingularJacobian

        loop = _closed_loop()
        inner = loop.controller

        class Wrapped:
            kernel_call = None  # no compiled kernel to call directly: the loop calls compute_ctrl below

            def __getattr__(self, name):
                return getattr(inner, name)

            def compute_ctrl(self, d, cmd, ctrl):
                if d.time >= 0.1:
                    raise SingularJacobian("cond(J_bar) beyond the limit (forced)")
                return inner.compute_ctrl(d, cmd, ctrl)

        loop.controller = Wrapped()

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class SelfInterrupt(_Ref):
    """Ctrl-C delivered to this episode's process only."""

    def __call__(self, t, q, qdot):
        if t > 0.05:
            os.kill(os.getpid(), signal.SIGINT)
        return 0.0, 0.0


class GroupInterrupt(_Ref):
    """Ctrl-C delivered, once, to the whole process group (the comparison and every episode)."""

    sent = False

    def __call__(self, t, q, qdot):
        if t > 0.05 and not GroupInterrupt.sent:
            GroupInterrupt.sent = True
            os.killpg(os.getpgid(0), signal.SIGINT)
            time.sleep(0.2)
        return 0.0, 0.0
'''


@pytest.fixture(scope="module")
def refs(tmp_path_factory) -> Path:
    f = tmp_path_factory.mktemp("refs") / "status_refs.py"
    f.write_text(STATUS_REFERENCES)
    return f


def stub_report(result, path) -> None:
    Path(path).write_bytes(b"%PDF-1.4 stub")


def config(*references: str, **kw):
    from workbench.compare import CompareConfig
    from workbench.scenario import Scenario

    options = {"q2_0": (0.1,), "base": Scenario(duration_s=0.2), "jobs": 2, "render": False, "progress": False,
               "analysis": False} | kw
    return CompareConfig(references=tuple(references), **options)


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, **kw)


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


def previous_set(out: Path, video: bool = True) -> None:
    """An earlier comparison's outputs, every piece marked ``old``."""
    (out / "traces").mkdir(parents=True)
    (out / "traces" / "old.npz").write_bytes(b"old")
    if video:
        (out / "videos").mkdir()
        (out / "videos" / "old.mp4").write_bytes(b"old")
    for name in ("report.pdf", "metrics.json", "metrics.csv"):
        (out / name).write_bytes(b"old")


def is_previous_set(out: Path) -> bool:
    return all((out / n).read_bytes() == b"old" for n in ("report.pdf", "metrics.json", "metrics.csv")) and \
        sorted(p.name for p in (out / "traces").iterdir()) == ["old.npz"]


# ------------------------------------------------------------------------------ every status, through compare
def test_every_way_an_episode_ends_is_marked_and_nothing_computed_is_lost(refs, tmp_path) -> None:
    from workbench.compare import compare
    from workbench.sim.trace import Trace

    names = ("Sleepy", "Raises", "Killed", "Exits", "Blows", "Singular")
    t0 = time.perf_counter()
    result = compare(config("hold", *(f"{refs}:{n}" for n in names), "no_such_reference", episode_timeout_s=3.0,
                            references_given=False), tmp_path / "out")  # as the defaults: marked, not refused
    wall = time.perf_counter() - t0
    assert wall < 60  # the sleeper was stopped at its limit, not waited for
    m = {r["reference"]: r for r in json.loads((tmp_path / "out" / "metrics.json").read_text())}
    status = {k: (v["status"], v["reason"]) for k, v in m.items()}
    assert status["hold"] == ("ok", "")
    assert status["Sleepy"][0] == "timeout" and "3 s" in status["Sleepy"][1], status["Sleepy"]
    assert status["Raises"][0] == "failed" and "raised on purpose" in status["Raises"][1]
    assert status["Killed"][0] == "crashed" and "SIGKILL" in status["Killed"][1]
    assert status["Exits"][0] == "crashed" and "code 3" in status["Exits"][1]
    assert status["Blows"][0] == "diverged" and "t = 0.10" in status["Blows"][1], status["Blows"]
    assert status["Singular"][0] == "singular" and "forced" in status["Singular"][1], status["Singular"]
    assert status["no_such_reference"][0] == "failed"
    assert not result.ok
    # what the diverged and singular episodes computed before they stopped is kept: metrics and trace
    for name in ("hold", "Blows", "Singular"):
        assert m[name]["trace"] is not None and m[name]["peak_q2_rad"] is not None
        tr = Trace.load(tmp_path / "out" / m[name]["trace"])
        assert len(tr.t) == (200 if name == "hold" else pytest.approx(100, abs=2))
    if m["Raises"]["trace"] is not None:  # where the runner keeps the steps before the exception
        assert len(Trace.load(tmp_path / "out" / m["Raises"]["trace"]).t) == pytest.approx(50, abs=2)
    for name in ("Sleepy", "Killed", "Exits"):  # killed: nothing came back
        assert m[name]["trace"] is None and m[name]["peak_q2_rad"] is None
    # the report is written and marks them
    assert (tmp_path / "out" / "report.pdf").read_bytes().startswith(b"%PDF")


def test_the_episode_time_limit_defaults_from_the_duration_and_is_an_option(tmp_path, capsys) -> None:
    from workbench.compare import CompareConfig
    from workbench.scenario import Scenario
    from workbench.timeouts import TIMEOUT_PER_SIM_S, TIMEOUT_STARTUP_S

    sc = Scenario(duration_s=15.0)
    assert CompareConfig().episode_limit_s(sc) == TIMEOUT_STARTUP_S + TIMEOUT_PER_SIM_S * 15.0
    assert CompareConfig(episode_timeout_s=7.0).episode_limit_s(sc) == 7.0
    assert CompareConfig(episode_timeout_s=float("inf")).episode_limit_s(sc) == float("inf")
    for bad in ("0", "-1", "soon", "nan"):
        with pytest.raises(SystemExit) as exc:
            main(["compare", "--episode-timeout", bad, "--out", str(tmp_path / "out")])
        err = one_line(capsys.readouterr().err)
        assert exc.value.code == 2 and bad in err and "--episode-timeout" in err
    assert not (tmp_path / "out").exists()


def test_a_reference_that_never_returns_times_out_on_the_command_line(refs, tmp_path, monkeypatch, capsys) -> None:
    import workbench.report

    monkeypatch.setattr(workbench.report, "build_report", stub_report)
    rc = main(["compare", "--reference", "hold", "--reference", f"{refs}:Sleepy", "--q2-0", "0.1", "--duration",
               "0.2", "--no-render", "--jobs", "2", "--episode-timeout", "2", "--out", str(tmp_path / "out")])
    assert rc == 1  # not every episode was ok; everything was written
    m = {x["reference"]: x["status"] for x in json.loads((tmp_path / "out" / "metrics.json").read_text())}
    assert m == {"hold": "ok", "Sleepy": "timeout"}
    assert "Sleepy: timeout: no result within 2 s" in capsys.readouterr().out


# ------------------------------------------------------------------------------ output paths, checked up front
@pytest.fixture()
def nothing_runs(monkeypatch):
    """Any episode that starts fails the test: output paths must be refused before that."""
    import workbench.compare.runner

    def run(*a, **k):
        raise AssertionError("the comparison ran before its output paths were checked")

    monkeypatch.setattr(workbench.compare.runner, "run", run)


@pytest.mark.parametrize("case", ["json-is-a-folder", "json-folder-missing", "json-empty", "json-unwritable",
                                  "json-is-our-output", "out-empty", "out-is-a-file", "out-unwritable"])
def test_output_paths_are_refused_before_anything_runs(case, tmp_path, nothing_runs, capsys) -> None:
    out = tmp_path / "out"
    folder = tmp_path / "a_folder"
    folder.mkdir()
    afile = tmp_path / "a_file"
    afile.write_text("x")
    option, value, word = {
        "json-is-a-folder": ("--json", str(folder), "a_folder"),
        "json-folder-missing": ("--json", str(tmp_path / "missing" / "m.json"), "missing"),
        "json-empty": ("--json", "", "''"),
        "json-unwritable": ("--json", "/proc/wb-test.json", "/proc/wb-test.json"),  # root writes anywhere else
        "json-is-our-output": ("--json", str(out / "traces" / "m.json"), "traces"),
        "out-empty": ("--out", "", "''"),
        "out-is-a-file": ("--out", str(afile), "a_file"),
        "out-unwritable": ("--out", "/proc/wb-test/out", "/proc/wb-test/out"),
    }[case]
    if case == "json-is-our-output":
        previous_set(out)
    args = ["compare", "--reference", "hold", "--q2-0", "0.1", "--duration", "0.2", "--no-render"]
    args += ["--out", str(out), option, value] if option == "--json" else [option, value]
    before = sorted(os.listdir(Path.cwd()))
    try:
        rc = main(args)
    except SystemExit as exc:  # refused by the argument parser
        rc = exc.code
    err = one_line(capsys.readouterr().err)
    assert rc == 2 and option in err and word in err, err
    assert sorted(os.listdir(Path.cwd())) == before  # nothing written where we stand ('' is not '.')
    if case == "json-is-our-output":
        assert is_previous_set(out)
    else:
        assert not out.exists()


def test_os_errors_while_installing_are_one_line_exit_2_and_leave_the_previous_set(tmp_path, monkeypatch,
                                                                                    capsys) -> None:
    import workbench.compare.outputs as outputs
    import workbench.report

    monkeypatch.setattr(workbench.report, "build_report", stub_report)

    out = tmp_path / "out"
    previous_set(out)
    real = os.replace
    calls = []

    def failing(src, dst):
        calls.append((src, dst))
        if len(calls) == 4:  # halfway through the swap
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(outputs, "_replace", failing)
    rc = main(["compare", "--reference", "hold", "--q2-0", "0.1", "--duration", "0.2", "--no-render",
               "--out", str(out), "--json", str(tmp_path / "copy.json")])
    err = one_line(capsys.readouterr().err)
    assert rc == 2 and "No space left on device" in err and str(out) in err
    assert len(calls) >= 4
    assert is_previous_set(out) and sorted(p.name for p in out.iterdir()) == [
        ".workbench.lock", "metrics.csv", "metrics.json", "report.pdf", "traces", "videos"]
    assert not (tmp_path / "copy.json").exists()


# ------------------------------------------------------------------------------ the output set, replaced as one
def test_the_output_set_is_replaced_as_one(tmp_path, monkeypatch) -> None:
    import workbench.compare.outputs as outputs
    from workbench.compare import compare

    out = tmp_path / "out"
    previous_set(out)
    (out / "notes.txt").write_text("mine")  # not ours: left alone
    real = os.replace
    seen = []

    def kinds() -> set[str]:
        """Which set each of our entries in ``out`` belongs to: old, new."""
        found = set()
        for name in ("report.pdf", "metrics.json", "metrics.csv"):
            if (out / name).exists():
                found.add("old" if (out / name).read_bytes() == b"old" else "new")
        for name in ("traces", "videos"):
            if (out / name).is_dir():
                found.add("old" if any(p.name.startswith("old.") for p in (out / name).iterdir()) else "new")
        return found

    def watching(src, dst):
        r = real(src, dst)
        seen.append(kinds())
        return r

    monkeypatch.setattr(outputs, "_replace", watching)
    compare(config("hold"), out, build_report=stub_report)
    assert seen and all(s != {"old", "new"} for s in seen), seen  # a reader never sees a mix
    # exactly the new set (no videos/ left from the earlier --video run), and the user's file
    assert sorted(p.name for p in out.iterdir()) == [".workbench.lock", "metrics.csv", "metrics.json", "notes.txt",
                                                     "report.pdf", "traces"]
    assert [p.name for p in (out / "traces").iterdir()] == ["hold_q2_+0.100.npz"]
    assert (out / "notes.txt").read_text() == "mine"


# ------------------------------------------------------------------------------ names
def test_close_angles_get_their_own_files_and_duplicates_are_refused(tmp_path, capsys) -> None:
    from workbench.compare import compare
    from workbench.compare.scheduler import episode_stem
    from workbench.plant.model import Q2
    from workbench.sim.trace import Trace

    assert episode_stem("hold", 0.1) == "hold_q2_+0.100" and episode_stem("hold", -0.05) == "hold_q2_-0.050"
    out = tmp_path / "out"
    compare(config("hold", q2_0=(0.1, 0.1004)), out, build_report=stub_report)
    m = json.loads((out / "metrics.json").read_text())
    assert len({r["trace"] for r in m}) == 2
    for r in m:
        assert Trace.load(out / r["trace"]).q[0, Q2] == pytest.approx(r["scenario"]["q2_0"], rel=1e-7)  # float32
    assert len(list((out / "traces").iterdir())) == 2
    rc = main(["compare", "--reference", "hold", "--q2-0", "0.1", "--q2-0", "0.1", "--out", str(tmp_path / "dup")])
    err = one_line(capsys.readouterr().err)
    assert rc == 2 and "0.1" in err and "twice" in err
    assert not (tmp_path / "dup").exists()


def test_references_whose_names_slug_alike_get_their_own_files(tmp_path) -> None:
    from workbench.compare.scheduler import Scheduler
    from workbench.results.compare import ReferenceInfo

    cfg = config("a", q2_0=(0.1,))
    refs = [ReferenceInfo("a b", "x"), ReferenceInfo("a_b", "y"), ReferenceInfo("a:b", "z")]
    s = Scheduler(cfg, tmp_path, refs)
    s.plan()
    assert len({e.stem for e in s.episodes}) == 3


# ------------------------------------------------------------------------------ signals
def test_episodes_keep_ignoring_ctrl_c_when_the_comparison_ignores_it(refs, tmp_path) -> None:
    out = tmp_path / "out"
    r = cli("compare", "--reference", "hold", "--reference", f"{refs}:GroupInterrupt", "--q2-0", "0.1",
            "--duration", "0.5", "--no-render", "--jobs", "2", "--out", str(out),
            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN), timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    m = {x["reference"]: x["status"] for x in json.loads((out / "metrics.json").read_text())}
    assert m == {"hold": "ok", "GroupInterrupt": "ok"}


def test_an_episode_killed_by_an_interrupt_the_comparison_did_not_get_installs_nothing(refs, tmp_path,
                                                                                         capsys) -> None:
    out = tmp_path / "out"
    previous_set(out)
    rc = main(["compare", "--reference", "hold", "--reference", f"{refs}:SelfInterrupt", "--q2-0", "0.1",
               "--duration", "0.2", "--no-render", "--jobs", "2", "--out", str(out)])
    err = one_line(capsys.readouterr().err)
    assert rc == 130 and "SIGINT" in err and "interrupted" in err
    assert is_previous_set(out) and sorted(p.name for p in out.iterdir()) == [
        ".workbench.lock", "metrics.csv", "metrics.json", "report.pdf", "traces", "videos"]


# ------------------------------------------------------------------------------ a killed run
def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone for our purpose
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_stale_staging_folders_are_removed_by_the_next_run_live_ones_kept(tmp_path) -> None:
    from workbench.compare import compare
    from workbench.compare.outputs import OWNER_FILE

    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen(["true"])
    dead.wait()
    (out / ".compare-dead").mkdir()
    (out / ".compare-dead" / OWNER_FILE).write_text(f"{dead.pid}\n")
    (out / ".compare-live").mkdir()
    (out / ".compare-live" / OWNER_FILE).write_text(f"{os.getpid()}\n")  # this process: alive
    (out / ".compare-starting").mkdir()  # no owner yet, just made: a run that is starting
    compare(config("hold"), out, build_report=stub_report)
    hidden = sorted(p.name for p in out.iterdir() if p.name.startswith("."))
    assert hidden == [".compare-live", ".compare-starting", ".workbench.lock"]


def test_a_killed_run_leaves_nothing_behind_after_the_next(refs, tmp_path) -> None:
    from workbench.compare import compare

    out = tmp_path / "out"
    pidfile = tmp_path / "episode.pid"
    proc = subprocess.Popen([sys.executable, "-m", "workbench", "compare", "--reference", f"{refs}:Sleepy",
                             "--q2-0", "0.1", "--duration", "0.2", "--no-render", "--out", str(out)],
                            env=os.environ | {"WB_TEST_PIDFILE": str(pidfile)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    child = None
    try:
        deadline = time.monotonic() + 60
        while not (pidfile.exists() and pidfile.read_text()) and time.monotonic() < deadline:
            time.sleep(0.05)
        child = int(pidfile.read_text())
        proc.kill()
        proc.wait()
        assert [p.name for p in out.iterdir() if p.name.startswith(".compare-")]  # left by the killed run
        deadline = time.monotonic() + 10
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child)  # the episode died with the comparison
        compare(config("hold"), out, build_report=stub_report)
        assert sorted(p.name for p in out.iterdir()) == [".workbench.lock", "metrics.csv", "metrics.json", "report.pdf",
                                                         "traces"]
    finally:
        if proc.poll() is None:
            proc.kill()
        if child is not None and _alive(child):
            os.kill(child, signal.SIGKILL)


# ------------------------------------------------------------------------------ the kernels' compile
def test_the_kernels_are_compiled_in_the_parent_before_the_episodes_start(tmp_path) -> None:
    code = """if True:
        import json, sys
        from pathlib import Path
        from workbench.compare import scheduler, compare, CompareConfig
        from workbench.scenario import Scenario

        seen = {}
        original = scheduler.Scheduler.run

        def run(self):
            from workbench.control.kernels.hierarchy import control
            from workbench.sim import closed_loop
            seen["control"] = len(control.signatures)
            seen["record"] = len(closed_loop._record.signatures)
            return original(self)

        scheduler.Scheduler.run = run
        cfg = CompareConfig(references=("hold",), q2_0=(0.1,), base=Scenario(duration_s=0.2), jobs=1,
                            render=False, progress=False, analysis=False)
        compare(cfg, sys.argv[1], build_report=lambda r, p: Path(p).write_bytes(b"%PDF"))
        print(json.dumps(seen))
    """
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    seen = json.loads(r.stdout.strip().splitlines()[-1])
    assert seen["control"] >= 1 and seen["record"] >= 1, seen


def test_the_compile_notice_is_one_line_and_only_when_it_takes_long(monkeypatch, capsys) -> None:
    import workbench.sim.warmup as warmup
    from workbench.scenario import Scenario

    monkeypatch.setattr(warmup, "_compile", lambda base: time.sleep(0.5))
    warmup.warm_up(Scenario(), notice_after_s=0.05)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("compiling kernels, once per machine")
    monkeypatch.setattr(warmup, "_compile", lambda base: None)
    warmup.warm_up(Scenario(), notice_after_s=0.5)
    assert capsys.readouterr().err == ""

    def broken(base):
        raise RuntimeError("no plant")

    monkeypatch.setattr(warmup, "_compile", broken)
    warmup.warm_up(Scenario(), notice_after_s=0.5)  # each episode reports its own failure
    assert capsys.readouterr().err == ""


def test_a_warm_cache_starts_no_compile_helper(monkeypatch) -> None:
    """The warm-up forks its helper only for kernels numba has not cached for their current source."""
    import workbench.sim.warmup as warmup
    from workbench.control.kernels.hierarchy import control
    from workbench.numba_compat import cached
    from workbench.references.shaping import compiled_shaper_step
    from workbench.scenario import Scenario
    from workbench.sim.closed_loop import _diverged, _record

    warmup.warm_up(Scenario())
    assert all(cached(k) for k in (control, _record, compiled_shaper_step(), _diverged))
    assert warmup.start_helper(Scenario(), own_threads=threading.active_count() - 1) is None
    assert not cached(object())  # not a numba dispatcher: taken for cold
    # nor from a process running threads of others (their locks would be copied half-held)
    monkeypatch.setattr("workbench.numba_compat.cached", lambda kernel: False)
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    try:
        assert warmup.start_helper(Scenario(), own_threads=threading.active_count() - 2) is None
    finally:
        stop.set()
        other.join()


@pytest.mark.slow
def test_a_cold_cache_is_compiled_once_outside_every_episode(tmp_path) -> None:
    """An empty numba cache (NUMBA_CACHE_DIR): one notice, and no episode's wall time holds the compile."""
    env = os.environ | {"NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    r = cli("compare", "--reference", "hold", "--reference", "sine", "--q2-0", "0.1", "--duration", "0.2",
            "--no-render", "--out", str(tmp_path / "out"), env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("compiling kernels, once per machine") == 1
    for rec in json.loads((tmp_path / "out" / "metrics.json").read_text()):
        assert rec["wall_s"] < 5.0, rec["wall_s"]


_REQUESTED = """
import json
import workbench.sim.warmup as warmup
import workbench.control.kernels.hierarchy as H
from workbench.scenario import Scenario

declared = H.late_callees()
H.late_callees = lambda: []  # the helper compiles none of them: control compiles what it calls
warmup._compile(Scenario())
def requested(kernel):
    return {repr(key[0]) for key in kernel._cache._cache_file._load_index()}  # numba's index: (types, ...)
print(json.dumps([repr(tuple(sig)) in requested(kernel) for kernel, sig in declared]))
"""


@pytest.mark.slow
def test_the_helper_compiles_the_argument_types_the_controller_kernel_calls_its_callees_with(tmp_path) -> None:
    """Each of ``late_callees``' signatures is one that ``control``, compiled cold alone, asked for: the parent's
    compile finds the helper's in the cache instead of compiling another specialisation."""
    env = os.environ | {"NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    r = subprocess.run([sys.executable, "-c", _REQUESTED], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    found = json.loads(r.stdout.strip().splitlines()[-1])
    assert found and all(found), found
