r"""The reduced planar swing of :class:`~baselines.trajopt.ocp.PlanarSwing` in closed form: small enough to re-solve.

On the planar manifold ``q = q_home + B r``, ``r = (q2, q5, q7)``, the axes of q2 (+y) and of q5,
q7, q10 (-y) are parallel and every other joint is held, so each body turns in the plane through
one of the absolute angles ``0, q2, q2 - q5, q2 - q5 - q7`` (the wrist's counter-rotation keeps
the last links at 0).  A body's height is then linear in the cosines and sines of its angle, and
the kinetic coupling of two bodies in those of the difference of their angles, so the potential
energy ``V``, the swing's gravity torque ``g2 = dV/dq2`` and the momentum row ``M[q2,:] B`` are
trigonometric polynomials over the 14 angles ``n . r`` with ``n2 in {0, 1}``, ``n5, n7 in {-1, 0, 1}``
(one of each pair ``+-n``):

    f(r) = c_0 + sum_n (a_n cos(n . r) + b_n sin(n . r)).                           (C1)

:class:`CompactSwing` finds the 27 coefficients of each function by least squares on a fixed grid
of ``r`` from the RNEA-based model (nothing typed in), and refuses a plant where (C1) is not exact
(a residual above ``1e-9`` of the function's scale: a joint off the plane, a changed chain).  Its
interval map is :meth:`~baselines.trajopt.ocp.PlanarSwing.interval_function`'s RK4, operation for
operation, on (C1): the same numbers to rounding (``tests/baselines/trajopt/test_compact.py``), with
an expression graph about 100 times smaller, so a receding-horizon solve takes milliseconds.
"""

from __future__ import annotations

import itertools
from typing import Any

import casadi as ca
import numpy as np

from baselines.trajopt.ocp import NU, NX, PlanarSwing, interval_step

#: the integer combinations ``n = (n2, n5, n7)`` of (C1), one of each ``+-n`` pair
ANGLES: tuple[tuple[int, int, int], ...] = tuple(
    n for n in itertools.product((0, 1), (-1, 0, 1), (-1, 0, 1))
    if n != (0, 0, 0) and (n[0] == 1 or (n[1], n[2]) > (0, 0) or (n[1] == 0 and n[2] > 0)))
#: the largest residual of (C1), relative to the function's largest value on the grid, accepted as exact
EXACT = 1e-9


def basis(r: Any) -> Any:
    """The 27 functions of (C1) at ``r`` (CasADi symbols or a numpy ``(3,)`` or ``(n, 3)`` array)."""
    if isinstance(r, (ca.SX, ca.MX, ca.DM)):
        cols = [1]
        for n in ANGLES:
            a = n[0] * r[0] + n[1] * r[1] + n[2] * r[2]
            cols += [ca.cos(a), ca.sin(a)]
        return ca.vertcat(*cols)
    R = np.atleast_2d(np.asarray(r, dtype=float))
    A = R @ np.array(ANGLES, dtype=float).T
    out = np.empty((len(R), 1 + 2 * len(ANGLES)))
    out[:, 0] = 1.0
    out[:, 1::2], out[:, 2::2] = np.cos(A), np.sin(A)
    return out


def fit_grid() -> np.ndarray:
    """The fixed grid of ``r`` the coefficients are fitted on: 9 x 9 x 9 points over ``q2, q5, q7 in [-pi, pi)``."""
    g = np.linspace(-np.pi, np.pi, 9, endpoint=False)
    return np.array(list(itertools.product(g, g, g)))


class CompactSwing:
    """:class:`~baselines.trajopt.ocp.PlanarSwing`'s ``row``, ``g2`` and ``V`` as (C1), fitted and checked exact."""

    def __init__(self, swing: PlanarSwing) -> None:
        self.swing = swing
        self.m22_home = swing.m22_home
        self.B = swing.B
        R = fit_grid()
        Phi = basis(R)
        row = np.array([np.array(swing.row(r)).ravel() for r in R])
        g2 = np.array([-float(swing.p2dot(r, np.zeros(3))) for r in R])
        V = np.array([float(swing.V(r)) for r in R])
        self.coef: dict[str, np.ndarray] = {}
        for name, y in (("row", row), ("g2", g2[:, None]), ("V", V[:, None])):
            c, *_ = np.linalg.lstsq(Phi, y, rcond=None)
            resid = float(np.max(np.abs(Phi @ c - y)))
            scale = float(np.max(np.abs(y - y.mean(axis=0))))
            if resid > EXACT * max(scale, 1.0):
                raise ValueError(f"the planar swing's {name} is not a trigonometric polynomial of (C1) "
                                 f"(residual {resid:.2e}, scale {scale:.2e}): this plant needs the full model")
            self.coef[name] = c
        g2_off_swing = np.abs(self.coef["g2"][1:, 0].reshape(-1, 2)[[n[0] == 0 for n in ANGLES]])
        if g2_off_swing.size and float(g2_off_swing.max()) > EXACT * float(np.max(np.abs(g2))):
            raise ValueError("the swing's gravity torque depends on the elbows alone: (C2) does not apply")
        r = ca.SX.sym("r", 3)
        phi = basis(r)
        self.row = ca.Function("row_c1", [r], [ca.mtimes(ca.DM(self.coef["row"]).T, phi)])
        self.g2 = ca.Function("g2_c1", [r], [ca.mtimes(ca.DM(self.coef["g2"]).T, phi)])
        self.V = ca.Function("V_c1", [r], [ca.mtimes(ca.DM(self.coef["V"]).T, phi)])

    def qd2(self, r: Any, p2: Any, qd57: Any) -> Any:
        """``qdot2 = (p2 - M[q2,:] B[:,1:] (qd5, qd7)) / (M[q2,:] B[:,0])`` (as :meth:`PlanarSwing.qd2`)."""
        row = self.row(r)
        return (p2 - row[1] * qd57[0] - row[2] * qd57[1]) / row[0]

    def p2dot(self, r: Any, rd: Any) -> Any:
        """``dp2/dt = -g2(r)`` (as :attr:`PlanarSwing.p2dot`; ``rd`` does not enter)."""
        return -self.g2(r)

    def swing_energy(self, q2: Any, p2: Any) -> Any:
        """The swing's energy with the elbows at home: ``V(q2, 0, 0) - V(0) + p2^2 / (2 M[q2,:] B[:,0])`` [J].

        The amplitude ``A`` it corresponds to solves ``V(A, 0, 0) - V(0) = E``; the elbows' own
        velocities do not enter it, so a plan cannot raise it by moving them at the horizon's end.
        """
        r = ca.vertcat(q2, 0, 0)
        return self.V(r) - float(self.V(ca.DM.zeros(3))) + 0.5 * p2 * p2 / self.row(r)[0]

    def oscillation_energy(self, r: Any, p2: Any) -> Any:
        """The swing's energy about the equilibrium of its current posture, the elbows frozen [J]:

            E = p2^2 / (2 M[q2,:] B[:,0]) + W(r) - W(q2_eq, q5, q7),   dW/dq2 = g2,   g2(q2_eq, q5, q7) = 0.   (C2)

        ``W`` is the work of the swing's gravity torque (not the manifold's potential, which also holds
        the wrist's counter-rotation).  With (C1), ``g2 = c + a(q5, q7) cos q2 + b(q5, q7) sin q2 =
        c + R cos(q2 - phi)``, so ``W = c q2 + R sin(q2 - phi)`` and the stable equilibrium is
        ``q2_eq = phi - acos(-c / R)``, all in closed form.  Neither the elbows' velocities nor a shift of
        the swing's centre by the posture enter (C2); it is zero at rest at the equilibrium.
        """
        cg = self.coef["g2"][:, 0]
        a = b = 0
        for i, n in enumerate(ANGLES):
            an, bn = float(cg[1 + 2 * i]), float(cg[2 + 2 * i])
            if n[0] != 1:  # the fit leaves these at rounding (checked in __init__)
                continue
            beta = n[1] * r[1] + n[2] * r[2]
            a = a + an * ca.cos(beta) + bn * ca.sin(beta)
            b = b - an * ca.sin(beta) + bn * ca.cos(beta)
        c = float(cg[0])
        R = ca.sqrt(a * a + b * b)
        phi = ca.atan2(b, a)
        q2_eq = phi - ca.acos(-c / R)

        def W(q2: Any) -> Any:
            return c * q2 + R * ca.sin(q2 - phi)

        # q2 - q2_eq taken into (-pi, pi]: the swing about the equilibrium nearest to it
        d = r[0] - q2_eq
        d = ca.atan2(ca.sin(d), ca.cos(d))
        return 0.5 * p2 * p2 / self.row(r)[0] + W(q2_eq + d) - W(q2_eq)

    def interval_function(self, h: float, substeps: int, a_max: float) -> ca.Function:
        """``(x, u) -> x1``: one interval of :meth:`PlanarSwing.interval_function` (RK4 on the swing,
        exact elbows) on (C1); ``x = (q2, p2/m22, q5, q7, qd5, qd7)``, ``u = (qdd5, qdd7) / a_max``."""
        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        x1 = interval_step(self, x, a_max * u, h, substeps)
        return ca.Function("interval_c1", [x, u], [x1], ["x0", "u"], ["x1"])

    def joint_speeds(self, x: Any) -> Any:
        """``qdot = B (qd2, qd5, qd7)`` (all 10) at state ``x``."""
        r = ca.vertcat(x[0], x[2], x[3])
        qd2 = self.qd2(r, self.m22_home * x[1], x[4:6])
        return ca.mtimes(ca.DM(self.B), ca.vertcat(qd2, x[4], x[5]))


__all__ = ["ANGLES", "CompactSwing", "basis", "fit_grid"]
