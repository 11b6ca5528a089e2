"""A short episode's trace."""

from workbench.references import Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode
from workbench.sim.trace import Trace


def short_trace(episode: Episode) -> Trace:
    return Episode(Scenario(q2_0=0.1, duration_s=0.05), episode.plant, episode.controller).run(Sine(), "sine")
