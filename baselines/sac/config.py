"""The SAC training run's settings (:class:`SACConfig`): the one home of its defaults.

Importable without the simulator or torch, so that ``workbench train --help`` shows these
defaults quickly (:mod:`baselines.sac.cli` reads its argparse defaults from here).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

from workbench.errors import UsageError
from workbench.paper import INITIAL_ANGLES
from workbench.scenario import Scenario
from workbench.sim.env_config import (
    DEFAULT_AGENT_RATE_HZ,
    DEFAULT_ENERGY_WEIGHT,
    DEFAULT_TASK1_WEIGHT,
    REWARDS,
    Randomisation,
)

if TYPE_CHECKING:
    from workbench.sim.env import SwingUpEnv


@dataclass
class SACConfig:
    """Everything that defines a training run (stored in the metadata and the checkpoint)."""

    reward: str = "energy"
    energy_weight: float = DEFAULT_ENERGY_WEIGHT
    task1_weight: float = DEFAULT_TASK1_WEIGHT
    agent_rate_hz: float = DEFAULT_AGENT_RATE_HZ
    total_timesteps: int = 45_000
    net_arch: list[int] = field(default_factory=lambda: [256, 256, 256, 256])
    gamma: float = 0.99
    learning_rate: float = 3e-4
    batch_size: int = 256
    buffer_size: int = 100_000
    learning_starts: int = 1500
    train_freq: int = 1
    gradient_steps: int = 1
    tau: float = 0.005
    ent_coef: str = "auto"
    q2_0: float = Scenario.q2_0
    q2_0_range: list[float] | None = field(default_factory=lambda: [-0.1, 0.1])
    duration_s: float = Scenario.duration_s
    mode: str = Scenario.mode
    randomise_mass: float = 0.0
    randomise_cable: float = 0.0
    noise_q: float = 0.0
    noise_qdot: float = 0.0
    eval_every: int = 3000
    eval_q2_0: list[float] = field(default_factory=lambda: list(INITIAL_ANGLES))
    checkpoint_every: int = 5000
    max_wall_s: float | None = None
    curve_window: int = 10
    seed: int = 0
    threads: int = 1

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise UsageError(f"reward {self.reward!r}: allowed values are {', '.join(REWARDS)}")
        for name in ("total_timesteps", "batch_size", "buffer_size", "train_freq", "gradient_steps",
                     "eval_every", "checkpoint_every", "curve_window", "threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"{name} = {value!r}: expected a positive integer")
        if not self.net_arch or any(int(n) < 1 for n in self.net_arch):
            raise UsageError(f"net_arch = {self.net_arch!r}: expected positive layer widths")
        if self.max_wall_s is not None and not self.max_wall_s > 0.0:
            raise UsageError(f"max_wall_s = {self.max_wall_s!r}: must be > 0 s")
        if not 0.0 < self.gamma < 1.0:
            raise UsageError(f"gamma = {self.gamma!r}: allowed range is (0, 1)")
        self.net_arch = [int(n) for n in self.net_arch]
        self.scenario()  # validates q2_0, duration, mode
        self.randomisation()

    def scenario(self) -> Scenario:
        return Scenario(q2_0=self.q2_0, duration_s=self.duration_s, mode=self.mode, seed=self.seed)

    def randomisation(self) -> Randomisation:
        return Randomisation(self.randomise_mass, self.randomise_cable, self.noise_q, self.noise_qdot)

    def make_env(self, randomise: bool = True) -> SwingUpEnv:
        """The training environment (``randomise=False``: the nominal one used for evaluation)."""
        from workbench.sim.env import SwingUpEnv

        return SwingUpEnv(self.scenario(), reward=self.reward, agent_rate_hz=self.agent_rate_hz,
                          q2_0_range=tuple(self.q2_0_range) if self.q2_0_range else None,
                          energy_weight=self.energy_weight, task1_weight=self.task1_weight,
                          randomisation=self.randomisation() if randomise else None)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SACConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


__all__ = ["SACConfig"]
