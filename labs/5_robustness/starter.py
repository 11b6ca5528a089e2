# ---
# jupyter:
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Lab 5 — Robustness: a payload, sensor noise, and what the observer and the estimate buy
#
# **Goals.** After this lab you can
#
# 1. say what a model error does to a model-based hierarchy: a disturbance the controller does not know,
#    seen in the task-1 error as a steady offset that eq. (R2) below predicts without simulating;
# 2. say what measurement noise does: noise through the feedback, into the task forces and the platform's
#    limited wrench;
# 3. predict, before simulating, which task-1 component each of the two grows and which of the two
#    additions of `docs/observer.md` — the disturbance observer or the state estimate — removes it; then
#    measure the four controllers (`nominal`, `observer`, `estimator`, `robust`) and explain what you see.
#
# **Hand in** this notebook run from top to bottom with the `EXERCISE` cells filled in and the questions
# (*Your answer*) answered. `workbench lab check 5 DIR` runs the same episodes in its own process: it grades
# your prediction (5.1) against the simulation, and your measured numbers (5.2) within 2 %. Until your
# prediction is right the check shows no measured value: it says only that the prediction is wrong.
#
# **Time:** about 60 minutes; the notebook runs in about 10 s (with `QUICK = True`, about 8 s, most of it
# starting the simulator).

# %% [markdown]
# ## Background: model errors and noise in a model-based hierarchy (`docs/observer.md`, `docs/controller.md`)
#
# **The task-1 error.** Task 1 is the hierarchy's priority task, $x_1 = [y_e, \text{orientation}, q_1]$: the
# end-effector's horizontal position $y_e$, its orientation (a rotation vector, 3 components) and the
# platform's yaw $q_1$. The trace's `e1` (5 columns, m and rad) is its error, measured on the *simulated*
# state; `task1_metrics(trace)` gives its rms and peak in mm and mrad: `y_e_rms_mm`, `orientation_rms_mrad`
# (of the rotation vector's norm), `yaw_rms_mrad`. (At the arm's reach of about a metre, 1 mm and 1 mrad
# are alike: the lab compares the components in these units.)
#
# **A payload is a disturbance the model does not know.** The simulated plant obeys
#
# $$M(q)\,\ddot q + C(q,\dot q)\,\dot q + g(q) = \tau + \tau_{\mathrm{ext}} \qquad (R1)$$
#
# where $\tau_{\mathrm{ext}}$ is everything the controller's nominal model misses. A payload of mass $m$ at
# the flange adds $\tau_{\mathrm{ext}} = J_p^\top [0, 0, -m g_0]^\top$ ($J_p$ the flange's position
# Jacobian): at a pose, a constant generalized force. The hierarchy cancels the *nominal* $g(q)$ and
# imposes $F_1 = \Lambda_1(a_{1,\mathrm{ff}} - \omega_1^2 e_1 - 2\zeta\omega_1 \dot e_1)$, so task 1 obeys
#
# $$\ddot e_1 + 2\zeta\omega_1 \dot e_1 + \omega_1^2 e_1 = J_1 M^{-1} \tau_{\mathrm{ext}}
#   \quad\Rightarrow\quad e_{1,\mathrm{ss}} = \frac{J_1 M^{-1} \tau_{\mathrm{ext}}}{\omega_1^2}
#   \qquad (R2)$$
#
# a **steady offset**, smaller the stiffer task 1 ($\omega_1 = 40$ rad/s), never zero: a PD law has no
# integral action, and the model-based feedforward is exact only for the model.
#
# **The disturbance observer** estimates $\tau_{\mathrm{ext}}$ from the generalized momentum $p = M \dot q$,
# without measuring accelerations:
#
# $$r(t) = K_O\Big[p(t) - p(0) - \int_0^t (\tau + C^\top \dot q - g + r)\,ds\Big]
#   \quad\Rightarrow\quad \dot r = K_O(\tau_{\mathrm{ext}} - r) \qquad (R3)$$
#
# and the controller applies $\tau - r$: what is left of the disturbance, $\tau_{\mathrm{ext}} - r$, decays as
# $e^{-K_O t}$ ($K_O$ = `OBSERVER_GAIN` = 25 rad/s), and with it the offset of (R2). In discrete time the
# residual of each 1 ms step is $d_k = M_k(\dot q_{k+1} - \dot q_k)/\Delta t - \tau_k + C_k \dot q_k + g_k$,
# filtered: $r_{k+1} = r_k + a\,(d_k - r_k)$, $a = 1 - e^{-K_O \Delta t}$.
#
# **Sensor noise goes through the feedback.** The controller sees $\tilde q = q + n_q$, $\dot{\tilde q} = \dot q
# + n_{\dot q}$ (Gaussian, std `sensor_noise_q_rad`, `sensor_noise_qdot_rad_s`). In the task forces the noise
# is a commanded acceleration
#
# $$\delta a_1 \approx -\omega_1^2\, J_1 n_q - 2\zeta\omega_1\, J_1 n_{\dot q} \qquad (R4)$$
#
# ($\omega_1^2 = 1600$: 0.5 mrad of noise commands 0.8 rad/s²), and the same through task 2, on every 1 ms
# step. It reaches the actuators, among them the platform's thrusters, whose wrench is limited
# (`platform_force_N` = 20 N, `platform_torque_Nm` = 2 N m). The **observer** makes it worse: its residual
# $d_k$ differentiates the measured velocity, $M(n_{\dot q,k+1} - n_{\dot q,k})/\Delta t$, and its filter passes
# a share $a \approx K_O \Delta t$ of it: about $K_O\, M\, n_{\dot q}$ more noise in $\tau$, growing with the gain.
# The **state estimate** (a steady-state Kalman filter per joint, predicting with the nominal model,
# `estimator`) filters the noise before the controller sees it; but where the model is wrong (a payload) its
# prediction is wrong too, and the estimate lags. `robust` is both: the observer on the estimate.
#
# The lab's episodes: the energy swing-up from `q2_0 = 0.3` rad, under a payload of 0.2 kg, and under
# sensor noise of 0.5 mrad and 5 mrad/s (the noise the estimate is designed for), each with the four
# controllers. The noise is seeded (`seed`): the checker's episodes are yours, number for number.

# %% tags=["parameters"]
QUICK = False  # the checker and the tests set this to True: shorter episodes

# %%
import matplotlib.pyplot as plt
import numpy as np

from workbench.analysis.metrics import task1_metrics
from workbench.plant.model import NV
from workbench.references import make
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

#: the lab's episodes (the checker runs the same): the energy swing-up, 3 s in quick mode, 8 s otherwise
REFERENCE = "energy"
RUN = {"q2_0": 0.3, "duration_s": 3.0 if QUICK else 8.0, "seed": 0}
#: the two perturbations of the simulated plant (the controller keeps the nominal model)
PAYLOAD = {"payload_mass_kg": 0.2}
NOISE = {"sensor_noise_q_rad": 5e-4, "sensor_noise_qdot_rad_s": 5e-3}
CONTROLLERS = ("nominal", "observer", "estimator", "robust")
#: the task-1 components, as the rms triples of 5.2 order them: y_e [mm], orientation [mrad], yaw [mrad]
COMPONENTS = ("y_e", "orientation", "yaw")

# %% [markdown]
# ## 5.1 Predict first
#
# **EXERCISE 5.1** Before you simulate anything, predict:
#
# * `payload_component`: which task-1 component (`"y_e"`, `"orientation"` or `"yaw"`) of the **nominal**
#   hierarchy grows most under `PAYLOAD` (rms, in mm and mrad); `payload_kind`: is it mostly a steady
#   `"offset"` or `"noise"` (over the episode's second half, its mean larger than its spread about the mean,
#   or not)? `payload_fix`: which addition holds it better, the disturbance `"observer"` or the state
#   `"estimator"`?
# * `noise_component`: the same component question under `NOISE`; `noise_fix`: the same cure question.
#
# You may compute without simulating: eq. (R2) at the hanging equilibrium of the nominal model
# (`ep = Episode(Scenario())`, `ep.q_eq`; `d = ep.plant.set_state(ep.q_eq, np.zeros(NV))`; the flange's Jacobian
# `jp, _ = ep.plant.ee_jacobian(d)`; `J1` and `Minv` from `ep.controller.decompose(d)`; $\omega_1$ =
# `ep.controller.gains.omega1`), and eq. (R4) for the noise. The check grades all five parts together: until
# all are right it says only that the prediction is wrong, not which part, and no measured number.

# %% tags=["exercise"] exercise="5.1"
ep = Episode(Scenario())  # the nominal model at its hanging equilibrium: no simulation yet
d = ep.plant.set_state(ep.q_eq, np.zeros(NV))
...  # optional: eq. (R2), e_ss = J1 M^-1 tau_ext / omega1^2, with tau_ext = jp.T @ [0, 0, -m g]

payload_component = None  # "y_e", "orientation" or "yaw"
payload_kind = None  # "offset" or "noise"
payload_fix = None  # "observer" or "estimator"
noise_component = None  # "y_e", "orientation" or "yaw"
noise_fix = None  # "observer" or "estimator"

# %% [markdown]
# *Question.* Why do you predict so? One or two sentences for each part.

# %% [markdown] tags=["exercise"] exercise="5.1"
# *Your answer.*

# %% [markdown]
# ## 5.2 Measure it
#
# **EXERCISE 5.2** Write `rms_errors(controller, perturbation)`: one episode of `REFERENCE` in
# `Scenario(controller=controller, **RUN, **perturbation)` (`Episode(sc).run(make(REFERENCE), REFERENCE)`),
# returning its trace and its task-1 rms errors `[y_e_rms_mm, orientation_rms_mrad, yaw_rms_mrad]`
# (`task1_metrics`). Then
#
# * `payload_rms`, `noise_rms`: `{controller: [y_e, orientation, yaw]}` for the four `CONTROLLERS`, under
#   `PAYLOAD` and under `NOISE`;
# * `payload_cut`: the orientation rms, nominal / observer, under the payload;
# * `noise_cut`: the yaw rms, nominal / robust, under the noise; `noise_amplification`: the yaw rms,
#   observer / nominal, under the noise.
#
# Print a table, and plot the orientation error's norm under the payload and the yaw error under the noise
# against time. The check recomputes all 27 numbers (bar: each within 2 %).

# %% tags=["exercise"] exercise="5.2"
def rms_errors(controller, perturbation):
    """One episode: (trace, [y_e_rms_mm, orientation_rms_mrad, yaw_rms_mrad])."""
    ...  # Scenario(controller=controller, **RUN, **perturbation); Episode(sc).run(make(REFERENCE), REFERENCE)


payload_rms = None  # {controller: [y_e, orientation, yaw]} under PAYLOAD, for each of CONTROLLERS
noise_rms = None  # ... under NOISE
payload_cut = None  # orientation rms under the payload, nominal / observer
noise_cut = None  # yaw rms under the noise, nominal / robust
noise_amplification = None  # yaw rms under the noise, observer / nominal

# %% [markdown]
# ## 5.3 Why
#
# *Questions.* (a) Under the payload: compare the nominal offset with eq. (R2). Why is it the orientation
# and not $y_e$? What is left under the observer, and why is it not zero from the start? Why does the
# estimator alone make it *worse*?
# (b) Under the noise: why the yaw? (Try `platform_torque_Nm=100.0` in the scenario.) Why does the observer
# amplify the noise, and what would a higher $K_O$ do? Why does `robust` hold the yaw, and what does it cost
# under the payload?
# (c) One gain for both? Say in two sentences what `docs/observer.md` concludes about $K_O$, and why.

# %% [markdown] tags=["exercise"] exercise="5.3"
# *Your answer.*
