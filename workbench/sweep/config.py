"""What a sweep runs: references x families x levels x seeds on one base scenario, and where.

Light (no numpy, no simulator, no Dask): the command line's parser reads the defaults here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from workbench.errors import UsageError
from workbench.paths import REPORTS_DIR
from workbench.scenario import Scenario
from workbench.sweep.families import FAMILIES, Level, get_family
from workbench.sweep.results import DEFAULT_SUCCESS_FRACTION

#: the shipped references a sweep runs by default (those the registry cannot construct are skipped with a warning)
DEFAULT_REFERENCES = ("sac", "energy", "trajopt", "trajopt-lqr", "sac-paper", "sac-dr")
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


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds``: ``N`` (the seeds 0 .. N-1) or a comma-separated list (``0,4,7``); one-line error otherwise."""
    text = text.strip()
    try:
        if "," in text:
            seeds = tuple(int(t) for t in text.split(",") if t.strip())
        else:
            n = int(text)
            if not 1 <= n <= 1000:
                raise UsageError(f"--seeds {text!r}: a count of seeds must be 1 to 1000 (or give a list: 0,4,7)")
            seeds = tuple(range(n))
    except ValueError:
        raise UsageError(f"--seeds {text!r}: expected a count N (seeds 0..N-1) or a comma-separated list of "
                         "non-negative integers, e.g. 3 or 0,4,7") from None
    if not seeds or any(s < 0 for s in seeds):
        raise UsageError(f"--seeds {text!r}: seeds are non-negative integers, e.g. 3 or 0,4,7")
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"--seeds {text!r}: a seed is given twice")
    return seeds


@dataclass(frozen=True)
class SweepConfig:
    """What to sweep and how.

    ``references``: what to run (``None``: :data:`DEFAULT_REFERENCES`, those that cannot be
    constructed skipped with a warning; named ones must run); ``families``: their names in
    order (default all); ``levels``: per family, levels replacing its defaults; ``base``: every
    setting but the perturbation (its ``q2_0`` the initial angle of every family but
    ``initial_state``); ``scheduler``: a Dask scheduler's address (``None``: a local cluster
    of ``workers`` processes).
    """

    references: tuple[str, ...] | None = None
    families: tuple[str, ...] = tuple(FAMILIES)
    levels: Mapping[str, tuple[Level, ...]] = field(default_factory=dict)
    seeds: tuple[int, ...] = DEFAULT_SEEDS
    base: Scenario = field(default_factory=Scenario)
    success_fraction: float = DEFAULT_SUCCESS_FRACTION
    scheduler: str | None = None
    workers: int = field(default_factory=default_workers)
    cache: bool = True
    cache_dir: Path | None = None  # default: <out>/cache
    progress: bool = True
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S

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
        if not 1 <= self.workers <= 256:
            raise UsageError(f"--workers {self.workers!r}: allowed range is 1 to 256 processes")
        if not self.seeds:
            raise UsageError("--seeds: no seed")
        if self.references is not None and not self.references:
            raise UsageError("--reference: no reference to sweep")

    def levels_of(self, name: str) -> tuple[Level, ...]:
        """The levels family ``name`` runs: the override, else its defaults."""
        return tuple(self.levels.get(name, FAMILIES[name].levels))
