"""A scenario as data: initial state, horizon, swing-axis mode, reference limits, limit profile.

Numbers the user may change have one home, here.  A scenario loads from TOML (a top-level
table or a ``[scenario]`` table) and is validated on construction: a bad value raises
:class:`ScenarioError` whose one-line message names the value and what is allowed.
"""

from __future__ import annotations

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

    ``limits``: ``paper`` saturates the arm torques at Kinova's limits and reports joint speeds;
    ``hardware`` also asks references that can plan (trajopt) to respect Kinova's speed limits.
    """

    q2_0: float = 0.1
    duration_s: float = 15.0
    mode: str = "passive"
    ref_min: float = -1.0
    ref_max: float = 1.0
    rate_limit: float = 1.2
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
                if not math.isfinite(value) and not (f.name == "rate_limit" and value == math.inf):
                    raise ScenarioError(f"{f.name} = {value!r}: expected a finite number")
                object.__setattr__(self, f.name, float(value))
        if not -1.5 <= self.q2_0 <= 1.5:
            raise ScenarioError(f"q2_0 = {self.q2_0!r}: allowed range is [-1.5, 1.5] rad")
        if not 0.0 < self.duration_s <= 600.0:
            raise ScenarioError(f"duration_s = {self.duration_s!r}: allowed range is (0, 600] s")
        if self.mode not in MODES:
            raise ScenarioError(f"mode = {self.mode!r}: allowed values are {', '.join(MODES)}")
        if self.limits not in LIMIT_PROFILES:
            raise ScenarioError(f"limits = {self.limits!r}: allowed values are {', '.join(LIMIT_PROFILES)}")
        if not (-2.2 <= self.ref_min < self.ref_max <= 2.2):
            raise ScenarioError(f"reference bounds [{self.ref_min}, {self.ref_max}]: need "
                                "-2.2 <= ref_min < ref_max <= 2.2 rad (inside Kinova's q5 range)")
        if not self.rate_limit > 0.0:
            raise ScenarioError(f"rate_limit = {self.rate_limit!r}: must be > 0 rad/s (inf for none)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ScenarioError(f"seed = {self.seed!r}: expected a non-negative integer")
        if not 0.0 < self.platform_force_N <= 1000.0:
            raise ScenarioError(f"platform_force_N = {self.platform_force_N!r}: allowed range is (0, 1000] N")
        if not 0.0 < self.platform_torque_Nm <= 100.0:
            raise ScenarioError(f"platform_torque_Nm = {self.platform_torque_Nm!r}: allowed range is (0, 100] N m")

    # ------------------------------------------------------------------ I/O
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from a mapping; unknown keys are refused by name."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ScenarioError(f"unknown scenario key {unknown[0]!r}: allowed keys are {', '.join(sorted(known))}")
        return cls(**data)

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Load ``path`` (keys at top level or under ``[scenario]``)."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ScenarioError(f"scenario file {str(path)!r} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"scenario file {str(path)!r} is not valid TOML: {exc}") from None
        if "scenario" in data and isinstance(data["scenario"], dict):
            data = data["scenario"]
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def replace(self, **changes: Any) -> Scenario:
        return replace(self, **changes)

    def summary(self) -> dict[str, Any]:
        """The ``scenario`` object of the metrics JSON."""
        return {"q2_0": self.q2_0, "duration_s": self.duration_s, "mode": self.mode,
                "limits": self.limits}
