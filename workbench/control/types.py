"""The controller's types: gains, task references, outputs, the ``Controller`` protocol.

Both implementations (:mod:`workbench.control.clear`, the oracle, and
:mod:`workbench.control.compiled`) share these; nothing here imports either.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from workbench.scenario import MODES  # noqa: F401  (one home of the swing-axis modes)

Mode = Literal["passive", "paper"]


class SingularJacobian(RuntimeError):
    """``cond(J_bar)`` exceeded the controller's threshold."""


@dataclass(frozen=True)
class Gains:
    """Critically damped, ``Lambda``-weighted PD gains: ``F_i = Lambda_i (a_ff - w^2 e - 2 zeta w e_dot)``."""

    omega1: float = 40.0  # task 1 bandwidth [rad/s]
    omega2: float = 20.0  # task 2 bandwidth [rad/s]
    zeta: float = 1.0


@dataclass(frozen=True)
class TaskReference:
    """Task-2 joint references ``[q4, q5, q6, q7]`` with optional velocity/acceleration feedforward."""

    q: np.ndarray  # (4,) for q4, q5, q6, q7
    qd: np.ndarray = field(default_factory=lambda: np.zeros(4))
    qdd: np.ndarray = field(default_factory=lambda: np.zeros(4))

    @classmethod
    def elbows(cls, q5: float, q7: float, qd5: float = 0.0, qd7: float = 0.0,
               qdd5: float = 0.0, qdd7: float = 0.0) -> TaskReference:
        """``x2_ref[2:5] = [0, q5_ref, 0, q7_ref]`` (paper section 4)."""
        return cls(np.array([0.0, q5, 0.0, q7]), np.array([0.0, qd5, 0.0, qd7]),
                   np.array([0.0, qdd5, 0.0, qdd7]))


@dataclass
class ControlOutput:
    """``tau`` and its parts (eq. 9), plus the quantities a trace records."""

    tau: np.ndarray
    g: np.ndarray
    tau_u: np.ndarray
    JbarT_F: np.ndarray
    u_p: np.ndarray  # platform wrench (F_x, F_y, tau_z) = J_u^-T tau[0:3]
    e1: np.ndarray
    v: np.ndarray
    F: np.ndarray
    cond: float


@dataclass
class Decomposition:
    """The hierarchy's matrices at one state (eqs. 5-8)."""

    M: np.ndarray
    Minv: np.ndarray
    J1: np.ndarray
    J2: np.ndarray
    N: np.ndarray
    J_bar: np.ndarray
    J_bar_inv: np.ndarray
    Lambda: np.ndarray
    Lambda1: np.ndarray
    Lambda2: np.ndarray

