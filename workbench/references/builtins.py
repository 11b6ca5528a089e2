"""The built-in references: ``hold`` and ``sine``."""

from __future__ import annotations

import math

import numpy as np

from workbench.scenario import Scenario


def _number(name: str, value: object) -> float:
    """``value`` as a finite float, or a ``ValueError`` naming the option (nan and inf are refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} = {value!r}: expected a number")
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r}: expected a finite number")
    return float(value)


class Hold:
    """Hold the home pose: ``q5_ref, q7_ref`` = their home values."""

    def __init__(self, q5: float = 0.0, q7: float = 0.0) -> None:
        self.q5, self.q7 = _number("q5", q5), _number("q7", q7)

    def reset(self, scenario: Scenario) -> None:
        return None

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        return self.q5, self.q7


class Sine:
    """``q5_ref = A s(t) sin(2 pi f t)``, ``q7_ref = A s(t) sin(2 pi f t + phase)``, with feedforward.

    ``s(t)`` is a raised-cosine envelope rising from 0 to 1 over ``ramp_s`` seconds, so the
    reference starts at rest at the home pose instead of with a velocity step.
    """

    def __init__(self, frequency_hz: float = 0.5, amplitude_rad: float = 0.3,
                 phase_rad: float = math.pi / 2, ramp_s: float = 1.0) -> None:
        frequency_hz, amplitude_rad = _number("frequency_hz", frequency_hz), _number("amplitude_rad", amplitude_rad)
        phase_rad, ramp_s = _number("phase_rad", phase_rad), _number("ramp_s", ramp_s)
        if not (0.0 < frequency_hz <= 20.0):
            raise ValueError(f"frequency_hz = {frequency_hz!r}: allowed range is (0, 20] Hz")
        if not (0.0 <= amplitude_rad <= 2.0):
            raise ValueError(f"amplitude_rad = {amplitude_rad!r}: allowed range is [0, 2] rad")
        if not ramp_s >= 0.0:
            raise ValueError(f"ramp_s = {ramp_s!r}: must be >= 0 s")
        self.w = 2.0 * math.pi * frequency_hz
        self.a = amplitude_rad
        self.phase = phase_rad
        self.ramp = ramp_s

    def reset(self, scenario: Scenario) -> None:
        return None

    def envelope(self, t: float) -> tuple[float, float, float]:
        """``s, s_dot, s_ddot`` of the raised-cosine start-up envelope."""
        if self.ramp <= 0.0 or t >= self.ramp:
            return 1.0, 0.0, 0.0
        k = math.pi / self.ramp
        return 0.5 * (1 - math.cos(k * t)), 0.5 * k * math.sin(k * t), 0.5 * k * k * math.cos(k * t)

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> dict[str, np.ndarray]:
        ph = np.array([0.0, self.phase]) + self.w * t
        a, w = self.a, self.w
        s, sd, sdd = self.envelope(t)
        sin, cos = np.sin(ph), np.cos(ph)
        return {"q": a * s * sin,
                "qd": a * (sd * sin + s * w * cos),
                "qdd": a * (sdd * sin + 2 * sd * w * cos - s * w * w * sin)}
