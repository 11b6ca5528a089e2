"""The trajopt-lqr reference: its linearisation is the derivative of the OCP's interval map, its gains
solve the time-varying LQ problem (and agree with python-control where that applies), they contract
the error dynamics along the optimum, the command stays feasible, the nominal peak equals the
replay's, and it returns a perturbed swing to the plan where the replay does not."""

import control
import numpy as np
import pytest

from baselines.trajopt.lqr import (
    LQRWeights,
    TrajOptLQR,
    design,
    error_transition,
    frozen_gain,
    interval_map,
    linearise,
    planar_swing,
    tv_lqr,
)
from baselines.trajopt.ocp import NU, NX, OCPSettings, Solution, TrajOptCacheMissing, cache_path
from baselines.trajopt.reference import TrajOpt
from workbench.analysis.metrics import episode_metrics
from workbench.plant.model import NV
from workbench.references import make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

ANGLES = (0.1, 0.0, -0.05)


def _plan(sc: Scenario) -> tuple[Solution, OCPSettings]:
    return Solution.load(cache_path(sc)), OCPSettings.for_scenario(sc)


def _spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


# ---------------------------------------------------------------------- the design
def test_linearisation_is_the_derivative_of_the_interval_map() -> None:
    """A_k, B_k (CasADi's jacobians) against central differences of the interval map, at nodes along the
    optimum; and the map's first-order prediction of a perturbed interval."""
    sol, st = _plan(Scenario())
    swing = planar_swing()
    F = interval_map(swing, st)
    A, B = linearise(swing, st, sol)

    def f(x: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.array(F(x, a)).ravel()

    eps = 1e-6
    for k in (0, 57, 150, 241, 299):
        x, a = sol.X[k], sol.A[k]
        fd_A = np.column_stack([(f(x + eps * e, a) - f(x - eps * e, a)) / (2 * eps) for e in np.eye(NX)])
        fd_B = np.column_stack([(f(x, a + eps * e) - f(x, a - eps * e)) / (2 * eps) for e in np.eye(NU)])
        assert np.max(np.abs(A[k] - fd_A)) < 1e-7 * max(1.0, np.max(np.abs(A[k])))
        assert np.max(np.abs(B[k] - fd_B)) < 1e-7 * max(1.0, np.max(np.abs(B[k])))
        # the node is on the map, and a small deviation propagates as A dx + B da (to second order)
        assert np.allclose(f(x, a), sol.X[k + 1], atol=1e-6)
        dx, da = 1e-4 * np.array([1.0, -2.0, 0.5, 0.3, -1.0, 2.0]), 1e-3 * np.array([1.0, -1.0])
        lin = f(x, a) + A[k] @ dx + B[k] @ da
        assert np.max(np.abs(f(x + dx, a + da) - lin)) < 1e-6


def test_riccati_recursion_agrees_with_python_control() -> None:
    """Frozen at one node of the optimum, the time-varying recursion over a long horizon converges to
    control.dlqr's stationary gain and control.dare's cost matrix."""
    sol, st = _plan(Scenario())
    A, B = linearise(planar_swing(), st, sol)
    w = LQRWeights()
    Q, R = w.Q(), w.R()
    for k in (40, 200):
        K_dlqr, S_dare, _ = control.dlqr(A[k], B[k], Q, R)
        n = 3000
        K, S = tv_lqr(np.repeat(A[k][None], n, axis=0), np.repeat(B[k][None], n, axis=0), Q, R, Q)
        assert np.max(np.abs(K[0] - K_dlqr)) < 1e-8 * np.max(np.abs(K_dlqr))
        assert np.max(np.abs(S[0] - S_dare)) < 1e-8 * np.max(np.abs(S_dare))
        assert np.max(np.abs(frozen_gain(A[k], B[k], Q, R) - K_dlqr)) < 1e-8 * np.max(np.abs(K_dlqr))


def test_gains_minimise_the_time_varying_quadratic_cost(rng) -> None:
    """Along the optimum, the closed loop's LQ cost from x0 is x0' S_0 x0, and any other gain sequence costs more."""
    sol, st = _plan(Scenario())
    w = LQRWeights()
    d = design(sol, st, w)
    Q, R, Qf = w.Q(), w.R(), w.Qf()

    def cost(K: np.ndarray, x0: np.ndarray) -> float:
        x, J = x0.copy(), 0.0
        for k in range(len(K)):
            u = -K[k] @ x
            J += x @ Q @ x + u @ R @ u
            x = d.A[k] @ x + d.B[k] @ u
        return J + x @ Qf @ x

    for _ in range(3):
        x0 = rng.normal(size=NX) * np.array([0.02, 0.05, 0.1, 0.1, 0.3, 0.3])
        J = cost(d.K, x0)
        assert abs(J - x0 @ d.S[0] @ x0) < 1e-8 * J
        for _ in range(3):
            dK = rng.normal(size=d.K.shape) * 0.02 * np.abs(d.K).max()
            assert cost(d.K + dK, x0) > J


@pytest.mark.parametrize("q2_0", ANGLES)
def test_error_dynamics_contract_along_the_horizon(q2_0: float) -> None:
    """The linearised closed loop carries any deviation to a far smaller one over the horizon and over every
    ~2.5 s stretch (a swing period); without feedback the optimum amplifies deviations (it is a pumping motion)."""
    sol, st = _plan(Scenario(q2_0=q2_0))
    d = design(sol, st, LQRWeights())
    assert _spectral_radius(error_transition(d.A, d.B, d.K)) < 1e-2
    for start in range(0, len(d.A), 50):
        assert _spectral_radius(error_transition(d.A, d.B, d.K, start, start + 50)) < 0.6
    assert _spectral_radius(error_transition(d.A, d.B, np.zeros_like(d.K))) > 1.2


# ---------------------------------------------------------------------- the command
def test_open_loop_command_is_the_replay() -> None:
    """With the gains off, the command integrated the shaper's way is the plan's piecewise-quadratic replay."""
    sc = Scenario()
    lqr, replay = TrajOptLQR(gain_scale=0.0), TrajOpt()
    lqr.reset(sc)
    replay.reset(sc)
    q, qdot = np.zeros(NV), np.zeros(NV)
    worst = np.zeros(3)
    for k in range(int(round(sc.duration_s / 1e-3))):
        t = k * 1e-3
        a, b = lqr(t, q, qdot), replay(t, q, qdot)
        worst = np.maximum(worst, [np.max(np.abs(np.subtract(a[key], b[key]))) for key in ("q", "qd", "qdd")])
    assert worst[0] < 1e-9 and worst[1] < 1e-9 and worst[2] < 1e-9


@pytest.fixture(scope="module")
def replays() -> dict:
    return {}


def _metrics(episode: Episode, ref: object, name: str):
    trace = episode.run(ref, name)
    return episode_metrics(trace, episode.scenario, name), trace


def _replay(replays: dict, sc: Scenario):
    if sc not in replays:
        replays[sc] = _metrics(Episode(sc), make("trajopt"), "trajopt")
    return replays[sc]


@pytest.mark.parametrize("q2_0", ANGLES)
def test_nominal_peak_equals_the_replay(q2_0: float, replays: dict) -> None:
    """Nominal plant: the peak within 1 % of the open-loop replay's, task 1 within its goals, no more
    torque saturation than the replay, and every command passed the shaping unchanged."""
    sc = Scenario(q2_0=q2_0)
    m0, _ = _replay(replays, sc)
    m, trace = _metrics(Episode(sc), make("trajopt-lqr"), "trajopt-lqr")
    assert m.status == "ok" and m0.status == "ok"
    assert abs(m.peak_q2_rad / m0.peak_q2_rad - 1.0) <= 0.01
    assert m.task1.y_e_max_mm <= 0.5 and m.task1.orientation_max_mrad <= 2.0
    assert m.limits.torque_peak_ratio <= 1.0
    assert m.limits.saturated_fraction <= m0.limits.saturated_fraction
    assert np.max(np.abs(trace.ref - trace.ref_raw)) < 1e-9


class _Offset(Episode):
    """An episode started ``offset`` rad away from the scenario's (and the plan's) initial angle."""

    def __init__(self, scenario: Scenario, offset: float) -> None:
        super().__init__(scenario)
        self.offset = offset

    def initial_state(self, q2_0: float | None = None) -> np.ndarray:
        return super().initial_state(self.scenario.q2_0 + self.offset)


class _NominalPlan(TrajOptLQR):
    """Tracks the default scenario's optimum whatever shaping limits the episode has."""

    def plan_scenario(self, scenario: Scenario) -> Scenario:
        return Scenario(q2_0=scenario.q2_0)


class _NominalPlanReplay(TrajOpt):
    is_optimum = False

    def reset(self, scenario: Scenario) -> None:
        super().reset(Scenario(q2_0=scenario.q2_0))


def _tracking_rms(trace, sol: Solution, after_s: float = 10.0) -> float:
    """RMS of q2 - q2* over the last seconds of the episode (q2* the plan's swing)."""
    late = trace.t >= after_s
    q2_plan = np.interp(trace.t, sol.t, sol.X[:, 0])
    return float(np.sqrt(np.mean((trace.q[late, 1] - q2_plan[late]) ** 2)))


def test_returns_a_perturbed_swing_to_the_plan(replays: dict) -> None:
    """Started 0.05 rad beyond the plan's initial angle, the tracker brings the swing back onto the plan (the
    replay keeps the deviation); its peak is the nominal one."""
    sc = Scenario()
    sol, _ = _plan(sc)
    ep = _Offset(sc, 0.05)
    m0, t0 = _metrics(ep, make("trajopt"), "trajopt")
    m, t = _metrics(ep, make("trajopt-lqr"), "trajopt-lqr")
    assert m.status == "ok" and np.max(np.abs(t.ref - t.ref_raw)) < 1e-9
    e0, e = _tracking_rms(t0, sol), _tracking_rms(t, sol)
    assert e < 0.02 and e < e0 / 3
    nominal, _ = _replay(replays, sc)
    assert abs(m.peak_q2_rad / nominal.peak_q2_rad - 1.0) <= 0.01


def test_with_headroom_it_restores_a_deficit() -> None:
    """A swing started 0.05 rad short of the plan's initial angle needs more pumping than the plan, which rides
    the rate limit: given 8 % more rate and 20 % more acceleration by the shaping, the tracker restores the
    planned peak (within 1.5 % of the optimiser's prediction) where the replay stays short by more than 5 %."""
    sc = Scenario(rate_limit=1.3, accel_limit=12.0)
    sol, _ = _plan(Scenario())
    ep = _Offset(sc, -0.05)
    m0, _ = _metrics(ep, _NominalPlanReplay(), "trajopt")
    m, t = _metrics(ep, _NominalPlan(), "trajopt-lqr")
    assert m.status == "ok" and np.max(np.abs(t.ref - t.ref_raw)) < 1e-9
    assert m.limits.torque_peak_ratio <= 1.0
    assert abs(m.peak_q2_rad / sol.predicted_peak - 1.0) <= 0.015
    assert m0.peak_q2_rad < 0.95 * sol.predicted_peak


# ---------------------------------------------------------------------- the reference
def test_reference_declares_itself_and_refuses_bad_input(tmp_path) -> None:
    ref = make("trajopt-lqr")
    assert isinstance(ref, TrajOptLQR) and ref.name == "trajopt-lqr" and ref.is_optimum is False
    with pytest.raises(TrajOptCacheMissing, match="workbench optimize"):
        TrajOptLQR(cache_dir=tmp_path).reset(Scenario(q2_0=0.3))
    with pytest.raises(ValueError, match="gain_scale"):
        TrajOptLQR(gain_scale=-1.0)
    with pytest.raises(ValueError, match="q2_rad"):
        LQRWeights(q2_rad=0.0)
    with pytest.raises(RuntimeError, match="reset"):
        TrajOptLQR()(0.0, np.zeros(NV), np.zeros(NV))


@pytest.mark.parametrize("q2_0", ANGLES)
def test_the_plan_with_room_keeps_its_rate_margin(q2_0: float) -> None:
    """The shipped plans of trajopt-lqr-margin stay within 90 % of the rate limit at every node, so the tracker's
    feedback has a tenth of the rate left."""
    sc = Scenario(q2_0=q2_0)
    ref = make("trajopt-lqr-margin")
    ref.reset(sc)
    assert ref.settings.rate_margin == 0.9 and ref.solution is not None
    assert np.max(np.abs(ref.solution.X[:, 4:6])) <= 0.9 * sc.rate_limit * (1 + 1e-6)
    full = _plan(sc)[0]
    assert np.max(np.abs(full.X[:, 4:6])) > 0.9 * sc.rate_limit  # the full-rate plan does use that tenth
