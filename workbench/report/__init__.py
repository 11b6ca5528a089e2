"""The PDF report of a comparison: it reads results, it never reopens models or rebuilds a controller."""

from workbench.report.pages import *  # noqa: F401,F403
from workbench.report.pages import build_report  # noqa: F401
