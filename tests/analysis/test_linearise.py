"""The linearisation of the swing (:mod:`workbench.analysis.linearise`): its period against the simulated one, its
state space against python-control's, the measured period of a sine."""

import math

import numpy as np
import pytest

from workbench.analysis.linearise import linearise, measured_period, simulated_period
from workbench.sim.runner import Episode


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


def test_linearisation_is_python_controls_state_space(episode: Episode) -> None:
    """The modes come from numpy without importing python-control; they are its damp() of the same A, B."""
    import control

    lin = linearise(episode)
    assert np.array_equal(lin.sys.A, lin.A) and np.array_equal(lin.sys.B, lin.B)
    assert lin.sys.input_labels == ["q5_ref", "q7_ref"] and lin.sys.nstates == 20
    for ours, theirs in zip(lin.damp(), control.damp(lin.sys, doprint=False), strict=True):
        assert np.array_equal(ours, theirs)


def test_measured_period_of_a_sine() -> None:
    t = np.linspace(0, 10, 10001)
    assert measured_period(t, np.sin(2 * math.pi * t / 2.5 + 0.3)) == pytest.approx(2.5, rel=1e-6)
