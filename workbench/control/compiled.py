"""A fast implementation of the hierarchical controller (paper eqs. 5-10).

:class:`FastHierarchicalController` has the interface of the clear
:class:`~workbench.control.clear.HierarchicalController` (it is a subclass: ``decompose``,
``mu_matrix``, ``tau_u`` ... are inherited for analysis) and returns the same
:class:`~workbench.control.clear.ControlOutput`; only :meth:`compute` and :meth:`J_bar_dot` are
re-implemented.  The clear implementation stays the oracle (``tests/test_fast.py``).

What makes it fast (``benchmarks/step.py`` measures it):

* **No extra MuJoCo calls.**  Everything is computed in one compiled (numba) kernel from the
  position-stage quantities MuJoCo already holds in ``d`` after ``mj_step1`` / ``mj_forward``:
  ``cdof``, ``cinert``, ``crb``, ``subtree_com``, the site pose and the actuator moments.
  Velocities (``cvel``, ``cdof_dot``) are propagated from ``qvel`` in the kernel, so a
  position-stage ``d`` suffices, as for the clear version.
* **One factorisation of M** (Cholesky, from ``crb`` as in MuJoCo's CRB algorithm) and
  triangular solves instead of the clear version's five explicit inverses.
* **Analytic** ``J_bar_dot``: ``J1_dot`` from ``cdof_dot`` (what ``mj_jacDot`` does), and the
  derivative of ``N`` through ``Lambda1`` and ``J1^{M+}`` with ``M_dot = C + C^T``, instead of
  two extra kinematics passes of the central difference.  Only the products ``J_bar_dot x``
  that eq. 9 needs are formed: ``J1_dot x2`` and ``J_bar2_dot x1 = -J_bar2 M^-1
  (J1_dot^T Lambda1 v1 - M_dot x1)`` (using ``J1 x1 = v1``, ``J1^{M+} v1 = x1``).
* **Exact C-products by a bilinear Newton-Euler pass**: ``C(q, qdot) x = B(qdot, x)``, the
  symmetric bilinear form of MuJoCo's own velocity terms (what the clear version's
  polarisation ``(c(qdot + x) - c(qdot - x)) / 4`` evaluates with four RNE calls); ``C x1``,
  ``C x2`` and ``M_dot x1`` share one sweep over the bodies.
* **Conditioning without an SVD each step**: ``cond(J_bar) = sigma_max(J_bar)
  sigma_max(J_bar^-1)``, each ``sigma_max^2`` by Newton's method on ``det(lam I - A^T A)``
  from above, warm-started from the previous steps (to rounding, ~1e-14 relative to the SVD).
  Refusal uses a rigorous bound: with ``X`` the computed inverse and ``r = ||J_bar X - I||_F
  < 1/2``, ``cond <= ||J_bar||_F ||X||_F / (1 - r)``; below ``cond_limit`` the state is
  accepted, otherwise the SVD decides as in the clear version, so the set of refused states
  is exactly the clear version's.

Requires numba (compiled kernels, cached on disk).
"""

from __future__ import annotations

import math
from typing import Literal

import mujoco
import numba
import numba.core.options
import numpy as np
from numba import njit

from workbench.control.clear import HierarchicalController
from workbench.control.types import ControlOutput, Gains, Mode, SingularJacobian, TaskReference
from workbench.plant.model import NV, Q2, Plant
from workbench.plant.tasks import M1, M2, TASK2_JOINTS, Task1Reference

# The kernels allocate nothing: they work on views of their arguments.  Without numba's reference
# counting (the private but long-standing ``_nrt`` option) those views cost nothing; with it their
# atomic increments took ~1.8 us of a ~9 us step.
_NO_NRT = {"_nrt": False} if hasattr(numba.core.options.DefaultOptions, "_nrt") else {}
_JIT = {"cache": True, "nogil": True, "error_model": "numpy", **_NO_NRT}

# params vector layout (floats)
_P_K1, _P_C1, _P_K2, _P_C2, _P_YREF = 0, 1, 2, 3, 4
_P_RREF = 5  # 9 entries, row-major
_P_Q1REF, _P_PASSIVE, _P_PROJ, _P_COMP = 14, 15, 16, 17
_P_GRAV = 18  # 3 entries
_P_LIMIT = 21  # cond_limit
_P_ARM = 22  # nv entries (dof_armature)
# output buffer layout
_O_TAU, _O_G, _O_TAUU, _O_JF, _O_UP, _O_E1, _O_V, _O_F, _O_CTRL = 0, 10, 20, 30, 40, 43, 48, 58, 68
_O_LEN = 78
_NEWTON_MAXIT = 200
_TASK2 = np.array(TASK2_JOINTS, dtype=np.int64)
# workspace slots: W2 (n x n matrices), W6 (spatial arrays, one row per body/dof), WV (vectors)
(_S_M, _S_L, _S_JB, _S_JBIT, _S_LAM, _S_GJ, _S_JBI, _S_J1D, _S_AJ, _S_WL, _S_S, _S_LS, _S_LAM1, _S_LAM2,
 _S_G, _S_LG) = range(16)
_N_W2 = 16
_N_W6 = 15
_N_WV = 24
_Q2 = Q2


# ----------------------------------------------------------------------------- spatial algebra
@njit(inline="always", **_JIT)
def _mul_inert(I: np.ndarray, v: np.ndarray, res: np.ndarray) -> None:
    """``res = I v``: MuJoCo's 10-parameter spatial inertia times a motion vector (mju_mulInertVec)."""
    res[0] = I[0] * v[0] + I[3] * v[1] + I[4] * v[2] - I[8] * v[4] + I[7] * v[5]
    res[1] = I[3] * v[0] + I[1] * v[1] + I[5] * v[2] + I[8] * v[3] - I[6] * v[5]
    res[2] = I[4] * v[0] + I[5] * v[1] + I[2] * v[2] - I[7] * v[3] + I[6] * v[4]
    res[3] = I[8] * v[1] - I[7] * v[2] + I[9] * v[3]
    res[4] = I[6] * v[2] - I[8] * v[0] + I[9] * v[4]
    res[5] = I[7] * v[0] - I[6] * v[1] + I[9] * v[5]


@njit(inline="always", **_JIT)
def _cross_motion(a: np.ndarray, b: np.ndarray, res: np.ndarray) -> None:
    """``res = a x b`` for motion vectors ``(angular; linear)`` (mju_crossMotion)."""
    res[0] = -a[2] * b[1] + a[1] * b[2]
    res[1] = a[2] * b[0] - a[0] * b[2]
    res[2] = -a[1] * b[0] + a[0] * b[1]
    res[3] = -a[2] * b[4] + a[1] * b[5] - a[5] * b[1] + a[4] * b[2]
    res[4] = a[2] * b[3] - a[0] * b[5] + a[5] * b[0] - a[3] * b[2]
    res[5] = -a[1] * b[3] + a[0] * b[4] - a[4] * b[0] + a[3] * b[1]


@njit(inline="always", **_JIT)
def _cross_force(a: np.ndarray, f: np.ndarray, res: np.ndarray) -> None:
    """``res = a x* f``: motion vector ``a`` acting on force vector ``f`` (mju_crossForce)."""
    res[0] = -a[2] * f[1] + a[1] * f[2] - a[5] * f[4] + a[4] * f[5]
    res[1] = a[2] * f[0] - a[0] * f[2] + a[5] * f[3] - a[3] * f[5]
    res[2] = -a[1] * f[0] + a[0] * f[1] - a[4] * f[3] + a[3] * f[4]
    res[3] = -a[2] * f[4] + a[1] * f[5]
    res[4] = a[2] * f[3] - a[0] * f[5]
    res[5] = -a[1] * f[3] + a[0] * f[4]


# ----------------------------------------------------------------------------- model topology
# topo (int64): [nbody, nv, ee_site, ee_body, ee_root, parent(nb), dofadr(nb), dofnum(nb),
#                dof_bodyid(nv), dof_parentid(nv), ee_chain(nv)]
@njit(inline="always", **_JIT)
def _topo(topo: np.ndarray) -> tuple:
    nb, nv = topo[0], topo[1]
    o = 5
    parent = topo[o:o + nb]
    dofadr = topo[o + nb:o + 2 * nb]
    dofnum = topo[o + 2 * nb:o + 3 * nb]
    dof_body = topo[o + 3 * nb:o + 3 * nb + nv]
    dof_parent = topo[o + 3 * nb + nv:o + 3 * nb + 2 * nv]
    chain = topo[o + 3 * nb + 2 * nv:o + 3 * nb + 3 * nv]
    return nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain


# ----------------------------------------------------------------------------- dynamics (eq. 2)
@njit(**_JIT)
def _velocities(topo: np.ndarray, cdof: np.ndarray, qvel: np.ndarray, cvel: np.ndarray,
                cdof_dot: np.ndarray) -> None:
    """Body spatial velocities ``cvel`` and ``cdof_dot = cvel_pre x cdof`` (MuJoCo's mj_comVel)."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = _topo(topo)
    for k in range(6):
        cvel[0, k] = 0.0
    for b in range(1, nb):
        p = parent[b]
        for k in range(6):
            cvel[b, k] = cvel[p, k]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            _cross_motion(cvel[b], cdof[j], cdof_dot[j])
            for k in range(6):
                cvel[b, k] += cdof[j, k] * qvel[j]


@njit(**_JIT)
def _mass_matrix(topo: np.ndarray, crb: np.ndarray, cdof: np.ndarray, armature: np.ndarray, M: np.ndarray,
                 buf: np.ndarray) -> None:
    """``M(q)`` of eq. (2) by the composite-rigid-body algorithm (MuJoCo's mj_crb), dense."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = _topo(topo)
    for i in range(nv):
        for j in range(nv):
            M[i, j] = 0.0
    for i in range(nv):
        _mul_inert(crb[dof_body[i]], cdof[i], buf)
        j = i
        while j >= 0:
            s = 0.0
            for k in range(6):
                s += cdof[j, k] * buf[k]
            M[i, j] = s
            M[j, i] = s
            j = dof_parent[j]
        M[i, i] += armature[i]


@njit(**_JIT)
def _project_body_forces(nb: int, nv: int, parent: np.ndarray, dof_body: np.ndarray, cdof: np.ndarray,
                         F: np.ndarray, out: np.ndarray) -> None:
    """Newton-Euler backward pass: accumulate body forces into their parents, project onto each dof."""
    for b in range(nb - 1, 0, -1):
        p = parent[b]
        if p > 0:
            for k in range(6):
                F[p, k] += F[b, k]
    for j in range(nv):
        s = 0.0
        for k in range(6):
            s += cdof[j, k] * F[dof_body[j], k]
        out[j] = s


@njit(**_JIT)
def _gravity(topo: np.ndarray, cinert: np.ndarray, cdof: np.ndarray, grav: np.ndarray, a: np.ndarray,
             F: np.ndarray, out: np.ndarray) -> None:
    """``g(q)`` of eq. (2): Newton-Euler at zero velocity and acceleration (mj_rne's gravity part)."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = _topo(topo)
    a[0] = a[1] = a[2] = 0.0
    a[3], a[4], a[5] = -grav[0], -grav[1], -grav[2]
    for b in range(1, nb):
        _mul_inert(cinert[b], a, F[b])
    _project_body_forces(nb, nv, parent, dof_body, cdof, F, out)


@njit(**_JIT)
def _coriolis_product(topo: np.ndarray, cinert: np.ndarray, cdof: np.ndarray, cvel: np.ndarray,
                      cdof_dot: np.ndarray, qvel: np.ndarray, x: np.ndarray, U: np.ndarray, A: np.ndarray,
                      F: np.ndarray, t1: np.ndarray, t2: np.ndarray, t3: np.ndarray, out: np.ndarray) -> None:
    """``C(q, qdot) x = B(qdot, x)``: the symmetric bilinear form of the velocity terms.

    MuJoCo's bias ``c(qdot) = sum_b J_b^T [I_b (sum_j cdof_dot_j(qdot) qdot_j) + V_b x* I_b V_b]``
    is quadratic in ``qdot``; ``B`` is its polarisation (controller.md), evaluated in one
    Newton-Euler pass: ``V_b(x)`` and ``V_pre,j(x) x cdof_j`` alongside MuJoCo's ``cvel``,
    ``cdof_dot``.
    """
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = _topo(topo)
    for k in range(6):
        U[0, k] = 0.0
        A[0, k] = 0.0
    for b in range(1, nb):
        p = parent[b]
        for k in range(6):
            U[b, k] = U[p, k]
            A[b, k] = A[p, k]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            _cross_motion(U[b], cdof[j], t1)
            for k in range(6):
                A[b, k] += 0.5 * (cdof_dot[j, k] * x[j] + t1[k] * qvel[j])
                U[b, k] += cdof[j, k] * x[j]
        _mul_inert(cinert[b], A[b], F[b])
        _mul_inert(cinert[b], U[b], t1)
        _cross_force(cvel[b], t1, t2)
        _mul_inert(cinert[b], cvel[b], t1)
        _cross_force(U[b], t1, t3)
        for k in range(6):
            F[b, k] += 0.5 * (t2[k] + t3[k])
    _project_body_forces(nb, nv, parent, dof_body, cdof, F, out)


@njit(**_JIT)
def _mass_matrix_dot_product(topo: np.ndarray, cinert: np.ndarray, cdof: np.ndarray, cvel: np.ndarray,
                             cdof_dot: np.ndarray, z: np.ndarray, U: np.ndarray, A: np.ndarray, F: np.ndarray,
                             H: np.ndarray, t1: np.ndarray, t2: np.ndarray, t3: np.ndarray, out: np.ndarray) -> None:
    """``M_dot z`` (``= (C + C^T) z``) by differentiating ``M z = sum_b J_b^T I_b J_b z`` in time.

    ``d/dt (M z) = sum_b [J_b_dot^T I_b J_b z + J_b^T I_b_dot J_b z + J_b^T I_b J_b_dot z]`` with
    ``I_b_dot y = V_b x* (I_b y) - I_b (V_b x y)`` and ``J_b_dot`` the ``cdof_dot`` columns.
    """
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = _topo(topo)
    for k in range(6):
        U[0, k] = 0.0
        A[0, k] = 0.0
    for b in range(1, nb):
        p = parent[b]
        for k in range(6):
            U[b, k] = U[p, k]
            A[b, k] = A[p, k]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            for k in range(6):
                U[b, k] += cdof[j, k] * z[j]
                A[b, k] += cdof_dot[j, k] * z[j]
        _mul_inert(cinert[b], U[b], H[b])  # h_b = I_b u_b
        _mul_inert(cinert[b], A[b], F[b])  # I_b alpha_b
        _cross_force(cvel[b], H[b], t1)  # V_b x* (I_b u_b)
        _cross_motion(cvel[b], U[b], t2)
        _mul_inert(cinert[b], t2, t3)  # I_b (V_b x u_b)
        for k in range(6):
            F[b, k] += t1[k] - t3[k]
    for b in range(nb - 1, 0, -1):
        p = parent[b]
        if p > 0:
            for k in range(6):
                F[p, k] += F[b, k]
                H[p, k] += H[b, k]
    for j in range(nv):
        s = 0.0
        for k in range(6):
            s += cdof[j, k] * F[dof_body[j], k] + cdof_dot[j, k] * H[dof_body[j], k]
        out[j] = s


@njit(**_JIT)
def _velocity_products(topo: np.ndarray, cinert: np.ndarray, cdof: np.ndarray, cvel: np.ndarray,
                       cdof_dot: np.ndarray, qvel: np.ndarray, x1: np.ndarray, x2: np.ndarray, W6: np.ndarray,
                       WV: np.ndarray, cx1: np.ndarray, cx2: np.ndarray, mx1: np.ndarray) -> None:
    """``C x1``, ``C x2`` and ``M_dot x1`` in one Newton-Euler sweep (as :func:`_coriolis_product`
    and :func:`_mass_matrix_dot_product`, sharing the recursion of ``V(x1)`` and ``I_b V_b``)."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = _topo(topo)
    U1, U2, A1, A2, Al = W6[6], W6[7], W6[8], W6[9], W6[10]
    F1, F2, Fm, Hm = W6[11], W6[12], W6[13], W6[14]
    t1, t2, t3, t4, t5 = WV[_N_WV - 5, :6], WV[_N_WV - 4, :6], WV[_N_WV - 3, :6], WV[_N_WV - 2, :6], WV[_N_WV - 1, :6]
    for k in range(6):
        U1[0, k] = 0.0
        U2[0, k] = 0.0
        A1[0, k] = 0.0
        A2[0, k] = 0.0
        Al[0, k] = 0.0
    for b in range(1, nb):
        p = parent[b]
        for k in range(6):
            U1[b, k] = U1[p, k]
            U2[b, k] = U2[p, k]
            A1[b, k] = A1[p, k]
            A2[b, k] = A2[p, k]
            Al[b, k] = Al[p, k]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            _cross_motion(U1[b], cdof[j], t1)
            _cross_motion(U2[b], cdof[j], t2)
            qj, aj, bj = qvel[j], x1[j], x2[j]
            for k in range(6):
                A1[b, k] += 0.5 * (cdof_dot[j, k] * aj + t1[k] * qj)
                A2[b, k] += 0.5 * (cdof_dot[j, k] * bj + t2[k] * qj)
                Al[b, k] += cdof_dot[j, k] * aj
                U1[b, k] += cdof[j, k] * aj
                U2[b, k] += cdof[j, k] * bj
        I = cinert[b]
        _mul_inert(I, cvel[b], t3)  # I V
        _mul_inert(I, U1[b], Hm[b])  # I U1 (h_b of M_dot x1)
        _cross_force(cvel[b], Hm[b], t1)  # V x* I U1
        _cross_force(U1[b], t3, t2)  # U1 x* I V
        _mul_inert(I, A1[b], F1[b])
        _mul_inert(I, Al[b], Fm[b])
        _cross_motion(cvel[b], U1[b], t4)
        _mul_inert(I, t4, t5)  # I (V x U1)
        for k in range(6):
            F1[b, k] += 0.5 * (t1[k] + t2[k])
            Fm[b, k] += t1[k] - t5[k]
        _mul_inert(I, U2[b], t4)
        _cross_force(cvel[b], t4, t1)
        _cross_force(U2[b], t3, t2)
        _mul_inert(I, A2[b], F2[b])
        for k in range(6):
            F2[b, k] += 0.5 * (t1[k] + t2[k])
    for b in range(nb - 1, 0, -1):
        p = parent[b]
        if p > 0:
            for k in range(6):
                F1[p, k] += F1[b, k]
                F2[p, k] += F2[b, k]
                Fm[p, k] += Fm[b, k]
                Hm[p, k] += Hm[b, k]
    for j in range(nv):
        b = dof_body[j]
        s1 = 0.0
        s2 = 0.0
        sm = 0.0
        for k in range(6):
            s1 += cdof[j, k] * F1[b, k]
            s2 += cdof[j, k] * F2[b, k]
            sm += cdof[j, k] * Fm[b, k] + cdof_dot[j, k] * Hm[b, k]
        cx1[j] = s1
        cx2[j] = s2
        mx1[j] = sm


# ----------------------------------------------------------------------------- kinematics (eq. 4)
@njit(**_JIT)
def _task1_jacobians(topo: np.ndarray, cdof: np.ndarray, cdof_dot: np.ndarray, cvel: np.ndarray,
                     subtree_com: np.ndarray, site_xpos: np.ndarray, J1: np.ndarray, J1d: np.ndarray) -> None:
    """``J1`` (eq. 4) and ``J1_dot`` at the end-effector site (what mj_jacSite / mj_jacDot give)."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = _topo(topo)
    site, body, root = topo[2], topo[3], topo[4]
    o0 = site_xpos[site, 0] - subtree_com[root, 0]
    o1 = site_xpos[site, 1] - subtree_com[root, 1]
    o2 = site_xpos[site, 2] - subtree_com[root, 2]
    w = cvel[body]
    # velocity of the site point
    pv0 = w[3] + w[1] * o2 - w[2] * o1
    pv2 = w[5] + w[0] * o1 - w[1] * o0
    for r in range(M1):
        for j in range(nv):
            J1[r, j] = 0.0
            J1d[r, j] = 0.0
    for j in range(nv):
        if chain[j] == 0:
            continue
        c = cdof[j]
        cd = cdof_dot[j]
        # row 0: world y of the site point; rows 1-3: world angular velocity
        J1[0, j] = c[4] + c[2] * o0 - c[0] * o2
        J1d[0, j] = cd[4] + cd[2] * o0 - cd[0] * o2 + c[2] * pv0 - c[0] * pv2
        for k in range(3):
            J1[1 + k, j] = c[k]
            J1d[1 + k, j] = cd[k]
    J1[4, 0] = 1.0  # q1


@njit(**_JIT)
def _rotvec(R: np.ndarray, out: np.ndarray) -> None:
    """Rotation vector of ``R`` (log map; tasks.rotvec, same branches)."""
    cos = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    cos = min(max(cos, -1.0), 1.0)
    angle = math.acos(cos)
    w0, w1, w2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if angle < 1e-7:
        out[0], out[1], out[2] = 0.5 * w0, 0.5 * w1, 0.5 * w2
        return
    if math.pi - angle < 1e-6:
        k = 0
        if R[1, 1] > R[k, k]:
            k = 1
        if R[2, 2] > R[k, k]:
            k = 2
        a0, a1, a2 = R[0, k], R[1, k], R[2, k]
        if k == 0:
            a0 += 1.0
        elif k == 1:
            a1 += 1.0
        else:
            a2 += 1.0
        n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        out[0], out[1], out[2] = angle * a0 / n, angle * a1 / n, angle * a2 / n
        return
    s = angle / (2.0 * math.sin(angle))
    out[0], out[1], out[2] = s * w0, s * w1, s * w2


# ----------------------------------------------------------------------------- dense linear algebra
@njit(**_JIT)
def _cholesky(A: np.ndarray, n: int, L: np.ndarray) -> bool:
    """``A = L L^T`` (lower ``L``, leading ``n x n`` blocks); False if ``A`` is not positive definite.

    The diagonal of ``L`` is stored as its reciprocal (the solves multiply instead of divide).
    """
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        inv = 1.0 / d
        L[j, j] = inv
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    return True


@njit(**_JIT)
def _solve_rows(L: np.ndarray, n: int, B: np.ndarray, r0: int, m: int, X: np.ndarray,
                forward_only: bool) -> None:
    """``X[r] = L^-1 B[r]`` (or ``(L L^T)^-1 B[r]``) for the rows ``r0 .. r0 + m - 1``."""
    for r in range(r0, r0 + m):
        b = B[r]
        x = X[r]
        for i in range(n):
            s = b[i]
            for k in range(i):
                s -= L[i, k] * x[k]
            x[i] = s * L[i, i]
        if not forward_only:
            for i in range(n - 1, -1, -1):
                s = x[i]
                for k in range(i + 1, n):
                    s -= L[k, i] * x[k]
                x[i] = s * L[i, i]


@njit(**_JIT)
def _back_rows(L: np.ndarray, n: int, X: np.ndarray, r0: int, m: int) -> None:
    """``X[r] = L^-T X[r]`` in place for the rows ``r0 .. r0 + m - 1``."""
    for r in range(r0, r0 + m):
        x = X[r]
        for i in range(n - 1, -1, -1):
            s = x[i]
            for k in range(i + 1, n):
                s -= L[k, i] * x[k]
            x[i] = s * L[i, i]


@njit(**_JIT)
def _solve_vec(L: np.ndarray, n: int, b: np.ndarray, x: np.ndarray) -> None:
    """``x = (L L^T)^-1 b``."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s * L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s * L[i, i]


@njit(**_JIT)
def _gram_inverse(W: np.ndarray, r0: int, m: int, n: int, S: np.ndarray, Ls: np.ndarray, Out: np.ndarray) -> bool:
    """``Out = (W_r W_r^T)^-1`` for the rows ``W[r0:r0+m]`` (an ``m x m`` SPD inverse); False if singular."""
    for a in range(m):
        for b in range(a + 1):
            s = 0.0
            for i in range(n):
                s += W[r0 + a, i] * W[r0 + b, i]
            S[a, b] = s
            S[b, a] = s
    if not _cholesky(S, m, Ls):
        return False
    # inverse from the factor: columns of (Ls Ls^T)^-1
    for c in range(m):
        for i in range(m):  # forward: Ls y = e_c
            s = 1.0 if i == c else 0.0
            for k in range(i):
                s -= Ls[i, k] * Out[k, c]
            Out[i, c] = s * Ls[i, i]
        for i in range(m - 1, -1, -1):
            s = Out[i, c]
            for k in range(i + 1, m):
                s -= Ls[k, i] * Out[k, c]
            Out[i, c] = s * Ls[i, i]
    for a in range(m):
        for b in range(a + 1, m):
            s = 0.5 * (Out[a, b] + Out[b, a])
            Out[a, b] = s
            Out[b, a] = s
    return True


@njit(**_JIT)
def _lu_inverse(A: np.ndarray, n: int, W: np.ndarray, out: np.ndarray) -> bool:
    """``A^-1`` by Gauss-Jordan elimination with partial pivoting; False if singular."""
    for i in range(n):
        for j in range(n):
            W[i, j] = A[i, j]
            out[i, j] = 1.0 if i == j else 0.0
    for c in range(n):
        p = c
        best = abs(W[c, c])
        for r in range(c + 1, n):
            if abs(W[r, c]) > best:
                best = abs(W[r, c])
                p = r
        if not best > 0.0:
            return False
        if p != c:
            for j in range(n):
                W[c, j], W[p, j] = W[p, j], W[c, j]
                out[c, j], out[p, j] = out[p, j], out[c, j]
        piv = 1.0 / W[c, c]
        for j in range(n):
            W[c, j] *= piv
            out[c, j] *= piv
        for r in range(n):
            if r != c:
                f = W[r, c]
                if f != 0.0:
                    for j in range(n):
                        W[r, j] -= f * W[c, j]
                        out[r, j] -= f * out[c, j]
    return True


@njit(**_JIT)
def _shifted_cholesky(G: np.ndarray, lam: float, n: int, L: np.ndarray) -> bool:
    """Cholesky factor of ``lam I - G`` (reciprocal diagonal); False unless it is positive definite,
    i.e. unless ``lam`` exceeds the largest eigenvalue of the symmetric ``G``."""
    for j in range(n):
        s = lam - G[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        inv = 1.0 / math.sqrt(s)
        L[j, j] = inv
        for i in range(j + 1, n):
            t = -G[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    return True


@njit(**_JIT)
def _trace_inverse(L: np.ndarray, n: int, y: np.ndarray) -> float:
    """``tr((L L^T)^-1) = ||L^-1||_F^2`` from a factor with reciprocal diagonal."""
    total = 0.0
    for c in range(n):
        y[c] = L[c, c]
        total += y[c] * y[c]
        for i in range(c + 1, n):
            s = 0.0
            for k in range(c, i):
                s -= L[i, k] * y[k]
            y[i] = s * L[i, i]
            total += y[i] * y[i]
    return total


@njit(**_JIT)
def _sigma_max(A: np.ndarray, n: int, G: np.ndarray, L: np.ndarray, y: np.ndarray,
               warm: np.ndarray) -> tuple[float, bool]:
    """Largest singular value of ``A`` (bracketed to 1e-9 relative, ~1e-14 typical), warm-started.

    ``lam_max(G)``, ``G = A^T A``, is bracketed: ``lam I - G`` is positive definite (its
    Cholesky factor exists) exactly while ``lam > lam_max``; from there a Newton step on
    ``det(lam I - G)``, ``lam - 1 / tr((lam I - G)^-1)``, stays above ``lam_max`` (an upper
    bound), and the Rayleigh quotient of one inverse-iteration step ``(lam I - G)^-1 u`` from the
    previous eigenvector ``u`` is a lower bound, returned once the bracket is 1e-9 wide.  The
    start is the linear extrapolation of the previous two values raised by a margin until the
    factor exists (or the trace bound).  ``warm = (lam_k-1, lam_k-2, u)`` is
    updated; returns ``(sigma, converged)``.
    """
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(n):
                s += A[k, i] * A[k, j]
            G[i, j] = s
            G[j, i] = s
    tr = 0.0
    for i in range(n):
        tr += G[i, i]
    if not (tr >= 0.0 and tr < math.inf):
        return math.nan, False
    if tr == 0.0:
        return 0.0, True
    ub = tr * (1.0 + 1e-12)  # >= lam_max (G is positive semi-definite)
    guess = 2.0 * warm[0] - warm[1] if warm[1] > 0.0 else warm[0]
    margin = 1e-7
    lam = guess * (1.0 + margin) if guess > 0.0 else ub
    lam = min(lam, ub)
    while not _shifted_cholesky(G, lam, n, L):
        if lam >= ub:
            return math.nan, False
        margin *= 100.0
        lam = min(guess * (1.0 + margin), ub)
    u = warm[2:2 + n]
    nu = 0.0
    for i in range(n):
        nu += u[i] * u[i]
    if not (nu > 0.0 and nu < math.inf):
        for i in range(n):
            u[i] = 1.0
    for _ in range(_NEWTON_MAXIT):
        upper = lam - 1.0 / _trace_inverse(L, n, y)
        for i in range(n):  # y = (lam I - G)^-1 u (reciprocal diagonal in L)
            s = u[i]
            for k in range(i):
                s -= L[i, k] * y[k]
            y[i] = s * L[i, i]
        for i in range(n - 1, -1, -1):
            s = y[i]
            for k in range(i + 1, n):
                s -= L[k, i] * y[k]
            y[i] = s * L[i, i]
        ny = 0.0
        for i in range(n):
            ny += y[i] * y[i]
        if not (ny > 0.0 and ny < math.inf):
            return math.nan, False
        inv = 1.0 / math.sqrt(ny)
        for i in range(n):
            u[i] = y[i] * inv
        lower = 0.0
        for i in range(n):
            s = 0.0
            for k in range(n):
                s += G[i, k] * u[k]
            lower += u[i] * s
        if upper - lower <= 1e-9 * upper or not _shifted_cholesky(G, upper, n, L):
            # bracketed to 1e-9 (the Rayleigh quotient, after an inverse-iteration step from a
            # nearby vector, is typically exact to rounding), or lam I - G is no longer
            # numerically definite at the upper bound (within rounding of lam_max)
            value = max(lower, 0.0) if upper - lower <= 1e-9 * upper else upper
            warm[1] = warm[0]
            warm[0] = value
            return math.sqrt(value), True
        lam = upper
    return math.sqrt(lam), False


# ----------------------------------------------------------------------------- the controller (eq. 9)



@njit(**_JIT)
def _task_coriolis(L: np.ndarray, nv: int, Jb: np.ndarray, J1d: np.ndarray, cx: np.ndarray, x: np.ndarray,
                   ax: np.ndarray, out: np.ndarray) -> None:
    """``out = J_bar M^-1 (C x) - [J1_dot x; 0]``: the bracket of ``mu x`` (eq. 8) before ``Lambda``."""
    _solve_vec(L, nv, cx, ax)
    for r in range(nv):
        s = 0.0
        for j in range(nv):
            s += Jb[r, j] * ax[j]
        out[r] = s
    for r in range(M1):
        s = 0.0
        for j in range(nv):
            s += J1d[r, j] * x[j]
        out[r] -= s

@njit(**_JIT)
def _control(qpos: np.ndarray, qvel: np.ndarray, cdof: np.ndarray, cinert: np.ndarray, crb: np.ndarray,
             subtree_com: np.ndarray, site_xpos: np.ndarray, site_xmat: np.ndarray, act_moment: np.ndarray,
             act_rowadr: np.ndarray, act_colind: np.ndarray, act_rownnz: np.ndarray, ref_q: np.ndarray,
             ref_qd: np.ndarray, ref_qdd: np.ndarray, params: np.ndarray, topo: np.ndarray, W2: np.ndarray,
             W6: np.ndarray, WV: np.ndarray, warm: np.ndarray, out: np.ndarray,
             ctrl_out: np.ndarray) -> tuple[int, float, float]:
    """Paper eqs. 5-9 at one state; writes ``out`` (layout ``_O_*``), ``J_bar`` stays in ``W2[_S_JB]``.

    ``ctrl_out`` receives the actuator controls too when the state is accepted without an SVD
    (status 0 and the conditioning bound within ``cond_limit``).

    Returns ``(status, cond, frobenius_bound)``: status 0 ok, 1 the conditioning iteration did
    not settle (the caller takes an SVD), 2 a factorisation failed (singular).
    """
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = _topo(topo)
    k1, c1, k2, c2 = params[_P_K1], params[_P_C1], params[_P_K2], params[_P_C2]
    passive = params[_P_PASSIVE] != 0.0
    projection = params[_P_PROJ] != 0.0
    compensation = params[_P_COMP] != 0.0

    M, L, Jb, JbiT, Lam, GJ, Jbi = W2[_S_M], W2[_S_L], W2[_S_JB], W2[_S_JBIT], W2[_S_LAM], W2[_S_GJ], W2[_S_JBI]
    J1d, AJ, WL, S, Ls, Lam1, Lam2 = W2[_S_J1D], W2[_S_AJ], W2[_S_WL], W2[_S_S], W2[_S_LS], W2[_S_LAM1], W2[_S_LAM2]
    cvel, cdd, Fb = W6[0], W6[1], W6[4]
    t1, t2, x1, x2, cx1, cx2, mx1, ax = WV[0], WV[1], WV[3], WV[4], WV[5], WV[6], WV[7], WV[8]
    yv, r1, r2, r3, coupled, tv = WV[9], WV[10], WV[11], WV[12], WV[13], WV[14]

    tau = out[_O_TAU:_O_TAU + nv]
    g = out[_O_G:_O_G + nv]
    tau_u = out[_O_TAUU:_O_TAUU + nv]
    JF = out[_O_JF:_O_JF + nv]
    u_p = out[_O_UP:_O_UP + 3]
    e1 = out[_O_E1:_O_E1 + M1]
    v = out[_O_V:_O_V + nv]
    F = out[_O_F:_O_F + nv]
    ctrl = out[_O_CTRL:_O_CTRL + nv]

    # ---- task-1 error (eq. 3): [y_e - y_ref, rotvec(R R_ref^T), q1 - q1_ref]
    site = topo[2]
    Rs = site_xmat[site]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Rs[3 * i + k] * params[_P_RREF + 3 * j + k]
            GJ[i, j] = s
    e1[0] = site_xpos[site, 1] - params[_P_YREF]
    _rotvec(GJ, t1)
    e1[1], e1[2], e1[3] = t1[0], t1[1], t1[2]
    e1[4] = qpos[0] - params[_P_Q1REF]

    # ---- dynamics and kinematics at the state (eqs. 2, 4)
    _velocities(topo, cdof, qvel, cvel, cdd)
    _mass_matrix(topo, crb, cdof, params[_P_ARM:_P_ARM + nv], M, t1)
    if not _cholesky(M, nv, L):
        return 2, math.inf, math.inf
    _gravity(topo, cinert, cdof, params[_P_GRAV:_P_GRAV + 3], t2, Fb, g)
    _task1_jacobians(topo, cdof, cdd, cvel, subtree_com, site_xpos, Jb, J1d)  # rows 0..M1-1 of J_bar

    # ---- eqs. 5-8: Lambda1, J1^{M+}, N, J_bar, Lambda2, J_bar^-1 (rows of J_bar^-T in JbiT)
    _solve_rows(L, nv, Jb, 0, M1, WL, True)  # WL[a] = L^-1 J1[a]
    if not _gram_inverse(WL, 0, M1, nv, S, Ls, Lam1):  # Lambda1 = (J1 M^-1 J1^T)^-1
        return 2, math.inf, math.inf
    for a in range(M1):
        for i in range(nv):
            AJ[a, i] = WL[a, i]
    _back_rows(L, nv, AJ, 0, M1)  # AJ[a] = M^-1 J1[a]
    for b in range(M1):  # J1^{M+} columns: JbiT[b] = sum_a Lambda1[a, b] M^-1 J1[a]
        for i in range(nv):
            s = 0.0
            for a in range(M1):
                s += Lam1[a, b] * AJ[a, i]
            JbiT[b, i] = s
    if projection:
        # J_bar2 = J2 N^T, N^T = I - J1^{M+} J1 (eqs. 5-6): rows TASK2_JOINTS of N^T
        for r in range(M2):
            row = _TASK2[r]
            for j in range(nv):
                s = 0.0
                for a in range(M1):
                    s += JbiT[a, row] * Jb[a, j]
                Jb[M1 + r, j] = (1.0 if j == row else 0.0) - s
        _solve_rows(L, nv, Jb, M1, M2, WL, True)
        if not _gram_inverse(WL, M1, M2, nv, S, Ls, Lam2):  # Lambda2 = (J_bar2 M^-1 J_bar2^T)^-1
            return 2, math.inf, math.inf
        for a in range(M1, nv):
            for i in range(nv):
                AJ[a, i] = WL[a, i]
        _back_rows(L, nv, AJ, M1, M2)
        for b in range(M2):  # J_bar2^{M+} = M^-1 J_bar2^T Lambda2
            for i in range(nv):
                s = 0.0
                for a in range(M2):
                    s += Lam2[a, b] * AJ[M1 + a, i]
                JbiT[M1 + b, i] = s
    else:  # J_bar = [J1; J2]: general inverse and the full Lambda (not block diagonal)
        for r in range(M2):
            for j in range(nv):
                Jb[M1 + r, j] = 0.0
            Jb[M1 + r, _TASK2[r]] = 1.0
        if not _lu_inverse(Jb, nv, GJ, Jbi):
            return 2, math.inf, math.inf
        for i in range(nv):
            for j in range(nv):
                JbiT[i, j] = Jbi[j, i]
        for i in range(nv):  # Lambda = J_bar^-T M J_bar^-1; GJ = M J_bar^-1 (columns as rows)
            for k in range(nv):
                s = 0.0
                for j in range(nv):
                    s += M[k, j] * JbiT[i, j]
                GJ[i, k] = s
        for i in range(nv):
            for j in range(i + 1):
                s = 0.0
                for k in range(nv):
                    s += JbiT[i, k] * GJ[j, k]
                Lam[i, j] = s
                Lam[j, i] = s
        for a in range(M2):
            for b in range(M2):
                Lam2[a, b] = Lam[M1 + a, M1 + b]

    # ---- conditioning: the Frobenius bound and cond = sigma_max(J_bar) sigma_max(J_bar^-1)
    fa = 0.0
    fb = 0.0
    for i in range(nv):
        for j in range(nv):
            fa += Jb[i, j] * Jb[i, j]
            fb += JbiT[i, j] * JbiT[i, j]
    # rigorous: J_bar X = I + E with ||E|| <= r < 1 gives ||J_bar^-1|| <= ||X|| / (1 - r), so a
    # factorisation that lost the inverse (a rank-deficient J1 or J_bar2) cannot pass for one
    res2 = 0.0
    for i in range(nv):
        for c in range(nv):
            s = -1.0 if i == c else 0.0
            for j in range(nv):
                s += Jb[i, j] * JbiT[c, j]
            res2 += s * s
    r = math.sqrt(res2)
    kappa_f = math.sqrt(fa) * math.sqrt(fb) / (1.0 - r) if r < 0.5 else math.inf
    s_a, ok_a = _sigma_max(Jb, nv, W2[_S_G], W2[_S_LG], t1, warm[0])
    s_b, ok_b = _sigma_max(JbiT, nv, W2[_S_G], W2[_S_LG], t1, warm[1])
    cond = s_a * s_b
    status = 0 if (ok_a and ok_b) else 1

    # ---- v = J_bar qdot (eq. 7)
    for i in range(nv):
        s = 0.0
        for j in range(nv):
            s += Jb[i, j] * qvel[j]
        v[i] = s

    # ---- tau_u = J_bar^T [mu12 v2; mu21 v1] (eqs. 8-9)
    for i in range(nv):
        coupled[i] = 0.0
    if compensation:
        for i in range(nv):  # x1 = J_bar^-1 [v1; 0], x2 = J_bar^-1 [0; v2]
            x1[i] = 0.0
            x2[i] = 0.0
        for a in range(nv):
            va = v[a]
            if a < M1:
                for i in range(nv):
                    x1[i] += JbiT[a, i] * va
            else:
                for i in range(nv):
                    x2[i] += JbiT[a, i] * va
        _velocity_products(topo, cinert, cdof, cvel, cdd, qvel, x1, x2, W6, WV, cx1, cx2, mx1)
        # top: (mu x2)[:M1] = [Lambda (J_bar M^-1 C x2 - J_bar_dot x2)][:M1]; J_bar_dot x2 enters only
        # through its first block J1_dot x2 (Lambda is block-diagonal), or [J1_dot; 0] without projection
        _task_coriolis(L, nv, Jb, J1d, cx2, x2, ax, r3)
        if projection:
            for a in range(M1):
                s = 0.0
                for b in range(M1):
                    s += Lam1[a, b] * r3[b]
                coupled[a] = s
        else:
            for a in range(M1):
                s = 0.0
                for b in range(nv):
                    s += Lam[a, b] * r3[b]
                coupled[a] = s
        if projection:
            # bottom: (mu x1)[M1:] = Lambda2 (J_bar2 M^-1 C x1 - J_bar2_dot x1).  Differentiating
            # N^T = I - J1^{M+} J1 through Lambda1 and J1^{M+} (M_dot = C + C^T) and using
            # J1 x1 = v1, J1^{M+} v1 = x1 gives J_bar2_dot x1 = -J_bar2 M^-1 (J1_dot^T Lambda1 v1 - M_dot x1),
            # so (mu x1)[M1:] = Lambda2 J_bar2 M^-1 (C x1 - M_dot x1 + J1_dot^T Lambda1 v1).
            for a in range(M1):  # tv = Lambda1 v1
                s = 0.0
                for b in range(M1):
                    s += Lam1[a, b] * v[b]
                tv[a] = s
            for j in range(nv):
                s = cx1[j] - mx1[j]
                for a in range(M1):
                    s += J1d[a, j] * tv[a]
                yv[j] = s
            _solve_vec(L, nv, yv, ax)
            for r in range(M2):
                s = 0.0
                for j in range(nv):
                    s += Jb[M1 + r, j] * ax[j]
                r3[r] = s
            for a in range(M2):
                s = 0.0
                for b in range(M2):
                    s += Lam2[a, b] * r3[b]
                coupled[M1 + a] = s
        else:  # (mu x1)[M1:] = [Lambda (J_bar M^-1 C x1 - [J1_dot x1; 0])][M1:]
            _task_coriolis(L, nv, Jb, J1d, cx1, x1, ax, r3)
            for a in range(M2):
                s = 0.0
                for b in range(nv):
                    s += Lam[M1 + a, b] * r3[b]
                coupled[M1 + a] = s
    for j in range(nv):
        tau_u[j] = 0.0
    for i in range(nv):
        ci = coupled[i]
        for j in range(nv):
            tau_u[j] += Jb[i, j] * ci

    # ---- task forces F = [Lambda1 a1; Lambda2 a2] (critically damped PD with feedforward)
    for a in range(M1):
        r1[a] = -k1 * e1[a] - c1 * v[a]
    for a in range(M1):
        s = 0.0
        for b in range(M1):
            s += Lam1[a, b] * r1[b]
        F[a] = s
    r2[0] = 0.0
    for r in range(1, M2):
        r2[r] = ref_qdd[r - 1] - k2 * (qpos[_TASK2[r]] - ref_q[r - 1]) - c2 * (v[M1 + r] - ref_qd[r - 1])
    for a in range(M2):
        s = 0.0
        for b in range(M2):
            s += Lam2[a, b] * r2[b]
        F[M1 + a] = s
    if passive:  # the free q2 acceleration a2[0] makes tau[q2] = 0
        s = 0.0
        for i in range(nv):
            s += Jb[i, _Q2] * F[i]
        base_q2 = g[_Q2] + tau_u[_Q2] + s
        col = 0.0
        for r in range(M2):
            col += Jb[M1 + r, _Q2] * Lam2[r, 0]
        a0 = -base_q2 / col
        for r in range(M2):
            F[M1 + r] += Lam2[r, 0] * a0
    else:  # literal paper reading
        F[M1] = -(g[_Q2] + tau_u[_Q2])
    for j in range(nv):
        JF[j] = 0.0
    for i in range(nv):
        fi = F[i]
        for j in range(nv):
            JF[j] += Jb[i, j] * fi
    for j in range(nv):
        tau[j] = g[j] + tau_u[j] + JF[j]
    if passive:
        tau[_Q2] = 0.0

    # ---- platform wrench u_p = J_u^-T tau[0:3] (eq. 1), J_u from MuJoCo's actuator moments
    for a in range(3):
        for j in range(4):
            GJ[a, j] = 0.0
    for a in range(3):  # GJ[:, :3] = J_u^T
        adr = act_rowadr[a]
        for k in range(act_rownnz[a]):
            col_ = act_colind[adr + k]
            if col_ < 3:
                GJ[col_, a] = act_moment[adr + k]
    for i in range(3):
        GJ[i, 3] = tau[i]
    for c in range(3):  # Gaussian elimination with partial pivoting
        p = c
        for r in range(c + 1, 3):
            if abs(GJ[r, c]) > abs(GJ[p, c]):
                p = r
        if p != c:
            for j in range(4):
                GJ[c, j], GJ[p, j] = GJ[p, j], GJ[c, j]
        for r in range(c + 1, 3):
            f = GJ[r, c] / GJ[c, c]
            for j in range(c, 4):
                GJ[r, j] -= f * GJ[c, j]
    for i in range(2, -1, -1):
        s = GJ[i, 3]
        for j in range(i + 1, 3):
            s -= GJ[i, j] * u_p[j]
        u_p[i] = s / GJ[i, i]
    for i in range(3):
        ctrl[i] = u_p[i]
    for i in range(3, nv):
        ctrl[i] = tau[i]
    if status == 0 and kappa_f <= params[_P_LIMIT]:
        for i in range(nv):
            ctrl_out[i] = ctrl[i]
    return status, cond, kappa_f


@njit(**_JIT)
def _dynamics_matrices(qvel: np.ndarray, cdof: np.ndarray, cinert: np.ndarray, crb: np.ndarray,
                       subtree_com: np.ndarray, site_xpos: np.ndarray, armature: np.ndarray, topo: np.ndarray,
                       W6: np.ndarray, WV: np.ndarray, M: np.ndarray, J1: np.ndarray, J1d: np.ndarray,
                       Mdot: np.ndarray) -> None:
    """``M``, ``J1``, ``J1_dot`` and the full ``M_dot`` (columns ``M_dot e_k``) for analysis and tests."""
    nv = topo[1]
    cvel, cdd, U, Ab, Fb, Hb = W6[0], W6[1], W6[2], W6[3], W6[4], W6[5]
    t1, t2, t3, e, col = WV[0], WV[1], WV[2], WV[3], WV[4]
    _velocities(topo, cdof, qvel, cvel, cdd)
    _mass_matrix(topo, crb, cdof, armature, M, t1)
    _task1_jacobians(topo, cdof, cdd, cvel, subtree_com, site_xpos, J1, J1d)
    for k in range(nv):
        for i in range(nv):
            e[i] = 0.0
        e[k] = 1.0
        _mass_matrix_dot_product(topo, cinert, cdof, cvel, cdd, e, U, Ab, Fb, Hb, t1, t2, t3, col)
        for i in range(nv):
            Mdot[i, k] = col[i]


@njit(**_JIT)
def _dynamics_vectors(qvel: np.ndarray, cdof: np.ndarray, cinert: np.ndarray, topo: np.ndarray,
                      grav: np.ndarray, x: np.ndarray, W6: np.ndarray, WV: np.ndarray, g: np.ndarray,
                      cx: np.ndarray) -> None:
    """``g(q)`` and ``C(q, qdot) x`` (tests of the Newton-Euler passes against MuJoCo)."""
    cvel, cdd, U, Ab, Fb = W6[0], W6[1], W6[2], W6[3], W6[4]
    t1, t2, t3 = WV[0], WV[1], WV[2]
    _velocities(topo, cdof, qvel, cvel, cdd)
    _gravity(topo, cinert, cdof, grav, t1, Fb, g)
    _coriolis_product(topo, cinert, cdof, cvel, cdd, qvel, x, U, Ab, Fb, t1, t2, t3, cx)


# ----------------------------------------------------------------------------- the Python class
class FastControlOutput(ControlOutput):
    """A :class:`ControlOutput` whose parts are views of one buffer the kernel wrote.

    The parts are read as attributes like the clear version's (each read is a fresh view of
    the same memory), which spares building nine arrays per step; ``ctrl`` is
    :meth:`FastHierarchicalController.actuator_controls`'s result.
    """

    def __init__(self, buf: np.ndarray, cond: float) -> None:
        self.buf = buf
        self.cond = cond

    tau = property(lambda self: self.buf[_O_TAU:_O_TAU + NV], doc="joint torque (eq. 9)")
    g = property(lambda self: self.buf[_O_G:_O_G + NV], doc="gravity g(q) (eq. 2)")
    tau_u = property(lambda self: self.buf[_O_TAUU:_O_TAUU + NV], doc="cross-coupling compensation (eq. 9)")
    JbarT_F = property(lambda self: self.buf[_O_JF:_O_JF + NV], doc="J_bar^T F (eq. 9)")
    u_p = property(lambda self: self.buf[_O_UP:_O_UP + 3], doc="platform wrench (F_x, F_y, tau_z) (eq. 1)")
    e1 = property(lambda self: self.buf[_O_E1:_O_E1 + M1], doc="task-1 error")
    v = property(lambda self: self.buf[_O_V:_O_V + NV], doc="task velocities J_bar qdot (eq. 7)")
    F = property(lambda self: self.buf[_O_F:_O_F + NV], doc="task forces")
    ctrl = property(lambda self: self.buf[_O_CTRL:_O_CTRL + NV], doc="MuJoCo ctrl")

    def __repr__(self) -> str:
        return f"FastControlOutput(tau={self.tau!r}, cond={self.cond!r})"


class _DataViews:
    """Cached numpy views of the ``MjData`` arrays the kernel reads (the buffers never move)."""

    __slots__ = ("d", "args")

    def __init__(self, d: mujoco.MjData) -> None:
        self.d = d
        self.args = (d.qpos, d.qvel, d.cdof, d.cinert, d.crb, d.subtree_com, d.site_xpos, d.site_xmat,
                     d.actuator_moment, d.moment_rowadr, d.moment_colind, d.moment_rownnz)


def _invalidating(name: str) -> property:
    """An attribute whose change makes the kernel's parameter vector be rebuilt."""
    private = "_" + name

    def get(self: FastHierarchicalController):
        return getattr(self, private)

    def set(self: FastHierarchicalController, value) -> None:
        setattr(self, private, value)
        self._params_fresh = False

    return property(get, set, doc=f"``{name}`` (see :class:`HierarchicalController`)")


class FastHierarchicalController(HierarchicalController):
    """The hierarchical controller of paper eq. 9 with a compiled per-step kernel.

    Same constructor, attributes and results as :class:`HierarchicalController` (to ~1e-12
    relative per step; ``tests/test_fast.py``); ``compute`` reads ``d``'s position-stage
    quantities (``cdof``, ``cinert``, ``crb``, site pose, actuator moments) and ``qpos``/``qvel``.

    ``ControlOutput.cond`` is ``sigma_max(J_bar) sigma_max(J_bar^-1)`` by a Newton iteration
    warm-started from the previous calls (the 2-norm condition number to rounding; the tests
    hold it to ``np.linalg.cond``); :meth:`reset` restarts it, so that episodes are
    reproducible bit for bit (:class:`~workbench.sim.closed_loop.ClosedLoop` calls it).  Refusal is
    exact: a state is refused iff the SVD condition number exceeds ``cond_limit`` (the rigorous
    upper bound ``||J_bar||_F ||X||_F / (1 - ||J_bar X - I||_F)`` of the computed inverse ``X``
    accepts whenever it is below the limit, the SVD decides otherwise).  Not thread-safe (a workspace is reused).
    """

    def __init__(self, plant: Plant, mode: Mode = "passive", gains: Gains | None = None,
                 task1_ref: Task1Reference | None = None, projection: bool = True,
                 compensation: Literal["tau_u", "none"] = "tau_u", cond_limit: float = 1e4,
                 fd_step: float = 1e-6) -> None:
        self._params_fresh = False
        self._ref_seen: Task1Reference | None = None
        super().__init__(plant, mode=mode, gains=gains, task1_ref=task1_ref, projection=projection,
                         compensation=compensation, cond_limit=cond_limit, fd_step=fd_step)
        m = plant.model
        if np.any(m.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
            raise ValueError("the fast controller supports hinge joints only")
        nb, nv = m.nbody, m.nv
        chain = np.zeros(nv, dtype=np.int64)
        j = int(m.body_dofadr[plant.ee_body] + m.body_dofnum[plant.ee_body] - 1)
        b = plant.ee_body
        while m.body_dofnum[b] == 0 and b > 0:  # site on a body without dofs
            b = int(m.body_parentid[b])
            j = int(m.body_dofadr[b] + m.body_dofnum[b] - 1)
        while j >= 0:
            chain[j] = 1
            j = int(m.dof_parentid[j])
        self._topo = np.concatenate([
            np.array([nb, nv, plant.ee_site, plant.ee_body, m.body_rootid[plant.ee_body]], dtype=np.int64),
            m.body_parentid.astype(np.int64), m.body_dofadr.astype(np.int64), m.body_dofnum.astype(np.int64),
            m.dof_bodyid.astype(np.int64), m.dof_parentid.astype(np.int64), chain])
        self._W2 = np.zeros((_N_W2, nv, nv))
        self._W6 = np.zeros((_N_W6, max(nb, nv), 6))
        self._WV = np.zeros((_N_WV, nv))
        self._warm = np.zeros((2, 2 + NV))
        self._views: _DataViews | None = None
        self._params = np.zeros(_P_ARM + NV)
        self._no_ctrl = np.zeros(NV)  # compute()'s ctrl target (unused)

    mode = _invalidating("mode")
    projection = _invalidating("projection")
    compensation = _invalidating("compensation")
    gains = _invalidating("gains")
    cond_limit = _invalidating("cond_limit")

    # ------------------------------------------------------------ parameters
    def reset(self) -> None:
        """Restart the warm-started conditioning iteration (the episode loop calls this)."""
        self._warm[:] = 0.0

    def _refresh_params(self) -> np.ndarray:
        """The kernel's parameter vector, rebuilt after a change of a controller attribute or of
        ``task1.ref`` (model constants, gravity and armature, are read here too)."""
        ref = self.task1.ref
        g = self.gains
        p = self._params
        p[_P_K1], p[_P_C1] = g.omega1 ** 2, 2.0 * g.zeta * g.omega1
        p[_P_K2], p[_P_C2] = g.omega2 ** 2, 2.0 * g.zeta * g.omega2
        p[_P_YREF] = ref.y_e
        p[_P_RREF:_P_RREF + 9] = np.asarray(ref.R, dtype=float).reshape(9)
        p[_P_Q1REF] = ref.q1
        p[_P_PASSIVE] = 1.0 if self.mode == "passive" else 0.0
        p[_P_PROJ] = 1.0 if self.projection else 0.0
        p[_P_COMP] = 0.0 if self.compensation == "none" else 1.0
        p[_P_GRAV:_P_GRAV + 3] = self.plant.model.opt.gravity
        p[_P_LIMIT] = self.cond_limit
        p[_P_ARM:_P_ARM + NV] = self.plant.model.dof_armature
        self._ref_seen = ref
        self._params_fresh = True
        return p

    # ------------------------------------------------------------ eq. 9
    def compute(self, d: mujoco.MjData, ref: TaskReference) -> ControlOutput:
        """Joint torque ``tau = g + tau_u + J_bar^T F`` (eq. 9) at the state held in ``d``.

        ``d`` must hold consistent position-stage kinematics for its ``qpos`` (``mj_step1``,
        ``mj_forward`` or :meth:`Plant.set_state`).  Raises :class:`SingularJacobian` past
        ``cond_limit``.
        """
        return self.compute_ctrl(d, ref, self._no_ctrl)

    def compute_ctrl(self, d: mujoco.MjData, ref: TaskReference, ctrl: np.ndarray) -> ControlOutput:
        """:meth:`compute`, also writing :meth:`actuator_controls` into ``ctrl`` (e.g. ``d.ctrl``).

        ``ctrl`` is written only when the state is accepted (unchanged when this raises); the
        closed loop's one-call path.
        """
        views = self._views
        if views is None or views.d is not d:
            views = self._views = _DataViews(d)
        params = self._params if self._params_fresh and self.task1.ref is self._ref_seen else self._refresh_params()
        out = np.empty(_O_LEN)
        status, cond, kappa_f = _control(*views.args, ref.q, ref.qd, ref.qdd, params, self._topo,
                                         self._W2, self._W6, self._WV, self._warm, out, ctrl)
        if status == 2:
            raise SingularJacobian(f"cond(J_bar) = inf exceeds {self.cond_limit:.3g}")
        if not kappa_f <= self.cond_limit or status != 0:
            # the cheap bound does not decide (or the iteration did not settle): the SVD, as the clear version
            cond = float(np.linalg.cond(self._W2[_S_JB]))
            if not np.isfinite(cond) or cond > self.cond_limit:
                raise SingularJacobian(f"cond(J_bar) = {cond:.3g} exceeds {self.cond_limit:.3g}")
            ctrl[:] = out[_O_CTRL:_O_CTRL + NV]
        return FastControlOutput(out, cond)

    @staticmethod
    def actuator_controls(out: ControlOutput) -> np.ndarray:
        """MuJoCo ``ctrl``: the platform wrench then the seven arm torques."""
        if type(out) is FastControlOutput:
            return out.buf[_O_CTRL:_O_CTRL + NV]
        return np.concatenate([out.u_p, out.tau[3:]])

    # ------------------------------------------------------------ analytic J_bar_dot
    def dynamics_at(self, q: np.ndarray, qdot: np.ndarray) -> dict[str, np.ndarray]:
        """``M``, ``M_dot``, ``J1``, ``J1_dot`` at ``(q, qdot)`` from the kernel's Newton-Euler passes."""
        d = self.plant.set_state(q, qdot)
        M = np.zeros((NV, NV))
        J1 = np.zeros((M1, NV))
        J1d = np.zeros((M1, NV))
        Mdot = np.zeros((NV, NV))
        _dynamics_matrices(d.qvel, d.cdof, d.cinert, d.crb, d.subtree_com, d.site_xpos,
                           np.ascontiguousarray(self.plant.model.dof_armature), self._topo,
                           np.zeros_like(self._W6), np.zeros_like(self._WV), M, J1, J1d, Mdot)
        return {"M": M, "M_dot": Mdot, "J1": J1, "J1_dot": J1d}

    def gravity_and_coriolis(self, q: np.ndarray, qdot: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``g(q)`` and ``C(q, qdot) x`` from the kernel's Newton-Euler passes (eq. 2)."""
        d = self.plant.set_state(q, qdot)
        g = np.zeros(NV)
        cx = np.zeros(NV)
        _dynamics_vectors(d.qvel, d.cdof, d.cinert, self._topo, np.ascontiguousarray(self.plant.model.opt.gravity),
                          np.ascontiguousarray(x, dtype=float), np.zeros_like(self._W6), np.zeros_like(self._WV), g, cx)
        return g, cx

    def J_bar_dot(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Analytic ``J_bar_dot`` (controller.md): ``J1_dot`` and the derivative of ``N`` (eqs. 5-6).

        ``A = M^-1``, ``A_dot = -A M_dot A``;
        ``Lambda1_dot = -Lambda1 (J1_dot A J1^T + J1 A J1_dot^T + J1 A_dot J1^T) Lambda1``;
        ``J1^{M+}_dot = A_dot J1^T Lambda1 + A J1_dot^T Lambda1 + A J1^T Lambda1_dot``;
        ``N_dot = -(J1_dot^T J1^{M+T} + J1^T J1^{M+}_dot^T)``; ``J_bar2_dot = J2 N_dot^T``.
        """
        k = self.dynamics_at(q, qdot)
        M, Md, J1, J1d = k["M"], k["M_dot"], k["J1"], k["J1_dot"]
        J2 = self.task2.jacobian()
        A = np.linalg.inv(M)
        Ad = -A @ Md @ A
        if not self.projection:
            return np.vstack([J1d, np.zeros((M2, NV))])
        Lam1 = np.linalg.inv(J1 @ A @ J1.T)
        Lam1d = -Lam1 @ (J1d @ A @ J1.T + J1 @ A @ J1d.T + J1 @ Ad @ J1.T) @ Lam1
        J1Mp = A @ J1.T @ Lam1
        J1Mpd = Ad @ J1.T @ Lam1 + A @ J1d.T @ Lam1 + A @ J1.T @ Lam1d
        Nd = -(J1d.T @ J1Mp.T + J1.T @ J1Mpd.T)
        return np.vstack([J1d, J2 @ Nd.T])


def make_fast_controller(plant: Plant, mode: Mode = "passive", **options) -> FastHierarchicalController:
    """A :class:`FastHierarchicalController` (what ``make_controller`` returns by default)."""
    return FastHierarchicalController(plant, mode=mode, **options)


__all__ = ["FastHierarchicalController", "FastControlOutput", "make_fast_controller"]
