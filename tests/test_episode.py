"""Closed-loop episodes: task-1 holding, decoupling, swing period, determinism, metrics keys."""

import math
import re

import numpy as np
import pytest

from workbench.analysis.linearise import linearise, measured_period, simulated_period
from workbench.analysis.metrics import episode_metrics
from workbench.analysis.validation import decoupling
from workbench.plant.model import Q2
from workbench.references import Hold, Sine
from workbench.scenario import Scenario
from workbench.sim.closed_loop import DIVERGENCE_SPEED
from workbench.sim.runner import Episode
from workbench.sim.trace import COLUMNS, RECORD, RECORD_WIDTH, Trace, TraceError

METRIC_KEYS = {"reference", "scenario", "status", "reason", "peak_q2_rad", "q2_at_end_rad", "energy_gain_J",
               "task1", "thrust", "limits", "wall_s", "real_time_factor"}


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


def test_decoupling_sweep() -> None:
    """controller.md: task-1 error at numerical level with the projection, far larger without."""
    r = decoupling()
    assert r["with_projection_y_e_max_mm"] <= 0.5
    assert r["with_projection_orientation_max_mrad"] <= 2.0
    assert r["ratio"] >= 50


def test_period_matches_linearisation(episode: Episode) -> None:
    lin = linearise(episode)
    assert lin.residual < 1e-9  # (q_eq, 0) is an equilibrium of the closed loop
    assert np.all(lin.sys.poles().real <= 1e-6)  # stable (the swing mode is undamped)
    t_lin = lin.swing_mode()["period_s"]
    t_sim = simulated_period()
    assert t_sim == pytest.approx(t_lin, rel=0.01)
    # a compound pendulum of the system's mass and pivot distance swings near 2 pi sqrt(l/g)
    l_com = np.linalg.norm(episode.plant.com(episode.q_eq) - episode.plant.pivot())
    assert t_lin > 2 * math.pi * math.sqrt(l_com / 9.81)


def test_measured_period_of_a_sine() -> None:
    t = np.linspace(0, 10, 10001)
    assert measured_period(t, np.sin(2 * math.pi * t / 2.5 + 0.3)) == pytest.approx(2.5, rel=1e-6)


def test_non_finite_reference_is_refused(episode: Episode) -> None:
    class Wild:
        def reset(self, scenario):
            pass

        def __call__(self, t, q, qdot):
            return (float("nan"), 0.0)

    sc = Scenario(duration_s=0.1)
    with pytest.raises(ValueError, match="non-finite"):
        Episode(sc, episode.plant, episode.controller).run(Wild(), "wild")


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


def _short_trace(episode: Episode) -> Trace:
    return Episode(Scenario(q2_0=0.1, duration_s=0.05), episode.plant, episode.controller).run(Sine(), "sine")


def test_trace_columns_are_defined_once(episode: Episode) -> None:
    """The record's layout and every trace array's width derive from the one column table."""
    tr = _short_trace(episode)
    assert list(tr.arrays) == list(COLUMNS)
    for name, width in COLUMNS.items():
        assert getattr(tr, name).shape == ((len(tr.t),) if width is None else (len(tr.t), width)), name
    recorded = sorted(i for v in RECORD.values() for i in (range(v.start, v.stop) if isinstance(v, slice) else [v]))
    assert recorded == list(range(RECORD_WIDTH))  # the record's columns tile it without gaps or overlaps
    empty = Trace.empty("failed", "it broke")
    assert empty.status == "failed" and empty.reason == "it broke"
    assert all(v.shape[0] == 0 for v in empty.arrays.values())
    assert {k: v.shape[1:] for k, v in empty.arrays.items()} == {k: v.shape[1:] for k, v in tr.arrays.items()}


def test_trace_refuses_missing_and_ragged_arrays(episode: Episode, tmp_path) -> None:
    tr = _short_trace(episode)
    arrays = tr.arrays
    with pytest.raises(TraceError, match="'e1'"):
        Trace(**{**arrays, "e1": arrays["e1"][:-1]})  # one row short
    with pytest.raises(TraceError, match="'u_p'"):
        Trace(**{**arrays, "u_p": arrays["u_p"][:, :2]})  # a column short
    with pytest.raises(TraceError, match="'cond' is missing"):
        Trace(**{k: v for k, v in arrays.items() if k != "cond"})
    path = tmp_path / "tr.npz"
    tr.save(path)
    back = Trace.load(path)
    assert (back.status, back.reason) == (tr.status, tr.reason)
    assert all(np.array_equal(back.arrays[k], v) for k, v in arrays.items())
    np.savez(path, **{k: v for k, v in arrays.items() if k != "euler"}, status="ok", reason="", wall_s=0.0)
    with pytest.raises(TraceError, match="'euler' is missing"):
        Trace.load(path)
    np.savez(path, **{**arrays, "q": arrays["q"][1:]}, status="ok", reason="", wall_s=0.0)
    with pytest.raises(TraceError, match="'q'"):
        Trace.load(path)
