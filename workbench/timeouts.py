"""The default wall-clock limit of an episode (one home: the comparison and the sweep both apply it)."""

from __future__ import annotations

#: default wall-clock limit of an episode: STARTUP + PER_SIM x duration.  The shipped references run
#: faster than real time, so 10 s per simulated second leaves room for a far slower or oversubscribed
#: machine; the start-up part covers what does not scale with the duration (loading a policy, a cold numba cache).
TIMEOUT_STARTUP_S = 120.0
TIMEOUT_PER_SIM_S = 10.0


def default_episode_timeout(duration_s: float) -> float:
    """The default wall-clock limit of an episode of ``duration_s`` simulated seconds [s]."""
    return TIMEOUT_STARTUP_S + TIMEOUT_PER_SIM_S * duration_s
