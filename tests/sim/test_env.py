"""The Gymnasium environment workbench/SwingUp-v0: checkers, determinism, the closed loop underneath, rewards."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from workbench.control import SingularJacobian
from workbench.plant.model import NV, Q2
from workbench.references.protocol import ElbowSample
from workbench.references.shaping import make_shaper
from workbench.scenario import PERTURBATION_KEYS, Scenario
from workbench.sim.env import (
    ENV_ID,
    TASK1_GOALS,
    Randomisation,
    SwingUpEnv,
    equivalent_amplitude,
    paper_reward,
    swing_omega,
)
from workbench.sim.runner import Episode

SHORT = Scenario(duration_s=0.5)


class Replay:
    """A reference that replays a fixed action sequence at the agent rate."""

    def __init__(self, actions: np.ndarray, rate_hz: float) -> None:
        self.actions, self.rate_hz = actions, rate_hz

    def reset(self, scenario: Scenario) -> None:
        self.i = 0

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        a = self.actions[self.i]
        self.i += 1
        return float(a[0]), float(a[1])


@pytest.fixture(scope="module")
def env() -> SwingUpEnv:
    return SwingUpEnv(SHORT, agent_rate_hz=20.0)


def test_registered_and_checkers_pass() -> None:
    made = gym.make(ENV_ID, scenario=SHORT, reward="energy", agent_rate_hz=20.0)
    assert made.spec is not None and made.spec.id == ENV_ID
    assert isinstance(made.unwrapped, SwingUpEnv)
    gym_check_env(made.unwrapped, skip_render_check=True)
    sb3_check_env(SwingUpEnv(SHORT, reward="paper", agent_rate_hz=20.0), warn=True)
    assert made.observation_space.shape == (2 * NV,) and made.action_space.shape == (2,)
    assert np.all(made.action_space.low == -1.0) and np.all(made.action_space.high == 1.0)


def _rollout(env: SwingUpEnv, seed: int, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if terminated or truncated:
            break
    return np.array(out), np.array(rewards)


def test_deterministic_for_a_seed() -> None:
    rnd = Randomisation(mass=0.1, cable=0.05, noise_q=1e-3, noise_qdot=1e-2)
    a = SwingUpEnv(SHORT, reward="energy", agent_rate_hz=20.0, q2_0_range=(-0.1, 0.1), randomisation=rnd)
    b = SwingUpEnv(SHORT, reward="energy", agent_rate_hz=20.0, q2_0_range=(-0.1, 0.1), randomisation=rnd)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(10, 2))
    oa, ra = _rollout(a, 7, actions)
    ob, rb = _rollout(b, 7, actions)
    assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
    oc, _ = _rollout(b, 8, actions)
    assert not np.array_equal(oa[0], oc[0])  # another seed draws another initial angle


def test_episode_length_and_end(env: SwingUpEnv) -> None:
    env.reset(seed=0)
    n = round(SHORT.duration_s * env.agent_rate_hz)
    for i in range(n):
        _, _, terminated, truncated, info = env.step(np.zeros(2))
        assert not terminated
        assert truncated == (i == n - 1)
    assert info["t"] == pytest.approx(SHORT.duration_s)
    with pytest.raises(RuntimeError):
        env.step(np.zeros(2))


def test_matches_episode_run_exactly(env: SwingUpEnv) -> None:
    """The env drives the same closed loop as Episode.run: same limiter, hold, initial state."""
    actions = np.random.default_rng(3).uniform(-1, 1, size=(10, 2))
    obs, _ = _rollout(env, 0, actions)
    trace = Episode(SHORT, env.plant, env.controller).run(Replay(actions, env.agent_rate_hz), "replay")
    k = np.arange(len(actions)) * env.hold_steps
    assert np.array_equal(obs[:-1, :NV], trace.q[k].astype(np.float32))
    assert np.array_equal(obs[:-1, NV:], trace.qdot[k].astype(np.float32))


def test_bookkeeping_matches_the_trace(env: SwingUpEnv) -> None:
    """The env's peak |q2| and task-1 maxima are the episode trace's, agent step by agent step (one stepper)."""
    actions = np.random.default_rng(4).uniform(-1, 1, size=(10, 2))
    env.reset(seed=0)
    infos = [env.step(a)[-1] for a in actions]
    trace = Episode(SHORT, env.plant, env.controller).run(Replay(actions, env.agent_rate_hz), "replay")
    h = env.hold_steps
    for i, info in enumerate(infos):
        e1 = trace.e1[i * h:(i + 1) * h]
        assert info["peak_q2"] == np.abs(trace.q[:(i + 1) * h, Q2]).max()
        assert info["y_e_max_mm"] == 1e3 * np.abs(e1[:, 0]).max()
        assert info["orientation_max_mrad"] == pytest.approx(1e3 * np.linalg.norm(e1[:, 1:4], axis=1).max(),
                                                             rel=1e-12)
        assert info["yaw_max_mrad"] == 1e3 * np.abs(e1[:, 4]).max()


def test_actions_pass_through_the_reference_shaping(env: SwingUpEnv) -> None:
    """An action is shaped as any reference's sample is: the scenario's shaper, from the home pose."""
    env.reset(seed=0)
    env.step(np.array([1.0, -1.0]))
    shaper = make_shaper(SHORT, env.dt, np.zeros(2))
    for _ in range(env.hold_steps):
        cmd = shaper.step(ElbowSample(np.array([1.0, -1.0])))
    assert np.array_equal(env.limiter.q, shaper.q)
    assert np.array_equal(cmd.q[[1, 3]], shaper.q)
    # from rest, within the acceleration bound: |q| <= a t^2 / 2 after t = one agent period
    t = env.hold_steps * env.dt
    assert np.all(np.abs(env.limiter.q) <= 0.5 * SHORT.accel_limit * t * t + 1e-12)
    assert np.all(np.abs(env.limiter.q) > 0.0)


def test_paper_reward_and_initial_state(env: SwingUpEnv) -> None:
    obs, info = env.reset(seed=0, options={"q2_0": 0.05})
    assert obs[Q2] == pytest.approx(0.05) and np.all(obs[NV:] == 0.0)
    assert info["q2_0"] == 0.05
    obs, r, *_ = env.step(np.zeros(2))
    assert r == pytest.approx(math.exp(-5 * abs(float(env.plant.data.qpos[Q2]) - 1)), rel=1e-12)
    assert paper_reward(1.0) == 1.0 and paper_reward(0.0) == pytest.approx(math.exp(-5))


def test_energy_reward_telescopes() -> None:
    """Without the task-1 term, the shaping sums to energy_weight * (A(end) - A(0))."""
    e = SwingUpEnv(SHORT, reward="energy", agent_rate_hz=20.0, task1_weight=0.0, energy_weight=3.0)
    _, info0 = e.reset(seed=0)
    total, paper_sum = 0.0, 0.0
    for t in np.arange(10) * 0.05:
        _, r, terminated, truncated, info = e.step(np.array([math.sin(2.5 * t), 0.0]))
        total += r
        paper_sum += paper_reward(float(e.plant.data.qpos[Q2]))
        if terminated or truncated:
            break
    assert total - paper_sum == pytest.approx(3.0 * (info["amplitude"] - info0["amplitude"]), abs=1e-12)


def test_task1_penalty_lowers_the_energy_reward() -> None:
    kw = {"scenario": SHORT, "reward": "energy", "agent_rate_hz": 20.0}
    a, b = SwingUpEnv(task1_weight=0.0, **kw), SwingUpEnv(task1_weight=1.0, **kw)
    a.reset(seed=0)
    b.reset(seed=0)
    _, ra, *_ = a.step(np.array([1.0, 1.0]))
    _, rb, _, _, info = b.step(np.array([1.0, 1.0]))
    excess = max(info["y_e_max_mm"] / TASK1_GOALS[0], info["orientation_max_mrad"] / TASK1_GOALS[1],
                 info["yaw_max_mrad"] / TASK1_GOALS[2])
    assert excess > 0.0
    assert ra - rb == pytest.approx(excess, rel=1e-9)


def test_equivalent_amplitude() -> None:
    w = 2.5
    assert equivalent_amplitude(0.3, 0.0, w) == pytest.approx(0.3)
    assert equivalent_amplitude(-0.3, 0.0, w) == pytest.approx(0.3)
    # passing the bottom at w * a: amplitude a (small swings: A^2 ~ theta^2 + (theta_dot / w)^2)
    assert equivalent_amplitude(0.0, w * 0.01, w) == pytest.approx(0.01, rel=1e-4)
    # energy is conserved along a pendulum swing: the same amplitude everywhere on it
    a = 0.8
    th = 0.5
    thd = w * math.sqrt(2 * (math.cos(th) - math.cos(a)))
    assert equivalent_amplitude(th, thd, w) == pytest.approx(a, rel=1e-12)
    assert equivalent_amplitude(0.0, 100.0, w) == pytest.approx(math.pi)


def test_swing_omega_matches_the_linearisation(env: SwingUpEnv) -> None:
    from workbench.analysis.linearise import linearise

    ep = Episode(Scenario(), env.plant, env.controller)
    lin = linearise(ep).swing_mode()
    assert swing_omega(env.plant, env.controller.task1, ep.q_eq) == pytest.approx(
        lin["natural_frequency_rad_s"], rel=1e-3)
    assert env.omega == pytest.approx(lin["natural_frequency_rad_s"], rel=1e-3)


def test_singular_and_diverged_terminate(monkeypatch: pytest.MonkeyPatch) -> None:
    e = SwingUpEnv(SHORT, agent_rate_hz=20.0)
    e.reset(seed=0)

    def singular(cmd):
        raise SingularJacobian("cond(J_bar) = 1e5 exceeds 1e4")

    monkeypatch.setattr(e.loop, "step", singular)
    obs, r, terminated, truncated, info = e.step(np.zeros(2))
    assert terminated and not truncated and info["status"] == "singular" and r == 0.0
    assert e.observation_space.contains(obs)
    monkeypatch.undo()
    e.reset(seed=0)
    e.plant.data.qvel[Q2] = 1e3
    obs, r, terminated, truncated, info = e.step(np.zeros(2))
    assert terminated and info["status"] == "diverged"
    assert e.observation_space.contains(obs)


def test_domain_randomisation_changes_and_restores_the_model() -> None:
    e = SwingUpEnv(SHORT, agent_rate_hz=20.0, randomisation=Randomisation(mass=0.2, cable=0.1))
    platform = e.plant.model.body("platform").id
    nominal_mass = e._nominal["body_mass"].copy()
    nominal_platform = e._nominal["body_pos"][platform].copy()
    _, info = e.reset(seed=1)
    m = e.plant.model
    ratio = m.body_mass[1:] / nominal_mass[1:]
    assert np.all((ratio >= 0.8) & (ratio <= 1.2)) and not np.allclose(ratio, 1.0)
    s = m.body_pos[platform][2] / nominal_platform[2]
    assert 0.9 <= s <= 1.1 and s == pytest.approx(info["cable_scale"])
    first = m.body_mass.copy()
    e.reset(seed=2)
    assert not np.array_equal(first, m.body_mass)
    # the controller was rebuilt for the randomised model: task 1 still holds
    _, _, terminated, _, info = e.step(np.array([0.3, -0.3]))
    assert not terminated
    assert info["y_e_max_mm"] <= 0.5 and info["orientation_max_mrad"] <= 2.0
    with pytest.raises(ValueError):
        Randomisation(mass=0.7)


def test_bad_arguments_are_refused(env: SwingUpEnv) -> None:
    with pytest.raises(ValueError, match="reward"):
        SwingUpEnv(SHORT, reward="bogus")
    with pytest.raises(ValueError, match="agent_rate_hz"):
        SwingUpEnv(SHORT, agent_rate_hz=0.0)
    with pytest.raises(ValueError, match="q2_0_range"):
        SwingUpEnv(SHORT, q2_0_range=(0.2, 0.1))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.nan, 0.0]))


def test_clear_controller_gives_the_same_episode(env: SwingUpEnv) -> None:
    """The environment uses make_controller; the oracle implementation gives the same observations."""
    actions = np.random.default_rng(5).uniform(-1, 1, size=(6, 2))
    fast, _ = _rollout(env, 0, actions)
    clear, _ = _rollout(SwingUpEnv(SHORT, agent_rate_hz=20.0, impl="clear"), 0, actions)
    assert np.allclose(fast, clear, rtol=1e-6, atol=1e-7)


def test_import_workbench_registers_the_environment_lazily() -> None:
    """`import workbench` registers workbench/SwingUp-v0 without importing Gymnasium or the simulator,
    whichever of the two is imported first."""
    import subprocess
    import sys

    probe = ("import sys, workbench; "
             "heavy = [m for m in ('gymnasium', 'mujoco', 'numba', 'torch') if m in sys.modules]; "
             "assert not heavy, heavy; import gymnasium; spec = gymnasium.spec('workbench/SwingUp-v0'); "
             "assert spec.entry_point == 'workbench.sim.env:SwingUpEnv'; "
             "assert 'workbench.sim.env' not in sys.modules")
    subprocess.run([sys.executable, "-c", probe], check=True)
    after = ("import gymnasium, workbench; env = gymnasium.make('workbench/SwingUp-v0'); "
             "assert env.unwrapped.spec.id == 'workbench/SwingUp-v0'")
    subprocess.run([sys.executable, "-c", after], check=True)


def test_delay_holds_the_previous_action_for_the_drawn_delay() -> None:
    """Randomised actuation delay d: an agent step is d control steps of the previous action, then the new one
    (replayed by hand on the closed loop of an environment without delay: identical states)."""
    delayed = SwingUpEnv(SHORT, agent_rate_hz=20.0, randomisation=Randomisation(delay_ms=40.0))
    plain = SwingUpEnv(SHORT, agent_rate_hz=20.0)
    drawn = set()
    for seed in range(6):
        _, info = delayed.reset(seed=seed)
        d = round(info["delay_ms"])
        drawn.add(d)
        assert 0 <= d <= 40
        plain.reset(seed=seed)
        actions = [np.array([0.6, -0.4]), np.array([-0.3, 0.5])]
        previous = np.zeros(2)
        for a in actions:
            obs, *_ = delayed.step(a)
            if d:
                plain.loop.advance(d, ElbowSample(previous.copy()))
            plain.loop.advance(plain.hold_steps - d, ElbowSample(a.copy()))
            previous = a
            q, qdot = plain.loop.state()
            assert np.array_equal(obs, plain._observe()), (seed, d)
            assert np.array_equal(delayed.plant.data.qpos, q)
    assert len(drawn) > 1  # drawn per episode


# ------------------------------------------------------------------------------ a plant the controller does not know
MISMATCH = Randomisation(mass=0.2, cable=0.2, mismatch=True, payload_kg=0.3, friction_Nm=0.5, damping_Nms=0.5)


def test_a_mismatched_episode_is_the_sweeps_episode_on_the_drawn_plant() -> None:
    """With ``mismatch`` the environment runs exactly what a sweep runs on the drawn scenario: the
    simulated plant perturbed, the controller on the nominal model (the runner's own Episode)."""
    e = SwingUpEnv(SHORT, agent_rate_hz=20.0, randomisation=MISMATCH)
    actions = np.random.default_rng(5).uniform(-1, 1, size=(10, 2))
    obs, _ = e.reset(seed=3)
    drawn = {k: v for k, v in e.reset(seed=3)[1].items() if k in {p.key for p in PERTURBATION_KEYS}}
    assert set(drawn) == {"mass_scale", "cable_length_scale", "payload_mass_kg", "joint_friction_Nm",
                          "joint_damping_Nms"}
    seen = [obs]
    for a in actions:
        seen.append(e.step(a)[0])
    nominal = e._nominal_plant
    trace = Episode(SHORT.replace(**drawn), nominal, e._nominal_controller).run(Replay(actions, 20.0), "replay")
    k = np.arange(len(actions)) * e.hold_steps
    assert np.array_equal(np.array(seen)[:-1, :NV], trace.q[k].astype(np.float32))
    # the simulated plant is the perturbed one, the controller's the nominal one
    assert e.plant is not nominal and e.plant.model.body_mass[1:].sum() != pytest.approx(
        nominal.model.body_mass[1:].sum())
    assert np.array_equal(nominal.model.body_mass, e._nominal["body_mass"])


def test_mismatch_draws_stay_in_their_bounds_and_repeat_for_a_seed() -> None:
    r = Randomisation(mass=0.2, cable=0.1, noise_q=0.002, noise_qdot=0.02, delay_ms=10.0, mismatch=True,
                      payload_kg=0.3, friction_Nm=0.5, damping_Nms=0.5, torque_noise_Nm=0.4)
    bounds = {"mass_scale": (0.8, 1.2), "cable_length_scale": (0.9, 1.1), "payload_mass_kg": (0, 0.3),
              "joint_friction_Nm": (0, 0.5), "joint_damping_Nms": (0, 0.5), "sensor_noise_q_rad": (0, 0.002),
              "sensor_noise_qdot_rad_s": (0, 0.02), "torque_noise_Nm": (0, 0.4), "delay_ms": (0, 10)}
    draws = [r.scenario_draw(np.random.default_rng(s)) for s in range(50)]
    for d in draws:
        assert set(d) == set(bounds)
        assert all(bounds[k][0] <= v <= bounds[k][1] for k, v in d.items())
        assert float(d["delay_ms"]).is_integer()  # whole control steps
    assert draws[7] == r.scenario_draw(np.random.default_rng(7))
    assert Randomisation(mass=0.2).scenario_draw(np.random.default_rng(0)) == {}  # not a mismatch
    with pytest.raises(ValueError, match="payload_kg"):
        Randomisation(payload_kg=0.1)  # a perturbation the controller would know: refused
