"""The Gymnasium environment's settings: its id, rewards, default weights, goals and randomisation.

Importable without the simulator (no MuJoCo, Gymnasium or numba), so that a command line can
show these defaults in ``--help`` quickly; :mod:`workbench.sim.env` is the environment itself.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from workbench.errors import UsageError

ENV_ID = "workbench/SwingUp-v0"
REWARDS = ("paper", "energy")
DEFAULT_AGENT_RATE_HZ = 5.0
DEFAULT_ENERGY_WEIGHT = 10.0
DEFAULT_TASK1_WEIGHT = 0.2
#: task-1 error goals (y_e [mm], orientation [mrad], yaw [mrad]) that normalise the task-1 penalty
TASK1_GOALS = (0.5, 2.0, 2.0)
TASK1_PENALTY_CAP = 20.0


@dataclass(frozen=True)
class Randomisation:
    """Domain randomisation, drawn per episode from the environment's seeded generator.

    Two kinds (``mismatch``):

    * ``mismatch=False`` (the model itself randomised, the controller rebuilt on it, so it knows
      the draw): ``mass``: each body's mass and inertia scaled by ``U(1 - mass, 1 + mass)``;
      ``cable``: the cable length (platform offset, cable centre of mass and inertia) scaled by
      ``U(1 - cable, 1 + cable)``; ``noise_q`` [rad], ``noise_qdot`` [rad/s]: standard deviations
      of Gaussian noise added to the observation (the reward uses the true state); ``delay_ms``:
      the delay of the agent's action, drawn per episode from the whole control steps in
      ``[0, delay_ms]`` (the previous action is held meanwhile).
    * ``mismatch=True`` (the sweep's perturbations, ``docs/perturbations.md``: the simulated plant
      differs and the controller keeps the nominal model): per episode a scenario with
      ``mass_scale`` ~ ``U(1 - mass, 1 + mass)``, ``cable_length_scale`` ~ ``U(1 - cable, 1 + cable)``,
      ``payload_mass_kg`` ~ ``U(0, payload_kg)``, ``joint_friction_Nm`` ~ ``U(0, friction_Nm)``,
      ``joint_damping_Nms`` ~ ``U(0, damping_Nms)``, ``sensor_noise_q_rad`` ~ ``U(0, noise_q)`` and
      ``sensor_noise_qdot_rad_s`` ~ ``U(0, noise_qdot)`` (the controller and the agent both measure
      through it), ``torque_noise_Nm`` ~ ``U(0, torque_noise_Nm)``, ``delay_ms`` (the actuation's)
      a whole number of ms in ``[0, delay_ms]``; each key only where its bound is not 0.
    """

    mass: float = 0.0
    cable: float = 0.0
    noise_q: float = 0.0
    noise_qdot: float = 0.0
    delay_ms: float = 0.0
    mismatch: bool = False
    payload_kg: float = 0.0
    friction_Nm: float = 0.0
    damping_Nms: float = 0.0
    torque_noise_Nm: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass", "cable"):
            v = getattr(self, name)
            if not 0.0 <= v < 0.5:
                raise UsageError(f"randomisation {name} = {v!r}: allowed range is [0, 0.5)")
        for name in ("noise_q", "noise_qdot"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise UsageError(f"randomisation {name} = {v!r}: allowed range is [0, 1]")
        if not 0.0 <= self.delay_ms <= 200.0:
            raise UsageError(f"randomisation delay_ms = {self.delay_ms!r}: allowed range is [0, 200] ms")
        for name, top in (("payload_kg", 5.0), ("friction_Nm", 10.0), ("damping_Nms", 10.0),
                          ("torque_noise_Nm", 10.0)):
            v = getattr(self, name)
            if not 0.0 <= v <= top:
                raise UsageError(f"randomisation {name} = {v!r}: allowed range is [0, {top:g}]")
            if v and not self.mismatch:
                raise UsageError(f"randomisation {name} = {v!r}: only with mismatch (a perturbation the controller "
                                 "does not know)")

    @property
    def dynamics(self) -> bool:
        """Whether the model is randomised in place (``mismatch=False``)."""
        return not self.mismatch and (self.mass > 0.0 or self.cable > 0.0)

    def scenario_draw(self, rng: Any) -> dict[str, float]:
        """The perturbation keys of one episode (``mismatch=True``), drawn from ``rng``; ``{}`` otherwise."""
        if not self.mismatch:
            return {}
        out: dict[str, float] = {}
        for key, bound, lo in (("mass_scale", self.mass, 1.0), ("cable_length_scale", self.cable, 1.0)):
            if bound > 0.0:
                out[key] = float(rng.uniform(lo - bound, lo + bound))
        for key, bound in (("payload_mass_kg", self.payload_kg), ("joint_friction_Nm", self.friction_Nm),
                           ("joint_damping_Nms", self.damping_Nms), ("sensor_noise_q_rad", self.noise_q),
                           ("sensor_noise_qdot_rad_s", self.noise_qdot), ("torque_noise_Nm", self.torque_noise_Nm)):
            if bound > 0.0:
                out[key] = float(rng.uniform(0.0, bound))
        if self.delay_ms > 0.0:
            out["delay_ms"] = float(rng.integers(0, int(math.floor(self.delay_ms)) + 1))
        return out

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def register() -> None:
    """Register ``workbench/SwingUp-v0`` with Gymnasium (idempotent; the environment's module loads at ``make``)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="workbench.sim.env:SwingUpEnv")


__all__ = ["register", "ENV_ID", "REWARDS", "DEFAULT_AGENT_RATE_HZ", "DEFAULT_ENERGY_WEIGHT", "DEFAULT_TASK1_WEIGHT",
           "TASK1_GOALS", "TASK1_PENALTY_CAP", "Randomisation"]
