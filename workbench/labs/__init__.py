"""Teaching labs: four notebooks on the plant, the hierarchy, your own reference, learning vs optimisation.

``labs/N_slug/`` holds each lab's notebook as plain text (jupytext py:percent): ``starter.py``
(what a student gets), ``solution.py`` (kept apart), and the files beside them
(``starter_files/``, ``solution_files/``).  Here: the registry (:mod:`.registry`, one module
per lab with its checks), the notebooks (:mod:`.notebook`: ``lab start``), the checker
(:mod:`.checker`: ``lab check``) and the tools the notebooks share with their checks
(:mod:`.tools`).  ``workbench lab list|start|check`` is the command line.
"""

from workbench.labs.registry import LABS, get
from workbench.labs.types import LABS_DIR, Context, Exercise, Lab, Outcome

__all__ = ["LABS", "LABS_DIR", "Context", "Exercise", "Lab", "Outcome", "get"]
