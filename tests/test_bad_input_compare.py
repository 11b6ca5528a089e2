"""Bad input to ``compare``, ``simulate`` and ``validate`` that used to run, half-run or lose outputs.

Each case is refused before any work with one line naming the bad value (exit code 2), or, where it
is a failure of a run rather than bad input, recorded as one (status ``failed``, exit code 1) without
replacing what an earlier run wrote: a reference that does not resolve, a run whose every episode
fails, a sweep result that is missing, not one, or of another horizon or model, two outputs on one
path, a model whose home pose is singular for task 1, a reference returning NaN, the reason of a
reference that raises at once, and two comparisons on one ``--out``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from workbench.cli import main
from workbench.lock import LOCK_FILE
from workbench.paths import default_model_path

#: references that fail in every way a user's file does (the line numbers are asserted below)
REFERENCES = '''\
import math
import os
import time
from pathlib import Path


class Raise0:
    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        raise RuntimeError("broken from the start")  # line 12


class RaiseInReset:
    def reset(self, scenario):
        raise KeyError("no such gain")  # line 17

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class CtorFails:
    def __init__(self):
        self.ratio = 1 / 0  # line 25

    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class NaNAtHalf:
    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        return (math.nan, 0.0) if t >= 0.5 else (0.0, 0.0)


class WaitsInReset:
    """Holds its episode in reset() until $WB_TEST_RELEASE exists (at most 60 s)."""

    def reset(self, scenario):
        release = Path(os.environ["WB_TEST_RELEASE"])
        deadline = time.monotonic() + 60
        while not release.exists() and time.monotonic() < deadline:
            time.sleep(0.05)

    def __call__(self, t, q, qdot):
        return 0.0, 0.0
'''


@pytest.fixture(scope="module")
def refs(tmp_path_factory) -> Path:
    f = tmp_path_factory.mktemp("refs") / "user_refs.py"
    f.write_text(REFERENCES)
    return f


@pytest.fixture()
def stub_report(monkeypatch):
    """The report as a stub PDF (these tests are about which files are written, not what the PDF shows)."""
    import workbench.report

    monkeypatch.setattr(workbench.report, "build_report", lambda result, path: Path(path).write_bytes(b"%PDF stub"))


@pytest.fixture()
def no_episode(monkeypatch):
    """Any episode that starts fails the test: what is refused must be refused before that."""
    from workbench.compare.scheduler import Scheduler

    def run(self) -> None:
        raise AssertionError("an episode ran before the bad input was refused")

    monkeypatch.setattr(Scheduler, "run", run)


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def previous_set(out: Path) -> dict[str, bytes]:
    """An earlier comparison's outputs under ``out``; returns every file's bytes (by relative path)."""
    (out / "traces").mkdir(parents=True)
    (out / "traces" / "old_q2_+0.100.npz").write_bytes(b"old trace")
    for name in ("report.pdf", "metrics.json", "metrics.csv"):
        (out / name).write_bytes(f"old {name}".encode())
    return snapshot(out)


def snapshot(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()
            and p.name != LOCK_FILE}


def compare_args(out: Path, *refs: str, duration: str = "0.2") -> list[str]:
    args = ["compare", "--q2-0", "0.1", "--duration", duration, "--no-render", "--jobs", "2", "--out", str(out)]
    for r in refs:
        args += ["--reference", r]
    return args


# ------------------------------------------------------------------------------ row 6: references that do not resolve
@pytest.fixture(params=["name", "module", "file", "class"])
def unresolved(request, refs, tmp_path) -> tuple[str, str, str]:
    """A reference spec that does not resolve, the part of it its refusal names, and what it says is allowed."""
    missing = tmp_path / "missing.py"
    return {
        "name": ("nosuch", "'nosuch'", "allowed are energy, hold"),
        "module": ("no_such_module_wb:Foo", "'no_such_module_wb'", "allowed are energy, hold"),
        "file": (f"{missing}:Foo", repr(str(missing)), "allowed are energy, hold"),
        "class": (f"{refs}:Nope", "'Nope'", "its classes are CtorFails, NaNAtHalf, Raise0"),
    }[request.param]


def test_compare_refuses_a_reference_that_does_not_resolve_before_any_work(unresolved, tmp_path, no_episode,
                                                                          capsys) -> None:
    spec, named, allowed = unresolved
    out = tmp_path / "out"
    before = previous_set(out)
    rc = main(compare_args(out, "hold", spec) + ["--json", str(tmp_path / "copy.json")])
    err = one_line(capsys.readouterr().err)
    assert rc == 2 and named in err and allowed in err, err
    assert snapshot(out) == before and not (tmp_path / "copy.json").exists()
    assert not list(out.glob(".compare-*"))  # no staging folder left


def test_compare_refuses_an_unresolved_reference_in_a_new_folder_and_leaves_no_folder(tmp_path, capsys) -> None:
    out = tmp_path / "new"
    rc = main(compare_args(out, "nosuch"))
    assert rc == 2 and "'nosuch'" in one_line(capsys.readouterr().err)
    assert not out.exists()


def test_simulate_and_sweep_refuse_a_reference_that_does_not_resolve(unresolved, tmp_path, capsys) -> None:
    spec, named, allowed = unresolved
    j = tmp_path / "m.json"
    assert main(["simulate", "--reference", spec, "--duration", "0.1", "--json", str(j)]) == 2
    err = one_line(capsys.readouterr().err)
    assert named in err and allowed in err and not j.exists(), err
    out = tmp_path / "sweep"
    assert main(["sweep", "--reference", spec, "--family", "payload_mass", "--duration", "0.1", "--out", str(out)]) == 2
    err = one_line(capsys.readouterr().err)
    assert named in err and allowed in err and not out.exists(), err


# ------------------------------------------------------------------------------ row 6: a run where every episode fails
def test_a_run_whose_every_episode_fails_keeps_the_previous_outputs(refs, tmp_path, stub_report, capsys) -> None:
    out = tmp_path / "out"
    before = previous_set(out)
    copy = tmp_path / "copy.json"
    copy.write_text("previous copy")
    rc = main(compare_args(out, f"{refs}:Raise0", f"{refs}:RaiseInReset", f"{refs}:CtorFails")
              + ["--json", str(copy)])
    captured = capsys.readouterr()
    assert rc == 1, captured.err
    assert snapshot(out) == before and copy.read_text() == "previous copy"  # byte for byte
    assert "broken from the start" in captured.out and "no such gain" in captured.out and "division by zero" in \
        captured.out
    assert "wrote nothing" in captured.out and "left as they were" in captured.out


def test_a_run_whose_every_episode_fails_leaves_no_new_folder(refs, tmp_path, stub_report) -> None:
    from workbench.compare import CompareConfig, compare
    from workbench.scenario import Scenario

    out = tmp_path / "new"
    config = CompareConfig(references=(f"{refs}:Raise0",), q2_0=(0.1, 0.0), base=Scenario(duration_s=0.2), jobs=2,
                           render=False, progress=False, analysis=False)
    result = compare(config, out)
    assert not result.written and not result.any_result and [e.status for e in result.episodes] == ["failed"] * 2
    assert not out.exists()


# ------------------------------------------------------------------------------ row 7: the sweep a comparison reads
def sweep_result(path: Path, duration_s: float = 0.2, score: object = 0.5, model: str | None = None) -> Path:
    """A sweep result as ``workbench sweep`` writes it (the parts a comparison reads)."""
    from workbench.io import model_digest
    from workbench.results.sweep import SWEEP_FORMAT
    from workbench.scenario import Scenario

    path.parent.mkdir(parents=True, exist_ok=True)
    settings = {"base_scenario": Scenario(duration_s=duration_s).to_dict(), "model_sha256": model or model_digest()}
    path.write_text(json.dumps({"format": SWEEP_FORMAT, "settings": settings, "scores": {"hold": score}}))
    return path


@pytest.mark.parametrize("case", ["missing", "garbage", "folder", "not-a-sweep", "horizon", "model", "score-7.5",
                                  "score-nan", "score-text"])
def test_an_explicit_sweep_that_cannot_apply_is_refused_before_any_work(case, tmp_path, no_episode, capsys) -> None:
    out = tmp_path / "out"
    before = previous_set(out)
    path = tmp_path / "s" / "sweep.json"
    word = {"missing": "does not exist", "garbage": "not JSON", "folder": "folder", "not-a-sweep": "not a sweep",
            "horizon": "duration_s = 3.0 (this comparison: 0.2)", "model": "another model",
            "score-7.5": "7.5", "score-nan": "nan", "score-text": "'high'"}[case]
    if case == "garbage":
        path.parent.mkdir()
        path.write_text("{not json")
    elif case == "folder":
        path.mkdir(parents=True)
    elif case == "not-a-sweep":
        path.parent.mkdir()
        path.write_text(json.dumps([{"reference": "hold"}]))
    elif case != "missing":
        sweep_result(path, duration_s=3.0 if case == "horizon" else 0.2, model="0" * 64 if case == "model" else None,
                     score={"score-7.5": 7.5, "score-nan": math.nan, "score-text": "high"}.get(case, 0.5))
    rc = main(compare_args(out, "hold") + ["--sweep", str(path)])
    err = one_line(capsys.readouterr().err)
    assert rc == 2 and "--sweep" in err and str(path) in err and word in err, err
    assert snapshot(out) == before


def test_a_sweep_found_beside_out_is_used_only_where_it_applies(tmp_path, stub_report, monkeypatch, capsys) -> None:
    monkeypatch.delenv("WORKBENCH_SWEEP", raising=False)
    out = tmp_path / "out"
    beside = out / "sweep" / "sweep.json"

    def scores() -> list:
        return [r.get("robustness_score", "absent") for r in json.loads((out / "metrics.json").read_text())]

    for bad, word in (({"duration_s": 3.0}, "duration_s = 3.0 (this comparison: 0.2)"), ({"score": 7.5}, "7.5")):
        sweep_result(beside, **bad)
        assert main(compare_args(out, "hold")) == 0
        warning = one_line(capsys.readouterr().err)
        assert "warning" in warning and str(beside) in warning and word in warning and "not used" in warning
        assert scores() == ["absent"]  # skipped, never applied
    sweep_result(beside)
    assert main(compare_args(out, "hold")) == 0
    assert capsys.readouterr().err == "" and scores() == [0.5]
    monkeypatch.setenv("WORKBENCH_SWEEP", str(tmp_path / "nowhere.json"))  # the environment: implicit, warned
    assert main(compare_args(out, "hold")) == 0
    warning = one_line(capsys.readouterr().err)
    assert "WORKBENCH_SWEEP" in warning and "does not exist" in warning and scores() == ["absent"]


# ------------------------------------------------------------------------------ row 12: two outputs on one path
def test_simulate_refuses_two_outputs_on_one_path_and_an_output_on_its_input(refs, tmp_path, monkeypatch,
                                                                            capsys) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "s.toml"
    cfg.write_text("[scenario]\nduration_s = 0.1\n")
    cases = [(["--trace", "x.npz", "--json", "x.npz"], ("--json", "--trace", "same file")),
             (["--trace", "x.npz", "--json", f"../{tmp_path.name}/x.npz"], ("--json", "--trace", "same file")),
             (["--json", str(cfg), "--config", str(cfg)], ("--json", "--config")),
             (["--reference", f"{refs}:Raise0", "--trace", str(refs)], ("--trace", "--reference"))]
    src = refs.read_bytes()
    for argv, words in cases:
        assert main(["simulate", "--duration", "0.1", *argv]) == 2, argv
        err = one_line(capsys.readouterr().err)
        assert all(w in err for w in words), err
    assert not (tmp_path / "x.npz").exists() and refs.read_bytes() == src
    assert cfg.read_text() == "[scenario]\nduration_s = 0.1\n"


def test_compare_refuses_a_json_on_its_own_outputs_lock_or_inputs(tmp_path, no_episode, monkeypatch,
                                                                 capsys) -> None:
    monkeypatch.delenv("WORKBENCH_SWEEP", raising=False)
    out = tmp_path / "out"
    before = previous_set(out)
    (out / LOCK_FILE).write_text("")
    sweep = sweep_result(tmp_path / "sweep.json")
    beside = sweep_result(out / "sweep" / "sweep.json")
    cfg = tmp_path / "c.toml"
    cfg.write_text("[scenario]\nduration_s = 0.2\n")
    cases = [(str(out / "report.pdf"), "report.pdf"), (str(out / LOCK_FILE), "lock"),
             (str(sweep), "sweep"), (str(beside), "sweep"), (str(cfg), "--config")]
    for path, word in cases:
        extra = ["--sweep", str(sweep)] if path == str(sweep) else ["--config", str(cfg)] if path == str(cfg) else []
        rc = main(compare_args(out, "hold") + ["--json", path, *extra])
        err = one_line(capsys.readouterr().err)
        assert rc == 2 and "--json" in err and word in err, err
    assert snapshot(out) == before | {"sweep/sweep.json": beside.read_bytes()}
    assert json.loads(sweep.read_text())["scores"] == {"hold": 0.5} and cfg.read_text().startswith("[scenario]")


# ------------------------------------------------------------------------------ row 16: a singular home pose
HOME = '<key name="home" qpos="0 0 0 0 0 0 0 1.5707963267948966 1.5707963267948966 0"/>'


@pytest.mark.parametrize("home, word", [
    ("0 0 0 0 0 0 0 0 0 0", "rank 4 of 5"),  # the arm stretched straight down: task 1 loses a row
    ("0 0 0 0 0 0 0 1.5707963267948966 0 0", "q3, q8, q9, q10"),  # the wrist straight: q8 and q10 line up
])
def test_a_model_whose_home_pose_is_singular_for_task_1_is_refused_in_one_line(home, word, tmp_path, monkeypatch,
                                                                              capsys) -> None:
    text = default_model_path().read_text()
    assert HOME in text
    model = tmp_path / "stretched.xml"
    model.write_text(text.replace(HOME, f'<key name="home" qpos="{home}"/>'))
    monkeypatch.setenv("WORKBENCH_MODEL", str(model))
    j = tmp_path / "m.json"
    for argv in (["validate", "--json", str(j)], ["simulate", "--duration", "0.1", "--json", str(j)]):
        assert main(argv) == 2, argv
        err = one_line(capsys.readouterr().err)
        assert str(model) in err and "home pose" in err and "singular for task 1" in err and word in err, err
        assert not j.exists()


def test_the_shipped_home_pose_is_not_singular(plant) -> None:
    from workbench.plant.checks import home_singularity

    assert home_singularity(plant.model, plant.home_q) == ""


# ---------------------------------------------------------------------- rows 17, 19: what a failing reference says
def test_simulate_a_reference_returning_nan_fails_like_one_that_raises(refs, tmp_path, capsys) -> None:
    j = tmp_path / "m.json"
    assert main(["simulate", "--reference", f"{refs}:NaNAtHalf", "--duration", "1", "--json", str(j)]) == 1
    m = json.loads(j.read_text())
    assert m["status"] == "failed" and "non-finite" in m["reason"] and "nan" in m["reason"], m["reason"]
    assert "t = 0.500 s" in m["reason"] and m["peak_q2_rad"] is not None  # the half second before it is kept
    for name, during, line in (("Raise0", "__call__", 12), ("RaiseInReset", "reset()", 17),
                               ("CtorFails", "its constructor", 25)):
        assert main(["simulate", "--reference", f"{refs}:{name}", "--duration", "0.2", "--json", str(j)]) == 1
        reason = json.loads(j.read_text())["reason"]
        assert f"raised in {during}" in reason and f"({refs.name}:{line})" in reason, reason
    capsys.readouterr()


def test_compare_gives_each_failing_references_own_exception_and_line(refs, tmp_path, stub_report) -> None:
    out = tmp_path / "out"
    rc = main(compare_args(out, "hold", f"{refs}:Raise0", f"{refs}:RaiseInReset", f"{refs}:CtorFails",
                           f"{refs}:NaNAtHalf", duration="0.6"))
    assert rc == 1
    m = {r["reference"]: r for r in json.loads((out / "metrics.json").read_text())}
    want = {"Raise0": ("RuntimeError: broken from the start", 12), "RaiseInReset": ("KeyError: 'no such gain'", 17),
            "CtorFails": ("ZeroDivisionError: division by zero", 25)}
    for name, (what, line) in want.items():
        reason = m[name]["reason"]
        assert m[name]["status"] == "failed" and what in reason and f"({refs.name}:{line})" in reason, reason
        assert "trace.py" not in reason and m[name]["trace"] is None and m[name]["peak_q2_rad"] is None
    nan = m["NaNAtHalf"]
    assert nan["status"] == "failed" and "nan" in nan["reason"] and "t = 0.500 s" in nan["reason"]
    assert nan["trace"] is not None and m["hold"]["status"] == "ok"


def test_a_trace_of_no_step_saves_and_loads_in_both_layouts(tmp_path) -> None:
    from workbench.sim.trace import Trace

    empty = Trace.empty("failed", "reference X raised in reset()")
    for compact in (True, False):
        path = tmp_path / f"t{compact}.npz"
        empty.save(path, compact=compact)
        back = Trace.load(path)
        assert back.status == "failed" and back.reason == empty.reason and back.q.shape == (0, 10)


# ------------------------------------------------------------------------------ the --out lock
def test_a_second_compare_on_the_same_out_is_refused_naming_the_first(refs, tmp_path, stub_report, capsys) -> None:
    out = tmp_path / "out"
    release = tmp_path / "release"
    first = subprocess.Popen([sys.executable, "-m", "workbench", *compare_args(out, f"{refs}:WaitsInReset")],
                             env=os.environ | {"WB_TEST_RELEASE": str(release)}, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        lock = out / LOCK_FILE
        deadline = time.monotonic() + 60
        while not (lock.exists() and lock.read_text()) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert f"pid {first.pid}" in lock.read_text()
        before = snapshot(out)
        rc = main(compare_args(out, "hold"))
        err = one_line(capsys.readouterr().err)
        assert rc == 2 and "--out" in err and "in use" in err and f"pid {first.pid}" in err, err
        assert snapshot(out) == before  # the second did nothing there
    finally:
        release.write_text("go")
        stdout, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr
    assert json.loads((out / "metrics.json").read_text())[0]["status"] == "ok"
    assert main(compare_args(out, "hold")) == 0  # released: the next run takes the folder
