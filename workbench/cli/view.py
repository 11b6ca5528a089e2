"""``workbench view``: one reference's closed loop in MuJoCo's interactive viewer (needs a display)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from types import ModuleType
from typing import Any

from workbench.cli.common import add_scenario_args, finite_float, parse_options, scenario_from_args

#: viewer refresh period [s]
SYNC_S = 1.0 / 60.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="watch one reference in MuJoCo's interactive viewer (needs a display)",
                       description="Run one closed-loop episode in real time in MuJoCo's interactive viewer "
                       "(mujoco.viewer.launch_passive). Without a display it says so and exits with code 1; "
                       "`workbench compare` renders frames offscreen instead.")
    p.add_argument("--reference", default="hold", metavar="NAME",
                   help="a registered name, module:Class or path/to/file.py:Class (default hold)")
    p.add_argument("--ref-opt", action="append", metavar="KEY=VALUE",
                   help="option passed to the reference's constructor (repeatable)")
    add_scenario_args(p)
    p.add_argument("--speed", type=finite_float(0.05, 20.0, "x real time"), default=1.0, metavar="X",
                   help="playback speed, x real time (default 1)")
    p.set_defaults(func=run)


def display_missing() -> str | None:
    """Why there is no display to open a window on, or ``None`` where there is one."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "DISPLAY and WAYLAND_DISPLAY are not set"
    return None


def run(args: argparse.Namespace) -> int:
    from workbench import references as refmod

    scenario = scenario_from_args(args)  # bad input first: exit 2
    ref = refmod.make(args.reference, **parse_options(args.ref_opt))
    name = refmod.reference_name(args.reference)
    why = display_missing()
    if why:
        sys.stderr.write(f"workbench view: no display ({why}): the interactive viewer needs one; "
                         "`workbench compare` renders frames offscreen instead\n")
        return 1
    try:
        import mujoco.viewer
    except Exception as exc:  # a missing GLFW or similar: one line, not a traceback
        sys.stderr.write(f"workbench view: the MuJoCo viewer cannot start: {exc}\n")
        return 1
    return _watch(mujoco.viewer, scenario, ref, name, args.speed)


def _watch(viewer_mod: ModuleType | Any, scenario: Any, ref: Any, name: str, speed: float) -> int:
    """Drive the closed loop at ``speed`` x real time while the viewer shows ``plant.data``.

    The steps go through the episode's own stepper (:meth:`ClosedLoop.advance`: shaping,
    divergence and singularity checks), one viewer frame's worth at a time.
    """
    from workbench.references.protocol import check_protocol, normalise
    from workbench.sim.runner import Episode, call_reference, reset_reference

    check_protocol(ref, name)
    episode = Episode(scenario)
    plant, loop = episode.plant, episode.loop
    dt = plant.dt
    n = int(round(scenario.duration_s / dt))
    loop.reset(episode.initial_state())
    failed = reset_reference(ref, name, scenario)  # a reference that raises: its status line, exit 1
    if failed:
        print(f"{name}: failed ({failed})")
        return 1
    rate_hz = getattr(ref, "rate_hz", None)
    hold = max(1, int(round(1.0 / (rate_hz * dt)))) if rate_hz else 1
    per_sync = max(1, int(round(SYNC_S * speed / dt)))

    def resample(k: int) -> Any:
        q, qdot = loop.state()
        return normalise(call_reference(ref, name, k * dt, q, qdot), name)

    try:
        viewer = viewer_mod.launch_passive(plant.model, plant.data)
    except Exception as exc:
        sys.stderr.write(f"workbench view: the MuJoCo viewer cannot open a window: {exc}\n")
        return 1
    with viewer:
        wall0 = time.perf_counter()
        while viewer.is_running() and loop.k < n and loop.status == "ok":
            with viewer.lock():
                loop.advance(min(per_sync, n - loop.k), resample=resample, hold=hold)
            viewer.sync()
            lag = loop.k * dt / speed - (time.perf_counter() - wall0)
            if lag > 0:
                time.sleep(lag)
        status = loop.status if loop.status == "ok" else f"{loop.status} ({loop.reason})"
        print(f"{name}: {status}; {loop.k * dt:.2f} s simulated; close the window to exit")
        while viewer.is_running():
            time.sleep(0.05)
    return 0 if loop.status == "ok" else 1
