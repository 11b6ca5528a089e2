"""The sweep's results (:mod:`workbench.results.sweep`): the success rule and the score formula."""

from __future__ import annotations

import math

import pytest

from tests.support.sweeps import row
from workbench.results.sweep import NOMINAL, judge, scores

GOALS = (0.5, 2.0, 2.0)


def metrics(status: str = "ok", peak: float | None = 1.0, y_e: float = 0.01, ori: float = 0.01,
            yaw: float = 0.01) -> dict:
    """An episode's metrics as ``EpisodeMetrics.to_dict`` writes them (the keys the success rule reads)."""
    return {"status": status, "reason": "" if status == "ok" else "it broke", "peak_q2_rad": peak,
            "task1": {"y_e_max_mm": y_e, "orientation_max_mrad": ori, "yaw_max_mrad": yaw}}


# ------------------------------------------------------------------------------ the success rule
def test_success_needs_ok_the_fraction_of_the_nominal_peak_and_task1_within_its_goals() -> None:
    assert judge(metrics(peak=0.8), 1.0, 0.8, GOALS) == (True, "")  # exactly the fraction: enough
    assert judge(metrics(peak=2.0), 1.0, 0.8, GOALS)[0]  # a push that swings it higher is no failure
    ok, why = judge(metrics(peak=0.799), 1.0, 0.8, GOALS)
    assert not ok and "0.8 x the nominal" in why
    assert judge(metrics(peak=0.6), 1.0, 0.5, GOALS)[0]  # the fraction is an option
    for status in ("diverged", "singular", "failed", "crashed"):
        ok, why = judge(metrics(status, peak=5.0), 1.0, 0.8, GOALS)  # a big swing that diverged is not a success
        assert not ok and why.startswith(f"status {status}")
    # task 1: each goal on its own, a value at the goal passes
    assert judge(metrics(y_e=0.5, ori=2.0, yaw=2.0), 1.0, 0.8, GOALS)[0]
    for bad, word in ((dict(y_e=0.51), "y_e"), (dict(ori=2.01), "orientation"), (dict(yaw=2.01), "yaw")):
        ok, why = judge(metrics(**bad), 1.0, 0.8, GOALS)
        assert not ok and why.startswith("task 1") and word in why
    assert not judge(metrics(y_e=math.nan), 1.0, 0.8, GOALS)[0]  # a task-1 error that is not a number fails
    # no nominal peak to compare with: nothing succeeds
    for nominal in (None, math.nan, 0.0):
        assert not judge(metrics(), nominal, 0.8, GOALS)[0]
    assert not judge(metrics(peak=None), 1.0, 0.8, GOALS)[0]


def test_the_default_goals_are_the_task1_goals() -> None:
    from workbench.sim.env_config import TASK1_GOALS

    assert judge(metrics(ori=TASK1_GOALS[1]), 1.0)[0]
    assert not judge(metrics(ori=TASK1_GOALS[1] * 1.01), 1.0)[0]


def test_score_is_the_mean_over_families_of_the_mean_over_levels_of_the_success_over_seeds() -> None:
    rows = [
        row("a", NOMINAL, "0.1", 0, False),  # nominal rows are not scored
        # a random family, 2 levels x 3 seeds: 2/3 and 0 -> 1/3
        row("a", "noise", "0", 0, True), row("a", "noise", "0", 1, True), row("a", "noise", "0", 2, False),
        row("a", "noise", "1", 0, False), row("a", "noise", "1", 1, False), row("a", "noise", "1", 2, False),
        # a deterministic family, 4 levels: 3 of 4 -> 0.75
        row("a", "mass", "0.5", 0, True), row("a", "mass", "1", 0, True), row("a", "mass", "1.5", 0, True),
        row("a", "mass", "2", 0, False),
        row("b", "noise", "0", 0, True), row("b", "noise", "1", 0, True),
        row("b", "mass", "1", 0, False),
    ]
    ratios, per_family, total = scores(rows)
    assert ratios["a"]["noise"] == pytest.approx({"0": 2 / 3, "1": 0.0})
    assert ratios["a"]["mass"] == {"0.5": 1.0, "1": 1.0, "1.5": 1.0, "2": 0.0}
    assert per_family["a"] == pytest.approx({"noise": 1 / 3, "mass": 0.75})
    # each family weighs the same: not the pooled 5 successes of 10 episodes
    assert total["a"] == pytest.approx((1 / 3 + 0.75) / 2) and total["a"] != pytest.approx(0.5)
    assert per_family["b"] == {"noise": 1.0, "mass": 0.0} and total["b"] == 0.5
    assert NOMINAL not in per_family["a"]
