# ---
# jupyter:
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Lab 2 — The hierarchy: what the projection and the compensation buy
#
# **Goals.** After this lab you can
#
# 1. state what each of the paper's eqs. 5–10 does in the controller, and which line of
#    `workbench/control/clear.py` computes it;
# 2. switch the null-space projection and the cross-coupling compensation off and on (the controller's
#    attributes `projection` and `compensation`) and measure what each buys in task-1 error under a fast
#    elbow sweep;
# 3. explain the ratio you measure from the equations: compute the *leakage* of task-2 forces into task 1,
#    which the projection makes exactly zero.
#
# **Hand in** this notebook run from top to bottom with the `EXERCISE` cells filled in and the questions
# (*Your answer*) answered. `workbench lab check 2 DIR` checks your ratios against the workbench's own
# measurement (bar 5 %) and that they point the expected way.
#
# **Time:** about 90 minutes; the notebook runs in about 15 s (with `QUICK = True`, a few seconds).

# %% [markdown]
# ## Background: two priorities (paper section 3, eqs. 5–10; `docs/controller.md`)
#
# Task 1, $x_1 = [y_e, \text{orientation}, q_1]$ with Jacobian $J_1$ (5 × 10), must not be disturbed by
# task 2, $x_2 = [q_2, q_4, q_5, q_6, q_7]$ with Jacobian $J_2$ (5 × 10, rows of the identity). With the mass
# matrix $M$:
#
# $$\Lambda_1 = (J_1 M^{-1} J_1^\top)^{-1},\qquad J_1^{M+} = M^{-1} J_1^\top \Lambda_1,\qquad
#   N = I - J_1^\top J_1^{M+\top} \qquad (5)$$
#
# $$\bar J_2 = J_2 N^\top,\qquad \bar J = \begin{bmatrix} J_1 \\ \bar J_2 \end{bmatrix},\qquad
#   v = \bar J \dot q \qquad (6,7)$$
#
# $$\Lambda = (\bar J M^{-1} \bar J^\top)^{-1} = \operatorname{blockdiag}(\Lambda_1, \Lambda_2),\qquad
#   \mu = \Lambda\,(\bar J M^{-1} C - \dot{\bar J})\,\bar J^{-1} \qquad (8)$$
#
# $$\tau = g + \tau_u + \bar J^\top F,\qquad
#   \tau_u = \bar J^\top \begin{bmatrix} \mu_{12} v_2 \\ \mu_{21} v_1 \end{bmatrix} \qquad (9)$$
#
# with the task forces $F_i = \Lambda_i\,(a_{i,\mathrm{ff}} - \omega_i^2 e_i - 2\zeta\omega_i \dot e_i)$
# (critically damped, $\omega_1 = 40$, $\omega_2 = 20$ rad/s). In the coordinates $v$ the closed loop reads
#
# $$\Lambda \dot v + \mu v = \bar J^{-\top}(\tau - g) \;\Rightarrow\;
#   \Lambda_1 \dot v_1 + \mu_{11} v_1 = F_1,\qquad \Lambda_2 \dot v_2 + \mu_{22} v_2 = F_2 \qquad (10)$$
#
# — two decoupled impedances, **if** $\Lambda$ is block diagonal (the projection, eq. 5–8) **and** the
# off-diagonal blocks $\mu_{12}, \mu_{21}$ are cancelled ($\tau_u$, eq. 9).
#
# * Without the projection ($N = I$, $\bar J_2 = J_2$): a task-2 force accelerates task 1 through
#   $\dot v_1 \ni J_1 M^{-1} J_2^\top F_2$. With it, $J_1 M^{-1} \bar J_2^\top = J_1 M^{-1} N J_2^\top = 0$,
#   since $J_1 M^{-1} N = J_1 M^{-1} - (J_1 M^{-1} J_1^\top)\Lambda_1 J_1 M^{-1} = 0$: the *dynamically
#   consistent* null space.
# * Without $\tau_u$: task 1 feels $\mu_{12} v_2$, a Coriolis coupling linear in the velocities, times the
#   task-2 velocity.
#
# The controller (`ep.controller`) has the switches `projection` (True/False) and `compensation`
# (`"tau_u"`/`"none"`). `workbench validate` runs the decoupling sweep: both elbows swept at 2 Hz, ±0.3
# rad, 90° apart, with the projection on and off; its `ratio` is the smaller of the two error ratios
# (y_e and orientation).

# %% tags=["parameters"]
QUICK = False  # the checker and the tests set this to True: shorter sweeps

# %%
import inspect
import math

import matplotlib.pyplot as plt
import numpy as np

from workbench.analysis.metrics import task1_metrics
from workbench.analysis.validation import decoupling
from workbench.plant.equilibrium import consistent_configuration
from workbench.plant.model import NV
from workbench.plant.tasks import M1
from workbench.references.builtins import Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

#: the elbow sweep (that of `workbench validate`, shorter in quick mode); the checker measures with the same
SWEEP = {"duration_s": 3.0 if QUICK else 10.0, "frequency_hz": 2.0, "amplitude": 0.3}

# %% [markdown]
# Read how `workbench validate` measures the decoupling: its scenario (why are the platform's limits
# lifted?), the sweep, and the ratio.

# %%
print(inspect.getsource(decoupling))

# %% [markdown]
# ## 2.1 The projection
#
# **EXERCISE 2.1** Write `task1_errors(projection, compensation)`: one episode of the sweep `SWEEP` in
# `decoupling`'s scenario with the controller's `projection` and `compensation` set, returning its trace and
# the max task-1 errors (`task1_metrics(trace)`: `y_e_max_mm`, `orientation_max_mrad`). Run all four
# combinations, print a table, and compute `ratio_projection`: as `decoupling` does, the smaller of the two
# ratios *without / with* the projection (compensation on).

# %% tags=["exercise"] exercise="2.1"
def task1_errors(projection, compensation="tau_u"):
    sc = Scenario(q2_0=0.1, duration_s=SWEEP["duration_s"], rate_limit=math.inf, accel_limit=math.inf,
                  platform_force_N=1000.0, platform_torque_Nm=100.0)
    ep = Episode(sc)
    ep.controller.projection = projection
    ep.controller.compensation = compensation
    trace = ep.run(Sine(SWEEP["frequency_hz"], SWEEP["amplitude"], math.pi / 2, ramp_s=0.5), "sweep")
    t1 = task1_metrics(trace)
    return trace, (t1.y_e_max_mm, t1.orientation_max_mrad)


runs = {(p, c): task1_errors(p, c) for p in (True, False) for c in ("tau_u", "none")}
print("projection compensation   y_e max [mm]   orientation max [mrad]")
for (p, c), (_, (y, o)) in runs.items():
    print(f"{p!s:>10} {c:>12} {y:14.4g} {o:16.4g}")
with_, without = runs[(True, "tau_u")][1], runs[(False, "tau_u")][1]
ratio_projection = min(without[0] / with_[0], without[1] / with_[1])
print(f"ratio (projection off / on) = {ratio_projection:.4g}")

fig, ax = plt.subplots(figsize=(8, 3))
for (p, c), (trace, _) in runs.items():
    ax.semilogy(trace.t, np.abs(trace.e1[:, 0]) * 1e3 + 1e-9, label=f"projection {p}, {c}")
ax.set_xlabel("t [s]")
ax.set_ylabel("|y_e| [mm]")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# *Question.* With the projection and the compensation on, the error is not zero. Where does what is left
# come from? (Look at how it grows with the sweep frequency, and at what the simulation does each 1 ms.)

# %% [markdown] tags=["exercise"] exercise="2.1"
# *Your answer.* Eq. 10 decouples the continuous-time closed loop exactly (a perfect model); what is left is
# the implementation: the torque is computed at the start of each 1 ms step and held (zero-order hold),
# MuJoCo integrates with explicit Euler, and the reference's feedforward is sampled. These errors grow
# with the time derivatives of the motion: ~0.0004 mm at 0.5 Hz, 0.003 mm at 1 Hz, 0.04 mm at 2 Hz.

# %% [markdown]
# ## 2.2 The compensation
#
# **EXERCISE 2.2** `ratio_compensation`: the smaller of the y_e and orientation ratios *without / with*
# $\tau_u$, the projection on.

# %% tags=["exercise"] exercise="2.2"
off = runs[(True, "none")][1]
ratio_compensation = min(off[0] / with_[0], off[1] / with_[1])
print(f"ratio (compensation off / on) = {ratio_compensation:.4g}: y_e x{off[0] / with_[0]:.3g}, "
      f"orientation x{off[1] / with_[1]:.3g}")

# %% [markdown]
# *Question.* Which term of eqs. 8–10 disturbs task 1 when $\tau_u$ is off? Why does it grow with the
# sweep's speed? Without the projection, does $\tau_u$ still help — and why would you not expect it to?

# %% [markdown] tags=["exercise"] exercise="2.2"
# *Your answer.* $\mu_{12} v_2$: $\mu$ is linear in $\dot q$ (through $C$ and $\dot{\bar J}$) and multiplies
# the task-2 velocity, so the disturbance grows roughly with the square of the sweep's speed (the swing's
# own velocity is in $\mu$ too): the orientation error is 4, 13 and 41 mrad at 0.5, 1 and 2 Hz. Without the projection
# $\Lambda$ is not block diagonal and eq. 10 does not hold: $\tau_u$, derived for the decoupled form, no
# longer cancels the coupling (3.0 against 3.2 mm), the inertial leakage (2.3) dominates.

# %% [markdown]
# ## 2.3 Why: the leakage
#
# **EXERCISE 2.3** At the swinging state `q = consistent_configuration(plant, task1, 0.3)` (at rest),
# compute the task-1 acceleration per unit task-2 force, $\|J_1 M^{-1} \bar J_2^\top\|_F$, from the
# controller's decomposition (`ctrl.decompose(d)` with `d = plant.set_state(q, np.zeros(NV))`: fields
# `J1`, `Minv`, `J_bar`; $\bar J_2$ = `J_bar[M1:]`), with the projection on (`leak_with`) and off
# (`leak_without`).

# %% tags=["exercise"] exercise="2.3"
ep = Episode(Scenario())
plant, ctrl = ep.plant, ep.controller
q = consistent_configuration(plant, ctrl.task1, 0.3)
d = plant.set_state(q, np.zeros(NV))


def leak(projection):
    ctrl.projection = projection
    dec = ctrl.decompose(d)
    return float(np.linalg.norm(dec.J1 @ dec.Minv @ dec.J_bar[M1:].T))


leak_with, leak_without = leak(True), leak(False)
ctrl.projection = True
print(f"||J1 M^-1 J_bar2^T||: with the projection {leak_with:.2g}, without {leak_without:.4g}")

# %% [markdown]
# *Question.* Put 2.1 and 2.3 together: why is the ratio of 2.1 about two orders of magnitude, and not
# infinite?

# %% [markdown] tags=["exercise"] exercise="2.3"
# *Your answer.* Without the projection the task-2 forces reach task 1 through a leakage of order 30
# (2.3): the error is set by the leakage and the task-1 stiffness. With it the leakage is rounding
# (1e-13), so what remains is the implementation error of 2.1; the ratio compares that small but finite
# error with the leaked one (about 80 on y_e, about 3000 on the orientation; the ratio is the smaller).
# A faster sweep leaks more, but its implementation error grows faster still: the ratio falls with it.
