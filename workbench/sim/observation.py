"""The observation a SAC policy sees, ``[q, qdot]`` in float32, shared by the environment and the SAC reference.

Kept apart from :mod:`workbench.sim.env` so that running a trained policy in an episode does
not import Gymnasium.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.plant.model import NV
from workbench.sim.closed_loop import DIVERGENCE_SPEED

#: observation bound on |q| [rad] (|qdot| is bounded by the divergence speed); observations are clipped to it
OBS_Q_BOUND = 2.0 * math.pi
OBS_HIGH = np.concatenate([np.full(NV, OBS_Q_BOUND), np.full(NV, DIVERGENCE_SPEED)]).astype(np.float32)


def observation(q: np.ndarray, qdot: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
    """The observation of ``(q, qdot)``: float32 ``[q, qdot]`` (plus ``noise``), clipped to the bounds.

    The SAC reference builds its input with this same function, so a policy sees in an
    episode exactly what it saw in the environment.
    """
    obs = np.concatenate([np.asarray(q, dtype=float).reshape(NV), np.asarray(qdot, dtype=float).reshape(NV)])
    if noise is not None:
        obs = obs + noise
    return np.clip(obs.astype(np.float32), -OBS_HIGH, OBS_HIGH)


__all__ = ["OBS_HIGH", "OBS_Q_BOUND", "observation"]
