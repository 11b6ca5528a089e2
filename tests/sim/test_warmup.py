"""Compiling the kernels before the episodes (:mod:`workbench.sim.warmup`): in the parent, one notice, warm and
cold caches."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest

from tests.support.episode_endings import cli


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
