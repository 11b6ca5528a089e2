# ---
# jupyter:
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Lab 4 — Learning against optimisation
#
# **Goals.** After this lab you can
#
# 1. train a Soft Actor-Critic policy on the workbench's Gymnasium environment with a small budget, and
#    measure its **optimality gap** against the trajectory optimisation's optimum;
# 2. say what the shipped policy's much larger budget bought;
# 3. run a small **model-mismatch study** — the simulated platform heavier or lighter than the model the
#    controller and the references were designed on — and rank the references by robustness.
#
# **Hand in** this notebook run from top to bottom, the `EXERCISE` cells filled in and the questions
# (*Your answer*) answered. `workbench lab check 4 DIR` replays the policy your run saved, the shipped one
# and the optimum, and the study's episodes, and compares them with your numbers (bar 1 %).
#
# **Time:** about 90 minutes. The notebook runs in about two minutes, most of it training (with
# `QUICK = True`: a few hundred steps, about 15 s).

# %% [markdown]
# ## Background
#
# **The learning problem** (paper sections 4–5; `workbench/sim/env.py`, `baselines/sac/`). The environment
# `workbench/SwingUp-v0` runs the same closed loop as every episode (controller at 1 kHz); the agent acts at
# 10 Hz. Observation $s = (q, \dot q)$ (20 numbers); action $a = (q_{5,\mathrm{ref}}, q_{7,\mathrm{ref}})$,
# shaped like every reference's; an episode lasts 15 s (150 actions). The reward `paper` is
# $r = e^{-5|q_2 - 1|}$; `energy` (the default) adds the rise of the swing's equivalent amplitude and a
# task-1 error penalty. Soft Actor-Critic maximises the return plus the policy's entropy,
#
# $$J(\pi) = \mathbb E_\pi \Big[\sum_t \gamma^t \big(r(s_t, a_t) + \alpha\,\mathcal H(\pi(\cdot\mid s_t))\big)\Big],$$
#
# off-policy, from a replay buffer, with two Q networks and a stochastic actor; at test time the action is
# the actor's mean. The shipped policy (`models/sac/`) took 46,613 agent steps (310 episodes, 29 minutes on
# one core) with 4 × 256 networks.
#
# **The optimum** (`baselines/trajopt`) is an open-loop plan: the elbow trajectory that maximises |q2| at
# 15 s, computed on the nominal model and replayed with feedforward. The energy law (`baselines/energy.py`)
# and the SAC policy are feedback laws: they read the swing's state.
#
# **Model mismatch.** The study scales the **simulated** platform's mass and inertia (a copy of
# `models/sam.xml`: `perturbed_model`) while the controller computes with the nominal model
# (`NominalModelController`: the state is copied into the nominal model's data each step, so its
# $g$, $M$, $\Lambda$, $\mu$ are the nominal ones) and the references keep theirs (trajopt's plan and the
# energy law's lever come from the shipped MJCF; the policy sees only $q, \dot q$): `mismatch_episode`.

# %% tags=["parameters"]
QUICK = False  # the checker and the tests set this to True: a few hundred training steps, two plants

# %%
import csv
import json
import shutil
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from baselines.sac.config import SACConfig
from baselines.sac.training import train
from workbench import references
from workbench.analysis.linearise import linearise
from workbench.labs.tools import mismatch_episode, perturbed_model
from workbench.paths import SAC_DIR
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

TRAIN_STEPS = 300 if QUICK else 8000  # agent steps of your run (the shipped policy: 46,613)
# your run's checkpoints and policy set, made afresh each time (a quick run's beside a full run's, never over it)
RUN = Path("runs/lab4-quick" if QUICK else "runs/lab4")
POLICY_FILE = str(RUN / "policy" / "policy.zip")
MASS_SCALES = [1.0, 2.0] if QUICK else [0.5, 1.0, 1.5, 2.0]  # the simulated platform's mass x
Q2_0 = 0.1


def peak(reference, episode=None):
    """Peak |q2| of one 15 s episode from Q2_0 (nominal plant unless an episode is given)."""
    episode = episode or Episode(Scenario(q2_0=Q2_0))
    trace = episode.run(reference, "lab4")
    assert trace.status == "ok", (trace.status, trace.reason)
    return float(np.abs(trace.q[:, 1]).max())


# %% [markdown]
# ## 4.1 A short SAC run against the optimum
#
# The next cell trains SAC with small networks (2 × 64) for `TRAIN_STEPS` agent steps, evaluating the
# deterministic policy from 0.1 rad and keeping the best one as a policy set in `runs/lab4/policy/`
# (`policy.zip`, `reward_curve.csv`, `eval.csv`, `metadata.json`), as `workbench train sac` would (with
# `QUICK = True` in `runs/lab4-quick/`).

# %%
shutil.rmtree(RUN, ignore_errors=True)
config = SACConfig(total_timesteps=TRAIN_STEPS, net_arch=[64, 64], learning_starts=100 if QUICK else 500,
                   batch_size=64 if QUICK else 128, buffer_size=20_000, eval_every=10**9 if QUICK else 2000,
                   checkpoint_every=10**9, eval_q2_0=[Q2_0],
                   # one environment in this process at 10 Hz: a short run, no environment processes to start
                   n_envs=1, gradient_steps=1, agent_rate_hz=10.0, task1_weight=0.05, max_wall_s=None)
result = train(config, out_dir=RUN / "policy", run_dir=RUN / "run", progress=False)
print(f"{result.timesteps} steps, {result.episodes} episodes, {result.wall_s:.0f} s; best evaluation "
      f"{result.best_score:.3f}; policy set written: {result.written is not None}")


def curve(path):
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return [float(r["timesteps"]) for r in rows], [float(r["mean_episode_reward"]) for r in rows]


fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(*curve(SAC_DIR / "reward_curve.csv"), label="shipped policy")
ax.plot(*curve(RUN / "run" / "reward_curve.csv"), label="your run")
ax.set_xlabel("agent steps")
ax.set_ylabel("mean episode reward")
ax.legend()
plt.show()

# %% [markdown]
# **EXERCISE 4.1** The optimality gaps, peak |q2| over the optimum's (`references.make("trajopt")`), all
# from `Q2_0` on the nominal plant: `gap_short` for your policy (`references.make("sac", policy=POLICY_FILE)`)
# and `gap_shipped` for the shipped one (`references.make("sac")`).

# %% tags=["exercise"] exercise="4.1"
optimum = peak(references.make("trajopt"))
gap_short = peak(references.make("sac", policy=POLICY_FILE)) / optimum
gap_shipped = peak(references.make("sac")) / optimum
print(f"optimum {optimum:.3f} rad; gap: your run {gap_short:.3f}, the shipped policy {gap_shipped:.3f}")
print("the shipped policy's run:", {k: v for k, v in json.loads((SAC_DIR / "metadata.json").read_text()).items()
                                    if k in ("steps", "episodes", "wall_s")})

# %% [markdown]
# *Question.* What did your short run learn, and what did the shipped policy's budget buy? How far is even
# the shipped policy from the optimum, and what does the optimiser know that the agent must find out?

# %% [markdown] tags=["exercise"] exercise="4.1"
# *Your answer.* 8,000 steps (about a minute) give a gap of about 0.15: the policy barely moves the swing
# (its reward curve has not left the floor). The shipped run, six times longer with larger networks, reaches
# about 0.70. The optimiser knows the model, the horizon and the limits exactly and plans the whole 15 s;
# the agent must discover the resonance, the phase and the rate limit from rewards alone, through a policy
# that is a smooth function of the state at 10 Hz.

# %% [markdown]
# ## 4.2 Robustness under model mismatch
#
# The swing period of each simulated plant (the closed loop linearised, the controller nominal) first:

# %%
models = {s: perturbed_model(RUN / f"sam_platform_x{s:g}.xml", platform_mass_scale=s) for s in MASS_SCALES}
for s, path in models.items():
    ep = mismatch_episode(path, Scenario(q2_0=Q2_0))
    print(f"platform mass x{s:g}: swing period {linearise(ep).swing_mode()['period_s']:.4f} s")

# %% [markdown]
# **EXERCISE 4.2** For each of `"energy"`, `"trajopt"`, `"sac"` (the shipped policy) and each scale in
# `MASS_SCALES`, the peak |q2| from `Q2_0` on the perturbed plant (`peak(references.make(name),
# mismatch_episode(models[s], Scenario(q2_0=Q2_0)))`): `study = {name: {scale: peak}}`. A reference's
# robustness is its worst peak over the scales divided by its nominal one (scale 1.0): which is the
# `most_robust`, which the `least_robust`? Plot the peaks against the scale.

# %% tags=["exercise"] exercise="4.2"
study = {name: {s: peak(references.make(name), mismatch_episode(path, Scenario(q2_0=Q2_0)))
                for s, path in models.items()} for name in ("energy", "trajopt", "sac")}
robustness = {name: min(row.values()) / row[1.0] for name, row in study.items()}
most_robust = max(robustness, key=robustness.get)
least_robust = min(robustness, key=robustness.get)
for name, row in study.items():
    print(f"{name:8}", "  ".join(f"x{s:g}: {p:.3f}" for s, p in row.items()), f"  robustness {robustness[name]:.3f}")
print(f"most robust: {most_robust}; least robust: {least_robust}")

fig, ax = plt.subplots(figsize=(6, 3))
for name, row in study.items():
    ax.plot(list(row), list(row.values()), "o-", label=name)
ax.set_xlabel("simulated platform mass / nominal")
ax.set_ylabel("peak |q2| [rad]")
ax.legend()
plt.show()

# %% [markdown]
# *Question.* Why is the optimum the most fragile? What does the study vary, and what does it keep fixed
# (think of what a heavier platform does to the period, 4.2's first cell)? How would you make the learned
# policy robust on purpose?

# %% [markdown] tags=["exercise"] exercise="4.2"
# *Your answer.* The study varies only the simulated platform's mass and inertia; the controller's model,
# the optimum's plan and the energy law's model stay nominal, and task 1 is still held (the controller's
# feedback absorbs the wrong gravity compensation). A heavier platform shortens the swing's period (2.48 s
# to 2.40 s at twice the mass, 2.53 s at half); the optimum's plan is timed to the nominal swing, so its
# pumping drifts out of phase: at twice the mass it loses about 19 %. The feedback laws read the phase from
# the state and lose less (energy about 9 %, the policy about 11 % at worst, at half the mass). To make the
# policy robust on purpose, train it on randomised plants (`SACConfig(randomise_mass=...)`, `workbench train
# sac --rand-mass`), and for the optimum, re-plan or track it with feedback.
