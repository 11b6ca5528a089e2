"""Perturbations of the simulated plant (``workbench.plant.perturbation``), through the scenario and the episode.

Each test states a physical property of the perturbed plant, or what the controller and the
reference see, against the nominal plant the controller keeps."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from workbench.control.compiled import FastHierarchicalController
from workbench.errors import ScenarioError
from workbench.paths import default_model_path
from workbench.plant.model import ARM, NV, Q2, Plant
from workbench.plant.perturbation import (
    NOISE_BLOCK,
    PERTURBATION_KEYS,
    Actuation,
    NominalModelController,
    PlantEffects,
    Push,
    Sensor,
    simulated_plant,
)
from workbench.references import Hold, Sine
from workbench.references.protocol import ElbowSample
from workbench.scenario import Scenario
from workbench.sim.closed_loop import ClosedLoop
from workbench.sim.runner import Episode

#: the scenario keys before the perturbations existed: a nominal scenario's record has exactly these
NOMINAL_RECORD_KEYS = ["q2_0", "duration_s", "mode", "limits", "ref_min", "ref_max", "rate_limit", "accel_limit",
                       "seed", "platform_force_N", "platform_torque_Nm"]


@pytest.fixture(scope="module")
def base() -> Episode:
    """The nominal episode: its plant and controller are reused by the perturbed ones (the controller's model)."""
    return Episode(Scenario())


def perturbed(base: Episode, **keys: object) -> Episode:
    return Episode(Scenario(**keys), base.nominal_plant, base.controller)


class Recorder:
    """A reference holding the home pose that records the ``q`` and ``qdot`` it is given."""

    def __init__(self) -> None:
        self.q: list[np.ndarray] = []
        self.qdot: list[np.ndarray] = []

    def reset(self, scenario: Scenario) -> None:
        self.q.clear()
        self.qdot.clear()

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        self.q.append(q.copy())
        self.qdot.append(qdot.copy())
        return 0.0, 0.0


# ------------------------------------------------------------------------------ the scenario keys
def test_the_defaults_are_nominal_and_recorded_as_before() -> None:
    sc = Scenario()
    assert sc.perturbation() == {}
    assert list(sc.summary()) == NOMINAL_RECORD_KEYS  # the metrics' scenario object is what it was
    assert set(sc.to_dict(full=True)) == set(Scenario.keys())
    for spec in PERTURBATION_KEYS:
        assert spec.key in Scenario.keys()
        spec.check(getattr(sc, spec.key))  # the nominal value lies in the allowed range


def test_a_perturbation_loads_from_toml_and_is_recorded(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text('[scenario]\nq2_0 = 0.2\npayload_mass_kg = 0.5\ndelay_ms = 3\npush_impulse_Ns = -2.0\n'
                 'push_profile = "gust"\nq2dot_0 = 0.4\n')
    sc = Scenario.from_toml(f)
    want = {"payload_mass_kg": 0.5, "delay_ms": 3.0, "push_impulse_Ns": -2.0, "push_profile": "gust", "q2dot_0": 0.4}
    assert sc.perturbation() == want
    assert sc.summary() == {**{k: sc.summary()[k] for k in NOMINAL_RECORD_KEYS}, **want}
    assert Scenario.from_dict(sc.to_dict()) == sc == Scenario.from_dict(sc.to_dict(full=True))


@pytest.mark.parametrize("key, value, words", [
    ("payload_mass_kg", -1.0, ("payload_mass_kg = -1.0", "[0, 3] kg")),
    ("delay_ms", 1e6, ("delay_ms = 1000000.0", "[0, 200] ms")),
    ("push_profile", "pluse", ("push_profile = 'pluse'", "did you mean 'pulse'?", "pulse, gust")),
    ("push_duration_s", 0.0, ("push_duration_s = 0.0", "(0, 5] s")),
    ("mass_scale", 2.0, ("mass_scale = 2.0", "[0.5, 1.5]")),
    ("q2dot_0", -5.0, ("q2dot_0 = -5.0", "[-3, 3] rad/s")),
    ("sensor_noise_q_rad", math.nan, ("sensor_noise_q_rad = nan", "finite")),
    ("torque_noise_Nm", "1", ("torque_noise_Nm = '1'", "expected a number")),
])
def test_a_bad_perturbation_is_refused_in_one_line(key: str, value: object, words: tuple[str, ...]) -> None:
    with pytest.raises(ScenarioError) as err:
        Scenario(**{key: value})
    msg = str(err.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


# ------------------------------------------------------------------------------ the nominal path
def test_the_default_episode_runs_the_nominal_compiled_path(base: Episode) -> None:
    ep = Episode(Scenario())
    assert ep.plant is ep.nominal_plant and ep.effects is None and not ep.loop.perturbed
    assert type(ep.controller) is FastHierarchicalController  # ClosedLoop.advance's compiled path


def test_the_machinery_at_nominal_values_reproduces_the_nominal_episode(base: Episode) -> None:
    """The perturbed path forced on (nominal-model wrapper, zero noise, no delay, zero push, the true
    task-1 error recorded) gives the nominal episode's trace: the machinery adds nothing of its own."""
    sc = Scenario(q2_0=0.2, duration_s=1.0)
    nominal = Episode(sc, base.nominal_plant, base.controller).run(Sine(), "sine")
    ep = Episode(sc, base.nominal_plant, base.controller)
    sensor = Sensor(0.0, 0.0, seed=0)
    ep.effects = PlantEffects(sensor, Actuation(0, 0.0, seed=0), Push(0.0, 0.5, 0.1, "gust", ep.plant.dt, 2))
    ep.controller = NominalModelController(base.controller, sensor)
    ep.loop = ClosedLoop(ep.plant, ep.controller, sc, v_eq=float(ep.energy.V_eq), effects=ep.effects, true_e1=True)
    forced = ep.run(Sine(), "sine")
    assert forced.status == nominal.status == "ok"
    for name in ("q", "qdot", "tau", "tau_applied", "u_p", "u_p_applied", "ref", "energy", "cond"):
        assert np.array_equal(getattr(forced, name), getattr(nominal, name)), name
    np.testing.assert_allclose(forced.e1, nominal.e1, rtol=0, atol=1e-15)


# ------------------------------------------------------------------------------ the simulated model
def test_a_payload_is_a_point_mass_welded_at_the_flange_and_the_controller_keeps_the_nominal_model(
        base: Episode) -> None:
    m_p = 2.0
    ep = perturbed(base, payload_mass_kg=m_p)
    fresh = Plant.load().model
    assert ep.plant.total_mass() == pytest.approx(base.nominal_plant.total_mass() + m_p, abs=1e-12)
    for model in (ep.controller.plant.model, ep.nominal_plant.model):  # the controller's model: untouched
        assert np.array_equal(model.body_mass, fresh.body_mass) and np.array_equal(model.body_ipos, fresh.body_ipos)
    # the same dynamics as a body of m_p kg welded at the end-effector site (MuJoCo's own composition)
    spec = mujoco.MjSpec.from_file(str(default_model_path()))
    child = spec.body("bracelet_link").add_body(pos=fresh.site("end_effector").pos.copy(), mass=m_p,
                                                inertia=[1e-12] * 3)
    child.explicitinertial, child.ipos = True, [0.0, 0.0, 0.0]
    welded = Plant(spec.compile())
    for q, qdot in np.random.default_rng(3).uniform(-1.0, 1.0, (3, 2, NV)):
        a, b = ep.plant.set_state(q, qdot), welded.set_state(q, qdot)
        np.testing.assert_allclose(a.qfrc_bias, b.qfrc_bias, rtol=0, atol=1e-9)  # gravity and Coriolis
        np.testing.assert_allclose(ep.plant.mass_matrix(a), welded.mass_matrix(b), rtol=0, atol=1e-9)
    assert not np.allclose(ep.plant.gravity(q), base.nominal_plant.gravity(q), atol=1e-3)


def test_mass_scale_scales_the_platform_and_the_arm(base: Episode) -> None:
    nominal = base.nominal_plant
    cable = float(nominal.model.body("cable").mass[0])
    q = nominal.home_q.copy()
    q[[Q2, 4, 6]] = 0.3, 0.5, -0.4
    qdot = np.linspace(-1.0, 1.0, NV)
    g, M = {}, {}
    for s in (0.5, 1.0, 1.5):
        plant = simulated_plant(nominal, Scenario(mass_scale=s))
        assert plant.total_mass() == pytest.approx(cable + s * (nominal.total_mass() - cable), rel=1e-14)
        g[s], M[s] = plant.gravity(q), plant.mass_matrix(plant.set_state(q, qdot))
    # dynamics linear in the scaled masses and inertias: the cable's part fixed, the rest scaled
    np.testing.assert_allclose(g[1.5] - g[1.0], g[1.0] - g[0.5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(M[1.5] - M[1.0], M[1.0] - M[0.5], rtol=0, atol=1e-12)
    assert not np.allclose(g[1.5], g[1.0])


def test_cable_length_scale_hangs_the_platform_lower_with_the_rod_rescaled(base: Episode) -> None:
    nominal = base.nominal_plant
    for s in (0.5, 1.5):
        plant = simulated_plant(nominal, Scenario(cable_length_scale=s))
        d = plant.set_state(plant.home_q, np.zeros(NV))
        pivot, platform = plant.pivot(), d.xpos[plant.model.body("platform").id]
        assert np.linalg.norm(platform - pivot) == pytest.approx(s * 1.0, abs=1e-12)  # a 1 m cable, scaled
        rod = plant.model.body("cable")
        L = s * 1.0
        assert rod.mass[0] == pytest.approx(0.3) and rod.ipos[2] == pytest.approx(-L / 2)
        assert rod.inertia[0] == pytest.approx(0.3 * L * L / 12.0, rel=1e-12)  # thin rod about its centre


def test_damping_and_friction_act_on_the_simulated_arm_only(base: Episode) -> None:
    ep = perturbed(base, joint_damping_Nms=2.0, joint_friction_Nm=1.5)
    m, d = ep.plant.model, ep.plant.data
    assert np.all(m.dof_damping[ARM] == 2.0) and np.all(m.dof_frictionloss[ARM] == 1.5)
    assert not m.dof_damping[:3].any() and not m.dof_frictionloss[:3].any()
    nm = ep.controller.plant.model
    assert not nm.dof_damping.any() and not nm.dof_frictionloss.any()
    d.qpos[:], d.qvel[:] = ep.initial_state(), np.linspace(-0.5, 0.5, NV)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qfrc_damper[ARM], -2.0 * d.qvel[ARM], rtol=0, atol=1e-15)  # viscous
    rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF
    assert rows.sum() == 7 and np.all(np.abs(d.efc_force[rows]) <= 1.5 + 1e-12)  # dry: bounded by the friction


# ------------------------------------------------------------------------------ measurement and actuation
def test_sensor_noise_has_its_std_and_is_the_same_whatever_the_order_it_is_drawn_in() -> None:
    sensor = Sensor(0.05, 0.5, seed=4)
    zero = np.zeros(NV)
    n = 3 * NOISE_BLOCK + 17
    rows = np.empty((n, 2 * NV))
    for k in range(n):
        sensor.measure(k, zero, zero)
        rows[k] = np.concatenate([sensor.q, sensor.qdot])
    assert np.std(rows[:, :NV]) == pytest.approx(0.05, rel=0.02) and abs(np.mean(rows[:, :NV])) < 0.003
    assert np.std(rows[:, NV:]) == pytest.approx(0.5, rel=0.02) and abs(np.mean(rows[:, NV:])) < 0.03
    for k in (n - 1, 5, 2 * NOISE_BLOCK + 3):  # back and forth: each step's noise is its own
        sensor.measure(k, zero, zero)
        assert np.array_equal(sensor.q, rows[k, :NV])


def test_the_controller_and_the_reference_see_the_same_noisy_measurement(base: Episode) -> None:
    sigma_q, sigma_qdot = 0.002, 0.02
    ep = perturbed(base, duration_s=0.5, sensor_noise_q_rad=sigma_q, sensor_noise_qdot_rad_s=sigma_qdot, seed=5)
    seen: list[np.ndarray] = []
    inner = ep.controller.inner
    real = inner.compute_ctrl

    def spy(d: mujoco.MjData, ref: object, ctrl: np.ndarray) -> object:
        seen.append(np.concatenate([d.qpos, d.qvel]))
        return real(d, ref, ctrl)

    inner.compute_ctrl = spy
    try:
        rec = Recorder()
        tr = ep.run(rec, "recorder")
    finally:
        del inner.compute_ctrl
    assert tr.status == "ok" and len(rec.q) == len(seen) == len(tr.t)
    ref_view = np.hstack([np.array(rec.q), np.array(rec.qdot)])
    assert np.array_equal(ref_view, np.array(seen))  # one measurement per step, for both
    noise_q, noise_qdot = np.array(rec.q) - tr.q, np.array(rec.qdot) - tr.qdot  # the trace holds the true state
    assert np.std(noise_q) == pytest.approx(sigma_q, rel=0.05)
    assert np.std(noise_qdot) == pytest.approx(sigma_qdot, rel=0.05)
    q_measured, _ = ep.loop.measured()  # the next step's measurement, beside the true state
    assert 0.0 < np.std(q_measured - ep.loop.state()[0]) < 10 * sigma_q


def test_noise_is_seeded_by_the_scenario(base: Episode) -> None:
    keys = dict(duration_s=0.3, sensor_noise_q_rad=0.001, sensor_noise_qdot_rad_s=0.01, torque_noise_Nm=0.2)
    a, b, c = (perturbed(base, seed=s, **keys).run(Hold(), "hold") for s in (7, 7, 8))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.tau_applied, b.tau_applied)  # the same episode
    assert not np.array_equal(a.q, c.q) and not np.array_equal(a.tau_applied, c.tau_applied)


def test_torque_noise_reaches_the_arm_joints_with_its_std(base: Episode) -> None:
    tr = perturbed(base, duration_s=0.6, torque_noise_Nm=0.5, seed=2).run(Hold(), "hold")
    assert tr.status == "ok"
    noise = tr.tau_applied[:, ARM] - tr.tau[:, ARM]  # applied minus computed (no saturation at these torques)
    assert np.std(noise) == pytest.approx(0.5, rel=0.05) and abs(np.mean(noise)) < 0.03
    assert np.array_equal(tr.u_p_applied, tr.u_p)  # the platform's wrench is not an arm torque


@pytest.mark.parametrize("delay_ms, steps", [(1.0, 1), (7.4, 7), (12.5, 13)])
def test_a_delay_shifts_the_applied_controls_by_whole_steps(base: Episode, delay_ms: float, steps: int) -> None:
    tr = perturbed(base, q2_0=0.15, duration_s=0.5, delay_ms=delay_ms).run(Sine(), "sine")
    assert tr.status == "ok"
    d = steps
    assert np.array_equal(tr.tau_applied[d:, ARM], tr.tau[:-d, ARM])  # computed at k, applied at k + d
    assert np.array_equal(tr.u_p_applied[d:], tr.u_p[:-d])
    assert np.all(tr.tau_applied[:d, ARM] == tr.tau[0, ARM])  # until then: the first computed command
    assert not np.array_equal(tr.tau_applied[:, ARM], tr.tau[:, ARM])


# ------------------------------------------------------------------------------ the push
@pytest.mark.parametrize("profile", ["pulse", "gust"])
def test_the_push_integrates_to_its_impulse_and_turns_into_swing_momentum(base: Episode, profile: str) -> None:
    """Pushed along x at the platform, 1 m below the pivot, the swing's generalised momentum
    ``p2 = (M qdot)[q2]`` (its angular momentum about the pivot's y axis) changes by the moment of
    the impulse, ``-J L`` (a hinged swing: the linear momentum is not conserved, the pivot reacts)."""
    dt, k0, n = 1e-3, 300, 100
    gained = {}
    for J in (0.0, 4.0):
        ep = perturbed(base, q2_0=0.0, duration_s=1.0, push_impulse_Ns=J, push_time_s=k0 * dt,
                       push_duration_s=n * dt, push_profile=profile)
        m, d, body = ep.plant.model, ep.plant.data, ep.plant.model.body("platform").id
        ep.loop.reset(ep.initial_state())
        hold = ElbowSample(np.zeros(2))
        applied, p2 = np.zeros(k0 + n + 10), np.zeros(NV)
        for k in range(k0 + n + 10):
            if k == k0:
                mujoco.mj_mulM(m, d, p2, d.qvel)
                before = p2[Q2]
            assert ep.loop.advance(1, hold) == 1
            applied[k] = d.xfrc_applied[body, 0]
            assert not d.xfrc_applied[body, 1:].any()  # horizontal, along the swing's x, no moment
        mujoco.mj_mulM(m, d, p2, d.qvel)
        assert np.sum(applied) * dt == pytest.approx(J, rel=1e-12, abs=1e-15)  # sum of the force x dt: J
        assert np.count_nonzero(applied) == (n if J else 0)  # during the push's steps only
        assert not applied[:k0].any() and not applied[k0 + n:].any()
        gained[J] = p2[Q2] - before
    dp = gained[4.0] - gained[0.0]
    assert dp == pytest.approx(-4.0 * 1.0, rel=0.03)  # -J L (the gravity torque of 0.1 s of motion: ~1 %)


def test_a_gust_is_a_raised_cosine_of_the_same_impulse() -> None:
    pulse, gust = (Push(3.0, 1.0, 0.2, p, 1e-3, 2) for p in ("pulse", "gust"))
    assert np.sum(pulse.forces) * 1e-3 == pytest.approx(3.0) and np.sum(gust.forces) * 1e-3 == pytest.approx(3.0)
    assert np.allclose(pulse.forces, 3.0 / 0.2)
    assert gust.forces.max() == pytest.approx(2 * 3.0 / 0.2, rel=1e-3)  # 1 - cos: twice the mean at its middle
    assert gust.forces[0] < 1e-3 * gust.forces.max() and gust.forces[-1] < 1e-3 * gust.forces.max()
    assert gust.force(999) == 0.0 and gust.force(1000) > 0.0 and gust.force(1200) == 0.0


# ------------------------------------------------------------------------------ the initial velocity
@pytest.mark.parametrize("q2_0, q2dot_0", [(0.1, 1.0), (-0.2, -2.5), (0.0, 0.5)])
def test_q2dot_0_starts_the_swing_moving_with_task_1_satisfied(base: Episode, q2_0: float, q2dot_0: float) -> None:
    ep = perturbed(base, q2_0=q2_0, q2dot_0=q2dot_0, duration_s=0.3)
    assert ep.effects is None and type(ep.controller) is FastHierarchicalController  # not a perturbation of the plant
    tr = ep.run(Hold(), "hold")
    assert tr.status == "ok"
    assert tr.q[0, Q2] == pytest.approx(q2_0, abs=1e-15) and tr.qdot[0, Q2] == q2dot_0
    d = ep.plant.set_state(tr.q[0], tr.qdot[0])
    np.testing.assert_allclose(ep.controller.task1.jacobian(d) @ tr.qdot[0], 0.0, atol=1e-12)  # e1_dot = 0
    assert np.all(tr.qdot[0, 3:7] == 0.0)  # the elbows (task 2) at rest
    assert np.max(np.abs(tr.e1[:, 0])) < 1e-5 and np.max(np.linalg.norm(tr.e1[:, 1:4], axis=1)) < 1e-5
    assert abs(tr.q[-1, Q2] - q2_0) > 0.2 * abs(q2dot_0) * 0.3  # it did swing away


# ------------------------------------------------------------------------------ a perturbed episode
def test_a_perturbed_episode_records_the_true_task_1_error(base: Episode) -> None:
    """With a payload the controller (nominal gravity) lets the end-effector sag: the recorded task-1
    error is the simulated plant's, from its own kinematics, not the controller's view."""
    ep = perturbed(base, duration_s=0.5, payload_mass_kg=1.0)
    tr = ep.run(Hold(), "hold")
    assert tr.status == "ok"
    k = len(tr.t) - 1
    d = ep.plant.set_state(tr.q[k], tr.qdot[k])
    np.testing.assert_allclose(tr.e1[k], ep.controller.task1.error(d), rtol=0, atol=1e-14)
    assert np.linalg.norm(tr.e1[k, 1:4]) > 1e-3  # the unmodelled 1 kg tilts the end-effector by over a mrad


def test_labs_use_the_nominal_model_controller_from_its_home() -> None:
    from workbench.labs import tools

    assert tools.NominalModelController is NominalModelController
