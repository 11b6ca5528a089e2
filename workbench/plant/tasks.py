"""Task definitions of paper eq. (3): error, Jacobian and Jacobian derivative.

Task 1 (highest priority) ``x1 = [y_e, orientation, q1]``: end-effector position along world
y, end-effector orientation, platform yaw.  Orientation is controlled on the rotation vector
of ``R R_ref^T`` with the world angular-velocity Jacobian, so no Euler singularity enters the
control law; Euler angles are reported only.  In our frames the reference is the end-effector
pose that the home configuration gives (spec: plant.md, "Tasks").

Task 2 ``x2 = [q2, q4, q5, q6, q7]`` with reference ``[-, 0, q5_ref, 0, q7_ref]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from workbench.plant.model import NV, Q1, Q2, Q4, Q5, Q6, Q7, Plant

M1 = 5
M2 = 5
TASK2_JOINTS = (Q2, Q4, Q5, Q6, Q7)


def rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of a rotation matrix (log map of SO(3))."""
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = np.sin(angle)
    if angle < 1e-7:
        return 0.5 * w
    if np.pi - angle < 1e-6:  # near a half turn: axis from the symmetric part
        k = int(np.argmax(np.diag(R)))
        axis = R[:, k] + np.eye(3)[k]
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * s) * w


def euler_xyz(R: np.ndarray) -> np.ndarray:
    """Euler angles ``(phi, theta, psi)`` about x, y, z with ``R = Rz(psi) Ry(theta) Rx(phi)``."""
    theta = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    phi = np.arctan2(R[2, 1], R[2, 2])
    psi = np.arctan2(R[1, 0], R[0, 0])
    return np.array([phi, theta, psi])


@dataclass(frozen=True)
class Task1Reference:
    """Task-1 set point: end-effector y, rotation matrix, platform yaw."""

    y_e: float
    R: np.ndarray
    q1: float = 0.0


class Task1:
    """``x1 = [y_e, orientation, q1]`` (paper eq. 3)."""

    def __init__(self, plant: Plant, ref: Task1Reference) -> None:
        self.plant = plant
        self.ref = ref

    @staticmethod
    def home_reference(plant: Plant) -> Task1Reference:
        """Hold the end-effector pose that the home configuration gives."""
        d = plant.set_state(plant.home_q, np.zeros(NV))
        p, R = plant.ee_pose(d)
        return Task1Reference(y_e=float(p[1]), R=R, q1=0.0)

    def error(self, d: mujoco.MjData) -> np.ndarray:
        """``e1 = [y_e - y_ref, rotvec(R R_ref^T), q1 - q1_ref]``."""
        p, R = self.plant.ee_pose(d)
        e = np.empty(M1)
        e[0] = p[1] - self.ref.y_e
        e[1:4] = rotvec(R @ self.ref.R.T)
        e[4] = d.qpos[Q1] - self.ref.q1
        return e

    def jacobian(self, d: mujoco.MjData) -> np.ndarray:
        """``J1`` (5 x 10) of eq. (4): rows ``d y_e``, world angular velocity, ``d q1``."""
        jp, jr = self.plant.ee_jacobian(d)
        J = np.zeros((M1, NV))
        J[0] = jp[1]
        J[1:4] = jr
        J[4, Q1] = 1.0
        return J

    def jacobian_dot(self, d: mujoco.MjData) -> np.ndarray:
        """``J1_dot`` from ``mj_jacDot`` (velocities must be propagated in ``d``)."""
        jp, jr = self.plant.ee_jacobian_dot(d)
        Jd = np.zeros((M1, NV))
        Jd[0] = jp[1]
        Jd[1:4] = jr
        return Jd


class Task2:
    """``x2 = [q2, q4, q5, q6, q7]`` (paper eq. 3): a joint selection."""

    def __init__(self) -> None:
        J = np.zeros((M2, NV))
        for row, j in enumerate(TASK2_JOINTS):
            J[row, j] = 1.0
        self.J = J

    def value(self, q: np.ndarray) -> np.ndarray:
        return q[list(TASK2_JOINTS)].copy()

    def jacobian(self) -> np.ndarray:
        """``J2`` (5 x 10), constant."""
        return self.J


__all__ = ["Task1", "Task1Reference", "Task2", "rotvec", "euler_xyz",
           "M1", "M2", "TASK2_JOINTS", "Q5", "Q6", "Q7"]
