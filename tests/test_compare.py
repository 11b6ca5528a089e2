"""``workbench compare`` end to end on short scenarios, its isolation and its atomic output."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from workbench.cli import main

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


def run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, env=env)


# ------------------------------------------------------------------------------ reading the PDF
def _strings(chunk: bytes) -> str:
    """The text of the ``(...)`` strings of one BT..ET block, PDF escapes undone."""
    out = []
    for m in re.finditer(rb"\(((?:\\.|[^\\)])*)\)", chunk):
        s = re.sub(rb"\\([()\\])", rb"\1", m.group(1))
        out.append(s.decode("latin-1"))
    return "".join(out)


def pdf_pages(path: Path) -> list[list[str]]:
    """Per page (in the page tree's order), the text objects in drawing order."""
    data = path.read_bytes()
    kids = re.search(rb"/Type /Pages\s*/Kids \[([^\]]*)\]", data)
    assert kids, "no page tree"
    pages = []
    for num in re.findall(rb"(\d+) 0 R", kids.group(1)):
        page = re.search(rb"\n" + num + rb" 0 obj\s*<<(.*?)>>\s*endobj", data, re.S)
        assert page and b"/Type /Page" in page.group(1)
        contents = re.search(rb"/Contents (\d+) 0 R", page.group(1)).group(1)
        stream = re.search(rb"\n" + contents + rb" 0 obj\s*<<.*?>>\s*stream\r?\n(.*?)\r?\nendstream", data, re.S)
        raw = stream.group(1)
        try:
            raw = zlib.decompress(raw)
        except zlib.error:
            pass
        pages.append([_strings(b) for b in re.findall(rb"BT(.*?)ET", raw, re.S)])
    return pages


def as_float(cell: str) -> float | None:
    return None if cell == "n/a" else float(cell)


def close_to_display(cell: str, value: float | None) -> bool:
    """``cell`` is ``value`` at the table's three significant digits (or both are missing)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return cell == "n/a"
    shown = as_float(cell)
    return shown is not None and math.isclose(shown, value, rel_tol=6e-3, abs_tol=1e-12)


def get_path(obj: dict, path: str):
    for part in path.split("."):
        obj = obj[part]
    return obj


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
    # nothing but the outputs is left in the folder (no staging, no temporary files)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.csv", "metrics.json", "report.pdf", "traces"]


def test_traces_are_the_episodes(small) -> None:
    from workbench.plant.model import Q2
    from workbench.sim.trace import Trace

    for r in small["metrics"]:
        tr = Trace.load(small["out"] / r["trace"])
        assert len(tr.t) == 1500
        assert tr.q[0, Q2] == pytest.approx(r["scenario"]["q2_0"], abs=1e-9)
        assert np.max(np.abs(tr.q[:, Q2])) == pytest.approx(r["peak_q2_rad"], rel=1e-12)


def test_user_reference_from_a_file_drove_its_episode(small) -> None:
    from workbench.sim.trace import Trace

    lean = [r for r in small["metrics"] if r["reference"] == "Lean"]
    assert len(lean) == 2 and lean[0]["reference_spec"].endswith("my_reference.py:Lean")
    tr = Trace.load(small["out"] / lean[0]["trace"])
    # what it asked for, rate-limited by the workbench (1.2 rad/s): 0.3 rad is reached after 0.25 s
    assert np.allclose(tr.ref_raw[-1], [0.3, -0.2])
    assert np.allclose(tr.ref[-1], [0.3, -0.2])
    assert np.max(np.abs(np.diff(tr.ref[:, 0]))) <= 1.2e-3 + 1e-12
    hold = next(r for r in small["metrics"] if r["reference"] == "hold")
    assert np.allclose(Trace.load(small["out"] / hold["trace"]).ref, 0.0)


def test_pdf_has_the_expected_pages(small) -> None:
    pages = pdf_pages(small["out"] / "report.pdf")
    # title, table, bars, 2 overlays (one per q2(0)), 4 figure-set pages, filmstrip note, analysis
    assert len(pages) == 11
    expected = ["Swing-up comparison", "Comparison table", "Headline", "Overlays, q2(0) = 0.1",
                "Overlays, q2(0) = 0", "Platform swing", "Task-1 behaviour", "Manipulator joints",
                "Commanded", "Filmstrip", "Linearised analysis"]
    for page, want in zip(pages, expected, strict=True):
        assert any(text.startswith(want) for text in page), want
    assert any("--no-render" in s for s in pages[9])
    from matplotlib.backends.backend_pdf import PdfPages  # noqa: F401  (the PDF came from matplotlib)

    assert (small["out"] / "report.pdf").read_bytes().startswith(b"%PDF")


def test_table_numbers_equal_metrics_json(small) -> None:
    from workbench.report import TABLES

    tokens = pdf_pages(small["out"] / "report.pdf")[1]
    records = small["metrics"]
    pos = 0
    checked = 0
    for k, (_, columns) in enumerate(TABLES):
        for r in records:
            label = f"{r['scenario']['q2_0']:g}"
            while not (tokens[pos] == r["reference"] and tokens[pos + 1] == label):
                pos += 1  # the next row of this table (rows are drawn in order)
            cells = tokens[pos + 2: pos + 2 + len(columns) + (1 if k == 0 else 0)]
            if k == 0:
                assert cells[0] == r["status"]
                cells = cells[1:]
            for (header, path), cell in zip(columns, cells, strict=True):
                assert close_to_display(cell, get_path(r, path)), (r["reference"], label, header, cell)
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


# ------------------------------------------------------------------------------ failures stay local
def test_failing_references_are_marked_and_the_others_complete(tmp_path) -> None:
    from workbench.compare import CompareConfig, compare
    from workbench.scenario import Scenario

    bad = tmp_path / "bad.py"
    bad.write_text(BAD_REFERENCES)
    out = tmp_path / "out"
    config = CompareConfig(references=("hold", f"{bad}:Boom", f"{bad}:Crash", "no_such_reference"), q2_0=(0.1,),
                           base=Scenario(duration_s=0.5), jobs=2, render=False, progress=False, analysis=False)
    result = compare(config, out)
    assert not result.ok  # not every episode was ok, but everything was written
    m = {r["reference"]: r for r in json.loads((out / "metrics.json").read_text())}
    assert m["hold"]["status"] == "ok" and m["hold"]["trace"] is not None
    assert m["Boom"]["status"] == "failed" and "boom after 0.2 s" in m["Boom"]["reason"]
    assert m["Crash"]["status"] == "crashed" and "SIGSEGV" in m["Crash"]["reason"]
    assert m["no_such_reference"]["status"] == "failed" and "unknown reference" in m["no_such_reference"]["reason"]
    for name in ("Boom", "Crash", "no_such_reference"):
        assert m[name]["peak_q2_rad"] is None and m[name]["trace"] is None
        assert m[name]["thrust"]["impulse_Ns"] is None
    from workbench.report import page_plan

    pages = pdf_pages(out / "report.pdf")
    assert len(pages) == len(page_plan(result))
    table = pages[1]
    assert any(t.startswith("crashed [") for t in table) and any(t.startswith("failed [") for t in table)
    assert any("SIGSEGV" in t for t in table)


def test_optimality_gap_is_relative_to_trajopt() -> None:
    from workbench.compare import EpisodeOutcome, ReferenceInfo, add_optimality_gaps
    from workbench.scenario import Scenario

    opt = ReferenceInfo("trajopt", "trajopt", is_optimum=True)
    other = ReferenceInfo("energy", "energy")
    a, b = Scenario(q2_0=0.1), Scenario(q2_0=0.0)
    eps = [EpisodeOutcome(opt, a, 0, "t_a", {"status": "ok", "peak_q2_rad": 1.2}),
           EpisodeOutcome(opt, b, 1, "t_b", {"status": "failed", "peak_q2_rad": float("nan")}),
           EpisodeOutcome(other, a, 0, "e_a", {"status": "ok", "peak_q2_rad": 0.9}),
           EpisodeOutcome(other, b, 1, "e_b", {"status": "ok", "peak_q2_rad": 0.5})]
    add_optimality_gaps(eps)
    assert eps[0].metrics["optimality_gap"] == pytest.approx(1.0)
    assert eps[2].metrics["optimality_gap"] == pytest.approx(0.75)
    assert eps[1].metrics["optimality_gap"] is None and eps[3].metrics["optimality_gap"] is None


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


def _tiny(**kw):
    from workbench.compare import CompareConfig
    from workbench.scenario import Scenario

    options = {"render": False} | kw
    return CompareConfig(references=("hold",), q2_0=(0.1,), base=Scenario(duration_s=0.2), jobs=1,
                         progress=False, analysis=False, **options)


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
        compare(_tiny(), out, tmp_path / "copy.json", build_report=broken)
    assert (out / "report.pdf").read_bytes() == b"previous report"
    assert (out / "metrics.json").read_text() == "[]"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "report.pdf"]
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


# ------------------------------------------------------------------------------ frames and the viewer
def test_render_frames_offscreen(tmp_path) -> None:
    from workbench.plant.model import Q2
    from workbench.references import Hold
    from workbench.scenario import Scenario
    from workbench.sim.render import RenderJob, RenderUnavailable, render_job
    from workbench.sim.runner import Episode

    trace = Episode(Scenario(q2_0=0.4, duration_s=0.7)).run(Hold(), "hold")
    trace.save(tmp_path / "t.npz")
    job = RenderJob(trace=str(tmp_path / "t.npz"), times=[0.0, 0.6, 5.0], frames_out=str(tmp_path / "f.npz"),
                    width=160, height=120)
    try:
        backend = render_job(job, timeout_s=120)
    except RenderUnavailable as exc:
        pytest.skip(f"no offscreen GL backend here: {exc}")
    assert backend
    with np.load(tmp_path / "f.npz") as z:
        frames, present, q = z["frames"], z["present"], z["q"]
    assert frames.shape == (3, 120, 160, 3) and frames.dtype == np.uint8
    assert list(present) == [True, True, False]  # the episode ends before t = 5 s
    assert frames[0].std() > 5  # a picture, not a blank
    assert q[0][Q2] == pytest.approx(0.4, abs=1e-9)
    # the platform swung between the two instants, so the pictures differ
    assert abs(q[1][Q2] - q[0][Q2]) > 0.05 and np.abs(frames[0].astype(int) - frames[1]).mean() > 0.5


def test_no_gl_backend_still_gives_a_report_saying_why(tmp_path, monkeypatch) -> None:
    import workbench.sim.render
    from workbench.compare import compare

    monkeypatch.setattr(workbench.sim.render, "candidate_backends", lambda: ["nonexistent"])
    result = compare(_tiny(render=True), tmp_path / "out")
    assert result.render.unavailable and "nonexistent" in result.render.unavailable
    pages = pdf_pages(tmp_path / "out" / "report.pdf")
    film = next(p for p in pages if any(t.startswith("Filmstrip") for t in p))
    assert any("could not be rendered" in t for t in film) and any("nonexistent" in t for t in film)


def test_view_without_a_display_says_so() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = run_cli("view", "--reference", "hold", env=env)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "display" in lines[0]


class FakeViewer:
    """Stands in for ``mujoco.viewer``'s passive handle: counts syncs, closes after the episode."""

    def __init__(self, model, data) -> None:
        self.data, self.syncs, self.open = data, 0, True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.open = False

    def is_running(self) -> bool:
        if self.syncs and self.data.time >= 0.3 - 1e-9:
            self.open = False  # the user closes the window once the episode is over
        return self.open

    def lock(self):
        import contextlib

        return contextlib.nullcontext()

    def sync(self) -> None:
        self.syncs += 1


def test_view_drives_the_closed_loop_in_the_viewer(capsys) -> None:
    import types

    from workbench.cli.view import _watch
    from workbench.references import Sine
    from workbench.scenario import Scenario

    handles = []

    def launch_passive(model, data):
        handles.append(FakeViewer(model, data))
        return handles[0]

    fake = types.SimpleNamespace(launch_passive=launch_passive)
    rc = _watch(fake, Scenario(q2_0=0.1, duration_s=0.3), Sine(), "sine", speed=5.0)
    assert rc == 0 and "sine: ok" in capsys.readouterr().out
    viewer = handles[0]
    assert viewer.data.time == pytest.approx(0.3, abs=1e-9)  # the whole episode ran, in the viewer's data
    assert viewer.syncs >= 2
