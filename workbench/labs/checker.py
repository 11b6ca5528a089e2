"""``workbench lab check``: run a student's notebook headless, collect its answers, check each exercise.

1. The notebook is read from the student's folder and two cells are added to a copy (the
   student's file is not touched): ``QUICK = True/False`` after the cell tagged
   ``parameters`` (the check's mode, whatever the student left there), and at the end a cell
   that writes the variables the checks read (:func:`workbench.labs.answers.dump`).
2. nbclient runs it in a fresh kernel of this Python, in the student's folder, one cell at a
   time with a time limit; a cell that raises does not stop the run (the exercises before
   and after it are still checked), but the first such cell is reported in one line.
3. Each exercise's check (:mod:`workbench.labs.lab1` ...) compares the answers with the
   workbench's own measurement, made in this process: pass, fail (the measured value and the
   bar; a prediction's fail line gives no value) or open (not answered yet).  What replays the
   student's own code (lab 3's reference) runs it as the notebook did: in the student's folder,
   under the same time limit of a cell (:mod:`workbench.labs.replay`).

``--quick`` runs write their outputs beside a full run's (``compare-quick/`` beside
``compare/``: :attr:`~workbench.labs.types.Lab.outputs`), never over them.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.errors import UsageError
from workbench.labs.notebook import PARAMETERS_TAG, cell_label, tags
from workbench.labs.replay import workbench_env
from workbench.labs.types import Context, Exercise, Lab, Open, Outcome, Wrong

ANSWERS_TAG = "workbench-lab-answers"
INJECTED_TAG = "injected-parameters"
KERNEL_NAME = "workbench-lab"
INDEX_KEY = "workbench_lab_cell"  # in the run's copy: a cell's number in the student's notebook


@dataclass
class CellProblem:
    """The first cell that did not run: which (1-based among all cells, its label) and why, on one line."""

    index: int
    label: str
    what: str

    def line(self) -> str:
        return f"cell {self.index} ({self.label}) {self.what}"


@dataclass
class Execution:
    """A run of the notebook: the answers it left, its first problem (``None``: it ran), its wall time."""

    answers: dict[str, Any]
    problem: CellProblem | None
    wall_s: float
    collected: bool = True  # the answers cell ran
    notebook: Any = None  # the run's copy, executed (with its outputs): lab grade's feedback page


@dataclass
class Report:
    """A check of one lab in one folder: the run and one outcome per exercise."""

    lab: Lab
    notebook: Path
    quick: bool
    execution: Execution
    results: list[tuple[Exercise, Outcome]] = field(default_factory=list)
    check_s: float = 0.0

    @property
    def passed(self) -> bool:
        return self.execution.problem is None and all(o.status == "pass" for _, o in self.results)

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 1

    def lines(self) -> list[str]:
        ex = self.execution
        mode = "quick mode" if self.quick else "full mode"
        out = [f"lab {self.lab.number}, {self.lab.title}: {self.notebook} ran in {ex.wall_s:.1f} s ({mode}); "
               f"checks {self.check_s:.1f} s"]
        if ex.problem is not None:
            out.append(f"  the notebook does not run: {ex.problem.line()}")
        for exercise, o in self.results:
            out.append(f"  {o.status.upper():4}  {exercise.id}  {exercise.title}: {o.text}")
        n = sum(o.status == "pass" for _, o in self.results)
        out.append(f"{n} of {len(self.results)} exercises pass" + ("" if not ex.problem else
                                                                 "; fix the cell above and check again"))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"lab": self.lab.number, "notebook": str(self.notebook), "quick": self.quick,
                "wall_s": self.execution.wall_s, "passed": self.passed,
                "problem": None if self.execution.problem is None else self.execution.problem.line(),
                "exercises": [{"id": e.id, "title": e.title, "status": o.status, "text": o.text}
                              for e, o in self.results]}


# --------------------------------------------------------------------------- the run
def prepare(nb: Any, lab: Lab, quick: bool, answers_path: Path) -> Any:
    """A copy of ``nb`` with the check's ``QUICK`` after the parameters cell and the answers cell at the end."""
    import copy

    import nbformat

    nb = copy.deepcopy(nb)
    for i, c in enumerate(nb.cells, 1):  # the student's numbering, which the added cells must not shift
        c.metadata[INDEX_KEY] = i
    where = next((i for i, c in enumerate(nb.cells) if c.cell_type == "code" and PARAMETERS_TAG in tags(c)), None)
    if where is None:
        raise UsageError(f"the notebook has no cell tagged {PARAMETERS_TAG!r} (the one with QUICK = False): "
                         f"restore it from a fresh `workbench lab start {lab.number} OTHER_FOLDER`")
    nb.cells.insert(where + 1, nbformat.v4.new_code_cell(f"QUICK = {bool(quick)!r}",
                                                         metadata={"tags": [INJECTED_TAG]}))
    names = lab.answer_names()
    nb.cells.append(nbformat.v4.new_code_cell(
        "from workbench.labs.answers import dump as _workbench_lab_dump\n"
        f"_workbench_lab_dump(globals(), {names!r}, {str(answers_path)!r})", metadata={"tags": [ANSWERS_TAG]}))
    for c in nb.cells:  # stale outputs of the student's own runs are not this run's
        if c.cell_type == "code":
            c.outputs, c.execution_count = [], None
    return nb


def _kernel_manager(tmp: Path) -> Any:
    """A kernel of this very Python (whatever ``python`` is on the PATH), from a spec made for the check."""
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import AsyncKernelManager

    spec = tmp / "kernels" / KERNEL_NAME
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "workbench lab check", "language": "python"}))
    return AsyncKernelManager(kernel_name=KERNEL_NAME,
                              kernel_spec_manager=KernelSpecManager(kernel_dirs=[str(spec.parent)]))


def _first_error(nb: Any) -> CellProblem | None:
    for c in nb.cells:
        if c.cell_type != "code":
            continue
        i = c.metadata.get(INDEX_KEY, len(nb.cells))
        for o in c.get("outputs", []):
            if o.get("output_type") == "error":
                label = "the checker's answers cell" if ANSWERS_TAG in tags(c) else cell_label(c)
                msg = " ".join(str(o.get("evalue", "")).split())
                what = f"raised {o.get('ename', 'an error')}" + (f": {msg}" if msg else "")
                line = _error_line(o, c)
                return CellProblem(i, label, what + (f" ({line})" if line else ""))
    return None


def _error_line(output: Any, cell: Any) -> str:
    """``line N: source`` of the cell where its traceback points, if it does."""
    import re

    text = re.sub(r"\x1b\[[0-9;]*m", "", "\n".join(output.get("traceback", [])))
    hits = re.findall(r"(?:Cell In\[\d+\], line |^\s*-*>\s*)(\d+)", text, flags=re.MULTILINE)
    if not hits:
        return ""
    n = int(hits[0])
    lines = str(cell.get("source", "")).splitlines()
    if 1 <= n <= len(lines):
        src = lines[n - 1].strip()
        return f"line {n}: {src if len(src) <= 70 else src[:67] + '...'}"
    return f"line {n}"


def cell_limit(lab: Lab, timeout_s: float | None = None) -> float:
    """The time limit of one cell [s]: ``timeout_s`` (``--timeout``), else the lab's; the checks' replays get it too."""
    return float(timeout_s if timeout_s is not None else lab.timeout_s)


def execute(path: Path, lab: Lab, quick: bool, timeout_s: float | None = None) -> Execution:
    """Run the notebook at ``path`` (its folder the working folder) and collect its answers."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellTimeoutError, DeadKernelError

    try:
        nb = nbformat.read(str(path), as_version=4)
    except Exception as exc:  # not JSON, not a notebook: say so in one line
        raise UsageError(f"{path} is not a readable notebook: {' '.join(str(exc).split())[:200]}") from None
    limit = cell_limit(lab, timeout_s)
    with tempfile.TemporaryDirectory(prefix="workbench-lab-") as tmp_s:
        tmp = Path(tmp_s)
        answers_path = tmp / "answers.json"
        run = prepare(nb, lab, quick, answers_path)
        current = {"index": -1}  # the cell running (-1: none yet)

        def on_start(cell: Any, cell_index: int) -> None:
            current["index"] = cell_index

        # a cell past its limit ends the run: interrupting it (SIGINT) is not reliable (a kernel started
        # from a background job ignores SIGINT), and the cells after it would queue behind it
        client = NotebookClient(run, km=_kernel_manager(tmp), timeout=int(limit), allow_errors=True,
                                interrupt_on_timeout=False, record_timing=False,
                                resources={"metadata": {"path": str(path.parent.resolve())}}, on_cell_start=on_start)
        problem: CellProblem | None = None
        t0 = time.perf_counter()
        # the kernel imports this very workbench (not another checkout an editable install may point at)
        env = workbench_env()
        with (tmp / "kernel.log").open("w") as log:
            try:
                # cleanup_kc: the kernel is shut down at the end (with a kernel manager passed in it is not by default)
                client.execute(stderr=log, stdout=log, env=env, cleanup_kc=True)
            except DeadKernelError:
                cell = run.cells[current["index"]]
                problem = CellProblem(cell.metadata.get(INDEX_KEY, 0), cell_label(cell), "killed the kernel (it "
                                      "died: out of memory, or a crash in compiled code)")
            except CellTimeoutError:
                cell = run.cells[current["index"]]
                problem = CellProblem(cell.metadata.get(INDEX_KEY, 0), cell_label(cell),
                                      f"ran past the {limit:g} s limit of a cell (--timeout); the run stopped there")
            except Exception as exc:  # no kernel at all (it would not start, or not answer): nothing ran
                if current["index"] >= 0:
                    raise
                raise UsageError(f"cannot start a Python kernel for the notebook ({type(exc).__name__}: "
                                 f"{' '.join(str(exc).split())[:200]}); is ipykernel installed? "
                                 "pip install -e '.[labs]'") from None
        wall = time.perf_counter() - t0
        problem = problem or _first_error(run)
        collected = answers_path.is_file()
        answers = json.loads(answers_path.read_text()) if collected else {}
    return Execution(answers, problem, wall, collected, run)


# --------------------------------------------------------------------------- the checks
def judge(exercise: Exercise, ctx: Context) -> Outcome:
    """One exercise's outcome; an answer not given is ``open``, an unusable one ``fail`` with why."""
    try:
        return exercise.check(ctx)
    except Open as exc:
        return Outcome("open", f"{exc} (the cell marked EXERCISE {exercise.id})")
    except Wrong as exc:
        return Outcome("fail", str(exc))
    except Exception as exc:  # the check itself could not compute its measurement with these answers
        msg = " ".join(str(exc).split())
        return Outcome("fail", f"the check could not run with these answers: {type(exc).__name__}: {msg}")


def notebook_path(lab: Lab, folder: str | Path) -> Path:
    """The lab's notebook in ``folder``; a one-line :class:`UsageError` where it is not there."""
    d = Path(folder)
    if not d.is_dir():
        raise UsageError(f"{str(d)!r} is not a folder (start the lab with `workbench lab start {lab.number} {d}`)")
    nb = d / lab.notebook_name
    if not nb.is_file():
        raise UsageError(f"{nb} does not exist (start the lab with `workbench lab start {lab.number} {d}`)")
    return nb


def check(lab: Lab, folder: str | Path, quick: bool = False, timeout_s: float | None = None) -> Report:
    """Run ``folder``'s notebook of ``lab`` and check every exercise (see the module docstring)."""
    nb = notebook_path(lab, folder)
    execution = execute(nb, lab, quick, timeout_s)
    report = Report(lab, nb, quick, execution)
    t0 = time.perf_counter()
    ctx = Context(execution.answers, nb.parent.resolve(), quick, timeout_s=cell_limit(lab, timeout_s))
    for exercise in lab.exercises:
        if not execution.collected:
            report.results.append((exercise, Outcome("open", "not checked: the notebook's answers could not be "
                                                             "collected (see the cell above)")))
            continue
        report.results.append((exercise, judge(exercise, ctx)))
    report.check_s = time.perf_counter() - t0
    return report
