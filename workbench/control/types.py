"""The controller's types: gains, task references, outputs, the ``Controller`` protocol.

Both implementations (:mod:`workbench.control.clear`, the oracle, and
:mod:`workbench.control.compiled`) share these; nothing here imports either.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, Protocol, runtime_checkable

import numpy as np

from workbench.scenario import MODES  # noqa: F401  (one home of the swing-axis modes)

if TYPE_CHECKING:
    import mujoco

    from workbench.plant.tasks import Task1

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

    def as_buffer(self) -> np.ndarray:
        """The parts in the compiled controller's flat buffer layout (:mod:`workbench.control.layout`),
        as the closed loop records them."""
        from workbench.control import layout as L  # numba's jit options live there: imported on use

        buf = np.zeros(L.O_LEN)
        n = len(self.tau)
        for offset, part in ((L.O_TAU, self.tau), (L.O_G, self.g), (L.O_TAUU, self.tau_u), (L.O_JF, self.JbarT_F),
                             (L.O_UP, self.u_p), (L.O_E1, self.e1), (L.O_V, self.v), (L.O_F, self.F)):
            buf[offset:offset + len(part)] = part
        buf[L.O_CTRL:L.O_CTRL + n] = np.concatenate([self.u_p, self.tau[3:]])
        return buf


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


@runtime_checkable
class Controller(Protocol):
    """What the closed loop, the episode runner, the environment and the report use of a controller.

    Both :class:`~workbench.control.clear.HierarchicalController` (the oracle) and
    :class:`~workbench.control.compiled.FastHierarchicalController` satisfy it; the analyses
    (``decompose``, ``mu_matrix``, ``J_bar_dot``, ``tau_u``) are outside it.
    """

    @property
    def task1(self) -> Task1:
        """Task 1 (its ``.ref`` is the held end-effector reference)."""

    @property
    def mode(self) -> Mode:
        """The swing-axis mode (``passive`` or ``paper``)."""

    @property
    def gains(self) -> Gains:
        """The PD gains of both levels."""

    @property
    def cond_limit(self) -> float:
        """``cond(J_bar)`` past which :class:`SingularJacobian` is raised."""

    def compute(self, d: mujoco.MjData, ref: TaskReference) -> ControlOutput:
        """``tau`` and its parts (eq. 9) at the state held in ``d``; raises :class:`SingularJacobian`."""

    def actuator_controls(self, out: ControlOutput) -> np.ndarray:
        """MuJoCo ``ctrl`` for ``out``: the platform wrench then the seven arm torques."""

    def compute_ctrl(self, d: mujoco.MjData, ref: TaskReference, ctrl: np.ndarray) -> ControlOutput:
        """:meth:`compute`, also writing :meth:`actuator_controls` into ``ctrl`` (untouched when it raises)."""

    def reset(self) -> None:
        """The start of an episode (e.g. restart a warm-started iteration)."""
