"""Compile the closed loop's numba kernels once, in the comparison's process, before the episodes fork.

The kernels are compiled on their first call (``cache=True``: numba keeps them under
``__pycache__``, so "once per machine" and per change of their source).  Done in each episode
it would be timed as the episode's own wall time, by every episode at once; done here, by a
few steps of the closed loop on the comparison's base scenario, the forked children inherit
the compiled code.  A cold cache is told by timing: loading compiled kernels takes a fraction
of a second, compiling them tens of seconds, so the notice is printed only past
:data:`NOTICE_AFTER_S`.
"""

from __future__ import annotations

import sys
import threading
from typing import TextIO

from workbench.scenario import Scenario

NOTICE = "compiling kernels, once per machine ..."
#: a warm-up still running after this long is compiling [s] (loading from a warm cache takes ~0.3 s)
NOTICE_AFTER_S = 1.5
#: the steps the warm-up takes: enough to call every kernel of a control step and of its record
WARMUP_STEPS = 5


def _run_steps(base: Scenario) -> None:
    from workbench.references.builtins import Hold
    from workbench.sim.runner import Episode

    episode = Episode(base.replace(duration_s=WARMUP_STEPS * 1e-3))
    episode.run(Hold(), "warm-up")


def warm_up(base: Scenario, stream: TextIO | None = None, notice_after_s: float = NOTICE_AFTER_S) -> None:
    """Run a few closed-loop steps here; one line on ``stream`` (stderr) if that takes long (a cold cache).

    A failure is ignored: every episode meets it again and reports it as its own status.
    """
    out = sys.stderr if stream is None else stream

    def notice() -> None:
        out.write(NOTICE + "\n")
        out.flush()

    timer = threading.Timer(notice_after_s, notice)
    timer.daemon = True
    timer.start()
    try:
        _run_steps(base)
    except Exception:  # the episodes report it (a missing model, a broken controller)
        pass
    finally:
        timer.cancel()
        timer.join()  # no thread is left running when the episodes fork
