"""One closed-loop episode: reference -> controller -> MuJoCo at 1 kHz -> a trace.

The stepping is :class:`~workbench.sim.closed_loop.ClosedLoop`'s (``mj_step1`` -> controller
-> ``mj_step2``, the limiter, the divergence and singularity checks, the per-step record);
the runner adds the reference: sampled at its ``rate_hz`` (zero-order hold) from what a sensor
would give, ``(t, q, qdot)``, and checked against the protocol.

Speed (``benchmarks/step.py``): per step the loop makes one compiled call that records the
step into a preallocated array and checks the next state for divergence; the trace's fields
are split from that array, and the Euler angles computed from the recorded rotation
matrices, at the end (:meth:`~workbench.sim.trace.Trace.from_record`).  The trace equals that
of the plain per-step loop bit for bit (``tests/test_fast.py``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from workbench.control.factory import make_controller
from workbench.plant.equilibrium import SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.plant.model import Plant, PlatformLimits
from workbench.references.protocol import ElbowSample, check_protocol, normalise
from workbench.scenario import Scenario
from workbench.sim.closed_loop import ClosedLoop
from workbench.sim.trace import RECORD, RECORD_WIDTH, Trace

_Q, _QDOT = RECORD["q"], RECORD["qdot"]


class Episode:
    """Reusable closed-loop runner for one plant and scenario family.

    ``plant`` and ``controller`` are built once; :meth:`run` executes one episode.
    """

    def __init__(self, scenario: Scenario, plant: Plant | None = None, controller: Any = None) -> None:
        self.scenario = scenario
        limits = PlatformLimits(scenario.platform_force_N, scenario.platform_torque_Nm)
        self.plant = plant or Plant.load(platform_limits=limits)
        self.controller = controller or make_controller(self.plant, mode=scenario.mode)
        self.q_eq = hanging_equilibrium(self.plant, self.controller.task1)
        self.energy = SwingEnergy.about(self.plant, self.q_eq)
        self.loop = ClosedLoop(self.plant, self.controller, scenario, v_eq=float(self.energy.V_eq))

    def initial_state(self, q2_0: float | None = None) -> np.ndarray:
        """At rest, task 1 satisfied, ``q2 = q2_0``."""
        q2 = self.scenario.q2_0 if q2_0 is None else q2_0
        return consistent_configuration(self.plant, self.controller.task1, q2)

    def run(self, reference: Any, name: str = "reference", progress: Any = None) -> Trace:
        """Run one episode of ``scenario.duration_s`` and return its :class:`Trace`.

        ``progress(fraction)`` is called every 1000 steps.  An episode that diverges or turns
        singular ends there: its trace is truncated and says why (``status``, ``reason``).
        """
        check_protocol(reference, name)
        sc = self.scenario
        loop, d, dt = self.loop, self.plant.data, self.plant.dt
        n = int(round(sc.duration_s / dt))
        loop.reset(self.initial_state())

        rec = np.zeros((max(n, 1), RECORD_WIDTH))
        rec[0, _Q], rec[0, _QDOT] = d.qpos, d.qvel
        reference.reset(sc)
        rate_hz = getattr(reference, "rate_hz", None)
        hold = max(1, int(round(1.0 / (rate_hz * dt)))) if rate_hz else 1
        prev: Any = None  # the reference's last value
        sample: Any = None  # and its sample

        def sample_at(k: int) -> ElbowSample:
            nonlocal prev, sample
            row = rec[k]
            value = reference(k * dt, row[_Q].copy(), row[_QDOT].copy())
            # normalise is a pure function: an identical pair of the same float objects gives the same sample
            if not (type(value) is tuple and type(prev) is tuple and len(value) == 2 and len(prev) == 2
                    and value[0] is prev[0] and value[1] is prev[1]
                    and type(value[0]) is float and type(value[1]) is float):
                sample = normalise(value, name)
            prev = value
            return sample

        report = None if progress is None else (lambda k: progress(k / n))
        wall0 = time.perf_counter()
        k = loop.advance(n, resample=sample_at, hold=hold, record=rec, progress=report)
        wall = time.perf_counter() - wall0
        meta = {"reference": name, "scenario": sc.to_dict(), "q_eq": self.q_eq.tolist()}
        trace = Trace.from_record(rec[:n], dt, self.controller.task1.ref.R, status=loop.status, reason=loop.reason,
                                  wall_s=wall, meta=meta)
        return trace if k == n else trace.truncated(k)
