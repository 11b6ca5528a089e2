"""The plant (:mod:`workbench.plant.model`): masses, the dynamics quantities of eq. (2), kinematics and actuators."""

import mujoco
import numpy as np
import pytest

from workbench.analysis.validation import M_dot, random_state
from workbench.plant.model import NV, Q2, Q9, Plant
from workbench.references import Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

# plant.md: cable 0.3 kg, platform 4.0 kg, Kinova link table masses (sum 8.19 kg, paper 8.2 kg)
LINK_MASSES = [1.697, 1.3773, 1.1636, 1.1636, 0.9302, 0.6781, 0.6781, 0.5]


def test_masses_add_up(plant: Plant) -> None:
    assert plant.arm_mass() == pytest.approx(sum(LINK_MASSES), abs=1e-12)
    assert plant.arm_mass() == pytest.approx(8.2, abs=0.02)
    assert plant.total_mass() == pytest.approx(0.3 + 4.0 + sum(LINK_MASSES), abs=1e-12)


def test_geometry_conventions(plant: Plant) -> None:
    d = plant.set_state(plant.home_q, np.zeros(NV))
    m = plant.model
    # q2 about +y, q5/q7/q9... q5 and q7 about world -y at home (controller.md "traps")
    assert np.allclose(d.xaxis[m.joint("q2").id], [0, 1, 0])
    assert np.allclose(d.xaxis[m.joint("q5").id], [0, -1, 0], atol=1e-12)
    assert np.allclose(d.xaxis[m.joint("q7").id], [0, -1, 0], atol=1e-12)
    # cable: platform 1.0 m below the pivot; timestep 1 ms; contacts off
    assert np.linalg.norm(d.xpos[m.body("platform").id] - plant.pivot()) == pytest.approx(1.0)
    assert plant.dt == 1e-3
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    # home keeps the wrist bent out of the swing plane: q9 far from its singular zero
    assert abs(plant.home_q[Q9]) > 1.0


def test_mass_matrix_symmetric_positive_definite(plant: Plant, rng) -> None:
    for _ in range(5):
        M = plant.mass_matrix_at(rng.uniform(-1, 1, NV))
        assert np.allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 0


def test_gravity_is_gradient_of_potential(plant: Plant, rng) -> None:
    q = rng.uniform(-1, 1, NV)
    h = 1e-6
    grad = np.array([(plant.potential_energy(q + h * e) - plant.potential_energy(q - h * e)) / (2 * h)
                     for e in np.eye(NV)])
    assert np.allclose(plant.gravity(q), grad, rtol=1e-7, atol=1e-7)


def test_coriolis_matrix_christoffel(plant: Plant, controller, rng) -> None:
    q, qdot = random_state(plant, controller, seed=3)
    C = plant.coriolis_matrix(q, qdot)
    # C qdot = c (the bias); c is quadratic in qdot
    assert np.allclose(C @ qdot, plant.bias(q, qdot), atol=1e-10)
    assert np.allclose(plant.bias(q, 2 * qdot), 4 * plant.bias(q, qdot), atol=1e-9)
    # Christoffel consistency: M_dot - 2C skew-symmetric
    S = M_dot(plant, q, qdot) - 2 * C
    assert np.linalg.norm(S + S.T) < 1e-7 * np.linalg.norm(S)
    # and M_dot = C + C^T
    assert np.allclose(M_dot(plant, q, qdot), C + C.T, atol=1e-7)


def test_ee_jacobians_against_finite_differences(plant: Plant, rng) -> None:
    q = plant.home_q + rng.uniform(-0.3, 0.3, NV)
    dq = rng.normal(size=NV)
    h = 1e-6
    d = plant.set_state(q, np.zeros(NV))
    jp, jr = plant.ee_jacobian(d)
    p0, R0 = plant.ee_pose(d)
    pp, Rp = plant.ee_pose(plant.set_state(q + h * dq, np.zeros(NV)))
    pm, Rm = plant.ee_pose(plant.set_state(q - h * dq, np.zeros(NV)))
    assert np.allclose(jp @ dq, (pp - pm) / (2 * h), atol=1e-8)
    W = (Rp - Rm) / (2 * h) @ R0.T  # skew(omega)
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    assert np.allclose(jr @ dq, omega, atol=1e-8)


def test_actuators_deliver_commanded_torque(plant: Plant, controller, rng) -> None:
    """Below the limits qfrc_actuator is the command: tau_p = J_u^T u_p (eq. 1), the arm's torques as given."""
    m = plant.model
    d = mujoco.MjData(m)
    q, qdot = random_state(plant, controller, seed=5)
    d.qpos[:], d.qvel[:] = q, qdot
    mujoco.mj_forward(m, d)
    # unsaturated by construction: every control strictly inside its actuator's force range
    lim = plant.platform_limits
    u_p = rng.uniform(-0.9, 0.9, 3) * [lim.force_N, lim.force_N, lim.torque_Nm]
    tau_arm = rng.uniform(-0.9, 0.9, 7) * plant.torque_limit
    assert np.all(np.abs(np.r_[u_p, tau_arm]) < m.actuator_forcerange[:, 1])
    d.ctrl[:3], d.ctrl[3:] = u_p, tau_arm
    mujoco.mj_forward(m, d)
    J_u = plant.J_u(d)
    assert np.allclose(d.qfrc_actuator, np.r_[J_u.T @ u_p, tau_arm], atol=1e-12)
    # saturation at Kinova's limits
    d.ctrl[3:] = 100.0
    mujoco.mj_forward(m, d)
    assert np.allclose(d.qfrc_actuator[3:], [39, 39, 39, 39, 9, 9, 9])


def test_swing_axis_is_the_passive_pendulum(plant: Plant, controller, episode: Episode) -> None:
    """q2 is unactuated: no arm motor has a moment on it, the (passive-mode) closed loop delivers no
    generalised force on it, and its energy changes only by the work of the other joints."""
    m = plant.model
    for seed in range(5):  # wherever the plant is
        d = plant.set_state(*random_state(plant, controller, seed=seed))
        mujoco.mj_fwdActuation(m, d)
        moment = plant.actuator_moment(d)
        # the arm's seven motors act on their own joints only; only the platform wrench (through
        # J_u, eq. 1) has leverage on q2, and passive mode chooses it so that tau[q2] = 0
        assert np.array_equal(moment[3:], np.eye(NV)[3:])
        assert np.array_equal(moment[:3, 3:], np.zeros((3, NV - 3)))
    sc = Scenario(q2_0=0.1, duration_s=4.0)
    tr = Episode(sc, episode.plant, episode.controller).run(Sine(), "sine")
    assert tr.status == "ok"
    assert np.abs(tr.tau_applied[:, Q2]).max() < 1e-9  # [N m]: round-off of u_p = J_u^-T tau_p at most
    # Energy balance E(t_k) - E(0) = sum of tau_applied . qdot dt over the actuated joints (q2 left out: if
    # anything acted on q2, or dissipated, the balance would miss it).  The trace's tau_applied acts over
    # [t_k, t_k+1); with the trapezoidal velocity the Euler step's balance is exact to O(dt^2) per step,
    # so O(dt) of the gross work over the episode: 1e-3 of it (dt = 1 ms times 1/s) bounds that with a
    # margin of ten (the residual is ~1e-4 of it); the work itself is ~100 times the bound.
    actuated = [j for j in range(NV) if j != Q2]
    v_mid = (tr.qdot[:-1] + tr.qdot[1:]) / 2
    work = np.sum(tr.tau_applied[:-1, actuated] * v_mid[:, actuated], axis=1) * plant.dt
    tol = 1e-3 * np.abs(work).sum()
    assert abs(work.sum()) > 100 * tol
    assert np.abs((tr.energy[1:] - tr.energy[0]) - np.cumsum(work)).max() < tol
