"""The hierarchy of paper eqs. 5-10: Jacobians, invariants of controller.md, swing-axis modes."""

import mujoco
import numpy as np
import pytest

from workbench.analysis.validation import invariants, random_state
from workbench.control import HierarchicalController, TaskReference
from workbench.plant.model import NV, Q2, Plant
from workbench.plant.tasks import M1, Task1, rotvec


def _data(plant: Plant, q: np.ndarray, qdot: np.ndarray) -> mujoco.MjData:
    d = mujoco.MjData(plant.model)
    d.qpos[:], d.qvel[:] = q, qdot
    mujoco.mj_forward(plant.model, d)
    return d


def test_task1_jacobian_against_finite_differences(plant: Plant, controller, rng) -> None:
    """J1 rows against FD of y_e and of the rotation; the q1 row."""
    q, _ = random_state(plant, controller, seed=11)
    dq = rng.normal(size=NV)
    h = 1e-6
    task = controller.task1
    J1 = task.jacobian(_data(plant, q, np.zeros(NV)))
    ep = task.error(_data(plant, q + h * dq, np.zeros(NV)))
    em = task.error(_data(plant, q - h * dq, np.zeros(NV)))
    fd = (ep - em) / (2 * h)
    assert fd[0] == pytest.approx(J1[0] @ dq, abs=1e-8)
    assert fd[4] == pytest.approx(J1[4] @ dq, abs=1e-8)
    # orientation rows are the world angular velocity: compare with log(R+ R-^T) / 2h
    _, Rp = plant.ee_pose(_data(plant, q + h * dq, np.zeros(NV)))
    _, Rm = plant.ee_pose(_data(plant, q - h * dq, np.zeros(NV)))
    assert np.allclose(rotvec(Rp @ Rm.T) / (2 * h), J1[1:4] @ dq, atol=1e-8)


def test_task1_jacobian_dot_against_finite_differences(plant: Plant, controller) -> None:
    q, qdot = random_state(plant, controller, seed=12)
    h = 1e-6
    task = controller.task1
    Jd = task.jacobian_dot(_data(plant, q, qdot))
    fd = (task.jacobian(_data(plant, q + h * qdot, qdot)) - task.jacobian(_data(plant, q - h * qdot, qdot))) / (2 * h)
    assert np.allclose(Jd, fd, atol=1e-7)


def test_J_bar_dot(plant: Plant, controller) -> None:
    """The directional difference's first block equals mj_jacDot's analytic J1_dot, and the whole
    J_bar_dot matches J_bar's change along a short integrated trajectory."""
    q, qdot = random_state(plant, controller, seed=13)
    Jbd = controller.J_bar_dot(q, qdot)
    J1d = controller.task1.jacobian_dot(_data(plant, q, qdot))
    assert np.allclose(Jbd[:M1], J1d, atol=1e-7)
    # along a real trajectory through (q, qdot): q(t +- h) from MuJoCo's own integration
    m = plant.model
    h = 1e-4
    m2 = mujoco.MjModel.from_xml_path(str(__import__("workbench.plant").plant.default_model_path()))
    m2.opt.timestep = h
    m2.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m2)
    d.qpos[:], d.qvel[:] = q, qdot
    mujoco.mj_step(m2, d)
    q_plus = d.qpos.copy()
    d.qpos[:], d.qvel[:] = q, -qdot
    mujoco.mj_step(m2, d)
    q_minus = d.qpos.copy()
    fd = (controller.J_bar_at(q_plus) - controller.J_bar_at(q_minus)) / (2 * h)
    assert np.allclose(Jbd, fd, atol=2e-5 * np.abs(Jbd).max())
    assert m.nv == NV


def test_invariants(plant: Plant, controller) -> None:
    """controller.md: Lambda block-diagonal, M_dot - 2C skew, mu12 = -mu21^T, qdot^T tau_u = 0."""
    for seed in range(3):
        r = invariants(plant, controller, seed)
        assert r["lambda_offdiag_rel"] < 1e-12
        assert r["skew_residual"] < 1e-7
        assert r["mu_antisym_residual"] < 1e-6
        assert r["tau_u_power_residual"] < 1e-6


def test_lambda_dot_equals_mu_plus_mu_transpose(plant: Plant, controller) -> None:
    q, qdot = random_state(plant, controller, seed=21)
    h = 1e-6
    lam = [controller.decompose(_data(plant, q + s * h * qdot, qdot)).Lambda for s in (1, -1)]
    Lambda_dot = (lam[0] - lam[1]) / (2 * h)
    mu = controller.mu_matrix(_data(plant, q, qdot))
    assert np.allclose(Lambda_dot, mu + mu.T, atol=1e-6 * np.abs(Lambda_dot).max())


def test_decoupled_task_dynamics(plant: Plant, controller, rng) -> None:
    """Under tau = g + tau_u + J_bar^T F, Lambda v_dot + mu_ii v = F: the levels are decoupled."""
    q, qdot = random_state(plant, controller, seed=22)
    d = _data(plant, q, qdot)
    dec = controller.decompose(d)
    F = rng.normal(size=NV)
    Jd = controller.J_bar_dot(q, qdot)
    v = dec.J_bar @ qdot
    tau = plant.gravity(q) + controller.tau_u(dec, q, qdot, Jd, v) + dec.J_bar.T @ F
    qdd = np.linalg.solve(dec.M, tau - plant.bias(q, qdot) - plant.gravity(q))
    vdot = dec.J_bar @ qdd + Jd @ qdot
    mu = controller.mu_matrix(d)
    lhs = dec.Lambda @ vdot
    rhs = F - np.concatenate([mu[:M1, :M1] @ v[:M1], mu[M1:, M1:] @ v[M1:]])
    assert np.allclose(lhs, rhs, atol=1e-6 * np.abs(F).max())


@pytest.mark.parametrize("mode", ["passive", "paper"])
def test_swing_axis_modes(plant: Plant, mode: str) -> None:
    ctrl = HierarchicalController(plant, mode=mode)
    q, qdot = random_state(plant, ctrl, seed=31)
    out = ctrl.compute(_data(plant, q, qdot), TaskReference.elbows(0.4, -0.3))
    assert np.allclose(out.tau, out.g + out.tau_u + out.JbarT_F, atol=1e-12)
    if mode == "passive":
        assert out.tau[Q2] == 0.0
    else:  # the literal reading leaves a real torque on the swing axis
        assert abs(out.tau[Q2]) > 1e-3


def test_singular_jacobian_is_refused(plant: Plant) -> None:
    from workbench.control import SingularJacobian
    ctrl = HierarchicalController(plant, cond_limit=1e4)
    q = plant.home_q.copy()
    q[8] = 0.0  # q9 = 0: spherical wrist singular (controller.md, "singular wrist")
    q[7] = 0.0
    with pytest.raises(SingularJacobian):
        ctrl.compute(_data(plant, q, np.zeros(NV)), TaskReference.elbows(0, 0))


def test_task1_reference_is_the_home_pose(plant: Plant) -> None:
    ref = Task1.home_reference(plant)
    err = Task1(plant, ref).error(_data(plant, plant.home_q, np.zeros(NV)))
    assert np.allclose(err, 0, atol=1e-14)
