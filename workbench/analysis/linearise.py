"""The closed loop linearised about the hanging equilibrium (python-control), and the swing period.

The closed loop ``x = (q, qdot)``, ``x_dot = (qdot, qacc(x, r))`` with ``qacc`` from MuJoCo's
forward dynamics under the controller, about the hanging equilibrium; inputs
``r = (q5_ref, q7_ref)``.  The small-oscillation period of q2 is also measured in simulation,
controller holding the tasks, passive axis.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from workbench.control.clear import HierarchicalController
from workbench.control.types import TaskReference
from workbench.plant.model import JOINT_NAMES, NV, Q2, Q5, Q7, Plant
from workbench.references.builtins import Hold
from workbench.scenario import Scenario
from workbench.sim.runner import Episode

if TYPE_CHECKING:
    import control

#: length of the small-oscillation run of the report's linearised-analysis page [s]
ANALYSIS_PERIOD_S = 6.0


# --------------------------------------------------------------------------- linearisation
#: the state names of the linearised closed loop, q1..q10 then qd1..qd10
STATE_NAMES = [f"q{i}" for i in range(1, NV + 1)] + [f"qd{i}" for i in range(1, NV + 1)]


@dataclass
class Linearisation:
    """The closed loop linearised about the hanging equilibrium: ``x_dot = A dx + B dr``.

    ``sys`` is it as a python-control ``StateSpace`` (built on first use: importing
    python-control is slow, and the report's numbers do not need it).
    """

    A: np.ndarray
    B: np.ndarray
    x_eq: np.ndarray
    residual: float  # |f(x_eq)|, how well x_eq is an equilibrium

    @functools.cached_property
    def sys(self) -> control.StateSpace:
        """The python-control ``StateSpace`` (C = I, D = 0; inputs q5_ref, q7_ref; states = outputs)."""
        import control

        n = self.A.shape[0]
        return control.ss(self.A, self.B, np.eye(n), np.zeros((n, self.B.shape[1])), inputs=["q5_ref", "q7_ref"],
                          outputs=STATE_NAMES, states=STATE_NAMES, name="sam_closed_loop")

    def damp(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(wn, zeta, poles)`` of ``A``, as python-control's ``damp`` computes them (continuous time)."""
        poles = np.linalg.eigvals(self.A).astype(complex)
        wn = np.abs(poles)
        return wn, -np.real(poles) / wn, poles

    def swing_mode(self) -> dict[str, float]:
        """The q2-dominated oscillatory mode: natural frequency, damping, damped period."""
        vals, vecs = np.linalg.eig(self.A)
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

    def modes(self) -> list[dict[str, Any]]:
        """Every mode of ``A`` (:meth:`damp`), conjugate pairs and repeated poles grouped.

        Each: natural frequency, damping ratio, pole count, damped frequency and period (NaN where
        not oscillatory), the three coordinates that carry most of its shape, and whether it is the
        swing mode (:meth:`swing_mode`); the swing mode first, then by natural frequency.
        """
        swing = self.swing_mode()
        vals, vecs = np.linalg.eig(self.A)
        wn, zeta, poles = self.damp()
        swing_pole = complex(-swing["damping_ratio"] * swing["natural_frequency_rad_s"],
                             2 * math.pi * swing["frequency_hz"])
        swing_idx = int(np.argmin(np.abs(poles - swing_pole)))
        groups: dict[Any, dict[str, Any]] = {}
        for k, (w, z, p) in enumerate(zip(wn, zeta, poles, strict=True)):
            if p.imag < -1e-9:
                continue  # counted with its conjugate
            i = int(np.argmin(np.abs(vals - p)))
            shape = np.abs(vecs[:NV, i]) ** 2
            shape = shape / (shape.sum() + 1e-300)
            n_poles = 2 if p.imag > 1e-9 else 1
            is_swing = k == swing_idx or (p.imag > 1e-9 and abs(p - poles[swing_idx]) < 1e-9)
            key: Any = "swing" if is_swing else (float(f"{w:.3g}"), round(float(z), 2))
            g = groups.setdefault(key, {"natural_frequency_rad_s": float(w), "damping_ratio": float(z),
                                        "imag": float(abs(p.imag)), "real": float(p.real), "poles": 0,
                                        "shape": np.zeros(NV), "swing": key == "swing"})
            g["poles"] += n_poles
            g["shape"] += shape * n_poles
        modes = []
        for g in sorted(groups.values(), key=lambda g: (not g["swing"], g["natural_frequency_rad_s"])):
            share = g.pop("shape") / g["poles"]
            top = [JOINT_NAMES[j] for j in np.argsort(share)[::-1][:3] if share[j] > 0.05]
            wd = g["imag"]
            oscillatory = g["damping_ratio"] < 0.99 and wd > 1e-6
            g.update({"coordinates": ", ".join(top),
                      "frequency_hz": float(wd / (2 * math.pi)) if oscillatory else 0.0,
                      "period_s": float(2 * math.pi / wd) if oscillatory else float("nan")})
            modes.append(g)
        return modes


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
    return Linearisation(A, B, x0, residual)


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


def linearised_analysis(scenario: Scenario, period_s: float = ANALYSIS_PERIOD_S) -> dict[str, Any]:
    """The hanging equilibrium's modes (python-control) beside the simulated swing period."""
    episode = Episode(scenario)
    lin = linearise(episode)
    swing = lin.swing_mode()
    vals = np.linalg.eigvals(lin.A)
    t0 = time.perf_counter()
    period_sim = simulated_period(mode=scenario.mode, duration_s=period_s)
    return {"mode": scenario.mode, "q2_eq_rad": float(episode.q_eq[Q2]), "swing_mode": swing,
            "modes": lin.modes(), "poles_real": [float(p.real) for p in vals],
            "poles_imag": [float(p.imag) for p in vals], "period_sim_s": period_sim,
            "period_linear_s": swing["period_s"], "period_run_s": period_s,
            "equilibrium_residual": lin.residual, "sim_wall_s": time.perf_counter() - t0}
