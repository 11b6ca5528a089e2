"""The SAC reference: a trained policy acting through the Reference protocol."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from baselines.sac.policy_set import load_policy
from workbench.paths import SAC_DIR, SAC_DR_DIR, SAC_PAPER_DIR
from workbench.scenario import Scenario
from workbench.sim.env_config import DEFAULT_AGENT_RATE_HZ
from workbench.sim.observation import observation

DEFAULT_POLICY = SAC_DIR / "policy.zip"


class SACReference:
    """A trained SAC policy as a swing-up reference (deterministic action = the policy's mean).

    The policy runs as a numpy :class:`~baselines.sac.actor.Actor` (no torch in an episode) where it
    is SB3's plain MLP policy, which is what ``workbench train sac`` writes.

    ``policy``: an SB3 SAC zip (default: the shipped ``models/sac/policy.zip``); ``rate_hz``:
    how often it is called, by default the agent rate recorded in the ``metadata.json`` beside
    the policy (the rate it was trained at).  ``training_curve``: the ``reward_curve.csv`` beside
    the policy (the report plots it).  Policy and metadata are checked on load
    (:func:`~baselines.sac.policy_set.load_policy`): a bad file is a one-line ReferenceProtocolError.
    """

    registry_name = "sac"
    label = "SAC, ours: the paper's reward + amplitude rise - task-1 error"
    #: the shipped policy of this reference
    default_policy = DEFAULT_POLICY
    #: the training curve of the shipped policy (an instance points at its own policy's)
    training_curve = DEFAULT_POLICY.with_name("reward_curve.csv")

    def __init__(self, policy: str | os.PathLike | None = None, rate_hz: float | None = None) -> None:
        policy = type(self).default_policy if policy is None else policy
        self.path = Path(policy)
        self.training_curve = self.path.with_name("reward_curve.csv")
        # checked on load (archive, spaces, weights, metadata, that the two belong together): one line if not
        self.actor, self.metadata, trained_rate = load_policy(self.path, rate_hz)
        self.rate_hz = float(rate_hz if rate_hz is not None else (trained_rate or DEFAULT_AGENT_RATE_HZ))
        self.name = type(self).registry_name

    def reset(self, scenario: Scenario) -> None:
        """Nothing to reset: the policy is a function of the state."""
        return None

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        action = self.actor(observation(q, qdot))
        return float(action[0]), float(action[1])


class SACPaperReference(SACReference):
    """The SAC policy trained in the paper's setting (section 5: reward exp(-5|q2-1|), 4 x 256 networks,
    observation [q, qdot]); ``models/sac-paper`` (its metadata says what the paper leaves open and what
    we chose)."""

    registry_name = "sac-paper"
    label = "the paper's SAC setting: exp(-5|q2-1|), 4x256 nets, [q, qdot]"
    default_policy = SAC_PAPER_DIR / "policy.zip"
    training_curve = SAC_PAPER_DIR / "reward_curve.csv"


class SACRandomisedReference(SACReference):
    """The SAC policy trained on under domain randomisation (masses, cable length, sensor noise,
    actuation delay: the paper's future work); ``models/sac-dr``."""

    registry_name = "sac-dr"
    label = "SAC under domain randomisation (the paper's future work)"
    default_policy = SAC_DR_DIR / "policy.zip"
    training_curve = SAC_DR_DIR / "reward_curve.csv"
