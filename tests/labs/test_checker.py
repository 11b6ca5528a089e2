"""The lab checker (:mod:`workbench.labs.checker`): starters and solutions in quick and full mode, failing cells,
dead kernels and time limits, and where the kernel runs."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from tests.labs.solutions import needs_solutions
from tests.support.labs import LAB_NUMBERS
from workbench.cli.main import main
from workbench.labs import LABS
from workbench.labs.checker import check
from workbench.labs.notebook import start


def _our_kernels() -> list[int]:
    """The pids of the notebook kernels this process started and that still run."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmd = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == os.getpid() and b"ipykernel_launcher" in cmd:
            out.append(int(stat.parent.name))
    return out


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
    if Path("/proc/self/stat").exists():
        assert not _our_kernels()  # the check shut its kernel down: a course's machine does not collect them


def _full_run_outputs(lab, folder: Path) -> dict[Path, bytes]:
    """Stand-ins for what a full run of ``lab`` left in ``folder`` (each of ``lab.outputs``): ``{file: content}``."""
    planted = {}
    for name in lab.outputs:
        path = folder / name
        target = path if path.suffix else path / "full-run.txt"  # a file (validate.json) or a folder (compare/)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(b"a full run's output, not to be overwritten by a quick one\n")
        planted[target] = target.read_bytes()
    return planted


def _assert_quick_beside_full(lab, folder: Path, planted: dict[Path, bytes]) -> None:
    """The full run's outputs are as they were; the quick run wrote its own, beside them."""
    for target, content in planted.items():
        assert target.read_bytes() == content, f"a quick check overwrote {target}"
        if target.parent != folder:  # a full run's folder (compare/): the quick run added nothing to it
            assert [p.name for p in target.parent.iterdir()] == [target.name]
    for name in lab.outputs:
        assert (folder / lab.output(name, quick=True)).exists(), f"the quick run wrote no {lab.output(name, True)}"


@needs_solutions
@pytest.mark.parametrize("number", [1, 2, 4])
def test_solution_passes_the_check_in_quick_mode(number: int, tmp_path) -> None:
    lab = LABS[number]
    start(lab, tmp_path, solution=True)
    planted = _full_run_outputs(lab, tmp_path)
    report = check(lab, tmp_path, quick=True)
    assert report.passed, "\n".join(report.lines())
    assert report.exit_code == 0 and report.execution.wall_s < 45.0
    _assert_quick_beside_full(lab, tmp_path, planted)


@needs_solutions
def test_lab3_starter_with_the_solution_reference_passes(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """The walk-through: start lab 3, copy the solution's reference in, check (the solution notebook
    differs from the starter only in its written answers); a full run's compare/ is left as it was."""
    lab = LABS[3]
    assert main(["lab", "start", "3", str(tmp_path)]) == 0
    shutil.copy(lab.solution_files / "my_reference.py", tmp_path / "my_reference.py")
    planted = _full_run_outputs(lab, tmp_path)
    capsys.readouterr()
    assert main(["lab", "check", "3", str(tmp_path), "--quick", "--json", str(tmp_path / "check.json")]) == 0
    out = capsys.readouterr().out
    assert "PASS  3.1" in out and "of the optimum" in out and "the bar is 50 %" in out
    assert json.loads((tmp_path / "check.json").read_text())["passed"] is True
    _assert_quick_beside_full(lab, tmp_path, planted)
    assert (tmp_path / "compare-quick" / "metrics.json").is_file()


@needs_solutions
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
@needs_solutions
@pytest.mark.parametrize("number", LAB_NUMBERS)
def test_solution_passes_the_full_check(number: int, tmp_path) -> None:
    lab = LABS[number]
    start(lab, tmp_path, solution=True)
    report = check(lab, tmp_path)
    assert report.passed, "\n".join(report.lines())
    assert report.execution.wall_s < 180.0  # a student's full run: at most 3 minutes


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
