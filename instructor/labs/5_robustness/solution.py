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
ep = Episode(Scenario())
d = ep.plant.set_state(ep.q_eq, np.zeros(NV))
jp, _ = ep.plant.ee_jacobian(d)
dec = ep.controller.decompose(d)
tau_ext = jp.T @ np.array([0.0, 0.0, -9.81 * PAYLOAD["payload_mass_kg"]])
e_ss = dec.J1 @ dec.Minv @ tau_ext / ep.controller.gains.omega1 ** 2  # eq. (R2), m and rad
print(f"eq. (R2): y_e {1e3 * e_ss[0]:.3g} mm, orientation {1e3 * np.linalg.norm(e_ss[1:4]):.3g} mrad, "
      f"yaw {1e3 * e_ss[4]:.3g} mrad")

payload_component = "orientation"  # by far the largest of (R2), and constant at a pose
payload_kind = "offset"
payload_fix = "observer"  # eq. (R3) cancels a constant disturbance; the estimate does not know it either
noise_component = "yaw"  # (R4) saturates the platform's 2 N m; the end-effector's rows are held by the arm
noise_fix = "estimator"  # filters n_q and n_qdot; the observer differentiates n_qdot

# %% [markdown]
# *Question.* Why do you predict so? One or two sentences for each part.

# %% [markdown] tags=["exercise"] exercise="5.1"
# *Your answer.* Eq. (R2) at the hanging pose gives an orientation offset of about 24 mrad for 0.2 kg and
# a y_e offset of half a thousandth of a millimetre: the payload's force is vertical, y_e horizontal, and the
# wrist's small inertia turns the payload's torque into a large $J_1 M^{-1}\tau_{ext}$. It is constant at
# a pose, so an offset; the observer estimates exactly that kind of disturbance (R3), the estimate
# predicts with the same wrong model. Under noise, (R4) commands about 1 rad/s² of noise; the
# arm is fast and holds the end-effector, but the platform's torque is limited to 2 N m, and where the noisy
# command saturates it the yaw is not held. The estimate filters the noise; the observer adds its own.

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
    sc = Scenario(controller=controller, **RUN, **perturbation)
    trace = Episode(sc).run(make(REFERENCE), REFERENCE)
    t1 = task1_metrics(trace)
    return trace, [t1.y_e_rms_mm, t1.orientation_rms_mrad, t1.yaw_rms_mrad]


runs = {(name, c): rms_errors(c, pert) for name, pert in (("payload", PAYLOAD), ("noise", NOISE))
        for c in CONTROLLERS}
payload_rms = {c: runs[("payload", c)][1] for c in CONTROLLERS}
noise_rms = {c: runs[("noise", c)][1] for c in CONTROLLERS}
payload_cut = payload_rms["nominal"][1] / payload_rms["observer"][1]
noise_cut = noise_rms["nominal"][2] / noise_rms["robust"][2]
noise_amplification = noise_rms["observer"][2] / noise_rms["nominal"][2]

print("perturbation controller   y_e rms [mm]  orientation rms [mrad]  yaw rms [mrad]")
for (name, c), (_, (y, o, w)) in runs.items():
    print(f"{name:>12} {c:>10} {y:14.4g} {o:22.4g} {w:15.4g}")
print(f"payload: orientation nominal / observer = {payload_cut:.3g}; noise: yaw nominal / robust = "
      f"{noise_cut:.3g}, observer / nominal = {noise_amplification:.3g}")

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3))
for c in CONTROLLERS:
    tr = runs[("payload", c)][0]
    ax1.plot(tr.t, np.linalg.norm(tr.e1[:, 1:4], axis=1) * 1e3, label=c)
    tr = runs[("noise", c)][0]
    ax2.plot(tr.t, tr.e1[:, 4] * 1e3, label=c, lw=0.8)
ax1.set(xlabel="t [s]", ylabel="|orientation error| [mrad]", title="payload")
ax2.set(xlabel="t [s]", ylabel="yaw error [mrad]", title="sensor noise")
ax1.legend(fontsize=8)
plt.show()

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
# *Your answer.* (a) The nominal offset (about 25 mrad over the second half, rms 26 mrad in 3 s, 27 in 8 s; y_e
# 0.04-0.05 mm, yaw under 0.01 mrad) is what (R2) predicts at the hanging pose, 24 mrad (at rest, `Hold` from `q2_0 =
# 0`: 42.8 and 41.6 mrad in two components for 0.5 kg, against 42.9 and 41.7 predicted); what varies about it is the
# swing moving the payload's lever. The payload pulls vertically and y_e is horizontal; the wrist's small inertia
# makes $J_1 M^{-1}\tau_{ext}$ large in the orientation rows. Under the observer the rms falls about eight-fold (3
# mrad): what is left is the start, where $r$ rises from zero as $1 - e^{-K_O t}$ (40 ms: a 9 mrad peak), and the
# disturbance changing with the swing faster than the observer follows. The estimator predicts with the nominal
# model, which does not know the payload: the estimate lags the true sag, and the controller corrects the lagged
# state (30-32 mrad rms).
# (b) With the platform's torque limit lifted (100 N m) the nominal yaw error falls from about 0.9 to 0.05 mrad: the
# yaw's error is not the noise itself but the noisy torque command (its std 1.7 N m, against 0.3 N m without noise)
# saturating the 2 N m thrusters a quarter of the time, and the yaw is not held meanwhile. The plot shows it in
# bursts, while the swing is fast ($|\dot q_2|$ near its peak), where the saturation is most frequent (a third of the
# samples and more); as the swing grows, so do they (0.9 mrad rms in 3 s, 1.6 in 8 s). The observer's residual
# differentiates the velocity noise and feeds about $K_O M n_{\dot q}$ back (x1.3 on the yaw; x2 without the limit);
# a higher gain feeds more. The estimate filters both noises before the feedback: the yaw falls 12- to 20-fold and
# the platform torque rarely saturates. Its price: under the payload `robust` (3.7 mrad) holds the orientation a
# little worse than `observer` (3.1): the estimate's lag where the model is wrong; and under the noise its y_e and
# orientation are somewhat larger than nominal's (0.17 against 0.12 mm, 0.32 against 0.18 mrad): the estimate is not
# the state, and task 1 feels its error.
# (c) The offset falls as $1/K_O$, but the latency the loop tolerates falls as $1/K_O$ too ($K_O T < \pi/2$), and the
# noise grows with $K_O$: the default 25 rad/s survives the 10 ms latency and leaves the filtering of the noise to
# the estimate.
