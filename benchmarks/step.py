"""The 1 kHz closed-loop step against a bare ``mj_step``, fast and clear controllers.

Everything is measured in one process, interleaved over ``--repeats`` rounds (medians
reported, minima in the JSON), so machine contention affects both sides of each ratio:

* ``bare_step_us``: ``mj_step`` on the plant from a swinging state, no controller;
* ``closed_loop_step_us``: :meth:`ClosedLoop.step` (``mj_step1`` -> controller -> ``mj_step2``)
  with the default (fast) controller; ``ratio`` = closed loop / bare;
* ``clear_closed_loop_step_us``: the same with the clear implementation (the oracle);
* ``real_time_factor``: simulated / wall time of a ``--episode-s`` episode (``Episode.run``
  with ``Hold``: the reference, limiter and trace recording included), and with ``Sine``;
* ``energy_vs_hold``: the wall time of an ``energy`` episode (``baselines.energy``, the pumping
  law at 200 Hz with the shaping of a moving command) over a ``hold`` episode's, both ``--episode-s``
  long, medians of ``--repeats`` interleaved runs (goal <= 1.5);
* ``split_us``: where the fast closed-loop step goes: ``mujoco`` (``mj_step1`` + ``mj_step2``),
  ``dynamics_queries`` (the kernel's Newton-Euler / kinematics passes: velocities, ``M``,
  ``g``, ``J1``, ``J1_dot``, ``C x1``, ``C x2``, ``M_dot x1``), ``linear_algebra`` (the rest of
  the kernel: factorisations, solves, products, conditioning, task forces) -- both timed in
  compiled loops at one state -- and ``rest`` (the difference: the kernel's dispatch from
  Python, the output object, ``ClosedLoop.step``, and the extra conditioning iterations of a
  moving state); ``kernel_call_in_loop_us`` / ``compute_ctrl_in_loop_us`` are the kernel call
  (as the loop makes it: the compiled entry point, without numba's dispatch) and the whole
  controller call timed inside a running loop.  ``clear_split_us`` splits the
  clear step alike (MuJoCo queries through :class:`Plant`, ``np.linalg`` calls, the rest).

Usage: ``python benchmarks/step.py [--json FILE] [--steps N] [--repeats R] [--episode-s S]
[--controller nominal|observer]`` (the compiled variants; ``benchmarks/controllers.py`` times all four).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import mujoco  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from workbench.control import HierarchicalController, TaskReference, make_controller  # noqa: E402
from workbench.control.compiled import FastHierarchicalController  # noqa: E402
from workbench.control.kernels.hierarchy import control  # noqa: E402
from workbench.control.kernels.newton_euler import (  # noqa: E402
    coriolis_product,
    gravity,
    mass_matrix,
    mass_matrix_dot_product,
    task1_jacobians,
    velocities,
)
from workbench.control.layout import O_LEN, P_ARM, P_GRAV, S_J1D, S_JB, S_M  # noqa: E402
from workbench.io import atomic_write_json  # noqa: E402
from workbench.plant.model import NV, Plant  # noqa: E402
from workbench.references import Hold, Sine  # noqa: E402
from workbench.scenario import Scenario  # noqa: E402
from workbench.sim.closed_loop import ClosedLoop  # noqa: E402
from workbench.sim.runner import Episode  # noqa: E402


# --------------------------------------------------------------------------- timers
def _blocks(step: Callable[[], Any], n: int, block: int) -> list[float]:
    """Per-step wall time [us] of each block of ``block`` calls (``n`` calls in all)."""
    out = []
    pc = time.perf_counter
    for _ in range(max(1, n // block)):
        t0 = pc()
        for _ in range(block):
            step()
        out.append((pc() - t0) / block * 1e6)
    return out


def bare_step_us(plant: Plant, q0: np.ndarray, n: int, block: int) -> list[float]:
    """``mj_step`` from ``(q0, 0)`` with zero controls (the swing of the passive plant)."""
    m = plant.model
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    step = mujoco.mj_step
    return _blocks(lambda: step(m, d), n, block)


def split_step_us(plant: Plant, q0: np.ndarray, n: int, block: int) -> list[float]:
    """``mj_step1`` + ``mj_step2`` (what the closed loop calls) with fixed controls."""
    m = plant.model
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    s1, s2 = mujoco.mj_step1, mujoco.mj_step2

    def step() -> None:
        s1(m, d)
        s2(m, d)
    return _blocks(step, n, block)


def closed_loop_us(plant: Plant, controller: Any, q0: np.ndarray, n: int, cmd: TaskReference,
                   block: int) -> list[float]:
    """:meth:`ClosedLoop.step` from ``(q0, 0)``."""
    loop = ClosedLoop(plant, controller)
    loop.reset(q0)
    step = loop.step
    return _blocks(lambda: step(cmd), n, block)


# --------------------------------------------------------------------------- the fast kernel's parts
@njit
def _dynamics_loop(n, topo, cdof, cinert, crb, qvel, subtree_com, site_xpos, params, W2, W6, WV, x1, x2):
    for _ in range(n):
        M, J1, J1d = W2[S_M], W2[S_JB], W2[S_J1D]
        cvel, cdd, U, Ab, Fb, Hb = W6[0], W6[1], W6[2], W6[3], W6[4], W6[5]
        t1, t2, t3, g, cx, mz = WV[0], WV[1], WV[2], WV[3], WV[4], WV[5]
        velocities(topo, cdof, qvel, cvel, cdd)
        mass_matrix(topo, crb, cdof, params[P_ARM:P_ARM + NV], M, t1)
        gravity(topo, cinert, cdof, params[P_GRAV:P_GRAV + 3], t2, Fb, g)
        task1_jacobians(topo, cdof, cdd, cvel, subtree_com, site_xpos, J1, J1d)
        coriolis_product(topo, cinert, cdof, cvel, cdd, qvel, x2, U, Ab, Fb, t1, t2, t3, cx)
        coriolis_product(topo, cinert, cdof, cvel, cdd, qvel, x1, U, Ab, Fb, t1, t2, t3, cx)
        mass_matrix_dot_product(topo, cinert, cdof, cvel, cdd, x1, U, Ab, Fb, Hb, t1, t2, t3, mz)


@njit
def _kernel_loop(n, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, rq, rqd, rqdd, params, topo,
                 W2, W6, WV, warm, out, ctrl):
    for _ in range(n):
        control(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, rq, rqd, rqdd, params, topo,
                W2, W6, WV, warm, out, ctrl)


def fast_kernel_parts(ctrl: FastHierarchicalController, d: mujoco.MjData, cmd: TaskReference,
                      n: int) -> tuple[float, float]:
    """(kernel us, of which dynamics-query passes us), both timed inside compiled loops."""
    ctrl.compute(d, cmd)
    args = ctrl._views.args
    params = ctrl._params
    W2, W6, WV = ctrl._W2.copy(), ctrl._W6.copy(), ctrl._WV.copy()
    warm = ctrl._warm.copy()
    out = np.empty(O_LEN)
    x1, x2 = ctrl._WV[3].copy(), ctrl._WV[4].copy()
    _kernel_loop(1, *args, cmd.q, cmd.qd, cmd.qdd, params, ctrl._topo, W2, W6, WV, warm, out, out[:NV].copy())
    _dynamics_loop(1, ctrl._topo, d.cdof, d.cinert, d.crb, d.qvel, d.subtree_com, d.site_xpos, params,
                   W2, W6, WV, x1, x2)
    t0 = time.perf_counter()
    _kernel_loop(n, *args, cmd.q, cmd.qd, cmd.qdd, params, ctrl._topo, W2, W6, WV, warm, out, out[:NV].copy())
    kernel = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    _dynamics_loop(n, ctrl._topo, d.cdof, d.cinert, d.crb, d.qvel, d.subtree_com, d.site_xpos, params,
                   W2, W6, WV, x1, x2)
    dyn = (time.perf_counter() - t0) / n * 1e6
    return kernel, dyn


def kernel_in_loop_us(plant: Plant, ctrl: FastHierarchicalController, q0: np.ndarray, n: int,
                      cmd: TaskReference) -> tuple[float, float]:
    """Median per-step time of the kernel call from Python as the closed loop makes it
    (:meth:`~FastHierarchicalController.kernel_call`'s function, the compiled entry point: its
    arguments' unboxing included) and of ``compute_ctrl`` in a running closed loop
    (``mj_step1`` -> timed call -> ``mj_step2``)."""
    m, d = plant.model, plant.data
    loop = ClosedLoop(plant, ctrl)
    loop.reset(q0)
    ctl = d.ctrl
    out, pc = np.empty(O_LEN), time.perf_counter
    call, args, _ = ctrl.kernel_call(d, cmd, out, ctl)  # views and parameters in place
    kernel, whole = [], []
    for k in range(n):
        mujoco.mj_step1(m, d)
        if k % 2:
            t0 = pc()
            call(*args)
            kernel.append(pc() - t0)
        else:
            t0 = pc()
            ctrl.compute_ctrl(d, cmd, ctl)
            whole.append(pc() - t0)
        mujoco.mj_step2(m, d)
    return statistics.median(kernel) * 1e6, statistics.median(whole) * 1e6


# --------------------------------------------------------------------------- the clear step's parts
class _Meter:
    """Wall time spent inside wrapped callables (outermost call only)."""

    def __init__(self) -> None:
        self.total = 0.0
        self.depth = 0

    def wrap(self, fn: Callable) -> Callable:
        def wrapped(*a: Any, **k: Any) -> Any:
            if self.depth:
                return fn(*a, **k)
            self.depth += 1
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.total += time.perf_counter() - t0
                self.depth -= 1
        return wrapped


def clear_split_us(plant: Plant, q0: np.ndarray, n: int, cmd: TaskReference) -> dict[str, float]:
    """The clear step: MuJoCo queries (the :class:`Plant` methods), ``np.linalg``, the rest."""
    ctrl = HierarchicalController(plant)
    dyn, lin = _Meter(), _Meter()
    for name in ("set_state", "mass_matrix", "gravity", "coriolis_product", "ee_pose", "ee_jacobian", "J_u"):
        setattr(plant, name, dyn.wrap(getattr(plant, name)))
    saved = {name: getattr(np.linalg, name) for name in ("inv", "cond", "solve")}
    try:
        for name, fn in saved.items():
            setattr(np.linalg, name, lin.wrap(fn))
        loop = ClosedLoop(plant, ctrl)
        loop.reset(q0)
        m, d = plant.model, plant.data
        t_ctrl = 0.0
        for _ in range(n):
            mujoco.mj_step1(m, d)
            t0 = time.perf_counter()
            out = ctrl.compute(d, cmd)
            t_ctrl += time.perf_counter() - t0
            d.ctrl[:] = ctrl.actuator_controls(out)
            mujoco.mj_step2(m, d)
    finally:
        for name, fn in saved.items():
            setattr(np.linalg, name, fn)
        for name in ("set_state", "mass_matrix", "gravity", "coriolis_product", "ee_pose", "ee_jacobian", "J_u"):
            delattr(plant, name)
    k = 1e6 / n
    return {"controller": t_ctrl * k, "dynamics_queries": dyn.total * k, "linear_algebra": lin.total * k,
            "rest": (t_ctrl - dyn.total - lin.total) * k}


# --------------------------------------------------------------------------- main
def _episode(ep: Episode, ref: Any, label: str) -> dict[str, Any]:
    t0, c0 = time.perf_counter(), time.thread_time()
    tr = ep.run(ref, label)
    total, cpu = time.perf_counter() - t0, time.thread_time() - c0
    sim = len(tr.t) * ep.plant.dt
    return {"status": tr.status, "duration_s": sim, "loop_wall_s": tr.wall_s, "run_wall_s": total, "run_cpu_s": cpu,
            "us_per_step": tr.wall_s / len(tr.t) * 1e6, "real_time_factor": sim / tr.wall_s,
            "real_time_factor_cpu": sim / cpu}


def run(steps: int, repeats: int, clear_steps: int, episode_s: float, clear_episode_s: float,
        block: int = 100, controller: str = "nominal") -> dict[str, Any]:
    sc = Scenario(q2_0=0.3, duration_s=episode_s, controller=controller)
    ep = Episode(sc)
    plant, fast = ep.plant, ep.controller
    clear = make_controller(plant, mode=sc.mode, impl="clear")
    q0 = ep.initial_state()
    cmd = TaskReference.elbows(0.2, -0.2)
    # warm-up (compilation, caches)
    closed_loop_us(plant, fast, q0, 50, cmd, 50)
    bare_step_us(plant, q0, 200, 100)

    rows: dict[str, list[float]] = {k: [] for k in ("bare", "split_step", "fast", "clear", "kernel", "dyn",
                                                     "kernel_call_in_loop", "compute_in_loop")}
    for _ in range(repeats):  # interleaved: contention affects every quantity alike
        rows["bare"] += bare_step_us(plant, q0, steps, block)
        rows["fast"] += closed_loop_us(plant, fast, q0, steps, cmd, block)
        rows["split_step"] += split_step_us(plant, q0, steps, block)
        rows["clear"] += closed_loop_us(plant, clear, q0, clear_steps, cmd, max(1, block // 10))
        d = plant.data  # a state of the closed loop just run
        kernel, dyn = fast_kernel_parts(fast, d, cmd, steps)
        rows["kernel"].append(kernel)
        rows["dyn"].append(dyn)
        call, whole = kernel_in_loop_us(plant, fast, q0, steps, cmd)
        rows["kernel_call_in_loop"].append(call)
        rows["compute_in_loop"].append(whole)
    med = {k: statistics.median(v) for k, v in rows.items()}
    bare, fast_us, clear_us = med["bare"], med["fast"], med["clear"]

    episodes = {label: _episode(ep, ref, label) for label, ref in (("hold", Hold()), ("sine", Sine()))}
    from baselines.energy import EnergyPumping

    walls: dict[str, list[float]] = {"hold": [], "energy": []}
    for _ in range(repeats):  # interleaved, as above
        for label, ref in (("hold", Hold()), ("energy", EnergyPumping())):
            e = _episode(ep, ref, label)
            walls[label].append(e["run_wall_s"])
            episodes[label] = e
    energy_vs_hold = {"hold_wall_s": statistics.median(walls["hold"]),
                      "energy_wall_s": statistics.median(walls["energy"]), "walls_s": walls}
    energy_vs_hold["ratio"] = energy_vs_hold["energy_wall_s"] / energy_vs_hold["hold_wall_s"]
    clear_episode = _episode(Episode(Scenario(q2_0=0.3, duration_s=clear_episode_s), plant, clear), Hold(), "hold")
    clear_split = clear_split_us(plant, q0, clear_steps, cmd)

    split = {"mujoco": med["split_step"], "dynamics_queries": med["dyn"],
             "linear_algebra": med["kernel"] - med["dyn"],
             "rest": fast_us - med["split_step"] - med["kernel"]}
    return {
        "bare_step_us": bare,
        "closed_loop_step_us": fast_us,
        "ratio": fast_us / bare,
        "real_time_factor": episodes["hold"]["real_time_factor"],
        "clear_closed_loop_step_us": clear_us,
        "clear_ratio": clear_us / bare,
        "speedup": clear_us / fast_us,
        "controller_us": fast_us - med["split_step"],
        "kernel_call_in_loop_us": med["kernel_call_in_loop"],
        "compute_ctrl_in_loop_us": med["compute_in_loop"],
        "split_us": split,
        "clear_split_us": clear_split,
        "episode": episodes,
        "energy_vs_hold": energy_vs_hold,
        "clear_episode": clear_episode,
        "min_us": {k: min(v) for k, v in rows.items()},
        "mean_us": {k: statistics.fmean(v) for k, v in rows.items()},
        "settings": {"steps": steps, "repeats": repeats, "block": block, "clear_steps": clear_steps,
                     "episode_s": episode_s, "clear_episode_s": clear_episode_s, "controller": type(fast).__name__,
                     "reference_cmd": [0.2, -0.2], "q2_0": 0.3,
                     "statistic": "median over blocks of per-step wall time"},
        "machine": {"python": platform.python_version(), "mujoco": mujoco.__version__, "numpy": np.__version__,
                    "numba": numba.__version__, "cpus": os.cpu_count(), "loadavg": list(os.getloadavg()),
                    "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")},
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results here (atomically)")
    p.add_argument("--steps", type=int, default=3000, help="closed-loop / bare steps per round (default 3000)")
    p.add_argument("--repeats", type=int, default=5, help="interleaved rounds; medians are reported (default 5)")
    p.add_argument("--clear-steps", type=int, default=300, help="steps of the clear controller per round")
    p.add_argument("--episode-s", type=float, default=15.0, help="episode length for the real-time factor")
    p.add_argument("--clear-episode-s", type=float, default=2.0, help="episode length for the clear controller")
    p.add_argument("--controller", choices=("nominal", "observer"), default="nominal",
                   help="the compiled controller variant the fast rows measure (docs/observer.md)")
    args = p.parse_args(argv)
    for name in ("steps", "repeats", "clear_steps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} = {getattr(args, name)}: must be >= 1")
    if not (args.episode_s > 0 and args.clear_episode_s > 0):
        p.error("episode lengths must be > 0 s")
    r = run(args.steps, args.repeats, args.clear_steps, args.episode_s, args.clear_episode_s,
            controller=args.controller)
    s, cs = r["split_us"], r["clear_split_us"]
    print(f"bare mj_step            {r['bare_step_us']:8.2f} us")
    print(f"closed loop, fast       {r['closed_loop_step_us']:8.2f} us   ratio {r['ratio']:.2f}  "
          f"(mujoco {s['mujoco']:.2f}, dynamics queries {s['dynamics_queries']:.2f}, "
          f"linear algebra {s['linear_algebra']:.2f}, rest {s['rest']:.2f})")
    print(f"closed loop, clear      {r['clear_closed_loop_step_us']:8.2f} us   ratio {r['clear_ratio']:.1f}  "
          f"(controller {cs['controller']:.1f}: dynamics queries {cs['dynamics_queries']:.1f}, "
          f"np.linalg {cs['linear_algebra']:.1f}, rest {cs['rest']:.1f})")
    print(f"  in the loop: kernel call {r['kernel_call_in_loop_us']:.2f} us, "
          f"controller call {r['compute_ctrl_in_loop_us']:.2f} us")
    print(f"speed-up                {r['speedup']:8.1f} x")
    for label, e in r["episode"].items():
        print(f"episode {label:6s} {e['duration_s']:4.0f} s   {e['us_per_step']:8.2f} us/step  "
              f"real-time factor {e['real_time_factor']:.1f} (CPU time: {e['real_time_factor_cpu']:.1f})")
    ev = r["energy_vs_hold"]
    print(f"energy vs hold  {args.episode_s:4.0f} s   wall {ev['energy_wall_s']:.3f} s / {ev['hold_wall_s']:.3f} s "
          f"= {ev['ratio']:.2f}  (goal <= 1.5; medians of {args.repeats} interleaved runs)")
    ce = r["clear_episode"]
    print(f"episode hold, clear {ce['duration_s']:.0f} s {ce['us_per_step']:8.2f} us/step  "
          f"real-time factor {ce['real_time_factor']:.2f} (CPU time: {ce['real_time_factor_cpu']:.2f})")
    print(f"load average {r['machine']['loadavg'][0]:.2f} on {r['machine']['cpus']} CPUs")
    if args.json:
        atomic_write_json(args.json, r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
