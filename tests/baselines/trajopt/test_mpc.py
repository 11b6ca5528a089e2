"""The mpc reference: its options are checked, its command stays inside the shaping bounds, it is
deterministic, it pumps energy into the swing, and a solve that fails keeps the previous plan without
ending the episode (counted in the episode's metrics)."""

import numpy as np
import pytest

from baselines.trajopt.mpc import MPC, MPCSettings, RecedingHorizon
from workbench.analysis.episode import measure
from workbench.plant.model import Q2, Q5, Q7
from workbench.references import make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


@pytest.mark.parametrize("options, word", [({"horizon_s": 0.15}, "horizon_s"), ({"period_s": 0.15}, "period_s"),
                                           ({"terminal": "final"}, "terminal"), ({"solver": "osqp"}, "solver"),
                                           ({"tol": -1.0}, "tol"), ({"rate_margin": 1.5}, "rate_margin")])
def test_bad_options_are_refused_by_name(options: dict, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        MPCSettings(**options)


def _run(sc: Scenario, **options: float) -> tuple[MPC, object]:
    ref = make("mpc", **options)
    return ref, Episode(sc).run(ref, "mpc")


def test_the_command_stays_inside_the_shaping_bounds_and_pumps() -> None:
    sc = Scenario(q2_0=0.1, duration_s=5.0)
    ref, trace = _run(sc)
    assert trace.status == "ok"
    elbows = trace.q[:, [Q5, Q7]]
    assert np.all(elbows <= sc.ref_max + 0.05) and np.all(elbows >= sc.ref_min - 0.05)
    stats = ref.episode_stats()
    assert stats["solves"] >= round(sc.duration_s / ref.settings.period_s)
    assert stats["failures"] == 0 and stats["over_budget"] == 0
    # five seconds of pumping (two periods) grow the swing beyond where holding the elbows leaves it
    _, held = _run_hold(sc)
    assert np.max(np.abs(trace.q[-2500:, Q2])) > 1.5 * np.max(np.abs(held.q[-2500:, Q2]))


def _run_hold(sc: Scenario) -> tuple[object, object]:
    ref = make("hold")
    return ref, Episode(sc).run(ref, "hold")


def test_an_episode_is_deterministic() -> None:
    sc = Scenario(q2_0=-0.05, duration_s=1.5)
    _, a = _run(sc)
    _, b = _run(sc)
    assert np.array_equal(a.q, b.q)


def test_a_failing_solver_keeps_the_previous_plan_and_the_episode_goes_on(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"n": 0}
    real = RecedingHorizon.solve

    def flaky(self, *args, **kwargs):  # every other solve fails
        w, value, ok, stats, lam = real(self, *args, **kwargs)
        calls["n"] += 1
        return w, value, ok and calls["n"] % 2 == 1, stats, lam

    monkeypatch.setattr(RecedingHorizon, "solve", flaky)
    sc = Scenario(q2_0=0.1, duration_s=2.0)
    metrics, _ = measure("mpc", "mpc", sc)
    assert metrics.status == "ok"
    stats = metrics.reference_stats
    assert stats is not None and stats["failures"] == calls["n"] // 2 and stats["solves"] == calls["n"]
    assert metrics.flat()["reference_stats.failures"] == stats["failures"]
    assert "reference_stats.predictions" not in metrics.flat()  # records stay in the JSON


def test_the_last_horizon_plans_for_the_final_swing() -> None:
    """Once the episode's end is inside the horizon the sign of the final swing is chosen, once."""
    sc = Scenario(q2_0=0.1, duration_s=3.0)
    ref, trace = _run(sc)
    assert trace.status == "ok" and ref._sign in (1.0, -1.0)
    # both signs were solved at the switch: one solve more than the re-planning instants
    assert ref.episode_stats()["solves"] == round(sc.duration_s / ref.settings.period_s) + 1


def test_under_the_hardware_profile_it_keeps_kinovas_speed_limits() -> None:
    """The hardware problem bounds every arm joint's speed (the wrist's counter-rotation included)."""
    sc = Scenario(q2_0=0.1, duration_s=4.0, limits="hardware")
    metrics, _ = measure("mpc", "mpc", sc)
    assert metrics.status == "ok" and metrics.reference_stats["failures"] == 0
    assert metrics.limits.speed_peak_ratio <= 1.0
