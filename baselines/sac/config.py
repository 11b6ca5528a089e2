"""The SAC training run's settings (:class:`SACConfig`) and the shipped policies' presets.

Importable without the simulator or torch, so that ``workbench train --help`` shows these
defaults quickly (:mod:`baselines.sac.cli` reads its argparse defaults from here).

The defaults of :class:`SACConfig` are the shipped ``sac`` policy's configuration; each shipped
policy set (``models/sac``, ``models/sac-paper``, ``models/sac-dr``) is one :data:`PRESETS` entry,
reproduced by ``workbench train sac --preset NAME`` (or ``--config its/metadata.json``), and
``tests/test_sac.py`` checks that each preset equals the configuration its set records.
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
    total_timesteps: int = 180_000
    net_arch: list[int] = field(default_factory=lambda: [256, 256])
    gamma: float = 0.99
    learning_rate: float = 3e-4
    batch_size: int = 256
    buffer_size: int = 200_000
    learning_starts: int = 1500
    train_freq: int = 1
    gradient_steps: int = 2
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
    randomise_delay_ms: float = 0.0
    eval_every: int = 750
    eval_q2_0: list[float] = field(default_factory=lambda: list(INITIAL_ANGLES))
    checkpoint_every: int = 5000
    max_wall_s: float | None = 1740.0
    curve_window: int = 10
    seed: int = 1
    #: both cores: the environments step in processes of their own, in parallel, while the gradient steps
    #: run on one torch thread (a second thread gains 1.2x alone and loses 4x when anything else runs)
    threads: int = 1
    n_envs: int = 2
    #: start from this policy's weights (a path relative to the project root, or absolute); None: afresh
    init_policy: str | None = None

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise UsageError(f"reward {self.reward!r}: allowed values are {', '.join(REWARDS)}")
        for name in ("total_timesteps", "batch_size", "buffer_size", "train_freq", "gradient_steps",
                     "eval_every", "checkpoint_every", "curve_window", "threads", "n_envs"):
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
        return Randomisation(self.randomise_mass, self.randomise_cable, self.noise_q, self.noise_qdot,
                             self.randomise_delay_ms)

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
        """A configuration from a dict (a metadata's ``config``); keys it does not know are refused."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise UsageError(f"training configuration key {unknown[0]!r}: not a setting of this version "
                             f"(allowed: {', '.join(sorted(known))})")
        return cls(**data)

    @classmethod
    def preset(cls, name: str) -> SACConfig:
        """The configuration of the shipped policy ``name`` (one of :data:`PRESETS`)."""
        if name not in PRESETS:
            raise UsageError(f"preset {name!r}: allowed values are {', '.join(PRESETS)}")
        return cls(**PRESETS[name])


#: what the paper states of its SAC (section 5), and what we chose where it is silent
PAPER_SETTINGS = {
    "stated": "reward exp(-5|q2-1|); observation [q, qdot]; actions q5_ref, q7_ref in [-1, 1] rad; actor and "
              "critic with four hidden layers of 256; stable-baselines3; episodes of 15 s at a 1 kHz simulation; "
              "about 1300 episodes with 30 environments in parallel (about 100 min)",
    "chosen": "agent rate 5 Hz, the sac policy's (the paper gives only the 1 kHz simulation); SB3's SAC defaults "
              "where the paper is silent (learning rate 3e-4, batch 256, gamma 0.99, tau 0.005, one gradient "
              "step per environment step and per environment, learning starts after 100 steps, automatic "
              "entropy); a 200,000-transition buffer (the whole run fits); training from q2_0 = 0.1 rad (the "
              "paper's first figure); 2 environments in parallel (this machine's 2 cores, for the paper's 30); "
              "its budget of 1300 episodes (97,500 agent steps at 5 Hz) or 29 minutes of wall time, whichever "
              "comes first",
}

#: the shipped policy sets: name -> the SACConfig fields that differ from the defaults (the ``sac`` policy)
PRESETS: dict[str, dict[str, Any]] = {
    "sac": {},
    "sac-paper": {"reward": "paper", "net_arch": [256, 256, 256, 256], "total_timesteps": 97_500,
                  "learning_starts": 100, "q2_0_range": None, "q2_0": 0.1, "seed": 0, "eval_every": 1500},
    # domain randomisation (the paper's future work): the nominal policy trained on under randomised
    # masses, cable length, sensor noise and actuation delay
    "sac-dr": {"randomise_mass": 0.15, "randomise_cable": 0.15, "noise_q": 0.005, "noise_qdot": 0.05,
               "randomise_delay_ms": 30.0, "init_policy": "models/sac/policy.zip", "total_timesteps": 60_000,
               "max_wall_s": 870.0},
}


__all__ = ["SACConfig", "PRESETS", "PAPER_SETTINGS"]
