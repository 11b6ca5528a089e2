"""The scenarios the shipped trajopt solutions are for."""

from workbench.scenario import Scenario

DEFAULT_SCENARIOS = [Scenario(q2_0=q2, limits=lim) for q2 in (0.1, 0.0, -0.05) for lim in ("paper", "hardware")]


IDS = [f"q2_{s.q2_0:+.2f}-{s.limits}" for s in DEFAULT_SCENARIOS]
