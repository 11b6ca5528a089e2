"""Closed-loop episodes: task-1 holding, decoupling, swing period, determinism, metrics keys."""

import math

import numpy as np
import pytest

from workbench.analysis.linearise import linearise, measured_period, simulated_period
from workbench.analysis.metrics import episode_metrics
from workbench.analysis.validation import decoupling
from workbench.plant.model import Q2
from workbench.references import Hold, Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

METRIC_KEYS = {"reference", "scenario", "status", "reason", "peak_q2_rad", "q2_at_end_rad", "energy_gain_J",
               "task1", "thrust", "limits", "wall_s", "real_time_factor"}


def test_hold_keeps_task1(episode: Episode) -> None:
    sc = Scenario(q2_0=0.1, duration_s=15.0)
    tr = Episode(sc, episode.plant, episode.controller).run(Hold(), "hold")
    m = episode_metrics(tr, sc, "hold")
    assert m["status"] == "ok"
    assert set(m) == METRIC_KEYS
    assert m["task1"]["y_e_max_mm"] <= 0.5
    assert m["task1"]["orientation_max_mrad"] <= 2.0
    assert m["task1"]["yaw_max_mrad"] <= 2.0
    # passive pendulum, no damping: the swing neither grows nor dies (energy conserved to 1e-3)
    assert abs(m["energy_gain_J"]) < 1e-3 * episode.energy.of_swing(episode.controller.task1, 0.1)
    assert m["peak_q2_rad"] == pytest.approx(0.1, abs=2e-3)


def test_sine_keeps_task1_and_is_deterministic(episode: Episode) -> None:
    sc = Scenario(q2_0=0.1, duration_s=4.0)
    ep = Episode(sc, episode.plant, episode.controller)
    a = ep.run(Sine(), "sine")
    b = ep.run(Sine(), "sine")
    assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)
    m = episode_metrics(a, sc, "sine")
    assert m["task1"]["y_e_max_mm"] <= 0.5 and m["task1"]["orientation_max_mrad"] <= 2.0
    # the reference respects the scenario's bounds and rate limit
    assert np.all(np.abs(a.ref) <= 1.0)
    assert np.abs(np.diff(a.ref, axis=0)).max() <= 1.2 * 1e-3 + 1e-12


def test_decoupling_sweep() -> None:
    """controller.md: task-1 error at numerical level with the projection, far larger without."""
    r = decoupling()
    assert r["with_projection_y_e_max_mm"] <= 0.5
    assert r["with_projection_orientation_max_mrad"] <= 2.0
    assert r["ratio"] >= 50


def test_period_matches_linearisation(episode: Episode) -> None:
    lin = linearise(episode)
    assert lin.residual < 1e-9  # (q_eq, 0) is an equilibrium of the closed loop
    assert np.all(lin.sys.poles().real <= 1e-6)  # stable (the swing mode is undamped)
    t_lin = lin.swing_mode()["period_s"]
    t_sim = simulated_period()
    assert t_sim == pytest.approx(t_lin, rel=0.01)
    # a compound pendulum of the system's mass and pivot distance swings near 2 pi sqrt(l/g)
    l_com = np.linalg.norm(episode.plant.com(episode.q_eq) - episode.plant.pivot())
    assert t_lin > 2 * math.pi * math.sqrt(l_com / 9.81)


def test_measured_period_of_a_sine() -> None:
    t = np.linspace(0, 10, 10001)
    assert measured_period(t, np.sin(2 * math.pi * t / 2.5 + 0.3)) == pytest.approx(2.5, rel=1e-6)


def test_divergence_is_reported(episode: Episode) -> None:
    class Wild:
        def reset(self, scenario):
            pass

        def __call__(self, t, q, qdot):
            return (float("nan"), 0.0)

    sc = Scenario(duration_s=0.1)
    with pytest.raises(ValueError, match="non-finite"):
        Episode(sc, episode.plant, episode.controller).run(Wild(), "wild")


def test_initial_state_satisfies_task1(episode: Episode) -> None:
    for q2 in (0.1, 0.0, -0.05, 0.6):
        q = episode.initial_state(q2)
        assert q[Q2] == q2
        d = episode.plant.set_state(q, np.zeros(10))
        assert np.abs(episode.controller.task1.error(d)).max() < 1e-12
