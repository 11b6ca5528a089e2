r"""The ``mpc`` reference: nonlinear model predictive control of the swing on the reduced model (``docs/mpc.md``).

Every ``period_s`` the reference measures the swing, solves a receding-horizon problem on the
reduced planar model of :mod:`baselines.trajopt.ocp` in its closed form (:mod:`baselines.trajopt.compact`)
and applies the first part of the plan; between solves it plays the plan on.

Problem (direct multiple shooting, IPOPT; the same state, input and shaping bounds as ``trajopt``):
state ``x = (q2, p2/m22, q5, q7, qd5, qd7)``, input ``u = (qdd5, qdd7) / a_max`` piecewise constant
on ``H = horizon_s / interval_s`` intervals of the compact interval map ``F``,

    maximise   w_E E(x_H) + s q2(x_{k_T}) - w sum_k |u_k|^2 / H                         (M1)
    subject to x_0 = x(t) (measured),  x_{k+1} = F(x_k, u_k),
               ref_min <= q5, q7 <= ref_max,  and so do q5 + qd5 |qd5| / (2 a_max), q7 + ...  (k >= 1)
               |qd5|, |qd7| <= rate_margin * rate_limit,  |u| <= 1,  |q2| <= swing_max_rad  (k >= 1),
               hardware profile: |qdot_j| <= speed_margin * qdot_max_j (j = q4..q10).

* Away from the episode's end (``w_E = 1, s = 0``) the plan maximises the swing's energy at the
  horizon's end, ``E`` the oscillation energy about the posture's own equilibrium (:meth:`CompactSwing.
  oscillation_energy`, eq. C2): it rewards pumping and nothing else (not a shifted centre, not the
  elbows' own speed).  ``terminal = "home"`` instead asks for the elbows at home and at rest at the
  horizon's end and maximises the swing energy there (``docs/mpc.md`` measures both).
* Once the episode's end ``T`` lies within ``final_horizon_s`` a second problem of that horizon takes
  over (``w_E = 0``): it maximises ``s q2(T)`` at the node ``k_T`` of ``T``, as ``trajopt`` does over
  the whole episode, on a horizon that shrinks to ``T``.  The sign ``s`` is chosen once, at the switch,
  by solving both signs from two guesses (the plan so far and a pumping rollout) and keeping the best.
  Energy alone does not time the swing's last peak to ``T``; with a 12 s final horizon the plan has
  several swings to do so (``docs/mpc.md``: 2 s reach 93.6 % of the optimum from 0 rad, 12 s 96.6 %).
* The braking term keeps every node able to stop inside the bounds, so the next problem, started
  from the command's elbow state, is feasible; node 0 (the measured state) has no bounds of its own,
  so a command driven to a bound or to the full rate (after a fallback) does not make it infeasible.
* The torque and wrench bounds of ``trajopt`` are left out: they are never active along its optimum
  (``docs/mpc.md``), and they are 7,783 of the 18,433 nodes of its interval's expression graph; the
  episode's metrics report the torques used.

The model's region: the plan assumes a planar swing, the suspension's other hinges (q1, q3) at rest
at zero.  Where the sensed state leaves that plane by more than ``model_tol`` (a large push on the
platform does; the sweep's other families do not) the reference brakes the elbows to rest, the
hierarchy alone recovers the swing, and the first interval back in the plane re-plans (the time held
is counted as ``off_model_s``).

The NLP's functions are compiled to C once and kept on disk (:mod:`baselines.trajopt.compiled_nlp`);
``functions = "interpreted"`` keeps CasADi's virtual machine.

Measurement (as ``trajopt-lqr``): ``q2`` and ``p2 = M[q2,:] B (qd2, qd5, qd7)`` from the sensed state
and the nominal model; the elbows' state is the command's own.  Warm start: the previous solution
shifted by one period (the first solve: a pumping-law rollout).  A solve that fails or runs past
``budget_s`` keeps the previous plan (shifted), and is counted; the episode goes on.
:meth:`MPC.episode_stats` gives the solves, their time and the fallbacks to the episode's metrics,
with the predicted swing at a few instants (the report draws it against the realised one).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import astuple, dataclass, fields, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from baselines.trajopt import compiled_nlp
from baselines.trajopt.command import ElbowCommand
from baselines.trajopt.compact import CompactSwing
from baselines.trajopt.lqr import planar_swing
from baselines.trajopt.ocp import NU, NX, measured_momentum
from workbench.paths import default_model_path
from workbench.plant.model import ARM, KINOVA_SPEED_LIMIT, Q1, Q2, Q3
from workbench.scenario import Scenario

TERMINALS = ("energy", "home")
SOLVERS = ("ipopt", "ipopt-lbfgs")
FUNCTIONS = ("compiled", "interpreted")
#: the one-off solves that choose the final swing's sign get this many times the iterations and budget
FINAL_FACTOR = 4
#: the largest constraint violation of an unconverged iterate that is still used as a plan
FEASIBLE = 1e-6
#: the instants (fractions of the episode) whose predicted swing :meth:`MPC.episode_stats` keeps
PREDICTION_FRACTIONS = (0.0, 0.3, 0.6, 0.9)


@dataclass(frozen=True)
class MPCSettings:
    """The receding-horizon problem and its solver (every field a ``--ref-opt`` of ``mpc``)."""

    horizon_s: float = 2.0  # length of the predicted motion [s] (docs/mpc.md: 2.5 s measured)
    interval_s: float = 0.1  # shooting interval [s]: the input is held over it
    period_s: float = 0.2  # re-solve every period [s] (a multiple of interval_s)
    substeps: int = 1  # RK4 steps per interval for the swing
    terminal: str = "energy"  # energy | home (module docstring)
    solver: str = "ipopt"  # ipopt (exact Hessian) | ipopt-lbfgs (quasi-Newton)
    max_iter: int = 50  # solver iterations per solve
    tol: float = 1e-4  # solver tolerance
    budget_s: float = 1.0  # wall-clock budget per solve [s]: past it, the previous plan is kept
    rate_margin: float = 0.999  # fraction of the rate limit the plan may use (as trajopt's)
    speed_margin: float = 0.9  # fraction of Kinova's speed limits (hardware profile)
    smooth_weight: float = 1e-3  # w of (M1)
    swing_max_rad: float = 1.5  # |q2| planned at most this (the cables stay taut below pi/2)
    final_horizon_s: float = 12.0  # the final swing's problem from this long before the end [s] (docs/mpc.md) ...
    mismatch_horizon_s: float = 6.0  # ... or from this long, where the model predicts the swing poorly [s]
    prediction_tol: float = 0.04  # poorly: the prediction error above this fraction of the swing's motion
    functions: str = "compiled"  # compiled (C, cached on disk: compiled_nlp) | interpreted (CasADi's VM)
    model_tol: float = 0.05  # the swing out of its plane (q1 or q3) by more than this [rad]: hold

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("terminal", "solver", "functions"):
                allowed = {"terminal": TERMINALS, "solver": SOLVERS, "functions": FUNCTIONS}[f.name]
                if value not in allowed:
                    raise ValueError(f"{f.name} = {value!r}: allowed values are {', '.join(allowed)}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                raise ValueError(f"{f.name} = {value!r}: must be a positive finite number")
        if isinstance(self.substeps, float) or isinstance(self.max_iter, float):
            raise ValueError(f"substeps = {self.substeps!r}, max_iter = {self.max_iter!r}: must be whole numbers")
        if self.horizon_s < 2 * self.interval_s or abs(self.horizon_s / self.interval_s
                                                       - round(self.horizon_s / self.interval_s)) > 1e-9:
            raise ValueError(f"horizon_s = {self.horizon_s}: must be a multiple (>= 2) of interval_s = "
                             f"{self.interval_s}")
        ratio = self.period_s / self.interval_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1 or self.period_s >= self.horizon_s:
            raise ValueError(f"period_s = {self.period_s}: must be a multiple of interval_s = {self.interval_s} "
                             f"below horizon_s = {self.horizon_s}")
        for name in ("final_horizon_s", "mismatch_horizon_s"):
            value = getattr(self, name)
            ratio = value / self.interval_s
            if abs(ratio - round(ratio)) > 1e-9 or value < self.period_s:
                raise ValueError(f"{name} = {value}: must be a multiple of interval_s = {self.interval_s}, at least "
                                 f"period_s = {self.period_s}")
        if not self.rate_margin <= 1.0 or not self.speed_margin <= 1.0:
            raise ValueError(f"rate_margin = {self.rate_margin}, speed_margin = {self.speed_margin}: must be <= 1")

    @property
    def H(self) -> int:
        return int(round(self.horizon_s / self.interval_s))

    @property
    def shift(self) -> int:
        """Intervals per period."""
        return int(round(self.period_s / self.interval_s))


class RecedingHorizon:
    """The NLP (M1) for one set of shaping bounds, built once (:func:`problem`)."""

    def __init__(self, compact: CompactSwing, settings: MPCSettings, bounds: tuple[float, float, float, float],
                 hardware: bool) -> None:
        st = self.settings = settings
        self.compact = compact
        lo, hi, rate, a_max = self.bounds = bounds
        H, h = st.H, st.interval_s
        self.F = compact.interval_function(h, st.substeps, a_max)
        opts: dict[str, Any] = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                                "ipopt.max_iter": int(st.max_iter), "ipopt.tol": st.tol,
                                "ipopt.acceptable_tol": 10 * st.tol, "ipopt.acceptable_iter": 5,
                                "ipopt.max_wall_time": st.budget_s, "ipopt.mu_init": 1e-4,
                                "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                                "ipopt.warm_start_mult_bound_push": 1e-6}
        if st.solver == "ipopt-lbfgs":
            opts["ipopt.hessian_approximation"] = "limited-memory"
        # the one-off choice of the final swing's sign: from a guess planned for energy, so more iterations
        final_opts = {**opts, "ipopt.max_iter": FINAL_FACTOR * int(st.max_iter),
                      "ipopt.max_wall_time": FINAL_FACTOR * st.budget_s}
        # compiled: the graph in MX, whose C source keeps one copy of the interval map and its derivatives
        # (1.4 MB; the SX graph, flattened over the horizon, gives 15 MB); interpreted: SX, the faster of
        # the two in CasADi's virtual machine
        compiled = st.functions == "compiled"
        solvers, self.functions = compiled_nlp.ipopt("mpc", self._nlp(ca.MX if compiled else ca.SX, hardware),
                                                     [opts, final_opts], compiled)
        if compiled and self.functions != "compiled":  # no compiler: the faster interpreted graph
            solvers, _ = compiled_nlp.ipopt("mpc", self._nlp(ca.SX, hardware), [opts, final_opts], False)
        self.solver, self.final_solver = solvers
        # The bounds are the shaping's own, [lo, hi] (no margin between nodes as trajopt keeps: the command
        # integrator bounds every 1 kHz sample), and node 0 has none: it is the measured state, which the
        # command may have driven to the bound or the full rate after a fallback, and which is then feasible.
        v = st.rate_margin * rate
        q2_max = st.swing_max_rad
        lbX = np.tile([-q2_max, -np.inf, lo, lo, -v, -v], (H + 1, 1))
        ubX = np.tile([q2_max, np.inf, hi, hi, v, v], (H + 1, 1))
        lbX[0], ubX[0] = -np.inf, np.inf
        self.lbx = np.concatenate([lbX.ravel(), -np.ones(NU * H)])
        self.ubx = np.concatenate([ubX.ravel(), np.ones(NU * H)])
        brake_lo, brake_hi = np.full(2 * (H + 1), lo), np.full(2 * (H + 1), hi)
        brake_lo[:2], brake_hi[:2] = -np.inf, np.inf
        lbg = [np.zeros(NX * (H + 1)), brake_lo]
        ubg = [np.zeros(NX * (H + 1)), brake_hi]
        if hardware:
            speed = np.tile(st.speed_margin * KINOVA_SPEED_LIMIT, H + 1)
            speed[:len(KINOVA_SPEED_LIMIT)] = np.inf  # node 0 is the measured state (as its bounds)
            lbg.append(-speed)
            ubg.append(speed)
        if st.terminal == "home":
            lbg.append(np.zeros(4))
            ubg.append(np.zeros(4))
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        # the blocks of g, node by node: (nodes, values per node); one "node" for those not shifted
        self.g_blocks = [(1, NX), (H, NX), (H + 1, 2)] + ([(H + 1, len(KINOVA_SPEED_LIMIT))] if hardware else []) \
            + ([(1, 4)] if st.terminal == "home" else [])
        assert sum(r * c for r, c in self.g_blocks) == len(self.lbg)
        self.n_X = NX * (H + 1)

    def _nlp(self, S: Any, hardware: bool) -> dict[str, Any]:
        """The NLP (M1) in CasADi's symbol type ``S`` (``ca.SX`` or ``ca.MX``)."""
        st, compact = self.settings, self.compact
        H, a_max = st.H, self.bounds[3]
        X = S.sym("X", NX, H + 1)
        U = S.sym("U", NU, H)
        x0, wT, wE = S.sym("x0", NX), S.sym("wT", H + 1), S.sym("wE")
        X1 = self.F.map(H, "serial")(X[:, :H], U)
        brake = X[2:4, :] + X[4:6, :] * ca.fabs(X[4:6, :]) / (2 * a_max)
        m22 = compact.m22_home
        g = [X[:, 0] - x0, ca.vec(X1 - X[:, 1:]), ca.vec(brake)]
        if hardware:
            speeds = ca.horzcat(*[compact.joint_speeds(X[:, k])[ARM] for k in range(H + 1)])
            g.append(ca.vec(speeds))
        if st.terminal == "home":  # the elbows home and at rest at the horizon's end (wE switches it on)
            g.append(wE * X[2:6, H])
            E = compact.swing_energy(X[0, H], m22 * X[1, H])
        else:
            E = compact.oscillation_energy(ca.vertcat(X[0, H], X[2, H], X[3, H]), m22 * X[1, H])
        f = -wE * E - ca.dot(wT, X[0, :].T) + st.smooth_weight * ca.sumsqr(U) / H
        return {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "f": f, "g": ca.vertcat(*g), "p": ca.vertcat(x0, wT, wE)}

    def solve(self, w0: np.ndarray, x0: np.ndarray, end_node: int | None, sign: float,
              lam: tuple[Any, Any] | None, solver: Any = None) -> tuple[np.ndarray, float, bool, dict[str, Any],
                                                                        tuple[Any, Any]]:
        """One solve of (M1) from the guess ``w0``: ``(w, objective, success, stats, multipliers)``.

        ``end_node``: the node of the episode's end inside the horizon (then ``s = sign``, ``w_E = 0``),
        or ``None`` (``w_E = 1``).
        """
        H = self.settings.H
        wT = np.zeros(H + 1)
        if end_node is not None:
            wT[end_node] = sign
        p = np.concatenate([x0, wT, [0.0 if end_node is not None else 1.0]])
        kw: dict[str, Any] = {"x0": w0, "p": p, "lbx": self.lbx, "ubx": self.ubx, "lbg": self.lbg, "ubg": self.ubg}
        if lam is not None:
            kw["lam_x0"], kw["lam_g0"] = lam
        solver = solver or self.solver
        res = solver(**kw)
        stats = dict(solver.stats())
        w, g = np.array(res["x"]).ravel(), np.array(res["g"]).ravel()
        violation = max(float(np.max(self.lbg - g, initial=0.0)), float(np.max(g - self.ubg, initial=0.0)),
                        float(np.max(self.lbx - w, initial=0.0)), float(np.max(w - self.ubx, initial=0.0)))
        stats["violation"] = violation
        converged = bool(stats.get("success")) or stats.get("return_status") == "Solved_To_Acceptable_Level"
        stats["converged"] = converged
        # an iterate that ran out of iterations is still a plan where it is feasible (it is the best found)
        ok = bool(np.all(np.isfinite(w))) and math.isfinite(float(res["f"])) and (converged or violation <= FEASIBLE)
        return w, -float(res["f"]), ok, stats, (res["lam_x"], res["lam_g"])

    def shift_w(self, w: np.ndarray, s: int) -> np.ndarray:
        """A solution vector (or its bound multipliers) ``s`` nodes on: each node's values moved ``s`` back, the last
        node's repeated."""
        X, U = self.split(w)
        return self.join(_shifted(X, s), _shifted(U, s))

    def shift_g(self, lam_g: np.ndarray, s: int) -> np.ndarray:
        """The constraint multipliers ``s`` nodes on, block by block (the initial-state block kept)."""
        out, i = [], 0
        for rows, width in self.g_blocks:
            block = lam_g[i:i + rows * width]
            out.append(block if rows == 1 else _shifted(block.reshape(rows, width), s).ravel())
            i += rows * width
        return np.concatenate(out)

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(X (H+1, 6), U (H, 2))`` of a solution vector."""
        H = self.settings.H
        return w[:self.n_X].reshape(H + 1, NX), w[self.n_X:].reshape(H, NU)

    def join(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return np.concatenate([X.ravel(), U.ravel()])

    def rollout_guess(self, x0: np.ndarray) -> np.ndarray:
        """The first solve's guess: a pumping-law rollout from ``x0`` over the horizon, in ``F``'s own steps,
        the elbows driven towards ``+-0.8 * bound`` with the sign of ``law * p2``; of the two laws
        (``law = +-1``), the one whose rollout ends with the more swing energy (:meth:`terminal_energy`)."""
        H = self.settings.H
        lo, hi, rate, a_max = self.bounds
        amp = 0.8 * min(abs(lo), abs(hi))
        best: tuple[float, np.ndarray] | None = None
        for law in (1.0, -1.0):
            X = np.zeros((H + 1, NX))
            U = np.zeros((H, NU))
            X[0] = x0
            for k in range(H):
                target = amp * law * (1.0 if X[k, 1] >= 0.0 else -1.0)
                acc = 36.0 * (target - X[k, 2:4]) - 12.0 * X[k, 4:6]
                U[k] = np.clip(acc / a_max, -1.0, 1.0)
                X[k + 1] = np.array(self.F(X[k], U[k])).ravel()
            energy = self.terminal_energy(X[-1])
            if best is None or energy > best[0]:
                best = (energy, self.join(X, U))
        assert best is not None
        return best[1]

    def terminal_energy(self, x: np.ndarray) -> float:
        """The oscillation energy (C2) of state ``x`` [J]."""
        cs = self.compact
        return float(cs.oscillation_energy(ca.DM([x[0], x[2], x[3]]), cs.m22_home * x[1]))


def _fitted(A: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` rows of ``A``, its last row repeated where it has fewer."""
    return A[:n] if len(A) >= n else np.concatenate([A, np.repeat(A[-1:], n - len(A), axis=0)])


def _shifted(A: np.ndarray, s: int) -> np.ndarray:
    """The rows of ``A`` moved ``s`` up, its last row repeated below."""
    return np.concatenate([A[s:], np.repeat(A[-1:], s, axis=0)]) if s > 0 else A


_PROBLEMS: dict[tuple[Any, ...], RecedingHorizon] = {}
_COMPACT: dict[str, CompactSwing] = {}


def compact_swing(model_path: str | os.PathLike | None = None) -> CompactSwing:
    """The closed-form reduced model of the MJCF at ``model_path`` (default: the shipped plant), once per process."""
    path = str(Path(model_path or default_model_path()).resolve())
    if path not in _COMPACT:
        _COMPACT[path] = CompactSwing(planar_swing(path))
    return _COMPACT[path]


def problem(settings: MPCSettings, bounds: tuple[float, float, float, float], hardware: bool,
            horizon_s: float | None = None) -> RecedingHorizon:
    """The :class:`RecedingHorizon` of these settings and shaping bounds, built once per process; ``horizon_s``: one
    of the final swing's, over that horizon instead of ``settings.horizon_s``."""
    if horizon_s is not None:
        settings = replace(settings, horizon_s=horizon_s)
    key = (astuple(settings), bounds, hardware)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = RecedingHorizon(compact_swing(), settings, bounds, hardware)
    return _PROBLEMS[key]


class MPC:
    """Nonlinear MPC of the swing (module docstring); options: the fields of :class:`MPCSettings`."""

    name = "mpc"
    label = "nonlinear MPC: IPOPT every 0.2 s, the swing's energy over 2 s, then |q2(T)| over the last 12 s"

    def __init__(self, horizon_s: float = MPCSettings.horizon_s, interval_s: float = MPCSettings.interval_s,
                 period_s: float = MPCSettings.period_s, substeps: int = MPCSettings.substeps,
                 terminal: str = MPCSettings.terminal, solver: str = MPCSettings.solver,
                 max_iter: int = MPCSettings.max_iter, tol: float = MPCSettings.tol,
                 budget_s: float = MPCSettings.budget_s, rate_margin: float = MPCSettings.rate_margin,
                 speed_margin: float = MPCSettings.speed_margin,
                 smooth_weight: float = MPCSettings.smooth_weight, swing_max_rad: float = MPCSettings.swing_max_rad,
                 final_horizon_s: float = MPCSettings.final_horizon_s,
                 mismatch_horizon_s: float = MPCSettings.mismatch_horizon_s,
                 prediction_tol: float = MPCSettings.prediction_tol,
                 functions: str = MPCSettings.functions, model_tol: float = MPCSettings.model_tol) -> None:
        self.settings = MPCSettings(
            horizon_s=horizon_s, interval_s=interval_s, period_s=period_s, substeps=substeps, terminal=terminal,
            solver=solver, max_iter=max_iter, tol=tol, budget_s=budget_s, rate_margin=rate_margin,
            speed_margin=speed_margin, smooth_weight=smooth_weight, swing_max_rad=swing_max_rad,
            final_horizon_s=final_horizon_s,
            mismatch_horizon_s=mismatch_horizon_s, prediction_tol=prediction_tol, functions=functions,
            model_tol=model_tol)
        self._problem: RecedingHorizon | None = None
        self._finals: tuple[RecedingHorizon, RecedingHorizon] | None = None  # the final swing's (final, mismatch)
        self._cmd = ElbowCommand()
        self._reset_episode(15.0)

    def _reset_episode(self, duration_s: float) -> None:
        self._T = float(duration_s)
        self._node = -1  # the interval whose input is held
        self._plan_start = 0  # the node at which the current plan starts
        self._U: np.ndarray | None = None  # its inputs (H, 2) [rad/s^2]
        self._w: np.ndarray | None = None  # its solution vector (the next guess)
        self._w_prob: RecedingHorizon | None = None  # the problem it solves
        self._lam: tuple[Any, Any] | None = None
        self._sign: float | None = None  # the final swing's sign, once chosen
        self._solve_s: list[float] = []
        self._failures = 0  # solves without a usable plan (the previous plan kept)
        self._unconverged = 0  # solves stopped at max_iter with a feasible plan (used)
        self._over_budget = 0  # solves past budget_s (the previous plan kept)
        self._iterations: list[int] = []
        self._predictions: list[dict[str, Any]] = []
        self._pred_err = 0.0  # summed |q2 measured - q2 predicted| at the solves [rad]
        self._pred_move = 0.0  # summed |q2 measured - q2 at the plan's start| [rad]
        self._off_model_steps = 0  # samples held because the plant was off the model's manifold

    def reset(self, scenario: Scenario) -> None:
        """Build (once per process) the problem for the episode's shaping bounds and start a new episode."""
        if scenario.mode != "passive":
            raise ValueError(f"mode = {scenario.mode!r}: mpc models the passive swing axis only (tau[q2] = 0); "
                             "use mode passive")
        swing = planar_swing()
        self._cmd.reset(scenario, float(swing.model.opt.timestep), 10.0)
        bounds = self._cmd.limits
        self._problem = problem(self.settings, bounds, scenario.limits == "hardware")
        hw = scenario.limits == "hardware"
        self._finals = (problem(self.settings, bounds, hw, self.settings.final_horizon_s),
                        problem(self.settings, bounds, hw, self.settings.mismatch_horizon_s))
        self._reset_episode(scenario.duration_s)

    # ------------------------------------------------------------------ measurement
    def measure(self, q: np.ndarray, qdot: np.ndarray, r5: float, r7: float, v5: float, v7: float) -> np.ndarray:
        """The problem's state from the sensed swing (nominal model) and the command's elbows."""
        assert self._problem is not None
        cs = self._problem.compact
        return np.array([float(q[Q2]), measured_momentum(cs.row, q, qdot) / cs.m22_home, r5, r7, v5, v7])

    def off_model(self, q: np.ndarray, qdot: np.ndarray) -> bool:
        """Whether the swing has left the plane the problem models: a suspension hinge other than q2's
        (q1 about z, q3 about x) off zero by more than ``model_tol``.  In the sweep's families other than
        the push they stay within 0.004 rad; a 50 N s push on the platform turns them by 0.2-1.0 rad
        within half a second (docs/mpc.md).  ``qdot`` is not used: a bound on their speed also held the
        elbows under torque noise (5 N m turns them at 0.5 rad/s), and did worse in the sweep."""
        tol = self.settings.model_tol
        return bool(abs(q[Q1]) > tol or abs(q[Q3]) > tol)

    # ------------------------------------------------------------------ one solve
    def _solve(self, k: int, x0: np.ndarray) -> None:
        """Re-plan at node ``k`` from ``x0``; a failed or late solve keeps the previous plan.

        Once the episode's end lies within ``final_horizon_s`` the final swing's problem takes over; at
        that switch both signs are solved from two guesses (the plan so far and a pumping rollout), and
        the best is kept."""
        assert self._problem is not None and self._finals is not None
        st = self.settings
        t = k * st.interval_s
        remaining = int(round((self._T - t) / st.interval_s))
        self._record_prediction(k, x0)
        final_prob = self._finals[0] if self.model_predicts() else self._finals[1]
        final = remaining <= final_prob.settings.H
        prob = final_prob if final else self._problem
        end_node = remaining if final else None
        switching = final and self._sign is None
        lam = None
        guesses = []
        if self._w is None or self._w_prob is None:
            guesses.append(prob.rollout_guess(x0))
        else:  # the previous solution (and, on the same problem, its multipliers) shifted to this node
            s = k - self._plan_start
            X, U = self._w_prob.split(self._w)
            X, U = _shifted(X, min(s, len(U))), _shifted(U, min(s, len(U)))
            guesses.append(prob.join(_fitted(X, prob.settings.H + 1), _fitted(U, prob.settings.H)))
            if self._lam is not None and self._w_prob is prob and s < prob.settings.H:
                lam = (prob.shift_w(np.array(self._lam[0]).ravel(), s),
                       prob.shift_g(np.array(self._lam[1]).ravel(), s))
        if switching and self._w is not None:
            guesses.append(prob.rollout_guess(x0))
        signs = [1.0, -1.0] if switching else [self._sign or 0.0]
        solver = prob.final_solver if switching else None
        best: tuple[float, np.ndarray, tuple[Any, Any], float] | None = None
        for i, w0 in enumerate(guesses):
            for sign in signs:
                found = self._attempt(prob, w0, x0, end_node, sign, lam if i == 0 else None, solver, switching)
                if found is not None and (best is None or found[0] > best[0]):
                    best = (*found, sign)
        if best is None:  # every solve failed: the previous plan plays on (the first: the rollout guess)
            if self._U is None:
                self._w, self._w_prob, self._lam = guesses[0], prob, None
                self._U = prob.split(guesses[0])[1] * prob.bounds[3]
                self._plan_start = k
            return
        _, w, lam, sign = best
        if switching:
            self._sign = sign
        self._w, self._w_prob, self._lam, self._plan_start = w, prob, lam, k
        X, U = prob.split(w)
        self._U = U * prob.bounds[3]
        if len(self._predictions) < len(PREDICTION_FRACTIONS) and \
                t >= PREDICTION_FRACTIONS[len(self._predictions)] * self._T - 1e-9:
            self._predictions.append({"t_s": t, "interval_s": st.interval_s, "q2_rad": X[:, 0].tolist()})

    def _record_prediction(self, k: int, x0: np.ndarray) -> None:
        """The current plan's prediction of ``q2`` at node ``k`` against the measured one, and the swing's motion
        since the plan's start."""
        if self._w is None or self._w_prob is None or self._U is None:
            return
        X = self._w_prob.split(self._w)[0]
        j = k - self._plan_start
        if 0 < j < len(X):
            self._pred_err += abs(float(x0[0]) - float(X[j, 0]))
            self._pred_move += abs(float(x0[0]) - float(X[0, 0]))

    def model_predicts(self) -> bool:
        """Whether the model has predicted the swing well so far: the summed prediction errors of ``q2`` at the
        solves at most ``prediction_tol`` of the swing's summed motion (none yet: it has).  Nominally the ratio
        is 0.002-0.004; with a cable 0.75 times as long 0.05-0.07 (docs/mpc.md)."""
        return self._pred_err <= self.settings.prediction_tol * self._pred_move

    def _attempt(self, prob: RecedingHorizon, w0: np.ndarray, x0: np.ndarray, end_node: int | None, sign: float,
                 lam: tuple[Any, Any] | None, solver: Any, switching: bool) -> tuple[float, np.ndarray,
                                                                                  tuple[Any, Any]] | None:
        """One solve, counted in the episode's record: ``(value, w, multipliers)``, or ``None`` where it failed
        or ran late."""
        st = self.settings
        t0 = time.perf_counter()
        w, value, ok, stats, lam_new = prob.solve(w0, x0, end_node, sign, lam, solver)
        wall = time.perf_counter() - t0
        self._solve_s.append(wall)
        self._iterations.append(int(stats.get("iter_count", -1)))
        late = wall > st.budget_s * (FINAL_FACTOR if switching else 1) \
            or stats.get("return_status") == "Maximum_WallTime_Exceeded"
        if late:
            self._over_budget += 1
        elif not ok:
            self._failures += 1
        elif not stats["converged"]:
            self._unconverged += 1
        return (value, w, lam_new) if ok and not late else None

    def __call__(self, t: float, q: np.ndarray, qdot: np.ndarray) -> dict[str, tuple[float, float]]:
        if self._problem is None:
            raise RuntimeError("MPC.reset(scenario) must be called before the first sample")
        st = self.settings
        pred = self._cmd.predict(q)
        k = int(math.floor(t / st.interval_s + 1e-9))
        if self.off_model(q, qdot):  # hold; the plan no longer describes the plant: the next interval re-plans
            self._off_model_steps += 1
            self._U = None
            return self._cmd.step(pred, None, None)
        if k != self._node:  # solves start at interval boundaries only (sensor noise cannot start one a sample)
            self._node = k
            if k * st.interval_s < self._T - 1e-9 and (self._U is None or (k - self._plan_start) % st.shift == 0
                                                       or k - self._plan_start >= len(self._U)):
                self._solve(k, self.measure(q, qdot, *pred))
        j = k - self._plan_start
        if self._U is None or not 0 <= j < len(self._U) or k * st.interval_s >= self._T - 1e-9:
            return self._cmd.step(pred, None, None)  # no plan for this instant: brake to rest
        return self._cmd.step(pred, float(self._U[j, 0]), float(self._U[j, 1]))

    def episode_stats(self) -> dict[str, Any]:
        """The solver's record of the last episode: solves, their wall time, iterations, failures, late
        solves, and the predicted swing ``q2`` at the instants of :data:`PREDICTION_FRACTIONS`."""
        s = np.array(self._solve_s)
        return {"solves": len(s), "solve_ms_mean": float(s.mean() * 1e3) if s.size else float("nan"),
                "solve_ms_max": float(s.max() * 1e3) if s.size else float("nan"),
                "solve_s_total": float(s.sum()), "iterations_mean": float(np.mean(self._iterations))
                if self._iterations else float("nan"),
                "failures": self._failures, "unconverged": self._unconverged, "over_budget": self._over_budget,
                "functions": self._problem.functions if self._problem is not None else "",
                "off_model_s": self._off_model_steps * self._cmd.dt,
                "prediction_ratio": self._pred_err / self._pred_move if self._pred_move else 0.0,
                "predictions": list(self._predictions)}


__all__ = ["MPC", "MPCSettings", "RecedingHorizon", "SOLVERS", "TERMINALS", "compact_swing", "problem"]
