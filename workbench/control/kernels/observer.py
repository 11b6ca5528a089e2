"""The disturbance observer's kernel: estimate what the model misses, compensate it, predict the motion.

Runs right after :func:`~workbench.control.kernels.hierarchy.control` at the same state, on the
quantities that call left in its workspace (``M`` and its Cholesky factor, ``g``, ``C qdot``,
``J_bar``, ``Lambda2``).  Equations and sources: ``docs/observer.md``.

* **Generalized-momentum observer** (De Luca & Mattone, ICRA 2003; Haddadin, De Luca &
  Albu-Schaeffer, IEEE T-RO 33(6) 2017), in the discrete time of MuJoCo's semi-implicit Euler
  step: the nominal model says ``M_k (qdot_{k+1} - qdot_k) / dt = tau_k - C_k qdot_k - g_k``
  exactly, so the residual ``d_k = M_k (qdot_{k+1} - qdot_k) / dt - tau_k + C_k qdot_k + g_k``
  is the generalized force the model missed during step ``k`` (``tau_k`` what the actuators
  deliver: the command clipped at their force ranges).  The estimate is its first-order filter,
  ``r_{k+1} = r_k + a (d_k - r_k)``, ``a = 1 - exp(-K_O dt)``: the momentum observer's
  ``r_dot = K_O (tau_ext - r)`` sampled exactly.
* **Compensation** in the actuated directions, the swing axis left free: ``tau -= r`` and, in
  ``passive`` mode, the free q2 acceleration of task 2 taken up again so that ``tau[q2] = 0``
  exactly (``F2 += Lambda2[:, 0] a0``, as the hierarchy kernel does for gravity): task 1 sees the
  estimate subtracted, the swing sees its disturbance as the passive axis it is.
* **Predicted acceleration** ``qddot = M^-1 (tau - C qdot - g + r)``, what a state estimate
  (:class:`~workbench.control.robust.StateEstimate`) integrates to predict the next state.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from workbench.control.kernels.hierarchy import actuator_controls, control
from workbench.control.kernels.linalg import solve_vec
from workbench.control.layout import (
    JIT,
    O_CTRL,
    O_G,
    O_TAU,
    O_UP,
    P_LIMIT,
    P_PASSIVE,
    S_GJ,
    S_JB,
    S_L,
    S_LAM2,
    S_M,
)
from workbench.plant.model import NV, Q2
from workbench.plant.tasks import M1, M2

# ---- the observer's state vector (floats): its layout
B_R = 0  # nv: the disturbance estimate r (generalized forces the model misses) [N m or N]
B_W = B_R + NV  # nv: the step's known part of the residual, -M qdot / dt - tau + C qdot + g
B_M = B_W + NV  # nv * nv: M of the last step (row-major)
B_ACC = B_M + NV * NV  # nv: the predicted acceleration M^-1 (tau - C qdot - g + r)
B_TAU = B_ACC + NV  # nv: the generalized force the actuators deliver (command clipped at their ranges)
B_PRIMED = B_TAU + NV  # 1.0 once a step has been seen (the residual needs two)
B_GAIN = B_PRIMED + 1  # a = 1 - exp(-K_O dt); 0 turns the estimate (and the compensation) off
B_INVDT = B_GAIN + 1  # 1 / dt
B_LO = B_INVDT + 1  # nu: the actuators' lower force limits (-inf where unlimited)
B_HI = B_LO + NV  # nu: upper limits
B_WORK = B_HI + NV  # nv: workspace
B_LAG = B_WORK + NV  # the latency assumed between a command and its torque, in steps (0 .. LAG_MAX)
B_STEP = B_LAG + 1  # steps seen since the reset (the FIFO's position)
B_FIFO = B_STEP + 1  # (LAG_MAX + 1) x nv: the delivered torques of the last steps, by step modulo LAG + 1
#: the largest latency the observer can assume [steps]
LAG_MAX = 50
B_POLES = B_FIFO + (LAG_MAX + 1) * NV  # nv: each dof's a_i = 1 - exp(-K_i dt) (B_GAIN: their largest)
B_LEN = B_POLES + NV


@njit(**JIT)
def compensate(qvel: np.ndarray, act_moment: np.ndarray, act_rowadr: np.ndarray, act_colind: np.ndarray,
               act_rownnz: np.ndarray, params: np.ndarray, W2: np.ndarray, cx1: np.ndarray, cx2: np.ndarray,
               out: np.ndarray, obs: np.ndarray) -> None:
    """The observer's step after :func:`control` (its workspace and ``out`` as that call left them).

    Updates the estimate ``r`` from the residual of the previous step, compensates it in ``out``
    (``tau``, ``u_p``, the controls), then stores this step's known part of the residual and the
    predicted acceleration.  ``cx1 + cx2 = C(q, qdot) qdot`` (the hierarchy kernel's velocity
    products of ``J_bar^-1 [v1; 0]`` and ``J_bar^-1 [0; v2]``, which sum to ``qdot``).
    """
    nv = NV
    M, L, Jb, Lam2 = W2[S_M], W2[S_L], W2[S_JB], W2[S_LAM2]
    r = obs[B_R:B_R + nv]
    w = obs[B_W:B_W + nv]
    acc = obs[B_ACC:B_ACC + nv]
    tau_a = obs[B_TAU:B_TAU + nv]
    work = obs[B_WORK:B_WORK + nv]
    a = obs[B_GAIN]
    inv_dt = obs[B_INVDT]
    tau = out[O_TAU:O_TAU + nv]
    g = out[O_G:O_G + nv]
    u_p = out[O_UP:O_UP + 3]
    ctrl = out[O_CTRL:O_CTRL + nv]

    # ---- the residual of the step that led here, filtered into r
    if obs[B_PRIMED] != 0.0 and a != 0.0:
        for i in range(nv):
            s = w[i]
            for j in range(nv):
                s += obs[B_M + nv * i + j] * qvel[j] * inv_dt
            r[i] += obs[B_POLES + i] * (s - r[i])

    # ---- compensation: tau -= r, the swing axis kept free
    if a != 0.0:
        for i in range(nv):
            tau[i] -= r[i]
        if params[P_PASSIVE] != 0.0:  # F2 += Lambda2[:, 0] a0 with a0 such that tau[q2] = 0 again
            col = 0.0
            for k in range(M2):
                col += Jb[M1 + k, Q2] * Lam2[k, 0]
            a0 = -tau[Q2] / col
            for k in range(M2):
                f = Lam2[k, 0] * a0
                for j in range(nv):
                    tau[j] += Jb[M1 + k, j] * f
            tau[Q2] = 0.0
        # u_p = J_u^-T tau[0:3] (eq. 1) and the controls, in the hierarchy's scratch (free once it returned)
        actuator_controls(act_moment, act_rowadr, act_colind, act_rownnz, tau, W2[S_GJ], u_p, ctrl)

    # ---- what the actuators deliver: tau_a = sum over actuators of moment * clip(ctrl), as commanded
    # ``lag`` steps ago where a latency is assumed (until then: the first command, as the plant holds it)
    for j in range(nv):
        tau_a[j] = 0.0
    for i in range(nv):
        f = min(max(ctrl[i], obs[B_LO + i]), obs[B_HI + i])
        adr = act_rowadr[i]
        for k in range(act_rownnz[i]):
            tau_a[act_colind[adr + k]] += act_moment[adr + k] * f
    lag = int(obs[B_LAG])
    if lag > 0:
        n = lag + 1
        step = int(obs[B_STEP])
        if step == 0:
            for s_ in range(n):
                for j in range(nv):
                    obs[B_FIFO + s_ * nv + j] = tau_a[j]
        slot = B_FIFO + (step % n) * nv
        old = B_FIFO + ((step + 1) % n) * nv  # commanded lag steps ago
        for j in range(nv):
            obs[slot + j] = tau_a[j]
        for j in range(nv):
            tau_a[j] = obs[old + j]
        obs[B_STEP] = step + 1

    # ---- this step's known part of the next residual, and M, kept for the next call
    for i in range(nv):
        s = 0.0
        for j in range(nv):
            m = M[i, j]
            obs[B_M + nv * i + j] = m
            s += m * qvel[j]
        w[i] = -s * inv_dt - tau_a[i] + cx1[i] + cx2[i] + g[i]
    obs[B_PRIMED] = 1.0

    # ---- predicted acceleration M^-1 (tau_a - C qdot - g + r)
    for i in range(nv):
        work[i] = tau_a[i] - cx1[i] - cx2[i] - g[i] + r[i]
    solve_vec(L, nv, work, acc)


@njit(**JIT)
def control_observed(qpos: np.ndarray, qvel: np.ndarray, cdof: np.ndarray, cinert: np.ndarray, crb: np.ndarray,
                     subtree_com: np.ndarray, site_xpos: np.ndarray, site_xmat: np.ndarray, act_moment: np.ndarray,
                     act_rowadr: np.ndarray, act_colind: np.ndarray, act_rownnz: np.ndarray, ref_q: np.ndarray,
                     ref_qd: np.ndarray, ref_qdd: np.ndarray, params: np.ndarray, topo: np.ndarray, W2: np.ndarray,
                     W6: np.ndarray, WV: np.ndarray, warm: np.ndarray, obs: np.ndarray, out: np.ndarray,
                     ctrl_out: np.ndarray) -> tuple[int, float, float]:
    """:func:`control` then :func:`compensate`: the same arguments and result, the observer's state ``obs`` added.

    ``ctrl_out`` receives the compensated controls where :func:`control` accepted the state
    without an SVD (the caller's ``settle`` copies them from ``out`` otherwise).
    """
    status, cond, bound = control(qpos, qvel, cdof, cinert, crb, subtree_com, site_xpos, site_xmat, act_moment,
                                  act_rowadr, act_colind, act_rownnz, ref_q, ref_qd, ref_qdd, params, topo, W2, W6,
                                  WV, warm, out, ctrl_out)
    if status == 2:
        return status, cond, bound
    compensate(qvel, act_moment, act_rowadr, act_colind, act_rownnz, params, W2, WV[5], WV[6], out, obs)
    if status == 0 and bound <= params[P_LIMIT]:
        for i in range(NV):
            ctrl_out[i] = out[O_CTRL + i]
    return status, cond, bound


def observer_gain(K_O: float, dt: float) -> float:
    """``a = 1 - exp(-K_O dt)``: the exact discrete pole of ``r_dot = K_O (tau_ext - r)`` (0 for ``K_O = 0``)."""
    return 0.0 if K_O <= 0.0 else 1.0 - math.exp(-K_O * dt)


__all__ = ["B_POLES", "LAG_MAX", "B_LAG", "B_STEP", "B_LEN", "B_R", "B_ACC", "B_TAU", "B_GAIN", "B_INVDT", "B_LO",
           "B_HI", "B_PRIMED", "compensate", "control_observed", "observer_gain"]
