"""``workbench compare`` (:mod:`workbench.cli.compare`) as a user meets it: its outputs end to end on short
scenarios, bad input and output paths refused before any work, failing references, time limits and the
``--out`` lock."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.support.comparison_outputs import COMPARED_SCHEMA, CSV_COLUMNS, pdf_pages, run_cli, schema, tiny_config
from tests.support.episode_endings import is_previous_set, previous_set, single_line, stub_report
from tests.support.failing_references import one_line
from workbench.cli import main
from workbench.lock import LOCK_FILE


@pytest.fixture()
def no_episode(monkeypatch):
    """Any episode that starts fails the test: what is refused must be refused before that."""
    from workbench.compare.scheduler import Scheduler

    def run(self) -> None:
        raise AssertionError("an episode ran before the bad input was refused")

    monkeypatch.setattr(Scheduler, "run", run)


def previous_outputs(out: Path) -> dict[str, bytes]:
    """An earlier comparison's outputs under ``out``; returns every file's bytes (by relative path)."""
    (out / "traces").mkdir(parents=True)
    (out / "traces" / "old_q2_+0.100.npz").write_bytes(b"old trace")
    for name in ("report.pdf", "metrics.json", "metrics.csv"):
        (out / name).write_bytes(f"old {name}".encode())
    return snapshot(out)


def snapshot(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()
            and p.name != LOCK_FILE}


def compare_args(out: Path, *failing_refs: str, duration: str = "0.2") -> list[str]:
    args = ["compare", "--q2-0", "0.1", "--duration", duration, "--no-render", "--jobs", "2", "--out", str(out)]
    for r in failing_refs:
        args += ["--reference", r]
    return args


def test_compare_refuses_a_reference_that_does_not_resolve_before_any_work(unresolved, tmp_path, no_episode,
                                                                          capsys) -> None:
    spec, named, allowed = unresolved
    out = tmp_path / "out"
    before = previous_outputs(out)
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


# ------------------------------------------------------------------------------ a run where every episode fails
def test_a_run_whose_every_episode_fails_keeps_the_previous_outputs(failing_refs, tmp_path, stubbed_report,
                                                                     capsys) -> None:
    out = tmp_path / "out"
    before = previous_outputs(out)
    copy = tmp_path / "copy.json"
    copy.write_text("previous copy")
    rc = main(compare_args(out, f"{failing_refs}:Raise0", f"{failing_refs}:RaiseInReset", f"{failing_refs}:CtorFails")
              + ["--json", str(copy)])
    captured = capsys.readouterr()
    assert rc == 1, captured.err
    assert snapshot(out) == before and copy.read_text() == "previous copy"  # byte for byte
    assert "broken from the start" in captured.out and "no such gain" in captured.out and "division by zero" in \
        captured.out
    assert "wrote nothing" in captured.out and "left as they were" in captured.out


# ------------------------------------------------------------------------------ the sweep a comparison reads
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
    before = previous_outputs(out)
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


def test_a_sweep_found_beside_out_is_used_only_where_it_applies(tmp_path, stubbed_report, monkeypatch, capsys) -> None:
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


def test_compare_refuses_a_json_on_its_own_outputs_lock_or_inputs(tmp_path, no_episode, monkeypatch,
                                                                 capsys) -> None:
    monkeypatch.delenv("WORKBENCH_SWEEP", raising=False)
    out = tmp_path / "out"
    before = previous_outputs(out)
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


def test_compare_gives_each_failing_references_own_exception_and_line(failing_refs, tmp_path, stubbed_report) -> None:
    out = tmp_path / "out"
    rc = main(compare_args(out, "hold", f"{failing_refs}:Raise0", f"{failing_refs}:RaiseInReset",
                           f"{failing_refs}:CtorFails", f"{failing_refs}:NaNAtHalf", duration="0.6"))
    assert rc == 1
    m = {r["reference"]: r for r in json.loads((out / "metrics.json").read_text())}
    want = {"Raise0": ("RuntimeError: broken from the start", 12), "RaiseInReset": ("KeyError: 'no such gain'", 17),
            "CtorFails": ("ZeroDivisionError: division by zero", 25)}
    for name, (what, line) in want.items():
        reason = m[name]["reason"]
        assert m[name]["status"] == "failed" and what in reason and f"({failing_refs.name}:{line})" in reason, reason
        assert "trace.py" not in reason and m[name]["trace"] is None and m[name]["peak_q2_rad"] is None
    nan = m["NaNAtHalf"]
    assert nan["status"] == "failed" and "nan" in nan["reason"] and "t = 0.500 s" in nan["reason"]
    assert nan["trace"] is not None and m["hold"]["status"] == "ok"


# ------------------------------------------------------------------------------ the --out lock
def test_a_second_compare_on_the_same_out_is_refused_naming_the_first(failing_refs, tmp_path, stubbed_report,
                                                                      capsys) -> None:
    out = tmp_path / "out"
    release = tmp_path / "release"
    first = subprocess.Popen([sys.executable, "-m", "workbench", *compare_args(out, f"{failing_refs}:WaitsInReset")],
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


CORE_KEYS = {"reference", "scenario", "status", "reason", "peak_q2_rad", "q2_at_end_rad", "energy_gain_J",
             "task1", "thrust", "limits", "wall_s", "real_time_factor"}


USER_REFERENCE = '''
class Lean:
    """Step both elbows to fixed angles (the workbench rate-limits the step)."""

    def __init__(self):
        self.resets = 0

    def reset(self, scenario):
        self.resets += 1

    def __call__(self, t, q, qdot):
        return 0.3, -0.2
'''


def as_float(cell: str) -> float | None:
    return None if cell == "n/a" else float(cell)


def close_to_display(cell: str, value: float | None) -> bool:
    """``cell`` is ``value`` at the table's three significant digits (or both are missing)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return cell == "n/a"
    shown = as_float(cell)
    return shown is not None and math.isclose(shown, value, rel_tol=6e-3, abs_tol=1e-12)


# ------------------------------------------------------------------------------ one small comparison
@pytest.fixture(scope="module")
def small(tmp_path_factory) -> dict:
    """hold, sine and a user's reference file, q2(0) = 0.1 and 0, 1.5 s, no frames."""
    tmp = tmp_path_factory.mktemp("compare")
    user = tmp / "my_reference.py"
    user.write_text(USER_REFERENCE)
    out = tmp / "out"
    extra = tmp / "copy.json"
    rc = main(["compare", "--reference", "hold", "--reference", "sine", "--reference", f"{user}:Lean",
               "--q2-0", "0.1", "--q2-0", "0", "--duration", "1.5", "--no-render", "--jobs", "2",
               "--out", str(out), "--json", str(extra)])
    return {"rc": rc, "out": out, "extra": extra, "metrics": json.loads((out / "metrics.json").read_text())}


def test_outputs_exist_and_metrics_are_complete(small) -> None:
    out = small["out"]
    assert small["rc"] == 0
    for name in ("report.pdf", "metrics.json", "metrics.csv"):
        assert (out / name).stat().st_size > 0
    assert json.loads(small["extra"].read_text()) == small["metrics"]
    m = small["metrics"]
    assert [(r["reference"], r["scenario"]["q2_0"]) for r in m] == [
        (ref, q) for ref in ("hold", "sine", "Lean") for q in (0.1, 0.0)]
    for r in m:
        assert CORE_KEYS <= set(r)
        assert "optimality_gap" in r and r["optimality_gap"] is None  # trajopt did not run
        assert r["status"] == "ok" and r["scenario"]["duration_s"] == 1.5
    # nothing but the outputs and the folder's lock is left in the folder (no staging, no temporary files)
    assert sorted(p.name for p in out.iterdir()) == [".workbench.lock", "metrics.csv", "metrics.json", "report.pdf",
                                                     "traces"]


def test_traces_are_the_episodes(small) -> None:
    from workbench.plant.model import Q2
    from workbench.sim.trace import Trace

    for r in small["metrics"]:
        tr = Trace.load(small["out"] / r["trace"])
        assert len(tr.t) == 1500
        # the compact trace (float32); the metrics come from the float64 trace in memory
        assert tr.q[0, Q2] == pytest.approx(r["scenario"]["q2_0"], rel=1e-7, abs=1e-12)
        assert np.max(np.abs(tr.q[:, Q2])) == pytest.approx(r["peak_q2_rad"], rel=1e-7)


def test_user_reference_from_a_file_drove_its_episode(small) -> None:
    from workbench.sim.trace import Trace

    lean = [r for r in small["metrics"] if r["reference"] == "Lean"]
    assert len(lean) == 2 and lean[0]["reference_spec"].endswith("my_reference.py:Lean")
    tr = Trace.load(small["out"] / lean[0]["trace"])
    # what it asked for, rate-limited by the workbench (1.2 rad/s): 0.3 rad is reached after 0.25 s
    assert np.allclose(tr.ref_raw[-1], [0.3, -0.2])
    assert np.allclose(tr.ref[-1], [0.3, -0.2])
    assert np.max(np.abs(np.diff(tr.ref[:, 0]))) <= 1.2e-3 + 1e-7  # + float32 rounding (compact trace)
    hold = next(r for r in small["metrics"] if r["reference"] == "hold")
    assert np.allclose(Trace.load(small["out"] / hold["trace"]).ref, 0.0)


def test_pdf_has_the_expected_pages(small) -> None:
    pages = pdf_pages(small["out"] / "report.pdf")
    # title, table, bars, 2 overlays (one per q2(0)), 4 figure-set pages, the elbows in phase with the
    # swing, filmstrip note, analysis
    assert len(pages) == 12
    expected = ["Swing-up comparison", "Comparison table", "Headline", "Overlays, q2(0) = 0.1",
                "Overlays, q2(0) = 0", "Platform swing", "Task-1 behaviour", "Manipulator joints",
                "Commanded", "Elbow references in phase", "Filmstrip", "Linearised analysis"]
    for page, want in zip(pages, expected, strict=True):
        assert any(text.startswith(want) for text in page), want
    assert any("declares itself the optimum" in s for s in pages[9])  # hold, sine, Lean: none is the optimum
    assert any("--no-render" in s for s in pages[10])
    from matplotlib.backends.backend_pdf import PdfPages  # noqa: F401  (the PDF came from matplotlib)

    assert (small["out"] / "report.pdf").read_bytes().startswith(b"%PDF")


def test_table_numbers_equal_metrics_json(small) -> None:
    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.report import TABLES

    tokens = pdf_pages(small["out"] / "report.pdf")[1]
    records = small["metrics"]
    pos = 0
    checked = 0
    for k, (_, columns) in enumerate(TABLES):
        for r in records:
            m = EpisodeMetrics.from_dict(r)  # what metrics.json says, read back into the typed metrics
            label = f"{r['scenario']['q2_0']:g}"
            while not (tokens[pos] == r["reference"] and tokens[pos + 1] == label):
                pos += 1  # the next row of this table (rows are drawn in order)
            cells = tokens[pos + 2: pos + 2 + len(columns) + (1 if k == 0 else 0)]
            if k == 0:
                assert cells[0] == r["status"]
                cells = cells[1:]
            for column, cell in zip(columns, cells, strict=True):
                assert close_to_display(cell, column.value(m)), (r["reference"], label, column.header, cell)
                checked += 1
            pos += 2
    assert checked == len(records) * sum(len(c) for _, c in TABLES)


def test_csv_is_the_json_flattened(small) -> None:
    with (small["out"] / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(small["metrics"])
    for row, r in zip(rows, small["metrics"], strict=True):
        assert row["reference"] == r["reference"]
        assert float(row["task1.y_e_max_mm"]) == r["task1"]["y_e_max_mm"]
        assert float(row["thrust.impulse_Ns"]) == r["thrust"]["impulse_Ns"]
        assert row["optimality_gap"] == ""


def test_metrics_json_and_csv_follow_the_schema(small) -> None:
    for r in small["metrics"]:
        assert schema(r) == COMPARED_SCHEMA and list(schema(r)) == list(COMPARED_SCHEMA)
    with (small["out"] / "metrics.csv").open() as fh:
        assert next(csv.reader(fh)) == CSV_COLUMNS


# ------------------------------------------------------------------------------ bad input, atomicity
def test_config_error_one_line_exit_2_nothing_written(tmp_path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[scenario]\nduration_s = -3\n")
    out = tmp_path / "out"
    r = run_cli("compare", "--config", str(cfg), "--out", str(out), "--no-render")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "duration_s" in lines[0] and "-3" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("args, word", [(["--jobs", "0"], "0"), (["--q2-0", "2"], "2"),
                                        (["--limits", "lab"], "lab")])
def test_bad_options_one_line_exit_2(tmp_path, args, word) -> None:
    out = tmp_path / "out"
    r = run_cli("compare", *args, "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0]
    assert not out.exists()


def test_a_failing_run_leaves_the_previous_outputs_and_no_partial_file(tmp_path) -> None:
    from workbench.compare import compare

    out = tmp_path / "out"
    out.mkdir()
    (out / "report.pdf").write_bytes(b"previous report")
    (out / "metrics.json").write_text("[]")

    def broken(result, path) -> None:
        Path(path).write_bytes(b"%PDF-1.4 half")  # a half-written file ...
        raise RuntimeError("the report failed")  # ... and then an error

    with pytest.raises(RuntimeError, match="the report failed"):
        compare(tiny_config(), out, tmp_path / "copy.json", build_report=broken)
    assert (out / "report.pdf").read_bytes() == b"previous report"
    assert (out / "metrics.json").read_text() == "[]"
    assert sorted(p.name for p in out.iterdir()) == [".workbench.lock", "metrics.json", "report.pdf"]
    assert not (tmp_path / "copy.json").exists()


def test_ctrl_c_writes_nothing(tmp_path, monkeypatch) -> None:
    import workbench.report

    def interrupted(result, path) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(workbench.report, "build_report", interrupted)
    out = tmp_path / "fresh"
    rc = main(["compare", "--reference", "hold", "--q2-0", "0.1", "--duration", "0.2", "--no-render",
               "--jobs", "1", "--out", str(out)])
    assert rc == 130  # the CLI's exit code for an interrupt
    assert not out.exists()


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
        err = single_line(capsys.readouterr().err)
        assert exc.value.code == 2 and bad in err and "--episode-timeout" in err
    assert not (tmp_path / "out").exists()


def test_a_reference_that_never_returns_times_out_on_the_command_line(status_refs, tmp_path, monkeypatch,
                                                                       capsys) -> None:
    import workbench.report

    monkeypatch.setattr(workbench.report, "build_report", stub_report)
    rc = main(["compare", "--reference", "hold", "--reference", f"{status_refs}:Sleepy", "--q2-0", "0.1", "--duration",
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
    err = single_line(capsys.readouterr().err)
    assert rc == 2 and option in err and word in err, err
    assert sorted(os.listdir(Path.cwd())) == before  # nothing written where we stand ('' is not '.')
    if case == "json-is-our-output":
        assert is_previous_set(out)
    else:
        assert not out.exists()
