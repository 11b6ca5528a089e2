"""Reference shaping: the workbench clamps every reference to the scenario's bounds and rate limit.

:class:`ReferenceLimiter` is the clear implementation; :class:`FastReferenceLimiter` the same
arithmetic on Python floats (the episode loop's; ``tests/test_fast.py`` holds them equal).
"""

from __future__ import annotations

import math

import numpy as np

from workbench.control.types import TaskReference
from workbench.references.protocol import ElbowSample
from workbench.scenario import Scenario


class ReferenceLimiter:
    """Clamp to ``[ref_min, ref_max]`` and limit the rate (the workbench's job, not the reference's).

    The commanded position moves towards the request by at most ``rate_limit * dt`` a step.
    Feedforward is passed on only where it is consistent with the limited command: at a
    bound, or while the rate limit is active, the velocity is the limited one and the
    acceleration zero.
    """

    def __init__(self, scenario: Scenario, dt: float, q0: np.ndarray) -> None:
        self.lo, self.hi = scenario.ref_min, scenario.ref_max
        self.rate = scenario.rate_limit
        self.dt = dt
        self.q = np.clip(np.asarray(q0, dtype=float), self.lo, self.hi)
        self.clamped_steps = 0

    def step(self, sample: ElbowSample) -> TaskReference:
        target = np.clip(sample.q, self.lo, self.hi)
        max_step = self.rate * self.dt
        delta = target - self.q
        limited = np.abs(delta) > max_step + 1e-15  # never true for rate_limit = inf
        new_q = self.q + np.clip(delta, -max_step, max_step) if np.any(limited) else target
        if sample.qd is not None:
            qd = np.clip(sample.qd, -self.rate, self.rate)
        else:
            qd = np.zeros(2)
        qdd = sample.qdd.copy() if sample.qdd is not None else np.zeros(2)
        at_bound = (target != sample.q)
        if np.any(limited):
            qd = np.where(limited, np.sign(delta) * self.rate, qd)
        qd = np.where(at_bound & ~limited, 0.0, qd)
        qdd = np.where(limited | at_bound, 0.0, qdd)
        if np.any(limited | at_bound):
            self.clamped_steps += 1
        self.q = new_q
        return TaskReference.elbows(new_q[0], new_q[1], qd[0], qd[1], qdd[0], qdd[1])




class FastReferenceLimiter(ReferenceLimiter):
    """:class:`~workbench.references.shaping.ReferenceLimiter` with the same arithmetic on Python floats.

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

