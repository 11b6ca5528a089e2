"""The report's tables (:mod:`workbench.report.tables`): what the thrust is measured against."""

from __future__ import annotations

from dataclasses import replace

from tests.support.report_results import make_result, page_texts, swinging_trace
from workbench.compare import ReferenceInfo
from workbench.report.format import thrust_basis
from workbench.report.tables import THRUST_TABLE, table_pages
from workbench.report.title import title_page
from workbench.results.compare import RunSettings


# ----------------------------------------------------------------------------- the thrust
def test_the_report_says_what_the_thrust_is_measured_against(tmp_path) -> None:
    result = make_result(tmp_path, [ReferenceInfo("hold", "hold")], {("hold", 0): swinging_trace(1.0, 0.1, 0.0)},
                         q2_0=(0.1,), duration=1.0)
    (table,) = table_pages(result)
    texts = page_texts(table)
    assert THRUST_TABLE in texts and thrust_basis(result, short=True) in texts
    assert "level hang" in thrust_basis(result, short=True) and "swing-up itself" in thrust_basis(result, short=True)
    title = " ".join(page_texts(title_page(result))).replace("\u00a0", " ")
    assert "u_p_applied" in title and "level hang" in title
    leaning = replace(result, settings=RunSettings(model_path="my.xml", rest_wrench=(0.0, 1.7, 0.0)))
    assert "level" not in thrust_basis(leaning) and "1.7 N" in thrust_basis(leaning, short=True)
    unknown = replace(result, settings=RunSettings(model_path="my.xml"))
    assert "not captured" in thrust_basis(unknown)
