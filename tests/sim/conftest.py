from __future__ import annotations

import pytest

from workbench.references import Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode
from workbench.sim.trace import Trace


# ------------------------------------------------------------------------------ compact traces
@pytest.fixture(scope="module")
def sine_trace() -> Trace:
    """A full 15 s episode of a moving reference (every column varies)."""
    return Episode(Scenario(q2_0=0.1, duration_s=15.0)).run(Sine(), "sine")
