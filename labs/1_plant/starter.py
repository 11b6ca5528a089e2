# ---
# jupyter:
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Lab 1 — The plant: the swing, its period, and the arm's pose
#
# **Goals.** After this lab you can
#
# 1. read `workbench validate` and say what each of its lines checks;
# 2. linearise the closed loop with python-control and find the swing among its poles;
# 3. explain the swing period with a pendulum, and say why a point mass at the centre of mass gets it wrong;
# 4. move the arm's home pose, **predict** the new period before simulating, and confirm it in simulation
#    within 1 %.
#
# **Hand in** this notebook, run from top to bottom, with the cells marked `EXERCISE` filled in and the
# questions marked *Your answer* answered in a few sentences. `workbench lab check 1 DIR` runs it
# headless and tells you, per exercise, what passes, the value it measured and the bar.
#
# **Time:** about 90 minutes. The notebook runs in under a minute (with `QUICK = True`, a few seconds).

# %% [markdown]
# ## Background
#
# **The plant** (`models/sam.xml`, `docs/plant.md`): a platform hangs from a fixed point on a 1 m cable;
# three hinges at the suspension, `q1` (about z, the platform's yaw), `q2` (about y: **the swing**) and
# `q3` (about x); below the platform a 7-joint Kinova Gen3 arm, `q4 … q10`, mounted base down. Its
# equations of motion are those of any rigid multibody system (paper eq. 2):
#
# $$M(q)\,\ddot q + C(q,\dot q)\,\dot q + g(q) = \tau .$$
#
# The swing axis has no motor: in the workbench's default `passive` mode the controller makes
# $\tau_{q_2} = 0$ exactly. The hierarchical controller (lab 2, paper eqs. 5–10) holds **task 1** — the
# end-effector's sideways position $y_e$, its orientation and the platform yaw $q_1$ — and, below it,
# **task 2** — the arm joints, with the elbow references $q_{5,\mathrm{ref}}, q_{7,\mathrm{ref}}$ set by a
# swing-up reference (labs 3, 4). Holding the end-effector's orientation while the platform swings
# means the wrist counter-rotates: about the home pose $q_{10} = q_2 - q_5 - q_7$.
#
# **The closed loop, linearised.** With the state $x = (q, \dot q)$ (20 numbers) and the input
# $r = (q_{5,\mathrm{ref}}, q_{7,\mathrm{ref}})$, plant and controller together are $\dot x = f(x, r)$.
# About the hanging equilibrium $x_{eq}$ (at rest, $g_{q_2} = 0$):
#
# $$\delta\dot x = A\,\delta x + B\,\delta r, \qquad A = \partial f/\partial x, \quad B = \partial f / \partial r,$$
#
# which `workbench.analysis.linearise.linearise` computes by central differences through MuJoCo and the
# controller and hands to python-control as a `StateSpace`. Each complex pole pair
# $\lambda = -\zeta\omega_n \pm i\,\omega_n\sqrt{1-\zeta^2}$ is a mode with natural frequency $\omega_n$,
# damping ratio $\zeta$ and period $T = 2\pi/\operatorname{Im}\lambda$; its eigenvector says which
# coordinates move.
#
# **A pendulum.** A rigid body swinging about a pivot obeys $I\ddot\theta + m g d\,\sin\theta = 0$, so for
# small swings $T = 2\pi\sqrt{I/(m g d)}$: $I$ its inertia about the pivot, $d$ the pivot-to-centre-of-mass
# distance. For the swing of this plant, the inertia is the mass matrix's $M_{22}$ at the equilibrium and
# the gravity stiffness $m g d$ is $\partial g_{q_2}/\partial q_2$ along the states the controller keeps
# (task 1 satisfied: `consistent_configuration`). A point mass at the centre of mass has $I = m d^2$:
# $T = 2\pi\sqrt{d/g}$.
#
# **What `workbench validate` checks:** the model's masses, lengths and inertias against the documented
# ones; the swing period simulated (a 0.01 rad swing under the controller, zero crossings of $q_2$) beside
# the linearised one; four identities of the controller (lab 2); and the decoupling sweep (lab 2).

# %% tags=["parameters"]
QUICK = False  # the checker and the tests set this to True: shorter runs

# %%
import json
import math
import subprocess
import sys

import control
import matplotlib.pyplot as plt
import numpy as np

from workbench.analysis.linearise import linearise, measured_period
from workbench.labs.tools import PosedEpisode
from workbench.plant.equilibrium import consistent_configuration
from workbench.plant.model import JOINT_NAMES, Q2
from workbench.references.builtins import Hold
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

RUN_S = 6.0 if QUICK else 12.0  # length of the period runs [s]
VALIDATE_JSON = "validate-quick.json" if QUICK else "validate.json"  # a quick run writes beside a full run's

# %% [markdown]
# ## 1.1 What `workbench validate` says
#
# The next cell runs `workbench validate --json validate.json` (you may run it in a terminal too) and
# loads its results (`validate-quick.json` with `QUICK = True`). Read its lines.

# %%
run = subprocess.run([sys.executable, "-m", "workbench", "validate", "--json", VALIDATE_JSON],
                     capture_output=True, text=True, check=True)
print(run.stdout)
with open(VALIDATE_JSON) as fh:
    validate = json.load(fh)
print("keys:", ", ".join(validate))

# %% [markdown]
# **EXERCISE 1.1** From validate's results: the simulated small-oscillation period of the swing [s] and
# the total mass of the plant [kg].

# %% tags=["exercise"] exercise="1.1"
T_validate_s = None  # the simulated swing period [s], from validate's results
total_mass_kg = None  # the plant's total mass [kg]

# %% [markdown]
# ## 1.2 The linearised swing mode (python-control)
#
# `linearise(Episode(Scenario()))` linearises the closed loop about the hanging equilibrium; `lin.sys` is a
# python-control `StateSpace` with 20 states (`q1..q10`, `qd1..qd10`) and the inputs `q5_ref, q7_ref`.
# `control.damp(lin.sys)` lists its poles with $\omega_n$ and $\zeta$.

# %%
episode = Episode(Scenario())
lin = linearise(episode)
print(f"{lin.sys.nstates} states, inputs {lin.sys.input_labels}; equilibrium residual {lin.residual:.1e}")
wn, zeta, poles = control.damp(lin.sys, doprint=False)
for w, z, p in sorted(zip(wn, zeta, poles, strict=True), key=lambda t: t[0]):
    if p.imag >= 0:
        print(f"  pole {p.real:+9.3f} {p.imag:+9.3f}j   wn {w:7.3f} rad/s   zeta {z:+.3f}")

# %% [markdown]
# **EXERCISE 1.2** Find the swing among the poles: the oscillatory pair whose eigenvector (of
# `lin.sys.A`, its first ten entries, the positions) moves `q2` the most. Its period `T_linear_s` [s] and
# damping ratio `zeta_swing`. (`lin.swing_mode()` does this for you; write it yourself first, then compare.)

# %% tags=["exercise"] exercise="1.2"
# vals, vecs = np.linalg.eig(lin.sys.A): pick the pole with vals.imag > 0 whose eigenvector moves q2 most
T_linear_s = None  # [s]
zeta_swing = None  # damping ratio

# %% [markdown]
# *Question.* The swing's damping ratio is zero; the other modes are damped. By what, and why not the
# swing? Which coordinates does the swing move besides `q2`, and why?

# %% [markdown] tags=["exercise"] exercise="1.2"
# *Your answer.*

# %% [markdown]
# ## 1.3 The pendulum behind it
#
# **EXERCISE 1.3** Two estimates of the period: `T_point_s`, a point mass at the centre of mass
# (`plant.com(q)`, `plant.pivot()`); and `T_compound_s` $= 2\pi\sqrt{M_{22}/k}$ with
# $M_{22}$ = `plant.mass_matrix_at(q_eq)[Q2, Q2]` and $k = \partial g_{q_2}/\partial q_2$ by a central
# difference along `consistent_configuration(plant, task1, q2)` (`plant.gravity(q)[Q2]`). Gravity:
# `-plant.model.opt.gravity[2]`.

# %% tags=["exercise"] exercise="1.3"
plant, task1, q_eq = episode.plant, episode.controller.task1, episode.q_eq
g = -plant.model.opt.gravity[2]
T_point_s = None  # 2 pi sqrt(d / g) [s]
T_compound_s = None  # 2 pi sqrt(M22 / k) [s]

# %% [markdown]
# *Question.* Why is the point mass's period shorter? Why does the compound pendulum get the closed loop's
# period so closely, although the arm is not rigid (the wrist turns as the platform swings)?

# %% [markdown] tags=["exercise"] exercise="1.3"
# *Your answer.*

# %% [markdown]
# ## 1.4 Another pose: predict first
#
# Hold the elbows at other angles: `Hold(q5, q7)` as the reference. `PosedEpisode(scenario, q5, q7)` is an
# `Episode` whose `q_eq` is the hanging equilibrium **at that pose** (bending the elbows shifts the centre
# of mass sideways, so the swing hangs at another `q2`) and whose episodes start at rest 0.01 rad from it,
# task 1 satisfied. Read its source (`PosedEpisode??`) to see how.
#
# **EXERCISE 1.4** Choose `POSE = (q5, q7)` (each in [-1, 1] rad) that moves the period by **at least 2 %**,
# and **predict** its period `T_predicted_s` before you simulate: with the linearisation about the new
# equilibrium (`linearise(posed)`), or with the compound pendulum there. The check compares it with the
# workbench's simulation at your pose: bar 1 %. Until your prediction is within the bar, the check says
# only that it is not: not the simulated period, nor by how much, nor which way.

# %% tags=["exercise"] exercise="1.4"
POSE = None  # (q5, q7) [rad]
# posed = PosedEpisode(Scenario(duration_s=RUN_S), *POSE)
T_predicted_s = None  # your prediction [s], before simulating

# %% [markdown]
# ## 1.5 Simulate it
#
# **EXERCISE 1.5** Run `posed` with `Hold(*POSE)` and measure the period from the upward zero crossings of
# `q2 - q2_eq` (`measured_period(trace.t, x)`): `T_simulated_s` [s]. Is it `"shorter"` or `"longer"` than
# at home? (`period_change`.) Plot `q2` of both poses.

# %% tags=["exercise"] exercise="1.5"
T_simulated_s = None  # [s]
period_change = None  # "shorter" or "longer" than at home

# %% [markdown]
# *Question.* Why does your pose change the period the way it does? Use the compound pendulum: what
# happens to $M_{22}$, to $k$ and to $d$?

# %% [markdown] tags=["exercise"] exercise="1.5"
# *Your answer.*
