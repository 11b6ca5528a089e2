"""The sweep's results (:mod:`workbench.results.sweep`): the success rule and the score formula."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from tests.support.sweeps import row
from workbench.results.sweep import NOMINAL, RULES, checks, judge, scores

GOALS = (0.5, 2.0, 2.0)


def metrics(status: str = "ok", peak: float | None = 1.0, y_e: float = 0.01, ori: float = 0.01,
            yaw: float = 0.01) -> dict:
    """An episode's metrics as ``EpisodeMetrics.to_dict`` writes them (the keys the success rule reads)."""
    return {"status": status, "reason": "" if status == "ok" else "it broke", "peak_q2_rad": peak,
            "task1": {"y_e_max_mm": y_e, "orientation_max_mrad": ori, "yaw_max_mrad": yaw}}


# ------------------------------------------------------------------------------ the success rules
def test_success_needs_ok_the_target_and_task1_within_its_goals() -> None:
    assert judge(metrics(peak=0.8), 0.8, GOALS) == (True, "")  # exactly the target: enough
    assert judge(metrics(peak=2.0), 0.8, GOALS)[0]  # a push that swings it higher is no failure
    ok, why = judge(metrics(peak=0.799), 0.8, GOALS)
    assert not ok and "the target 0.8" in why
    for status in ("diverged", "singular", "failed", "crashed"):
        ok, why = judge(metrics(status, peak=5.0), 0.8, GOALS)  # a big swing that diverged is not a success
        assert not ok and why.startswith(f"status {status}")
    # task 1: each goal on its own, a value at the goal passes
    assert judge(metrics(y_e=0.5, ori=2.0, yaw=2.0), 0.8, GOALS)[0]
    for bad, word in ((dict(y_e=0.51), "y_e"), (dict(ori=2.01), "orientation"), (dict(yaw=2.01), "yaw")):
        ok, why = judge(metrics(**bad), 0.8, GOALS)
        assert not ok and why.startswith("task 1") and word in why
    assert not judge(metrics(y_e=math.nan), 0.8, GOALS)[0]  # a task-1 error that is not a number fails
    # no target to compare with: nothing succeeds
    for target in (None, math.nan, 0.0):
        assert not judge(metrics(), target, GOALS)[0]
    assert not judge(metrics(peak=None), 0.8, GOALS)[0]


def test_the_default_goals_are_the_task1_goals() -> None:
    from workbench.sim.env_config import TASK1_GOALS

    assert judge(metrics(ori=TASK1_GOALS[1]), 0.8)[0]
    assert not judge(metrics(ori=TASK1_GOALS[1] * 1.01), 0.8)[0]


def test_combined_is_swing_and_task1_and_survival_for_every_case() -> None:
    """The combined verdict is the conjunction of its three parts; each part needs the episode to survive."""
    for status in ("ok", "diverged"):
        for peak in (0.3, 0.9):
            for y_e in (0.1, 0.9):
                v, why = checks(metrics(status, peak=peak, y_e=y_e), 0.8, 1.0, 0.8, GOALS)
                assert v["survival"] == (status == "ok")
                assert v["swing"] == (v["survival"] and peak >= 0.8)
                assert v["task1"] == (v["survival"] and y_e <= GOALS[0])
                assert v["combined"] == (v["swing"] and v["task1"] and v["survival"])
                assert (why == "") == v["combined"]
                assert set(v) == set(RULES)


def test_the_shared_target_does_not_reward_a_reference_that_swings_little() -> None:
    """A reference whose nominal peak is 0.3 rad passes the earlier rule at 0.3 rad (its own bar: 0.24 rad) and
    fails the shared target (0.8 x the optimum's 1.0 rad); one at 0.9 rad passes both."""
    weak, _ = checks(metrics(peak=0.3), 0.8, nominal_peak=0.3, fraction=0.8, goals=GOALS)
    strong, _ = checks(metrics(peak=0.9), 0.8, nominal_peak=1.0, fraction=0.8, goals=GOALS)
    assert weak["relative"] and weak["relative_swing"] and not weak["swing"] and not weak["combined"]
    assert strong["relative"] and strong["swing"] and strong["combined"]
    rows = [replace(row("weak", "mass", "1", 0, weak["combined"]), checks=weak),
            replace(row("strong", "mass", "1", 0, strong["combined"]), checks=strong)]
    assert scores(rows, "relative")[2] == {"weak": 1.0, "strong": 1.0}  # the earlier rule cannot tell them apart
    assert scores(rows, "swing")[2] == {"weak": 0.0, "strong": 1.0}


def test_the_target_is_the_fraction_of_the_optimums_nominal_peak_per_initial_angle() -> None:
    from types import SimpleNamespace

    from workbench.sweep.config import SweepConfig
    from workbench.sweep.run import targets

    opt, other = SimpleNamespace(name="trajopt"), SimpleNamespace(name="energy")

    def ep(ref, q2, key):
        return SimpleNamespace(family=NOMINAL, reference=ref, nominal_q2=q2, key=key)

    episodes = [ep(opt, 0.1, "a"), ep(opt, -0.05, "b"), ep(other, 0.1, "c"), ep(other, -0.05, "d")]
    results = {"a": {"metrics": {"status": "ok", "peak_q2_rad": 1.05}},
               "b": {"metrics": {"status": "diverged", "peak_q2_rad": 2.0}},  # no target from there
               "c": {"metrics": {"status": "ok", "peak_q2_rad": 3.0}}, "d": {"metrics": {"status": "ok"}}}
    target, peaks = targets(SweepConfig(success_fraction=0.8), episodes, results, opt)
    assert target == {0.1: pytest.approx(0.84), -0.05: None} and peaks == {0.1: 1.05, -0.05: None}
    fixed, none = targets(SweepConfig(target_rad=1.0), episodes, results, None)
    assert fixed == {0.1: 1.0, -0.05: 1.0} and none == {}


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
