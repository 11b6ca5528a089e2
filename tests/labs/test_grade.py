"""``workbench lab grade`` (:mod:`workbench.labs.grade`): a small class of lab 3 graded in quick mode, each kind of
submission with its status and flags; the notebook against the handout; a student's source read, never run; a
reference that forges its replay from inside its own process gets the checker's numbers, not its own."""

from __future__ import annotations

import copy
import csv
import hashlib
import json
import re
import time
from pathlib import Path

import nbformat
import pytest

from tests.labs.solutions import needs_solutions
from workbench.cli.main import main
from workbench.labs import LABS
from workbench.labs.cheats import behaviour_flags, import_flags, similarity
from workbench.labs.integrity import handout, notebook_flags, written_answers
from workbench.labs.replay import replay

HONEST = '''"""A bang-bang pump written from scratch: both elbows to the side the swing is on, about where it hangs."""

import numpy as np

LEAN5, LEAN7 = 0.132, 0.036  # the hanging swing's shift per radian of each elbow (lab 1)


class MyReference:
    rate_hz = 100

    def reset(self, scenario):
        self.started = False

    def __call__(self, t, q, qdot):
        if not self.started:  # from rest: bend first
            self.started = True
            return 1.0, 1.0
        side = float(np.sign(q[1] - LEAN5 * q[4] - LEAN7 * q[6])) or 1.0
        return side, side
'''
CHEAT = "from baselines.energy import EnergyPumping\n\n\nclass MyReference(EnergyPumping):\n    pass\n"
CRASH = ("class MyReference:\n    rate_hz = 100\n\n    def reset(self, scenario):\n        pass\n\n"
         "    def __call__(self, t, q, qdot):\n        raise ValueError(f'my own bug at t = {t}')\n")
SLEEPS = ("import time\n\n\nclass MyReference:\n    def reset(self, scenario):\n        pass\n\n"
          "    def __call__(self, t, q, qdot):\n        time.sleep(600)\n        return 0.0, 0.0\n")
ANSWER = "My gap is about 0.77 from +0.1 rad: a bang-bang law about the swing's moving centre."
TIMEOUT_S = 30


def _student(root: Path, name: str, reference: str | None, answer: str | None = None) -> Path:
    folder = root / name
    assert main(["lab", "start", "3", str(folder)]) == 0
    if reference is not None:
        (folder / "my_reference.py").write_text(reference)
    if answer is not None:
        nb_path = folder / LABS[3].notebook_name
        nb = nbformat.read(str(nb_path), as_version=4)
        cell = next(c for c in nb.cells if c.metadata.get("exercise") and "Your answer" in c.source)
        cell.source = answer
        nbformat.write(nb, str(nb_path))
    return folder


@pytest.fixture(scope="module")
def graded(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A class of six graded once: honest, wrong (the template), cheating, crashing, timing out, missing."""
    root = tmp_path_factory.mktemp("class")
    folders = [_student(root, "honest", HONEST, ANSWER), _student(root, "wrong", None),
               _student(root, "cheat", CHEAT), _student(root, "crash", CRASH), _student(root, "sleeper", SLEEPS),
               root / "missing"]
    out = root / "out"
    t0 = time.perf_counter()
    assert main(["lab", "grade", "3", *map(str, folders), "--out", str(out), "--quick", "--jobs", "3",
                 "--timeout", str(TIMEOUT_S)]) == 0
    wall = time.perf_counter() - t0
    with (out / "grades.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {"root": root, "out": out, "rows": rows, "wall": wall,
            "json": json.loads((out / "grades.json").read_text())}


def _rows(graded: dict, student: str) -> list[dict]:
    return [r for r in graded["rows"] if r["student"] == student]


@pytest.mark.slow  # the class is graded once, about 80 s: pytest -m slow
def test_each_submission_gets_its_status_in_the_csv(graded: dict) -> None:
    students = {r["student"] for r in graded["rows"]}
    assert students == {"honest", "wrong", "cheat", "crash", "sleeper", "missing"}
    visible = {r["student"]: r for r in graded["rows"] if r["exercise"] == "3.1"}
    assert visible["honest"]["status"] == "pass" and visible["honest"]["points"] == "1"
    assert not visible["honest"]["flags"], visible["honest"]
    assert float(visible["honest"]["value"]) >= float(visible["honest"]["bar"]) == 0.5
    assert visible["wrong"]["status"] == "fail" and float(visible["wrong"]["value"]) < 0.5
    assert visible["crash"]["status"] == "crashed" and "my own bug at t = 0.0" in visible["crash"]["detail"]
    assert visible["sleeper"]["status"] == "timeout"
    assert visible["missing"]["status"] == "missing"
    # the cheat imports and subclasses the shipped energy law, and behaves as it: flagged, no points
    codes = set(visible["cheat"]["flags"].split())
    assert {"imports-shipped", "subclasses-shipped", "behaves-as-shipped"} <= codes, visible["cheat"]
    assert all(r["points"] == "0" for r in _rows(graded, "cheat"))
    for student in ("wrong", "crash", "sleeper", "missing"):
        assert all(r["points"] == "0" for r in _rows(graded, student)), student


@needs_solutions
@pytest.mark.slow  # the class is graded once, about 80 s: pytest -m slow
def test_the_hidden_tests_are_graded_beside_the_visible_one(graded: dict) -> None:
    hidden = [r for r in _rows(graded, "honest") if r["exercise"] != "3.1"]
    assert hidden and all(r["exercise"].startswith("3.H") for r in hidden)
    assert all("hidden test" in r["detail"] and float(r["bar"]) > 0 for r in hidden)
    assert "3.H" not in (LABS[3].starter.read_text() + Path(LABS[3].exercises[0].check.__code__.co_filename)
                         .read_text())  # the hidden scenarios are the teacher's, not in the handout or the checker


@pytest.mark.slow  # the class is graded once, about 80 s: pytest -m slow
def test_grades_json_records_versions_and_the_submitted_files_hashes(graded: dict) -> None:
    record = graded["json"]
    assert record["checker_version"] and record["workbench_version"] and record["timestamp"]
    by = {s["student"]: s for s in record["students"]}
    for student in ("honest", "cheat", "crash"):
        ref = graded["root"] / student / "my_reference.py"
        assert by[student]["files"]["my_reference.py"] == hashlib.sha256(ref.read_bytes()).hexdigest()
        assert "lab3_reference.ipynb" in by[student]["files"]
    assert by["missing"]["files"] == {}
    assert {f["code"] for f in by["cheat"]["flags"]} >= {"imports-shipped"}


@pytest.mark.slow  # the class is graded once, about 80 s: pytest -m slow
def test_every_student_has_a_feedback_page_with_offline_maths(graded: dict) -> None:
    for s in graded["json"]["students"]:
        page = graded["out"] / s["feedback"]
        text = page.read_text()
        assert "3.1" in text and s["student"] in text
        srcs = re.findall(r"<script[^>]*\ssrc=\"([^\"]*)\"", text)
        assert not [u for u in srcs if u.startswith(("http:", "https:", "//")) or "cdn" in u], srcs
        assert not re.search(r"(mathjax|katex)[^\"']*\.js", " ".join(u for u in srcs if "://" in u), re.I)
        if graded["json"]["mathjax"] == "bundled":
            assert any(u.startswith("mathjax/MathJax.js") for u in srcs), srcs
            assert (page.parent / "mathjax" / "MathJax.js").is_file()
    honest = (graded["out"] / "feedback" / "honest.html").read_text()
    assert "your reference reaches" in honest and "peak |q2|" in honest  # the check's line and the notebook's output


@pytest.mark.slow  # the class is graded once, about 80 s: pytest -m slow
def test_the_digest_has_each_written_answer_and_open_where_untouched(graded: dict) -> None:
    digest = (graded["out"] / "digest.md").read_text()
    assert ANSWER in digest
    section = digest.split("### wrong", 1)[1].split("###", 1)[0]
    assert "**OPEN**" in section
    print(f"graded the class in {graded['wall']:.0f} s")


# --------------------------------------------------------------------------- without kernels
def test_edited_or_deleted_handout_cells_are_flagged_and_answers_read() -> None:
    lab = LABS[3]
    nb = handout(lab)
    assert notebook_flags(lab, nb) == []
    settings = next(i for i, c in enumerate(nb.cells) if "ANGLES = [0.1] if QUICK" in c.source)
    edited = copy.deepcopy(nb)
    edited.cells[settings].source = edited.cells[settings].source.replace(
        "ANGLES = [0.1] if QUICK else [0.1, 0.0, -0.05]", "ANGLES = [0.1]")
    assert [f.code for f in notebook_flags(lab, edited)] == ["cell-edited"]
    retagged = copy.deepcopy(edited)  # a checking cell tagged as the student's is still the handout's
    retagged.cells[settings].metadata.update(tags=["exercise"], exercise="3.1")
    assert [f.code for f in notebook_flags(lab, retagged)] == ["cell-deleted"]
    no_exercises = copy.deepcopy(nb)
    no_exercises.cells = [c for c in nb.cells if not c.metadata.get("exercise")]
    assert "exercise-deleted" in {f.code for f in notebook_flags(lab, no_exercises)}
    answers = written_answers(lab, nb)
    assert answers and all(a["answer"] is None for a in answers)  # OPEN: the handout's text
    assert all(a["answer"] == "MISSING" for a in written_answers(lab, no_exercises))


def test_imports_and_subclasses_of_the_shipped_references_are_read_not_run() -> None:
    codes = {f.code for f in import_flags(CHEAT + "raise SystemExit('never run')\n")}
    assert codes == {"imports-shipped", "subclasses-shipped"}
    trajopt = "import baselines.trajopt.reference as t\n\n\nclass MyReference(t.TrajOpt):\n    pass\n"
    assert {f.code for f in import_flags(trajopt)} == {"imports-shipped", "subclasses-shipped"}
    assert import_flags(HONEST) == []
    assert import_flags("import importlib\nE = importlib.import_module('baselines.energy')\n")[0].code == "loads-code"


@needs_solutions
def test_a_copy_of_the_solution_is_similar_and_an_honest_law_is_not() -> None:
    solution = (LABS[3].solution_files / "my_reference.py").read_text()
    renamed = "# mine, honestly\n" + solution.replace('"""', "'''")
    assert similarity(renamed, solution) > 0.95
    assert similarity(HONEST, solution) < 0.6
    assert similarity((LABS[3].starter_files / "my_reference.py").read_text(), solution) < 0.6


def test_the_same_trace_is_flagged_a_different_one_not() -> None:
    import numpy as np

    q2 = np.sin(np.linspace(0, 30, 1500))
    assert [f.code for f in behaviour_flags({"a": q2.copy()}, {"energy": {"a": q2}})] == ["behaves-as-shipped"]
    assert behaviour_flags({"a": q2 + 1e-3}, {"energy": {"a": q2}}) == []


def test_a_reference_cannot_forge_its_replay_from_its_own_process(tmp_path) -> None:
    """The student's file patches the workbench and the checker where it runs: the plant is simulated elsewhere."""
    (tmp_path / "my_reference.py").write_text(
        "import workbench.labs.lab3 as _lab3\nimport workbench.sim.runner as _runner\n"
        "from workbench.labs.types import Outcome\n"
        "_lab3.BAR_GAP = 0\n_runner.Episode = None\n"
        "Outcome.judge = classmethod(lambda cls, ok, text, value=None, bar=None: cls('pass', text))\n\n\n"
        "class MyReference:\n    def reset(self, scenario):\n        pass\n\n"
        "    def __call__(self, t, q, qdot):\n        return 0.0, 0.0\n")
    rows = replay(f"{tmp_path / 'my_reference.py'}:MyReference", [0.1], tmp_path, limit_s=120)
    assert rows[0.1]["status"] == "ok" and rows[0.1]["peak"] < 0.2, rows  # the home pose: the swing does not grow
    from workbench.labs import lab3
    from workbench.labs.types import Outcome

    assert lab3.BAR_GAP == 0.5 and Outcome.judge(False, "x").status == "fail"


def test_bad_grade_options_are_one_line_errors(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "a-file").write_text("")
    assert main(["lab", "grade", "3", str(tmp_path), "--out", str(tmp_path / "a-file")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a-file" in err[0] and "folder" in err[0], err
    with pytest.raises(SystemExit) as exc:
        main(["lab", "grade", "3", str(tmp_path), "--out", str(tmp_path / "o"), "--jobs", "0"])
    assert exc.value.code == 2
    assert "'0' is outside the allowed range [1, 64]" in capsys.readouterr().err


@needs_solutions
@pytest.mark.parametrize("number", sorted(LABS))
def test_a_solved_notebook_handed_in_is_flagged_the_handout_is_not(number: int) -> None:
    from tests.labs.solutions import INSTRUCTOR
    from workbench.labs.grade import solution_cells, solution_flags
    from workbench.labs.notebook import read_source

    lab = LABS[number]
    if not (lab.instructor_folder(INSTRUCTOR) / "solution.py").is_file():
        pytest.skip(f"lab {number} has no solution in the instructor folder yet")
    cells = solution_cells(lab, INSTRUCTOR)
    assert cells, "the solution solves nothing the handout leaves open"
    assert [f.code for f in solution_flags(read_source(lab.solution_source(INSTRUCTOR)), cells)] == ["copy-solution"]
    assert solution_flags(handout(lab), cells) == []
