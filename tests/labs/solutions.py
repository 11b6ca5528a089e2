"""The tests that read the solutions need the instructor folder: skipped, saying so, in a copy handed out without it."""

from __future__ import annotations

import pytest

from workbench.errors import UsageError
from workbench.labs.types import instructor_dir


def _missing() -> str:
    try:
        instructor_dir()
    except UsageError as exc:
        return str(exc)
    return ""


MISSING = _missing()
#: the instructor folder the tests found (``None``: not there)
INSTRUCTOR = None if MISSING else instructor_dir()
#: mark a test that reads a lab's solution (``lab.solution``, ``lab.solution_files``, ``start(..., solution=True)``)
needs_solutions = pytest.mark.skipif(bool(MISSING), reason=MISSING or "the instructor folder is there")
