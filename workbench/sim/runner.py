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
through, as does what it returns outside the protocol (:func:`~workbench.references.protocol.normalise`),
except a NaN or an infinity among the numbers it returns: that is a failure at run time, status
``failed`` with the value and the time in the reason, like an exception.

A scenario's perturbation (:data:`~workbench.scenario.PERTURBATION_KEYS`,
:mod:`workbench.plant.perturbation`) is simulated with the controller on the nominal model: the
episode simulates a perturbed copy of the plant (``plant``), the controller computes on its own
(``nominal_plant``) from the measured state, and the loop applies the delay, the torque noise and
the push.  The references see the measured state (the noisy one, the same as the controller's).
A nominal scenario builds no perturbation (the same objects, the compiled path).

Speed (``benchmarks/step.py``): per step the loop makes one compiled call that records the
step into a preallocated array and checks the next state for divergence; the trace's fields
are split from that array, and the Euler angles computed from the recorded rotation
matrices, at the end (:meth:`~workbench.sim.trace.Trace.from_record`).  The trace equals that
of the plain per-step loop bit for bit (``tests/sim/test_closed_loop.py``).
"""

from __future__ import annotations

import inspect
import time
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from workbench.control.factory import make_controller
from workbench.errors import ReferenceProtocolError, UsageError
from workbench.plant.equilibrium import FREE_JOINTS, SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.plant.model import NV, Q2, Plant, PlatformLimits
from workbench.plant.perturbation import (
    NominalModelController,
    PlantEffects,
    perturbs_model,
    perturbs_sensor,
    simulated_plant,
)
from workbench.plant.tasks import Task1
from workbench.references.protocol import ElbowSample, check_protocol, normalise
from workbench.scenario import Scenario
from workbench.sim.closed_loop import ClosedLoop, EpisodeStop
from workbench.sim.trace import RECORD, RECORD_WIDTH, Trace

_Q, _QDOT = RECORD["q"], RECORD["qdot"]


def reference_failure(exc: BaseException, reference: Any, name: str, during: str) -> str:
    """One line: ``reference NAME raised in DURING: Type: message (file.py:line)``.

    The file and line are those of the innermost frame in the reference's own source file
    (where it went wrong in the user's code, not deep inside a library it called), else the
    innermost frame.  ``reference``: the instance, or its class (a constructor that raised).
    """
    msg = " ".join(str(exc).split())
    frames = traceback.extract_tb(exc.__traceback__)
    try:
        own = inspect.getsourcefile(reference if inspect.isclass(reference) else type(reference))
    except TypeError:
        own = None
    mine = [f for f in frames if own and Path(f.filename) == Path(own)]
    frame = (mine or frames or [None])[-1]
    where = f" ({Path(frame.filename).name}:{frame.lineno})" if frame is not None else ""
    what = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
    return f"reference {name} raised in {during}: {what}{where}"


def has_nonfinite(value: Any) -> bool:
    """Whether a reference's return value holds a NaN or an infinity (anywhere in its pairs or mapping)."""
    if isinstance(value, Mapping):
        return any(has_nonfinite(v) for v in value.values())
    if isinstance(value, (tuple, list)):
        return any(has_nonfinite(v) for v in value)
    try:
        return not bool(np.all(np.isfinite(np.asarray(value, dtype=float))))
    except (TypeError, ValueError):  # not numbers at all: a protocol error, not a non-finite value
        return False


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


def consistent_velocity(plant: Plant, task1: Task1, q: np.ndarray, q2dot: float) -> np.ndarray:
    """The velocity at ``q`` with ``q2dot`` on the swing axis and task 1 at rest (``J1 qdot = 0``).

    As :func:`~workbench.plant.equilibrium.consistent_configuration` at the velocity level: the
    elbows (task 2) and ``q1`` at rest, the joints it solves for (``q3, q8, q9, q10``) moving so
    that the end-effector's y velocity and angular velocity are zero.
    """
    qdot = np.zeros(NV)
    qdot[Q2] = q2dot
    if q2dot == 0.0:
        return qdot
    d = plant.set_state(q, np.zeros(NV))
    J = task1.jacobian(d)[:4]
    cols = list(FREE_JOINTS)
    qdot[cols] = -np.linalg.solve(J[:, cols], J[:, Q2] * q2dot)
    return qdot


class Episode:
    """Reusable closed-loop runner for one plant and scenario family.

    ``plant`` and ``controller`` are built once; :meth:`run` executes one episode.  ``plant``
    (or the one loaded) is the nominal plant, the controller's; where the scenario perturbs the
    model, ``self.plant`` is the simulated copy (:func:`~workbench.plant.perturbation.simulated_plant`)
    and ``self.nominal_plant`` the controller's; where it perturbs the model or the measurement,
    ``self.controller`` is the controller wrapped in a
    :class:`~workbench.plant.perturbation.NominalModelController`.  The hanging equilibrium,
    the energy and the initial state are the simulated plant's.
    """

    def __init__(self, scenario: Scenario, plant: Plant | None = None, controller: Any = None) -> None:
        self.scenario = scenario
        limits = PlatformLimits(scenario.platform_force_N, scenario.platform_torque_Nm)
        self.nominal_plant = plant or Plant.load(platform_limits=limits)
        self.plant = simulated_plant(self.nominal_plant, scenario)
        controller = controller or make_controller(self.nominal_plant, mode=scenario.mode, name=scenario.controller)
        self.effects = PlantEffects.for_scenario(scenario, self.plant)
        wrapped = perturbs_model(scenario) or perturbs_sensor(scenario)
        sensor = self.effects.sensor if self.effects else None
        if hasattr(controller, "with_sensor"):  # a state estimate: it computes on its own model already
            controller = controller.with_sensor(sensor)
        elif wrapped:
            inner = controller.inner if isinstance(controller, NominalModelController) else controller
            controller = NominalModelController(inner, sensor)
        wrapped = wrapped or bool(getattr(controller, "estimates_state", False))  # record the true task-1 error
        self.controller = controller
        self.q_eq = hanging_equilibrium(self.plant, self.controller.task1)
        self.energy = SwingEnergy.about(self.plant, self.q_eq)
        self.loop = ClosedLoop(self.plant, self.controller, scenario, v_eq=float(self.energy.V_eq),
                               effects=self.effects, true_e1=wrapped)

    def initial_state(self, q2_0: float | None = None) -> np.ndarray:
        """At rest, task 1 satisfied, ``q2 = q2_0``."""
        q2 = self.scenario.q2_0 if q2_0 is None else q2_0
        return consistent_configuration(self.plant, self.controller.task1, q2)

    def initial_velocity(self, q: np.ndarray, q2dot_0: float | None = None) -> np.ndarray | None:
        """The initial velocity at ``q``: ``q2dot = q2dot_0`` (default the scenario's), task 1 at rest
        (:func:`consistent_velocity`); ``None`` (at rest) where it is zero."""
        v = self.scenario.q2dot_0 if q2dot_0 is None else q2dot_0
        return None if v == 0.0 else consistent_velocity(self.plant, self.controller.task1, q, v)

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
        q0 = self.initial_state()
        loop.reset(q0, self.initial_velocity(q0))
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
        sensor = self.effects.sensor if self.effects is not None else None  # None: the state exactly

        def sample_at(k: int) -> ElbowSample:
            nonlocal prev, sample
            row = rec[k]
            try:  # call_reference's guard, inline: this runs at up to 1 kHz
                if sensor is None:
                    value = reference(k * dt, row[_Q].copy(), row[_QDOT].copy())
                else:  # what the sensor measured at step k, as the controller sees it
                    value = reference(k * dt, sensor.q.copy(), sensor.qdot.copy())
            except UsageError:
                raise
            except Exception as exc:  # ends the episode before step k (ClosedLoop.advance)
                raise EpisodeStop("failed", reference_failure(exc, reference, name, "__call__")) from exc
            # normalise is a pure function: an identical pair of the same float objects gives the same sample
            if not (type(value) is tuple and type(prev) is tuple and len(value) == 2 and len(prev) == 2
                    and value[0] is prev[0] and value[1] is prev[1]
                    and type(value[0]) is float and type(value[1]) is float):
                try:
                    sample = normalise(value, name)
                except ReferenceProtocolError as exc:  # a NaN or inf: the reference failed at run time
                    if has_nonfinite(value):
                        raise EpisodeStop("failed", str(exc)) from None
                    raise
            prev = value
            return sample

        report = None if progress is None else (lambda k: progress(k / n))
        wall0 = time.perf_counter()
        k = loop.advance(n, resample=sample_at, hold=hold, record=rec, progress=report)
        wall = time.perf_counter() - wall0
        trace = Trace.from_record(rec[:n], dt, self.controller.task1.ref.R, status=loop.status, reason=loop.reason,
                                  wall_s=wall, meta=meta)
        return trace if k == n else trace.truncated(k)
