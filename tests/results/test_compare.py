"""The comparison's typed results (:mod:`workbench.results.compare`): round trip, flattening, failed episodes."""

from __future__ import annotations

import math

import pytest

from tests.support.comparison_outputs import COMPARED_SCHEMA, CORE_SCHEMA, CSV_COLUMNS, schema


def test_typed_metrics_round_trip_and_flatten() -> None:
    from workbench.analysis.metrics import EpisodeMetrics, episode_metrics
    from workbench.paper import PAPER_AMPLITUDE
    from workbench.references import Sine
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    sc = Scenario(q2_0=0.1, duration_s=0.3)
    episode = Episode(sc)
    m = episode_metrics(episode.run(Sine(), "sine"), sc, "sine", episode.plant.dt)
    assert schema(m.to_dict()) == CORE_SCHEMA  # what `workbench simulate` writes: no comparison keys
    assert m.task1.y_e_max_mm == m.to_dict()["task1"]["y_e_max_mm"] == m.flat()["task1.y_e_max_mm"]
    c = m.with_comparison(time_to_reach=EpisodeMetrics.failed("x", sc, "ok", "", PAPER_AMPLITUDE).time_to_reach,
                          reference_spec="sine")
    assert schema(c.to_dict()) == COMPARED_SCHEMA and list(c.flat()) == CSV_COLUMNS
    assert EpisodeMetrics.from_dict(c.to_dict()) == c
    with pytest.raises(ValueError, match="unknown keys"):
        EpisodeMetrics.from_dict(c.to_dict() | {"peak_q2": 1.0})


def test_a_failed_episode_has_every_key_and_no_number() -> None:
    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.scenario import Scenario

    m = EpisodeMetrics.failed("boom", Scenario(q2_0=0.1), "crashed", "killed by signal SIGSEGV", 0.32)
    assert schema(m.to_dict()) == COMPARED_SCHEMA
    numbers = [v for k, v in m.flat().items() if isinstance(v, float) and not k.startswith("scenario.")
               and k not in ("wall_s", "time_to_reach.amplitude_rad")]
    assert len(numbers) == 23 and all(math.isnan(v) for v in numbers)
    assert (m.status, m.reason, m.time_to_reach.amplitude_rad) == ("crashed", "killed by signal SIGSEGV", 0.32)
