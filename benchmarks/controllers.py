"""The cost of each controller variant per closed-loop step, against a bare ``mj_step``, in one run.

For each variant (``nominal``, ``observer``, ``estimator``, ``robust``): one ``hold`` episode of
``--episode-s`` on the nominal plant (``Episode.run``: the reference, the shaping, the record
included), wall time per step; and ``mj_step`` alone from the same swinging state.  Rounds are
interleaved (``--repeats``), medians reported, so the machine's load touches every ratio alike:

    python benchmarks/controllers.py [--episode-s 15] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from workbench.plant.model import Plant
from workbench.references.builtins import Hold
from workbench.scenario import CONTROLLERS, Scenario
from workbench.sim.runner import Episode


def bare_step_us(plant: Plant, steps: int) -> float:
    """``mj_step`` from a swinging state, no controller [us per step]."""
    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[:] = plant.home_q
    d.qpos[1] = 0.3
    mujoco.mj_forward(m, d)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return (time.perf_counter() - t0) / steps * 1e6


def episode_step_us(episode: Episode) -> float:
    """One ``hold`` episode's wall time per step [us]."""
    n = int(round(episode.scenario.duration_s / episode.plant.dt))
    t0 = time.perf_counter()
    trace = episode.run(Hold(), "hold")
    assert trace.status == "ok", trace.reason
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episode-s", type=float, default=15.0)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    plant = Plant.load()
    episodes = {c: Episode(Scenario(q2_0=0.3, duration_s=args.episode_s, controller=c), plant=plant)
                for c in CONTROLLERS}
    for ep in episodes.values():  # compile (or load the kernels from numba's cache) before timing
        Episode(ep.scenario.replace(duration_s=0.05), plant=plant, controller=ep.controller).run(Hold(), "warm")
    n = int(round(args.episode_s / plant.dt))
    rows: dict[str, list[float]] = {"bare": [], **{c: [] for c in CONTROLLERS}}
    for _ in range(args.repeats):
        rows["bare"].append(bare_step_us(plant, n))
        for c, ep in episodes.items():
            rows[c].append(episode_step_us(ep))
    bare = statistics.median(rows["bare"])
    print(f"bare mj_step: {bare:.2f} us a step (median of {args.repeats})")
    for c in CONTROLLERS:
        med = statistics.median(rows[c])
        print(f"{c:>10}: {med:.2f} us a step, {med / bare:.2f}x bare "
              f"(spread {min(rows[c]) / bare:.2f}-{max(rows[c]) / bare:.2f}x)")
    print(f"({np.__name__} {np.__version__}, mujoco {mujoco.__version__}; {args.episode_s:g} s hold episodes)")


if __name__ == "__main__":
    main()
