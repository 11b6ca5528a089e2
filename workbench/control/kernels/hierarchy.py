"""The hierarchy's control kernel: paper eqs. 5-9 at one state, in one compiled call.

Task-1 error (eq. 3), ``M``, ``g``, ``J1`` and ``J1_dot`` (eqs. 2, 4), ``Lambda1``, ``J1^{M+}``,
``N``, ``J_bar``, ``Lambda2``, ``J_bar^-1`` (eqs. 5-8), the conditioning of ``J_bar``, the
cross-coupling compensation ``tau_u = J_bar^T [mu12 v2; mu21 v1]`` (eqs. 8-9, Dietrich & Ott,
IEEE T-RO 36(1) 2020), the task forces, ``tau = g + tau_u + J_bar^T F`` (eq. 9) and the
platform wrench ``u_p = J_u^-T tau[0:3]`` (eq. 1).  Buffer layout:
:mod:`workbench.control.layout`; derivations: ``docs/compiled_controller.md``.

The loops over the dofs run to the compile-time ``nv = NV`` that
:func:`~workbench.control.kernels.newton_euler.topology` gives (the layout's width): LLVM unrolls
and vectorises them across independent lanes (why the bound is a compile-time constant), every
sum still taken in its order, so the results are the same bit for bit as with a run-time bound.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from workbench.control.kernels.linalg import (
    back_rows,
    cholesky,
    gram_inverse,
    lu_inverse,
    sigma_max,
    solve_rows,
    solve_vec,
)
from workbench.control.kernels.newton_euler import (
    gravity,
    mass_matrix,
    task1_jacobians,
    topology,
    velocities,
    velocity_products,
)
from workbench.control.kernels.spatial import rotvec
from workbench.control.layout import (
    JIT,
    O_CTRL,
    O_E1,
    O_F,
    O_G,
    O_JF,
    O_TAU,
    O_TAUU,
    O_UP,
    O_V,
    P_ARM,
    P_C1,
    P_C2,
    P_COMP,
    P_GRAV,
    P_K1,
    P_K2,
    P_LIMIT,
    P_PASSIVE,
    P_PROJ,
    P_Q1REF,
    P_RREF,
    P_YREF,
    S_AJ,
    S_G,
    S_GJ,
    S_J1D,
    S_JB,
    S_JBI,
    S_JBIT,
    S_L,
    S_LAM,
    S_LAM1,
    S_LAM2,
    S_LG,
    S_LS,
    S_M,
    S_S,
    S_WL,
)
from workbench.plant.model import NV, Q2
from workbench.plant.tasks import M1, M2, TASK2_JOINTS

_TASK2 = np.array(TASK2_JOINTS, dtype=np.int64)
_Q2 = Q2


@njit(**JIT)
def _task_coriolis(L: np.ndarray, nv: int, Jb: np.ndarray, J1d: np.ndarray, cx: np.ndarray, x: np.ndarray,
                   ax: np.ndarray, out: np.ndarray) -> None:
    """``out = J_bar M^-1 (C x) - [J1_dot x; 0]``: the bracket of ``mu x`` (eq. 8) before ``Lambda``."""
    solve_vec(L, nv, cx, ax)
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


@njit(**JIT)
def actuator_controls(act_moment: np.ndarray, act_rowadr: np.ndarray, act_colind: np.ndarray,
                      act_rownnz: np.ndarray, tau: np.ndarray, GJ: np.ndarray, u_p: np.ndarray,
                      ctrl: np.ndarray) -> None:
    """``u_p = J_u^-T tau[0:3]`` (eq. 1, ``J_u`` from MuJoCo's actuator moments) and ``ctrl = [u_p, tau[3:]]``.

    ``GJ``: scratch, at least 3 x 4.  Gaussian elimination with partial pivoting on ``[J_u^T | tau[0:3]]``.
    """
    nv = NV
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
    for c in range(3):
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


@njit(**JIT)
def control(qpos: np.ndarray, qvel: np.ndarray, cdof: np.ndarray, cinert: np.ndarray, crb: np.ndarray,
            subtree_com: np.ndarray, site_xpos: np.ndarray, site_xmat: np.ndarray, act_moment: np.ndarray,
            act_rowadr: np.ndarray, act_colind: np.ndarray, act_rownnz: np.ndarray, ref_q: np.ndarray,
            ref_qd: np.ndarray, ref_qdd: np.ndarray, params: np.ndarray, topo: np.ndarray, W2: np.ndarray,
            W6: np.ndarray, WV: np.ndarray, warm: np.ndarray, out: np.ndarray,
            ctrl_out: np.ndarray) -> tuple[int, float, float]:
    """Paper eqs. 5-9 at one state; writes ``out`` (layout ``O_*``), ``J_bar`` stays in ``W2[S_JB]``.

    ``ctrl_out`` receives the actuator controls too when the state is accepted without an SVD
    (status 0 and the conditioning bound within ``cond_limit``).

    Returns ``(status, cond, frobenius_bound)``: status 0 ok, 1 the conditioning iteration did
    not settle (the caller takes an SVD), 2 a factorisation failed (singular).
    """
    nb, nv, parent, dofadr, dofnum, dof_body, dof_parent, chain = topology(topo)
    k1, c1, k2, c2 = params[P_K1], params[P_C1], params[P_K2], params[P_C2]
    passive = params[P_PASSIVE] != 0.0
    projection = params[P_PROJ] != 0.0
    compensation = params[P_COMP] != 0.0

    M, L, Jb, JbiT, Lam, GJ, Jbi = W2[S_M], W2[S_L], W2[S_JB], W2[S_JBIT], W2[S_LAM], W2[S_GJ], W2[S_JBI]
    J1d, AJ, WL, S, Ls, Lam1, Lam2 = W2[S_J1D], W2[S_AJ], W2[S_WL], W2[S_S], W2[S_LS], W2[S_LAM1], W2[S_LAM2]
    cvel, cdd, Fb = W6[0], W6[1], W6[4]
    t1, t2, x1, x2, cx1, cx2, mx1, ax = WV[0], WV[1], WV[3], WV[4], WV[5], WV[6], WV[7], WV[8]
    yv, r1, r2, r3, coupled, tv = WV[9], WV[10], WV[11], WV[12], WV[13], WV[14]

    tau = out[O_TAU:O_TAU + nv]
    g = out[O_G:O_G + nv]
    tau_u = out[O_TAUU:O_TAUU + nv]
    JF = out[O_JF:O_JF + nv]
    u_p = out[O_UP:O_UP + 3]
    e1 = out[O_E1:O_E1 + M1]
    v = out[O_V:O_V + nv]
    F = out[O_F:O_F + nv]
    ctrl = out[O_CTRL:O_CTRL + nv]

    # ---- task-1 error (eq. 3): [y_e - y_ref, rotvec(R R_ref^T), q1 - q1_ref]
    site = topo[2]
    Rs = site_xmat[site]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += Rs[3 * i + k] * params[P_RREF + 3 * j + k]
            GJ[i, j] = s
    e1[0] = site_xpos[site, 1] - params[P_YREF]
    rotvec(GJ, t1)
    e1[1], e1[2], e1[3] = t1[0], t1[1], t1[2]
    e1[4] = qpos[0] - params[P_Q1REF]

    # ---- dynamics and kinematics at the state (eqs. 2, 4)
    velocities(topo, cdof, qvel, cvel, cdd)
    mass_matrix(topo, crb, cdof, params[P_ARM:P_ARM + nv], M, t1)
    if not cholesky(M, nv, L):
        return 2, math.inf, math.inf
    gravity(topo, cinert, cdof, params[P_GRAV:P_GRAV + 3], t2, Fb, g)
    task1_jacobians(topo, cdof, cdd, cvel, subtree_com, site_xpos, Jb, J1d)  # rows 0..M1-1 of J_bar

    # ---- eqs. 5-8: Lambda1, J1^{M+}, N, J_bar, Lambda2, J_bar^-1 (rows of J_bar^-T in JbiT)
    solve_rows(L, nv, Jb, 0, M1, WL, True)  # WL[a] = L^-1 J1[a]
    if not gram_inverse(WL, 0, M1, nv, S, Ls, Lam1):  # Lambda1 = (J1 M^-1 J1^T)^-1
        return 2, math.inf, math.inf
    for a in range(M1):
        for i in range(nv):
            AJ[a, i] = WL[a, i]
    back_rows(L, nv, AJ, 0, M1)  # AJ[a] = M^-1 J1[a]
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
        solve_rows(L, nv, Jb, M1, M2, WL, True)
        if not gram_inverse(WL, M1, M2, nv, S, Ls, Lam2):  # Lambda2 = (J_bar2 M^-1 J_bar2^T)^-1
            return 2, math.inf, math.inf
        for a in range(M1, nv):
            for i in range(nv):
                AJ[a, i] = WL[a, i]
        back_rows(L, nv, AJ, M1, M2)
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
        if not lu_inverse(Jb, nv, GJ, Jbi):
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
    s_a, ok_a = sigma_max(Jb, nv, W2[S_G], W2[S_LG], t1, warm[0])
    s_b, ok_b = sigma_max(JbiT, nv, W2[S_G], W2[S_LG], t1, warm[1])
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
        velocity_products(topo, cinert, cdof, cvel, cdd, qvel, x1, x2, W6, WV, cx1, cx2, mx1)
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
            solve_vec(L, nv, yv, ax)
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

    # ---- platform wrench u_p = J_u^-T tau[0:3] (eq. 1) and the actuator controls
    actuator_controls(act_moment, act_rowadr, act_colind, act_rownnz, tau, GJ, u_p, ctrl)
    if status == 0 and kappa_f <= params[P_LIMIT]:
        for i in range(nv):
            ctrl_out[i] = ctrl[i]
    return status, cond, kappa_f


def late_callees() -> list[tuple[Any, tuple[Any, ...]]]:
    """The kernels :func:`control` calls last, in the order it calls them, with the argument types it calls them with
    (all but the small :func:`actuator_controls`, its very last call, which it compiles itself).

    A cold compile of :func:`control` compiles its callees as its type inference reaches them, one
    after the other; the warm-up's helper process compiles these meanwhile
    (``workbench.sim.warmup``), so that ``control`` finds them in numba's disk cache when it
    gets there instead of compiling them itself.  The list is the tail of ``control``'s call order,
    in that order, and only as long as the helper, compiling them one after the other, still
    finishes each before ``control`` reaches it (adding the callee before them,
    ``task1_jacobians``, delays the last past that point).  The types are those of the call sites
    above: C-contiguous arrays and the compile-time sizes ``nv = NV``, ``M1``, ``M2`` (literals:
    :func:`~workbench.control.kernels.newton_euler.topology`).  A type that did not match would be
    compiled once more by ``control`` itself, never a wrong result; a test checks that none is.
    """
    from numba import types

    nv = types.literal(NV)
    v, m, t3, ti = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1], types.int64[::1]
    lit = types.literal
    return [
        (solve_rows, (m, nv, m, lit(M1), lit(M2), m, lit(True))),
        (gram_inverse, (m, lit(M1), lit(M2), nv, m, m, m)),
        (back_rows, (m, nv, m, lit(M1), lit(M2))),
        (lu_inverse, (m, nv, m, m)),
        (sigma_max, (m, nv, m, m, v, v)),
        (velocity_products, (ti, m, m, m, m, v, v, v, t3, m, v, v, v)),
        (_task_coriolis, (m, nv, m, m, v, v, v, v)),
    ]


__all__ = ["actuator_controls", "control", "late_callees"]
