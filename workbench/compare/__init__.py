"""``workbench compare``: references x scenarios in isolated processes, typed results, atomic outputs."""

from workbench.compare.runner import *  # noqa: F401,F403
from workbench.compare.runner import compare  # noqa: F401
