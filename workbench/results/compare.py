"""What a comparison ran and produced: its config and typed results, everything the report, the JSON and the
CSV are made of.

A leaf below ``workbench.compare`` (which makes these) and ``workbench.report`` (which draws them):
nothing here imports the plant, the controller or a model file, nor numpy at import time (the
command line's parser reads :data:`DEFAULT_REFERENCES` and :func:`default_jobs`).  The comparison
captures into these types every setting it ran with (:class:`CompareConfig`, :class:`RunSettings`),
the training curve of each reference that declares one (:class:`TrainingCurve`) and its provenance,
so the report reads them and reopens nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from workbench.analysis.provenance import usable_cpus
from workbench.errors import UsageError
from workbench.paper import FILMSTRIP_TIMES, INITIAL_ANGLES
from workbench.scenario import Scenario
from workbench.timeouts import default_episode_timeout

if TYPE_CHECKING:
    import numpy as np

    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.results.sweep import RobustnessScores
    from workbench.sim.trace import Trace

DEFAULT_REFERENCES = ("mpc", "sac", "sac-paper", "sac-dr", "energy", "trajopt", "trajopt-lqr")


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
    #: wall-clock limit of one episode [s]; ``None``: :func:`~workbench.timeouts.default_episode_timeout` of its
    #: duration; inf: none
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


@dataclass(frozen=True)
class TrainingCurve:
    """A reference's training curve as the comparison read it (or why it could not).

    ``columns``: ``timesteps, episodes, wall_s, mean_episode_reward`` (see
    :data:`workbench.references.protocol.TRAINING_CURVE_COLUMNS`); ``metadata``: the
    ``metadata.json`` beside the curve, where there is one.
    """

    source: str  # the curve's path as the report shows it
    columns: dict[str, np.ndarray] | None = None
    missing: bool = False  # the declared file does not exist
    error: str | None = None  # why it could not be read
    metadata: dict[str, Any] | None = None
    metadata_error: str | None = None


@dataclass
class ReferenceInfo:
    """A reference as the comparison knows it: what was asked for, what it resolved to, its roles."""

    name: str  # display name, unique within a comparison
    spec: str  # what the user passed
    target: str = ""  # module:Class it resolved to
    error: str | None = None  # why it could not be loaded
    is_optimum: bool = False  # declared: its peak is the optimum of the optimality gap
    rate_hz: float | None = None
    training_curve: TrainingCurve | None = None  # declared by the reference, read by the comparison
    label: str = ""  # declared: what the reference is, in a few words (the report's title page shows it)


@dataclass(frozen=True)
class GainSettings:
    """The controller's task bandwidths and damping ratio (a copy of its ``Gains``)."""

    omega1: float
    omega2: float
    zeta: float


@dataclass(frozen=True)
class RunSettings:
    """The plant, controller and limits the comparison ran with (captured, not rebuilt by the report)."""

    model_path: str  # the MJCF loaded, as the report shows it
    timestep_s: float = math.nan
    total_mass_kg: float = math.nan
    arm_mass_kg: float = math.nan
    platform_force_N: float = math.nan
    platform_torque_Nm: float = math.nan
    torque_limit: tuple[float, ...] = ()  # Kinova q4..q10 [N m]
    speed_limit: tuple[float, ...] = ()  # Kinova q4..q10 [rad/s]
    controller: str = "?"
    mode: str = ""
    gains: GainSettings | None = None
    cond_limit: float | None = None
    # the platform wrench (F_x, F_y, tau_z) that holds the home pose at rest against gravity,
    # the swing axis passive: what every reference's thrust includes before it moves [N, N, N m]
    rest_wrench: tuple[float, ...] = ()
    error: str | None = None  # what could not be captured


@dataclass
class RenderSummary:
    """How the frames came about: the backend that worked, or why none did."""

    requested: bool
    backend: str | None = None
    backend_description: str | None = None
    failures: dict[str, str] = field(default_factory=dict)
    unavailable: str | None = None
    wall_s: float = 0.0


@dataclass
class EpisodeOutcome:
    """One reference on one scenario: its metrics and where its trace lies."""

    reference: ReferenceInfo
    scenario: Scenario
    scenario_index: int
    stem: str
    metrics: EpisodeMetrics
    trace_path: Path | None = None
    frames: dict[str, np.ndarray] | None = None
    render_error: str | None = None
    _trace: Any = None

    @property
    def status(self) -> str:
        return self.metrics.status

    @property
    def has_trace(self) -> bool:
        return self.trace_path is not None and self.trace_path.exists()

    def trace(self) -> Trace | None:
        """The :class:`~workbench.sim.trace.Trace` (loaded on first use), or ``None``."""
        if self._trace is None and self.has_trace:
            from workbench.sim.trace import Trace

            self._trace = Trace.load(self.trace_path)  # type: ignore[arg-type]
        return self._trace


#: the statuses of an episode that gave no result of its own: the reference raised, its process died, it ran out of
#: time (or it never ran).  A comparison whose every episode ends so writes nothing (:attr:`CompareResult.written`).
NO_RESULT_STATUSES = ("failed", "crashed", "timeout", "not run")


@dataclass
class CompareResult:
    """Everything the report and the JSON/CSV are made of."""

    config: CompareConfig
    references: list[ReferenceInfo]
    episodes: list[EpisodeOutcome]
    analysis: dict[str, Any] | None
    render: RenderSummary
    provenance: dict[str, Any]
    settings: RunSettings
    wall_s: float
    report_s: float = 0.0
    #: each reference's robustness score from a sweep that applies to this comparison (``None``: no sweep)
    robustness: dict[str, float] | None = None
    #: that sweep's scores per rule and family and its target, for the references of this comparison's controller
    sweep: RobustnessScores | None = None
    #: whether the outputs were installed: not where every episode failed (:attr:`any_result`), the previous kept
    written: bool = True

    def metrics(self) -> list[EpisodeMetrics]:
        """The per-episode metrics, in reference-then-scenario order."""
        return [e.metrics for e in self.episodes]

    def records(self) -> list[dict[str, Any]]:
        """The metrics JSON: one object per episode."""
        return [m.to_dict() for m in self.metrics()]

    def by_reference(self) -> dict[str, list[EpisodeOutcome]]:
        out: dict[str, list[EpisodeOutcome]] = {r.name: [] for r in self.references}
        for e in self.episodes:
            out[e.reference.name].append(e)
        return out

    def filmstrip_episodes(self) -> list[EpisodeOutcome]:
        """The episodes the filmstrip shows: every reference on the first scenario."""
        return [e for e in self.episodes if e.scenario_index == 0]

    def optimum(self) -> ReferenceInfo | None:
        """The reference that declared itself the optimum (the first, if several did)."""
        return next((r for r in self.references if r.is_optimum), None)

    @property
    def ok(self) -> bool:
        return all(e.status == "ok" for e in self.episodes)

    @property
    def any_result(self) -> bool:
        """Whether some episode gave a result: ``ok``, or ran until the plant diverged or turned singular
        (not every one failed, crashed or timed out: :data:`NO_RESULT_STATUSES`)."""
        return any(e.status not in NO_RESULT_STATUSES for e in self.episodes)
