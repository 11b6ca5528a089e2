"""The lab notebooks (:mod:`workbench.labs.notebook`): starter and solution differ only in the exercise cells;
no notebook is kept in the labs folder, and no solution: those are in the instructor folder."""

from __future__ import annotations

import pytest

from tests.labs.solutions import needs_solutions
from tests.support.labs import LAB_NUMBERS
from workbench.labs import LABS, LABS_DIR
from workbench.labs.notebook import EXERCISE_TAG, PARAMETERS_TAG, read_source


# --------------------------------------------------------------------------- the sources
def _cells(path):
    return read_source(path).cells


def _exercise(cell) -> str | None:
    return cell.metadata.get("exercise") if EXERCISE_TAG in cell.metadata.get("tags", []) else None


@needs_solutions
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
