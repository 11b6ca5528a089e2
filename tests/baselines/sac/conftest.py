from __future__ import annotations

import pytest

from tests.support.sac_runs import RATE
from workbench.scenario import Scenario
from workbench.sim.env import SwingUpEnv


@pytest.fixture(scope="module")
def small_model():
    from stable_baselines3 import SAC

    env = SwingUpEnv(Scenario(duration_s=0.2), agent_rate_hz=RATE)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, learning_starts=10, batch_size=16,
                buffer_size=500, seed=0, device="cpu")
    model.learn(30)
    return model
