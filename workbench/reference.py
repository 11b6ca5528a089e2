"""The ``Reference`` protocol, reference limits and the registry.

A reference is any object with

* ``reset(self, scenario) -> None`` — called once before an episode;
* ``__call__(self, t, q, qdot)`` — ``t`` in seconds, ``q`` and ``qdot`` the 10 generalised
  coordinates in the paper's order ``q1..q10`` (numpy arrays, read-only copies); it returns
  ``(q5_ref, q7_ref)`` in radians, or, for feedforward, either a mapping
  ``{"q": (q5, q7), "qd": (qd5, qd7), "qdd": (qdd5, qdd7)}`` (``qd``/``qdd`` optional) or a
  tuple of three pairs ``((q5, q7), (qd5, qd7), (qdd5, qdd7))``;
* optionally ``rate_hz``: the reference is called at that rate and held in between
  (zero-order hold); default: every 1 kHz control step.

The workbench, not the reference, clamps to the scenario's bounds and rate limit
(:class:`ReferenceLimiter`).  The registry resolves a name from the entry-point group
``workbench.references``, a ``module:Class``, or a ``path/to/file.py:Class``.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from workbench.controller import TaskReference
from workbench.plant import Q5, Q7
from workbench.scenario import Scenario

ENTRY_POINT_GROUP = "workbench.references"


@runtime_checkable
class Reference(Protocol):
    """What a swing-up reference implements (see the module docstring)."""

    def reset(self, scenario: Scenario) -> None: ...

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> Any: ...


class ReferenceProtocolError(ValueError):
    """A reference could not be loaded or returned something outside the protocol."""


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
    if not np.all(np.isfinite(arr)):
        raise ReferenceProtocolError(f"reference {name} returned non-finite {what} {arr.tolist()}")
    return arr


def normalise(value: Any, name: str = "") -> ElbowSample:
    """Turn whatever a reference returned into an :class:`ElbowSample` (or refuse clearly)."""
    if isinstance(value, Mapping):
        if "q" not in value:
            raise ReferenceProtocolError(f"reference {name} returned a mapping without 'q'")
        qd = _pair(value["qd"], "qd", name) if value.get("qd") is not None else None
        qdd = _pair(value["qdd"], "qdd", name) if value.get("qdd") is not None else None
        return ElbowSample(_pair(value["q"], "q", name), qd, qdd)
    if isinstance(value, (tuple, list)) and len(value) == 3 and all(np.ndim(v) == 1 for v in value):
        return ElbowSample(_pair(value[0], "q", name), _pair(value[1], "qd", name),
                           _pair(value[2], "qdd", name))
    return ElbowSample(_pair(value, "(q5_ref, q7_ref)", name))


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


# ---------------------------------------------------------------------- built-ins
class Hold:
    """Hold the home pose: ``q5_ref, q7_ref`` = their home values."""

    def __init__(self, q5: float = 0.0, q7: float = 0.0) -> None:
        self.q5, self.q7 = float(q5), float(q7)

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


BUILTINS: dict[str, type] = {"hold": Hold, "sine": Sine}


# ---------------------------------------------------------------------- registry
def available() -> list[str]:
    """Names a user can pass: the built-ins and the ``workbench.references`` entry points."""
    names = set(BUILTINS)
    names.update(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))
    return sorted(names)


def _load_file_class(spec: str) -> type:
    path_str, _, cls_name = spec.rpartition(":")
    path = Path(path_str)
    if not path.is_file():
        raise ReferenceProtocolError(f"reference file {path_str!r} does not exist")
    mod_name = f"workbench_user_{path.stem}_{abs(hash(str(path.resolve())))}"
    module_spec = importlib.util.spec_from_file_location(mod_name, path)
    if module_spec is None or module_spec.loader is None:
        raise ReferenceProtocolError(f"reference file {path_str!r} cannot be imported")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[mod_name] = module
    try:
        module_spec.loader.exec_module(module)
    except Exception as exc:  # a student's file may fail in any way; say which
        raise ReferenceProtocolError(f"reference file {path_str!r} failed to import: {exc!r}") from None
    if not hasattr(module, cls_name):
        raise ReferenceProtocolError(f"reference file {path_str!r} has no class {cls_name!r}")
    return getattr(module, cls_name)


def _load_module_class(spec: str) -> type:
    mod_name, _, cls_name = spec.partition(":")
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ReferenceProtocolError(f"reference module {mod_name!r} cannot be imported: {exc}") from None
    if not hasattr(module, cls_name):
        raise ReferenceProtocolError(f"reference module {mod_name!r} has no class {cls_name!r}")
    return getattr(module, cls_name)


def resolve(spec: str) -> type:
    """The class behind a name, ``module:Class`` or ``file.py:Class``."""
    if spec in BUILTINS:
        return BUILTINS[spec]
    eps = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    if spec in eps:
        try:
            return eps[spec].load()
        except (ImportError, AttributeError) as exc:
            raise ReferenceProtocolError(f"reference {spec!r} ({eps[spec].value}) cannot be loaded: {exc}") from None
    if ":" in spec:
        path_part = spec.rpartition(":")[0]
        if path_part.endswith(".py") or "/" in path_part or "\\" in path_part:
            return _load_file_class(spec)
        return _load_module_class(spec)
    raise ReferenceProtocolError(
        f"unknown reference {spec!r}: allowed are {', '.join(available())}, module:Class or file.py:Class")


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


def make(spec: str | Any, **options: Any) -> Any:
    """Instantiate and check a reference from a spec string (or check an instance)."""
    if not isinstance(spec, str):
        check_protocol(spec, type(spec).__name__)
        return spec
    cls = resolve(spec)
    if not inspect.isclass(cls):
        raise ReferenceProtocolError(f"reference {spec!r} is not a class")
    try:
        obj = cls(**options)
    except TypeError as exc:
        raise ReferenceProtocolError(f"reference {spec!r} cannot be built with options {options}: {exc}") from None
    check_protocol(obj, repr(spec))
    return obj


def reference_name(spec: str | Any) -> str:
    """A short display name for a reference spec."""
    if isinstance(spec, str):
        return spec.rpartition(":")[2] if ":" in spec else spec
    return getattr(spec, "name", type(spec).__name__)


__all__ = ["Reference", "ReferenceProtocolError", "ReferenceLimiter", "ElbowSample", "normalise",
           "Hold", "Sine", "available", "resolve", "make", "check_protocol", "reference_name",
           "ENTRY_POINT_GROUP", "Q5", "Q7"]
