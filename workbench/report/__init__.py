"""The PDF report of a comparison: it reads results, it never reopens models or rebuilds a controller.

Pages (:func:`page_plan` lists them for a given result), one module per page family:

1. ``title``: what ran; plant, controller and limit settings (as the comparison captured
   them); swing-axis mode; provenance;
2. ``tables``: one row per reference and initial angle: swing and limits, task-1 error,
   platform thrust; status and the reasons of failures (the columns are :data:`TABLES`);
3. ``headline``: the bar chart of amplitude, task-1 error (y_e, orientation), thrust impulse;
4. ``overlays``: one page per initial angle: q2(t) and swing energy; task-1 errors; platform wrench;
5. ``figures``: the paper's figure set with one column per reference: platform swing, task-1
   behaviour, arm joints, the commanded q5_ref/q7_ref;
6. ``phase``: each reference's commanded q5_ref, q7_ref beside the optimum's, against the phase of
   the swing (a row per reference, a column per initial angle), the last half swing marked;
7. ``training``: for each reference that declares a training curve, its mean episodic reward;
8. ``filmstrip``: MuJoCo frames at the paper's instants (:data:`workbench.paper.FILMSTRIP_TIMES`);
9. ``analysis``: the hanging equilibrium's modes (python-control) beside the simulated swing period.

``format`` holds what they share; ``build`` puts them in order and writes the PDF.
"""

from workbench.report.build import build_pages, build_report, page_plan
from workbench.report.format import fmt, fmt_q2
from workbench.report.tables import TABLES, Column

__all__ = ["build_pages", "build_report", "page_plan", "fmt", "fmt_q2", "TABLES", "Column"]
