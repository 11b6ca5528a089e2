"""A solution of lab 3: elbows bent towards the swing's side, a quarter swing early (about 70 % of the optimum).

The swing is a pendulum the elbows force (``docs/energy_law.md``, eq. 2):
``M_r00 x_ddot + K_00 x = b5 a5 + b7 a7`` with ``b5, b7 < 0``: the elbows feed energy in at the
rate ``x_dot (b5 a5 + b7 a7)``, so they should be bent to the side opposite to the swing's velocity.
The rate limit (1.2 rad/s) makes the elbows take about half a swing to cross from one bound to the
other: they lag their command by about a quarter swing, so the command leads by that much (bent
towards the side the swing is on; commanding the bounds against the velocity, ``-sign(q2_dot)``,
damps the swing).  Two
details from lab 1:

* bending the elbows moves the hanging equilibrium: ``q2_eq`` shifts by about ``0.132 rad`` per
  radian of ``q5`` and ``0.036`` per radian of ``q7``.  The phase is read about that moving
  centre, otherwise the law stalls with the elbows at a bound (from rest it never starts);
* the phase is that of a pendulum of the period measured there (2.4786 s).
"""

from __future__ import annotations

import math

import numpy as np

#: from lab 1: the swing's period at the home pose [s], its equilibrium [rad], the equilibrium's shift
#: per radian of q5 and of q7 (d q2_eq / d q5, d q2_eq / d q7)
PERIOD_S = 2.4786
Q2_EQ = -0.000426
SHIFT = (0.132, 0.036)


class MyReference:
    """``a5 = a7 = A tanh(5 sin(psi + phase))``, ``psi`` the swing's phase about its forced centre."""

    rate_hz = 100

    def __init__(self, amplitude_rad: float = 1.0, phase_rad: float = 1.6) -> None:
        self.amplitude, self.phase = float(amplitude_rad), float(phase_rad)
        self.omega = 2 * math.pi / PERIOD_S

    def reset(self, scenario) -> None:
        self.scenario = scenario

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        centre = Q2_EQ + SHIFT[0] * q[4] + SHIFT[1] * q[6]  # where the swing hangs with the elbows where they are
        x, v = float(q[1] - centre), float(qdot[1] / self.omega)
        if math.hypot(x, v) < 1e-9:  # exactly at rest: start by bending
            return self.amplitude, self.amplitude
        psi = math.atan2(-v, x)  # 0 at a positive extreme, advancing 2 pi per swing
        a = self.amplitude * math.tanh(5.0 * math.sin(psi + self.phase))
        return a, a
