"""The Gymnasium environment ``workbench/SwingUp-v0`` (paper section 4) on the shared plant and controller.

* observation: ``[q, qdot]`` (20 values, the paper's ``q1..q10`` and their rates), float32, in
  ``|q| <= 2 pi``, ``|qdot| <= 100`` rad/s (the divergence speed; clipped there);
* action: ``[q5_ref, q7_ref]`` in ``[-1, 1]`` rad, shaped by the workbench's limiter (scenario
  bounds and rate limit) exactly as for any reference in :meth:`workbench.sim.runner.Episode.run`;
* the controller runs at 1 kHz underneath, stepped by the same stepper as the episode runner's
  (:meth:`~workbench.sim.closed_loop.ClosedLoop.advance`, with the controller of
  :func:`~workbench.control.factory.make_controller`); the agent acts at ``agent_rate_hz``
  (default 5 Hz) and its action is held in between (zero-order hold);
* reward ``paper`` (default): ``exp(-5 |q2 - 1|)`` of the state at the end of the agent step;
  ``energy``: that term plus ``energy_weight`` times the rise, over the agent step, of the
  swing's *equivalent amplitude* ``A = arccos(cos(q2 - q2_eq) - q2dot^2 / (2 w^2))`` (the
  amplitude of a pendulum of the swing's small-oscillation frequency ``w`` with the same
  ``q2, q2dot``), minus ``task1_weight`` times the agent step's worst task-1 error relative to
  its goal (``max(y_e / 0.5 mm, orientation / 2 mrad, yaw / 2 mrad)``, capped at 20).  Summed
  over an episode the rise telescopes to ``A(end) - A(0)``, so it pays for pumping the swing
  up, not for leaning; the task-1 term keeps the commands smooth enough for the platform's
  and the wrist's limited torques (chattering commands saturate them and task 1 is lost);
* episodes of ``scenario.duration_s`` (15 s) from rest with task 1 satisfied at ``q2_0``
  (:func:`~workbench.plant.equilibrium.consistent_configuration`, as ``Episode.initial_state``);
  the scenario's ``q2_0`` (the paper trains from 0.1), a range sampled per episode, or
  ``reset(options={"q2_0": x})``;
* a singular hierarchy (``cond(J_bar)`` past the limit) or a diverged state terminates the
  episode (``info["status"]`` says which), the time limit truncates it;
* optional domain randomisation (:class:`Randomisation`): body masses and inertias, cable
  length, Gaussian sensor noise on the observation, actuation delay;
* the seed: ``reset(seed=...)``, or on the first reset without one ``scenario.seed``, seeds the
  generator of the drawn initial angles, the randomisation and the noise.

Why 5 Hz by default: the swing's period is about 2.5 s, so 5 Hz gives ~12 decisions per
period, enough to pump in phase (the optimum reverses the elbows twice a period); the shaping's
acceleration bound (10 rad/s^2) lets a command held for 200 ms move the elbow up to 0.2 rad
from rest, four times what 100 ms allows, so an exploring agent's actions move the swing (at
10 Hz under that bound, random actions barely do, and learning is slower); and 75 decisions per
15 s episode keep the credit-assignment horizon (``gamma = 0.99`` looks ~20 s ahead, past the
episode) and the gradient-step budget of one update per decision affordable.

Registered as ``workbench/SwingUp-v0`` by ``import workbench`` (which imports neither Gymnasium
nor this module: the registration waits for Gymnasium's import, see :mod:`workbench`):
``import workbench, gymnasium; gymnasium.make("workbench/SwingUp-v0", reward="energy")``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from workbench.control.factory import make_controller
from workbench.errors import UsageError
from workbench.plant.equilibrium import consistent_configuration, hanging_equilibrium
from workbench.plant.model import NV, Q2, Plant, PlatformLimits
from workbench.plant.perturbation import scale_cable
from workbench.references.protocol import ElbowSample
from workbench.references.shaping import FastReferenceLimiter, ReferenceShaper
from workbench.scenario import Scenario
from workbench.sim.closed_loop import ClosedLoop
from workbench.sim.env_config import (
    DEFAULT_AGENT_RATE_HZ,
    DEFAULT_ENERGY_WEIGHT,
    DEFAULT_TASK1_WEIGHT,
    ENV_ID,
    REWARDS,
    TASK1_GOALS,
    TASK1_PENALTY_CAP,
    Randomisation,
    register,
)
from workbench.sim.observation import OBS_HIGH, observation


def paper_reward(q2: float) -> float:
    """``exp(-5 |q2 - 1|)`` (paper section 4): favours ``q2`` close to 1 rad."""
    return math.exp(-5.0 * abs(q2 - 1.0))


def equivalent_amplitude(theta: float, theta_dot: float, omega: float) -> float:
    """Amplitude of a pendulum of small-oscillation frequency ``omega`` passing ``theta`` at ``theta_dot``.

    From its energy per ``m g l``: ``1 - cos A = 1 - cos theta + theta_dot^2 / (2 omega^2)``;
    capped at pi (a swing over the top).
    """
    c = math.cos(theta) - theta_dot * theta_dot / (2.0 * omega * omega)
    return math.acos(min(1.0, max(-1.0, c)))


def swing_omega(plant: Plant, task1: Any, q_eq: np.ndarray, h: float = 1e-5) -> float:
    """Small-oscillation frequency of the swing: ``sqrt((dg2/dq2) / M22)`` along task-consistent states.

    Agrees with the closed loop's linearised swing mode (``workbench.analysis.linearise``).
    """
    q2 = float(q_eq[Q2])

    def g2(x: float) -> float:
        return float(plant.gravity(consistent_configuration(plant, task1, x))[Q2])

    k = (g2(q2 + h) - g2(q2 - h)) / (2.0 * h)
    m22 = float(plant.mass_matrix_at(q_eq)[Q2, Q2])
    return math.sqrt(max(k, 1e-9) / m22)


class SwingUpEnv(gym.Env):
    """Swing-up of the suspended aerial manipulator by the elbow references (see the module docstring).

    Parameters
    ----------
    scenario: initial angle, horizon, swing-axis mode, reference bounds and rate limit.
    reward: ``paper`` or ``energy``.
    agent_rate_hz: how often the agent acts (the controller always runs at 1 kHz).
    q2_0_range: if given, each episode's ``q2_0`` is drawn uniformly from it.
    energy_weight: weight of the equivalent-amplitude rise in the ``energy`` reward [1/rad].
    task1_weight: weight of the normalised task-1 error in the ``energy`` reward.
    randomisation: optional :class:`Randomisation`.
    impl: passed to :func:`~workbench.control.factory.make_controller` (e.g. ``"clear"`` for the
        oracle implementation); ``None``: the factory's default.
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | None = None, reward: str = "paper",
                 agent_rate_hz: float = DEFAULT_AGENT_RATE_HZ, q2_0_range: tuple[float, float] | None = None,
                 energy_weight: float = DEFAULT_ENERGY_WEIGHT, task1_weight: float = DEFAULT_TASK1_WEIGHT,
                 randomisation: Randomisation | None = None, impl: str | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__()
        if reward not in REWARDS:
            raise UsageError(f"reward {reward!r}: allowed values are {', '.join(REWARDS)}")
        if not 0.0 < agent_rate_hz <= 1000.0:
            raise UsageError(f"agent_rate_hz = {agent_rate_hz!r}: allowed range is (0, 1000] Hz")
        if q2_0_range is not None:
            lo, hi = (float(x) for x in q2_0_range)
            if not -1.5 <= lo <= hi <= 1.5:
                raise UsageError(f"q2_0_range = {q2_0_range!r}: need -1.5 <= lo <= hi <= 1.5 rad")
            q2_0_range = (lo, hi)
        if render_mode is not None:
            raise UsageError(f"render_mode {render_mode!r}: this environment does not render")
        self.scenario = scenario or Scenario()
        self.reward_name = reward
        self.agent_rate_hz = float(agent_rate_hz)
        self.q2_0_range = q2_0_range
        self.energy_weight = float(energy_weight)
        self.task1_weight = float(task1_weight)
        self.randomisation = randomisation or Randomisation()
        self.render_mode = render_mode
        self.impl = impl

        sc = self.scenario
        self.plant = Plant.load(platform_limits=PlatformLimits(sc.platform_force_N, sc.platform_torque_Nm))
        m = self.plant.model
        self._nominal = {k: getattr(m, k).copy() for k in ("body_mass", "body_inertia", "body_pos", "body_ipos")}
        self._build_controller()
        #: the nominal plant and controller a mismatched episode's simulated plant differs from
        self._nominal_plant, self._nominal_controller = self.plant, self.controller
        self._obs_std = (self.randomisation.noise_q, self.randomisation.noise_qdot)  # the observation's noise
        self.dt = self.plant.dt
        self.hold_steps = max(1, int(round(1.0 / (self.agent_rate_hz * self.dt))))
        self.n_steps = int(round(sc.duration_s / self.dt))

        self.observation_space = spaces.Box(-OBS_HIGH, OBS_HIGH, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._obs = np.zeros(2 * NV, dtype=np.float32)
        self._delay = 0  # this episode's actuation delay [control steps]
        self._held = np.zeros(2)

    # the episode's state lives in the stepper
    @property
    def limiter(self) -> ReferenceShaper | FastReferenceLimiter | None:
        """The reference limiter of the current episode (``None`` before the first :meth:`reset`)."""
        return self.loop.limiter

    @property
    def k(self) -> int:
        """Control steps taken in the current episode."""
        return self.loop.k

    @property
    def status(self) -> str:
        """``ok``, ``diverged`` or ``singular``."""
        return self.loop.status

    @property
    def peak_q2(self) -> float:
        """Peak ``|q2|`` so far in the current episode [rad]."""
        return self.loop.peak_q2

    # ------------------------------------------------------------------ set-up
    def _build_controller(self) -> None:
        """Controller, closed loop, hanging equilibrium and swing frequency for the current model."""
        options = {} if self.impl is None else {"impl": self.impl}
        self.controller = make_controller(self.plant, mode=self.scenario.mode, name=self.scenario.controller, **options)
        self.q_eq = hanging_equilibrium(self.plant, self.controller.task1)
        self.loop = ClosedLoop(self.plant, self.controller, self.scenario)
        self.q2_eq = float(self.q_eq[Q2])
        self.omega = swing_omega(self.plant, self.controller.task1, self.q_eq)

    def _randomise_dynamics(self) -> dict[str, float]:
        """Rescale masses/inertias and the cable length from the nominal model; rebuild the controller."""
        import mujoco

        r, m, rng = self.randomisation, self.plant.model, self.np_random
        for key, value in self._nominal.items():
            getattr(m, key)[:] = value
        drawn: dict[str, float] = {}
        if r.mass > 0.0:
            scale = rng.uniform(1.0 - r.mass, 1.0 + r.mass, size=m.nbody)
            scale[0] = 1.0
            m.body_mass[:] = self._nominal["body_mass"] * scale
            m.body_inertia[:] = self._nominal["body_inertia"] * scale[:, None]
            drawn["mass_scale_min"], drawn["mass_scale_max"] = float(scale[1:].min()), float(scale[1:].max())
        if r.cable > 0.0:
            s = float(rng.uniform(1.0 - r.cable, 1.0 + r.cable))
            scale_cable(m, s)  # on the nominal arrays restored above
            drawn["cable_scale"] = s
        mujoco.mj_setConst(m, self.plant.data)
        self._build_controller()
        return drawn

    def _mismatched_plant(self) -> dict[str, float]:
        """Draw this episode's perturbation (:meth:`Randomisation.scenario_draw`) and simulate the plant it
        makes, the controller keeping the nominal model: the episode runner's own construction
        (:class:`~workbench.sim.runner.Episode`, as in a sweep).  Returns the drawn keys."""
        from workbench.sim.runner import Episode

        drawn = self.randomisation.scenario_draw(self.np_random)
        sc = self.scenario.replace(**drawn, seed=int(self.np_random.integers(2**31 - 1)))
        ep = Episode(sc, plant=self._nominal_plant, controller=self._nominal_controller)
        self.plant, self.controller, self.loop = ep.plant, ep.controller, ep.loop
        self.q_eq = ep.q_eq
        self.q2_eq = float(self.q_eq[Q2])
        self.omega = swing_omega(self.plant, self.controller.task1, self.q_eq)
        self._obs_std = (drawn.get("sensor_noise_q_rad", 0.0), drawn.get("sensor_noise_qdot_rad_s", 0.0))
        return drawn

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start at rest with task 1 satisfied; ``options={"q2_0": x}`` overrides the initial angle.

        ``seed`` seeds the generator of the drawn initial angles, randomisation and noise; the
        first reset without one uses ``scenario.seed`` (so an environment is reproducible by
        default; Gymnasium would draw from the OS), later ones go on with the generator.
        """
        if seed is None and self._np_random is None:
            seed = self.scenario.seed
        super().reset(seed=seed)
        if self.randomisation.mismatch:
            drawn = self._mismatched_plant()
        else:
            drawn = self._randomise_dynamics() if self.randomisation.dynamics else {}
        self._delay = 0
        if self.randomisation.delay_ms > 0.0 and not self.randomisation.mismatch:
            top = int(round(self.randomisation.delay_ms * 1e-3 / self.dt))
            self._delay = int(self.np_random.integers(0, top + 1))
            drawn["delay_ms"] = self._delay * self.dt * 1e3
        self._held = np.zeros(2)  # the action in force (the limiter starts at the home pose, 0 rad)
        if options and options.get("q2_0") is not None:
            q2_0 = float(options["q2_0"])
        elif self.q2_0_range is not None:
            q2_0 = float(self.np_random.uniform(*self.q2_0_range))
        else:
            q2_0 = self.scenario.q2_0
        q0 = consistent_configuration(self.plant, self.controller.task1, q2_0)
        self.loop.reset(q0)
        self.amplitude = self._amplitude(self.plant.data.qpos, self.plant.data.qvel)
        self._obs = self._observe()
        info = {"q2_0": q2_0, "status": "ok", "amplitude": self.amplitude, **drawn}
        return self._obs.copy(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Hold ``action`` for one agent period of 1 kHz control steps."""
        if self.limiter is None:
            raise RuntimeError("call reset() before step()")
        if self.status != "ok" or self.k >= self.n_steps:
            raise RuntimeError("the episode has ended; call reset()")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise UsageError(f"action {action!r}: expected two finite numbers (q5_ref, q7_ref)")
        loop = self.loop
        steps = min(self.hold_steps, self.n_steps - loop.k)
        e1_max = np.zeros(3)
        late = min(self._delay, steps)
        if late:  # the delayed action: the previous one holds until it arrives
            loop.advance(late, ElbowSample(self._held.copy()))
            e1_max = loop.e1_max
        if steps > late and loop.status == "ok":
            loop.advance(steps - late, ElbowSample(a.copy()))
            e1_max = np.maximum(e1_max, loop.e1_max)  # over this agent step [m, rad, rad]
        self._held = a.copy()
        terminated = loop.status != "ok"
        if terminated:
            reward = 0.0  # the state is no longer trusted; the lost future reward is the penalty
        else:
            self._obs = self._observe()
            reward = self._reward(1e3 * e1_max)
        truncated = not terminated and self.k >= self.n_steps
        info = {"status": self.status, "t": self.k * self.dt, "peak_q2": self.peak_q2, "amplitude": self.amplitude,
                "y_e_max_mm": float(1e3 * e1_max[0]), "orientation_max_mrad": float(1e3 * e1_max[1]),
                "yaw_max_mrad": float(1e3 * e1_max[2])}
        return self._obs.copy(), float(reward), terminated, truncated, info

    # ------------------------------------------------------------------ helpers
    def _amplitude(self, q: np.ndarray, qdot: np.ndarray) -> float:
        return equivalent_amplitude(float(q[Q2]) - self.q2_eq, float(qdot[Q2]), self.omega)

    def _observe(self) -> np.ndarray:
        d = self.plant.data
        noise_q, noise_qdot = self._obs_std
        noise = None
        if noise_q > 0.0 or noise_qdot > 0.0:
            std = np.concatenate([np.full(NV, noise_q), np.full(NV, noise_qdot)])
            noise = std * self.np_random.standard_normal(2 * NV)
        return observation(d.qpos, d.qvel, noise)

    def _reward(self, e1_max: np.ndarray) -> float:
        """The reward of the agent step just taken; ``e1_max``: its task-1 error maxima [mm, mrad, mrad]."""
        d = self.plant.data
        r = paper_reward(float(d.qpos[Q2]))
        amplitude = self._amplitude(d.qpos, d.qvel)
        if self.reward_name == "energy":
            r += self.energy_weight * (amplitude - self.amplitude)
            excess = min(float(np.max(e1_max / np.asarray(TASK1_GOALS))), TASK1_PENALTY_CAP)
            r -= self.task1_weight * excess
        self.amplitude = amplitude
        return r

    def config(self) -> dict[str, Any]:
        """The settings that define this environment (for training metadata)."""
        return {"id": ENV_ID, "scenario": self.scenario.to_dict(), "reward": self.reward_name,
                "controller": f"{type(self.controller).__module__}.{type(self.controller).__name__}",
                "agent_rate_hz": self.agent_rate_hz, "hold_steps": self.hold_steps,
                "q2_0_range": list(self.q2_0_range) if self.q2_0_range else None,
                "energy_weight": self.energy_weight, "task1_weight": self.task1_weight,
                "randomisation": self.randomisation.to_dict(),
                "swing_omega_rad_s": self.omega, "q2_eq_rad": self.q2_eq}


register()  # idempotent: for code that imports this module directly

__all__ = ["ENV_ID", "OBS_HIGH", "observation", "REWARDS", "DEFAULT_AGENT_RATE_HZ", "DEFAULT_ENERGY_WEIGHT",
           "DEFAULT_TASK1_WEIGHT", "TASK1_GOALS", "TASK1_PENALTY_CAP", "SwingUpEnv", "Randomisation",
           "paper_reward", "equivalent_amplitude", "swing_omega", "register"]
