"""Task-consistent initial states, the hanging equilibrium and the swing energy.

An episode starts at rest with task 1 satisfied: given ``q2_0``, the joints that task 2 does
not hold (``q3, q8, q9, q10``; ``q1 = 0``) are solved by Newton's method so that the
end-effector's y and orientation equal the task-1 reference.  The hanging equilibrium is the
``q2`` at which the gravity torque on the (passive) swing axis vanishes for that family of
states.  Swing energy is the total mechanical energy relative to the hanging equilibrium.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from workbench.plant.checks import FREE_JOINTS
from workbench.plant.model import NV, Q2, Plant
from workbench.plant.tasks import Task1

_EPS = float(np.finfo(float).eps)


def consistent_configuration(plant: Plant, task1: Task1, q2: float, q_arm: np.ndarray | None = None,
                             tol: float = 1e-13, max_iter: int = 50) -> np.ndarray:
    """Configuration with ``q2`` given, ``q4..q7`` at home (or ``q_arm``), task-1 error zero."""
    q = plant.home_q.copy()
    q[Q2] = q2
    if q_arm is not None:
        q[3:7] = q_arm
    cols = list(FREE_JOINTS)
    for _ in range(max_iter):
        d = plant.set_state(q, np.zeros(NV))
        e = task1.error(d)[:4]
        if np.max(np.abs(e)) < tol:
            return q
        J = task1.jacobian(d)[:4][:, cols]
        q[cols] -= np.linalg.solve(J, e)
    raise RuntimeError(f"no task-consistent configuration for q2 = {q2}: residual {np.abs(e).max():.3g}")


def bracketed_root(f: Callable[[float], float], a: float, b: float, xtol: float = 1e-14,
                   max_iter: int = 100) -> float:
    """A root of ``f`` in ``[a, b]``, where ``f(a)`` and ``f(b)`` differ in sign: Brent's method.

    Inverse quadratic interpolation or the secant where they make progress, bisection where not
    (R. P. Brent, *Algorithms for Minimization without Derivatives*, 1973, ch. 4), to within
    ``xtol + 4 eps |x|``: what ``scipy.optimize.brentq`` does, written here because importing
    ``scipy.optimize`` is a start-up cost every process that starts an episode would pay.
    """
    fa, fb = f(a), f(b)
    if fa == 0.0:
        return a
    if fb == 0.0:
        return b
    if (fa > 0.0) == (fb > 0.0):
        raise ValueError(f"f({a:g}) = {fa:g} and f({b:g}) = {fb:g} have the same sign: no bracketed root")
    c, fc = a, fa
    d = e = b - a
    for _ in range(max_iter):
        if (fb > 0.0) == (fc > 0.0):  # keep the root between b and c
            c, fc = a, fa
            d = e = b - a
        if abs(fc) < abs(fb):  # b the better end
            a, b, c = b, c, b
            fa, fb, fc = fb, fc, fb
        tol = 2.0 * _EPS * abs(b) + 0.5 * xtol
        m = 0.5 * (c - b)
        if abs(m) <= tol or fb == 0.0:
            return b
        if abs(e) >= tol and abs(fa) > abs(fb):
            s = fb / fa
            if a == c:  # secant
                p, q = 2.0 * m * s, 1.0 - s
            else:  # inverse quadratic interpolation through a, b, c
                q, r = fa / fc, fb / fc
                p = s * (2.0 * m * q * (q - r) - (b - a) * (r - 1.0))
                q = (q - 1.0) * (r - 1.0) * (s - 1.0)
            if p > 0.0:
                q = -q
            else:
                p = -p
            if 2.0 * p < min(3.0 * m * q - abs(tol * q), abs(e * q)):  # the step stays inside: take it
                e, d = d, p / q
            else:
                d = e = m
        else:
            d = e = m
        a, fa = b, fb
        b += d if abs(d) > tol else math.copysign(tol, m)
        fb = f(b)
    raise RuntimeError(f"no root to {xtol:g} in {max_iter} iterations (last {b!r}, f = {fb:g})")


def hanging_equilibrium(plant: Plant, task1: Task1) -> np.ndarray:
    """The configuration at which gravity exerts no torque on q2 (passive swing axis at rest)."""

    def g2(q2: float) -> float:
        return float(plant.gravity(consistent_configuration(plant, task1, q2))[Q2])

    q2_eq = bracketed_root(g2, -0.2, 0.2, xtol=1e-14)
    return consistent_configuration(plant, task1, q2_eq)


@dataclass
class SwingEnergy:
    """``E(q, qdot) = T + V(q) - V(q_eq)``: energy relative to the hanging equilibrium."""

    plant: Plant
    V_eq: float

    @classmethod
    def about(cls, plant: Plant, q_eq: np.ndarray) -> SwingEnergy:
        return cls(plant, plant.potential_energy(q_eq))

    def __call__(self, q: np.ndarray, qdot: np.ndarray) -> float:
        return self.plant.kinetic_energy(q, qdot) + self.plant.potential_energy(q) - self.V_eq

    def of_swing(self, task1: Task1, amplitude: float, q2_eq: float = 0.0) -> float:
        """Energy of a swing of the given amplitude: potential at rest at ``q2_eq + amplitude``."""
        q = consistent_configuration(self.plant, task1, q2_eq + amplitude)
        return self.plant.potential_energy(q) - self.V_eq
