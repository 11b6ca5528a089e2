r"""Energy-based pumping of the passive swing axis q2 by the elbows q5, q7 (Åström–Furuta / Spong family).

How moving the elbows does work on the swing
--------------------------------------------
With task 1 held (end-effector y and orientation, platform yaw) and task 2 holding
``q4 = q6 = 0``, the plant is, to first order, a three-coordinate system ``s = (q2, q5, q7)``:
the task-1 joints follow ``q3, q8, q9, q10 = phi(s)`` (:func:`consistent_configuration`; about
the home pose ``q10 = q2 - q5 - q7``, the wrist counter-rotates).  With ``alpha_j = q_j -
q_j,home`` (j = 5, 7), the reduced inertia ``M_r = Phi^T M Phi`` (``Phi = d phi / d s``) and the
reduced gravity stiffness ``K = d^2 V(phi(s)) / d s^2`` at the hanging equilibrium, the q2 row
of the equations of motion with ``tau[q2] = 0`` (passive mode) reads

    (1)  M_r00 q2_ddot + K_00 (q2 - q2_eq) = - sum_j (M_r0j alpha_j_ddot + K_0j alpha_j).

Two mechanisms appear on the right: *momentum exchange*, ``-M_r0j alpha_j_ddot`` (turning the
arm one way turns the rest of the pendulum the other way), and *shifting the centre of mass*,
``-K_0j alpha_j`` (a bent arm moves the CoM off the cable line and gravity pulls the swing).
Both act through one conserved quantity: the generalised momentum of q2,
``p2 = (M(q) qdot)[q2]`` (the angular momentum about the swing axis), changes only by gravity:

    (2)  p2 = M_r00 q2_dot + sum_j M_r0j alpha_j_dot,        p2_dot = -g2(q).

With the inertia-weighted swing angle ``x = (q2 - q2_eq) + sum_j lambda_j alpha_j``,
``lambda_j = M_r0j / M_r00``, we get ``x_dot = p2 / M_r00`` and (1) becomes an oscillator
without any ``alpha_ddot``:

    (3)  M_r00 x_ddot + K_00 x = sum_j b_j alpha_j,          b_j = omega0^2 M_r0j - K_0j,

``omega0^2 = K_00 / M_r00``.  Its energy ``E_x = M_r00 x_dot^2 / 2 + K_00 x^2 / 2`` obeys
``E_x_dot = x_dot sum_j b_j alpha_j``: the elbows pump when ``alpha_j`` has the sign of
``b_j x_dot``.  For this plant (computed by :func:`swing_model` from the MJCF, never typed in)
the momentum term ``omega0^2 M_r05 ~ -29 N m/rad`` and the CoM term ``-K_05 ~ +22.5 N m/rad``
nearly cancel, leaving ``b_5 ~ -6.7`` and ``b_7 ~ -2.3 N m/rad``: both elbows move together,
*against* the swing's momentum (momentum exchange wins).  The sign is not guessed: the law
uses ``d_j = -sign(b_j)`` from the model, and ``tests/test_energy.py`` checks that the energy
rises with it and falls with it reversed (``sign = -1``).

Waveform, and what limits the pumping
-------------------------------------
In (3) only the fundamental of ``alpha`` does work over a swing of amplitude ``theta``:
``W = pi theta sum_j |b_j| a1_j``.  The reference rate limit ``|alpha_dot| <= R`` bounds it,
``a1 = (2/T) int alpha sin(w t) dt = (2/(w T)) int alpha_dot cos(w t) dt <= 4 R / (pi w)``,
attained by a triangle wave (bang-bang velocity), 27 % above a sinusoid (``R / w``).  With
``E = K_00 (1 - cos theta)`` this gives ``theta_dot = (2 R sum_j |b_j| / (pi K_00)) theta /
sin(theta) ~ 0.040 rad/s``: about +0.62 rad in 15 s (0.1 -> 0.72 rad) whatever the gains.
A bias posture does not help: ``|b_j|`` is largest near home and smaller by up to 14 % (b_5)
and 31 % (b_7) at the corners of ``[-1, 1]^2``.  Because ``b_j`` is a small difference of two
large terms, the nonlinear parts that (3) drops matter at ``+-0.7 rad`` elbow excursions:
along the default closed-loop run from q2_0 = 0.1 rad the measured gain of ``E_s`` (below)
per period exceeded the linear prediction ``int (p2 / M_r00) b . alpha dt`` by 14 % in the
first period and 61 % in the sixth, more than half of it from the gravity torque ``g2``
departing from ``K_00 sin x - b . alpha``.  The law commands a smoothed triangle,

    (4)  alpha*_j = sigma d_j A W_kappa(psi),      W_kappa' = tanh(kappa cos psi) / tanh(kappa),

(``sigma = +1`` pumps, ``-1`` brakes) whose velocity is a soft square wave of height
``A psi_dot`` (``kappa -> 0``: a sinusoid; ``kappa -> inf``: the triangle); and, since the linear
optimum (``alpha`` in phase with ``x_dot``) is not the nonlinear one, it lags by a phase
``delta`` tuned in closed loop (``phase_rad``).

Phase, start-up excitation, energy regulation, smoothness
----------------------------------------------------------
The swing's phase comes from (3): with ``u = 2 sin(x/2)`` and ``v = x_dot / omega0`` the
swing-mode energy ``E_s = M_r00 x_dot^2 / 2 + K_00 (1 - cos x) = K_00 rho^2 / 2``, ``rho =
hypot(u, v)``, is constant on a free swing and ``psi_m = atan2(-v, u)`` advances by ``2 pi`` a
swing (``x_dot ~ -sin psi_m``).  A phase oscillator

    (5)  psi_dot = Omega + k_lock c(rho) sin(psi_m + delta - psi),    c(rho) = rho^2 / (rho^2 + rho_c^2),

runs at ``Omega``, the large-amplitude pendulum frequency ``omega0 pi / (2 K(sin^2(theta/2)))``
for ``theta = 2 asin(rho/2)`` (low-pass filtered), and locks to the measured phase once a
swing is there.  At rest (``q2_0 = 0``: ``qdot2 = 0`` gives no signal) it free-runs at
``omega0``: a resonant excitation whose response lags the forcing by a quarter period, which
is the pumping phase of (4), so the energy rises from the first swing on.

The amplitude follows the Åström–Furuta energy law with saturation,

    (6)  A = l v R / Omega,          tau_l l_dot = sat_[-1,1]((E_t - E_s) / dE) - l,

``v`` the fraction of the rate limit used, ``E_t`` the target (default: the energy of a 1 rad
swing, the paper's reward target, :meth:`SwingEnergy.of_swing`, relative to the hanging
equilibrium) and ``dE`` a band (a fraction of ``E_t``).  Past the target ``l < 0`` reverses the
pumping (braking), so the swing settles near ``E_t`` instead of being pumped past it.
``E_s`` equals the energy the episode records, ``E = T + V - V_eq`` (:class:`SwingEnergy`),
when the arm is at home; unlike ``E`` it leaves out the arm's own motion and posture energy,
which swings by several joules at twice the swing frequency (``energy="total"`` uses ``E``).

The target waveform ``(alpha*, alpha*_dot, alpha*_ddot)`` of (4) then passes a second-order
governor (:class:`Governor`) that tracks it with feedforward under ``|alpha_dot| <= R`` and
``|alpha_ddot| <= a_max``: the episode starts at rest at home and the governor catches up
with the full-amplitude waveform without a velocity step, the reversals of the triangle are
acceleration-limited (a trapezoidal velocity, the best fundamental for given ``R, a_max``),
and the workbench's own limiter never has to clip (clipping zeroes the feedforward and
kicks the elbow torque).  The reference returns the governor's ``(q, qd, qdd)``.

Tuning (full 15 s closed-loop runs from q2_0 = 0.1, 0, -0.05 rad; passive mode, refs in
[-1, 1] rad, 1.2 rad/s, Kinova torque saturation): ``kappa = 8``, ``v = 0.98``,
``a_max = 15 rad/s^2`` (sharper reversals add little swing and cost platform yaw torque) and
``delta = -0.35 rad``.  The swing energy after 15 s is largest near ``delta ~ -0.5 rad``,
but the peak ``|q2| = |x - lambda . alpha|`` is lower there, because the lagging arm is then
still turned against the swing at its extremes; ``-0.35`` was the best peak of those tried.

A reference sees only ``(t, q, qdot)``; the model quantities (``M_r``, ``K``, ``b_j``,
``q_eq``, ``V_eq``, ``E_t``) come from its own :class:`Plant`, built in :meth:`reset`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.special import ellipk

from workbench.plant.equilibrium import SwingEnergy, consistent_configuration, hanging_equilibrium
from workbench.plant.model import KINOVA_SPEED_LIMIT, Q2, Q5, Q7, Plant
from workbench.plant.tasks import Task1
from workbench.scenario import Scenario

#: The elbows this law moves (indices into q).
ELBOWS = (Q5, Q7)


@dataclass(frozen=True)
class SwingModel:
    """Model quantities of eqs. (1)-(3) at the hanging equilibrium (from the MJCF, never typed in)."""

    q_eq: np.ndarray  # hanging equilibrium (10,)
    V_eq: float  # potential energy there [J]
    M00: float  # reduced swing inertia M_r00 [kg m^2]
    K00: float  # reduced gravity stiffness K_00 [N m/rad]
    M0j: np.ndarray  # (2,) momentum coupling M_r05, M_r07
    K0j: np.ndarray  # (2,) CoM-shift coupling K_05, K_07
    E_1rad: float  # energy of a 1 rad swing [J]

    @property
    def omega0(self) -> float:
        return math.sqrt(self.K00 / self.M00)

    @property
    def lam(self) -> np.ndarray:
        """``lambda_j = M_r0j / M_r00`` of the inertia-weighted swing angle ``x``."""
        return self.M0j / self.M00

    @property
    def b(self) -> np.ndarray:
        """Net lever ``b_j = omega0^2 M_r0j - K_0j`` of eq. (3) [N m/rad]."""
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
    energy = SwingEnergy.about(plant, q_eq)
    return SwingModel(q_eq=q_eq, V_eq=energy.V_eq, M00=float(Mr[0, 0]), K00=float(K[0]),
                      M0j=Mr[0, 1:].copy(), K0j=K[1:].copy(),
                      E_1rad=energy.of_swing(task1, 1.0, float(q_eq[Q2])))


class SoftTriangle:
    """Odd, ``2 pi``-periodic waveform ``W`` with ``W' ~ tanh(kappa cos psi) / tanh(kappa)`` (eq. 4).

    ``W``, ``W'`` and ``W''`` are one truncated Fourier series (odd harmonics up to
    ``n_harmonics``) of the integral of ``tanh(kappa cos psi) / tanh(kappa)``, so the three are
    exact derivatives of each other; ``kappa = 0`` is the sinusoid.
    """

    def __init__(self, kappa: float, n_harmonics: int = 101, n_samples: int = 4096) -> None:
        self.kappa = float(kappa)
        if self.kappa <= 1e-9:
            self.k, self.c = np.array([1.0]), np.array([1.0])
        else:
            psi = 2 * np.pi * np.arange(n_samples) / n_samples
            slope = np.tanh(self.kappa * np.cos(psi)) / math.tanh(self.kappa)
            coef = np.fft.rfft(slope).real * 2.0 / n_samples  # cosine coefficients of W'
            self.k = np.arange(1, n_harmonics + 1, 2, dtype=float)
            self.c = coef[1:n_harmonics + 1:2] / self.k  # W = sum c_k sin(k psi)
        self.peak = float(self(math.pi / 2))

    def __call__(self, psi: float) -> float:
        """``W(psi)``."""
        return float(self.c @ np.sin(self.k * psi))

    def slope(self, psi: float) -> float:
        """``W'(psi)``."""
        return float((self.c * self.k) @ np.cos(self.k * psi))

    def curvature(self, psi: float) -> float:
        """``W''(psi)``."""
        return float(-(self.c * self.k * self.k) @ np.sin(self.k * psi))


class Governor:
    """Second-order reference governor: tracks ``(r*, r*_dot, r*_ddot)`` under speed and acceleration bounds.

    ``r_ddot = sat_a(r*_ddot + w^2 (r* - r) + 2 w (r*_dot - r_dot))``, then ``r_dot`` saturated at
    ``v_max`` and at the braking curve ``~ sqrt(2 a_max d)`` towards a bound at distance ``d``
    (semi-implicit Euler), so ``r`` stays in ``[lo, hi]`` without a velocity jump.  With
    feedforward, a feasible target is tracked without lag; from rest (the start of an episode)
    or after a jump of the target it catches up with ``|r_ddot| <= a_max``, ``|r_dot| <= v_max``.
    """

    def __init__(self, r0: np.ndarray, v_max: float, a_max: float, omega: float,
                 lo: float = -math.inf, hi: float = math.inf) -> None:
        self.r = np.asarray(r0, dtype=float).copy()
        self.rd = np.zeros_like(self.r)
        self.rdd = np.zeros_like(self.r)
        self.v_max, self.a_max, self.omega = float(v_max), float(a_max), float(omega)
        self.lo, self.hi = float(lo), float(hi)

    def braking_speed(self, distance: np.ndarray, dt: float) -> np.ndarray:
        """Largest speed that still stops within ``distance``, decelerating by ``a_max dt`` a step.

        The discrete form of ``sqrt(2 a d)`` for semi-implicit Euler: from speed ``v = n a dt``
        the steps cover at most ``a dt^2 (n (n + 1) / 2 + 1/8)``, which gives
        ``v = sqrt(2 a d) - a dt / 2``; along it the speed drops by exactly ``a dt`` a step.
        """
        a = self.a_max
        return np.maximum(np.sqrt(2.0 * a * np.maximum(distance, 0.0)) - 0.5 * a * dt, 0.0)

    def step(self, target: np.ndarray, target_d: np.ndarray, target_dd: np.ndarray,
             dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance by ``dt`` and return ``(r, r_dot, r_ddot)`` (``dt = 0``: the current state)."""
        w = self.omega
        a = target_dd + w * w * (target - self.r) + 2.0 * w * (target_d - self.rd)
        self.rdd = np.clip(a, -self.a_max, self.a_max)
        if dt > 0.0:
            v_hi = np.minimum(self.v_max, self.braking_speed(self.hi - self.r, dt))
            v_lo = -np.minimum(self.v_max, self.braking_speed(self.r - self.lo, dt))
            rd_new = np.clip(self.rd + self.rdd * dt, v_lo, v_hi)
            r_new = np.clip(self.r + rd_new * dt, self.lo, self.hi)
            rd_new = (r_new - self.r) / dt
            self.rdd = (rd_new - self.rd) / dt  # the acceleration actually applied
            self.r, self.rd = r_new, rd_new
        return self.r.copy(), self.rd.copy(), self.rdd.copy()


class EnergyPumping:
    """Energy-based elbow pumping of the passive swing (module docstring, eqs. 1-6).

    Parameters
    ----------
    target_amplitude_rad: the swing whose energy is the target ``E_t`` (default 1 rad, the
        paper's reward target); ignored if ``target_energy_J`` is given.
    target_energy_J: the target energy relative to the hanging equilibrium [J].
    speed_fraction: ``v`` of eq. (6): peak speed of the target waveform over the scenario's
        rate limit ``R`` (Kinova's q5 speed, 1.40 rad/s, if the scenario has none).
    kappa: waveform sharpness of eq. (4) (0: sinusoid; large: triangle).
    phase_rad: the lag ``delta`` of eq. (5) (closed-loop tuned; the linear optimum is 0).
    weights: relative amplitudes of q5 and q7 (each elbow has its own rate limit, so both
        at 1 does the most work).
    band: ``dE / E_t`` of the saturation in eq. (6); ``level_tau_s``: ``tau_l`` of eq. (6).
    lock_gain, lock_radius: ``k_lock`` [rad/s] and ``rho_c`` [rad] of eq. (5).
    freq_tau_s: low-pass time constant of ``Omega``.
    energy: ``"swing"`` regulates ``E_s`` (default), ``"total"`` the recorded ``T + V - V_eq``.
    accel_limit: ``a_max`` of the governor [rad/s^2]; ``governor_omega`` its tracking bandwidth.
    sign: +1 pumps, -1 brakes (removes energy); each elbow's direction comes from ``b_j``.

    The defaults were tuned with full 15 s closed-loop runs from q2_0 = 0.1, 0, -0.05 rad
    (passive mode, refs in [-1, 1] rad, 1.2 rad/s, Kinova torque saturation).
    """

    def __init__(self, target_amplitude_rad: float = 1.0, target_energy_J: float | None = None,
                 speed_fraction: float = 0.98, kappa: float = 8.0, phase_rad: float = -0.35,
                 weights: tuple[float, float] = (1.0, 1.0), band: float = 0.1, level_tau_s: float = 1.0,
                 lock_gain: float = 1.0, lock_radius: float = 0.05, freq_tau_s: float = 1.0,
                 energy: str = "swing", accel_limit: float = 15.0, governor_omega: float = 12.0,
                 sign: float = 1.0) -> None:
        if not 0.0 < target_amplitude_rad < math.pi:
            raise ValueError(f"target_amplitude_rad = {target_amplitude_rad!r}: allowed range is (0, pi) rad")
        if target_energy_J is not None and not target_energy_J > 0.0:
            raise ValueError(f"target_energy_J = {target_energy_J!r}: must be > 0 J")
        if not 0.0 < speed_fraction <= 1.0:
            raise ValueError(f"speed_fraction = {speed_fraction!r}: allowed range is (0, 1]")
        if not 0.0 <= kappa <= 20.0:
            raise ValueError(f"kappa = {kappa!r}: allowed range is [0, 20]")
        if not -math.pi <= phase_rad <= math.pi:
            raise ValueError(f"phase_rad = {phase_rad!r}: allowed range is [-pi, pi]")
        w = np.asarray(weights, dtype=float)
        if w.shape != (2,) or np.any(w < 0) or np.any(w > 1) or not np.any(w > 0):
            raise ValueError(f"weights = {weights!r}: two numbers in [0, 1], not both zero")
        if not 0.0 < band <= 1.0:
            raise ValueError(f"band = {band!r}: allowed range is (0, 1]")
        for name, value in (("level_tau_s", level_tau_s), ("freq_tau_s", freq_tau_s), ("lock_gain", lock_gain)):
            if not value >= 0.0:
                raise ValueError(f"{name} = {value!r}: must be >= 0")
        for name, value in (("lock_radius", lock_radius), ("accel_limit", accel_limit),
                            ("governor_omega", governor_omega)):
            if not value > 0.0:
                raise ValueError(f"{name} = {value!r}: must be > 0")
        if energy not in ("swing", "total"):
            raise ValueError(f"energy = {energy!r}: 'swing' (E_s of the swing mode) or 'total' (T + V - V_eq)")
        if sign not in (1, -1):
            raise ValueError(f"sign = {sign!r}: +1 (pump) or -1 (brake)")
        self.target_amplitude = float(target_amplitude_rad)
        self.target_energy = None if target_energy_J is None else float(target_energy_J)
        self.speed_fraction = float(speed_fraction)
        self.wave = SoftTriangle(kappa)
        self.phase = float(phase_rad)
        self.weights = w
        self.band = float(band)
        self.level_tau = float(level_tau_s)
        self.lock_gain = float(lock_gain)
        self.lock_radius = float(lock_radius)
        self.freq_tau = float(freq_tau_s)
        self.energy = energy
        self.accel_limit = float(accel_limit)
        self.governor_omega = float(governor_omega)
        self.sign = float(sign)
        self.plant: Plant | None = None
        self.model: SwingModel | None = None
        self.E_target = float("nan")
        self._t: float | None = None
        self.last: dict[str, float] = {}

    # ------------------------------------------------------------ set-up
    def reset(self, scenario: Scenario) -> None:
        """Build the model quantities (first call only) and reset the oscillator, filters and governor."""
        if self.model is None:
            self.plant = Plant.load()
            self.task1 = Task1(self.plant, Task1.home_reference(self.plant))
            self.model = swing_model(self.plant, self.task1)
        m = self.model
        if self.target_energy is not None:
            self.E_target = self.target_energy
        elif self.target_amplitude == 1.0:
            self.E_target = m.E_1rad
        else:
            self.E_target = SwingEnergy(self.plant, m.V_eq).of_swing(self.task1, self.target_amplitude,
                                                                      float(m.q_eq[Q2]))
        rate = float(scenario.rate_limit)
        self.rate = rate if math.isfinite(rate) else float(KINOVA_SPEED_LIMIT[Q5 - 3])
        self.lo, self.hi = float(scenario.ref_min), float(scenario.ref_max)
        self.home = m.q_eq[list(ELBOWS)].copy()
        bound = float(np.min(np.minimum(self.home - self.lo, self.hi - self.home)))
        self.gain_cap = max(bound, 0.0) / self.wave.peak  # keeps alpha* inside the bounds
        self.direction = -np.sign(m.b)  # d_j = -sign(b_j): alpha_j has the sign of b_j x_dot
        self.governor = Governor(self.home, 0.995 * self.rate, self.accel_limit, self.governor_omega,
                                 self.lo, self.hi)
        self._t = None
        self.psi = 0.0
        self.level = 0.0
        self.Omega = m.omega0
        self.last = {}

    # ------------------------------------------------------------ measurement
    def swing_state(self, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float, float]:
        """``(E, rho, psi_m)``: recorded energy ``T + V - V_eq``, swing radius and phase of eq. (5)."""
        m, plant = self.model, self.plant
        d = plant.set_state(q, qdot)
        M = plant.mass_matrix(d)
        mujoco.mj_energyPos(plant.model, d)
        E = 0.5 * float(qdot @ M @ qdot) + float(d.energy[0]) - m.V_eq
        p2 = float(M[Q2] @ qdot)
        x = (q[Q2] - m.q_eq[Q2]) + float(m.lam @ (q[list(ELBOWS)] - m.q_eq[list(ELBOWS)]))
        u = 2.0 * math.sin(0.5 * x)
        v = p2 / (m.M00 * m.omega0)
        return E, math.hypot(u, v), math.atan2(-v, u)

    def swing_energy(self, rho: float) -> float:
        """``E_s = K_00 rho^2 / 2`` of the swing mode [J]."""
        return 0.5 * self.model.K00 * rho * rho

    def frequency(self, rho: float) -> float:
        """Pendulum frequency ``omega0 pi / (2 K(m))``, ``m = sin^2(theta/2) = (rho/2)^2``."""
        k2 = min((0.5 * rho) ** 2, 0.95)
        return self.model.omega0 * math.pi / (2.0 * float(ellipk(k2)))

    # ------------------------------------------------------------ the law
    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> dict[str, np.ndarray]:
        m = self.model
        if m is None:
            raise RuntimeError("EnergyPumping: call reset(scenario) before the first sample")
        E, rho, psi_m = self.swing_state(np.asarray(q, dtype=float), np.asarray(qdot, dtype=float))
        E_reg = self.swing_energy(rho) if self.energy == "swing" else E
        u_level = min(1.0, max(-1.0, (self.E_target - E_reg) / (self.band * self.E_target)))
        if self._t is None:  # first call: start at the measured phase, the level settled
            self.psi = psi_m + self.phase if rho > 1e-12 else 0.0
            self.level = u_level
            dt = 0.0
        else:
            dt = max(0.0, t - self._t)
        self._t = t
        # eq. (5): phase oscillator; Omega and the level l of eq. (6) are first-order filters
        conf = rho * rho / (rho * rho + self.lock_radius ** 2)
        psi_dot = self.Omega + self.lock_gain * conf * math.sin(psi_m + self.phase - self.psi)
        Omega_dot = (self.frequency(rho) - self.Omega) / self.freq_tau if self.freq_tau > 0 else 0.0
        level_dot = (u_level - self.level) / self.level_tau if self.level_tau > 0 else 0.0
        if dt > 0.0:
            self.psi += psi_dot * dt
            self.Omega = self.Omega + Omega_dot * dt if self.freq_tau > 0 else self.frequency(rho)
            self.level = self.level + level_dot * dt if self.level_tau > 0 else u_level
        # eq. (6): A = l v R / Omega and its rate, capped so that alpha* stays inside the bounds
        vR = self.speed_fraction * self.rate
        gain = self.level * vR / self.Omega
        gain_dot = vR * (level_dot / self.Omega - self.level * Omega_dot / self.Omega ** 2)
        if abs(gain) > self.gain_cap:
            gain, gain_dot = math.copysign(self.gain_cap, gain), 0.0
        # eq. (4): the target waveform and its derivatives, then the governor
        W, W1, W2 = self.wave(self.psi), self.wave.slope(self.psi), self.wave.curvature(self.psi)
        amp = self.sign * self.direction * self.weights
        q_star = self.home + amp * gain * W
        qd_star = amp * (gain * W1 * psi_dot + gain_dot * W)
        qdd_star = amp * (gain * W2 * psi_dot ** 2 + 2.0 * gain_dot * W1 * psi_dot)
        qr, qd, qdd = self.governor.step(q_star, qd_star, qdd_star, dt)
        self.last = {"E": E, "E_reg": E_reg, "rho": rho, "psi_m": psi_m, "psi": self.psi,
                     "level": self.level, "Omega": self.Omega, "gain": gain}
        return {"q": qr, "qd": qd, "qdd": qdd}


__all__ = ["EnergyPumping", "Governor", "SwingModel", "SoftTriangle", "swing_model", "ELBOWS"]
