"""Task-consistent initial states, the hanging equilibrium and the swing energy.

An episode starts at rest with task 1 satisfied: given ``q2_0``, the joints that task 2 does
not hold (``q3, q8, q9, q10``; ``q1 = 0``) are solved by Newton's method so that the
end-effector's y and orientation equal the task-1 reference.  The hanging equilibrium is the
``q2`` at which the gravity torque on the (passive) swing axis vanishes for that family of
states.  Swing energy is the total mechanical energy relative to the hanging equilibrium.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from workbench.plant.model import NV, Q2, Q3, Q8, Q9, Q10, Plant
from workbench.plant.tasks import Task1

FREE_JOINTS = (Q3, Q8, Q9, Q10)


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


def hanging_equilibrium(plant: Plant, task1: Task1) -> np.ndarray:
    """The configuration at which gravity exerts no torque on q2 (passive swing axis at rest)."""

    def g2(q2: float) -> float:
        return float(plant.gravity(consistent_configuration(plant, task1, q2))[Q2])

    q2_eq = brentq(g2, -0.2, 0.2, xtol=1e-14)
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
