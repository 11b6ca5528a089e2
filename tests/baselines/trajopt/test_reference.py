"""The trajopt reference (:mod:`baselines.trajopt.reference`): the replay of a shipped solution swings up and
reaches the predicted peak; a missing cache is a clear error."""

from pathlib import Path

import numpy as np
import pytest

from baselines.trajopt.ocp import (
    Solution,
    TrajOptCacheMissing,
    cache_path,
)
from baselines.trajopt.reference import TrajOpt
from tests.support.trajopt_scenarios import DEFAULT_SCENARIOS, IDS
from workbench.analysis.metrics import episode_metrics
from workbench.cli import main
from workbench.references import make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


def test_shipped_solutions_swing_up() -> None:
    """The planned peaks: the paper profile reaches the 1 rad target from 0.1 rad; hardware is capped lower."""
    peaks = {(s.q2_0, s.limits): Solution.load(cache_path(s)).predicted_peak for s in DEFAULT_SCENARIOS}
    assert peaks[(0.1, "paper")] >= 1.0
    for q2 in (0.1, 0.0, -0.05):
        assert peaks[(q2, "hardware")] <= peaks[(q2, "paper")] + 1e-6


def test_replay_feedforward_is_consistent() -> None:
    sol = Solution.load(cache_path(Scenario()))
    h = 1e-6
    for t in (0.013, 0.52, 3.333, 7.21, 14.93):  # not at nodes (the NLP's continuity holds to ~1e-11)
        a, b, c = sol.sample(t - h), sol.sample(t), sol.sample(t + h)
        assert np.allclose((c[0] - a[0]) / (2 * h), b[1], atol=1e-6)
        if int((t - h) / sol.meta["interval_s"]) == int((t + h) / sol.meta["interval_s"]):
            assert np.allclose((c[1] - a[1]) / (2 * h), b[2], atol=1e-5)
    # continuous positions and velocities across interval boundaries
    for k in (1, 100, 299):
        tk = sol.t[k]
        lo, hi = sol.sample(tk - 1e-9), sol.sample(tk)
        assert np.allclose(lo[0], hi[0], atol=1e-8) and np.allclose(lo[1], hi[1], atol=1e-7)


@pytest.mark.parametrize("sc", DEFAULT_SCENARIOS, ids=IDS)
def test_closed_loop_replay_reaches_the_predicted_peak(sc: Scenario) -> None:
    """Full 15 s closed loop of every shipped solution: within 5 % of the optimiser's peak, torque
    within Kinova's limits, task 1 undisturbed; under ``hardware`` also every joint speed."""
    ref = make("trajopt")
    trace = Episode(sc).run(ref, "trajopt")
    m = episode_metrics(trace, sc, "trajopt")
    predicted = ref.solution.predicted_peak
    assert m.status == "ok"
    assert abs(m.peak_q2_rad - predicted) <= 0.05 * predicted
    assert m.limits.torque_peak_ratio <= 1.0
    assert m.task1.y_e_max_mm <= 0.5 and m.task1.orientation_max_mrad <= 2.0
    if sc.limits == "hardware":
        assert m.limits.speed_peak_ratio <= 1.0


def test_missing_cache_is_a_clear_error(tmp_path: Path, monkeypatch, capsys) -> None:
    ref = TrajOpt(cache_dir=tmp_path)
    with pytest.raises(TrajOptCacheMissing, match="workbench optimize --q2-0 0.3"):
        ref.reset(Scenario(q2_0=0.3))
    with pytest.raises(TrajOptCacheMissing, match="passive"):
        ref.reset(Scenario(mode="paper"))
    monkeypatch.setenv("WORKBENCH_TRAJOPT_DIR", str(tmp_path))
    assert main(["simulate", "--reference", "trajopt", "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "workbench optimize" in err and "Traceback" not in err
