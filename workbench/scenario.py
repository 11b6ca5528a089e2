"""A scenario as data: initial state, horizon, swing-axis mode, reference limits, limit profile,
and the perturbations of the simulated plant.

Numbers the user may change have one home, here.  A scenario loads from TOML (its keys at the
top level, or all of them in a ``[scenario]`` table and nothing beside it) and is validated on
construction: a bad value or an unknown key raises :class:`ScenarioError` whose one-line
message names the value and what is allowed (with a "did you mean" for a near miss).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from workbench.errors import ScenarioError

MODES = ("passive", "paper")
LIMIT_PROFILES = ("paper", "hardware")
PUSH_PROFILES = ("pulse", "gust")
#: the whole-body controller's variants (:mod:`workbench.control.factory`; ``docs/observer.md``):
#: ``nominal`` the paper's hierarchy, ``observer`` with a disturbance observer, ``estimator`` with a
#: state estimate between the sensor and the controller, ``robust`` with both
CONTROLLERS = ("nominal", "observer", "estimator", "robust")


@dataclass(frozen=True)
class PerturbationKey:
    """One perturbation key of :class:`Scenario`: its name, unit, allowed range and meaning.

    ``range`` is ``(lo, hi)`` for a number (``low_open``: ``lo`` itself excluded) or the
    allowed words for a choice.  Its default in :class:`Scenario` means "nominal".
    """

    key: str
    unit: str
    range: tuple[float, float] | tuple[str, ...]
    description: str
    low_open: bool = False

    @property
    def is_choice(self) -> bool:
        return isinstance(self.range[0], str)

    def allowed(self) -> str:
        """``"[0, 3] kg"``, ``"(0, 5] s"`` or ``"pulse, gust"``: the range as the error messages write it."""
        if self.is_choice:
            return ", ".join(str(r) for r in self.range)
        lo, hi = self.range
        return f"{'(' if self.low_open else '['}{lo:g}, {hi:g}]{' ' + self.unit if self.unit else ''}"

    def check(self, value: Any) -> None:
        """Raise :class:`ScenarioError` (one line naming the value and what is allowed) unless ``value`` is allowed."""
        if self.is_choice:
            if value not in self.range:
                raise ScenarioError(f"{self.key} = {value!r}{did_you_mean(value, self.range)}: "
                                    f"allowed values are {self.allowed()}")
            return
        lo, hi = self.range
        if not ((lo < value if self.low_open else lo <= value) and value <= hi):
            raise ScenarioError(f"{self.key} = {value!r}: allowed range is {self.allowed()}")


#: The perturbation keys of :class:`Scenario`, in field order: a model mismatch (the controller and
#: the references keep the nominal model while the simulated plant differs), measurement and
#: actuation effects, a push, and the initial swing velocity.  Applied by
#: :mod:`workbench.plant.perturbation` (``docs/perturbations.md``).
PERTURBATION_KEYS: tuple[PerturbationKey, ...] = (
    PerturbationKey("payload_mass_kg", "kg", (0.0, 3.0),
                    "point mass at the end-effector flange (the end_effector site on bracelet_link)"),
    PerturbationKey("mass_scale", "", (0.5, 1.5), "masses and inertias of the platform and the arm's links scaled"),
    PerturbationKey("cable_length_scale", "", (0.5, 1.5), "cable length scaled (the rod's mass kept)"),
    PerturbationKey("joint_damping_Nms", "N m s/rad", (0.0, 10.0), "viscous damping added to each arm joint"),
    PerturbationKey("joint_friction_Nm", "N m", (0.0, 5.0), "dry (Coulomb) friction added to each arm joint"),
    PerturbationKey("sensor_noise_q_rad", "rad", (0.0, 0.2),
                    "Gaussian noise (std) on every measured q the controller and the reference see"),
    PerturbationKey("sensor_noise_qdot_rad_s", "rad/s", (0.0, 2.0),
                    "Gaussian noise (std) on every measured qdot the controller and the reference see"),
    PerturbationKey("delay_ms", "ms", (0.0, 200.0),
                    "actuation delay, rounded to whole 1 ms control steps (the first command held until then)"),
    PerturbationKey("torque_noise_Nm", "N m", (0.0, 10.0), "Gaussian noise (std) on each applied arm joint torque"),
    PerturbationKey("push_impulse_Ns", "N s", (-50.0, 50.0), "impulse of a horizontal push on the platform along x"),
    PerturbationKey("push_time_s", "s", (0.0, 600.0), "when the push starts"),
    PerturbationKey("push_duration_s", "s", (0.0, 5.0), "how long the push lasts", low_open=True),
    PerturbationKey("push_profile", "", PUSH_PROFILES, "pulse: constant force; gust: raised cosine (1 - cos)"),
    PerturbationKey("q2dot_0", "rad/s", (-3.0, 3.0), "initial swing velocity (task 1 satisfied at velocity level)"),
)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop episode's settings.

    ``ref_min``, ``ref_max``, ``rate_limit``, ``accel_limit``: the shaping every reference's elbow
    commands pass (:mod:`workbench.references.shaping`): position bounds [rad], speed [rad/s] and
    acceleration [rad/s^2] bounds (``inf`` lifts a bound), the bound the trajectory optimisation
    plans with.

    ``limits``: ``paper`` saturates the arm torques at Kinova's limits and reports joint speeds;
    ``hardware`` also asks references that can plan (trajopt) to respect Kinova's speed limits.

    ``seed``: the seed of whatever is random in a run.  The nominal plant and controller are
    deterministic, so two episodes of one scenario without noise are identical whatever the
    seed; it seeds the sensor and torque noise of a perturbed scenario (below), the noise and
    randomisation of the Gymnasium environment (its first ``reset()`` without a seed uses it),
    and it reaches every reference through ``reset(scenario)`` (a reference that draws random
    numbers seeds its generator from ``scenario.seed``, so the same seed gives the same
    episode).  The metrics record it.

    The perturbation keys (:data:`PERTURBATION_KEYS`, from ``payload_mass_kg`` on; units, ranges
    and meanings there, the mechanism in :mod:`workbench.plant.perturbation`): the simulated plant
    differs from the nominal model that the controller and the references keep.  Their defaults
    mean nominal; :meth:`perturbation` gives those that are not.  :meth:`to_dict` (and so the
    metrics' ``scenario``) leaves the nominal ones out, so a nominal scenario's record does not
    change when a perturbation key is added, and a perturbed one carries its perturbation.
    """

    q2_0: float = 0.1
    duration_s: float = 15.0
    mode: str = "passive"
    ref_min: float = -1.0
    ref_max: float = 1.0
    rate_limit: float = 1.2
    accel_limit: float = 10.0
    limits: str = "paper"
    seed: int = 0
    platform_force_N: float = 20.0
    platform_torque_Nm: float = 2.0
    controller: str = "nominal"
    # perturbations of the simulated plant (PERTURBATION_KEYS): the defaults are the nominal plant
    payload_mass_kg: float = 0.0
    mass_scale: float = 1.0
    cable_length_scale: float = 1.0
    joint_damping_Nms: float = 0.0
    joint_friction_Nm: float = 0.0
    sensor_noise_q_rad: float = 0.0
    sensor_noise_qdot_rad_s: float = 0.0
    delay_ms: float = 0.0
    torque_noise_Nm: float = 0.0
    push_impulse_Ns: float = 0.0
    push_time_s: float = 5.0
    push_duration_s: float = 0.1
    push_profile: str = "pulse"
    q2dot_0: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("float", float):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ScenarioError(f"{f.name} = {value!r}: expected a number")
                if not math.isfinite(value) and not (f.name in ("rate_limit", "accel_limit") and value == math.inf):
                    raise ScenarioError(f"{f.name} = {value!r}: expected a finite number")
                object.__setattr__(self, f.name, float(value))
        if not -1.5 <= self.q2_0 <= 1.5:
            raise ScenarioError(f"q2_0 = {self.q2_0!r}: allowed range is [-1.5, 1.5] rad")
        if not 0.0 < self.duration_s <= 600.0:
            raise ScenarioError(f"duration_s = {self.duration_s!r}: allowed range is (0, 600] s")
        if self.mode not in MODES:
            raise ScenarioError(f"mode = {self.mode!r}{did_you_mean(self.mode, MODES)}: "
                                f"allowed values are {', '.join(MODES)}")
        if self.controller not in CONTROLLERS:
            raise ScenarioError(f"controller = {self.controller!r}{did_you_mean(self.controller, CONTROLLERS)}: "
                                f"allowed values are {', '.join(CONTROLLERS)}")
        if self.limits not in LIMIT_PROFILES:
            raise ScenarioError(f"limits = {self.limits!r}{did_you_mean(self.limits, LIMIT_PROFILES)}: "
                                f"allowed values are {', '.join(LIMIT_PROFILES)}")
        if not (-2.2 <= self.ref_min < self.ref_max <= 2.2):
            raise ScenarioError(f"reference bounds [{self.ref_min}, {self.ref_max}]: need "
                                "-2.2 <= ref_min < ref_max <= 2.2 rad (inside Kinova's q5 range)")
        if not self.rate_limit > 0.0:
            raise ScenarioError(f"rate_limit = {self.rate_limit!r}: must be > 0 rad/s (inf for none)")
        if not self.accel_limit > 0.0:
            raise ScenarioError(f"accel_limit = {self.accel_limit!r}: must be > 0 rad/s^2 (inf for none)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ScenarioError(f"seed = {self.seed!r}: expected a non-negative integer")
        if not 0.0 < self.platform_force_N <= 1000.0:
            raise ScenarioError(f"platform_force_N = {self.platform_force_N!r}: allowed range is (0, 1000] N")
        if not 0.0 < self.platform_torque_Nm <= 100.0:
            raise ScenarioError(f"platform_torque_Nm = {self.platform_torque_Nm!r}: allowed range is (0, 100] N m")
        for spec in PERTURBATION_KEYS:
            spec.check(getattr(self, spec.key))

    # ------------------------------------------------------------------ I/O
    @classmethod
    def keys(cls) -> tuple[str, ...]:
        """The scenario's keys, in field order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from a mapping; an unknown key is refused by name (with a "did you mean")."""
        known = cls.keys()
        for key in data:
            if key not in known:
                raise ScenarioError(f"unknown scenario key {key!r}{did_you_mean(key, known)}: "
                                    f"allowed keys are {', '.join(known)}")
        return cls(**data)

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Load ``path``: the scenario's keys at the top level, or under ``[scenario]`` with nothing beside it."""
        path = Path(path)
        name = str(path)
        if not name.strip():
            raise ScenarioError("scenario file '': expected a path to a .toml file")
        try:
            text = path.read_bytes().decode("utf-8")
        except FileNotFoundError:
            raise ScenarioError(f"scenario file {name!r} does not exist") from None
        except IsADirectoryError:
            raise ScenarioError(f"scenario file {name!r} is a folder: expected a .toml file") from None
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"scenario file {name!r} is not UTF-8 text (byte {exc.start}): "
                                "expected a TOML file") from None
        except OSError as exc:
            raise ScenarioError(f"scenario file {name!r} cannot be read: {exc.strerror or exc}") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"scenario file {name!r} is not valid TOML: {' '.join(str(exc).split())}") from None
        where = f"scenario file {name!r}: "
        if "scenario" in data:
            table = data["scenario"]
            if not isinstance(table, dict):
                raise ScenarioError(f"{where}scenario = {table!r}: expected a [scenario] table")
            for key in data:
                if key != "scenario":
                    hint = (" (a scenario key: move it into [scenario])" if key in cls.keys()
                            else did_you_mean(key, ("scenario",)))
                    raise ScenarioError(f"{where}unknown top-level key {key!r}{hint}: "
                                        "the file holds one [scenario] table (or the scenario's keys at the top level)")
            data = table
        else:
            for key, value in data.items():
                if isinstance(value, dict):  # a table that is not [scenario]: a typo or a stray section
                    raise ScenarioError(f"{where}unknown table [{key}]{did_you_mean(key, ('scenario',))}: "
                                        "the scenario's keys go at the top level or in [scenario]")
        try:
            return cls.from_dict(data)
        except ScenarioError as exc:
            raise ScenarioError(f"{where}{exc}") from None

    def to_dict(self, full: bool = False) -> dict[str, Any]:
        """Every key and its value, less the perturbation keys at their nominal defaults and a ``nominal``
        controller (``full``: all): a nominal run's record names neither, whatever keys exist.

        ``Scenario.from_dict(s.to_dict()) == s`` either way.
        """
        d = asdict(self)
        if not full:
            if d["controller"] == "nominal":
                del d["controller"]
            nominal = _nominal()
            for spec in PERTURBATION_KEYS:
                if d[spec.key] == nominal[spec.key]:
                    del d[spec.key]
        return d

    def perturbation(self) -> dict[str, Any]:
        """The perturbation keys whose values are not nominal, in :data:`PERTURBATION_KEYS` order."""
        nominal = _nominal()
        return {s.key: getattr(self, s.key) for s in PERTURBATION_KEYS if getattr(self, s.key) != nominal[s.key]}

    def replace(self, **changes: Any) -> Scenario:
        return replace(self, **changes)

    def summary(self) -> dict[str, Any]:
        """The ``scenario`` object of the metrics JSON: :meth:`to_dict`, the first four first (a fixed order).

        ``rate_limit`` may be ``inf`` (no limit), which the sanitised outputs of a comparison write as ``null``.
        """
        first = ("q2_0", "duration_s", "mode", "limits")
        d = self.to_dict()
        return {**{k: d[k] for k in first}, **{k: v for k, v in d.items() if k not in first}}


def _nominal() -> dict[str, Any]:
    """The defaults of the perturbation keys (nominal)."""
    return {f.name: f.default for f in fields(Scenario) if f.name in _PERTURBATION_NAMES}


_PERTURBATION_NAMES = frozenset(s.key for s in PERTURBATION_KEYS)


def did_you_mean(word: str, allowed: Any) -> str:
    """``" (did you mean 'x'?)"`` for a near miss of ``word`` among ``allowed`` (case-insensitive), else ``""``."""
    allowed = [str(a) for a in allowed]
    folded = {a.lower(): a for a in allowed}
    close = difflib.get_close_matches(str(word).lower(), list(folded), n=1, cutoff=0.6)
    return f" (did you mean {folded[close[0]]!r}?)" if close else ""
