"""The energy pumping law (baselines/energy.py, docs/energy_law.md): its model, its sign, its limits, its goals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.energy import EnergyPumping, pendulum_frequency
from workbench.analysis.metrics import episode_metrics
from workbench.plant.model import KINOVA_SPEED_LIMIT, KINOVA_TORQUE_LIMIT, Q2, Q5, Q7
from workbench.references import Hold, make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode
from workbench.sim.trace import Trace


def run(q2_0: float, duration_s: float, reference=None, **scenario) -> tuple[Trace, Episode]:
    ep = Episode(Scenario(q2_0=q2_0, duration_s=duration_s, **scenario))
    return ep.run(reference if reference is not None else EnergyPumping(), "energy"), ep


@pytest.fixture(scope="module")
def law() -> EnergyPumping:
    ref = EnergyPumping()
    ref.reset(Scenario())
    return ref


def swing_amplitude(law: EnergyPumping, trace: Trace, last_s: float = 2.5) -> float:
    """Largest ``|q2 - q2_eq|`` over the trace's last ``last_s`` seconds (a swing period)."""
    late = trace.t > trace.t[-1] - last_s
    return float(np.abs(trace.q[late, Q2] - law.model.q_eq[Q2]).max())


def swing_rho(trace: Trace, k: int) -> float:
    """The swing mode's amplitude ``rho`` (docs/energy_law.md, 3) at step ``k``, as the law measures it."""
    probe = EnergyPumping()
    probe.reset(Scenario())
    probe(trace.t[k], trace.q[k], trace.qdot[k])
    return probe.last["rho"]


# ---------------------------------------------------------------- the model (docs/energy_law.md, 1-2)
def test_both_elbows_pump_in_the_same_direction_and_the_lever_is_a_small_difference(law: EnergyPumping) -> None:
    m = law.model
    assert np.all(m.b < 0) and law.d5 == law.d7 == 1.0  # momentum exchange beats the CoM shift
    momentum, com = m.omega0 ** 2 * np.abs(m.M0j), np.abs(m.K0j)
    assert np.all(np.abs(m.b) < 0.5 * np.minimum(momentum, com))


def test_pendulum_frequency_predicts_a_free_swing(law: EnergyPumping) -> None:
    """``W(theta)`` of the reduced model predicts the closed-loop period of a 0.2 rad swing (arm at home)."""
    trace, _ = run(0.2, 6.0, Hold())
    q2 = trace.q[:, Q2] - law.model.q_eq[Q2]
    up = np.nonzero((q2[:-1] < 0) & (q2[1:] >= 0))[0]
    t_up = trace.t[up] - q2[up] / (q2[up + 1] - q2[up]) * 1e-3  # interpolated crossings
    period = float(np.mean(np.diff(t_up)))
    assert period == pytest.approx(2 * math.pi / pendulum_frequency(law.model.omega0, 0.2), rel=5e-3)
    # the series of K(m) against its definition, by quadrature
    for theta in (0.1, 0.8, 1.5):
        m = math.sin(theta / 2) ** 2
        phi = np.linspace(0.0, math.pi / 2, 20001)
        K = float(np.trapezoid(1.0 / np.sqrt(1.0 - m * np.sin(phi) ** 2), phi))
        assert pendulum_frequency(1.0, theta) == pytest.approx(math.pi / (2 * K), rel=1e-4)


# ---------------------------------------------------------------- the sign, from energy
def test_energy_rises_and_the_reversed_sign_brakes(law: EnergyPumping) -> None:
    duration = 5.0  # two swing periods
    pump, _ = run(0.2, duration)
    brake, _ = run(0.2, duration, EnergyPumping(sign=-1))
    # the swing mode's amplitude rho (q2 itself also carries the elbows' -lambda . alpha)
    rho0, rho_pump, rho_brake = (swing_rho(tr, k) for tr, k in ((pump, 0), (pump, -1), (brake, -1)))
    assert rho_pump > 1.5 * rho0 and rho_brake < 0.5 * rho0
    assert pump.energy[-1] > 2.0 * pump.energy[0]


def test_swings_up_from_rest(law: EnergyPumping) -> None:
    """From q2_0 = 0 (no swing, no phase) the law still pumps."""
    trace, _ = run(0.0, 5.0)
    assert abs(trace.q[0, Q2] - law.model.q_eq[Q2]) < 1e-3
    assert swing_amplitude(law, trace) > 0.15


# ---------------------------------------------------------------- limits
def test_the_shaped_commands_keep_bounds_rate_and_acceleration() -> None:
    """The law commands targets; what the controller gets is inside the scenario's limits."""
    sc = {"ref_min": -0.4, "ref_max": 0.6, "rate_limit": 0.8, "accel_limit": 6.0}
    trace, _ = run(0.1, 5.0, **sc)
    assert trace.status == "ok"
    assert trace.ref.min() >= -0.4 - 1e-12 and trace.ref.max() <= 0.6 + 1e-12
    v = np.diff(trace.ref, axis=0) / 1e-3
    assert np.abs(v).max() <= 0.8 + 1e-9
    assert np.abs(np.diff(v, axis=0) / 1e-3).max() <= 6.0 + 1e-6
    assert np.abs(trace.q[:, [Q5, Q7]] - trace.ref).max() < 0.01  # the controller follows them


def test_hardware_profile_keeps_every_kinova_limit() -> None:
    """Under --limits hardware the wrist's counter-rotation stays inside its speed limit."""
    trace, ep = run(0.1, 15.0, limits="hardware")
    arm_speed = np.abs(trace.qdot[:, 3:]) / KINOVA_SPEED_LIMIT
    arm_torque = np.abs(trace.tau[:, 3:]) / KINOVA_TORQUE_LIMIT
    assert trace.status == "ok" and arm_speed.max() <= 1.0 and arm_torque.max() <= 1.0
    paper, _ = run(0.1, 15.0)
    assert (np.abs(paper.qdot[:, 3:]) / KINOVA_SPEED_LIMIT).max() > 1.5  # the paper profile does not


def test_regulates_near_a_lower_target(law: EnergyPumping) -> None:
    """With a 0.3 rad target the swing mode's amplitude ``rho`` settles there (pump below, brake above)."""
    ref = EnergyPumping(target_amplitude_rad=0.3)
    trace, ep = run(0.1, 15.0, ref)
    probe = EnergyPumping()
    probe.reset(ep.scenario)
    late = np.nonzero(trace.t > 10.0)[0][::25]
    rho = [(probe(trace.t[k], trace.q[k], trace.qdot[k]), probe.last["rho"])[1] for k in late]
    assert np.mean(rho) == pytest.approx(0.3, rel=0.1) and max(rho) < 0.36
    free, _ = run(0.1, 15.0)
    assert swing_amplitude(law, trace, last_s=5.0) < 0.7 * swing_amplitude(law, free, last_s=5.0)


def test_the_final_shot_adds_the_elbows_to_the_swing(law: EnergyPumping) -> None:
    """At the final extreme the elbows sit at the bound whose sign adds ``-lambda . alpha`` to ``|q2|``."""
    trace, _ = run(0.1, 15.0)
    k = int(np.argmax(np.abs(trace.q[:, Q2])))
    assert trace.t[k] > 13.0  # the peak is the final extreme
    alpha = trace.q[k, [Q5, Q7]] - law.model.q_eq[[Q5, Q7]]
    assert np.all(np.sign(-law.model.lam * alpha) == np.sign(trace.q[k, Q2]))
    assert np.all(np.abs(trace.ref[k]) > 0.9)  # at (or braking into) the bound


# ---------------------------------------------------------------- protocol
def test_deterministic_and_reset_reproduces() -> None:
    ref = EnergyPumping()
    a, ep = run(0.05, 2.0, ref)
    b = ep.run(ref, "energy")  # same instance, reset by the episode
    c, _ = run(0.05, 2.0, make("energy"))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.ref_raw, b.ref_raw)
    assert np.array_equal(a.q, c.q)


def test_options_are_validated() -> None:
    for bad in ({"phase_deg": 400.0}, {"sign": 0.5}, {"final_lead": -1.0}, {"target_amplitude_rad": 4.0},
                {"target_amplitude_rad": "1"}, {"rate_hz": 0.0}):
        with pytest.raises(ValueError):
            EnergyPumping(**bad)
    with pytest.raises(RuntimeError, match="reset"):
        EnergyPumping()(0.0, np.zeros(10), np.zeros(10))


# ---------------------------------------------------------------- the goals: against the optimum
@pytest.mark.parametrize("limits", ["paper", "hardware"])
@pytest.mark.parametrize("q2_0", [0.1, 0.0, -0.05])
def test_reaches_90_percent_of_the_optimum(q2_0: float, limits: str) -> None:
    """The optimality gap, measured against the trajectory optimisation's replay on the same plant."""
    trace, ep = run(q2_0, 15.0, limits=limits)
    optimum = ep.run(make("trajopt"), "trajopt")
    m = episode_metrics(trace, ep.scenario, "energy", ep.plant.dt)
    opt = episode_metrics(optimum, ep.scenario, "trajopt", ep.plant.dt)
    assert m.status == opt.status == "ok"
    assert m.peak_q2_rad >= 0.9 * opt.peak_q2_rad
    assert m.task1.y_e_max_mm < 0.5 and m.task1.orientation_max_mrad < 2.0
    assert m.limits.saturated_fraction == 0.0
