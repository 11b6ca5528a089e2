"""The teaching labs: their sources, ``lab start`` (never overwrites), ``lab check`` on starters and solutions.

Every starter runs in quick mode with its exercises left open (the check reports them open or
failing, never passing, and the notebook runs through); every solution passes the check in quick
mode; full runs are marked slow.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from workbench.cli.main import main
from workbench.errors import UsageError
from workbench.labs import LABS, LABS_DIR
from workbench.labs.answers import plain
from workbench.labs.checker import check
from workbench.labs.notebook import EXERCISE_TAG, PARAMETERS_TAG, read_source, start

LAB_NUMBERS = sorted(LABS)


# --------------------------------------------------------------------------- the sources
def _cells(path):
    return read_source(path).cells


def _exercise(cell) -> str | None:
    return cell.metadata.get("exercise") if EXERCISE_TAG in cell.metadata.get("tags", []) else None


@pytest.mark.parametrize("number", LAB_NUMBERS)
def test_starter_and_solution_differ_only_in_the_exercise_cells(number: int) -> None:
    lab = LABS[number]
    starter, solution = _cells(lab.starter), _cells(lab.solution)
    assert len(starter) == len(solution)
    for a, b in zip(starter, solution, strict=True):
        assert (a.cell_type, _exercise(a)) == (b.cell_type, _exercise(b))
        assert a.metadata == b.metadata
        if _exercise(a) is None:
            assert a.source == b.source, f"lab {number}: a shared cell differs:\n{a.source[:200]}"
    params = [c for c in starter if PARAMETERS_TAG in c.metadata.get("tags", [])]
    assert len(params) == 1 and params[0].source.startswith("QUICK = False")
    ids = {_exercise(c) for c in starter} - {None}
    assert {ex.id for ex in lab.exercises} <= ids, "every checked exercise has its cell"
    for name in lab.answer_names():  # every variable the checks read is named in the notebook
        assert any(name in c.source for c in starter if c.cell_type == "code"), name


def test_no_notebook_is_kept_in_the_labs_folder() -> None:
    assert not list(LABS_DIR.rglob("*.ipynb")), "the .py is the source; lab start generates the .ipynb"


def test_plain_answers() -> None:
    out = plain({"a": np.float64(1.5), "b": np.arange(3), "c": math.nan, (1, 2): object, "d": (1, "x")})
    assert out["a"] == 1.5 and out["b"] == [0, 1, 2] and out["c"] is None and out["d"] == [1, "x"]
    assert "__unserialisable__" in out["(1, 2)"]
    json.dumps(out)


# --------------------------------------------------------------------------- lab start
def test_list_prints_one_line_per_lab(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lab", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [int(line.split()[0]) for line in lines] == LAB_NUMBERS


def test_start_refuses_to_overwrite(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "student"
    assert main(["lab", "start", "3", str(d)]) == 0
    nb = d / LABS[3].notebook_name
    assert nb.is_file() and (d / "my_reference.py").is_file()
    json.loads(nb.read_text())  # a notebook, generated from the starter
    nb.write_text(nb.read_text().replace("Lab 3", "Lab 3 (my edits)"))
    before = nb.read_text()
    capsys.readouterr()
    assert main(["lab", "start", "3", str(d)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "already exists" in err and "never overwrites" in err
    assert nb.read_text() == before
    other = tmp_path / "other"  # one of the starter files there is enough to refuse, and nothing is written
    other.mkdir()
    (other / "my_reference.py").write_text("# mine\n")
    with pytest.raises(UsageError, match="my_reference.py already exists"):
        start(LABS[3], other)
    assert sorted(p.name for p in other.iterdir()) == ["my_reference.py"]
    assert main(["lab", "start", "9", str(tmp_path / "x")]) == 2
    assert "the labs are 1, 2, 3, 4" in capsys.readouterr().err


def test_check_without_a_notebook_is_one_line(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lab", "check", "1", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "does not exist" in err and "lab start 1" in err


# --------------------------------------------------------------------------- lab check
@pytest.mark.parametrize("number", LAB_NUMBERS)
def test_starter_runs_in_quick_mode_with_its_exercises_open(number: int, tmp_path) -> None:
    lab = LABS[number]
    start(lab, tmp_path)
    report = check(lab, tmp_path, quick=True)
    assert report.execution.problem is None, report.lines()
    assert report.execution.collected
    assert [o.status for _, o in report.results] and all(o.status in ("open", "fail") for _, o in report.results)
    assert report.exit_code == 1
    assert report.execution.wall_s < 45.0


@pytest.mark.parametrize("number", [1, 2, 4])
def test_solution_passes_the_check_in_quick_mode(number: int, tmp_path) -> None:
    lab = LABS[number]
    start(lab, tmp_path, solution=True)
    report = check(lab, tmp_path, quick=True)
    assert report.passed, "\n".join(report.lines())
    assert report.exit_code == 0 and report.execution.wall_s < 45.0


def test_lab3_starter_with_the_solution_reference_passes(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """The walk-through: start lab 3, copy the solution's reference in, check (the solution notebook
    differs from the starter only in its written answers)."""
    lab = LABS[3]
    assert main(["lab", "start", "3", str(tmp_path)]) == 0
    shutil.copy(lab.solution_files / "my_reference.py", tmp_path / "my_reference.py")
    capsys.readouterr()
    assert main(["lab", "check", "3", str(tmp_path), "--quick", "--json", str(tmp_path / "check.json")]) == 0
    out = capsys.readouterr().out
    assert "PASS  3.1" in out and "of the optimum" in out and "the bar is 50 %" in out
    assert json.loads((tmp_path / "check.json").read_text())["passed"] is True


def test_a_cell_that_raises_is_named_in_one_line(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    lab = LABS[2]
    start(lab, tmp_path, solution=True)
    nb_path = tmp_path / lab.notebook_name
    nb = json.loads(nb_path.read_text())
    cell = next(c for c in nb["cells"] if c["metadata"].get("exercise") == "2.2" and c["cell_type"] == "code")
    cell["source"] = "ratio_compensation = 1 / 0\n"
    nb_path.write_text(json.dumps(nb))
    assert main(["lab", "check", "2", str(tmp_path), "--quick"]) == 1
    out = capsys.readouterr().out.splitlines()
    problem = [line for line in out if "does not run" in line]
    assert len(problem) == 1 and "(exercise 2.2)" in problem[0] and "ZeroDivisionError" in problem[0]
    assert "line 1: ratio_compensation = 1 / 0" in problem[0]
    status = {line.split()[1]: line.split()[0] for line in out if line.startswith("  ") and "does not run" not in line}
    assert status == {"2.1": "PASS", "2.2": "OPEN", "2.3": "PASS"}  # the others are still checked


@pytest.mark.slow
@pytest.mark.parametrize("number", LAB_NUMBERS)
def test_solution_passes_the_full_check(number: int, tmp_path) -> None:
    lab = LABS[number]
    start(lab, tmp_path, solution=True)
    report = check(lab, tmp_path)
    assert report.passed, "\n".join(report.lines())
    assert report.execution.wall_s < 180.0  # a student's full run: at most 3 minutes


# --------------------------------------------------------------------------- the tools the labs use
def test_lab2_sweep_is_that_of_validate() -> None:
    from workbench.analysis.validation import decoupling
    from workbench.labs.lab2 import ratio, sweep_errors

    sw = {"duration_s": 1.5, "frequency_hz": 2.0, "amplitude": 0.3}
    mine = ratio(sweep_errors(False, "tau_u", **sw), sweep_errors(True, "tau_u", **sw))
    assert mine == pytest.approx(decoupling(**sw)["ratio"], rel=1e-12)


def test_perturbed_model_and_nominal_controller(tmp_path) -> None:
    import mujoco

    from workbench.control.factory import make_controller
    from workbench.control.types import TaskReference
    from workbench.labs.tools import NominalModelController, mismatch_episode, perturbed_model
    from workbench.plant.model import Plant
    from workbench.references.builtins import Hold
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    nominal = Plant.load()
    heavy = Plant.load(perturbed_model(tmp_path / "x2.xml", platform_mass_scale=2.0))
    loaded = Plant.load(perturbed_model(tmp_path / "p.xml", payload_kg=0.5))
    assert heavy.total_mass() == pytest.approx(nominal.total_mass() + 4.0)
    assert loaded.total_mass() == pytest.approx(nominal.total_mass() + 0.5)
    # on the perturbed plant's state the wrapper computes with the nominal model, the plain controller the true one
    q = heavy.home_q.copy()
    q[1] = 0.2
    d = heavy.set_state(q, np.zeros(heavy.model.nv), mujoco.MjData(heavy.model))
    ref = TaskReference.elbows(0.0, 0.0)
    g_wrapped = NominalModelController(make_controller(nominal)).compute(d, ref).g
    assert np.allclose(g_wrapped, nominal.gravity(q), atol=1e-9)
    assert not np.allclose(g_wrapped, make_controller(heavy).compute(d, ref).g, atol=1e-3)
    # on the nominal plant it is the plain episode, bit for bit
    sc = Scenario(duration_s=1.0)
    same = mismatch_episode(nominal.path, sc).run(Hold(0.3, 0.3))
    assert np.array_equal(same.q, Episode(sc).run(Hold(0.3, 0.3)).q)


def _tiny_notebook(folder, lab, cell: str) -> None:
    """A notebook of ``lab`` in ``folder``: the parameters cell, then ``cell``, then one answer."""
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("QUICK = False", metadata={"tags": ["parameters"]}),
                nbformat.v4.new_code_cell(cell, metadata={"tags": ["exercise"], "exercise": "2.1"}),
                nbformat.v4.new_code_cell("ratio_projection = 1.0")]
    nbformat.write(nb, str(folder / lab.notebook_name))


@pytest.mark.parametrize(("cell", "says"), [("import os\nos._exit(3)", "killed the kernel"),
                                            ("import time\ntime.sleep(60)", "ran past the 2 s limit")])
def test_a_dead_kernel_or_a_cell_past_its_limit_is_reported_not_waited_for(tmp_path, cell: str, says: str) -> None:
    import time

    lab = LABS[2]
    _tiny_notebook(tmp_path, lab, cell)
    t0 = time.perf_counter()
    report = check(lab, tmp_path, quick=True, timeout_s=2)
    assert time.perf_counter() - t0 < 30.0
    assert report.execution.problem is not None and says in report.execution.problem.line()
    assert "cell 2 (exercise 2.1)" in report.execution.problem.line()
    assert report.exit_code == 1 and all(o.status == "open" for _, o in report.results)


def test_the_kernel_runs_this_workbench_in_the_students_folder(tmp_path) -> None:
    """Not another checkout an editable install may point at: the one the checker imports."""
    import os

    import workbench
    from workbench.paths import PROJECT_ROOT

    lab = LABS[2]
    _tiny_notebook(tmp_path, lab, "import os, workbench\nratio_projection = [workbench.__file__, os.getcwd()]")
    nb = json.loads((tmp_path / lab.notebook_name).read_text())
    nb["cells"] = nb["cells"][:2]  # the answer is the cell's
    (tmp_path / lab.notebook_name).write_text(json.dumps(nb))
    report = check(lab, tmp_path, quick=True)
    where, cwd = report.execution.answers["ratio_projection"]
    assert where == workbench.__file__ and where.startswith(str(PROJECT_ROOT))
    assert os.path.samefile(cwd, tmp_path)
