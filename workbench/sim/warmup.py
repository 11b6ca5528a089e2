"""Compile the closed loop's numba kernels once, in the comparison's process, before its children fork.

The kernels are compiled on their first call (``cache=True``: numba keeps them under
``__pycache__``, so "once per machine" and per change of their source).  Done in each episode
it would be timed as the episode's own wall time, by every episode at once; done here, by a
few steps of the closed loop on the comparison's base scenario, the forked children inherit
the compiled code.  A cold cache is told by timing: loading compiled kernels takes a fraction
of a second, compiling them many seconds, so the notice is printed only past
:data:`NOTICE_AFTER_S`.

On a cold cache the compile is split over two processes: this one compiles the controller's
kernel (:func:`_compile_controller`: one step of the fast controller), while a forked helper
(this module, served by a :class:`~workbench.worker.WorkerProcess`) compiles the callees that
kernel reaches last (:func:`~workbench.control.kernels.hierarchy.late_callees`: the parent's
compile then loads them from numba's disk cache) and the loop's own kernels -- the compiled
shaping, the record, the divergence check -- by a few steps under the clear controller, which
does not touch the fast controller's kernel.  Then the warm-up steps run here and load what the
helper cached.  Each kernel is still compiled once; one that the helper did not finish in time
is compiled here.
"""

from __future__ import annotations

import sys
import threading
from typing import Any, TextIO

from workbench.scenario import Scenario
from workbench.worker import WorkerProcess, can_fork

NOTICE = "compiling kernels, once per machine ..."
#: a warm-up still running after this long is compiling [s] (loading from a warm cache takes a fraction of it)
NOTICE_AFTER_S = 1.5
#: the steps the warm-up takes: enough to call every kernel of a control step and of its record
WARMUP_STEPS = 5


#: how long the warm-up waits for its helper before compiling what is left itself [s]
HELPER_WAIT_S = 120.0


def _run_steps(base: Scenario, impl: str = "fast") -> None:
    from workbench.control import make_controller
    from workbench.plant.model import Plant, PlatformLimits
    from workbench.references.builtins import Hold
    from workbench.sim.runner import Episode

    sc = base.replace(duration_s=WARMUP_STEPS * 1e-3)
    plant = Plant.load(platform_limits=PlatformLimits(sc.platform_force_N, sc.platform_torque_Nm))
    name = sc.controller if impl == "fast" else "nominal"  # the variant's own kernels too (the clear one: nominal)
    Episode(sc, plant, make_controller(plant, mode=sc.mode, impl=impl, name=name)).run(Hold(), "warm-up")


def _compile_controller(base: Scenario) -> None:
    """One step of the fast controller at the base scenario's initial state: its kernel, nothing of the loop's."""
    from workbench.control import TaskReference
    from workbench.plant.model import Q5, Q7
    from workbench.sim.closed_loop import ClosedLoop
    from workbench.sim.runner import Episode

    episode = Episode(base)
    q = episode.initial_state()
    loop = ClosedLoop(episode.plant, episode.controller)
    loop.reset(q)
    loop.step(TaskReference.elbows(float(q[Q5]), float(q[Q7])))


#: this module, as :class:`~workbench.worker.WorkerProcess` names it (the helper's server)
SERVER = "workbench.sim.warmup"


def setup(payload: Any = None) -> None:
    """The helper needs nothing beyond what it inherited through the fork."""


def handle(base: Scenario) -> None:
    """The helper's one job: the controller kernel's last callees, then the loop's kernels under the clear
    controller."""
    from workbench.control.kernels.hierarchy import late_callees

    for kernel, signature in late_callees():  # in the order the parent's compile reaches them, ahead of it
        kernel.compile(signature)
    _run_steps(base, impl="clear")


def start_helper(base: Scenario, own_threads: int = 1) -> WorkerProcess | None:
    """The helper, forked and given its job where the loop's kernels are not cached yet (else ``None``).

    Not from a process running threads of others (a Dask worker's, say; ``own_threads``: this
    warm-up's notice timer): a fork copies their locks in whatever state they are.
    """
    from workbench.control.kernels.hierarchy import control
    from workbench.numba_compat import cached
    from workbench.references.shaping import compiled_shaper_step
    from workbench.sim.closed_loop import _diverged, _record

    if not can_fork() or threading.active_count() > 1 + own_threads:
        return None
    if all(cached(k) for k in (control, _record, compiled_shaper_step(), _diverged)):
        return None
    helper = WorkerProcess(SERVER, fork=True)
    helper.submit(base, HELPER_WAIT_S)
    return helper


def _compile(base: Scenario) -> None:
    """The controller's kernel here, the loop's in a helper where they are not cached, then the warm-up steps."""
    helper = start_helper(base, own_threads=1)
    try:
        _compile_controller(base)
        if helper is not None:
            helper.collect()  # (within its time limit, HELPER_WAIT_S)
        _run_steps(base)
    finally:
        if helper is not None:
            helper.kill()


def warm_up(base: Scenario, stream: TextIO | None = None, notice_after_s: float = NOTICE_AFTER_S) -> None:
    """Run a few closed-loop steps here; one line on ``stream`` (stderr) if that takes long (a cold cache).

    A failure is ignored: every episode meets it again and reports it as its own status; except bad
    input (a :class:`~workbench.errors.UsageError`: a model file that is missing, malformed or whose
    home pose is singular), which every episode would meet alike: it is raised, before any episode runs.
    """
    from workbench.errors import UsageError

    out = sys.stderr if stream is None else stream

    def notice() -> None:
        out.write(NOTICE + "\n")
        out.flush()

    timer = threading.Timer(notice_after_s, notice)
    timer.daemon = True
    timer.start()
    try:
        _compile(base)
    except UsageError:  # the model (or a scenario setting) is bad input: refused, one line
        raise
    except Exception:  # the episodes report it (a broken controller)
        pass
    finally:
        timer.cancel()
        timer.join()  # no thread is left running when the episodes fork
