"""The hierarchical whole-body controller of paper section 3 (eqs. 5-10).

This is the clear implementation, written to read like the equations; it is the oracle
against which any faster implementation is tested.  Sources: the paper, section 3;
Dietrich & Ott, IEEE T-RO 36(1) 2020 (cross-coupling compensation); ``docs/controller.md``.

Two priority levels (n = 10, m1 = m2 = 5), so ``J_bar`` is square:

* ``Lambda1 = (J1 M^-1 J1^T)^-1``, ``J1^{M+} = M^-1 J1^T Lambda1``, ``N = I - J1^T J1^{M+T}``  (eq. 5)
* ``J_bar = [J1; J2 N^T]``, ``v = J_bar qdot``                                             (eqs. 6-7)
* ``Lambda = (J_bar M^-1 J_bar^T)^-1 = blockdiag(Lambda1, Lambda2)``                          (eq. 8)
* ``mu = Lambda (J_bar M^-1 C - J_bar_dot) J_bar^-1``                                       (eq. 8)
* ``tau = g + tau_u + J_bar^T F``, ``tau_u = J_bar^T [mu12 v2; mu21 v1]``                    (eq. 9)

Swing-axis modes (the q2 entry of task 2):

* ``passive`` (default): the q2 task force is chosen so that ``tau[q2] = 0`` exactly: no
  platform push on the swing axis ("minimal thrust", the honest baseline).
* ``paper``: the literal reading of section 4: ``F2[q2] = -(g2 + tau_u,2)``; the other task
  forces still leave a torque on q2, so the platform helps the swing.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import mujoco
import numpy as np

from workbench.control.types import (
    MODES,
    ControlOutput,
    Decomposition,
    Gains,
    Mode,
    SingularJacobian,
    TaskReference,
)
from workbench.plant.model import NV, Q2, Plant
from workbench.plant.tasks import M1, M2, Task1, Task1Reference, Task2


class HierarchicalController:
    """Two-level hierarchical impedance controller (paper eq. 9).

    Parameters
    ----------
    plant: the loaded plant.
    mode: ``passive`` or ``paper`` swing axis (see module docstring).
    projection: use the null-space projection ``N`` (False gives ``J_bar = [J1; J2]``, the
        unprojected baseline of the decoupling study).
    compensation: ``tau_u`` (cross-coupling, Dietrich & Ott) or ``none``.
    cond_limit: ``cond(J_bar)`` past which :class:`SingularJacobian` is raised.
    """

    def __init__(self, plant: Plant, mode: Mode = "passive", gains: Gains | None = None,
                 task1_ref: Task1Reference | None = None, projection: bool = True,
                 compensation: Literal["tau_u", "none"] = "tau_u", cond_limit: float = 1e4,
                 fd_step: float = 1e-6) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} is not one of {MODES}")
        self.plant = plant
        self.mode = mode
        self.gains = gains or Gains()
        self.task1 = Task1(plant, task1_ref or Task1.home_reference(plant))
        self.task2 = Task2()
        self.projection = projection
        self.compensation = compensation
        self.cond_limit = cond_limit
        self.fd_step = fd_step

    # ------------------------------------------------------------ eqs. 5-8
    def decompose(self, d: mujoco.MjData) -> Decomposition:
        """``N``, ``J_bar``, ``J_bar^-1``, ``Lambda`` at the configuration held in ``d``."""
        M = self.plant.mass_matrix(d)
        Minv = np.linalg.inv(M)
        J1 = self.task1.jacobian(d)
        J2 = self.task2.jacobian()
        Lambda1 = np.linalg.inv(J1 @ Minv @ J1.T)
        J1_Mp = Minv @ J1.T @ Lambda1  # J1^{M+}
        if self.projection:
            N = np.eye(NV) - J1.T @ J1_Mp.T  # eq. 5
        else:
            N = np.eye(NV)
        Jb2 = J2 @ N.T  # eq. 6
        J_bar = np.vstack([J1, Jb2])
        if self.projection:
            Lambda2 = np.linalg.inv(Jb2 @ Minv @ Jb2.T)
            J_bar_inv = np.hstack([J1_Mp, Minv @ Jb2.T @ Lambda2])
            Lambda = np.zeros((NV, NV))
            Lambda[:M1, :M1] = Lambda1
            Lambda[M1:, M1:] = Lambda2
        else:
            J_bar_inv = np.linalg.inv(J_bar)
            Lambda = np.linalg.inv(J_bar @ Minv @ J_bar.T)
            Lambda2 = Lambda[M1:, M1:]
        return Decomposition(M, Minv, J1, J2, N, J_bar, J_bar_inv, Lambda, Lambda1, Lambda2)

    def J_bar_at(self, q: np.ndarray) -> np.ndarray:
        """``J_bar(q)`` at any configuration (scratch data)."""
        d = self.plant.set_state(q, np.zeros(NV))
        return self.decompose(d).J_bar

    def J_bar_dot(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """``J_bar_dot`` by a central directional difference along ``qdot`` (controller.md)."""
        h = self.fd_step
        return (self.J_bar_at(q + h * qdot) - self.J_bar_at(q - h * qdot)) / (2.0 * h)

    def mu_product(self, dec: Decomposition, q: np.ndarray, qdot: np.ndarray,
                   J_bar_dot: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``mu w = Lambda (J_bar M^-1 C - J_bar_dot) J_bar^-1 w`` (eq. 8)."""
        x = dec.J_bar_inv @ w
        Cx = self.plant.coriolis_product(q, qdot, x)
        return dec.Lambda @ (dec.J_bar @ (dec.Minv @ Cx) - J_bar_dot @ x)

    def mu_matrix(self, d: mujoco.MjData,
                  J_bar_dot: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> np.ndarray:
        """The full ``mu`` (analysis and tests); ``J_bar_dot(q, qdot)`` defaults to :meth:`J_bar_dot`."""
        q, qdot = d.qpos.copy(), d.qvel.copy()
        dec = self.decompose(d)
        Jd = (self.J_bar_dot if J_bar_dot is None else J_bar_dot)(q, qdot)
        C = self.plant.coriolis_matrix(q, qdot)
        return dec.Lambda @ (dec.J_bar @ dec.Minv @ C - Jd) @ dec.J_bar_inv

    def tau_u(self, dec: Decomposition, q: np.ndarray, qdot: np.ndarray, J_bar_dot: np.ndarray,
              v: np.ndarray) -> np.ndarray:
        """Cross-coupling compensation ``tau_u = J_bar^T [mu12 v2; mu21 v1]`` (eq. 9)."""
        if self.compensation == "none":
            return np.zeros(NV)
        w2 = np.concatenate([np.zeros(M1), v[M1:]])
        w1 = np.concatenate([v[:M1], np.zeros(M2)])
        coupled = np.concatenate([self.mu_product(dec, q, qdot, J_bar_dot, w2)[:M1],
                                  self.mu_product(dec, q, qdot, J_bar_dot, w1)[M1:]])
        return dec.J_bar.T @ coupled

    # ------------------------------------------------------------ eq. 9
    def compute(self, d: mujoco.MjData, ref: TaskReference) -> ControlOutput:
        """Joint torque ``tau = g + tau_u + J_bar^T F`` at the state held in ``d``.

        ``d`` must hold consistent kinematics for its ``qpos``/``qvel`` (``mj_step1`` or
        :meth:`Plant.set_state`).  Raises :class:`SingularJacobian` past ``cond_limit``.
        """
        q, qdot = d.qpos.copy(), d.qvel.copy()
        e1 = self.task1.error(d)
        dec = self.decompose(d)
        cond = float(np.linalg.cond(dec.J_bar))
        if not np.isfinite(cond) or cond > self.cond_limit:
            raise SingularJacobian(f"cond(J_bar) = {cond:.3g} exceeds {self.cond_limit:.3g}")
        g = self.plant.gravity(q)
        Jd = self.J_bar_dot(q, qdot)
        v = dec.J_bar @ qdot
        tau_u = self.tau_u(dec, q, qdot, Jd, v)

        k1, c1 = self.gains.omega1 ** 2, 2.0 * self.gains.zeta * self.gains.omega1
        k2, c2 = self.gains.omega2 ** 2, 2.0 * self.gains.zeta * self.gains.omega2
        F1 = dec.Lambda1 @ (-k1 * e1 - c1 * v[:M1])
        x2 = self.task2.value(q)
        a2 = np.zeros(M2)
        a2[1:] = ref.qdd - k2 * (x2[1:] - ref.q) - c2 * (v[M1 + 1:] - ref.qd)
        F2 = dec.Lambda2 @ a2
        F = np.concatenate([F1, F2])
        base = g + tau_u + dec.J_bar.T @ F
        if self.mode == "passive":
            # Choose the free q2 acceleration a2[0] so that tau[q2] = 0 exactly.
            col = dec.J_bar[M1:, Q2] @ dec.Lambda2[:, 0]
            a0 = -base[Q2] / col
            F2 = F2 + dec.Lambda2[:, 0] * a0
        else:
            # Literal paper reading: F2[q2] cancels g2 and tau_u,2.
            F2[0] = -(g[Q2] + tau_u[Q2])
        F = np.concatenate([F1, F2])
        JbarT_F = dec.J_bar.T @ F
        tau = g + tau_u + JbarT_F
        if self.mode == "passive":
            tau[Q2] = 0.0  # exact zero (removes round-off of the solve above)
        J_u = self.plant.J_u(d)
        u_p = np.linalg.solve(J_u.T, tau[0:3])
        return ControlOutput(tau=tau, g=g, tau_u=tau_u, JbarT_F=JbarT_F, u_p=u_p, e1=e1, v=v,
                             F=F, cond=cond)

    @staticmethod
    def actuator_controls(out: ControlOutput) -> np.ndarray:
        """MuJoCo ``ctrl``: the platform wrench then the seven arm torques."""
        return np.concatenate([out.u_p, out.tau[3:]])

    def compute_ctrl(self, d: mujoco.MjData, ref: TaskReference, ctrl: np.ndarray) -> ControlOutput:
        """:meth:`compute`, also writing :meth:`actuator_controls` into ``ctrl`` (e.g. ``d.ctrl``).

        ``ctrl`` is written only when the state is accepted (unchanged when this raises).
        """
        out = self.compute(d, ref)
        ctrl[:] = self.actuator_controls(out)
        return out

    def reset(self) -> None:
        """Start of an episode: nothing to restart (this implementation keeps no state between calls)."""

