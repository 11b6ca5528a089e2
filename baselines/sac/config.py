"""The SAC training run's settings (:class:`SACConfig`) and the shipped policies' presets.

Importable without the simulator or torch, so that ``workbench train --help`` shows these
defaults quickly (:mod:`baselines.sac.cli` reads its argparse defaults from here).

The defaults of :class:`SACConfig` are the shipped ``sac`` policy's configuration; each shipped
policy set (``models/sac``, ``models/sac-paper``, ``models/sac-dr``) is one :data:`PRESETS` entry,
reproduced by ``workbench train sac --preset NAME`` (or ``--config its/metadata.json``), and
``tests/baselines/sac/test_config.py`` checks that each preset equals the configuration its set records.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

from workbench.errors import UsageError
from workbench.paper import INITIAL_ANGLES
from workbench.scenario import Scenario, did_you_mean
from workbench.sim.env_config import (
    DEFAULT_AGENT_RATE_HZ,
    DEFAULT_ENERGY_WEIGHT,
    DEFAULT_TASK1_WEIGHT,
    REWARDS,
    Randomisation,
)

if TYPE_CHECKING:
    from workbench.sim.env import SwingUpEnv


#: integer settings: allowed range (the CLI's options are narrower where a larger value is no use from a
#: terminal; a configuration from Python may say "never" with a huge interval, as the labs do)
_BIG = 10**15
_INTEGERS: dict[str, tuple[int, int]] = {
    "total_timesteps": (1, _BIG), "batch_size": (1, 2**20), "buffer_size": (1, _BIG), "learning_starts": (0, _BIG),
    "train_freq": (1, _BIG), "gradient_steps": (1, _BIG), "eval_every": (1, _BIG), "checkpoint_every": (1, _BIG),
    "curve_window": (1, _BIG), "seed": (0, 2**32 - 1), "threads": (1, 1024), "n_envs": (1, 1024),
}
#: real settings: (lo, hi, lo excluded, hi excluded); the scenario's and the randomisation's own ranges are
#: checked by Scenario and Randomisation
_NUMBERS: dict[str, tuple[float, float, bool, bool]] = {
    "energy_weight": (0.0, 1000.0, False, False), "task1_weight": (0.0, 1000.0, False, False),
    "agent_rate_hz": (0.5, 1000.0, False, False), "gamma": (0.0, 1.0, True, True),
    "learning_rate": (0.0, 1.0, True, False), "tau": (0.0, 1.0, True, False),
    "q2_0": (-1.5, 1.5, False, False), "duration_s": (0.0, 600.0, True, False),
    "randomise_mass": (0.0, 0.5, False, True), "randomise_cable": (0.0, 0.5, False, True),
    "noise_q": (0.0, 1.0, False, False), "noise_qdot": (0.0, 1.0, False, False),
    "randomise_delay_ms": (0.0, 200.0, False, False), "max_wall_s": (0.0, 1e9, True, False),
    "randomise_payload_kg": (0.0, 5.0, False, False), "randomise_friction_Nm": (0.0, 10.0, False, False),
    "randomise_damping_Nms": (0.0, 10.0, False, False), "randomise_torque_noise_Nm": (0.0, 10.0, False, False),
}


def _is_number(value: Any) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _int_list(name: str, value: Any, lo: int, hi: int, most: int) -> list[int]:
    ok = (isinstance(value, list) and 1 <= len(value) <= most
          and all(isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi for v in value))
    if not ok:
        raise UsageError(f"{name} = {value!r}: expected a list of 1 to {most} integers in [{lo}, {hi}]")
    return [int(v) for v in value]


def _angle_list(name: str, value: Any) -> list[float]:
    if not (isinstance(value, list) and value and all(_is_number(v) and -1.5 <= v <= 1.5 for v in value)):
        raise UsageError(f"{name} = {value!r}: expected a list of angles in [-1.5, 1.5] rad")
    return [float(v) for v in value]


def _ent_coef_ok(value: Any) -> bool:
    """SB3's ``ent_coef``: ``"auto"``, ``"auto_X"`` or a fixed coefficient, X > 0."""
    if _is_number(value):
        return value > 0
    if not isinstance(value, str):
        return False
    text = value[len("auto_"):] if value.startswith("auto_") else ("1" if value == "auto" else value)
    try:
        number = float(text)
    except ValueError:
        return False
    return math.isfinite(number) and number > 0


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
    #: randomise the simulated plant only, the controller keeping the nominal model (the sweep's perturbations)
    randomise_mismatch: bool = False
    randomise_payload_kg: float = 0.0
    randomise_friction_Nm: float = 0.0
    randomise_damping_Nms: float = 0.0
    randomise_torque_noise_Nm: float = 0.0
    #: the whole-body controller it trains (and is evaluated) on: nominal, observer, estimator or robust
    controller: str = "nominal"
    eval_every: int = 750
    eval_q2_0: list[float] = field(default_factory=lambda: list(INITIAL_ANGLES))
    checkpoint_every: int = 5000
    max_wall_s: float | None = 1740.0
    curve_window: int = 10
    seed: int = 1
    #: both cores: the environments step in processes of their own, in parallel, while the gradient steps
    #: run on one torch thread (a second thread gains little alone and loses much when anything else runs)
    threads: int = 1
    n_envs: int = 2
    #: start from this policy's weights (a path relative to the project root, or absolute); None: afresh
    init_policy: str | None = None

    def __post_init__(self) -> None:
        """Refuse (one line, :class:`UsageError`) a value of the wrong type or outside its range.

        A configuration also comes from files (``--config``'s metadata, a checkpoint's state), so each
        value is checked here, not only by the CLI's option parsers: the message names the setting, the
        value and what is allowed.
        """
        if not isinstance(self.reward, str) or self.reward not in REWARDS:
            raise UsageError(f"reward = {self.reward!r}: allowed values are {', '.join(REWARDS)}")
        for name, (lo, hi) in _INTEGERS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise UsageError(f"{name} = {value!r}: expected an integer >= {lo}" if hi >= _BIG else
                                 f"{name} = {value!r}: expected an integer in [{lo}, {hi}]")
        for name, (lo, hi, lo_open, hi_open) in _NUMBERS.items():
            value = getattr(self, name)
            if name == "max_wall_s" and value is None:
                continue
            if (not _is_number(value) or (lo_open and not value > lo) or (not lo_open and not value >= lo)
                    or (hi_open and not value < hi) or (not hi_open and not value <= hi)):
                what = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
                raise UsageError(f"{name} = {value!r}: expected a number in {what}"
                                 f"{' (or null: no limit)' if name == 'max_wall_s' else ''}")
            setattr(self, name, float(value))
        self.net_arch = _int_list("net_arch", self.net_arch, 1, 4096, 8)
        self.eval_q2_0 = _angle_list("eval_q2_0", self.eval_q2_0)
        if self.q2_0_range is not None:
            rng = _angle_list("q2_0_range", self.q2_0_range)
            if len(rng) != 2 or rng[0] > rng[1]:
                raise UsageError(f"q2_0_range = {self.q2_0_range!r}: expected [LO, HI] with LO <= HI "
                                 "(or null: q2_0)")
            self.q2_0_range = rng
        if not _ent_coef_ok(self.ent_coef):
            raise UsageError(f"ent_coef = {self.ent_coef!r}: expected 'auto', 'auto_X' (X > 0: its initial "
                             "value) or a number > 0")
        if self.init_policy is not None and not (isinstance(self.init_policy, str) and self.init_policy.strip()):
            raise UsageError(f"init_policy = {self.init_policy!r}: expected the path of a policy.zip (or null)")
        if not isinstance(self.randomise_mismatch, bool):
            raise UsageError(f"randomise_mismatch = {self.randomise_mismatch!r}: expected true or false")
        self.scenario()  # validates q2_0, duration, mode, controller
        self.randomisation()

    def scenario(self) -> Scenario:
        return Scenario(q2_0=self.q2_0, duration_s=self.duration_s, mode=self.mode, seed=self.seed,
                        controller=self.controller)

    def randomisation(self) -> Randomisation:
        return Randomisation(self.randomise_mass, self.randomise_cable, self.noise_q, self.noise_qdot,
                             self.randomise_delay_ms, mismatch=self.randomise_mismatch,
                             payload_kg=self.randomise_payload_kg, friction_Nm=self.randomise_friction_Nm,
                             damping_Nms=self.randomise_damping_Nms, torque_noise_Nm=self.randomise_torque_noise_Nm)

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
            raise UsageError(f"training configuration key {unknown[0]!r}{did_you_mean(unknown[0], sorted(known))}: "
                             f"not a setting of this version (allowed: {', '.join(sorted(known))})")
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
    # masses, cable length, sensor noise and actuation delay (the model itself randomised: the controller
    # knows each draw).  A run on the robust controller with the sweep's perturbations hidden from it
    # (--controller robust --rand-mismatch) swung less and scored lower: models/SAC.md
    "sac-dr": {"randomise_mass": 0.15, "randomise_cable": 0.15, "noise_q": 0.005, "noise_qdot": 0.05,
               "randomise_delay_ms": 30.0, "init_policy": "models/sac/policy.zip", "total_timesteps": 60_000,
               "max_wall_s": 870.0},
}


__all__ = ["SACConfig", "PRESETS", "PAPER_SETTINGS"]
