"""Perturbations of the simulated plant: a model mismatch, measurement and actuation effects, a push.

The controller and the references keep the *nominal* model (``models/sam.xml``) while the plant
that is simulated differs as a scenario's perturbation keys say
(:data:`~workbench.scenario.PERTURBATION_KEYS`; the defaults are nominal).  This module builds
both halves, and the episode runner (:class:`~workbench.sim.runner.Episode`) and the closed
loop (:class:`~workbench.sim.closed_loop.ClosedLoop`) put them together:

* the simulated model (:func:`simulated_plant`: a copy of the nominal ``MjModel`` edited in
  memory, the same bodies and joints): ``payload_mass_kg`` (a point mass at the end-effector
  flange, merged into ``bracelet_link``'s inertia, :func:`add_point_mass`), ``mass_scale`` (the
  platform's and the arm links' masses and inertias, :func:`scale_masses`),
  ``cable_length_scale`` (:func:`scale_cable`, the environment's randomisation's formula),
  ``joint_damping_Nms`` and ``joint_friction_Nm`` (MuJoCo's ``dof_damping`` and
  ``dof_frictionloss`` on q4..q10);
* what the controller computes on (:class:`NominalModelController`: the measured state copied
  into data of the nominal model) and what it and the reference measure (:class:`Sensor`:
  ``sensor_noise_q_rad``, ``sensor_noise_qdot_rad_s``);
* what reaches the actuators (:class:`Actuation`: ``delay_ms``, ``torque_noise_Nm``) and the
  push on the platform (:class:`Push`: ``push_impulse_Ns``, ``push_time_s``,
  ``push_duration_s``, ``push_profile``), gathered per step by :class:`PlantEffects`.

The noise is seeded from ``scenario.seed`` (one stream for the sensor, one for the torques):
the same scenario gives the same episode, another seed another one.  Details and the choices
made (when the delayed commands start, where the payload sits): ``docs/perturbations.md``.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import mujoco
import numpy as np

from workbench.plant.model import ARM, NV, Plant
from workbench.scenario import PERTURBATION_KEYS, PerturbationKey, Scenario

__all__ = ["PERTURBATION_KEYS", "PerturbationKey", "MODEL_KEYS", "SENSOR_KEYS", "ACTUATION_KEYS", "PUSH_KEYS",
           "PAYLOAD_BODY", "PAYLOAD_SITE", "perturbs_model", "perturbs_sensor", "perturbs_actuation", "pushes",
           "perturb_model", "simulated_plant", "add_point_mass", "scale_masses", "scale_cable", "delay_steps",
           "Sensor", "Actuation", "Push", "PlantEffects", "NominalModelController"]

#: the keys that change the simulated model
MODEL_KEYS = ("payload_mass_kg", "mass_scale", "cable_length_scale", "joint_damping_Nms", "joint_friction_Nm")
#: the keys that change what is measured
SENSOR_KEYS = ("sensor_noise_q_rad", "sensor_noise_qdot_rad_s")
#: the keys that change what reaches the actuators
ACTUATION_KEYS = ("delay_ms", "torque_noise_Nm")
#: the push's keys (``push_impulse_Ns = 0``: no push, whatever the others)
PUSH_KEYS = ("push_impulse_Ns", "push_time_s", "push_duration_s", "push_profile")

#: the body the payload is fixed to, and the site where it sits (the flange: the end-effector's point)
PAYLOAD_BODY, PAYLOAD_SITE = "bracelet_link", "end_effector"
#: the bodies ``mass_scale`` scales: the platform and every link of the arm (not the cable)
SCALED_BODIES = ("platform", "base_link", "shoulder_link", "half_arm_1_link", "half_arm_2_link", "forearm_link",
                 "spherical_wrist_1_link", "spherical_wrist_2_link", "bracelet_link")
#: the rows of ``ctrl`` that hold the arm's torques (after the platform wrench F_x, F_y, tau_z)
ARM_CTRL = slice(3, NV)
#: the generators' stream numbers beside the seed: ``default_rng([seed, stream])``
SENSOR_STREAM, TORQUE_STREAM = 1, 2
#: steps of noise drawn at once (the draws are the same whatever the steps an ``advance`` takes)
NOISE_BLOCK = 1024


# --------------------------------------------------------------------------- which parts
def perturbs_model(scenario: Scenario) -> bool:
    """Whether the simulated model differs from the nominal one."""
    return (scenario.payload_mass_kg != 0.0 or scenario.mass_scale != 1.0 or scenario.cable_length_scale != 1.0
            or scenario.joint_damping_Nms != 0.0 or scenario.joint_friction_Nm != 0.0)


def perturbs_sensor(scenario: Scenario) -> bool:
    """Whether the measured state is noisy."""
    return scenario.sensor_noise_q_rad != 0.0 or scenario.sensor_noise_qdot_rad_s != 0.0


def perturbs_actuation(scenario: Scenario) -> bool:
    """Whether the applied controls differ from the computed ones (a delay of at least one step, noise)."""
    return delay_steps(scenario) > 0 or scenario.torque_noise_Nm != 0.0


def pushes(scenario: Scenario) -> bool:
    """Whether the platform is pushed."""
    return scenario.push_impulse_Ns != 0.0


def delay_steps(scenario: Scenario, dt: float = 1e-3) -> int:
    """``delay_ms`` in whole control steps of ``dt`` (nearest; halves up)."""
    return int(math.floor(scenario.delay_ms * 1e-3 / dt + 0.5))


# --------------------------------------------------------------------------- the simulated model
def add_point_mass(model: mujoco.MjModel, body: int, pos: np.ndarray, mass: float) -> None:
    """Merge a point mass ``mass`` at ``pos`` (``body``'s frame) into ``body``'s inertia, in place.

    The body's mass, centre of mass and principal inertia (``body_inertia``, ``body_iquat``)
    become those of the rigid union: the mass added, the centre of mass moved towards ``pos``,
    the inertia about the new centre by the parallel-axis theorem and re-diagonalised.  Call
    ``mj_setConst`` afterwards (:func:`perturb_model` does).
    """
    m0, c0 = float(model.body_mass[body]), model.body_ipos[body].copy()
    R0 = np.zeros(9)
    mujoco.mju_quat2Mat(R0, model.body_iquat[body])
    R0 = R0.reshape(3, 3)
    p = np.asarray(pos, dtype=float)
    M = m0 + mass
    c = (m0 * c0 + mass * p) / M

    def shift(r: np.ndarray) -> np.ndarray:  # a point mass's inertia about the origin of r, per kg
        return float(r @ r) * np.eye(3) - np.outer(r, r)

    inertia = R0 @ np.diag(model.body_inertia[body]) @ R0.T + m0 * shift(c0 - c) + mass * shift(p - c)
    values, vectors = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(vectors) < 0.0:  # a rotation, not a reflection
        vectors[:, 0] = -vectors[:, 0]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(vectors).reshape(9))
    model.body_mass[body] = M
    model.body_ipos[body] = c
    model.body_inertia[body] = values
    model.body_iquat[body] = quat


def scale_masses(model: mujoco.MjModel, bodies: list[int], scale: float) -> None:
    """Scale the mass and inertia of ``bodies`` by ``scale``, in place (centres of mass kept)."""
    for b in bodies:
        model.body_mass[b] *= scale
        model.body_inertia[b] *= scale


def scale_cable(model: mujoco.MjModel, scale: float) -> None:
    """Scale the cable's length by ``scale``, in place (on a nominal model: the length becomes ``scale`` times 1 m).

    The platform hangs ``scale`` times as far below the suspension point and the rod's centre of
    mass moves with it; the rod's mass is kept, its transverse inertia (``m L^2 / 12``) scales by
    ``scale^2``.  The formula of the Gymnasium environment's randomisation
    (:class:`~workbench.sim.env.SwingUpEnv`, which restores the nominal arrays and then rescales:
    it can call this).  Call ``mj_setConst`` afterwards.
    """
    c, p = model.body("cable").id, model.body("platform").id
    model.body_pos[p] = model.body_pos[p] * scale
    model.body_ipos[c] = model.body_ipos[c] * scale
    inertia = model.body_inertia[c].copy()
    inertia[:2] *= scale * scale
    model.body_inertia[c] = inertia


def perturb_model(model: mujoco.MjModel, scenario: Scenario) -> None:
    """Apply ``scenario``'s model perturbation (:data:`MODEL_KEYS`) to ``model`` (a nominal one), in place.

    In this order: the masses scaled, the payload added (not scaled), the cable rescaled, the
    arm joints' damping and friction added; then ``mj_setConst`` (the derived constants).
    """
    sc = scenario
    if sc.mass_scale != 1.0:
        scale_masses(model, [model.body(name).id for name in SCALED_BODIES], sc.mass_scale)
    if sc.payload_mass_kg != 0.0:
        site = model.site(PAYLOAD_SITE)
        body = model.body(PAYLOAD_BODY).id
        if int(site.bodyid[0]) != body:
            raise ValueError(f"site {PAYLOAD_SITE!r} is not on body {PAYLOAD_BODY!r}")
        add_point_mass(model, body, site.pos.copy(), sc.payload_mass_kg)
    if sc.cable_length_scale != 1.0:
        scale_cable(model, sc.cable_length_scale)
    model.dof_damping[ARM] += sc.joint_damping_Nms
    model.dof_frictionloss[ARM] += sc.joint_friction_Nm
    mujoco.mj_setConst(model, mujoco.MjData(model))


def simulated_plant(nominal: Plant, scenario: Scenario) -> Plant:
    """The plant to simulate for ``scenario``: ``nominal`` itself where the model is not perturbed,
    else a new :class:`Plant` on a perturbed copy of its model (``nominal`` untouched)."""
    if not perturbs_model(scenario):
        return nominal
    model = copy.deepcopy(nominal.model)
    perturb_model(model, scenario)
    return Plant(model, nominal.platform_limits, None)


# --------------------------------------------------------------------------- measurement and actuation
class _Noise:
    """``N(0, std^2)`` rows, one per control step, from ``default_rng([seed, stream])``; row ``k`` is the
    same whatever order the rows are asked for in (drawn in blocks of :data:`NOISE_BLOCK`)."""

    def __init__(self, std: np.ndarray, seed: int, stream: int) -> None:
        self.std = np.asarray(std, dtype=float)
        self.seed, self.stream = int(seed), int(stream)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng([self.seed, self.stream])
        self._next = 0  # the next block the generator gives
        self._block, self._rows = -1, np.zeros((NOISE_BLOCK, self.std.size))

    def row(self, k: int) -> np.ndarray:
        """The noise of step ``k`` (a view; valid until another block is drawn)."""
        b = k // NOISE_BLOCK
        if b != self._block:
            if b < self._next:  # behind the generator: start it again
                self.reset()
            while self._next <= b:
                draw = self._rng.standard_normal((NOISE_BLOCK, self.std.size))
                self._next += 1
            self._rows = draw * self.std
            self._block = b
        return self._rows[k - b * NOISE_BLOCK]


class Sensor:
    """The measured state: ``q + n_q``, ``qdot + n_qdot``, Gaussian noise drawn per step and joint.

    :meth:`measure` writes the measurement of step ``k`` into ``q`` and ``qdot`` (fixed arrays):
    the controller (:class:`NominalModelController`) and the reference both read it, so they see
    the same noisy state.  Stream :data:`SENSOR_STREAM` of ``seed``.
    """

    def __init__(self, std_q: float, std_qdot: float, seed: int) -> None:
        self.std_q, self.std_qdot = float(std_q), float(std_qdot)
        self._noise = _Noise(np.concatenate([np.full(NV, self.std_q), np.full(NV, self.std_qdot)]), seed,
                             SENSOR_STREAM)
        self.q, self.qdot = np.zeros(NV), np.zeros(NV)

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> Sensor | None:
        """The scenario's sensor, or ``None`` where it measures exactly."""
        if not perturbs_sensor(scenario):
            return None
        return cls(scenario.sensor_noise_q_rad, scenario.sensor_noise_qdot_rad_s, scenario.seed)

    def reset(self) -> None:
        """Start the noise again (an episode's start)."""
        self._noise.reset()

    def measure(self, k: int, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """The measurement of step ``k``'s state ``(qpos, qvel)`` into ``q``, ``qdot``."""
        n = self._noise.row(k)
        np.add(qpos, n[:NV], out=self.q)
        np.add(qvel, n[NV:], out=self.qdot)


class Actuation:
    """What reaches the actuators: the command computed ``delay`` steps earlier, plus torque noise.

    A FIFO of actuator controls: the command computed at step ``k`` is applied at step
    ``k + delay``; before the first one arrives (steps ``0 .. delay - 1``) the first computed
    command is applied (at rest with task 1 satisfied: the command that holds the initial state).
    Then ``N(0, torque_noise^2)`` is added to each of the seven arm torques (stream
    :data:`TORQUE_STREAM` of ``seed``); MuJoCo's force ranges saturate the sum (Kinova's limits).
    """

    def __init__(self, delay: int, torque_noise: float, seed: int, nu: int = NV) -> None:
        if delay < 0:
            raise ValueError(f"delay = {delay!r}: must be >= 0 steps")
        self.delay, self.torque_noise = int(delay), float(torque_noise)
        self._fifo = np.zeros((self.delay + 1, nu))
        self._primed = False
        n_arm = len(range(nu)[ARM_CTRL])
        self._noise = _Noise(np.full(n_arm, self.torque_noise), seed, TORQUE_STREAM) if torque_noise else None

    @classmethod
    def for_scenario(cls, scenario: Scenario, dt: float = 1e-3) -> Actuation:
        return cls(delay_steps(scenario, dt), scenario.torque_noise_Nm, scenario.seed)

    def reset(self) -> None:
        """An episode's start: the FIFO empty, the noise started again."""
        self._primed = False
        if self._noise is not None:
            self._noise.reset()

    def apply(self, k: int, computed: np.ndarray, ctrl: np.ndarray) -> None:
        """Write into ``ctrl`` what is applied at step ``k``, given the command ``computed`` at step ``k``."""
        if self.delay:
            fifo, n = self._fifo, self.delay + 1
            if not self._primed:
                fifo[:] = computed
                self._primed = True
            fifo[k % n] = computed
            ctrl[:] = fifo[(k + 1) % n]  # computed at k - delay (or the first, before it arrives)
        else:
            ctrl[:] = computed
        if self._noise is not None:
            ctrl[ARM_CTRL] += self._noise.row(k)


class Push:
    """A horizontal force on the platform along world x, applied through ``xfrc_applied``.

    It starts at step ``round(push_time_s / dt)`` and lasts ``max(1, round(push_duration_s / dt))``
    steps; the force of each step (held over it, as MuJoCo's integrator holds it) follows the
    profile -- ``pulse``: constant; ``gust``: ``1 - cos(2 pi s)`` at the step's midpoint ``s`` --
    scaled so that the forces times ``dt`` sum to ``push_impulse_Ns`` exactly.  Applied at the
    platform body's centre of mass, its centre (no moment about it).
    """

    def __init__(self, impulse: float, time_s: float, duration_s: float, profile: str, dt: float, body: int) -> None:
        self.impulse, self.body, self.dt = float(impulse), int(body), float(dt)
        self.k0 = int(math.floor(time_s / dt + 0.5))
        n = max(1, int(math.floor(duration_s / dt + 0.5)))
        if profile == "pulse":
            w = np.ones(n)
        elif profile == "gust":
            w = 1.0 - np.cos(2.0 * math.pi * (np.arange(n) + 0.5) / n)
        else:
            raise ValueError(f"push profile {profile!r}: expected pulse or gust")
        self.forces = self.impulse * w / (float(w.sum()) * dt)

    @classmethod
    def for_scenario(cls, scenario: Scenario, plant: Plant) -> Push | None:
        """The scenario's push on ``plant``'s platform, or ``None`` where there is none."""
        if not pushes(scenario):
            return None
        return cls(scenario.push_impulse_Ns, scenario.push_time_s, scenario.push_duration_s, scenario.push_profile,
                   plant.dt, plant.model.body("platform").id)

    def force(self, k: int) -> float:
        """The force along x during step ``k`` [N]."""
        i = k - self.k0
        return float(self.forces[i]) if 0 <= i < len(self.forces) else 0.0

    def apply(self, k: int, xfrc_applied: np.ndarray) -> None:
        """Set the platform's applied force for step ``k``."""
        xfrc_applied[self.body, 0] = self.force(k)


class PlantEffects:
    """A perturbed episode's per-step effects: measurement, actuation, push (:meth:`ClosedLoop.advance`).

    The closed loop calls :meth:`reset` at an episode's start, :meth:`begin` when an ``advance``
    starts, :meth:`actuate` between ``mj_step1`` and ``mj_step2`` and :meth:`finish` after
    ``mj_step2``; ``k`` counts the steps taken.
    """

    def __init__(self, sensor: Sensor | None, actuation: Actuation, push: Push | None) -> None:
        self.sensor, self.actuation, self.push = sensor, actuation, push
        self.k = 0

    @classmethod
    def for_scenario(cls, scenario: Scenario, plant: Plant) -> PlantEffects | None:
        """The effects of ``scenario`` on ``plant`` (the simulated one), or ``None`` where it has none."""
        if not (perturbs_sensor(scenario) or perturbs_actuation(scenario) or pushes(scenario)):
            return None
        return cls(Sensor.for_scenario(scenario), Actuation.for_scenario(scenario, plant.dt),
                   Push.for_scenario(scenario, plant))

    def reset(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """An episode's start at ``(qpos, qvel)``: step 0, its measurement."""
        self.k = 0
        self.actuation.reset()
        if self.sensor is not None:
            self.sensor.reset()
        self.begin(0, qpos, qvel)

    def begin(self, k: int, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Before step ``k``: measure the state (which may have been set from outside since)."""
        self.k = k
        if self.sensor is not None:
            self.sensor.measure(k, qpos, qvel)

    def actuate(self, computed: np.ndarray, ctrl: np.ndarray, xfrc_applied: np.ndarray) -> None:
        """The controls and the push of the current step, from the command ``computed`` for it."""
        self.actuation.apply(self.k, computed, ctrl)
        if self.push is not None:
            self.push.apply(self.k, xfrc_applied)

    def finish(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """After the step: the next one's measurement."""
        self.k += 1
        if self.sensor is not None:
            self.sensor.measure(self.k, qpos, qvel)


# --------------------------------------------------------------------------- the controller's view
class NominalModelController:
    """A controller that computes on its nominal model whatever plant the simulation runs.

    The compiled controller reads the dynamics from the ``MjData`` it is given (MuJoCo's
    position stage of the model that is simulated), so a perturbed simulation would hand it the
    true masses.  This wrapper copies the state -- or, with a ``sensor``, the sensor's current
    measurement -- into data of the controller's own plant (the nominal one), runs MuJoCo's
    position stage there, and computes the control from that: the controller's ``g``, ``M``,
    ``Lambda`` and ``mu`` are the nominal ones, the simulated plant the perturbed one.
    Everything else is the wrapped controller's.
    """

    #: no compiled step of its own: the closed loop calls :meth:`compute_ctrl` (which copies the state first)
    kernel_call = None

    def __init__(self, controller: Any, sensor: Sensor | None = None) -> None:
        self.inner = controller
        self.sensor = sensor
        self._model = controller.plant.model
        self._data = mujoco.MjData(self._model)
        self._fwd = mujoco.mj_fwdPosition

    def _nominal(self, d: Any) -> Any:
        dn, s = self._data, self.sensor
        if s is None:
            dn.qpos[:] = d.qpos
            dn.qvel[:] = d.qvel
        else:
            dn.qpos[:] = s.q
            dn.qvel[:] = s.qdot
        dn.time = d.time
        self._fwd(self._model, dn)
        return dn

    def compute_ctrl(self, d: Any, ref: Any, ctrl: np.ndarray) -> Any:
        return self.inner.compute_ctrl(self._nominal(d), ref, ctrl)

    def compute(self, d: Any, ref: Any) -> Any:
        return self.inner.compute(self._nominal(d), ref)

    def reset(self) -> None:
        self.inner.reset()

    def actuator_controls(self, out: Any) -> np.ndarray:
        return self.inner.actuator_controls(out)

    def __getattr__(self, name: str) -> Any:  # settings and analysis queries: the wrapped controller's
        if name in ("inner", "sensor", "_model", "_data", "_fwd"):  # not set yet (copy, pickle)
            raise AttributeError(name)
        return getattr(self.inner, name)
