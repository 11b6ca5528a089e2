"""The Gymnasium environment's settings: its id, rewards, default weights, goals and randomisation.

Importable without the simulator (no MuJoCo, Gymnasium or numba), so that a command line can
show these defaults in ``--help`` quickly; :mod:`workbench.sim.env` is the environment itself.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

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

    ``mass``: each body's mass and inertia scaled by ``U(1 - mass, 1 + mass)``; ``cable``: the
    cable length (platform offset, cable centre of mass and inertia) scaled by
    ``U(1 - cable, 1 + cable)``; ``noise_q`` [rad], ``noise_qdot`` [rad/s]: standard deviations
    of Gaussian noise added to the observation (the reward uses the true state); ``delay_ms``:
    the actuation delay, drawn per episode from the whole control steps in ``[0, delay_ms]``:
    each new action reaches the reference shaping that many milliseconds after the agent chose
    it (the previous action is held meanwhile).
    """

    mass: float = 0.0
    cable: float = 0.0
    noise_q: float = 0.0
    noise_qdot: float = 0.0
    delay_ms: float = 0.0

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

    @property
    def dynamics(self) -> bool:
        return self.mass > 0.0 or self.cable > 0.0

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def register() -> None:
    """Register ``workbench/SwingUp-v0`` with Gymnasium (idempotent; the environment's module loads at ``make``)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="workbench.sim.env:SwingUpEnv")


__all__ = ["register", "ENV_ID", "REWARDS", "DEFAULT_AGENT_RATE_HZ", "DEFAULT_ENERGY_WEIGHT", "DEFAULT_TASK1_WEIGHT",
           "TASK1_GOALS", "TASK1_PENALTY_CAP", "Randomisation"]
