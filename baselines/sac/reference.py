"""The SAC reference: a trained policy acting through the Reference protocol."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import ReferenceProtocolError
from workbench.paths import SAC_DIR
from workbench.scenario import Scenario
from workbench.sim.env import DEFAULT_AGENT_RATE_HZ, observation

DEFAULT_POLICY = SAC_DIR / "policy.zip"


class SACReference:
    """A trained SAC policy as a swing-up reference (deterministic action = the policy's mean).

    ``policy``: an SB3 SAC zip (default: the shipped ``models/sac/policy.zip``); ``rate_hz``:
    how often it is called, by default the agent rate recorded in the ``metadata.json`` beside
    the policy (the rate it was trained at).  ``training_curve``: the ``reward_curve.csv`` beside
    the policy (the report plots it).
    """

    #: the training curve of the shipped policy (an instance points at its own policy's)
    training_curve = DEFAULT_POLICY.with_name("reward_curve.csv")

    def __init__(self, policy: str | os.PathLike = DEFAULT_POLICY, rate_hz: float | None = None) -> None:
        from stable_baselines3 import SAC

        self.path = Path(policy)
        self.training_curve = self.path.with_name("reward_curve.csv")
        if not self.path.is_file():
            raise ReferenceProtocolError(f"SAC policy {str(self.path)!r} does not exist (train one with "
                                         "`workbench train sac`)")
        self.model = SAC.load(self.path, device="cpu", custom_objects={"buffer_size": 1, "learning_starts": 0})
        self.metadata: dict[str, Any] = {}
        meta_path = self.path.with_name("metadata.json")
        if meta_path.is_file():
            self.metadata = json.loads(meta_path.read_text())
        trained_rate = self.metadata.get("config", {}).get("agent_rate_hz", DEFAULT_AGENT_RATE_HZ)
        self.rate_hz = float(rate_hz if rate_hz is not None else trained_rate)
        self.name = "sac"

    def reset(self, scenario: Scenario) -> None:
        """Nothing to reset: the policy is a function of the state."""
        return None

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        action, _ = self.model.predict(observation(q, qdot), deterministic=True)
        return float(action[0]), float(action[1])
