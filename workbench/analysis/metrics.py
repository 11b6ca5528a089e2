"""Trace -> metrics: swing amplitude, task-1 error, platform thrust, limit use, energy.

The keys are the metrics JSON of the core issue; later tools (compare, sweeps) reuse them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.plant.model import ARM, KINOVA_SPEED_LIMIT, KINOVA_TORQUE_LIMIT, Q2
from workbench.scenario import Scenario
from workbench.sim.trace import Trace


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _peak(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


def task1_metrics(trace: Trace) -> dict[str, float]:
    """Max/RMS of the task-1 error: y_e [mm], orientation angle |rotvec| [mrad], yaw q1 [mrad]."""
    y = trace.e1[:, 0] * 1e3
    o = np.linalg.norm(trace.e1[:, 1:4], axis=1) * 1e3
    yaw = trace.e1[:, 4] * 1e3
    return {"y_e_max_mm": _peak(y), "y_e_rms_mm": _rms(y),
            "orientation_max_mrad": _peak(o), "orientation_rms_mrad": _rms(o),
            "yaw_max_mrad": _peak(yaw), "yaw_rms_mrad": _rms(yaw)}


def thrust_metrics(trace: Trace, dt: float) -> dict[str, float]:
    """Delivered platform wrench: RMS/peak of F_x, F_y, tau_z and the impulse of |F| [N s]."""
    u = trace.u_p_applied
    return {"Fx_rms_N": _rms(u[:, 0]), "Fx_peak_N": _peak(u[:, 0]),
            "Fy_rms_N": _rms(u[:, 1]), "Fy_peak_N": _peak(u[:, 1]),
            "tau_z_rms_Nm": _rms(u[:, 2]), "tau_z_peak_Nm": _peak(u[:, 2]),
            "impulse_Ns": float(np.sum(np.hypot(u[:, 0], u[:, 1])) * dt)}


def limit_metrics(trace: Trace) -> dict[str, float]:
    """Peak demanded torque and peak speed per arm joint over Kinova's limits (max over joints)."""
    tau = np.abs(trace.tau[:, ARM])
    spd = np.abs(trace.qdot[:, ARM])
    if not tau.size:
        return {"torque_peak_ratio": float("nan"), "speed_peak_ratio": float("nan"),
                "saturated_fraction": float("nan")}
    sat = np.any(tau > KINOVA_TORQUE_LIMIT * (1 + 1e-9), axis=1)
    return {"torque_peak_ratio": float(np.max(tau.max(axis=0) / KINOVA_TORQUE_LIMIT)),
            "speed_peak_ratio": float(np.max(spd.max(axis=0) / KINOVA_SPEED_LIMIT)),
            "saturated_fraction": float(np.mean(sat))}


def episode_metrics(trace: Trace, scenario: Scenario, reference: str, dt: float = 1e-3) -> dict[str, Any]:
    """The per-episode metrics object (keys of the core issue)."""
    q2 = trace.q[:, Q2]
    sim_s = len(trace.t) * dt
    return {
        "reference": reference,
        "scenario": scenario.summary(),
        "status": trace.status,
        "reason": trace.reason,
        "peak_q2_rad": _peak(q2),
        "q2_at_end_rad": float(q2[-1]) if q2.size else float("nan"),
        "energy_gain_J": float(trace.energy[-1] - trace.energy[0]) if q2.size else float("nan"),
        "task1": task1_metrics(trace),
        "thrust": thrust_metrics(trace, dt),
        "limits": limit_metrics(trace),
        "wall_s": trace.wall_s,
        "real_time_factor": sim_s / trace.wall_s if trace.wall_s > 0 else float("nan"),
    }


def time_to_reach(trace: Trace, amplitude: float) -> float:
    """First time |q2| reaches ``amplitude`` (NaN if never)."""
    idx = np.nonzero(np.abs(trace.q[:, Q2]) >= amplitude)[0]
    return float(trace.t[idx[0]]) if idx.size else float("nan")
