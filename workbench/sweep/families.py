"""The perturbation families of a robustness sweep: what each sets in the scenario, its unit and levels.

A family is one kind of perturbation of the *simulated* plant (the controller and the
references keep the nominal model), swept over levels from harmless to breaking, in the
spirit of the robustness leaderboard of RealAIGym's double_pendulum benchmark (model
inaccuracies, measurement noise, torque noise, delay; ``docs/sweep.md``).  Each level is
a set of :class:`~workbench.scenario.Scenario` overrides (:meth:`Family.overrides`).  A
``random`` family draws from the scenario's seeded generator, so it runs once per seed; a
deterministic one runs once (the first seed).

Light on purpose (no numpy, no simulator): the command line's parser and ``--list`` read it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from workbench.errors import UsageError

#: a level: one number, or (for ``initial_state``) the pair ``(q2_0 [rad], q2dot_0 [rad/s])``
Level = float | tuple[float, float]

#: when a push starts [s] (the swing is building up then, 1/3 of a default episode)
PUSH_TIME_S = 5.0
#: the standard deviation of the velocity noise per unit of angle noise: qdot noise = 10 x q noise
SENSOR_NOISE_QDOT_PER_Q = 10.0


@dataclass(frozen=True)
class Family:
    """One perturbation family.

    ``keys``: the scenario keys it sets; a level's range is the scenario's own for the first
    key (:data:`~workbench.scenario.PERTURBATION_KEYS`; each key's for a pair); ``fixed``:
    further overrides that every level sets (the push's start time).
    """

    name: str
    keys: tuple[str, ...]
    unit: str
    levels: tuple[Level, ...]
    random: bool
    description: str
    pair: bool = False  # a level is the pair (q2_0, q2dot_0)
    fixed: tuple[tuple[str, Any], ...] = ()

    @property
    def lo(self) -> Any:
        """The smallest allowed level (a pair of bounds for a pair)."""
        return tuple(key_range(k)[0] for k in self.keys) if self.pair else key_range(self.keys[0])[0]

    @property
    def hi(self) -> Any:
        """The largest allowed level (a pair of bounds for a pair)."""
        return tuple(key_range(k)[1] for k in self.keys) if self.pair else key_range(self.keys[0])[1]

    def overrides(self, level: Level) -> dict[str, Any]:
        """The scenario overrides of ``level``."""
        if self.pair:
            a, b = level  # type: ignore[misc]
            out: dict[str, Any] = {self.keys[0]: float(a), self.keys[1]: float(b)}
        elif self.name == "sensor_noise":
            out = {self.keys[0]: float(level), self.keys[1]: SENSOR_NOISE_QDOT_PER_Q * float(level)}  # type: ignore[arg-type]
        else:
            out = {self.keys[0]: float(level)}  # type: ignore[arg-type]
        out.update(dict(self.fixed))
        return out

    def label(self, level: Level) -> str:
        """``level`` as the tables and plots show it (``0.5``; ``0.1, -1`` for a pair)."""
        if self.pair:
            a, b = level  # type: ignore[misc]
            return f"{a:g}, {b:g}"
        return f"{float(level):g}"  # type: ignore[arg-type]

    def allowed(self) -> str:
        """The allowed range in words."""
        if self.pair:
            lo, hi = self.lo, self.hi
            return (f"pairs Q2:Q2DOT with q2_0 in [{lo[0]:g}, {hi[0]:g}] rad and q2dot_0 in "  # type: ignore[index]
                    f"[{lo[1]:g}, {hi[1]:g}] rad/s")  # type: ignore[index]
        return f"{self.lo:g} to {self.hi:g} {self.unit}"

    def parse_level(self, text: str, option: str = "--levels") -> Level:
        """One level from text; a bad one is a one-line :class:`UsageError` naming it and the range."""
        where = f"{option} {self.name}: level {text!r}"
        if self.pair:
            parts = text.split(":")
            if len(parts) != 2:
                raise UsageError(f"{where} is not a pair Q2:Q2DOT (allowed: {self.allowed()})")
            a, b = (_number(p, where, self.allowed()) for p in parts)
            lo, hi = self.lo, self.hi
            if not (lo[0] <= a <= hi[0] and lo[1] <= b <= hi[1]):  # type: ignore[index]
                raise UsageError(f"{where} is outside the allowed range ({self.allowed()})")
            return (a, b)
        v = _number(text, where, self.allowed())
        if not self.lo <= v <= self.hi:  # type: ignore[operator]
            raise UsageError(f"{where} is outside the allowed range [{self.lo:g}, {self.hi:g}] {self.unit}")
        return v

    def parse_levels(self, text: str, option: str = "--levels") -> tuple[Level, ...]:
        """Comma-separated levels (each once), in the order given."""
        items = [t.strip() for t in text.split(",")]
        if not text.strip() or any(not t for t in items):
            raise UsageError(f"{option} {self.name}={text!r}: expected comma-separated levels "
                             f"(allowed: {self.allowed()}), e.g. {self.name}={self._example()}")
        levels = tuple(self.parse_level(t, option) for t in items)
        seen: set[Any] = set()
        for t, lv in zip(items, levels, strict=True):
            if lv in seen:
                raise UsageError(f"{option} {self.name}: level {t!r} is given twice (each level runs once)")
            seen.add(lv)
        return levels

    def _example(self) -> str:
        if self.pair:
            return ",".join(f"{a:g}:{b:g}" for a, b in self.levels[:2])  # type: ignore[misc]
        return ",".join(f"{float(lv):g}" for lv in self.levels[:3])  # type: ignore[arg-type]

    def levels_text(self) -> str:
        """The default levels as ``--list`` shows them (``0, 0.5, 1 kg``)."""
        if self.pair:
            return "; ".join(f"({self.label(lv)})" for lv in self.levels) + " (rad, rad/s)"
        return ", ".join(self.label(lv) for lv in self.levels) + (f" {self.unit}" if self.unit else "")


#: the range of q2_0 [rad] (the scenario checks it in its constructor; it is not a perturbation key)
Q2_0_RANGE = (-1.5, 1.5)


def key_range(key: str) -> tuple[float, float]:
    """The allowed range of a numeric scenario key, as :class:`~workbench.scenario.Scenario` checks it."""
    from workbench.scenario import PERTURBATION_KEYS

    if key == "q2_0":
        return Q2_0_RANGE
    spec = next(s for s in PERTURBATION_KEYS if s.key == key)
    return spec.range  # type: ignore[return-value]


def _number(text: str, where: str, allowed: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"{where} is not a number (allowed: {allowed})") from None
    if not math.isfinite(v):
        raise UsageError(f"{where} is not a finite number (allowed: {allowed})")
    return v


#: every family, in the order of the report (model, then sensing and actuation, then disturbances)
FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("payload_mass", ("payload_mass_kg",), "kg", (0.0, 0.005, 0.01, 0.05, 0.2, 1.0), False,
           "a payload at the end-effector flange that the model does not know"),
    Family("mass_scale", ("mass_scale",), "x nominal", (0.5, 0.9, 0.98, 1.0, 1.02, 1.1, 1.5), False,
           "the platform's and the arm links' masses and inertias scaled"),
    Family("cable_length", ("cable_length_scale",), "x nominal", (0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5),
           False,
           "the cable's length scaled (the swing's period changes)"),
    Family("joint_damping", ("joint_damping_Nms",), "N m s/rad", (0.0, 0.001, 0.005, 0.05, 0.5, 5.0), False,
           "viscous damping in each arm joint that the model does not know"),
    Family("joint_friction", ("joint_friction_Nm",), "N m", (0.0, 0.001, 0.005, 0.05, 0.5, 5.0), False,
           "dry (Coulomb) friction in each arm joint that the model does not know"),
    Family("sensor_noise", ("sensor_noise_q_rad", "sensor_noise_qdot_rad_s"), "rad",
           (0.0, 0.0001, 0.0005, 0.002, 0.01, 0.05), True,
           f"Gaussian noise on the measured q (std = level) and qdot (std = {SENSOR_NOISE_QDOT_PER_Q:g} x level "
           "rad/s) that the controller and the reference see"),
    Family("delay", ("delay_ms",), "ms", (0.0, 2.0, 5.0, 10.0, 20.0, 50.0), False,
           "an actuation delay (whole 1 ms steps)"),
    Family("torque_noise", ("torque_noise_Nm",), "N m", (0.0, 0.005, 0.02, 0.1, 1.0, 5.0), True,
           "Gaussian noise on each applied arm torque (std = level)"),
    Family("push", ("push_impulse_Ns",), "N s", (-50.0, -10.0, -2.0, 0.0, 2.0, 10.0, 50.0), False,
           f"a horizontal push on the platform along x (the swing's plane) at t = {PUSH_TIME_S:g} s, signed",
           fixed=(("push_time_s", PUSH_TIME_S),)),
    Family("initial_state", ("q2_0", "q2dot_0"), "rad, rad/s",
           tuple((q2, v) for q2 in (0.1, -0.05) for v in (0.0, 1.0, -1.0, 2.0, -2.0)), False,
           "the initial swing (q2_0, q2dot_0); each is judged against the nominal episode from rest at its q2_0",
           pair=True),
)}


def get_family(name: str, option: str = "--family") -> Family:
    """The family called ``name``; an unknown one is a one-line :class:`UsageError` (with a near miss)."""
    from workbench.scenario import did_you_mean

    if name not in FAMILIES:
        raise UsageError(f"{option} {name!r}{did_you_mean(name, FAMILIES)}: allowed families are "
                         f"{', '.join(FAMILIES)}")
    return FAMILIES[name]


def parse_levels_option(items: Sequence[str] | None) -> dict[str, tuple[Level, ...]]:
    """``--levels FAMILY=L1,L2,...`` (repeatable) to ``{family: levels}``; each family at most once."""
    out: dict[str, tuple[Level, ...]] = {}
    for item in items or []:
        name, sep, rest = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise UsageError(f"--levels {item!r}: expected FAMILY=L1,L2,... e.g. payload_mass=0,0.5,1")
        family = get_family(name, "--levels")
        if name in out:
            raise UsageError(f"--levels {name}: given twice (one --levels per family)")
        out[name] = family.parse_levels(rest)
    return out


def family_table() -> str:
    """``--list``: every family, its scenario keys and unit, random or not, its default levels."""
    lines = []
    for f in FAMILIES.values():
        rnd = "random, one episode per seed" if f.random else "deterministic"
        lines.append(f"{f.name:<15} {' + '.join(f.keys)} [{f.unit}]; {rnd}")
        lines.append(f"{'':<15} {f.description}")
        lines.append(f"{'':<15} default levels: {f.levels_text()}")
    return "\n".join(lines)
