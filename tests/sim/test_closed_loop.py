"""The closed loop (:mod:`workbench.sim.closed_loop`): the episode loop equals a plain loop, truncations included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.control import SingularJacobian
from workbench.control.compiled import FastHierarchicalController
from workbench.plant.model import NV, Q5, Q7, Plant
from workbench.plant.tasks import euler_xyz
from workbench.references import Hold, Sine, normalise
from workbench.references.shaping import make_shaper
from workbench.scenario import Scenario
from workbench.sim.closed_loop import ClosedLoop
from workbench.sim.runner import Episode


def _plain_run(ep: Episode, reference, name: str):
    """Episode.run as first written (per-step copies, the scenario's shaper, euler_xyz): the loop's oracle."""
    from workbench.sim.closed_loop import DIVERGENCE_SPEED

    sc, plant, loop = ep.scenario, ep.plant, ep.loop
    d, dt = plant.data, plant.dt
    n = int(round(sc.duration_s / dt))
    loop.reset(ep.initial_state())
    T = {k: np.zeros((n, w)) for k, w in (("q", NV), ("qdot", NV), ("tau", NV), ("tau_applied", NV), ("e1", 5),
                                           ("euler", 3), ("ref_raw", 2), ("ref", 2), ("u_p", 3), ("u_p_applied", 3))}
    energy, cond = np.zeros(n), np.zeros(n)
    reference.reset(sc)
    rate_hz = getattr(reference, "rate_hz", None)
    hold = max(1, int(round(1.0 / (rate_hz * dt)))) if rate_hz else 1
    limiter = make_shaper(sc, dt, d.qpos[[Q5, Q7]])
    sample, status, k = None, "ok", 0
    for k in range(n):
        qv = d.qvel
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(qv))) or float(np.abs(qv).max()) > DIVERGENCE_SPEED:
            status = "diverged"
            break
        q, qdot = d.qpos.copy(), d.qvel.copy()
        if k % hold == 0:
            sample = normalise(reference(k * dt, q.copy(), qdot.copy()), name)
        cmd = limiter.step(sample)
        try:
            out = loop.step(cmd)
        except SingularJacobian:
            status = "singular"
            break
        T["q"][k], T["qdot"][k], T["tau"][k], T["e1"][k] = q, qdot, out.tau, out.e1
        T["euler"][k] = euler_xyz(d.site_xmat[plant.ee_site].reshape(3, 3) @ ep.controller.task1.ref.R.T)
        T["ref_raw"][k], T["ref"][k], T["u_p"][k] = sample.q, cmd.q[[1, 3]], out.u_p
        cond[k] = out.cond
        energy[k] = d.energy[0] + d.energy[1] - ep.energy.V_eq
        T["tau_applied"][k], T["u_p_applied"][k] = d.qfrc_actuator, d.actuator_force[0:3]
    else:
        k = n
    T = {key: v[:k] for key, v in T.items()}
    return status, k, T, energy[:k], cond[:k], limiter


class _Held:
    """A 50 Hz reference returning the same float objects while it holds (the normalise cache)."""

    rate_hz = 50

    def reset(self, scenario) -> None:
        self.k = 0
        self.value = (0.5, -0.5)

    def __call__(self, t, q, qdot):
        self.k += 1
        if self.k % 7 == 0:
            self.value = (float(-self.value[0]), self.value[1])
        return self.value


@pytest.mark.parametrize("scenario", [Scenario(q2_0=0.3, duration_s=1.0),
                                      Scenario(q2_0=0.2, duration_s=1.0, mode="paper", rate_limit=0.5, ref_max=0.2),
                                      Scenario(q2_0=0.1, duration_s=0.5, rate_limit=math.inf),
                                      Scenario(q2_0=0.2, duration_s=0.5, accel_limit=math.inf)])
def test_episode_loop_equals_plain_loop(plant: Plant, scenario: Scenario) -> None:
    """The record-array loop gives the plain loop's trace bit for bit (every field)."""
    ep = Episode(scenario, plant, FastHierarchicalController(plant, mode=scenario.mode))
    for ref in (Hold(0.3, -0.2), Sine(1.0, 0.6), _Held()):
        status, n, T, energy, cond, _ = _plain_run(ep, ref, "r")
        tr = ep.run(ref, "r")
        assert tr.status == status and len(tr.t) == n
        for key, v in T.items():
            assert np.array_equal(getattr(tr, key), v), key
        assert np.array_equal(tr.energy, energy) and np.array_equal(tr.cond, cond)


def test_diverged_and_singular_truncate_like_the_plain_loop(plant: Plant) -> None:
    class Away:
        def reset(self, scenario) -> None:
            pass

        def __call__(self, t, q, qdot):
            return (1.0, 1.0)

    sc = Scenario(q2_0=0.1, duration_s=0.5)
    ctrl = FastHierarchicalController(plant, cond_limit=30.0)  # the arm moving away passes the limit
    ep = Episode(sc, plant, ctrl)
    status, n, T, *_ = _plain_run(ep, Away(), "away")
    tr = ep.run(Away(), "away")
    assert tr.status == status == "singular" and 0 < len(tr.t) == n < 500
    for key, v in T.items():
        assert np.array_equal(getattr(tr, key), v), key
    loop = ClosedLoop(plant, ctrl)
    loop.reset(plant.home_q, np.full(NV, 150.0))
    assert loop.diverged()
    loop.reset(plant.home_q, np.r_[np.full(NV - 1, 0.1), np.nan])
    assert loop.diverged()
    loop.reset(plant.home_q)
    assert not loop.diverged()
