"""The energy-based pumping law (baselines/energy.py): its model, its sign, its limits, its regulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.energy import EnergyPumping, Governor, SoftTriangle
from workbench.analysis.metrics import episode_metrics
from workbench.plant.model import Q2
from workbench.references import Hold, make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode
from workbench.sim.trace import Trace


def run(q2_0: float, duration_s: float, reference=None, **scenario) -> tuple[Trace, Episode]:
    ep = Episode(Scenario(q2_0=q2_0, duration_s=duration_s, **scenario))
    return ep.run(reference if reference is not None else EnergyPumping(), "energy"), ep


def swing_energy(ref: EnergyPumping, q: np.ndarray, qdot: np.ndarray) -> float:
    """``E_s`` of the swing mode at one state (the law's own measurement)."""
    return ref.swing_energy(ref.swing_state(q, qdot)[1])


@pytest.fixture(scope="module")
def law() -> EnergyPumping:
    ref = EnergyPumping()
    ref.reset(Scenario())
    return ref


@pytest.fixture(scope="module")
def free_swing() -> Trace:
    """The arm held at home, a 0.2 rad swing: 2.5 periods."""
    return run(0.2, 6.0, Hold())[0]


# ---------------------------------------------------------------- the model of eqs. (1)-(3)
def test_model_period_matches_a_free_swing(law: EnergyPumping, free_swing: Trace) -> None:
    """``omega0^2 = K_00 / M_r00`` of the reduced model predicts the closed-loop swing period."""
    q2 = free_swing.q[:, Q2] - law.model.q_eq[Q2]
    up = np.nonzero((q2[:-1] < 0) & (q2[1:] >= 0))[0]
    t_up = free_swing.t[up] - q2[up] / (q2[up + 1] - q2[up]) * 1e-3  # interpolated crossings
    period = float(np.mean(np.diff(t_up)))
    # amplitude correction of a pendulum: T(theta) = T0 * 2 K(m) / pi, m = sin^2(theta/2)
    T_pred = 2 * math.pi / law.frequency(2 * math.sin(0.1))
    assert period == pytest.approx(T_pred, rel=5e-3)


def test_swing_energy_is_invariant_and_equals_the_recorded_energy(law: EnergyPumping, free_swing: Trace) -> None:
    """On a free swing with the arm at home ``E_s`` is constant and equals ``T + V - V_eq``."""
    Es = np.array([swing_energy(law, q, qd) for q, qd in zip(free_swing.q[::50], free_swing.qdot[::50], strict=True)])
    assert np.ptp(Es) < 0.01 * Es.mean()
    assert Es.mean() == pytest.approx(float(free_swing.energy.mean()), rel=0.02)


def test_both_elbows_pump_in_the_same_direction_and_the_lever_is_a_small_difference(law: EnergyPumping) -> None:
    m = law.model
    assert np.all(m.b < 0) and np.all(law.direction == 1)  # momentum exchange beats the CoM shift
    momentum, com = m.omega0 ** 2 * np.abs(m.M0j), np.abs(m.K0j)
    assert np.all(np.abs(m.b) < 0.5 * np.minimum(momentum, com))


# ---------------------------------------------------------------- the sign, from energy
def test_energy_rises_from_q2_0_0p1_and_the_reversed_sign_brakes() -> None:
    duration = 5.0  # two swing periods
    pump, _ = run(0.1, duration)
    brake, _ = run(0.1, duration, EnergyPumping(sign=-1))
    probe = EnergyPumping()
    probe.reset(Scenario())
    E0 = swing_energy(probe, pump.q[0], pump.qdot[0])
    E_pump = swing_energy(probe, pump.q[-1], pump.qdot[-1])
    E_brake = swing_energy(probe, brake.q[-1], brake.qdot[-1])
    assert E_pump > 3.0 * E0
    assert E_brake < 0.5 * E0
    # the recorded energy agrees over the last period (it also holds the arm's own energy)
    last = pump.t > duration - 2.5
    assert pump.energy[last].mean() > 3.0 * pump.energy[0]
    assert np.abs(pump.q[-2500:, Q2]).max() > np.abs(brake.q[-2500:, Q2]).max() + 0.1


def test_start_up_excitation_swings_up_from_rest() -> None:
    """From q2_0 = 0 (no phase, qdot2 = 0) the free-running oscillator still pumps."""
    trace, _ = run(0.0, 5.0)
    probe = EnergyPumping()
    probe.reset(Scenario())
    E0 = swing_energy(probe, trace.q[0], trace.qdot[0])
    E_end = swing_energy(probe, trace.q[-1], trace.qdot[-1])
    E_01 = probe.swing_energy(2 * math.sin(0.05))  # a 0.1 rad swing
    assert E0 < 1e-3 * E_01
    assert E_end > 2.0 * E_01
    assert np.abs(trace.q[:, Q2]).max() > 0.15


# ---------------------------------------------------------------- limits and saturation
def test_commands_respect_bounds_rate_acceleration_and_are_consistent() -> None:
    """Under tight scenario limits the reference stays inside them by itself (the limiter idles)."""
    sc = {"ref_min": -0.4, "ref_max": 0.6, "rate_limit": 0.8}
    ref = EnergyPumping(accel_limit=10.0)
    trace, ep = run(0.1, 5.0, ref, **sc)
    assert trace.status == "ok"
    assert np.array_equal(trace.ref_raw, trace.ref)  # never clamped nor rate-limited by the workbench
    assert trace.ref_raw.min() >= -0.4 and trace.ref_raw.max() <= 0.6
    assert np.abs(np.diff(trace.ref_raw, axis=0)).max() <= 0.8e-3
    # replay the recorded states: qd and qdd are bounded and are the derivatives of q
    replay = EnergyPumping(accel_limit=10.0)
    replay.reset(ep.scenario)
    out = [replay(t, q, qd) for t, q, qd in zip(trace.t, trace.q, trace.qdot, strict=True)]
    Q = np.array([o["q"] for o in out])
    QD = np.array([o["qd"] for o in out])
    QDD = np.array([o["qdd"] for o in out])
    assert np.allclose(Q, trace.ref_raw)
    assert np.abs(QD).max() <= 0.8 and np.abs(QDD).max() <= 10.0 + 1e-9
    assert np.allclose(np.diff(Q, axis=0) / 1e-3, QD[1:], atol=1e-9)
    assert np.allclose(np.diff(QD, axis=0) / 1e-3, QDD[1:], atol=1e-6)
    assert -1.0 <= replay.level <= 1.0


def test_energy_saturation_bounds_the_amplitude(law: EnergyPumping) -> None:
    """Far below the target the level saturates at 1: the amplitude is ``v R / Omega``, no more."""
    ref = EnergyPumping(level_tau_s=0.0)
    ref.reset(Scenario())
    q = ref.model.q_eq.copy()
    q[Q2] += 0.2
    for k in range(3000):
        ref(k * 1e-3, q, np.zeros_like(q))
        assert ref.last["level"] == 1.0
        assert abs(ref.last["gain"]) <= ref.speed_fraction * ref.rate / ref.last["Omega"] + 1e-12
    q[Q2] = ref.model.q_eq[Q2] + 1.4  # far above the target: full braking
    ref(3.0, q, np.zeros_like(q))
    assert ref.last["level"] == -1.0


def test_regulates_near_a_lower_target() -> None:
    """With a 0.3 rad target the swing settles there instead of being pumped on."""
    target = 0.3
    ref = EnergyPumping(target_amplitude_rad=target)
    trace, _ = run(0.1, 15.0, ref)
    late = trace.t > 10.0
    peak_late = np.abs(trace.q[late, Q2] - ref.model.q_eq[Q2]).max()
    assert peak_late == pytest.approx(target, abs=0.03)
    assert np.abs(trace.q[:, Q2]).max() < target + 0.06  # overshoot bounded
    assert swing_energy(ref, trace.q[-1], trace.qdot[-1]) == pytest.approx(ref.E_target, rel=0.1)


# ---------------------------------------------------------------- pieces
def test_soft_triangle_derivatives_and_limits() -> None:
    h = 1e-6
    for kappa in (0.0, 2.0, 8.0, 20.0):
        w = SoftTriangle(kappa)
        psi = np.linspace(-3, 3, 13)
        for p in psi:
            assert (w(p + h) - w(p - h)) / (2 * h) == pytest.approx(w.slope(p), abs=1e-6)
            assert (w.slope(p + h) - w.slope(p - h)) / (2 * h) == pytest.approx(w.curvature(p), abs=1e-4)
        ideal = np.tanh(kappa * np.cos(psi)) / math.tanh(kappa) if kappa else np.cos(psi)
        assert np.allclose([w.slope(p) for p in psi], ideal, atol=1e-3)
        assert max(abs(w.slope(p)) for p in np.linspace(0, 2 * np.pi, 101)) <= 1.0 + 1e-3
    assert SoftTriangle(0.0).peak == pytest.approx(1.0)
    assert SoftTriangle(20.0).peak == pytest.approx(math.pi / 2, rel=0.03)  # towards the triangle


def test_governor_tracks_without_lag_and_catches_up_within_limits() -> None:
    g = Governor(np.zeros(1), v_max=1.0, a_max=5.0, omega=12.0)
    w, a = 2.0, 0.4  # feasible: a w = 0.8 < 1, a w^2 = 1.6 < 5
    err = []
    for k in range(6000):
        t = k * 1e-3
        r, rd, rdd = g.step(np.array([a * math.sin(w * t) + 0.3]), np.array([a * w * math.cos(w * t)]),
                            np.array([-a * w * w * math.sin(w * t)]), 1e-3)
        assert abs(rd[0]) <= 1.0 + 1e-12 and abs(rdd[0]) <= 5.0 + 1e-9
        err.append(abs(r[0] - a * math.sin(w * (t + 1e-3)) - 0.3))
    assert max(err[-2000:]) < 1e-3  # caught up with the offset step, then no lag


def test_deterministic_and_reset_reproduces() -> None:
    ref = EnergyPumping()
    a, ep = run(0.05, 2.0, ref)
    b = ep.run(ref, "energy")  # same instance, reset by the episode
    c, _ = run(0.05, 2.0, make("energy"))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.ref_raw, b.ref_raw)
    assert np.array_equal(a.q, c.q)


def test_options_are_validated() -> None:
    for bad in ({"speed_fraction": 0.0}, {"sign": 0.5}, {"weights": (0, 0)}, {"energy": "kinetic"},
                {"target_amplitude_rad": 4.0}, {"accel_limit": 0.0}):
        with pytest.raises(ValueError):
            EnergyPumping(**bad)
    with pytest.raises(RuntimeError, match="reset"):
        EnergyPumping()(0.0, np.zeros(10), np.zeros(10))


# ---------------------------------------------------------------- the goals (3 x 15 s episodes)
@pytest.mark.parametrize("q2_0, peak_goal", [(0.1, 0.8), (0.0, 0.5), (-0.05, 0.5)])
def test_goals_15s(q2_0: float, peak_goal: float) -> None:
    trace, ep = run(q2_0, 15.0)
    m = episode_metrics(trace, ep.scenario, "energy", ep.plant.dt)
    assert m.status == "ok"
    assert m.peak_q2_rad >= peak_goal
    assert m.task1.y_e_max_mm <= 0.5
    assert m.task1.orientation_max_mrad <= 2.0
    assert m.task1.yaw_max_mrad <= 2.0
    assert m.limits.torque_peak_ratio <= 1.0
    assert m.energy_gain_J > 0.0
    assert np.array_equal(trace.ref_raw, trace.ref)
