"""One closed-loop episode: reference -> controller -> MuJoCo at 1 kHz -> a trace.

The stepping is :class:`~workbench.sim.closed_loop.ClosedLoop`'s (``mj_step1`` -> controller
-> ``mj_step2``, the limiter, the divergence and singularity checks, the per-step record);
the runner adds the reference: sampled at its ``rate_hz`` (zero-order hold) from what a sensor
would give, ``(t, q, qdot)``, and checked against the protocol.

A reference that raises in ``reset`` or ``__call__`` ends the episode with status ``failed``
and a one-line reason naming the exception and the reference's file and line
(:func:`reference_failure`); the trace holds the steps before it.  Every caller of the runner
(``simulate``, ``compare``, sweeps) shares that.  A :class:`~workbench.errors.UsageError` a
reference raises (a missing cached solution, a missing policy: bad input, exit code 2) passes
through, as does what it returns outside the protocol (:func:`~workbench.references.protocol.normalise`).

Speed (``benchmarks/step.py``): per step the loop makes one compiled call that records the
step into a preallocated array and checks the next state for divergence; the trace's fields
are split from that array, and the Euler angles computed from the recorded rotation
matrices, at the end (:meth:`~workbench.sim.trace.Trace.from_record`).  The trace equals that
of the plain per-step loop bit for bit (``tests/test_fast.py``).
"""

from __future__ import annotations

import inspect
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from workbench.control.factory import make_controller
from workbench.errors import UsageError
from workbench.plant.equilibrium import SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.plant.model import Plant, PlatformLimits
from workbench.references.protocol import ElbowSample, check_protocol, normalise
from workbench.scenario import Scenario
from workbench.sim.closed_loop import ClosedLoop, EpisodeStop
from workbench.sim.trace import RECORD, RECORD_WIDTH, Trace

_Q, _QDOT = RECORD["q"], RECORD["qdot"]


def reference_failure(exc: BaseException, reference: Any, name: str, during: str) -> str:
    """One line: ``reference NAME raised in DURING: Type: message (file.py:line)``.

    The file and line are those of the innermost frame in the reference's own source file
    (where it went wrong in the user's code, not deep inside a library it called), else the
    innermost frame.
    """
    msg = " ".join(str(exc).split())
    frames = traceback.extract_tb(exc.__traceback__)
    try:
        own = inspect.getsourcefile(type(reference))
    except TypeError:
        own = None
    mine = [f for f in frames if own and Path(f.filename) == Path(own)]
    frame = (mine or frames or [None])[-1]
    where = f" ({Path(frame.filename).name}:{frame.lineno})" if frame is not None else ""
    what = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
    return f"reference {name} raised in {during}: {what}{where}"


def reset_reference(reference: Any, name: str, scenario: Scenario) -> str | None:
    """``reference.reset(scenario)``; the one-line reason where it raised (``None``: it did not)."""
    try:
        reference.reset(scenario)
    except UsageError:
        raise
    except Exception as exc:  # a reference may fail in any way: the episode records it
        return reference_failure(exc, reference, name, "reset()")
    return None


def call_reference(reference: Any, name: str, t: float, q: np.ndarray, qdot: np.ndarray) -> Any:
    """``reference(t, q, qdot)``; where it raises, :class:`EpisodeStop` (``failed``, the reason) ends the episode."""
    try:
        return reference(t, q, qdot)
    except UsageError:
        raise
    except Exception as exc:
        raise EpisodeStop("failed", reference_failure(exc, reference, name, "__call__")) from exc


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

        ``progress(fraction)`` is called every 1000 steps.  An episode that diverges, turns
        singular or whose reference raises (``failed``) ends there: its trace is truncated and
        says why (``status``, ``reason``).
        """
        check_protocol(reference, name)
        sc = self.scenario
        loop, d, dt = self.loop, self.plant.data, self.plant.dt
        n = int(round(sc.duration_s / dt))
        loop.reset(self.initial_state())
        meta = {"reference": name, "scenario": sc.to_dict(), "q_eq": self.q_eq.tolist()}

        rec = np.zeros((max(n, 1), RECORD_WIDTH))
        rec[0, _Q], rec[0, _QDOT] = d.qpos, d.qvel
        failed = reset_reference(reference, name, sc)
        if failed:
            return Trace.empty("failed", failed, meta)
        rate_hz = getattr(reference, "rate_hz", None)
        hold = max(1, int(round(1.0 / (rate_hz * dt)))) if rate_hz else 1
        prev: Any = None  # the reference's last value
        sample: Any = None  # and its sample

        def sample_at(k: int) -> ElbowSample:
            nonlocal prev, sample
            row = rec[k]
            try:  # call_reference's guard, inline: this runs at up to 1 kHz
                value = reference(k * dt, row[_Q].copy(), row[_QDOT].copy())
            except UsageError:
                raise
            except Exception as exc:  # ends the episode before step k (ClosedLoop.advance)
                raise EpisodeStop("failed", reference_failure(exc, reference, name, "__call__")) from exc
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
        trace = Trace.from_record(rec[:n], dt, self.controller.task1.ref.R, status=loop.status, reason=loop.reason,
                                  wall_s=wall, meta=meta)
        return trace if k == n else trace.truncated(k)
