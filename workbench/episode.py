"""One closed-loop episode: reference -> controller -> MuJoCo at 1 kHz -> a trace.

Each control step uses ``mj_step1`` (kinematics and velocities of the current state), then
the controller, then ``mj_step2`` (valid with the Euler integrator), so the control is
computed from a consistent state.  The reference is sampled at its ``rate_hz`` (zero-order
hold) and clamped and rate-limited by the workbench.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from workbench.controller import SingularJacobian, TaskReference, make_controller
from workbench.equilibrium import SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.io import atomic_write_bytes
from workbench.plant import NV, Q5, Q7, Plant, PlatformLimits
from workbench.reference import ReferenceLimiter, check_protocol, normalise
from workbench.scenario import Scenario
from workbench.tasks import euler_xyz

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
    euler: np.ndarray  # end-effector Euler angles (phi, theta, psi)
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

    def truncated(self, n: int) -> Trace:
        kw = {k: (v[:n] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return Trace(**kw)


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

    def reset(self, q: np.ndarray, qdot: np.ndarray | None = None) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = q
        d.qvel[:] = 0.0 if qdot is None else qdot
        mujoco.mj_forward(m, d)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the current ``(q, qdot)``."""
        return self.data.qpos.copy(), self.data.qvel.copy()

    def diverged(self) -> bool:
        qdot = self.data.qvel
        return not (np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(qdot))) \
            or float(np.abs(qdot).max()) > DIVERGENCE_SPEED

    def step(self, cmd: TaskReference) -> Any:
        """Advance one control period; raises :class:`SingularJacobian` near singularity."""
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)
        out = self.controller.compute(d, cmd)
        d.ctrl[:] = self.controller.actuator_controls(out)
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
        """Run one episode of ``scenario.duration_s`` and return its :class:`Trace`."""
        check_protocol(reference, name)
        sc = self.scenario
        plant, loop = self.plant, self.loop
        d = plant.data
        dt = plant.dt
        n = int(round(sc.duration_s / dt))
        loop.reset(self.initial_state())

        T = {k: np.zeros((n, w)) for k, w in (("q", NV), ("qdot", NV), ("tau", NV), ("tau_applied", NV),
                                               ("e1", 5), ("euler", 3), ("ref_raw", 2), ("ref", 2),
                                               ("u_p", 3), ("u_p_applied", 3))}
        t_arr = np.arange(n) * dt
        energy = np.zeros(n)
        cond = np.zeros(n)
        reference.reset(sc)
        rate_hz = getattr(reference, "rate_hz", None)
        hold_steps = max(1, int(round(1.0 / (rate_hz * dt)))) if rate_hz else 1
        limiter = ReferenceLimiter(sc, dt, d.qpos[[Q5, Q7]])
        status, reason = "ok", ""
        sample = None
        wall0 = time.perf_counter()
        k = 0
        for k in range(n):
            if loop.diverged():
                status, reason = "diverged", f"|qdot| exceeded {DIVERGENCE_SPEED} rad/s at t = {k * dt:.3f} s"
                break
            q, qdot = loop.state()
            if k % hold_steps == 0:
                sample = normalise(reference(k * dt, q.copy(), qdot.copy()), name)
            cmd = limiter.step(sample)
            try:
                out = loop.step(cmd)
            except SingularJacobian as exc:
                status, reason = "singular", f"{exc} at t = {k * dt:.3f} s"
                break
            T["q"][k], T["qdot"][k] = q, qdot
            T["tau"][k] = out.tau
            T["e1"][k] = out.e1
            T["euler"][k] = euler_xyz(d.site_xmat[plant.ee_site].reshape(3, 3))  # pre-step kinematics
            T["ref_raw"][k] = sample.q
            T["ref"][k] = cmd.q[[1, 3]]
            T["u_p"][k] = out.u_p
            cond[k] = out.cond
            energy[k] = d.energy[0] + d.energy[1] - self.energy.V_eq  # of the pre-step state
            T["tau_applied"][k] = d.qfrc_actuator
            T["u_p_applied"][k] = d.actuator_force[0:3]
            if progress is not None and k % 1000 == 0:
                progress(k / n)
        else:
            k = n
        wall = time.perf_counter() - wall0
        trace = Trace(t=t_arr, energy=energy, cond=cond, status=status, reason=reason, wall_s=wall,
                      meta={"reference": name, "scenario": sc.to_dict(), "q_eq": self.q_eq.tolist()}, **T)
        return trace if k == n else trace.truncated(k)


def run_episode(scenario: Scenario, reference: Any, name: str = "reference") -> Trace:
    """Convenience: build an :class:`Episode` and run one reference."""
    return Episode(scenario).run(reference, name)
