"""What a comparison runs: references x initial angles on one base scenario, and how."""

from __future__ import annotations

from dataclasses import dataclass, field

from workbench.analysis.provenance import usable_cpus
from workbench.errors import UsageError
from workbench.paper import FILMSTRIP_TIMES, INITIAL_ANGLES
from workbench.scenario import Scenario

DEFAULT_REFERENCES = ("sac", "sac-paper", "sac-dr", "energy", "trajopt", "trajopt-lqr")

#: default wall-clock limit of an episode: STARTUP + PER_SIM x duration.  The shipped references run at
#: 1-15x real time, so 10 s per simulated second leaves room for a far slower or oversubscribed machine;
#: the start-up part covers what does not scale with the duration (loading a policy, a cold numba cache).
TIMEOUT_STARTUP_S = 120.0
TIMEOUT_PER_SIM_S = 10.0


def default_jobs() -> int:
    """Episodes run at once by default: the CPUs this process may use."""
    return usable_cpus()


def default_episode_timeout(duration_s: float) -> float:
    """The default wall-clock limit of an episode of ``duration_s`` simulated seconds [s]."""
    return TIMEOUT_STARTUP_S + TIMEOUT_PER_SIM_S * duration_s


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
    #: wall-clock limit of one episode [s]; ``None``: :func:`default_episode_timeout` of its duration; inf: none
    episode_timeout_s: float | None = None
    #: traces in float64 (``Trace.save``'s full layout) instead of the compact float32 one the report needs
    full_traces: bool = False
    #: the references were named by the user (``--reference``): one that does not resolve is refused before
    #: any work (one line, exit 2); ``False`` (the defaults): it is marked failed and the others run
    references_given: bool = True

    def __post_init__(self) -> None:
        if not self.references:
            raise ValueError("no reference to compare")
        if not self.q2_0:
            raise ValueError("no initial angle to compare")
        if self.jobs < 1:
            raise ValueError(f"jobs = {self.jobs}: need at least 1")
        if self.episode_timeout_s is not None and not self.episode_timeout_s > 0:
            raise ValueError(f"episode_timeout_s = {self.episode_timeout_s}: need a positive number of seconds")
        seen: set[float] = set()
        for q in self.q2_0:
            if float(q) in seen:  # one trace and one row per initial angle: a duplicate is a mistake
                raise UsageError(f"--q2-0 {float(q)!r} is given twice (each initial angle runs once)")
            seen.add(float(q))
        self.scenarios()  # validates every q2_0

    def episode_limit_s(self, scenario: Scenario) -> float:
        """The wall-clock limit of an episode of ``scenario`` [s] (``inf``: none)."""
        if self.episode_timeout_s is not None:
            return float(self.episode_timeout_s)
        return default_episode_timeout(scenario.duration_s)

    def helper_limit_s(self, scenario: Scenario) -> float:
        """The limit of the analysis and of a rendering (not episodes: never below the default)."""
        return max(self.episode_limit_s(scenario), default_episode_timeout(scenario.duration_s))

    def scenarios(self) -> list[Scenario]:
        """One scenario per initial angle (validated)."""
        return [self.base.replace(q2_0=float(q)) for q in self.q2_0]
