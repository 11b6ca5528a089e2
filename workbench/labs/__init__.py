"""Teaching labs: five notebooks on the plant, the hierarchy, your own reference, learning vs optimisation, robustness.

``labs/N_slug/`` holds each lab's handout as plain text (jupytext py:percent): ``starter.py``
(what a student gets) and ``starter_files/``.  The solutions are the teacher's, kept apart in the
instructor folder (``instructor/labs/N_slug/solution.py``, ``solution_files/``; see
:func:`~workbench.labs.types.instructor_dir`).  Here: the registry (:mod:`.registry`, one module
per lab with its checks), the notebooks (:mod:`.notebook`: ``lab start``), the checker
(:mod:`.checker`: ``lab check``) and the tools the notebooks share with their checks
(:mod:`.tools`).  ``workbench lab list|start|check`` is the command line.
"""

from workbench.labs.registry import LABS, get
from workbench.labs.types import (
    INSTRUCTOR_DIR,
    INSTRUCTOR_ENV,
    LABS_DIR,
    Context,
    Exercise,
    Lab,
    Outcome,
    instructor_dir,
)

__all__ = ["INSTRUCTOR_DIR", "INSTRUCTOR_ENV", "LABS", "LABS_DIR", "Context", "Exercise", "Lab", "Outcome", "get",
           "instructor_dir"]
