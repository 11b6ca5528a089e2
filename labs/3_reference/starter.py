# ---
# jupyter:
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Lab 3 — Your own swing-up reference
#
# **Goals.** After this lab you can
#
# 1. write a swing-up reference: a class with `reset(scenario)` and `__call__(t, q, qdot) -> (q5_ref, q7_ref)`;
# 2. rank it against the shipped references with `workbench compare --reference my_reference.py:MyReference`;
# 3. state its **optimality gap** — its peak swing over the optimum's on the same scenario — and say what
#    limits it.
#
# **The bar:** from every initial angle the notebook runs, your reference reaches **at least 50 %** of the
# optimum's peak |q2| (the optimum: `trajopt`, the trajectory optimisation's solution replayed on the same
# scenario: 15 s, passive swing, references in [-1, 1] rad at ≤ 1.2 rad/s).
#
# **Hand in** this notebook run from top to bottom, your `my_reference.py` beside it, and your answers to
# the questions (*Your answer*), including your optimality gap. `workbench lab check 3 DIR` replays your
# reference and the optimum and says, per initial angle, "your reference reaches X rad, Y % of the optimum;
# the bar is 50 %".
#
# **Time:** about two hours. The notebook runs in about 30 s (with `QUICK = True`, about 10 s).

# %% [markdown]
# ## Background
#
# **The protocol** (docs/references.md, "Writing one"). A reference sees what a sensor would give — the time and
# the ten coordinates and their rates — and returns the elbow references of task 2:
#
# ```python
# class MyReference:
#     rate_hz = 100                     # optional: called at 100 Hz, held in between
#     def reset(self, scenario): ...    # once before each episode
#     def __call__(self, t, q, qdot):   # -> (q5_ref, q7_ref) [rad]
# ```
#
# The workbench shapes what you return: clamped to [-1, 1] rad, the rate to 1.2 rad/s, the acceleration to
# 10 rad/s². The hierarchy (lab 2) keeps task 1 — the end-effector — undisturbed whatever you ask.
#
# **The swing as a forced pendulum** (`docs/energy_law.md`). With task 1 held and the elbows at
# $\alpha_5, \alpha_7$ from home, the swing angle $x$ (weighted by inertia) obeys
#
# $$M_{r,00}\,\ddot x + K_{00}\,x = b_5\,\alpha_5 + b_7\,\alpha_7,
#   \qquad b_5 \approx -6.7,\; b_7 \approx -2.3\ \mathrm{N\,m/rad}.$$
#
# The elbows put energy in at the rate $\dot E = \dot x\,(b_5\alpha_5 + b_7\alpha_7)$, with both $b_j < 0$:
# energy goes in while the elbows are **bent** to the side opposite to the swing's velocity ($\alpha_j$ of
# the opposite sign to $\dot x$). But what you return is not where the elbows are: driven from bound to
# bound, the rate limit needs about half a swing to cross, so they lag your command by a quarter swing
# and more. Commanded to the bounds, the sign that pumps is therefore **with** the swing's velocity:
# `q5 = q7 = +sign(q2_dot)` pumps (from 0.1 rad to 0.41 rad in 15 s), while `-sign(q2_dot)`, against
# it, damps the swing (0.1 rad down to 0.05 rad). Two things from lab 1 matter: the period (2.48 s:
# half a swing is 1.24 s, about the time the rate limit needs to cross from one bound to the other) and
# the equilibrium's shift when the elbows bend (the swing swings about a moving centre).
#
# **The optimum** (`baselines/trajopt`): CasADi/IPOPT maximises |q2(15 s)| over the elbow trajectories
# under the same limits; `workbench compare` divides every reference's peak by the one that declares
# `is_optimum` (trajopt): the `optimality_gap` column of `metrics.json`.

# %% tags=["parameters"]
QUICK = False  # the checker and the tests set this to True: one initial angle, fewer references

# %%
import json
import subprocess
import sys

import matplotlib.pyplot as plt
import numpy as np

from workbench import references
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

REFERENCE = "my_reference.py:MyReference"  # the file beside this notebook
ANGLES = [0.1] if QUICK else [0.1, 0.0, -0.05]  # initial swing angles [rad] (those with a shipped optimum)
SHIPPED = ["energy", "trajopt"] if QUICK else ["sac", "energy", "trajopt"]
OUT = "compare-quick" if QUICK else "compare"  # the comparison's folder (a quick run's beside a full run's)

# %% [markdown]
# ## 3.1 Write it
#
# **EXERCISE 3.1** Open `my_reference.py` (beside this notebook) and write `MyReference`: the elbows
# should pump the swing up to at least half of what the optimum reaches, from rest (`q2_0 = 0`) too. Run
# the next cells after each change (the file is read afresh each time). Start simple; the plots show what
# the elbows did and what the swing's energy did.

# %% [markdown] tags=["exercise"] exercise="3.1"
# *Your notes.*

# %%
mine = references.make(REFERENCE)
trace = Episode(Scenario(q2_0=ANGLES[0])).run(mine, "MyReference")
print(f"MyReference from q2_0 = {ANGLES[0]}: status {trace.status}" + (f" ({trace.reason})" if trace.reason else ""))
if len(trace.t):  # a reference that raised at t = 0 left no step to plot: its error is the line above
    print(f"peak |q2| {np.abs(trace.q[:, 1]).max():.3f} rad")
    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    axes[0].plot(trace.t, trace.q[:, 1])
    axes[0].set_ylabel("q2 [rad]")
    axes[1].plot(trace.t, trace.ref[:, 0], label="q5_ref (shaped)")
    axes[1].plot(trace.t, trace.ref[:, 1], label="q7_ref (shaped)")
    axes[1].plot(trace.t, trace.ref_raw[:, 0], ":", label="q5 asked")
    axes[1].set_ylabel("elbows [rad]")
    axes[1].legend(fontsize=8)
    axes[2].plot(trace.t, trace.energy)
    axes[2].set_ylabel("swing energy [J]")
    axes[2].set_xlabel("t [s]")
    plt.show()

# %% [markdown]
# ## 3.2 Rank it
#
# `workbench compare` runs every reference from every initial angle, each episode in its own process, and
# writes `compare/metrics.json` (and a PDF report; `--no-render` skips its filmstrip; with `QUICK = True`
# the folder is `compare-quick/`, so a quick check never overwrites a full run's). You can run the same
# command in a terminal.

# %%
cmd = ["compare", "--reference", REFERENCE]
for name in SHIPPED:
    cmd += ["--reference", name]
for a in ANGLES:
    cmd += ["--q2-0", str(a)]
cmd += ["--no-render", "--out", OUT]
print("$ workbench " + " ".join(cmd))
run = subprocess.run([sys.executable, "-m", "workbench", *cmd], capture_output=True, text=True)
print(run.stdout[-4000:], run.stderr[-2000:])

# %%
with open(f"{OUT}/metrics.json") as fh:
    metrics = json.load(fh)
for a in ANGLES:
    rows = sorted((m for m in metrics if abs(m["scenario"]["q2_0"] - a) < 1e-9),
                  key=lambda m: -(m["peak_q2_rad"] or 0.0))
    print(f"from q2_0 = {a:+g} rad:")
    for rank, m in enumerate(rows, 1):
        gap = m["optimality_gap"]
        print(f"  {rank}. {m['reference']:12} peak {m['peak_q2_rad'] or float('nan'):.3f} rad   "
              f"gap {gap if gap is not None else float('nan'):.3f}   status {m['status']}")
my_gaps = {m["scenario"]["q2_0"]: m["optimality_gap"] for m in metrics if m["reference"] == "MyReference"}
print("your optimality gaps:", my_gaps)

# %% [markdown]
# ## 3.3 Report
#
# *Question.* Your optimality gap from each angle, and where your reference ranks. Compare your elbow
# commands with the optimum's (`compare/traces/trajopt_q2_+0.100.npz`, `Trace.load`): what does the
# optimum do that yours does not? What limits both?

# %% [markdown] tags=["exercise"] exercise="3.1"
# *Your answer.*
