from __future__ import annotations

import pytest

from tests.support.report_results import make_result, swinging_trace
from workbench.compare import ReferenceInfo


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("parallel")
    refs = [ReferenceInfo(n, n, is_optimum=(n == "planner")) for n in ("planner", "law", "other")]
    traces = {(r.name, i): swinging_trace(4.0, 0.2 + 0.05 * k, 0.1 * k) for k, r in enumerate(refs) for i in range(2)}
    return make_result(tmp, refs, traces, duration=4.0)
