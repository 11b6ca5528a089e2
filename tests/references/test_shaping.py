"""The reference shaping (:mod:`workbench.references.shaping`): the limiter and the shaper keep bounds, rate and
acceleration, their compiled forms equal the plain ones, and what that does to the laws it shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.analysis.metrics import episode_metrics
from workbench.plant.model import KINOVA_TORQUE_LIMIT, Q3, Plant
from workbench.references import (
    ElbowSample,
    Hold,
    ReferenceLimiter,
    make,
)
from workbench.references.shaping import FastReferenceLimiter, ReferenceShaper, braking_speed, make_shaper
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


def test_fast_limiter_equals_reference_limiter(rng) -> None:
    """episode.FastReferenceLimiter returns what ReferenceLimiter returns, step by step (bounds, rates, feedforward)."""
    for sc in (Scenario(), Scenario(rate_limit=0.3, ref_min=-0.4, ref_max=0.2), Scenario(rate_limit=math.inf)):
        q0 = rng.uniform(-1.5, 1.5, 2)
        a, b = ReferenceLimiter(sc, 1e-3, q0), FastReferenceLimiter(sc, 1e-3, q0)
        sample = None
        for k in range(3000):
            if k % 5 == 0:
                kind = rng.integers(4)
                q = rng.uniform(-1.5, 1.5, 2) if kind else q0 + rng.uniform(-2e-4, 2e-4, 2)
                qd = rng.uniform(-3, 3, 2) if kind % 2 else None
                qdd = rng.uniform(-30, 30, 2) if kind >= 2 else None
                sample = ElbowSample(q, qd, qdd)
            ca, cb = a.step(sample), b.step(sample)
            for f in ("q", "qd", "qdd"):
                assert np.array_equal(getattr(ca, f), getattr(cb, f)), (k, f)
        assert a.clamped_steps == b.clamped_steps
        assert np.array_equal(a.q, b.q)


def test_compiled_shaper_equals_reference_shaper_bit_for_bit(rng) -> None:
    """The closed loop's compiled shaper gives ReferenceShaper.step's commands to the bit (signed zeros
    included) and leaves its state, on random samples: jumps, feedforward, bounds, pass-through."""
    from workbench.references.shaping import (
        SAMPLE_LEN,
        SHAPER_LEN,
        ReferenceShaper,
        compiled_shaper_step,
        pack_sample,
    )

    step = compiled_shaper_step()
    buf, smp, cmd = np.zeros(SHAPER_LEN), np.zeros(SAMPLE_LEN), np.zeros((3, 4))
    for sc in (Scenario(), Scenario(rate_limit=0.3, ref_min=-0.4, ref_max=0.2), Scenario(rate_limit=math.inf),
               Scenario(accel_limit=0.5)):
        q0 = rng.uniform(-1.5, 1.5, 2)
        a, b = ReferenceShaper(sc, 1e-3, q0), ReferenceShaper(sc, 1e-3, q0)
        b.export_state(buf)
        sample = None
        for k in range(3000):
            if k % 5 == 0:
                kind = rng.integers(5)
                q = rng.uniform(-1.5, 1.5, 2) if kind else a.q + rng.uniform(-2e-4, 2e-4, 2)
                qd = rng.uniform(-3, 3, 2) if kind % 2 else None
                qdd = rng.uniform(-30, 30, 2) if kind >= 2 else None
                if kind == 4:  # exactly on the command: it passes through
                    q, qd, qdd = a.q, np.array(a._v), np.array(a._a)
                sample = ElbowSample(q, qd, qdd)
                pack_sample(sample, smp)
            ca = a.step(sample)
            step(buf, smp, cmd)
            for f, row in (("q", 0), ("qd", 1), ("qdd", 2)):
                assert np.array_equal(getattr(ca, f).view(np.int64), cmd[row].view(np.int64)), (k, f)
        b.import_state(buf)
        assert (a._r, a._v, a._a, a.clamped_steps) == (b._r, b._v, b._a, b.clamped_steps)
        assert np.array_equal(a.step(sample).q, b.step(sample).q)


@pytest.mark.parametrize("limiter", [ReferenceLimiter, FastReferenceLimiter])
def test_limiter_respects_bounds_and_rate(rng, limiter) -> None:
    sc = Scenario(rate_limit=1.2)
    lim = limiter(sc, 1e-3, np.zeros(2))
    prev = np.zeros(2)
    for _ in range(3000):
        cmd = lim.step(ElbowSample(rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2), rng.uniform(-50, 50, 2)))
        q = cmd.q[[1, 3]]
        assert np.all(np.abs(q) <= 1.0)
        assert np.all(np.abs(q - prev) <= 1.2e-3 + 1e-15)
        assert np.all(np.abs(cmd.qd) <= 1.2)
        prev = q


def test_limiter_passes_consistent_feedforward() -> None:
    lim = ReferenceLimiter(Scenario(), 1e-3, np.zeros(2))
    cmd = lim.step(ElbowSample(np.array([0.0005, -0.0005]), np.array([0.5, -0.5]), np.array([2.0, -2.0])))
    assert np.allclose(cmd.qd[[1, 3]], [0.5, -0.5]) and np.allclose(cmd.qdd[[1, 3]], [2.0, -2.0])


DT = 1e-3


class BangBang:
    """The first law a student writes: both elbows to +-A against (or with) the swing's velocity."""

    def __init__(self, amplitude_rad: float = 1.0, sign: float = 1.0) -> None:
        self.a, self.s = amplitude_rad, sign

    def reset(self, scenario: Scenario) -> None:
        return None

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        u = self.s * self.a * (1.0 if qdot[1] < 0 else -1.0)
        return u, u


def shape(samples: list[ElbowSample], **scenario) -> np.ndarray:
    """``(r, v, a)`` of elbow 0 for a sequence of samples, from rest at 0."""
    sh = ReferenceShaper(Scenario(**scenario), DT, np.zeros(2))
    out = []
    for s in samples:
        cmd = sh.step(s)
        out.append((cmd.q[1], cmd.qd[1], cmd.qdd[1]))
    return np.array(out)


# ---------------------------------------------------------------- the shaper alone
def test_a_feasible_trajectory_passes_through_unchanged() -> None:
    """Samples of a smooth motion within the limits (with consistent feedforward) come out as they went in."""
    t = np.arange(3000) * DT
    w, amp = 2.0, 0.25  # speed 0.5 <= 1.2, acceleration 1.0 <= 10, starting at rest at 0
    q, qd, qdd = amp * (1 - np.cos(w * t)), amp * w * np.sin(w * t), amp * w * w * np.cos(w * t)
    # a piecewise-quadratic motion is what the shaper integrates exactly: sample one
    qq = np.zeros_like(t)
    vv = np.zeros_like(t)
    for k in range(1, len(t)):
        qq[k] = qq[k - 1] + vv[k - 1] * DT + 0.5 * qdd[k - 1] * DT * DT
        vv[k] = vv[k - 1] + qdd[k - 1] * DT
    out = shape([ElbowSample(np.array([a, a]), np.array([b, b]), np.array([c, c])) for a, b, c in zip(qq, vv, qdd,
                                                                                                      strict=True)])
    assert np.array_equal(out[:, 0], qq) and np.array_equal(out[:, 1], vv) and np.array_equal(out[:, 2], qdd)
    assert np.abs(qq - q).max() < 5e-3 and np.abs(vv - qd).max() < 5e-3  # and it is the smooth motion (to O(dt))


def test_a_jump_becomes_a_time_optimal_motion_within_the_limits() -> None:
    out = shape([ElbowSample(np.array([0.8, 0.8]))] * 2000)
    r, v, a = out.T
    assert np.abs(v).max() <= 1.2 + 1e-12 and np.abs(a).max() <= 10.0 + 1e-12
    assert r.max() <= 0.8 + 1e-5  # the velocity loop's overshoot of the target stays at micro-radians
    k = int(np.argmax(r >= 0.8 - 1e-6))
    # time-optimal: accelerate, cruise at the rate, brake; within 10 % of the bang-bang time
    t_min = 0.8 / 1.2 + 1.2 / 10.0
    assert k * DT == pytest.approx(t_min, rel=0.1)


@pytest.mark.parametrize("rate, accel", [(1.2, 10.0), (0.5, 3.0), (3.0, 40.0)])
def test_bounds_rate_and_acceleration_hold_for_any_sequence(rate: float, accel: float) -> None:
    rng = np.random.default_rng(7)
    samples = [ElbowSample(rng.uniform(-2, 2, 2)) for _ in range(40) for _ in range(int(rng.integers(5, 300)))]
    out = shape(samples, ref_min=-0.7, ref_max=0.9, rate_limit=rate, accel_limit=accel)
    r, v, a = out.T
    assert r.min() >= -0.7 and r.max() <= 0.9
    assert np.abs(v).max() <= rate + 1e-12 and np.abs(a).max() <= accel + 1e-9
    assert np.allclose(np.diff(r), v[:-1] * DT + 0.5 * a[:-1] * DT * DT, atol=1e-12)  # one consistent motion


def test_braking_speed_stops_within_the_distance() -> None:
    """From the braking speed, decelerating by a dt a step covers no more than the distance."""
    for d in (1e-4, 0.01, 0.3):
        v = braking_speed(d, 10.0, DT)
        travelled = 0.0
        while v > 0:
            a = -min(10.0, v / DT)
            travelled += v * DT + 0.5 * a * DT * DT
            v += a * DT
        assert travelled <= d + 1e-12


def test_inf_acceleration_is_the_rate_limiter() -> None:
    assert type(make_shaper(Scenario(accel_limit=math.inf), DT, np.zeros(2))).__name__ == "FastReferenceLimiter"


# ---------------------------------------------------------------- in the closed loop
def test_the_optimum_replays_unchanged_under_the_shaping() -> None:
    """The trajectory optimisation respects the limits: its metrics with and without the shaper agree."""
    runs = []
    for accel in (10.0, math.inf):
        ep = Episode(Scenario(q2_0=0.1, accel_limit=accel))
        trace = ep.run(make("trajopt"), "trajopt")
        runs.append((episode_metrics(trace, ep.scenario, "trajopt", ep.plant.dt), trace, ep.loop.limiter))
    (a, ta, shaper), (b, tb, _) = runs
    assert shaper.clamped_steps == 0 and np.array_equal(ta.ref, ta.ref_raw)
    assert a.peak_q2_rad == pytest.approx(b.peak_q2_rad, rel=1e-6)
    assert a.task1.y_e_max_mm == pytest.approx(b.task1.y_e_max_mm, rel=1e-6)
    assert a.thrust.impulse_Ns == pytest.approx(b.thrust.impulse_Ns, rel=1e-6)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_bang_bang_law_is_safe_under_the_shaping(sign: float) -> None:
    """Task 1 within 0.5 mm / 2 mrad, Kinova's torques unsaturated, with either sign of the law."""
    ep = Episode(Scenario(q2_0=0.1))
    trace = ep.run(BangBang(sign=sign), "bang")
    m = episode_metrics(trace, ep.scenario, "bang", ep.plant.dt)
    assert m.status == "ok"
    assert m.task1.y_e_max_mm < 0.5 and m.task1.orientation_max_mrad < 2.0
    assert m.limits.torque_peak_ratio < 1.0 and m.limits.any_saturated_fraction == 0.0
    assert np.abs(trace.tau[:, 3:]).max(axis=0).max() < KINOVA_TORQUE_LIMIT.min() * 10  # sanity of units


def test_the_pumping_bang_bang_law_still_pumps() -> None:
    """Against the swing's velocity (the sign the model gives, docs/energy_law.md) it swings up."""
    ep = Episode(Scenario(q2_0=0.1))
    pump = ep.run(BangBang(sign=-1.0), "bang")
    assert np.abs(pump.q[:, 1]).max() > 3.0 * 0.1


def test_without_the_acceleration_bound_the_same_law_breaks_task_1() -> None:
    """The reason for the bound: bounds and rate alone let a velocity step through."""
    ep = Episode(Scenario(q2_0=0.1, accel_limit=math.inf))
    m = episode_metrics(ep.run(BangBang(sign=-1.0), "bang"), ep.scenario, "bang", ep.plant.dt)
    assert m.task1.orientation_max_mrad > 10.0 or m.limits.torque_peak_ratio > 1.0


# ---------------------------------------------------------------- the level home pose
def test_the_home_pose_hangs_level() -> None:
    """No gravity torque about q3 at home: the centre of mass lies in the swing plane."""
    plant = Plant.load()
    g = plant.gravity(plant.home_q)
    assert abs(g[Q3]) < 1e-6
    assert abs(plant.com(plant.home_q)[1] - plant.pivot()[1]) < 1e-7


def test_holding_at_rest_takes_no_wrench() -> None:
    """hold from rest: the platform's delivered wrench stays below 1e-3 N (and N m)."""
    ep = Episode(Scenario(q2_0=0.0, duration_s=5.0))
    trace = ep.run(Hold(), "hold")
    assert trace.status == "ok"
    assert np.abs(trace.u_p_applied[:, :2]).max() < 1e-3
    assert np.abs(trace.u_p_applied[:, 2]).max() < 1e-3
