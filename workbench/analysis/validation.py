"""Checks of the plant and controller: documented values, invariants, linearisation, swing period, decoupling.

``workbench validate`` prints these; the tests assert them.

* The model's physical values beside the documented ones (masses, lengths, inertias, Kinova's
  limits: :mod:`workbench.plant.documented`), within a relative tolerance.

* Invariants of controller.md at a random (seeded) state: ``Lambda``'s off-diagonal block,
  skew-symmetry of ``M_dot - 2C``, ``mu12 + mu21^T = 0``, ``qdot^T tau_u = 0``.
* The swing period, simulated and linearised (:mod:`workbench.analysis.linearise`).
* Decoupling sweep: q5/q7 sinusoids (2 Hz, +-0.3 rad, 90 deg apart, 10 s) with and without
  the null-space projection; task-1 error of each (for the controller variant asked for).
* The disturbance observer (variants ``observer`` and ``robust``) against a known injected
  disturbance: a constant generalized force and a payload, the estimate after 0.5 s against
  the generalized force the nominal model misses (:func:`observer_check`).
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from workbench.analysis.linearise import linearise, simulated_period
from workbench.analysis.metrics import task1_metrics
from workbench.control.clear import HierarchicalController
from workbench.plant.model import NV, Q2, Plant
from workbench.plant.tasks import M1
from workbench.references.builtins import Sine
from workbench.scenario import Scenario
from workbench.sim.runner import Episode


# --------------------------------------------------------------------------- invariants
def random_state(plant: Plant, controller: HierarchicalController, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A swinging, task-consistent configuration with the arm moved, and a random velocity."""
    from workbench.plant.equilibrium import consistent_configuration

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


def decoupling(duration_s: float = 10.0, frequency_hz: float = 2.0, amplitude: float = 0.3,
               controller: str = "nominal") -> dict[str, float]:
    """Task-1 error under fast task-2 sweeps, with and without the null-space projection."""
    # The sweep's yaw reaction (~3.4 N m) exceeds the default 2 N m platform torque; the
    # decoupling is a property of the unsaturated controller, so the platform limits are lifted
    # here (the arm's torques stay inside Kinova's limits: ~27 of 39 N m at q5), and so are the
    # reference shaping's rate and acceleration bounds: the sweep is meant to reach the controller.
    sc = Scenario(q2_0=0.1, duration_s=duration_s, rate_limit=math.inf, accel_limit=math.inf,
                  platform_force_N=1000.0, platform_torque_Nm=100.0, controller=controller)
    result: dict[str, float] = {}
    for label, projection in (("with_projection", True), ("without_projection", False)):
        ep = Episode(sc)
        getattr(ep.controller, "inner", ep.controller).projection = projection  # a state estimate's hierarchy
        tr = ep.run(Sine(frequency_hz, amplitude, math.pi / 2, ramp_s=0.5), "sweep")
        t1 = task1_metrics(tr)
        result[f"{label}_y_e_max_mm"] = t1.y_e_max_mm
        result[f"{label}_orientation_max_mrad"] = t1.orientation_max_mrad
        result[f"{label}_status"] = tr.status  # type: ignore[assignment]
    result["ratio"] = min(result["without_projection_y_e_max_mm"] / result["with_projection_y_e_max_mm"],
                          result["without_projection_orientation_max_mrad"]
                          / result["with_projection_orientation_max_mrad"])
    return result


#: the constant generalized force :func:`observer_check` injects [N m on the hinges q1..q10]
INJECTED_FORCE = np.array([0.4, 0.3, -0.5, 0.8, -0.6, 0.4, 0.5, 0.08, -0.06, 0.05])
#: the payload it adds at the flange [kg]
INJECTED_PAYLOAD_KG = 0.2


def _missing_force(nominal: Plant, simulated: Any) -> np.ndarray:
    """The generalized force the nominal model misses in the simulated step just taken.

    The nominal inverse dynamics of the simulated motion, ``M qacc + C qdot + g`` at the state the
    step started from (``mj_inverse`` on the nominal model), less what the actuators delivered.
    """
    d = mujoco.MjData(nominal.model)
    d.qpos[:], d.qvel[:], d.qacc[:] = simulated.qpos, simulated.qvel, simulated.qacc
    mujoco.mj_inverse(nominal.model, d)
    return d.qfrc_inverse - simulated.qfrc_actuator


def observer_check(controller: str = "observer", duration_s: float = 0.5) -> dict[str, Any]:
    """The observer's estimate against known disturbances after ``duration_s`` of holding the home pose.

    Two episodes from q2(0) = 0: a constant generalized force :data:`INJECTED_FORCE` applied to the
    simulated plant (``qfrc_applied``), and a payload of :data:`INJECTED_PAYLOAD_KG` at the flange
    that the model does not know.  The truth of each is the generalized force the nominal model
    misses over the last step (:func:`_missing_force`: for the constant force, that force); the
    relative error is ``|r - truth| / |truth|`` (``ok`` within 5 %).
    """
    from workbench.references.protocol import ElbowSample

    result: dict[str, Any] = {"controller": controller, "duration_s": duration_s}
    hold = ElbowSample(np.zeros(2))
    for label, pert in (("constant_force", {}), ("payload", {"payload_mass_kg": INJECTED_PAYLOAD_KG})):
        ep = Episode(Scenario(q2_0=0.0, controller=controller, **pert))
        ctrl = getattr(ep.controller, "inner", ep.controller)
        if not hasattr(ctrl, "disturbance"):
            raise ValueError(f"controller {controller!r} has no disturbance observer")
        ep.loop.reset(ep.initial_state())
        d = ep.plant.data
        if label == "constant_force":
            d.qfrc_applied[:] = INJECTED_FORCE
        n = int(round(duration_s / ep.plant.dt))
        ep.loop.advance(n - 1, hold)
        truth = _missing_force(ep.nominal_plant, d) if label == "payload" else INJECTED_FORCE.copy()
        ep.loop.advance(1, hold)  # the observer folds in the step the truth was taken of
        r = ctrl.disturbance
        err = float(np.linalg.norm(r - truth) / np.linalg.norm(truth))
        result[label] = {"estimate": r.tolist(), "truth": truth.tolist(), "relative_error": err,
                         "status": ep.loop.status, "ok": bool(err <= 0.05 and ep.loop.status == "ok")}
    result["ok"] = bool(result["constant_force"]["ok"] and result["payload"]["ok"])
    return result


def documented(plant: Plant, tolerance: float | None = None) -> dict[str, Any]:
    """The model's physical values beside the documented ones: ``ok``, the tolerance, each comparison."""
    from workbench.plant.documented import DEFAULT_TOLERANCE, compare_documented

    tol = DEFAULT_TOLERANCE if tolerance is None else tolerance
    rows = compare_documented(plant, tol)
    return {"ok": all(c.ok for c in rows), "tolerance_rel": tol,
            "mismatches": [c.line() for c in rows if not c.ok], "values": {c.key: c.to_dict() for c in rows}}


def validate(seed: int = 0, tolerance: float | None = None, controller: str = "nominal") -> dict[str, Any]:
    """Everything ``workbench validate`` reports (``documented["ok"]``: the model's values are the documented ones).

    ``controller``: the variant whose decoupling is measured (and, with an observer, checked by
    :func:`observer_check`); the invariants and the linearisation are the hierarchy's own.
    """
    ep = Episode(Scenario())
    plant = ep.plant
    com = plant.com(plant.home_q)
    lin = linearise(ep)
    swing = lin.swing_mode()
    out: dict[str, Any] = {
        "documented": documented(plant, tolerance),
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
    out["controller"] = controller
    out["decoupling"] = decoupling(controller=controller)
    if controller in ("observer", "robust"):
        out["observer"] = observer_check(controller)
    return out
