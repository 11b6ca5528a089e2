"""Controller variants that keep task 1 on a plant that differs from the model.

The nominal hierarchy (:class:`~workbench.control.compiled.FastHierarchicalController`) is exact
only for an exact model and an exact measurement.  Two additions, usable apart or together,
sit behind the same :class:`~workbench.control.types.Controller` protocol:

* :class:`ObserverController`: a generalized-momentum disturbance observer on the nominal model
  (De Luca & Mattone 2003; Haddadin et al. 2017) estimates the generalized forces the model
  misses -- a payload, mass errors, joint damping and friction -- from the torques the actuators
  deliver, and the controller subtracts the estimate in the actuated directions, the swing axis
  left passive (``tau[q2] = 0`` exactly).  Compiled: its step is
  :func:`~workbench.control.kernels.observer.control_observed`.
* :class:`StateEstimate`: a steady-state Kalman filter per joint between the sensor and the
  controller, predicting with the nominal model's acceleration (and the observer's estimate), so
  that sensor noise does not reach the task forces through the PD law's damping.

Equations, sources and the choices made: ``docs/observer.md``.  The variants by name:
:data:`CONTROLLERS` (``nominal``, ``observer``, ``estimator``, ``robust``).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from numba import njit

from workbench.control.compiled import FastHierarchicalController
from workbench.control.kernels.observer import (
    B_ACC,
    B_GAIN,
    B_HI,
    B_INVDT,
    B_LAG,
    B_LEN,
    B_LO,
    B_POLES,
    B_PRIMED,
    B_R,
    B_STEP,
    B_TAU,
    LAG_MAX,
    control_observed,
)
from workbench.control.kernels.observer import observer_gain as observer_pole
from workbench.control.layout import JIT
from workbench.control.types import Gains, Mode
from workbench.plant.model import ARM, NV, Plant
from workbench.plant.perturbation import NominalModelController, Sensor
from workbench.plant.tasks import Task1Reference

#: the observer's default bandwidth K_O [rad/s]: chosen so that the loop stays stable under the 10 ms
#: actuation latency the sweep asks for (a higher gain rejects more and tolerates less latency:
#: docs/observer.md, "The gain"; ``python benchmarks/observer.py`` measures the trade)
OBSERVER_GAIN = 25.0


class ObserverController(FastHierarchicalController):
    """The hierarchy with a generalized-momentum disturbance observer (docs/observer.md).

    ``observer_gain`` is ``K_O`` [rad/s], the bandwidth of ``r_dot = K_O (tau_ext - r)``; 0 keeps
    the observer's bookkeeping (the predicted acceleration a :class:`StateEstimate` uses) without
    estimating or compensating anything.  ``arm_observer_gain``: the arm joints' own (default the
    same); ``latency_s``: the actuation latency the residual assumes (docs/observer.md).  Requires
    the cross-coupling compensation (its velocity products give ``C qdot``).  The output's ``tau``,
    ``u_p`` and controls include the compensation; ``g``, ``tau_u``, ``JbarT_F`` and ``F`` are the
    hierarchy's before it (so ``tau - g - tau_u - JbarT_F`` is what the observer added).  Everything
    else is :class:`FastHierarchicalController`'s.
    """

    _kernel = staticmethod(control_observed)

    def __init__(self, plant: Plant, mode: Mode = "passive", gains: Gains | None = None,
                 task1_ref: Task1Reference | None = None, projection: bool = True,
                 compensation: Literal["tau_u", "none"] = "tau_u", cond_limit: float = 1e4,
                 fd_step: float = 1e-6, observer_gain: float = OBSERVER_GAIN, latency_s: float = 0.0,
                 arm_observer_gain: float | None = None) -> None:
        if compensation != "tau_u":
            raise ValueError("the observer needs the cross-coupling compensation (compensation='tau_u')")
        arm_gain = observer_gain if arm_observer_gain is None else arm_observer_gain
        for key, value in (("observer_gain", observer_gain), ("arm_observer_gain", arm_gain)):
            if not (math.isfinite(value) and 0.0 <= value <= 5.0 / plant.dt):
                raise ValueError(f"{key} = {value!r}: expected 0 to {5.0 / plant.dt:g} rad/s")
        lag = int(math.floor(latency_s / plant.dt + 0.5)) if math.isfinite(latency_s) else -1
        if not 0 <= lag <= LAG_MAX:
            raise ValueError(f"latency_s = {latency_s!r}: expected 0 to {LAG_MAX * plant.dt:g} s")
        super().__init__(plant, mode=mode, gains=gains, task1_ref=task1_ref, projection=projection,
                         compensation=compensation, cond_limit=cond_limit, fd_step=fd_step)
        self._obs = np.zeros(B_LEN)
        self.latency_s = lag * plant.dt
        self._obs[B_LAG] = lag
        self.observer_gain = float(observer_gain)
        m = plant.model
        lo = np.full(NV, -np.inf)
        hi = np.full(NV, np.inf)
        limited = np.asarray(m.actuator_forcelimited, dtype=bool)
        lo[:m.nu][limited] = m.actuator_forcerange[limited, 0]
        hi[:m.nu][limited] = m.actuator_forcerange[limited, 1]
        self._obs[B_LO:B_LO + NV], self._obs[B_HI:B_HI + NV] = lo, hi
        self.arm_observer_gain = float(arm_gain)
        self._obs[B_POLES:B_POLES + NV] = observer_pole(self.observer_gain, plant.dt)
        self._obs[B_POLES + ARM.start:B_POLES + ARM.stop] = observer_pole(self.arm_observer_gain, plant.dt)
        self._obs[B_GAIN] = float(np.max(self._obs[B_POLES:B_POLES + NV]))
        self._obs[B_INVDT] = 1.0 / plant.dt
        self._state = (*self._state, self._obs)

    def reset(self) -> None:
        """An episode's start: the conditioning iteration and the observer start again (no estimate)."""
        super().reset()
        self._obs[B_R:B_R + NV] = 0.0
        self._obs[B_PRIMED] = 0.0
        self._obs[B_STEP] = 0.0
        self._obs[B_ACC:B_ACC + NV] = 0.0

    @property
    def disturbance(self) -> np.ndarray:
        """The estimate ``r`` of the generalized forces the model misses [N m, N] (a copy)."""
        return self._obs[B_R:B_R + NV].copy()

    @property
    def predicted_acceleration(self) -> np.ndarray:
        """``M^-1 (tau_a - C qdot - g + r)`` at the last computed state (a view)."""
        return self._obs[B_ACC:B_ACC + NV]

    @property
    def delivered_torque(self) -> np.ndarray:
        """The generalized force the actuators deliver for the last command (clipped at their ranges; a view)."""
        return self._obs[B_TAU:B_TAU + NV]


# ---------------------------------------------------------------------------------- the state estimate
def kalman_gain(dt: float, noise_q: float, noise_qdot: float, accel_std: float) -> np.ndarray:
    """The steady-state Kalman gain (2 x 2) of one joint's ``(q, qdot)`` under MuJoCo's semi-implicit Euler.

    Model: ``qdot+ = qdot + dt a``, ``q+ = q + dt qdot+``, ``a`` the model's acceleration plus white
    noise of std ``accel_std``; both ``q`` and ``qdot`` measured with white noise of stds
    ``noise_q``, ``noise_qdot``.  Solves the discrete algebraic Riccati equation (docs/observer.md).
    """
    from scipy.linalg import solve_discrete_are

    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([[dt * dt], [dt]])
    Q = B @ B.T * accel_std ** 2 + 1e-18 * np.eye(2)
    R = np.diag([max(noise_q, 1e-12) ** 2, max(noise_qdot, 1e-12) ** 2])
    P = solve_discrete_are(A.T, np.eye(2), Q, R)  # the a-priori covariance
    return P @ np.linalg.inv(P + R)


@njit(**JIT)
def _correct(y_q: np.ndarray, y_qd: np.ndarray, pred: np.ndarray, K: np.ndarray, primed: bool,
             q: np.ndarray, qd: np.ndarray) -> None:
    """``x = x- + K (y - x-)`` per joint into ``q``, ``qd`` (the measurement itself before the first prediction)."""
    for j in range(y_q.shape[0]):
        if primed:
            eq = y_q[j] - pred[0, j]
            ev = y_qd[j] - pred[1, j]
            q[j] = pred[0, j] + K[0, 0] * eq + K[0, 1] * ev
            qd[j] = pred[1, j] + K[1, 0] * eq + K[1, 1] * ev
        else:
            q[j] = y_q[j]
            qd[j] = y_qd[j]


@njit(**JIT)
def _predict(q: np.ndarray, qd: np.ndarray, acc: np.ndarray, dt: float, pred: np.ndarray) -> None:
    """``qdot- = qdot + dt a``, ``q- = q + dt qdot-`` (MuJoCo's semi-implicit Euler) into ``pred``."""
    for j in range(q.shape[0]):
        v = qd[j] + dt * acc[j]
        pred[1, j] = v
        pred[0, j] = q[j] + dt * v


class StateEstimate(NominalModelController):
    """The controller computing on an estimate of the state, not the raw measurement (docs/observer.md).

    Each step: the measurement (the ``sensor``'s, or the state in ``d``) corrects the prediction
    made at the previous step by the steady-state Kalman gain (:func:`kalman_gain`); the wrapped
    :class:`ObserverController` computes on the estimate (its nominal model's position stage at
    ``q_hat``); its predicted acceleration (with the disturbance estimate, where the observer
    runs) predicts the next state.  ``noise_q``, ``noise_qdot``: the sensor noise the filter is
    designed for [rad, rad/s]; ``accel_std``: the acceleration the model may miss [rad/s^2].
    """

    #: the closed loop records the true task-1 error, not the one of the estimate
    estimates_state = True

    def __init__(self, controller: ObserverController, sensor: Sensor | None = None, noise_q: float = 5e-4,
                 noise_qdot: float = 5e-3, accel_std: float = 2.0) -> None:
        if not isinstance(controller, ObserverController):
            raise TypeError("StateEstimate wraps an ObserverController (its predicted acceleration)")
        super().__init__(controller, sensor)
        self.noise_q, self.noise_qdot, self.accel_std = float(noise_q), float(noise_qdot), float(accel_std)
        self._dt = float(controller.plant.dt)
        self.K = kalman_gain(self._dt, self.noise_q, self.noise_qdot, self.accel_std)
        self._pred = np.zeros((2, NV))
        self._primed = False
        self._acc = controller.predicted_acceleration

    def with_sensor(self, sensor: Sensor | None) -> StateEstimate:
        """The same estimate reading ``sensor`` (the episode runner's, on a noisy plant)."""
        return StateEstimate(self.inner, sensor, self.noise_q, self.noise_qdot, self.accel_std)

    def _nominal(self, d: Any) -> Any:
        dn, s = self._data, self.sensor
        y_q, y_qd = (d.qpos, d.qvel) if s is None else (s.q, s.qdot)
        _correct(y_q, y_qd, self._pred, self.K, self._primed, dn.qpos, dn.qvel)
        dn.time = d.time
        self._fwd(self._model, dn)
        return dn

    def compute_ctrl(self, d: Any, ref: Any, ctrl: np.ndarray) -> Any:
        out = self.inner.compute_ctrl(self._nominal(d), ref, ctrl)
        _predict(self._data.qpos, self._data.qvel, self._acc, self._dt, self._pred)
        self._primed = True
        return out

    def compute(self, d: Any, ref: Any) -> Any:
        out = self.inner.compute(self._nominal(d), ref)
        _predict(self._data.qpos, self._data.qvel, self._acc, self._dt, self._pred)
        self._primed = True
        return out

    def reset(self) -> None:
        super().reset()
        self._primed = False

    @property
    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the last estimate ``(q_hat, qdot_hat)``."""
        return self._data.qpos.copy(), self._data.qvel.copy()

    def __getattr__(self, name: str) -> Any:
        if name in ("K", "_pred", "_primed", "_acc", "_dt", "noise_q", "noise_qdot", "accel_std"):
            raise AttributeError(name)
        return super().__getattr__(name)


__all__ = ["OBSERVER_GAIN", "ObserverController", "StateEstimate", "kalman_gain"]
