"""The ``trajopt`` reference: the cached optimal trajectory replayed with feedforward."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from baselines.trajopt.cli import optimize_command
from baselines.trajopt.ocp import (
    OCPSettings,
    Solution,
    TrajOptCacheCorrupt,
    TrajOptCacheMissing,
    cache_path,
    check_rate_margin,
    problem_key,
)
from workbench.scenario import Scenario


class TrajOpt:
    """Replay of a cached optimal trajectory as a time-indexed reference with feedforward.

    ``reset(scenario)`` loads the cached solution for that scenario (plant, scenario and limits
    hashed; see :func:`cache_path`) or raises :class:`TrajOptCacheMissing` telling the user to
    run ``workbench optimize``.  ``__call__`` returns ``{"q", "qd", "qdd"}`` of ``(q5, q7)``.
    """

    #: the optimum of a comparison: every reference's optimality gap is its peak over this one's
    is_optimum = True

    #: the share of the rate limit the plan was solved within, unless ``rate_margin`` is given
    default_rate_margin = OCPSettings.rate_margin

    def __init__(self, cache_dir: str | os.PathLike | None = None, rate_margin: float | None = None) -> None:
        rate_margin = self.default_rate_margin if rate_margin is None else rate_margin
        check_rate_margin(rate_margin)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.rate_margin = float(rate_margin)  # the plan's share of the rate limit (a plan with room: < 1)
        self.settings = OCPSettings()  # replaced by the scenario's in reset
        self.solution: Solution | None = None

    def reset(self, scenario: Scenario) -> None:
        if scenario.mode != "passive":
            raise TrajOptCacheMissing(f"trajopt plans for mode passive only; this scenario has mode "
                                      f"{scenario.mode!r}")
        self.settings = OCPSettings.for_scenario(scenario, self.rate_margin)
        path = cache_path(scenario, self.settings, self.cache_dir)
        cmd, toml = optimize_command(scenario, self.cache_dir, self.rate_margin)
        if not path.is_file():
            extra = f" (FILE.toml: {', '.join(toml)}; these have no flag)" if toml else ""
            raise TrajOptCacheMissing(f"no cached trajopt solution for this plant and scenario ({path.name} "
                                      f"not in {path.parent}); run `{cmd}` to compute it{extra}")
        redo = f"; recompute it with `{cmd} --force`" + (f" (FILE.toml: {', '.join(toml)})" if toml else "")
        try:
            solution = Solution.load(path)
        except TrajOptCacheCorrupt as exc:
            raise TrajOptCacheCorrupt(f"{exc}{redo}") from None
        # the file name carries the key; the content must be that problem's solution, over this horizon
        expected = problem_key(scenario, self.settings)
        if solution.meta["key"] != expected:
            raise TrajOptCacheCorrupt(f"trajopt solution {str(path)!r}: holds the problem with key "
                                      f"{solution.meta['key']!r}, not this one ({expected!r}){redo}")
        if abs(float(solution.t[-1]) - scenario.duration_s) > 1e-9 * max(1.0, scenario.duration_s):
            raise TrajOptCacheCorrupt(f"trajopt solution {str(path)!r}: ends at t = {solution.t[-1]:g} s, "
                                      f"the scenario lasts {scenario.duration_s:g} s{redo}")
        self.solution = solution

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> dict[str, np.ndarray]:
        if self.solution is None:
            raise RuntimeError("TrajOpt.reset(scenario) must be called before the first sample")
        qq, qd, qdd = self.solution.sample(t)
        return {"q": qq, "qd": qd, "qdd": qdd}
