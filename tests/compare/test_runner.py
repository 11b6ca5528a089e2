"""The comparison (:mod:`workbench.compare.runner`): every way an episode ends is marked, failing references leave
the others complete, the optimality gap, compact traces, and no folder for a run that fails entirely."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from tests.support.comparison_outputs import pdf_pages
from tests.support.episode_endings import config
from workbench.references import Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode
from workbench.sim.trace import Trace


def test_a_run_whose_every_episode_fails_leaves_no_new_folder(failing_refs, tmp_path, stubbed_report) -> None:
    from workbench.compare import CompareConfig, compare
    from workbench.scenario import Scenario

    out = tmp_path / "new"
    config = CompareConfig(references=(f"{failing_refs}:Raise0",), q2_0=(0.1, 0.0), base=Scenario(duration_s=0.2),
                           jobs=2, render=False, progress=False, analysis=False)
    result = compare(config, out)
    assert not result.written and not result.any_result and [e.status for e in result.episodes] == ["failed"] * 2
    assert not out.exists()


BAD_REFERENCES = '''
import os
import signal


class Boom:
    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        if t > 0.2:
            raise RuntimeError("boom after 0.2 s")
        return 0.0, 0.0


class Crash:
    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        if t > 0.1:
            os.kill(os.getpid(), signal.SIGSEGV)
        return 0.0, 0.0
'''


# ------------------------------------------------------------------------------ failures stay local
def test_failing_references_are_marked_and_the_others_complete(tmp_path) -> None:
    from workbench.compare import CompareConfig, compare
    from workbench.scenario import Scenario

    bad = tmp_path / "bad.py"
    bad.write_text(BAD_REFERENCES)
    out = tmp_path / "out"
    # references_given=False: as the defaults are (a named reference that does not resolve is refused instead)
    config = CompareConfig(references=("hold", f"{bad}:Boom", f"{bad}:Crash", "no_such_reference"), q2_0=(0.1,),
                           base=Scenario(duration_s=0.5), jobs=2, render=False, progress=False, analysis=False,
                           references_given=False)
    result = compare(config, out)
    assert not result.ok  # not every episode was ok, but everything was written
    m = {r["reference"]: r for r in json.loads((out / "metrics.json").read_text())}
    assert m["hold"]["status"] == "ok" and m["hold"]["trace"] is not None
    assert m["Boom"]["status"] == "failed" and "boom after 0.2 s" in m["Boom"]["reason"]
    assert m["Crash"]["status"] == "crashed" and "SIGSEGV" in m["Crash"]["reason"]
    assert m["no_such_reference"]["status"] == "failed" and "unknown reference" in m["no_such_reference"]["reason"]
    # a reference that raises mid-episode keeps its trace up to the failure (as a diverged one does)
    assert m["Boom"]["trace"] is not None and m["Boom"]["peak_q2_rad"] >= 0.1
    for name in ("Crash", "no_such_reference"):  # no trace: every number is missing
        assert m[name]["peak_q2_rad"] is None and m[name]["trace"] is None
        assert m[name]["thrust"]["impulse_Ns"] is None
    from workbench.report import page_plan

    pages = pdf_pages(out / "report.pdf")
    assert len(pages) == len(page_plan(result))
    table = pages[1]
    assert any(t.startswith("crashed [") for t in table) and any(t.startswith("failed [") for t in table)
    assert any("SIGSEGV" in t for t in table)


def test_optimality_gap_is_relative_to_the_declared_optimum() -> None:
    from dataclasses import replace

    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.compare import EpisodeOutcome, ReferenceInfo, add_optimality_gaps
    from workbench.scenario import Scenario

    opt = ReferenceInfo("planner", "planner", is_optimum=True)  # the role, not the name, makes it the optimum
    other = ReferenceInfo("trajopt", "trajopt")
    a, b = Scenario(q2_0=0.1), Scenario(q2_0=0.0)

    def metrics(name: str, sc: Scenario, status: str, peak: float) -> EpisodeMetrics:
        return replace(EpisodeMetrics.failed(name, sc, status, ""), peak_q2_rad=peak)

    eps = [EpisodeOutcome(opt, a, 0, "t_a", metrics("planner", a, "ok", 1.2)),
           EpisodeOutcome(opt, b, 1, "t_b", metrics("planner", b, "failed", float("nan"))),
           EpisodeOutcome(other, a, 0, "e_a", metrics("trajopt", a, "ok", 0.9)),
           EpisodeOutcome(other, b, 1, "e_b", metrics("trajopt", b, "ok", 0.5))]
    add_optimality_gaps(eps)
    assert eps[0].metrics.optimality_gap == pytest.approx(1.0)
    assert eps[2].metrics.optimality_gap == pytest.approx(0.75)
    assert eps[1].metrics.optimality_gap is None and eps[3].metrics.optimality_gap is None


# ------------------------------------------------------------------------------ every status, through compare
def test_every_way_an_episode_ends_is_marked_and_nothing_computed_is_lost(status_refs, tmp_path) -> None:
    from workbench.compare import compare
    from workbench.sim.trace import Trace

    names = ("Sleepy", "Raises", "Killed", "Exits", "Blows", "Singular")
    t0 = time.perf_counter()
    result = compare(config("hold", *(f"{status_refs}:{n}" for n in names), "no_such_reference", episode_timeout_s=3.0,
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
