"""Energy pumping of the passive swing q2 by the elbows q5, q7: a bang-bang law phased on the swing.

The derivation, and what it takes from the optimal solutions, is in ``docs/energy_law.md``;
in brief (equation numbers are that page's):

* the swing, seen through the inertia-weighted angle ``x = (q2 - q2_eq) + lambda . alpha``
  (``alpha`` the elbows' excursion from home), is an oscillator forced by the elbows,
  ``M x_ddot + K x = b . alpha`` (2); its phase ``psi`` and radius ``rho`` come from ``x``
  about its forced centre ``b . alpha / K`` and ``x_dot / omega0`` (3);
* the work per swing is largest for the steepest elbow motion the limits allow: the elbows
  drive at the rate limit towards a bound and reverse when the swing passes the switching
  phase ``psi_s(rho)`` (4) — the structure of every optimal solution (they sit on the rate
  limit, and on the acceleration limit in the reversals);
* ``psi_s`` leads the quarter period by the time of a reversal and grows with the swing's
  amplitude as the optimum's does (5);
* in the last half swing before the horizon the elbows go to the posture that adds
  ``-lambda . alpha`` to ``|q2|`` at the final extreme (the final shot, 6), as the optimum does.

The law returns targets only (the bounds, or the posture); the workbench's shaping
(:mod:`workbench.references.shaping`) turns them into the rate- and acceleration-limited
motion with feedforward.  Under ``--limits hardware`` the elbow speed is capped so that the
wrist's counter-rotation ``q10_dot = q2_dot - q5_dot - q7_dot`` stays inside Kinova's limit,
and the law plans that capped motion itself (7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.plant.equilibrium import SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.plant.model import KINOVA_SPEED_LIMIT, Q2, Q5, Q7, Q10, Plant
from workbench.plant.tasks import Task1
from workbench.scenario import Scenario

#: The elbows this law moves (indices into q).
ELBOWS = (Q5, Q7)


@dataclass(frozen=True)
class SwingModel:
    """The reduced swing ``s = (q2, q5, q7)`` linearised at the hanging equilibrium (from the MJCF)."""

    q_eq: np.ndarray  # hanging equilibrium (10,)
    V_eq: float  # potential energy there [J]
    M00: float  # reduced swing inertia M_r00 [kg m^2]
    K00: float  # reduced gravity stiffness K_00 [N m/rad]
    M0j: np.ndarray  # (2,) momentum coupling M_r05, M_r07
    K0j: np.ndarray  # (2,) CoM-shift coupling K_05, K_07

    @property
    def omega0(self) -> float:
        return math.sqrt(self.K00 / self.M00)

    @property
    def lam(self) -> np.ndarray:
        """``lambda_j = M_r0j / M_r00`` of the inertia-weighted swing angle ``x`` (1)."""
        return self.M0j / self.M00

    @property
    def b(self) -> np.ndarray:
        """Net lever ``b_j = omega0^2 M_r0j - K_0j`` of the forced oscillator (2) [N m/rad]."""
        return self.omega0 ** 2 * self.M0j - self.K0j


def swing_model(plant: Plant, task1: Task1, fd: float = 1e-4) -> SwingModel:
    """Linearise the task-consistent reduced system ``s = (q2, q5, q7)`` about the hanging equilibrium."""
    q_eq = hanging_equilibrium(plant, task1)
    s0 = np.array([q_eq[Q2], q_eq[Q5], q_eq[Q7]])

    def phi(s: np.ndarray) -> np.ndarray:
        arm = plant.home_q[3:7].copy()
        arm[Q5 - 3], arm[Q7 - 3] = s[1], s[2]
        return consistent_configuration(plant, task1, float(s[0]), q_arm=arm)

    eye = np.eye(3)
    Phi = np.column_stack([(phi(s0 + 1e-6 * eye[i]) - phi(s0 - 1e-6 * eye[i])) / 2e-6 for i in range(3)])
    Mr = Phi.T @ plant.mass_matrix_at(q_eq) @ Phi

    def V(s: np.ndarray) -> float:
        return plant.potential_energy(phi(s))

    K = np.zeros(3)  # first row of the Hessian of V(phi(s))
    for j in range(3):
        ei, ej = fd * eye[0], fd * eye[j]
        K[j] = (V(s0 + ei + ej) - V(s0 + ei - ej) - V(s0 - ei + ej) + V(s0 - ei - ej)) / (4 * fd * fd)
    return SwingModel(q_eq=q_eq, V_eq=SwingEnergy.about(plant, q_eq).V_eq, M00=float(Mr[0, 0]),
                      K00=float(K[0]), M0j=Mr[0, 1:].copy(), K0j=K[1:].copy())


def pendulum_frequency(omega0: float, amplitude: float) -> float:
    """``omega0 pi / (2 K(m))``, ``m = sin^2(amplitude / 2)``: a pendulum's frequency at large swings.

    ``pi / (2 K(m)) = AGM(1, sqrt(1 - m))`` (Gauss's arithmetic-geometric mean; five iterations
    reach rounding for swings below 3 rad), cheaper per call than ``scipy.special.ellipk``.
    """
    a, g = 1.0, math.cos(0.5 * min(abs(amplitude), 3.0))  # sqrt(1 - m) = cos(amplitude / 2)
    for _ in range(5):
        a, g = 0.5 * (a + g), math.sqrt(a * g)
    return omega0 * a


_MODELS: dict[str, SwingModel] = {}  # per model file: the reduced model is the same for every episode


class EnergyPumping:
    """Bang-bang elbow pumping phased on the swing, with a final shot (module docstring).

    Parameters
    ----------
    phase_deg: ``psi_0`` of the switching phase (5), at small swings [deg].
    phase_slope_deg: ``dpsi_s / drho`` (5), [deg/rad], up to ``rho = phase_saturation_rad``.
    final_lead: how early the final shot (6) starts, in half periods before the final extreme.
    final_late: how far past the horizon (in half periods) the final extreme may fall and
        still be the one aimed at (the swing is flat near an extreme).
    target_amplitude_rad: if given, pump below a swing of that amplitude and brake above it
        (no final shot); default ``None``: pump throughout.
    sign: +1 pumps, -1 brakes (removes energy).
    rate_hz: how often the law is called (targets change a few times per swing); under the
        hardware profile every control step (the law then plans the capped motion itself).
    """

    def __init__(self, phase_deg: float = 75.0, phase_slope_deg: float = 55.0, phase_saturation_rad: float = 0.6,
                 final_lead: float = 0.92, final_late: float = 0.2, target_amplitude_rad: float | None = None,
                 sign: float = 1.0, rate_hz: float = 200.0) -> None:
        checks = (("phase_deg", phase_deg, -180.0, 180.0), ("phase_slope_deg", phase_slope_deg, -180.0, 180.0),
                  ("phase_saturation_rad", phase_saturation_rad, 0.0, 3.0), ("final_lead", final_lead, 0.0, 4.0),
                  ("final_late", final_late, 0.0, 1.0), ("rate_hz", rate_hz, 1.0, 1000.0))
        for name, value, lo, hi in checks:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
                raise ValueError(f"{name} = {value!r}: allowed range is [{lo:g}, {hi:g}]")
        if target_amplitude_rad is not None and (isinstance(target_amplitude_rad, bool)
                                                 or not isinstance(target_amplitude_rad, (int, float))
                                                 or not 0.0 < target_amplitude_rad < math.pi):
            raise ValueError(f"target_amplitude_rad = {target_amplitude_rad!r}: allowed range is (0, pi) rad")
        if sign not in (1, -1):
            raise ValueError(f"sign = {sign!r}: +1 (pump) or -1 (brake)")
        self.phase0 = math.radians(phase_deg)
        self.phase_slope = math.radians(phase_slope_deg)
        self.phase_saturation = float(phase_saturation_rad)
        self.final_lead = float(final_lead)
        self.final_late = float(final_late)
        self.target_amplitude = None if target_amplitude_rad is None else float(target_amplitude_rad)
        self.sign = float(sign)
        self._rate_hz = float(rate_hz)
        self.rate_hz = self._rate_hz
        self.model: SwingModel | None = None
        self.last: dict[str, float] = {}

    # ------------------------------------------------------------ set-up
    def reset(self, scenario: Scenario) -> None:
        """The reduced model (once per model file), the scenario's bounds, rate and horizon."""
        plant = Plant.load()
        key = str(plant.path)
        if key not in _MODELS:
            _MODELS[key] = swing_model(plant, Task1(plant, Task1.home_reference(plant)))
        m = self.model = _MODELS[key]
        self.q2_eq = float(m.q_eq[Q2])
        self.home5, self.home7 = float(m.q_eq[Q5]), float(m.q_eq[Q7])
        self.lam5, self.lam7 = (float(v) for v in m.lam)
        b = m.b
        self.c5, self.c7 = float(b[0] / m.K00), float(b[1] / m.K00)  # the forced centre b . alpha / K
        self.d5, self.d7 = -math.copysign(1.0, b[0]), -math.copysign(1.0, b[1])  # pumping direction (4)
        self.w0 = m.omega0
        self.lo, self.hi = float(scenario.ref_min), float(scenario.ref_max)
        self.horizon = float(scenario.duration_s)
        rate = float(scenario.rate_limit)
        self.accel = float(getattr(scenario, "accel_limit", 10.0))
        self.hardware = scenario.limits == "hardware"
        if self.hardware:  # (7): q10_dot = q2_dot - q5_dot - q7_dot within Kinova's limit, with a margin
            self.q10_limit = 0.9 * float(KINOVA_SPEED_LIMIT[Q10 - 3])
            self.elbow_limit = min(rate, 0.95 * float(KINOVA_SPEED_LIMIT[Q5 - 3]),
                                   0.95 * float(KINOVA_SPEED_LIMIT[Q7 - 3]))
            self.plan = [self.home5, 0.0, 0.0, self.home7, 0.0, 0.0]  # (r, v, a) of q5, q7: the capped motion (7)
            self.t_last: float | None = None
        self.rate_hz = 1000.0 if self.hardware else self._rate_hz  # the capped plan is sampled every step
        self.braking = False
        self.last = {}

    # ------------------------------------------------------------ the law
    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float] | dict:
        if self.model is None:
            raise RuntimeError("EnergyPumping: call reset(scenario) before the first sample")
        a5, a7 = float(q[Q5]) - self.home5, float(q[Q7]) - self.home7
        x = float(q[Q2]) - self.q2_eq + self.lam5 * a5 + self.lam7 * a7  # (1)
        xd = float(qdot[Q2]) + self.lam5 * float(qdot[Q5]) + self.lam7 * float(qdot[Q7])
        xc = x - self.c5 * a5 - self.c7 * a7  # about the forced centre (3)
        v = xd / self.w0
        psi = math.atan2(-v, xc)
        rho = math.hypot(xc, v)
        W = pendulum_frequency(self.w0, rho)
        sign = self.sign
        if self.target_amplitude is not None:  # regulation with hysteresis: brake above the target
            if rho > self.target_amplitude * 1.02:
                self.braking = True
            elif rho < self.target_amplitude * 0.98:
                self.braking = False
            sign = -1.0 if self.braking else 1.0
        rem = self.horizon - t
        half = math.pi / W
        final = 0.0
        if sign > 0 and self.target_amplitude is None and rem < (self.final_lead + 1.0) * half:
            n_e = math.floor((psi + W * rem) / math.pi + self.final_late)  # the extreme aimed at (6)
            to_e = (n_e * math.pi - psi) / W
            if to_e < self.final_lead * half and (to_e >= 0.0 or rem < self.final_lead * half):
                final = 1.0 if n_e % 2 == 0 else -1.0  # the sign of x at that extreme
        if final:
            # the posture that adds -lambda . alpha to q2 at the extreme
            up5, up7 = -self.lam5 * final > 0, -self.lam7 * final > 0
        else:
            psi_s = self.phase0 + self.phase_slope * min(rho, self.phase_saturation)  # (5)
            s = sign if math.sin(psi - psi_s) > 0.0 else -sign
            up5, up7 = self.d5 * s < 0, self.d7 * s < 0  # (4)
        self.last = {"psi": psi, "rho": rho, "W": W, "final": final}
        t5 = self.hi if up5 else self.lo
        t7 = self.hi if up7 else self.lo
        if not self.hardware:
            return t5, t7
        return self._capped(t, float(qdot[Q2]), t5, t7, bool(final))

    def _capped(self, t: float, q2dot: float, t5: float, t7: float, final: bool) -> dict:
        """(7): the elbows' motion under the wrist's speed limit, planned here and returned with feedforward.

        q5 (the larger lever) drives towards its target at its rate; q7 keeps
        ``q10_dot = q2_dot - q5_dot - q7_dot`` inside ``[-L, L]``, moving towards its own target
        only as far as that window allows (the structure of the hardware optimum).  In the final
        shot both elbows move towards the posture, so both keep to the window.
        """
        dt = 0.0 if self.t_last is None else t - self.t_last
        self.t_last = t
        p, A, R, L = self.plan, self.accel, self.elbow_limit, self.q10_limit
        out: list[tuple[float, float, float]] = []
        if dt > 0.0:  # where the last call's accelerations brought the elbows (the shaping's convention)
            for i in (0, 1):
                pos, vel, acc = p[3 * i], p[3 * i + 1], p[3 * i + 2]
                p[3 * i], p[3 * i + 1] = pos + vel * dt + 0.5 * acc * dt * dt, vel + acc * dt
        v5 = p[1]
        for i, target in enumerate((t5, t7)):
            pos, vel = p[3 * i], p[3 * i + 1]
            dist = target - pos
            v_want = math.copysign(min(R, math.sqrt(2.0 * A * abs(dist))), dist)  # brake into the target
            if i == 0:  # q7 can take up at most R of q2_dot - q5_dot beyond L
                v_want = min(max(v_want, q2dot - R - L), q2dot + R + L)
            if i == 1 or final:  # the window that keeps q10 within its limit, given the other elbow's velocity
                other = v5 if i == 1 else p[4]
                v_want = min(max(v_want, q2dot - other - L), q2dot - other + L)
                v_want = min(max(v_want, -R), R)
            acc = max(-A, min(A, (v_want - vel) / max(dt, 1e-3)))  # for the coming step
            p[3 * i + 2] = acc
            out.append((pos, vel, acc))
        return {"q": [out[0][0], out[1][0]], "qd": [out[0][1], out[1][1]], "qdd": [out[0][2], out[1][2]]}


__all__ = ["EnergyPumping", "SwingModel", "swing_model", "pendulum_frequency", "ELBOWS"]
