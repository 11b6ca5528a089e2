"""The predictions page: drawn for the references that report predicted swings, and only for them; its
row 2 is the realised minus the predicted swing, so a plan that predicts the trace exactly draws zeros."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from tests.support.report_results import OMEGA, make_result, swinging_trace
from workbench.compare import ReferenceInfo
from workbench.report import page_plan
from workbench.report.predictions import page_title, predicting_references, prediction_page, predictions_of


def _with_predictions(result, name: str, predictions: list[dict]) -> None:
    for i, e in enumerate(result.episodes):
        if e.reference.name == name:
            stats = {"solves": 3, "predictions": predictions}
            result.episodes[i] = replace(e, metrics=replace(e.metrics, reference_stats=stats))


def _exact(t0: float, amplitude: float = 0.3, h: float = 0.1, n: int = 21) -> dict:
    t = t0 + np.arange(n) * h
    return {"t_s": t0, "interval_s": h, "q2_rad": (amplitude * np.cos(OMEGA * t)).tolist()}


def test_only_a_reference_with_predictions_gets_the_page(tmp_path) -> None:
    a, b = ReferenceInfo("planner", "planner"), ReferenceInfo("law", "law")
    traces = {(r.name, i): swinging_trace(6.0, 0.3, 0.0) for r in (a, b) for i in range(2)}
    result = make_result(tmp_path, [a, b], traces)
    assert predicting_references(result) == []
    _with_predictions(result, "planner", [_exact(0.0), _exact(2.0)])
    assert predicting_references(result) == ["planner"]
    assert page_plan(result).count(page_title("planner")) == 1 and page_title("law") not in page_plan(result)


def test_a_plan_that_predicts_the_trace_draws_a_zero_difference(tmp_path) -> None:
    a = ReferenceInfo("planner", "planner")
    result = make_result(tmp_path, [a], {("planner", i): swinging_trace(6.0, 0.3, 0.0) for i in range(2)})
    _with_predictions(result, "planner", [_exact(1.0), _exact(3.0)])
    fig = prediction_page(result, "planner")
    rows = [ax for ax in fig.axes if ax.get_title(loc="left").startswith("realised - predicted")]
    assert len(rows) == 2
    for ax in rows:
        diffs = [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines() if len(line.get_ydata()) > 2]
        assert diffs and all(np.max(np.abs(d)) < 1e-3 for d in diffs)


def test_malformed_predictions_are_skipped(tmp_path) -> None:
    a = ReferenceInfo("planner", "planner")
    result = make_result(tmp_path, [a], {("planner", i): swinging_trace(6.0, 0.3, 0.0) for i in range(2)})
    _with_predictions(result, "planner", [{"t_s": 0.0}, {"t_s": 1.0, "interval_s": -1, "q2_rad": [0, 1]},
                                          {"t_s": 1.0, "interval_s": 0.1, "q2_rad": [float("nan"), 1.0]}])
    assert predictions_of(result.episodes[0]) == []
    assert predicting_references(result) == []
