"""The ``trajopt`` reference: the cached optimal trajectory replayed with feedforward."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from baselines.trajopt.ocp import OCPSettings, Solution, TrajOptCacheMissing, cache_path
from workbench.scenario import Scenario


class TrajOpt:
    """Replay of a cached optimal trajectory as a time-indexed reference with feedforward.

    ``reset(scenario)`` loads the cached solution for that scenario (plant, scenario and limits
    hashed; see :func:`cache_path`) or raises :class:`TrajOptCacheMissing` telling the user to
    run ``workbench optimize``.  ``__call__`` returns ``{"q", "qd", "qdd"}`` of ``(q5, q7)``.
    """

    #: the optimum of a comparison: every reference's optimality gap is its peak over this one's
    is_optimum = True

    def __init__(self, cache_dir: str | os.PathLike | None = None) -> None:
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.settings = OCPSettings()
        self.solution: Solution | None = None

    def reset(self, scenario: Scenario) -> None:
        if scenario.mode != "passive":
            raise TrajOptCacheMissing(f"trajopt plans for mode passive only; this scenario has mode "
                                      f"{scenario.mode!r}")
        path = cache_path(scenario, self.settings, self.cache_dir)
        if not path.is_file():
            cmd = (f"workbench optimize --q2-0 {scenario.q2_0:g} --duration {scenario.duration_s:g} "
                   f"--limits {scenario.limits}")
            if (scenario.ref_min, scenario.ref_max, scenario.rate_limit,
                    scenario.platform_force_N, scenario.platform_torque_Nm) != (-1.0, 1.0, 1.2, 20.0, 2.0):
                cmd += " --config FILE.toml"
            raise TrajOptCacheMissing(f"no cached trajopt solution for this plant and scenario ({path.name} "
                                      f"not in {path.parent}); run `{cmd}` to compute it")
        self.solution = Solution.load(path)

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> dict[str, np.ndarray]:
        if self.solution is None:
            raise RuntimeError("TrajOpt.reset(scenario) must be called before the first sample")
        qq, qd, qdd = self.solution.sample(t)
        return {"q": qq, "qd": qd, "qdd": qdd}
