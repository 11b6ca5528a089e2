"""What a comparison runs: references x initial angles on one base scenario, and how."""

from __future__ import annotations

from dataclasses import dataclass, field

from workbench.analysis.provenance import usable_cpus
from workbench.paper import FILMSTRIP_TIMES, INITIAL_ANGLES
from workbench.scenario import Scenario

DEFAULT_REFERENCES = ("sac", "energy", "trajopt")


def default_jobs() -> int:
    """Episodes run at once by default: the CPUs this process may use."""
    return usable_cpus()


@dataclass(frozen=True)
class CompareConfig:
    """What to compare and how.  ``base`` carries every scenario setting except ``q2_0``."""

    references: tuple[str, ...] = DEFAULT_REFERENCES
    q2_0: tuple[float, ...] = INITIAL_ANGLES
    base: Scenario = field(default_factory=Scenario)
    jobs: int = field(default_factory=default_jobs)
    render: bool = True
    video: bool = False
    progress: bool = True
    analysis: bool = True
    filmstrip_times: tuple[float, ...] = FILMSTRIP_TIMES

    def __post_init__(self) -> None:
        if not self.references:
            raise ValueError("no reference to compare")
        if not self.q2_0:
            raise ValueError("no initial angle to compare")
        if self.jobs < 1:
            raise ValueError(f"jobs = {self.jobs}: need at least 1")
        self.scenarios()  # validates every q2_0

    def scenarios(self) -> list[Scenario]:
        """One scenario per initial angle (validated)."""
        return [self.base.replace(q2_0=float(q)) for q in self.q2_0]
