"""Checks of the plant and controller: invariants, linearisation, swing period, decoupling.

``workbench validate`` prints these; the tests assert them.

* Invariants of controller.md at a random (seeded) state: ``Lambda``'s off-diagonal block,
  skew-symmetry of ``M_dot - 2C``, ``mu12 + mu21^T = 0``, ``qdot^T tau_u = 0``.
* Linearisation (python-control): the closed loop ``x = (q, qdot)``,
  ``x_dot = (qdot, qacc(x, r))`` with ``qacc`` from MuJoCo's forward dynamics under the
  controller, about the hanging equilibrium; inputs ``r = (q5_ref, q7_ref)``.
* Small-oscillation period of q2 in simulation, controller holding the tasks, passive axis.
* Decoupling sweep: q5/q7 sinusoids (2 Hz, +-0.3 rad, 90 deg apart, 10 s) with and without
  the null-space projection; task-1 error of each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import control
import mujoco
import numpy as np

from workbench.controller import HierarchicalController, TaskReference
from workbench.episode import Episode
from workbench.metrics import task1_metrics
from workbench.plant import NV, Q2, Q5, Q7, Plant
from workbench.reference import Hold, Sine
from workbench.scenario import Scenario
from workbench.tasks import M1


# --------------------------------------------------------------------------- invariants
def random_state(plant: Plant, controller: HierarchicalController, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A swinging, task-consistent configuration with the arm moved, and a random velocity."""
    from workbench.equilibrium import consistent_configuration

    rng = np.random.default_rng(seed)
    q_arm = rng.uniform(-0.5, 0.5, 4)
    q = consistent_configuration(plant, controller.task1, rng.uniform(-0.4, 0.4), q_arm)
    q = q + rng.uniform(-0.05, 0.05, NV)
    qdot = rng.uniform(-0.8, 0.8, NV)
    return q, qdot


def M_dot(plant: Plant, q: np.ndarray, qdot: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """``dM/dt`` along ``qdot`` by a central difference."""
    return (plant.mass_matrix_at(q + h * qdot) - plant.mass_matrix_at(q - h * qdot)) / (2 * h)


def invariants(plant: Plant, controller: HierarchicalController, seed: int = 0) -> dict[str, float]:
    """Residuals of the invariants of controller.md at a random state (all ~0)."""
    q, qdot = random_state(plant, controller, seed)
    d = mujoco.MjData(plant.model)
    d.qpos[:], d.qvel[:] = q, qdot
    mujoco.mj_forward(plant.model, d)
    dec = controller.decompose(d)
    Lam_full = np.linalg.inv(dec.J_bar @ dec.Minv @ dec.J_bar.T)
    C = plant.coriolis_matrix(q, qdot)
    S = M_dot(plant, q, qdot) - 2 * C
    mu = controller.mu_matrix(d)
    Jd = controller.J_bar_dot(q, qdot)
    v = dec.J_bar @ qdot
    tau_u = controller.tau_u(dec, q, qdot, Jd, v)
    return {
        "lambda_offdiag_rel": float(np.linalg.norm(Lam_full[:M1, M1:]) / np.linalg.norm(Lam_full)),
        "skew_residual": float(np.linalg.norm(S + S.T) / np.linalg.norm(S)),
        "mu_antisym_residual": float(np.linalg.norm(mu[:M1, M1:] + mu[M1:, :M1].T) / np.linalg.norm(mu)),
        "tau_u_power_residual": float(abs(qdot @ tau_u) / (np.linalg.norm(qdot) * np.linalg.norm(tau_u))),
    }


# --------------------------------------------------------------------------- linearisation
@dataclass
class Linearisation:
    """The closed loop linearised about the hanging equilibrium (python-control ``StateSpace``)."""

    sys: control.StateSpace
    x_eq: np.ndarray
    residual: float  # |f(x_eq)|, how well x_eq is an equilibrium

    def swing_mode(self) -> dict[str, float]:
        """The q2-dominated oscillatory mode: natural frequency, damping, damped period."""
        vals, vecs = np.linalg.eig(self.sys.A)
        best, best_share = None, -1.0
        for i, lam in enumerate(vals):
            if lam.imag <= 1e-9:
                continue
            vq = np.abs(vecs[:NV, i])
            share = vq[Q2] / (np.linalg.norm(vq) + 1e-300)
            if share > best_share:
                best, best_share = i, share
        lam = vals[best]
        wn = abs(lam)
        return {"frequency_hz": float(lam.imag / (2 * math.pi)), "natural_frequency_rad_s": float(wn),
                "damping_ratio": float(-lam.real / wn), "period_s": float(2 * math.pi / lam.imag),
                "q2_share": float(best_share)}

    def modes(self) -> list[dict[str, float]]:
        """All oscillatory modes (python-control's ``damp``), slowest first."""
        wn, zeta, poles = control.damp(self.sys, doprint=False)
        out = []
        for w, z, p in sorted(zip(wn, zeta, poles, strict=True), key=lambda r: r[0]):
            if p.imag > 1e-9:
                out.append({"natural_frequency_rad_s": float(w), "damping_ratio": float(z),
                            "frequency_hz": float(p.imag / (2 * math.pi))})
        return out


def closed_loop_rhs(plant: Plant, controller: HierarchicalController, d: mujoco.MjData,
                    x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``x_dot`` of the closed loop under MuJoCo's forward dynamics (actuators included)."""
    d.qpos[:], d.qvel[:] = x[:NV], x[NV:]
    mujoco.mj_forward(plant.model, d)
    out = controller.compute(d, TaskReference.elbows(r[0], r[1]))
    d.ctrl[:] = controller.actuator_controls(out)
    mujoco.mj_forward(plant.model, d)
    return np.concatenate([x[NV:], d.qacc])


def linearise(episode: Episode, h: float = 1e-6) -> Linearisation:
    """Central-difference linearisation about ``(q_eq, 0)`` with inputs ``(q5_ref, q7_ref)``."""
    plant, ctrl = episode.plant, episode.controller
    d = mujoco.MjData(plant.model)
    x0 = np.concatenate([episode.q_eq, np.zeros(NV)])
    r0 = episode.q_eq[[Q5, Q7]]
    n = 2 * NV
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    for i in range(n):
        dx = np.zeros(n)
        dx[i] = h
        f_plus = closed_loop_rhs(plant, ctrl, d, x0 + dx, r0)
        A[:, i] = (f_plus - closed_loop_rhs(plant, ctrl, d, x0 - dx, r0)) / (2 * h)
    for j in range(2):
        dr = np.zeros(2)
        dr[j] = h
        f_plus = closed_loop_rhs(plant, ctrl, d, x0, r0 + dr)
        B[:, j] = (f_plus - closed_loop_rhs(plant, ctrl, d, x0, r0 - dr)) / (2 * h)
    residual = float(np.linalg.norm(closed_loop_rhs(plant, ctrl, d, x0, r0)))
    names = [f"q{i}" for i in range(1, NV + 1)] + [f"qd{i}" for i in range(1, NV + 1)]
    sys = control.ss(A, B, np.eye(n), np.zeros((n, 2)), inputs=["q5_ref", "q7_ref"], outputs=names,
                     states=names, name="sam_closed_loop")
    return Linearisation(sys, x0, residual)


# --------------------------------------------------------------------------- simulation
def measured_period(t: np.ndarray, x: np.ndarray) -> float:
    """Mean period from upward zero crossings of ``x`` (linear interpolation)."""
    idx = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    crossings = t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])
    if len(crossings) < 2:
        return float("nan")
    return float((crossings[-1] - crossings[0]) / (len(crossings) - 1))


def simulated_period(mode: str = "passive", amplitude: float = 0.01, duration_s: float = 12.0) -> float:
    """Small q2 oscillation about the hanging equilibrium, controller holding the tasks."""
    base = Episode(Scenario(duration_s=duration_s, mode=mode))
    q2_eq = float(base.q_eq[Q2])
    ep = Episode(Scenario(q2_0=q2_eq + amplitude, duration_s=duration_s, mode=mode),
                 plant=base.plant, controller=base.controller)
    tr = ep.run(Hold(), "hold")
    return measured_period(tr.t, tr.q[:, Q2] - q2_eq)


def decoupling(duration_s: float = 10.0, frequency_hz: float = 2.0, amplitude: float = 0.3) -> dict[str, float]:
    """Task-1 error under fast task-2 sweeps, with and without the null-space projection."""
    # The sweep's yaw reaction (~3.4 N m) exceeds the default 2 N m platform torque; the
    # decoupling is a property of the unsaturated controller, so the platform limits are lifted
    # here (the arm's torques stay inside Kinova's limits: ~27 of 39 N m at q5).
    sc = Scenario(q2_0=0.1, duration_s=duration_s, rate_limit=math.inf,
                  platform_force_N=1000.0, platform_torque_Nm=100.0)
    result: dict[str, float] = {}
    for label, projection in (("with_projection", True), ("without_projection", False)):
        ep = Episode(sc)
        ep.controller.projection = projection
        tr = ep.run(Sine(frequency_hz, amplitude, math.pi / 2, ramp_s=0.5), "sweep")
        t1 = task1_metrics(tr)
        result[f"{label}_y_e_max_mm"] = t1["y_e_max_mm"]
        result[f"{label}_orientation_max_mrad"] = t1["orientation_max_mrad"]
        result[f"{label}_status"] = tr.status  # type: ignore[assignment]
    result["ratio"] = min(result["without_projection_y_e_max_mm"] / result["with_projection_y_e_max_mm"],
                          result["without_projection_orientation_max_mrad"]
                          / result["with_projection_orientation_max_mrad"])
    return result


def validate(seed: int = 0) -> dict[str, Any]:
    """Everything ``workbench validate`` reports."""
    ep = Episode(Scenario())
    plant = ep.plant
    com = plant.com(plant.home_q)
    lin = linearise(ep)
    swing = lin.swing_mode()
    out: dict[str, Any] = {
        "total_mass_kg": plant.total_mass(),
        "arm_mass_kg": plant.arm_mass(),
        "com_distance_m": float(np.linalg.norm(com - plant.pivot())),
        "q2_eq_rad": float(ep.q_eq[Q2]),
        "period_sim_s": simulated_period(),
        "period_linear_s": swing["period_s"],
        "swing_mode": swing,
        "equilibrium_residual": lin.residual,
    }
    out.update(invariants(plant, ep.controller, seed))
    out["decoupling"] = decoupling()
    return out
