"""The disturbance observer's gain against what it must reject and the latency it must tolerate.

For each observer bandwidth ``K_O`` (0: the nominal hierarchy), one energy-law episode (15 s
from q2(0) = 0.1 rad) per perturbation of the simulated plant, one at a time: the largest
task-1 orientation error [mrad] (``-`` where the episode diverged), then the largest actuation
delay [ms] of 0, 1, 2, ... that it survives.  The task-1 goal is 2 mrad.  This is the
measurement behind the default gain (``docs/observer.md``, "The gain"):

    python benchmarks/observer.py            # the table (about two minutes on 2 cores)
    python benchmarks/observer.py --gains 0,30,1000
    python benchmarks/observer.py --gains 25 --arm-gain 1000 --latency-ms 10   # the arm's own gain, a known latency
"""

from __future__ import annotations

import argparse

import numpy as np

from workbench.control.factory import make_controller
from workbench.plant.model import Plant
from workbench.references import make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

PERTURBATIONS = {
    "payload 0.2 kg": {"payload_mass_kg": 0.2},
    "mass x1.1": {"mass_scale": 1.1},
    "damping 0.05": {"joint_damping_Nms": 0.05},
    "friction 0.05": {"joint_friction_Nm": 0.05},
    "delay 10 ms": {"delay_ms": 10.0},
}


#: the observer's other options for every row (``--arm-gain``, ``--latency-ms``)
OPTIONS: dict[str, float] = {}


def orientation_error(gain: float, plant: Plant, **perturbation: float) -> float | None:
    """Max ``|rotvec(R R_ref^T)|`` [mrad] of one energy episode, ``None`` where it did not finish."""
    sc = Scenario(**perturbation)
    if gain == 0.0 and not OPTIONS:
        ctrl = make_controller(plant, mode=sc.mode)
    else:
        ctrl = make_controller(plant, mode=sc.mode, name="observer", observer_gain=gain, **OPTIONS)
    trace = Episode(sc, plant=plant, controller=ctrl).run(make("energy"), "energy")
    if trace.status != "ok":
        return None
    return float(np.max(np.linalg.norm(trace.e1[:, 1:4], axis=1)) * 1e3)


def largest_delay(gain: float, plant: Plant, up_to: int = 20) -> int:
    """The largest whole-ms actuation delay, from 0 up, under which the episode still finishes."""
    last = -1
    for ms in range(up_to + 1):
        if orientation_error(gain, plant, delay_ms=float(ms)) is None:
            break
        last = ms
    return last


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--gains", default="0,10,20,25,30,50,100,300,1000", help="observer bandwidths K_O [rad/s]")
    p.add_argument("--arm-gain", type=float, default=None, help="the arm joints' own K_O [rad/s]")
    p.add_argument("--latency-ms", type=float, default=0.0, help="the latency the observer assumes [ms]")
    args = p.parse_args()
    if args.arm_gain is not None:
        OPTIONS["arm_observer_gain"] = args.arm_gain
    if args.latency_ms:
        OPTIONS["latency_s"] = args.latency_ms * 1e-3
    gains = [float(g) for g in args.gains.split(",")]
    plant = Plant.load()
    print(f"{'K_O [rad/s]':>11} " + " ".join(f"{name:>15}" for name in PERTURBATIONS) + f" {'max delay [ms]':>15}")
    for g in gains:
        cells = []
        for pert in PERTURBATIONS.values():
            e = orientation_error(g, plant, **pert)
            cells.append("-" if e is None else f"{e:.2f}")
        print(f"{g:>11g} " + " ".join(f"{c:>15}" for c in cells) + f" {largest_delay(g, plant):>15d}", flush=True)


if __name__ == "__main__":
    main()
