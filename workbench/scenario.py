"""A scenario as data: initial state, horizon, swing-axis mode, reference limits, limit profile.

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
    deterministic, so two episodes of one scenario are identical whatever the seed; it seeds
    the noise and randomisation of the Gymnasium environment (its first ``reset()`` without a
    seed uses it) and of sweeps over perturbed plants, and it reaches every reference through
    ``reset(scenario)`` (a reference that draws random numbers seeds its generator from
    ``scenario.seed``, so the same seed gives the same episode).  The metrics record it.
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

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def replace(self, **changes: Any) -> Scenario:
        return replace(self, **changes)

    def summary(self) -> dict[str, Any]:
        """The ``scenario`` object of the metrics JSON: every key (the first four first, as before).

        ``rate_limit`` may be ``inf`` (no limit), which the sanitised outputs of a comparison write as ``null``.
        """
        first = ("q2_0", "duration_s", "mode", "limits")
        d = self.to_dict()
        return {**{k: d[k] for k in first}, **{k: v for k, v in d.items() if k not in first}}


def did_you_mean(word: str, allowed: Any) -> str:
    """``" (did you mean 'x'?)"`` for a near miss of ``word`` among ``allowed`` (case-insensitive), else ``""``."""
    allowed = [str(a) for a in allowed]
    folded = {a.lower(): a for a in allowed}
    close = difflib.get_close_matches(str(word).lower(), list(folded), n=1, cutoff=0.6)
    return f" (did you mean {folded[close[0]]!r}?)" if close else ""
