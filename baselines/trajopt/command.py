"""The elbow command a planning reference integrates itself, as the workbench's shaper does (``docs/shaping.md``).

A reference that plans elbow accelerations (``trajopt-lqr``, ``mpc``) returns, every 1 kHz step,
one feasible motion ``(r, v, a)``: ``r += v dt + a dt^2/2``, ``v += a dt`` from the previous
sample, and ``a`` bounded as the shaper bounds it (step 5: the rate limit, the braking curves to
both position bounds, ``|a| <= a_max``), so every sample passes the shaping unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.plant.model import Q5, Q7
from workbench.references.shaping import braking_speed
from workbench.scenario import Scenario


class ElbowCommand:
    """The integrated command ``(r5, r7, v5, v7, a5, a7)`` of one episode (module docstring)."""

    def __init__(self) -> None:
        self.dt = 1e-3
        self.limits = (-1.0, 1.0, 1.2, 10.0)  # ref_min, ref_max, rate, a_max of the shaping
        self.state: tuple[float, float, float, float, float, float] | None = None

    def reset(self, scenario: Scenario, dt: float, default_accel: float) -> None:
        """Take the episode's shaping limits (an unbounded acceleration: ``default_accel``) and start anew."""
        accel = float(scenario.accel_limit)
        self.dt = float(dt)
        self.limits = (float(scenario.ref_min), float(scenario.ref_max), float(scenario.rate_limit),
                       accel if math.isfinite(accel) else float(default_accel))
        self.state = None

    def predict(self, q: np.ndarray) -> tuple[float, float, float, float]:
        """``(r5, r7, v5, v7)`` of this step: the shaper's prediction from the last sample, operation for operation
        (the first step: the elbows where they are, inside the bounds, at rest)."""
        lo, hi, _, _ = self.limits
        dt = self.dt
        if self.state is None:
            r5, r7 = (min(max(float(q[i]), lo), hi) for i in (Q5, Q7))
            return r5, r7, 0.0, 0.0
        r5, r7, v5, v7, a5, a7 = self.state
        r5, v5 = r5 + v5 * dt + 0.5 * a5 * dt * dt, v5 + a5 * dt
        r7, v7 = r7 + v7 * dt + 0.5 * a7 * dt * dt, v7 + a7 * dt
        r5, v5 = (hi, min(v5, 0.0)) if r5 > hi else (lo, max(v5, 0.0)) if r5 < lo else (r5, v5)
        r7, v7 = (hi, min(v7, 0.0)) if r7 > hi else (lo, max(v7, 0.0)) if r7 < lo else (r7, v7)
        return r5, r7, v5, v7

    def bounded(self, r: float, v: float, a: float) -> float:
        """``docs/shaping.md`` step 5: the next velocity within the rate and the braking speeds towards both
        position bounds, and ``|a| <= a_max``."""
        lo, hi, rate, amax = self.limits
        dt = self.dt
        v_hi = min(rate, braking_speed(hi - r, amax, dt))
        v_lo = -min(rate, braking_speed(r - lo, amax, dt))
        a = min(max(a, (v_lo - v) / dt), (v_hi - v) / dt)
        return min(max(a, -amax), amax)

    def step(self, pred: tuple[float, float, float, float], a5: float | None,
             a7: float | None) -> dict[str, tuple[float, float]]:
        """This step's sample from :meth:`predict`'s ``pred`` with the planned accelerations ``a5, a7``
        bounded (``None``: brake to rest)."""
        r5, r7, v5, v7 = pred
        dt = self.dt
        a5 = self.bounded(r5, v5, -v5 / dt if a5 is None else a5)
        a7 = self.bounded(r7, v7, -v7 / dt if a7 is None else a7)
        self.state = (r5, r7, v5, v7, a5, a7)
        return {"q": (r5, r7), "qd": (v5, v7), "qdd": (a5, a7)}


__all__ = ["ElbowCommand"]
