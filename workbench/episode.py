"""One closed-loop episode: reference -> controller -> MuJoCo at 1 kHz -> a trace.

Each control step uses ``mj_step1`` (kinematics and velocities of the current state), then
the controller, then ``mj_step2`` (valid with the Euler integrator), so the control is
computed from a consistent state.  The reference is sampled at its ``rate_hz`` (zero-order
hold) and clamped and rate-limited by the workbench.

Speed (``benchmarks/step.py``): per step the loop makes one compiled call that records the
step into a preallocated array and checks the next state for divergence; the trace's fields
are split from that array, and the Euler angles computed from the recorded rotation
matrices, at the end.  :class:`FastReferenceLimiter` is the limiter's arithmetic on floats.
The trace equals that of the plain per-step loop bit for bit (``tests/test_fast.py``).
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numba import njit

from workbench.controller import SingularJacobian, TaskReference, make_controller
from workbench.equilibrium import SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.fast import _NO_NRT, _O_E1, _O_LEN, _O_TAU, _O_UP, FastControlOutput
from workbench.io import atomic_write_bytes
from workbench.plant import NV, Q5, Q7, Plant, PlatformLimits
from workbench.reference import ElbowSample, ReferenceLimiter, check_protocol, normalise
from workbench.scenario import Scenario

#: |qdot| beyond which the episode is declared diverged [rad/s]
DIVERGENCE_SPEED = 100.0


@dataclass
class Trace:
    """Time series of one episode (state at ``t[k]``, control applied over ``[t[k], t[k+1])``)."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray  # commanded joint torque (before saturation)
    tau_applied: np.ndarray  # qfrc_actuator (after saturation)
    e1: np.ndarray  # task-1 error [y_e, rotvec(3), q1]
    euler: np.ndarray  # Euler angles (phi, theta, psi) of the end-effector's deviation R R_ref^T
    ref_raw: np.ndarray  # what the reference asked for (q5, q7)
    ref: np.ndarray  # what the controller got after clamping and rate limiting
    u_p: np.ndarray  # commanded platform wrench (F_x, F_y, tau_z)
    u_p_applied: np.ndarray  # delivered platform wrench (after saturation)
    energy: np.ndarray  # swing energy relative to the hanging equilibrium
    cond: np.ndarray
    status: str = "ok"
    reason: str = ""
    wall_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def save(self, path: str | Path) -> None:
        """Write the trace as ``.npz`` atomically."""
        buf = io.BytesIO()
        arrays = {k: v for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}
        np.savez_compressed(buf, status=self.status, reason=self.reason, wall_s=self.wall_s, **arrays)
        atomic_write_bytes(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """A trace from the ``.npz`` that :meth:`save` wrote (``meta`` is not stored)."""
        kw: dict[str, Any] = {}
        with np.load(path, allow_pickle=False) as z:
            for f in fields(cls):
                if f.name in ("status", "reason"):
                    kw[f.name] = str(z[f.name]) if f.name in z else ""
                elif f.name == "wall_s":
                    kw[f.name] = float(z[f.name]) if f.name in z else 0.0
                elif f.name == "meta":
                    continue
                else:
                    kw[f.name] = np.asarray(z[f.name]) if f.name in z else np.zeros((0,))
        return cls(**kw)

    def truncated(self, n: int) -> Trace:
        kw = {k: (v[:n] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return Trace(**kw)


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

    ``buf`` holds the control output in :class:`~workbench.fast.FastControlOutput`'s layout.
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
    """Any controller's output in :class:`~workbench.fast.FastControlOutput`'s buffer layout."""
    buf = np.zeros(_O_LEN)
    buf[_O_TAU:_O_TAU + NV] = out.tau
    buf[_O_E1:_O_E1 + 5] = out.e1
    buf[_O_UP:_O_UP + 3] = out.u_p
    return buf


def euler_rows(R: np.ndarray, R_ref: np.ndarray | None = None) -> np.ndarray:
    """:func:`~workbench.tasks.euler_xyz` of each row of ``R`` (n x 9, row-major rotation matrices).

    With ``R_ref``, of the deviation ``R R_ref^T`` instead: the held home orientation sits at
    ``theta = -pi/2`` (gimbal lock of the x-y-z convention), where absolute angles are
    ill-defined; the deviation is near the identity, where they are well defined.
    """
    if R_ref is not None:
        R = (R.reshape(-1, 3, 3) @ R_ref.T).reshape(-1, 9)
    theta = np.arcsin(np.clip(-R[:, 6], -1.0, 1.0))
    phi = np.arctan2(R[:, 7], R[:, 8])
    psi = np.arctan2(R[:, 3], R[:, 0])
    return np.stack([phi, theta, psi], axis=1)


class FastReferenceLimiter(ReferenceLimiter):
    """:class:`~workbench.reference.ReferenceLimiter` with the same arithmetic on Python floats.

    ``step`` returns what the parent's returns (``tests/test_fast.py`` holds the two equal on
    random sequences) at a fraction of the cost; while nothing changes it returns the previous
    :class:`TaskReference` itself.  ``q`` reads and writes like the parent's array.
    """

    def __init__(self, scenario: Scenario, dt: float, q0: np.ndarray) -> None:
        self._last: tuple | None = None
        super().__init__(scenario, dt, q0)

    @property
    def q(self) -> np.ndarray:
        return np.array([self._q0, self._q1])

    @q.setter
    def q(self, value: np.ndarray) -> None:
        self._q0, self._q1 = float(value[0]), float(value[1])

    def step(self, sample: ElbowSample) -> TaskReference:
        lo, hi, rate = self.lo, self.hi, self.rate
        max_step = rate * self.dt
        s0, s1 = float(sample.q[0]), float(sample.q[1])
        t0, t1 = min(max(s0, lo), hi), min(max(s1, lo), hi)  # np.clip for finite samples
        d0, d1 = t0 - self._q0, t1 - self._q1
        lim0, lim1 = abs(d0) > max_step + 1e-15, abs(d1) > max_step + 1e-15
        if lim0 or lim1:
            n0 = self._q0 + min(max(d0, -max_step), max_step)
            n1 = self._q1 + min(max(d1, -max_step), max_step)
        else:
            n0, n1 = t0, t1
        if sample.qd is not None:
            qd0 = min(max(float(sample.qd[0]), -rate), rate)
            qd1 = min(max(float(sample.qd[1]), -rate), rate)
        else:
            qd0 = qd1 = 0.0
        if sample.qdd is not None:
            qdd0, qdd1 = float(sample.qdd[0]), float(sample.qdd[1])
        else:
            qdd0 = qdd1 = 0.0
        b0, b1 = t0 != s0, t1 != s1
        if lim0:
            qd0 = math.copysign(rate, d0)
        if lim1:
            qd1 = math.copysign(rate, d1)
        if b0 and not lim0:
            qd0 = 0.0
        if b1 and not lim1:
            qd1 = 0.0
        if lim0 or b0:
            qdd0 = 0.0
        if lim1 or b1:
            qdd1 = 0.0
        if lim0 or lim1 or b0 or b1:
            self.clamped_steps += 1
        self._q0, self._q1 = n0, n1
        key = (n0, n1, qd0, qd1, qdd0, qdd1)
        last = self._last
        if last is not None and last[0] == key:
            return last[1]
        cmd = TaskReference.elbows(n0, n1, qd0, qd1, qdd0, qdd1)
        self._last = (key, cmd)
        return cmd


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


class Episode:
    """Reusable closed-loop runner for one plant and scenario family.

    ``plant`` and ``controller`` are built once; :meth:`run` executes one episode.
    """

    def __init__(self, scenario: Scenario, plant: Plant | None = None, controller: Any = None) -> None:
        self.scenario = scenario
        limits = PlatformLimits(scenario.platform_force_N, scenario.platform_torque_Nm)
        self.plant = plant or Plant.load(platform_limits=limits)
        self.controller = controller or make_controller(self.plant, mode=scenario.mode)
        self.loop = ClosedLoop(self.plant, self.controller)
        self.q_eq = hanging_equilibrium(self.plant, self.controller.task1)
        self.energy = SwingEnergy.about(self.plant, self.q_eq)

    def initial_state(self, q2_0: float | None = None) -> np.ndarray:
        """At rest, task 1 satisfied, ``q2 = q2_0``."""
        q2 = self.scenario.q2_0 if q2_0 is None else q2_0
        return consistent_configuration(self.plant, self.controller.task1, q2)

    def run(self, reference: Any, name: str = "reference", progress: Any = None) -> Trace:
        """Run one episode of ``scenario.duration_s`` and return its :class:`Trace`.

        Per step: the divergence check, the reference (at its rate), the limiter, the closed-loop
        step, and one row of a record array (split into the trace's fields at the end; the Euler
        angles are computed there from the recorded rotation matrices).
        """
        check_protocol(reference, name)
        sc = self.scenario
        plant, loop = self.plant, self.loop
        d = plant.data
        dt = plant.dt
        n = int(round(sc.duration_s / dt))
        loop.reset(self.initial_state())

        rec = np.zeros((max(n, 1), _REC_WIDTH))
        rec[0, 0:NV], rec[0, NV:2 * NV] = d.qpos, d.qvel
        reference.reset(sc)
        rate_hz = getattr(reference, "rate_hz", None)
        hold_steps = max(1, int(round(1.0 / (rate_hz * dt)))) if rate_hz else 1
        limiter = FastReferenceLimiter(sc, dt, d.qpos[[Q5, Q7]])
        status, reason = "ok", ""
        sample = None
        last_value: Any = None
        qpos, qvel = d.qpos, d.qvel
        qfrc_actuator, actuator_force, site_xmat, energy_buf = d.qfrc_actuator, d.actuator_force, d.site_xmat, d.energy
        ee_site, v_eq = plant.ee_site, float(self.energy.V_eq)
        diverged = bool(_diverged(qpos, qvel, DIVERGENCE_SPEED))
        step = loop.step
        wall0 = time.perf_counter()
        k = 0
        for k in range(n):
            if diverged:
                status, reason = "diverged", f"|qdot| exceeded {DIVERGENCE_SPEED} rad/s at t = {k * dt:.3f} s"
                break
            if k % hold_steps == 0:
                row = rec[k]
                value = reference(k * dt, row[0:NV].copy(), row[NV:2 * NV].copy())
                # normalise is a pure function: an identical pair of the same float objects gives the same sample
                if not (type(value) is tuple and type(last_value) is tuple and len(value) == 2
                        and len(last_value) == 2 and value[0] is last_value[0] and value[1] is last_value[1]
                        and type(value[0]) is float and type(value[1]) is float):
                    sample = normalise(value, name)
                last_value = value
            cmd = limiter.step(sample)
            try:
                out = step(cmd)
            except SingularJacobian as exc:
                status, reason = "singular", f"{exc} at t = {k * dt:.3f} s"
                break
            buf = out.buf if type(out) is FastControlOutput else _as_buffer(out)
            diverged = _record(rec, k, buf, float(out.cond), sample.q, cmd.q, site_xmat, ee_site,
                               energy_buf, v_eq, qfrc_actuator, actuator_force, qpos, qvel, DIVERGENCE_SPEED)
            if progress is not None and k % 1000 == 0:
                progress(k / n)
        else:
            k = n
        wall = time.perf_counter() - wall0
        rec = rec[:n]
        T = {key: np.ascontiguousarray(rec[:, a:b]) for key, (a, b) in _REC.items()
             if key not in ("R", "energy", "cond")}
        T["euler"] = euler_rows(rec[:, 45:54], self.controller.task1.ref.R)
        trace = Trace(t=np.arange(n) * dt, energy=rec[:, 64].copy(), cond=rec[:, 65].copy(), status=status,
                      reason=reason, wall_s=wall,
                      meta={"reference": name, "scenario": sc.to_dict(), "q_eq": self.q_eq.tolist()}, **T)
        return trace if k == n else trace.truncated(k)


def run_episode(scenario: Scenario, reference: Any, name: str = "reference") -> Trace:
    """Convenience: build an :class:`Episode` and run one reference."""
    return Episode(scenario).run(reference, name)
