"""``workbench compare`` end to end on short scenarios, its isolation and its atomic output."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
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
    from pypdf import PdfReader

    pages = []
    for page in PdfReader(path).pages:
        raw = page.get_contents().get_data()  # the content stream, decoded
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


# ------------------------------------------------------------------------------ the metrics' schema
#: one episode's metrics as ``workbench simulate`` writes them: keys and nesting (the spec of metrics.json)
CORE_SCHEMA = {
    "reference": None, "scenario": {"q2_0": None, "duration_s": None, "mode": None, "limits": None, "ref_min": None,
                                    "ref_max": None, "rate_limit": None, "accel_limit": None, "seed": None,
                                    "platform_force_N": None, "platform_torque_Nm": None},
    "status": None, "reason": None, "peak_q2_rad": None, "q2_at_end_rad": None, "energy_gain_J": None,
    "task1": {"y_e_max_mm": None, "y_e_rms_mm": None, "orientation_max_mrad": None, "orientation_rms_mrad": None,
              "yaw_max_mrad": None, "yaw_rms_mrad": None},
    "thrust": {"Fx_rms_N": None, "Fx_peak_N": None, "Fy_rms_N": None, "Fy_peak_N": None, "tau_z_rms_Nm": None,
               "tau_z_peak_Nm": None, "impulse_Ns": None},
    "limits": {"torque_peak_ratio": None, "speed_peak_ratio": None, "saturated_fraction": None,
               "wrench_saturated_fraction": None, "any_saturated_fraction": None},
    "wall_s": None, "real_time_factor": None, "controller": None,
}
#: ... and as a comparison writes them (metrics.json of ``workbench compare``)
COMPARED_SCHEMA = CORE_SCHEMA | {"time_to_reach": {"amplitude_rad": None, "t_s": None}, "optimality_gap": None,
                                 "reference_spec": None, "trace": None}
#: the header of metrics.csv, in order
CSV_COLUMNS = [
    "reference", "scenario.q2_0", "scenario.duration_s", "scenario.mode", "scenario.limits", "scenario.ref_min",
    "scenario.ref_max", "scenario.rate_limit", "scenario.accel_limit", "scenario.seed", "scenario.platform_force_N",
    "scenario.platform_torque_Nm", "status", "reason",
    "peak_q2_rad", "q2_at_end_rad", "energy_gain_J", "task1.y_e_max_mm", "task1.y_e_rms_mm",
    "task1.orientation_max_mrad", "task1.orientation_rms_mrad", "task1.yaw_max_mrad", "task1.yaw_rms_mrad",
    "thrust.Fx_rms_N", "thrust.Fx_peak_N", "thrust.Fy_rms_N", "thrust.Fy_peak_N", "thrust.tau_z_rms_Nm",
    "thrust.tau_z_peak_Nm", "thrust.impulse_Ns", "limits.torque_peak_ratio", "limits.speed_peak_ratio",
    "limits.saturated_fraction", "limits.wrench_saturated_fraction", "limits.any_saturated_fraction", "wall_s",
    "real_time_factor", "controller", "time_to_reach.amplitude_rad", "time_to_reach.t_s",
    "optimality_gap", "reference_spec", "trace",
]


def schema(obj: dict) -> dict:
    """The keys of ``obj`` and of its nested objects, in order (values dropped)."""
    return {k: schema(v) if isinstance(v, dict) else None for k, v in obj.items()}


def test_metrics_json_and_csv_follow_the_schema(small) -> None:
    for r in small["metrics"]:
        assert schema(r) == COMPARED_SCHEMA and list(schema(r)) == list(COMPARED_SCHEMA)
    with (small["out"] / "metrics.csv").open() as fh:
        assert next(csv.reader(fh)) == CSV_COLUMNS


def test_typed_metrics_round_trip_and_flatten() -> None:
    from workbench.analysis.metrics import EpisodeMetrics, episode_metrics
    from workbench.paper import PAPER_AMPLITUDE
    from workbench.references import Sine
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    sc = Scenario(q2_0=0.1, duration_s=0.3)
    episode = Episode(sc)
    m = episode_metrics(episode.run(Sine(), "sine"), sc, "sine", episode.plant.dt)
    assert schema(m.to_dict()) == CORE_SCHEMA  # what `workbench simulate` writes: no comparison keys
    assert m.task1.y_e_max_mm == m.to_dict()["task1"]["y_e_max_mm"] == m.flat()["task1.y_e_max_mm"]
    c = m.with_comparison(time_to_reach=EpisodeMetrics.failed("x", sc, "ok", "", PAPER_AMPLITUDE).time_to_reach,
                          reference_spec="sine")
    assert schema(c.to_dict()) == COMPARED_SCHEMA and list(c.flat()) == CSV_COLUMNS
    assert EpisodeMetrics.from_dict(c.to_dict()) == c
    with pytest.raises(ValueError, match="unknown keys"):
        EpisodeMetrics.from_dict(c.to_dict() | {"peak_q2": 1.0})


def test_a_failed_episode_has_every_key_and_no_number() -> None:
    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.scenario import Scenario

    m = EpisodeMetrics.failed("boom", Scenario(q2_0=0.1), "crashed", "killed by signal SIGSEGV", 0.32)
    assert schema(m.to_dict()) == COMPARED_SCHEMA
    numbers = [v for k, v in m.flat().items() if isinstance(v, float) and not k.startswith("scenario.")
               and k not in ("wall_s", "time_to_reach.amplitude_rad")]
    assert len(numbers) == 23 and all(math.isnan(v) for v in numbers)
    assert (m.status, m.reason, m.time_to_reach.amplitude_rad) == ("crashed", "killed by signal SIGSEGV", 0.32)


# ------------------------------------------------------------------------------ roles, settings, layering
ROLE_REFERENCES = '''
from pathlib import Path


class Planner:
    """Declares itself the optimum; its name says nothing of the kind."""

    is_optimum = True

    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class Learner:
    """Declares a training curve (a classmethod returning the CSV beside this file)."""

    @classmethod
    def training_curve(cls):
        return Path(__file__).with_name("curve.csv")

    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        return 0.0, 0.0
'''


def test_references_declare_their_roles(tmp_path) -> None:
    from workbench.compare import resolve_references

    f = tmp_path / "roles.py"
    f.write_text(ROLE_REFERENCES)
    (tmp_path / "curve.csv").write_text("timesteps,episodes,wall_s,mean_episode_reward\n10,1,0.5,-3\n20,2,1.0,-1\n")
    (tmp_path / "metadata.json").write_text('{"algorithm": "mine", "steps": 20}')
    planner, learner, hold = resolve_references([f"{f}:Planner", f"{f}:Learner", "hold"])
    assert planner.is_optimum and not learner.is_optimum and not hold.is_optimum
    assert planner.training_curve is None and hold.training_curve is None
    curve = learner.training_curve
    assert curve is not None and curve.error is None and not curve.missing
    assert list(curve.columns["mean_episode_reward"]) == [-3.0, -1.0]
    assert curve.metadata == {"algorithm": "mine", "steps": 20}


def test_the_shipped_baselines_declare_their_roles() -> None:
    from workbench.compare import resolve_references

    sac, trajopt, energy = resolve_references(["sac", "trajopt", "energy"])
    assert trajopt.is_optimum and not sac.is_optimum and not energy.is_optimum
    assert sac.training_curve is not None and sac.training_curve.source == "models/sac/reward_curve.csv"
    assert len(sac.training_curve.columns["timesteps"]) > 10
    assert trajopt.training_curve is None and energy.training_curve is None


def test_settings_name_the_model_file_actually_loaded(tmp_path, monkeypatch) -> None:
    import shutil

    from workbench.compare.settings import capture_settings
    from workbench.paths import MODELS_DIR
    from workbench.scenario import Scenario

    assert capture_settings(Scenario()).model_path == "models/sam.xml"
    copy = tmp_path / "my_plant.xml"
    shutil.copy(MODELS_DIR / "sam.xml", copy)
    monkeypatch.setenv("WORKBENCH_MODEL", str(copy))
    s = capture_settings(Scenario(platform_force_N=15.0))
    assert s.model_path == str(copy) and s.error is None
    assert s.platform_force_N == 15.0 and s.gains is not None and s.cond_limit and len(s.torque_limit) == 7


def test_the_report_imports_no_physics() -> None:
    """The report draws what the comparison captured: importing it loads no plant, controller or MuJoCo."""
    code = ("import sys, workbench.report; "
            "print(sorted(m for m in sys.modules if m == 'mujoco' or m.startswith(('workbench.plant', "
            "'workbench.control', 'workbench.sim', 'workbench.compare'))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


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
