"""The ``Reference`` protocol: what a swing-up reference implements, and how its output is read.

A reference is any object with

* ``reset(self, scenario) -> None`` — called once before an episode (``scenario.seed`` is the
  seed for anything random the reference does: the same seed, the same episode);
* ``__call__(self, t, q, qdot)`` — ``t`` in seconds, ``q`` and ``qdot`` the 10 generalised
  coordinates in the paper's order ``q1..q10`` (numpy arrays, read-only copies); it returns
  ``(q5_ref, q7_ref)`` in radians, or, for feedforward, either a mapping
  ``{"q": (q5, q7), "qd": (qd5, qd7), "qdd": (qdd5, qdd7)}`` (``qd``/``qdd`` optional) or a
  tuple of three pairs ``((q5, q7), (qd5, qd7), (qdd5, qdd7))``;
* optionally ``rate_hz``: the reference is called at that rate and held in between
  (zero-order hold); default: every 1 kHz control step.

A reference may declare its roles in a comparison through optional class attributes (the
comparison reads them; it never guesses a role from a reference's name):

* ``is_optimum: bool = True`` — its peak |q2| is the optimum that every reference's
  ``optimality_gap`` (peak / optimum's peak on the same scenario) divides by;
* ``training_curve`` — the CSV of its training (columns :data:`TRAINING_CURVE_COLUMNS`, one
  row per point), as a path or a no-argument callable (e.g. a ``classmethod``) returning one
  (or ``None``); the report plots it on a page of its own, with the scalar entries of a
  ``metadata.json`` beside the CSV where there is one.

The workbench, not the reference, shapes what it returns (:mod:`workbench.references.shaping`).
A reference whose ``reset`` or ``__call__`` raises ends its episode with status ``failed`` and
the exception, with the reference's file and line, as the reason (:mod:`workbench.sim.runner`);
a :class:`~workbench.errors.UsageError` it raises (say, a missing cached solution) is bad input
(one line, exit code 2), and so is an option its constructor refuses with a ``ValueError`` or
``TypeError`` (:func:`workbench.references.make`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from math import isfinite
from typing import Any, Protocol, runtime_checkable

import numpy as np

from workbench.errors import ReferenceProtocolError
from workbench.scenario import Scenario

#: the columns of a reference's ``training_curve`` CSV
TRAINING_CURVE_COLUMNS = ("timesteps", "episodes", "wall_s", "mean_episode_reward")


@runtime_checkable
class Reference(Protocol):
    """What a swing-up reference implements (see the module docstring)."""

    def reset(self, scenario: Scenario) -> None: ...

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> Any: ...


@dataclass(frozen=True)
class ElbowSample:
    """One reference sample: positions, and feedforward where the reference gave it."""

    q: np.ndarray  # (2,) q5, q7
    qd: np.ndarray | None = None
    qdd: np.ndarray | None = None


def _pair(value: Any, what: str, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ReferenceProtocolError(f"reference {name} returned {what} {value!r}: expected two numbers") from None
    if arr.shape != (2,):
        raise ReferenceProtocolError(
            f"reference {name} returned {what} of shape {np.shape(value)}: expected two numbers (q5, q7)")
    if not (isfinite(arr[0]) and isfinite(arr[1])):  # math.isfinite: this runs at up to 1 kHz
        raise ReferenceProtocolError(f"reference {name} returned non-finite {what} {arr.tolist()}")
    return arr


def _is_vector(v: Any) -> bool:
    """``np.ndim(v) == 1``, without numpy's dispatch for the common array and tuple cases."""
    if type(v) is np.ndarray:
        return v.ndim == 1
    return np.ndim(v) == 1


def normalise(value: Any, name: str = "") -> ElbowSample:
    """Turn whatever a reference returned into an :class:`ElbowSample` (or refuse clearly)."""
    if isinstance(value, Mapping):
        if "q" not in value:
            raise ReferenceProtocolError(f"reference {name} returned a mapping without 'q'")
        qd = _pair(value["qd"], "qd", name) if value.get("qd") is not None else None
        qdd = _pair(value["qdd"], "qdd", name) if value.get("qdd") is not None else None
        return ElbowSample(_pair(value["q"], "q", name), qd, qdd)
    if isinstance(value, (tuple, list)) and len(value) == 3 and _is_vector(value[0]) and _is_vector(value[1]) \
            and _is_vector(value[2]):
        return ElbowSample(_pair(value[0], "q", name), _pair(value[1], "qd", name),
                           _pair(value[2], "qdd", name))
    return ElbowSample(_pair(value, "(q5_ref, q7_ref)", name))



def check_protocol(obj: Any, name: str) -> None:
    """Refuse an object that does not satisfy :class:`Reference`, naming what is missing."""
    for attr in ("reset", "__call__"):
        member = getattr(type(obj), attr, None)
        if member is None or (attr == "__call__" and not callable(obj)):
            raise ReferenceProtocolError(f"reference {name} has no {attr}(): a reference needs "
                                         "reset(scenario) and __call__(t, q, qdot)")
    rate = getattr(obj, "rate_hz", None)
    if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 < rate <= 1000):
        raise ReferenceProtocolError(f"reference {name} has rate_hz = {rate!r}: allowed range is (0, 1000] Hz")

