"""What a sweep runs: references x families x levels x seeds on one base scenario, and where.

Light (no numpy, no simulator, no Dask): the command line's parser reads the defaults here.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from workbench.errors import UsageError
from workbench.paths import REPORTS_DIR
from workbench.results.sweep import DEFAULT_SUCCESS_FRACTION
from workbench.scenario import CONTROLLERS, Scenario
from workbench.sweep.families import FAMILIES, Level, get_family
from workbench.timeouts import default_episode_timeout

#: the shipped references a sweep runs by default (those the registry cannot construct are skipped with a warning)
DEFAULT_REFERENCES = ("mpc", "sac", "energy", "trajopt", "trajopt-lqr", "sac-paper", "sac-dr")
#: the optimum whose nominal peaks set the shared target where the sweep does not run one (``is_optimum``)
DEFAULT_OPTIMUM = "trajopt"
#: seeds of the random families by default (a deterministic family runs the first one only)
DEFAULT_SEEDS = (0, 1, 2)
#: where ``workbench sweep`` writes by default; ``workbench compare --out reports`` finds ``sweep/sweep.json`` there
DEFAULT_OUT = REPORTS_DIR / "sweep"
#: the episode cache inside the output folder
CACHE_SUBDIR = "cache"
#: how long to wait for a scheduler given by address [s]
DEFAULT_CONNECT_TIMEOUT_S = 10.0


def default_workers() -> int:
    """Worker processes of the local cluster by default: the CPUs this process may use."""
    from workbench.analysis.provenance import usable_cpus

    return usable_cpus()


#: the largest fixed target amplitude [rad] (a swing past the horizontal is out of the model's range)
MAX_TARGET_RAD = 1.5
#: the most seeds a sweep takes (a count, or the length of a list)
MAX_SEEDS = 1000
_SEEDS_ALLOWED = (f"a count N from 1 to {MAX_SEEDS} (the seeds 0..N-1) or a comma-separated list of distinct "
                  "non-negative integers, e.g. 3 or 0,4,7")
_DIGITS = re.compile(r"[0-9]+")


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds``: ``N`` (the seeds 0 .. N-1) or a comma-separated list (``0,4,7``); one-line error otherwise.

    Every refusal names the value and what is allowed: an empty value, an empty item (``3,``), a
    count outside 1..1000, something not a non-negative integer, a seed given twice.
    """
    where = f"--seeds {text!r}"
    body = text.strip()
    if not body:
        raise UsageError(f"{where}: empty; expected {_SEEDS_ALLOWED}")
    if "," not in body:
        if not _DIGITS.fullmatch(body):
            raise UsageError(f"{where} is not a count of seeds; expected {_SEEDS_ALLOWED}")
        n = int(body)
        if not 1 <= n <= MAX_SEEDS:
            raise UsageError(f"{where}: a count of seeds must be 1 to {MAX_SEEDS} (or give a list of seeds, "
                             "e.g. 0,4,7)")
        return tuple(range(n))
    items = [t.strip() for t in body.split(",")]
    for item in items:
        if not item:
            raise UsageError(f"{where}: an empty item in the list; expected {_SEEDS_ALLOWED}")
        if not _DIGITS.fullmatch(item):
            raise UsageError(f"{where}: seed {item!r} is not a non-negative integer; expected {_SEEDS_ALLOWED}")
    seeds = tuple(int(t) for t in items)
    if len(seeds) > MAX_SEEDS:
        raise UsageError(f"{where}: {len(seeds)} seeds; at most {MAX_SEEDS}")
    if len(set(seeds)) != len(seeds):
        twice = next(t for i, t in enumerate(items) if int(t) in seeds[:i])
        raise UsageError(f"{where}: seed {twice} is given twice (each seed runs once)")
    return seeds


@dataclass(frozen=True)
class SweepConfig:
    """What to sweep and how.

    ``references``: what to run (``None``: :data:`DEFAULT_REFERENCES`, those that cannot be
    constructed skipped with a warning; named ones must run); ``families``: their names in
    order (default all); ``levels``: per family, levels replacing its defaults; ``base``: every
    setting but the perturbation (its ``q2_0`` the initial angle of every family but
    ``initial_state``); ``scheduler``: a Dask scheduler's address (``None``: a local cluster
    of ``workers`` processes); ``controllers``: the whole-body controller variants, a dimension
    like the references (each reference runs under each; ``docs/observer.md``).
    """

    references: tuple[str, ...] | None = None
    controllers: tuple[str, ...] = ("nominal",)
    families: tuple[str, ...] = tuple(FAMILIES)
    levels: Mapping[str, tuple[Level, ...]] = field(default_factory=dict)
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    base: Scenario = field(default_factory=Scenario)
    success_fraction: float = DEFAULT_SUCCESS_FRACTION
    #: a fixed target amplitude [rad] instead of ``success_fraction`` x the optimum's nominal peak
    target_rad: float | None = None
    scheduler: str | None = None
    workers: int = field(default_factory=default_workers)
    cache: bool = True
    cache_dir: Path | None = None  # default: <out>/cache
    progress: bool = True
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S
    #: wall-clock limit of one episode [s]; ``None``: the comparison's rule (:meth:`episode_limit_s`); inf: none
    episode_timeout_s: float | None = None

    def __post_init__(self) -> None:
        if not self.families:
            raise UsageError("--family: no family to sweep")
        seen = set()
        for name in self.families:
            get_family(name)
            if name in seen:
                raise UsageError(f"--family {name!r} is given twice (each family runs once)")
            seen.add(name)
        for name in self.levels:
            get_family(name, "--levels")
            if name not in self.families:
                raise UsageError(f"--levels {name}: that family is not swept (--family {' '.join(self.families)})")
        if not 0.0 < self.success_fraction <= 1.0:
            raise UsageError(f"--success-fraction {self.success_fraction!r}: allowed range is (0, 1]")
        if self.target_rad is not None and not 0.0 < self.target_rad <= MAX_TARGET_RAD:
            raise UsageError(f"--target-rad {self.target_rad!r}: allowed range is (0, {MAX_TARGET_RAD:g}] rad")
        if not 1 <= self.workers <= 256:
            raise UsageError(f"--workers {self.workers!r}: allowed range is 1 to 256 processes")
        if not self.seeds:
            raise UsageError("--seeds: no seed")
        if self.references is not None and not self.references:
            raise UsageError("--reference: no reference to sweep")
        if not self.controllers:
            raise UsageError("--controller: no controller to sweep")
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise UsageError(f"--controller {c!r}: allowed values are {', '.join(CONTROLLERS)}")
        if len(set(self.controllers)) != len(self.controllers):
            raise UsageError("--controller: a controller is given twice (each runs once)")
        if self.episode_timeout_s is not None and not self.episode_timeout_s > 0:
            raise UsageError(f"--episode-timeout {self.episode_timeout_s!r}: expected a positive number of seconds")

    def episode_limit_s(self, scenario: Scenario) -> float:
        """The wall-clock limit of an episode of ``scenario`` [s] (``inf``: none): ``--episode-timeout``, else the
        rule of ``workbench compare`` (``CompareConfig.episode_limit_s``: 120 s + 10 x the duration)."""
        if self.episode_timeout_s is not None:
            return float(self.episode_timeout_s)
        return default_episode_timeout(scenario.duration_s)

    def levels_of(self, name: str) -> tuple[Level, ...]:
        """The levels family ``name`` runs: the override, else its defaults."""
        return tuple(self.levels.get(name, FAMILIES[name].levels))
