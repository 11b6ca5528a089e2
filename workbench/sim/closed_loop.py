"""The closed loop: one plant and controller stepped at 1 kHz (``mj_step1`` -> control -> ``mj_step2``)."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from numba import njit

from workbench.control.compiled import _NO_NRT, _O_E1, _O_LEN, _O_TAU, _O_UP
from workbench.control.types import TaskReference
from workbench.plant.model import NV, Plant

#: |qdot| beyond which the episode is declared diverged [rad/s]
DIVERGENCE_SPEED = 100.0


@njit(cache=True, nogil=True, **_NO_NRT)
def _diverged(qpos: np.ndarray, qvel: np.ndarray, limit: float) -> bool:
    """Non-finite state or ``max |qdot| > limit`` (:meth:`ClosedLoop.diverged`)."""
    for x in qpos:
        if not math.isfinite(x):
            return True
    fast = False
    for x in qvel:
        if not math.isfinite(x):
            return True
        if abs(x) > limit:
            fast = True
    return fast


# Columns of the per-step record of Episode.run (one row per control step).
_REC = {"q": (0, NV), "qdot": (10, 20), "tau": (20, 30), "tau_applied": (30, 40), "e1": (40, 45),
        "R": (45, 54), "ref_raw": (54, 56), "ref": (56, 58), "u_p": (58, 61), "u_p_applied": (61, 64),
        "energy": (64, 65), "cond": (65, 66)}
_REC_WIDTH = 66


@njit(cache=True, nogil=True, **_NO_NRT)
def _record(rec: np.ndarray, k: int, buf: np.ndarray, cond: float, ref_raw: np.ndarray, ref_cmd: np.ndarray,
            site_xmat: np.ndarray, ee_site: int, energy: np.ndarray, v_eq: float, qfrc_actuator: np.ndarray,
            actuator_force: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, limit: float) -> bool:
    """Row ``k`` of the episode record after ``mj_step2``, the next state in row ``k + 1``.

    ``buf`` holds the control output in :class:`~workbench.control.compiled.FastControlOutput`'s layout.
    ``site_xmat``, ``energy``, ``qfrc_actuator`` and ``actuator_force`` still belong to the
    pre-step state (``mj_step2`` does not recompute them).  Returns whether the new state diverged.
    """
    r = rec[k]
    for i in range(10):
        r[20 + i] = buf[_O_TAU + i]
        r[30 + i] = qfrc_actuator[i]
    for i in range(5):
        r[40 + i] = buf[_O_E1 + i]
    for i in range(9):
        r[45 + i] = site_xmat[ee_site, i]
    r[54], r[55] = ref_raw[0], ref_raw[1]
    r[56], r[57] = ref_cmd[1], ref_cmd[3]
    for i in range(3):
        r[58 + i] = buf[_O_UP + i]
        r[61 + i] = actuator_force[i]
    r[64] = energy[0] + energy[1] - v_eq
    r[65] = cond
    if k + 1 < rec.shape[0]:
        nxt = rec[k + 1]
        for i in range(10):
            nxt[i] = qpos[i]
            nxt[10 + i] = qvel[i]
    return _diverged(qpos, qvel, limit)


def _as_buffer(out: Any) -> np.ndarray:
    """Any controller's output in :class:`~workbench.control.compiled.FastControlOutput`'s buffer layout."""
    buf = np.zeros(_O_LEN)
    buf[_O_TAU:_O_TAU + NV] = out.tau
    buf[_O_E1:_O_E1 + 5] = out.e1
    buf[_O_UP:_O_UP + 3] = out.u_p
    return buf



class ClosedLoop:
    """One plant and controller stepped at 1 kHz: ``mj_step1`` -> controller -> ``mj_step2``.

    The episode loop and the Gymnasium environment both drive the plant through this class.
    After :meth:`step`, ``data``'s kinematics (``site_xmat``, ``energy``) still belong to the
    state at which the control was computed (``mj_step2`` integrates without recomputing them).
    """

    def __init__(self, plant: Plant, controller: Any) -> None:
        self.plant = plant
        self.controller = controller
        self.model, self.data = plant.model, plant.data
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl  # fixed buffers

    @property
    def controller(self) -> Any:
        return self._controller

    @controller.setter
    def controller(self, controller: Any) -> None:
        self._controller = controller
        self._compute_ctrl = getattr(controller, "compute_ctrl", None)  # the fast controller's one-call path

    def reset(self, q: np.ndarray, qdot: np.ndarray | None = None) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = q
        d.qvel[:] = 0.0 if qdot is None else qdot
        mujoco.mj_forward(m, d)
        reset = getattr(self.controller, "reset", None)
        if callable(reset):  # e.g. a warm-started iteration in the fast implementation
            reset()

    @property
    def time(self) -> float:
        return float(self.data.time)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the current ``(q, qdot)``."""
        return self._qpos.copy(), self._qvel.copy()

    def diverged(self) -> bool:
        """Non-finite state or ``|qdot|`` beyond :data:`DIVERGENCE_SPEED`."""
        return bool(_diverged(self._qpos, self._qvel, DIVERGENCE_SPEED))

    def step(self, cmd: TaskReference) -> Any:
        """Advance one control period; raises :class:`SingularJacobian` near singularity."""
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)
        if self._compute_ctrl is not None:
            out = self._compute_ctrl(d, cmd, self._ctrl)
        else:
            out = self._controller.compute(d, cmd)
            self._ctrl[:] = self._controller.actuator_controls(out)
        mujoco.mj_step2(m, d)
        return out

