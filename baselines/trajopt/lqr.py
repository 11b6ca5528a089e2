r"""The ``trajopt-lqr`` reference: the cached optimum tracked by a time-varying LQR (``docs/trajopt_lqr.md``).

The plan is the one :class:`~baselines.trajopt.reference.TrajOpt` replays open loop (the same cache
file, found and checked the same way); this reference closes the loop around it on the reduced
model of :mod:`baselines.trajopt.ocp`: state ``x = (q2, p2/m22, q5, q7, qd5, qd7)``, input the elbow
accelerations ``a = (qdd5, qdd7)`` [rad/s^2], held over each shooting interval ``h``.

Linearisation: the OCP's own interval map ``x_{k+1} = F(x_k, a_k)`` (RK4 for the swing, exact for the
elbows; ``ocp`` module docstring) differentiated by CasADi along the optimum ``(x*_k, a*_k)``,

    (1)  A_k = dF/dx (x*_k, a*_k),   B_k = dF/da (x*_k, a*_k),   dx_{k+1} = A_k dx_k + B_k da_k.

Time-varying LQR (Bertsekas, "Dynamic Programming and Optimal Control", vol. I, sec. 4.1: the
finite-horizon linear-quadratic problem; used for trajectory stabilisation as in Tedrake,
"Underactuated Robotics", ch. "Linear Quadratic Regulators"): minimise
``dx_N' Q_f dx_N + sum_k (dx_k' Q dx_k + da_k' R da_k)`` subject to (1); the backward discrete
Riccati recursion, written here in numpy,

    (2)  S_N = Q_f,
         K_k = (R + B_k' S_{k+1} B_k)^{-1} B_k' S_{k+1} A_k,
         S_k = Q + A_k' S_{k+1} (A_k - B_k K_k),

gives ``da_k = -K_k dx_k``.  python-control's ``dlqr`` solves the stationary problem only; it checks
(2): frozen at one node, the recursion converges to ``control.dlqr``'s gain (:func:`frozen_gain`,
``tests/baselines/trajopt/test_lqr.py``).  Weights by Bryson's rule, ``Q = diag(1/dx_max^2)``,
``R = diag(1/da_max^2)`` (:class:`LQRWeights`).

The command (:class:`TrajOptLQR`): at each node ``t_k = k h`` the swing state is measured from the
sensed ``q, qdot`` (``p2 = M[q2,:] B (qd2, qd5, qd7)``, the reduced model's momentum, nominal masses),
the elbow state is the command's own (the shaped reference, which task 2 tracks), and

    (3)  a_k = a*_k - K_k (x_k - x*_k)

is held until ``t_{k+1}``.  Every 1 kHz step the command ``(r, v, a)`` is integrated as the
workbench's shaper integrates it (``r += v dt + a dt^2/2``, ``v += a dt``) and ``a`` is bounded as the
shaper bounds it (``docs/shaping.md`` step 5: the rate limit, the braking curves to both position
bounds, ``|a| <= a_max``), so every sample is feasible and passes the shaping unchanged.
"""

from __future__ import annotations

import math
import os
from dataclasses import astuple, dataclass, fields
from pathlib import Path
from typing import Any

import casadi as ca
import mujoco
import numpy as np

from baselines.trajopt.command import ElbowCommand
from baselines.trajopt.ocp import NU, NX, OCPSettings, PlanarSwing, Solution, measured_momentum
from baselines.trajopt.reference import TrajOpt
from workbench.paths import default_model_path
from workbench.plant.model import Q2
from workbench.scenario import Scenario


@dataclass(frozen=True)
class LQRWeights:
    """Bryson's rule: the largest deviation of each state and input one would accept.

    ``Q = diag(1 / dx_max^2)`` over ``x = (q2, p2/m22, q5, q7, qd5, qd7)``, ``R = diag(1 / da_max^2)``,
    ``Q_f = Q`` with the swing's two entries times ``terminal_factor`` (the horizon's end is what
    the plan maximises).  Why these values: ``docs/trajopt_lqr.md``.
    """

    q2_rad: float = 0.02  # swing angle
    p2_rad_s: float = 0.05  # swing momentum over m22 (a velocity)
    elbow_rad: float = 0.5  # elbow positions (the command's state)
    elbow_rate_rad_s: float = 1.2  # elbow velocities (the rate limit)
    accel_rad_s2: float = 10.0  # elbow accelerations (the acceleration bound)
    terminal_factor: float = 10.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value < math.inf:
                raise ValueError(f"{f.name} = {value!r}: must be a positive finite number")

    def Q(self) -> np.ndarray:
        """Running state weight ``diag(1 / dx_max^2)``."""
        tol = np.array([self.q2_rad, self.p2_rad_s, self.elbow_rad, self.elbow_rad,
                        self.elbow_rate_rad_s, self.elbow_rate_rad_s])
        return np.diag(1.0 / tol ** 2)

    def R(self) -> np.ndarray:
        """Input weight ``diag(1 / da_max^2)``."""
        return np.eye(NU) / self.accel_rad_s2 ** 2

    def Qf(self) -> np.ndarray:
        """Terminal weight: :meth:`Q` with the swing's entries ``(q2, p2/m22)`` times ``terminal_factor``."""
        Qf = self.Q()
        Qf[0:2, 0:2] *= self.terminal_factor
        return Qf


# ---------------------------------------------------------------------- linearisation (1)
_SWINGS: dict[str, PlanarSwing] = {}


def planar_swing(model_path: str | os.PathLike | None = None) -> PlanarSwing:
    """The reduced model of the MJCF at ``model_path`` (default: the shipped plant), built once per process."""
    path = str(Path(model_path or default_model_path()).resolve())
    if path not in _SWINGS:
        _SWINGS[path] = PlanarSwing(mujoco.MjModel.from_xml_path(path))
    return _SWINGS[path]


def interval_map(swing: PlanarSwing, settings: OCPSettings) -> ca.Function:
    """``(x, a) -> x_next``: the OCP's interval map ``F`` with ``a`` in rad/s^2 (the OCP scales it by ``a_max``)."""
    F = swing.interval_function(settings, settings.accel_limit)
    x, a = ca.SX.sym("x", NX), ca.SX.sym("a", NU)
    return ca.Function("interval_map", [x, a], [F(x, a / settings.accel_limit)[0]], ["x", "a"], ["x1"])


def interval_jacobians(swing: PlanarSwing, settings: OCPSettings) -> ca.Function:
    """``(x, a) -> (dF/dx, dF/da)`` of :func:`interval_map`: eq. (1), by CasADi's algorithmic differentiation."""
    F = interval_map(swing, settings)
    x, a = ca.SX.sym("x", NX), ca.SX.sym("a", NU)
    x1 = F(x, a)
    return ca.Function("interval_jacobians", [x, a], [ca.jacobian(x1, x), ca.jacobian(x1, a)],
                       ["x", "a"], ["A", "B"])


def linearise(swing: PlanarSwing, settings: OCPSettings, solution: Solution) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (1) along the optimum: ``A`` of shape ``(N, 6, 6)`` and ``B`` of shape ``(N, 6, 2)``."""
    N = len(solution.A)
    A, B = interval_jacobians(swing, settings).map(N, "serial")(solution.X[:-1].T, solution.A.T)
    # a mapped output is the per-node matrices side by side: (6, 6 N) and (6, 2 N)
    A = np.array(A).reshape(NX, N, NX).transpose(1, 0, 2)
    B = np.array(B).reshape(NX, N, NU).transpose(1, 0, 2)
    return A, B


# ---------------------------------------------------------------------- Riccati (2)
def tv_lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
           Qf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2), the backward discrete Riccati recursion: gains ``K`` ``(N, m, n)``, costs-to-go ``S`` ``(N+1, n, n)``.

    ``u_k = -K_k x_k`` minimises ``x_N' Qf x_N + sum_k (x_k' Q x_k + u_k' R u_k)`` subject to
    ``x_{k+1} = A_k x_k + B_k u_k``; ``x_k' S_k x_k`` is the optimal cost from node ``k``.
    """
    N, n, m = B.shape
    K = np.zeros((N, m, n))
    S = np.zeros((N + 1, n, n))
    S[N] = Qf
    for k in range(N - 1, -1, -1):
        Ak, Bk, Sn = A[k], B[k], S[k + 1]
        BtS = Bk.T @ Sn
        K[k] = np.linalg.solve(R + BtS @ Bk, BtS @ Ak)
        Sk = Q + Ak.T @ Sn @ (Ak - Bk @ K[k])
        S[k] = 0.5 * (Sk + Sk.T)  # symmetric in exact arithmetic; keep it so
    return K, S


def frozen_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, max_iter: int = 100_000,
                tol: float = 1e-13) -> np.ndarray:
    """Eq. (2) on one frozen ``(A, B)`` iterated to its fixed point: the stationary gain, the solution of the
    discrete algebraic Riccati equation that ``control.dlqr(A, B, Q, R)`` solves directly."""
    S = Q.copy()
    for _ in range(max_iter):
        BtS = B.T @ S
        K = np.linalg.solve(R + BtS @ B, BtS @ A)
        Sn = Q + A.T @ S @ (A - B @ K)
        Sn = 0.5 * (Sn + Sn.T)
        if np.max(np.abs(Sn - S)) <= tol * np.max(np.abs(Sn)):
            return K
        S = Sn
    raise RuntimeError(f"the Riccati recursion did not converge in {max_iter} iterations")


def error_transition(A: np.ndarray, B: np.ndarray, K: np.ndarray, start: int = 0,
                     stop: int | None = None) -> np.ndarray:
    """``Phi = (A_{stop-1} - B_{stop-1} K_{stop-1}) ... (A_start - B_start K_start)``: how the linear closed
    loop carries a deviation at node ``start`` to node ``stop``."""
    Phi = np.eye(A.shape[1])
    for k in range(start, len(A) if stop is None else stop):
        Phi = (A[k] - B[k] @ K[k]) @ Phi
    return Phi


@dataclass(frozen=True)
class TrackingDesign:
    """The linearisation (1) along one optimum and its gains (2)."""

    X: np.ndarray  # (N+1, 6) the optimum's nodes x*_k
    U: np.ndarray  # (N, 2) its elbow accelerations a*_k [rad/s^2]
    A: np.ndarray  # (N, 6, 6)
    B: np.ndarray  # (N, 6, 2)
    K: np.ndarray  # (N, 2, 6)
    S: np.ndarray  # (N+1, 6, 6)
    h: float  # the shooting interval [s]
    m22: float  # the scale of the state's momentum entry (``PlanarSwing.m22_home``)


_DESIGNS: dict[tuple[Any, ...], TrackingDesign] = {}


def design(solution: Solution, settings: OCPSettings, weights: LQRWeights,
           model_path: str | os.PathLike | None = None) -> TrackingDesign:
    """The :class:`TrackingDesign` of ``solution`` (computed once per process for a solution and weights)."""
    path = str(Path(model_path or default_model_path()).resolve())
    key = (path, solution.meta.get("key"), astuple(settings), astuple(weights),
           solution.X.tobytes(), solution.A.tobytes())
    if key not in _DESIGNS:
        swing = planar_swing(path)
        A, B = linearise(swing, settings, solution)
        K, S = tv_lqr(A, B, weights.Q(), weights.R(), weights.Qf())
        _DESIGNS[key] = TrackingDesign(X=solution.X.copy(), U=solution.A.copy(), A=A, B=B, K=K, S=S,
                                       h=float(solution.meta["interval_s"]), m22=swing.m22_home)
    return _DESIGNS[key]


# ---------------------------------------------------------------------- the reference (3)
class TrajOptLQR(TrajOpt):
    """The cached optimum of :class:`TrajOpt` tracked by the time-varying LQR, eq. (3).

    ``reset(scenario)`` loads the same cached solution as ``trajopt`` (a missing one is the same
    clear error: run ``workbench optimize``) and designs the gains (once per process and
    solution: the design costs far more than a step).  ``__call__`` returns the command
    ``{"q", "qd", "qdd"}`` of one feasible motion; it passes the workbench's shaping unchanged.
    Options (``--ref-opt``): the Bryson tolerances of :class:`LQRWeights` and ``gain_scale`` (a
    factor on ``K``; 0 replays the plan through the same integration, open loop) and ``rate_margin``
    (the plan tracked: the one solved within that share of the rate limit).  ``log`` holds,
    per node, ``(t, x - x*, da)``.
    """

    name = "trajopt-lqr"
    #: the optimum of a comparison is the plan's open-loop replay (``trajopt``), not its tracker
    is_optimum = False

    def __init__(self, cache_dir: str | os.PathLike | None = None, gain_scale: float = 1.0,
                 q2_rad: float = LQRWeights.q2_rad, p2_rad_s: float = LQRWeights.p2_rad_s,
                 elbow_rad: float = LQRWeights.elbow_rad, elbow_rate_rad_s: float = LQRWeights.elbow_rate_rad_s,
                 accel_rad_s2: float = LQRWeights.accel_rad_s2,
                 terminal_factor: float = LQRWeights.terminal_factor,
                 rate_margin: float | None = None) -> None:
        super().__init__(cache_dir, rate_margin)
        if isinstance(gain_scale, bool) or not isinstance(gain_scale, (int, float)) \
                or not 0.0 <= gain_scale < math.inf:
            raise ValueError(f"gain_scale = {gain_scale!r}: must be a finite number >= 0")
        self.gain_scale = float(gain_scale)
        self.weights = LQRWeights(q2_rad, p2_rad_s, elbow_rad, elbow_rate_rad_s, accel_rad_s2, terminal_factor)
        self.design: TrackingDesign | None = None
        self.log: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._cmd = ElbowCommand()  # the integrated command (the shaper's motion)
        self._node = -1  # the interval whose feedback is held
        self._plan = (0.0, 0.0)  # its acceleration, eq. (3), before the step's bounds
        self._swing: PlanarSwing | None = None  # the reduced model measure() reads (reset sets it)

    def plan_scenario(self, scenario: Scenario) -> Scenario:
        """The scenario whose cached optimum is tracked: the episode's own (a study may plan on another,
        e.g. the nominal limits while the episode's shaping allows more)."""
        return scenario

    def reset(self, scenario: Scenario) -> None:
        """Load the plan (:meth:`plan_scenario`'s cached optimum, as ``trajopt`` does), design the gains and
        take the episode's shaping limits (``ref_min``, ``ref_max``, ``rate_limit``, ``accel_limit``)."""
        super().reset(self.plan_scenario(scenario))
        assert self.solution is not None
        self.design = design(self.solution, self.settings, self.weights)
        self._swing = planar_swing()  # the sensed swing's model, looked up once (measure runs at 50 Hz)
        self._cmd.reset(scenario, float(self._swing.model.opt.timestep), self.settings.accel_limit)
        self._node = -1
        self._plan = (0.0, 0.0)
        self.log = []

    # ------------------------------------------------------------------ feedback
    def measure(self, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float]:
        """``(q2, p2 / m22)`` from the sensed state: ``p2 = M[q2,:] B (qd2, qd5, qd7)``, the reduced nominal model."""
        assert self.design is not None and self._swing is not None
        return float(q[Q2]), measured_momentum(self._swing.row, q, qdot) / self.design.m22

    def _feedback(self, k: int, q: np.ndarray, qdot: np.ndarray, r5: float, r7: float, v5: float,
                  v7: float) -> tuple[float, float]:
        """Eq. (3) at node ``k``: ``a*_k - K_k (x_k - x*_k)``, ``x_k`` the measured swing and the command's elbows."""
        dsg = self.design
        assert dsg is not None
        if k >= len(dsg.U):  # past the horizon: no plan (the caller brakes to rest)
            return 0.0, 0.0
        q2, p2 = self.measure(q, qdot)
        dx = np.array([q2, p2, r5, r7, v5, v7]) - dsg.X[k]
        da = -self.gain_scale * (dsg.K[k] @ dx)
        self.log.append((k * dsg.h, dx, da))
        return float(dsg.U[k, 0] + da[0]), float(dsg.U[k, 1] + da[1])

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> dict[str, tuple[float, float]]:
        dsg = self.design
        if dsg is None:
            raise RuntimeError("TrajOptLQR.reset(scenario) must be called before the first sample")
        r5, r7, v5, v7 = pred = self._cmd.predict(q)
        # the node whose interval holds t (as Solution.sample selects it)
        k = int(math.floor(t / dsg.h + 1e-9))
        if k != self._node:
            self._node = k
            self._plan = self._feedback(k, q, qdot, r5, r7, v5, v7)
        if k >= len(dsg.U):  # past the horizon: brake to rest
            return self._cmd.step(pred, None, None)
        return self._cmd.step(pred, self._plan[0], self._plan[1])


class TrajOptLQRMargin(TrajOptLQR):
    """``trajopt-lqr`` tracking a plan with room: the optimum solved within :data:`MARGIN` of the rate limit, so
    that the feedback has rate left to add energy where the swing falls behind (``docs/trajopt_lqr.md``)."""

    name = "trajopt-lqr-margin"
    label = "trajopt-lqr on a plan solved within 90 % of the rate limit"

    default_rate_margin = 0.9


__all__ = ["TrajOptLQR", "TrajOptLQRMargin", "LQRWeights", "TrackingDesign", "design", "linearise", "tv_lqr",
           "frozen_gain", "error_transition", "interval_map", "interval_jacobians", "planar_swing"]
