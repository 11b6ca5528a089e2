"""Closed-loop episodes (:mod:`workbench.sim.runner`): task-1 holding, failing references, divergence, warnings,
seeds and metrics."""

import math
import re

import numpy as np
import pytest

from tests.support.traces import short_trace
from workbench.analysis.metrics import episode_metrics
from workbench.plant.model import Q2
from workbench.references import Hold, Sine
from workbench.scenario import Scenario
from workbench.sim.closed_loop import DIVERGENCE_SPEED
from workbench.sim.runner import Episode

METRIC_KEYS = {"reference", "scenario", "status", "reason", "peak_q2_rad", "q2_at_end_rad", "energy_gain_J",
               "task1", "thrust", "limits", "wall_s", "real_time_factor", "controller", "reference_stats"}


def test_hold_keeps_task1(episode: Episode) -> None:
    sc = Scenario(q2_0=0.1, duration_s=15.0)
    tr = Episode(sc, episode.plant, episode.controller).run(Hold(), "hold")
    m = episode_metrics(tr, sc, "hold")
    assert m.status == "ok"
    assert set(m.to_dict()) == METRIC_KEYS
    assert m.task1.y_e_max_mm <= 0.5
    assert m.task1.orientation_max_mrad <= 2.0
    assert m.task1.yaw_max_mrad <= 2.0
    # passive pendulum, no damping: the swing neither grows nor dies (energy conserved to 1e-3)
    assert abs(m.energy_gain_J) < 1e-3 * episode.energy.of_swing(episode.controller.task1, 0.1)
    assert m.peak_q2_rad == pytest.approx(0.1, abs=2e-3)


def test_sine_keeps_task1_and_is_deterministic(episode: Episode) -> None:
    sc = Scenario(q2_0=0.1, duration_s=4.0)
    ep = Episode(sc, episode.plant, episode.controller)
    a = ep.run(Sine(), "sine")
    b = ep.run(Sine(), "sine")
    assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)
    m = episode_metrics(a, sc, "sine")
    assert m.task1.y_e_max_mm <= 0.5 and m.task1.orientation_max_mrad <= 2.0
    # the reference respects the scenario's bounds and rate limit
    assert np.all(np.abs(a.ref) <= 1.0)
    assert np.abs(np.diff(a.ref, axis=0)).max() <= 1.2 * 1e-3 + 1e-12


def test_non_finite_reference_fails_its_episode_at_once(episode: Episode) -> None:
    class Wild:
        def reset(self, scenario):
            pass

        def __call__(self, t, q, qdot):
            return (float("nan"), 0.0)

    sc = Scenario(duration_s=0.1)
    tr = Episode(sc, episode.plant, episode.controller).run(Wild(), "wild")
    assert tr.status == "failed" and "non-finite" in tr.reason and "t = 0.000 s" in tr.reason
    assert len(tr.t) == 0  # no step was taken on a NaN command


def test_divergence_is_reported(episode: Episode) -> None:
    """An impulsive push mid-episode (a huge external force on the platform from t = 0.1 s, applied by
    the test: a reference itself never touches MjData) drives |qdot| past the divergence speed."""
    plant = episode.plant
    d, platform = plant.data, plant.model.body("platform").id
    t_push = 0.1

    class Push:
        def reset(self, scenario):
            pass

        def __call__(self, t, q, qdot):
            if t >= t_push:
                d.xfrc_applied[platform, 0] = 1e6  # [N] along world x
            return (0.0, 0.0)

    sc = Scenario(q2_0=0.1, duration_s=1.0)
    try:
        tr = Episode(sc, plant, episode.controller).run(Push(), "push")
    finally:
        d.xfrc_applied[:] = 0.0
    assert tr.status == "diverged"
    match = re.fullmatch(rf"\|qdot\| exceeded {DIVERGENCE_SPEED} rad/s at t = (\d+\.\d+) s", tr.reason)
    assert match, tr.reason
    t_div = float(match.group(1))
    assert t_push < t_div < t_push + 0.05
    # truncated at the diverged state: every recorded state is finite and below the divergence speed
    n = round(t_div / plant.dt)
    assert len(tr.t) == n < round(sc.duration_s / plant.dt)
    assert all(len(v) == n for v in tr.arrays.values())
    assert np.all(np.isfinite(tr.q)) and np.abs(tr.qdot).max() <= DIVERGENCE_SPEED


def test_initial_state_satisfies_task1(episode: Episode) -> None:
    for q2 in (0.1, 0.0, -0.05, 0.6):
        q = episode.initial_state(q2)
        assert q[Q2] == q2
        d = episode.plant.set_state(q, np.zeros(10))
        assert np.abs(episode.controller.task1.error(d)).max() < 1e-12


# ------------------------------------------------------------------------------ a reference that raises
FAILING_REFERENCES = '''
class InReset:
    def reset(self, scenario):
        raise RuntimeError("reset broke")

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class InCall:
    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        if t >= 0.05:
            return self.helper(t)
        return 0.0, 0.0

    def helper(self, t):
        return {"q": (0.0, 0.0)}[t]  # KeyError, two frames down in this file
'''


@pytest.fixture
def failing(tmp_path):
    from workbench.references import make

    f = tmp_path / "failing.py"
    f.write_text(FAILING_REFERENCES)
    return {name: make(f"{f}:{name}") for name in ("InReset", "InCall")}


def test_a_reference_raising_in_reset_fails_the_episode(episode: Episode, failing) -> None:
    sc = Scenario(duration_s=0.2)
    tr = Episode(sc, episode.plant, episode.controller).run(failing["InReset"], "InReset")
    assert tr.status == "failed" and len(tr.t) == 0
    assert tr.reason == "reference InReset raised in reset(): RuntimeError: reset broke (failing.py:4)"


def test_a_reference_raising_in_call_fails_the_episode_where_it_raised(episode: Episode, failing) -> None:
    sc = Scenario(duration_s=0.2)
    tr = Episode(sc, episode.plant, episode.controller).run(failing["InCall"], "InCall")
    assert tr.status == "failed"
    # the steps before the failing call are kept: t = 0 .. 0.049 s
    assert len(tr.t) == 50 and np.all(np.isfinite(tr.q))
    assert tr.reason == "reference InCall raised in __call__: KeyError: 0.05 (failing.py:20) at t = 0.050 s"
    m = episode_metrics(tr, sc, "InCall")
    assert m.status == "failed" and m.peak_q2_rad == pytest.approx(0.1)


def test_a_usage_error_of_a_reference_still_passes_through(episode: Episode) -> None:
    from workbench.errors import ReferenceProtocolError

    class Missing:
        def reset(self, scenario):
            raise ReferenceProtocolError("no cached solution: run workbench optimize")

        def __call__(self, t, q, qdot):
            return 0.0, 0.0

    with pytest.raises(ReferenceProtocolError, match="optimize"):
        Episode(Scenario(duration_s=0.1), episode.plant, episode.controller).run(Missing(), "missing")


# ------------------------------------------------------------------------------ MuJoCo's warnings
def test_a_mujoco_warning_ends_the_episode(episode: Episode, tmp_path, monkeypatch) -> None:
    """A NaN force on the platform from t = 0.1 s: MuJoCo warns (bad qacc) and resets its state to a finite one,
    which the divergence check alone would take for a quiet swing; the warning counter ends the episode."""
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT in the working folder
    plant = episode.plant
    d, platform = plant.data, plant.model.body("platform").id
    t_bad = 0.1

    class Poison:
        def reset(self, scenario):
            pass

        def __call__(self, t, q, qdot):
            if t >= t_bad:
                d.xfrc_applied[platform, 0] = np.nan
            return (0.0, 0.0)

    sc = Scenario(q2_0=0.1, duration_s=0.5)
    try:
        tr = Episode(sc, plant, episode.controller).run(Poison(), "poison")
    finally:
        d.xfrc_applied[:] = 0.0
    assert tr.status == "diverged"
    assert "mjWARN_BADQACC" in tr.reason and tr.reason.endswith("at t = 0.101 s"), tr.reason
    # the trace ends before the state MuJoCo reset: every kept state is the swing's
    assert len(tr.t) == 101 and np.all(np.abs(tr.q[:, Q2]) > 0.09)
    # and a new episode starts clean
    assert Episode(Scenario(duration_s=0.05), plant, episode.controller).run(Hold(), "hold").status == "ok"


# ------------------------------------------------------------------------------ the seed, the scenario, saturation
def test_the_seed_reaches_the_reference_and_the_metrics(episode: Episode) -> None:
    """The nominal plant is deterministic: the seed drives what is random, here a reference's noise."""

    class Noisy:
        def reset(self, scenario):
            self.rng = np.random.default_rng(scenario.seed)

        def __call__(self, t, q, qdot):
            return tuple(0.2 * self.rng.standard_normal(2))

    def run(seed: int):
        sc = Scenario(duration_s=0.3, seed=seed)
        tr = Episode(sc, episode.plant, episode.controller).run(Noisy(), "noisy")
        return tr, episode_metrics(tr, sc, "noisy")

    (a, ma), (b, _), (c, _) = run(7), run(7), run(8)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.ref_raw, b.ref_raw)  # same seed: the same episode
    assert not np.array_equal(a.ref_raw, c.ref_raw)  # another seed: another one
    assert ma.scenario["seed"] == 7


def test_the_metrics_record_the_whole_scenario() -> None:
    sc = Scenario(q2_0=0.05, duration_s=2.0, mode="paper", ref_min=-0.8, ref_max=0.9, rate_limit=math.inf,
                  limits="hardware", seed=3, platform_force_N=15.0, platform_torque_Nm=1.5)
    summary = sc.summary()
    assert list(summary)[:4] == ["q2_0", "duration_s", "mode", "limits"]  # the four it always had, first
    assert summary == sc.to_dict() and Scenario.from_dict(summary) == sc


def test_wrench_saturation_is_counted(episode: Episode) -> None:
    """A platform limited to 0.5 N / 0.05 N m saturates the wrench on some steps; the arm torques stay inside."""
    sc = Scenario(q2_0=0.1, duration_s=1.0, platform_force_N=0.5, platform_torque_Nm=0.05)
    ep = Episode(sc)
    tr = ep.run(Sine(), "sine")
    lim = episode_metrics(tr, sc, "sine").limits
    limit = np.array([0.5, 0.5, 0.05])
    clipped = np.any(np.abs(tr.u_p) > limit * (1 + 1e-9), axis=1)
    assert 0 < clipped.mean() and lim.wrench_saturated_fraction == pytest.approx(clipped.mean())
    assert np.all(np.abs(tr.u_p_applied) <= limit * (1 + 1e-9))  # what the actuators delivered
    assert lim.saturated_fraction == 0.0 and lim.any_saturated_fraction == lim.wrench_saturated_fraction
    # the default platform limits are not reached by a gentle sine: nothing is clipped
    nominal = episode_metrics(short_trace(episode), Scenario(duration_s=0.05), "sine").limits
    assert nominal.wrench_saturated_fraction == 0.0 == nominal.any_saturated_fraction


def test_the_environment_is_seeded_by_the_scenario() -> None:
    """The first reset without a seed uses scenario.seed: two environments of one scenario draw the same episode."""
    from workbench.sim.env import SwingUpEnv

    def first_draws(seed: int) -> tuple[float, np.ndarray]:
        env = SwingUpEnv(Scenario(seed=seed, duration_s=0.5), q2_0_range=(-0.3, 0.3))
        _, info = env.reset()
        return info["q2_0"], env.np_random.random(3)

    a, b, c = first_draws(11), first_draws(11), first_draws(12)
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
    assert a[0] != c[0]
