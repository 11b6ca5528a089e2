"""The mpc reference: its options are checked, its command stays inside the shaping bounds, it is
deterministic, it pumps energy into the swing, and a solve that fails keeps the previous plan without
ending the episode (counted in the episode's metrics)."""

import numpy as np
import pytest

from baselines.trajopt.mpc import MPC, MPCSettings, RecedingHorizon
from workbench.analysis.episode import measure
from workbench.plant.model import Q1, Q2, Q3, Q5, Q7
from workbench.references import make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


@pytest.mark.parametrize("options, word", [({"horizon_s": 0.15}, "horizon_s"), ({"period_s": 0.15}, "period_s"),
                                           ({"terminal": "final"}, "terminal"), ({"solver": "osqp"}, "solver"),
                                           ({"tol": -1.0}, "tol"), ({"rate_margin": 1.5}, "rate_margin"),
                                           ({"final_horizon_s": 0.15}, "final_horizon_s"),
                                           ({"functions": "jit"}, "functions"), ({"model_tol": 0.0}, "model_tol")])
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
    """Once the episode's end is inside the final horizon the sign of the final swing is chosen, once."""
    sc = Scenario(q2_0=0.1, duration_s=3.0)
    ref, trace = _run(sc, final_horizon_s=2.0)
    assert trace.status == "ok" and ref._sign in (1.0, -1.0)
    # both signs were solved at the switch, from two guesses: three solves more than the re-planning instants
    assert ref.episode_stats()["solves"] == round(sc.duration_s / ref.settings.period_s) + 3


def test_under_the_hardware_profile_it_keeps_kinovas_speed_limits() -> None:
    """The hardware problem bounds every arm joint's speed (the wrist's counter-rotation included)."""
    sc = Scenario(q2_0=0.1, duration_s=4.0, limits="hardware")
    metrics, _ = measure("mpc", "mpc", sc)
    assert metrics.status == "ok" and metrics.reference_stats["failures"] == 0
    assert metrics.limits.speed_peak_ratio <= 1.0


def test_an_episode_shorter_than_the_final_horizon_plans_for_its_end_from_the_start() -> None:
    """The first solve already chooses the sign (from the one guess there is), and the swing ends on that side."""
    sc = Scenario(q2_0=0.1, duration_s=3.0)
    ref, trace = _run(sc)
    assert trace.status == "ok" and ref._sign in (1.0, -1.0)
    assert ref.episode_stats()["solves"] == round(sc.duration_s / ref.settings.period_s) + 1
    assert np.sign(trace.q[-1, Q2]) == ref._sign


def test_the_model_region_is_the_swing_plane() -> None:
    """Any state of the planar manifold ``q = q_home + B r`` (any r, any rate) is the model's; the suspension
    turned out of the plane (q1 about z or q3 about x) by more than ``model_tol`` is not."""
    ref = make("mpc")
    ref.reset(Scenario(q2_0=0.1))
    cs = ref._problem.compact
    r, rd = np.array([0.7, -0.5, 0.6]), np.array([1.5, -2.0, 3.0])
    q, qdot = cs.swing.q_home + cs.B @ r, cs.B @ rd
    assert not np.any(cs.B[[Q1, Q3]])  # the plane: the manifold never turns q1 or q3
    assert not ref.off_model(q, qdot)
    tol = ref.settings.model_tol
    for j in (Q1, Q3):
        for sign in (1.0, -1.0):
            off = q.copy()
            off[j] = sign * 1.5 * tol
            assert ref.off_model(off, qdot)
            off[j] = sign * 0.5 * tol
            assert not ref.off_model(off, qdot)


def test_out_of_its_plane_the_swing_is_held_and_the_episode_goes_on() -> None:
    """5 N m of torque noise (seed 0) turns the swing out of its plane: mpc holds the elbows while the
    hierarchy recovers, then re-plans, and the episode ends ok; with the region switched off (a tolerance
    no state reaches) the same episode diverges (docs/mpc.md: where holding helps, and where not)."""
    sc = Scenario(q2_0=0.1, duration_s=15.0, torque_noise_Nm=5.0, seed=0, controller="robust")
    ref, trace = _run(sc)
    assert trace.status == "ok" and ref.episode_stats()["off_model_s"] > 0.0
    blind, blind_trace = _run(sc, model_tol=1e6)
    assert blind_trace.status != "ok" and blind.episode_stats()["off_model_s"] == 0.0
