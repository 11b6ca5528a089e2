"""The key stays with the teacher: ``labs/`` holds the handouts only; ``lab start --solution`` needs the instructor
folder (at the repository root, ``--instructor PATH`` or ``WORKBENCH_INSTRUCTOR``) and says so when it is not there."""

from __future__ import annotations

import shutil

import pytest

from tests.labs.solutions import INSTRUCTOR, needs_solutions
from workbench.cli.main import main
from workbench.labs import LABS, LABS_DIR, types
from workbench.labs.types import INSTRUCTOR_ENV, instructor_dir, quick_output


def test_the_labs_folder_holds_only_the_handouts() -> None:
    for lab in LABS.values():
        files = {p.relative_to(lab.folder).as_posix() for p in lab.folder.rglob("*")
                 if p.is_file() and "__pycache__" not in p.parts}
        handout = {"starter.py"} | {f"starter_files/{p.name}" for p in lab.starter_files.glob("*") if p.is_file()}
        assert files == handout, f"lab {lab.number}: {sorted(files - handout)} is not a handout"
    assert not [p for p in LABS_DIR.rglob("*") if "solution" in p.name], "a solution is in labs/"


@needs_solutions
def test_every_solution_is_in_the_instructor_folder() -> None:
    for lab in LABS.values():
        assert lab.solution.is_file() and lab.solution.is_relative_to(instructor_dir())
    assert (LABS[3].solution_files / "my_reference.py").is_file()


@pytest.fixture
def no_instructor(tmp_path, monkeypatch: pytest.MonkeyPatch):
    """A copy of the labs without the instructor folder: none at the root, none in the environment."""
    monkeypatch.setattr(types, "INSTRUCTOR_DIR", tmp_path / "no-instructor-here")
    monkeypatch.delenv(INSTRUCTOR_ENV, raising=False)
    return tmp_path / "no-instructor-here"


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_solution_without_the_instructor_folder_fails_in_one_line(no_instructor, tmp_path, capsys) -> None:
    dest = tmp_path / "key"
    assert main(["lab", "start", "1", str(dest), "--solution"]) == 2
    err = _one_line_error(capsys)
    assert str(no_instructor) in err and "--instructor PATH" in err and f"{INSTRUCTOR_ENV}=PATH" in err
    assert not dest.exists()  # nothing written
    assert main(["lab", "start", "1", str(dest)]) == 0  # a student's start needs no instructor folder


def test_an_instructor_folder_that_is_not_there_is_named(no_instructor, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv(INSTRUCTOR_ENV, str(tmp_path / "elsewhere"))
    assert main(["lab", "start", "1", str(tmp_path / "a"), "--solution"]) == 2
    err = _one_line_error(capsys)
    assert INSTRUCTOR_ENV in err and str(tmp_path / "elsewhere") in err and "does not exist" in err
    (tmp_path / "empty").mkdir()
    assert main(["lab", "start", "1", str(tmp_path / "b"), "--solution", "--instructor", str(tmp_path / "empty")]) == 2
    err = _one_line_error(capsys)
    assert "--instructor" in err and "not an instructor folder" in err
    assert main(["lab", "start", "1", str(tmp_path / "c"), "--instructor", str(tmp_path / "empty")]) == 2
    assert "only with --solution" in _one_line_error(capsys)


@needs_solutions
@pytest.mark.parametrize("how", ["option", "environment"])
def test_solution_from_an_instructor_folder_given_elsewhere(no_instructor, tmp_path, monkeypatch, how: str) -> None:
    key = tmp_path / "course-key"
    shutil.copytree(INSTRUCTOR, key, ignore=shutil.ignore_patterns("__pycache__"))
    mine = key / "labs" / "3_reference" / "solution_files" / "my_reference.py"
    mine.write_text(mine.read_text() + "\n# this course's key\n")
    args = ["lab", "start", "3", str(tmp_path / "lab3"), "--solution"]
    if how == "option":
        args += ["--instructor", str(key)]
    else:
        monkeypatch.setenv(INSTRUCTOR_ENV, str(key))
    assert main(args) == 0
    assert (tmp_path / "lab3" / "my_reference.py").read_text() == mine.read_text()
    assert "*Your answer.* About" in (tmp_path / "lab3" / LABS[3].notebook_name).read_text()  # the solved notebook


def test_quick_outputs_are_beside_the_full_ones() -> None:
    assert quick_output("compare") == "compare-quick"
    assert quick_output("validate.json") == "validate-quick.json"
    assert quick_output("runs/lab4") == "runs/lab4-quick"
    for lab in LABS.values():
        for name in lab.outputs:
            assert lab.output(name, quick=False) == name != lab.output(name, quick=True)
            text = lab.starter.read_text()  # the notebook names both
            assert name in text and quick_output(name) in text, (lab.number, name)
