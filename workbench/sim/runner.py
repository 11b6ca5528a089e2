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

import time
from typing import Any

import numpy as np

from workbench.control.compiled import FastControlOutput
from workbench.control.factory import make_controller
from workbench.control.types import SingularJacobian
from workbench.plant.equilibrium import SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.plant.model import NV, Q5, Q7, Plant, PlatformLimits
from workbench.references.protocol import check_protocol, normalise
from workbench.references.shaping import FastReferenceLimiter
from workbench.scenario import Scenario
from workbench.sim.closed_loop import _REC, _REC_WIDTH, DIVERGENCE_SPEED, ClosedLoop, _as_buffer, _diverged, _record
from workbench.sim.trace import Trace, euler_rows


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
