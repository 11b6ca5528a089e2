"""The kinematic tree's passes: velocities, ``M`` (CRBA), ``g`` and ``C x`` (Newton-Euler), ``J1`` (eqs. 2, 4).

Each pass reads MuJoCo's position-stage quantities (``cdof``, ``cinert``, ``crb``,
``subtree_com``, the site pose) and propagates velocities from ``qvel`` itself, so a
position-stage ``MjData`` suffices.  Algorithms: Featherstone, *Rigid Body Dynamics
Algorithms* (2008), ch. 5-6 (recursive Newton-Euler, composite rigid bodies), as MuJoCo's
``mj_comVel``, ``mj_crb``, ``mj_rne``, ``mj_jacSite`` and ``mj_jacDot`` implement them.  The exact
``C(q, qdot) x`` is the symmetric bilinear form of the velocity terms, and ``M_dot z`` the time
derivative of ``M z`` (derivations: ``docs/compiled_controller.md``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from workbench.control.kernels.spatial import cross_force, cross_motion, mul_inert
from workbench.control.layout import JIT, N_WV, TOPO_HEAD
from workbench.plant.model import NV
from workbench.plant.tasks import M1


@njit(inline="always", **JIT)
def topology(topo: np.ndarray) -> tuple:
    """The arrays of the ``topo`` vector (layout: :mod:`workbench.control.layout`, ``TOPO_HEAD``).

    ``nv`` is the compile-time :data:`~workbench.plant.model.NV` (the buffer layout's width; the
    controller refuses a model with another ``topo[1]``): loops of a known length unroll and
    vectorise across their independent lanes, every sum still taken in its order (the same bits).
    """
    nb, nv = topo[0], NV
    o = TOPO_HEAD
    parent = topo[o:o + nb]
    dofadr = topo[o + nb:o + 2 * nb]
    dofnum = topo[o + 2 * nb:o + 3 * nb]
    dof_body = topo[o + 3 * nb:o + 3 * nb + nv]
    dof_parent = topo[o + 3 * nb + nv:o + 3 * nb + 2 * nv]
    chain = topo[o + 3 * nb + 2 * nv:o + 3 * nb + 3 * nv]
    return nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain


# ----------------------------------------------------------------------------- dynamics (eq. 2)
@njit(**JIT)
def velocities(topo: np.ndarray, cdof: np.ndarray, qvel: np.ndarray, cvel: np.ndarray,
               cdof_dot: np.ndarray) -> None:
    """Body spatial velocities ``cvel`` and ``cdof_dot = cvel_pre x cdof`` (MuJoCo's mj_comVel)."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = topology(topo)
    for k in range(6):
        cvel[0, k] = 0.0
    for b in range(1, nb):
        p = parent[b]
        for k in range(6):
            cvel[b, k] = cvel[p, k]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            cross_motion(cvel[b], cdof[j], cdof_dot[j])
            for k in range(6):
                cvel[b, k] += cdof[j, k] * qvel[j]


@njit(**JIT)
def mass_matrix(topo: np.ndarray, crb: np.ndarray, cdof: np.ndarray, armature: np.ndarray, M: np.ndarray,
                buf: np.ndarray) -> None:
    """``M(q)`` of eq. (2) by the composite-rigid-body algorithm (MuJoCo's mj_crb), dense."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = topology(topo)
    for i in range(nv):
        for j in range(nv):
            M[i, j] = 0.0
    for i in range(nv):
        mul_inert(crb[dof_body[i]], cdof[i], buf)
        j = i
        while j >= 0:
            s = 0.0
            for k in range(6):
                s += cdof[j, k] * buf[k]
            M[i, j] = s
            M[j, i] = s
            j = dof_parent[j]
        M[i, i] += armature[i]


@njit(**JIT)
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


@njit(**JIT)
def gravity(topo: np.ndarray, cinert: np.ndarray, cdof: np.ndarray, grav: np.ndarray, a: np.ndarray,
            F: np.ndarray, out: np.ndarray) -> None:
    """``g(q)`` of eq. (2): Newton-Euler at zero velocity and acceleration (mj_rne's gravity part)."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = topology(topo)
    a[0] = a[1] = a[2] = 0.0
    a[3], a[4], a[5] = -grav[0], -grav[1], -grav[2]
    for b in range(1, nb):
        mul_inert(cinert[b], a, F[b])
    _project_body_forces(nb, nv, parent, dof_body, cdof, F, out)


@njit(**JIT)
def coriolis_product(topo: np.ndarray, cinert: np.ndarray, cdof: np.ndarray, cvel: np.ndarray,
                     cdof_dot: np.ndarray, qvel: np.ndarray, x: np.ndarray, U: np.ndarray, A: np.ndarray,
                     F: np.ndarray, t1: np.ndarray, t2: np.ndarray, t3: np.ndarray, out: np.ndarray) -> None:
    """``C(q, qdot) x = B(qdot, x)``: the symmetric bilinear form of the velocity terms.

    MuJoCo's bias ``c(qdot) = sum_b J_b^T [I_b (sum_j cdof_dot_j(qdot) qdot_j) + V_b x* I_b V_b]``
    is quadratic in ``qdot``; ``B`` is its polarisation (controller.md), evaluated in one
    Newton-Euler pass: ``V_b(x)`` and ``V_pre,j(x) x cdof_j`` alongside MuJoCo's ``cvel``,
    ``cdof_dot``.
    """
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = topology(topo)
    for k in range(6):
        U[0, k] = 0.0
        A[0, k] = 0.0
    for b in range(1, nb):
        p = parent[b]
        for k in range(6):
            U[b, k] = U[p, k]
            A[b, k] = A[p, k]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            cross_motion(U[b], cdof[j], t1)
            for k in range(6):
                A[b, k] += 0.5 * (cdof_dot[j, k] * x[j] + t1[k] * qvel[j])
                U[b, k] += cdof[j, k] * x[j]
        mul_inert(cinert[b], A[b], F[b])
        mul_inert(cinert[b], U[b], t1)
        cross_force(cvel[b], t1, t2)
        mul_inert(cinert[b], cvel[b], t1)
        cross_force(U[b], t1, t3)
        for k in range(6):
            F[b, k] += 0.5 * (t2[k] + t3[k])
    _project_body_forces(nb, nv, parent, dof_body, cdof, F, out)


@njit(**JIT)
def mass_matrix_dot_product(topo: np.ndarray, cinert: np.ndarray, cdof: np.ndarray, cvel: np.ndarray,
                            cdof_dot: np.ndarray, z: np.ndarray, U: np.ndarray, A: np.ndarray, F: np.ndarray,
                            H: np.ndarray, t1: np.ndarray, t2: np.ndarray, t3: np.ndarray, out: np.ndarray) -> None:
    """``M_dot z`` (``= (C + C^T) z``) by differentiating ``M z = sum_b J_b^T I_b J_b z`` in time.

    ``d/dt (M z) = sum_b [J_b_dot^T I_b J_b z + J_b^T I_b_dot J_b z + J_b^T I_b J_b_dot z]`` with
    ``I_b_dot y = V_b x* (I_b y) - I_b (V_b x y)`` and ``J_b_dot`` the ``cdof_dot`` columns.
    """
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = topology(topo)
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
        mul_inert(cinert[b], U[b], H[b])  # h_b = I_b u_b
        mul_inert(cinert[b], A[b], F[b])  # I_b alpha_b
        cross_force(cvel[b], H[b], t1)  # V_b x* (I_b u_b)
        cross_motion(cvel[b], U[b], t2)
        mul_inert(cinert[b], t2, t3)  # I_b (V_b x u_b)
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


@njit(**JIT)
def velocity_products(topo: np.ndarray, cinert: np.ndarray, cdof: np.ndarray, cvel: np.ndarray,
                      cdof_dot: np.ndarray, qvel: np.ndarray, x1: np.ndarray, x2: np.ndarray, W6: np.ndarray,
                      WV: np.ndarray, cx1: np.ndarray, cx2: np.ndarray, mx1: np.ndarray) -> None:
    """``C x1``, ``C x2`` and ``M_dot x1`` in one Newton-Euler sweep (as :func:`coriolis_product`
    and :func:`mass_matrix_dot_product`, sharing the recursion of ``V(x1)`` and ``I_b V_b``)."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = topology(topo)
    U1, U2, A1, A2, Al = W6[6], W6[7], W6[8], W6[9], W6[10]
    F1, F2, Fm, Hm = W6[11], W6[12], W6[13], W6[14]
    t1, t2, t3, t4, t5 = WV[N_WV - 5, :6], WV[N_WV - 4, :6], WV[N_WV - 3, :6], WV[N_WV - 2, :6], WV[N_WV - 1, :6]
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
            cross_motion(U1[b], cdof[j], t1)
            cross_motion(U2[b], cdof[j], t2)
            qj, aj, bj = qvel[j], x1[j], x2[j]
            for k in range(6):
                A1[b, k] += 0.5 * (cdof_dot[j, k] * aj + t1[k] * qj)
                A2[b, k] += 0.5 * (cdof_dot[j, k] * bj + t2[k] * qj)
                Al[b, k] += cdof_dot[j, k] * aj
                U1[b, k] += cdof[j, k] * aj
                U2[b, k] += cdof[j, k] * bj
        I = cinert[b]
        mul_inert(I, cvel[b], t3)  # I V
        mul_inert(I, U1[b], Hm[b])  # I U1 (h_b of M_dot x1)
        cross_force(cvel[b], Hm[b], t1)  # V x* I U1
        cross_force(U1[b], t3, t2)  # U1 x* I V
        mul_inert(I, A1[b], F1[b])
        mul_inert(I, Al[b], Fm[b])
        cross_motion(cvel[b], U1[b], t4)
        mul_inert(I, t4, t5)  # I (V x U1)
        for k in range(6):
            F1[b, k] += 0.5 * (t1[k] + t2[k])
            Fm[b, k] += t1[k] - t5[k]
        mul_inert(I, U2[b], t4)
        cross_force(cvel[b], t4, t1)
        cross_force(U2[b], t3, t2)
        mul_inert(I, A2[b], F2[b])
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
@njit(**JIT)
def task1_jacobians(topo: np.ndarray, cdof: np.ndarray, cdof_dot: np.ndarray, cvel: np.ndarray,
                    subtree_com: np.ndarray, site_xpos: np.ndarray, J1: np.ndarray, J1d: np.ndarray) -> None:
    """``J1`` (eq. 4) and ``J1_dot`` at the end-effector site (what mj_jacSite / mj_jacDot give)."""
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = topology(topo)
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


@njit(**JIT)
def dynamics_matrices(qvel: np.ndarray, cdof: np.ndarray, cinert: np.ndarray, crb: np.ndarray,
                      subtree_com: np.ndarray, site_xpos: np.ndarray, armature: np.ndarray, topo: np.ndarray,
                      W6: np.ndarray, WV: np.ndarray, M: np.ndarray, J1: np.ndarray, J1d: np.ndarray,
                      Mdot: np.ndarray) -> None:
    """``M``, ``J1``, ``J1_dot`` and the full ``M_dot`` (columns ``M_dot e_k``) for analysis and tests."""
    nv = topo[1]
    cvel, cdd, U, Ab, Fb, Hb = W6[0], W6[1], W6[2], W6[3], W6[4], W6[5]
    t1, t2, t3, e, col = WV[0], WV[1], WV[2], WV[3], WV[4]
    velocities(topo, cdof, qvel, cvel, cdd)
    mass_matrix(topo, crb, cdof, armature, M, t1)
    task1_jacobians(topo, cdof, cdd, cvel, subtree_com, site_xpos, J1, J1d)
    for k in range(nv):
        for i in range(nv):
            e[i] = 0.0
        e[k] = 1.0
        mass_matrix_dot_product(topo, cinert, cdof, cvel, cdd, e, U, Ab, Fb, Hb, t1, t2, t3, col)
        for i in range(nv):
            Mdot[i, k] = col[i]


@njit(**JIT)
def dynamics_vectors(qvel: np.ndarray, cdof: np.ndarray, cinert: np.ndarray, topo: np.ndarray,
                     grav: np.ndarray, x: np.ndarray, W6: np.ndarray, WV: np.ndarray, g: np.ndarray,
                     cx: np.ndarray) -> None:
    """``g(q)`` and ``C(q, qdot) x`` (tests of the Newton-Euler passes against MuJoCo)."""
    cvel, cdd, U, Ab, Fb = W6[0], W6[1], W6[2], W6[3], W6[4]
    t1, t2, t3 = WV[0], WV[1], WV[2]
    velocities(topo, cdof, qvel, cvel, cdd)
    gravity(topo, cinert, cdof, grav, t1, Fb, g)
    coriolis_product(topo, cinert, cdof, cvel, cdd, qvel, x, U, Ab, Fb, t1, t2, t3, cx)


__all__ = ["topology", "velocities", "mass_matrix", "gravity", "coriolis_product", "mass_matrix_dot_product",
           "velocity_products", "task1_jacobians", "dynamics_matrices", "dynamics_vectors"]
