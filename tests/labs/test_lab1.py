"""Lab 1's prediction (:mod:`workbench.labs.lab1`): a failing line never gives away the value to be predicted."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from workbench.labs import lab1
from workbench.labs.types import Context

POSE = (0.8, 0.8)


@pytest.fixture(scope="module")
def simulated() -> float:
    """The period at ``POSE``, measured here as the exercise says (Hold at the pose, upward zero crossings)."""
    from workbench.analysis.linearise import measured_period
    from workbench.labs.tools import PosedEpisode
    from workbench.plant.model import Q2
    from workbench.references.builtins import Hold
    from workbench.scenario import Scenario

    ep = PosedEpisode(Scenario(duration_s=lab1.PERIOD_RUN_S), *POSE)
    tr = ep.run(Hold(*POSE), "hold")
    return measured_period(tr.t, tr.q[:, Q2] - ep.q_eq[Q2])


def _shown(value: float) -> list[str]:
    """``value`` as the checks format numbers."""
    return [f"{value:.3f}", f"{value:.4f}", f"{value:.5f}", f"{value:.4g}"]


def test_a_failing_prediction_gives_neither_the_value_nor_how_far_off_nor_the_direction(simulated: float) -> None:
    ctx = Context({"POSE": list(POSE), "T_simulated_s": 1.0, "period_change": "longer"}, Path("."))
    lines = {}
    for factor in (0.8, 0.985, 1.015, 1.2):  # too short and too long, near and far
        T = round(simulated * factor, 4)
        ctx.answers["T_predicted_s"] = T
        out = lab1.check_prediction(ctx)
        assert out.status == "fail"
        assert not any(s in out.text for s in _shown(simulated)), out.text
        lines[factor] = out.text.replace(f"{T:.4f}", "T")  # the prediction echoed back, and nothing else moves
        assert not re.search(r"\d+\.\d+ %", lines[factor]), out.text  # no distance, only the bar
        simulated_line = lab1.check_simulated(ctx)  # 1.5 measures the same period: not shown while 1.4 fails
        assert simulated_line.status == "fail"
        assert not any(s in simulated_line.text for s in _shown(simulated)), simulated_line.text
    assert len(set(lines.values())) == 1, lines


def test_a_prediction_within_the_bar_is_shown_the_value(simulated: float) -> None:
    ctx = Context({"POSE": list(POSE), "T_predicted_s": simulated, "T_simulated_s": 1.0, "period_change": "longer"},
                  Path("."))
    out = lab1.check_prediction(ctx)
    assert out.status == "pass" and f"{simulated:.4f}" in out.text, out.text  # the format the test looks for
    assert f"{simulated:.5f}" in lab1.check_simulated(ctx).text
