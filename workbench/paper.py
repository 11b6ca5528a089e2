"""The paper's constants (Das, Vu & Ott): what its experiments fix, written once."""

from __future__ import annotations

#: the initial swing angles q2(0) of the paper's section 5 [rad]
INITIAL_ANGLES: tuple[float, ...] = (0.1, 0.0, -0.05)
#: the swing amplitude the paper's SAC agent reached in 15 s [rad]
PAPER_AMPLITUDE = 0.32
#: the instants of the paper's snapshot figure [s]
FILMSTRIP_TIMES: tuple[float, ...] = (0.0, 5.3, 8.1, 9.2, 12.9, 14.2)
#: the episode length of the paper's experiments [s]
EPISODE_S = 15.0
