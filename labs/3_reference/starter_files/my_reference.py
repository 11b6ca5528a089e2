"""Your swing-up reference (lab 3, exercise 3.1): fill in ``reset`` and ``__call__``.

The workbench calls ``reset(scenario)`` once before each episode, then ``__call__(t, q, qdot)``
every ``1 / rate_hz`` seconds (the value is held in between).  ``q`` and ``qdot`` are the ten
coordinates ``q1 .. q10`` (NumPy arrays; ``q[1]`` is the swing ``q2``, ``q[4]`` and ``q[6]`` the
elbows ``q5`` and ``q7``).  Return the elbow references ``(q5_ref, q7_ref)`` in radians.  The
workbench, not you, clamps them to the scenario's bounds ([-1, 1] rad), rate (1.2 rad/s) and
acceleration (10 rad/s^2).

Run it alone with ``workbench simulate --reference my_reference.py:MyReference``, against the
shipped references with ``workbench compare --reference my_reference.py:MyReference
--reference energy --reference trajopt``.
"""

from __future__ import annotations

import numpy as np


class MyReference:
    """EXERCISE 3.1: a reference that pumps the swing to at least half of the optimum's amplitude."""

    rate_hz = 100  # called at 100 Hz

    def reset(self, scenario) -> None:
        self.scenario = scenario

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        # your law: q5_ref, q7_ref from t, the swing q[1] [rad] and its rate qdot[1] [rad/s] (and the
        # elbows q[4], q[6]); keep what it needs between calls on self (set in reset)
        q5_ref = q7_ref = 0.0  # the home pose: the swing keeps its amplitude
        return q5_ref, q7_ref
