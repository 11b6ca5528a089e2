r"""CasADi trajectory optimisation of the elbow references ``q5_ref(t), q7_ref(t)``.

Reduced model (exact under perfect task tracking)
--------------------------------------------------
At the home pose the axes of ``q2`` (+y) and ``q5, q7, q10`` (-y) are parallel, so with
``q1 = q3 = q4 = q6 = 0`` and ``q8 = q9 = pi/2`` held, planar motions of ``q5, q7`` keep task 1
(end-effector y, orientation, platform yaw) exactly when the wrist counter-rotates,

    q10 = c2 q2 + c5 q5 + c7 q7,    c_j = -(a_j . a10)   (a_j the joints' world axes; here 1, -1, -1),

i.e. ``q = q_home + B r`` with ``r = (q2, q5, q7)`` and constant ``B`` (10 x 3), so
``qdot = B rdot`` and ``qddot = B rddot`` (no curvature term).  The controller holds those
joints; ``q5, q7`` follow the references; ``q2`` is passive (``tau[q2] = 0``, the default
``passive`` mode).  The ``q2`` row of ``M qdd + c + g = tau`` (paper eq. 2) with ``tau[q2] = 0``
is written in momentum form, the ``q2`` generalised momentum being a state:

    p2 = M[q2, :](q) qdot,        dp2/dt = dL/dq2 = dT/dq2 - dV/dq2 = -g2(q).

``dT/dq2 = 0`` here: q2's only ancestor joint, q1, does not move, and turning q2 with the other
coordinates and velocities fixed carries the whole subtree, velocities included, rigidly about
q2's axis.  ``qdot2 = (p2 - M[q2,:] B[:, 1:] (qd5, qd7)) / (M[q2,:] B[:, 0])`` is then algebraic
in the elbow velocities (they may jump without an impulse in the model).  Torques on every
joint follow from the RNEA, ``tau = ID(q, qdot, qddot)`` with ``qdd2`` from ``tau[q2] = 0``
(``ID`` is affine in ``qddot``), and the platform wrench from ``u_p = J_u^{-T} tau[0:3]``.
``tests/baselines/trajopt/test_ocp.py`` checks the reduction against MuJoCo: task-1 error zero and equal to
``consistent_configuration``; ``tau[q2] = 0`` and the torques from ``mj_inverse``; ``p2`` and
``dp2/dt`` against finite differences of MuJoCo's ``M qdot``; ``u_p`` with MuJoCo's ``J_u``.

Optimal-control problem (direct multiple shooting, IPOPT)
---------------------------------------------------------
State ``x = (q2, p2 / m22, q5, q7, qd5, qd7)`` (``m22 = M[q2,:] B[:,0]`` at home, a scale);
control ``u = (qdd5, qdd7) / a_max``, piecewise constant on ``N = T / h`` intervals (the elbow
references are piecewise quadratic, C1).  Each interval is one ``casadi.Function`` (RK4 with
``substeps`` steps for the swing; exact for the elbows) ``map``-ped over the horizon.

    maximise   s q2(T) - w sum_k |u_k|^2 h / T              (s = +1 and -1; the better is kept)
    subject to x(0) = (q2_0, 0, 0, 0, 0, 0), continuity between intervals,
               ref_min + d <= q5, q7 <= ref_max - d          (d = a_max h^2 / 8: inside intervals too)
               |qd5|, |qd7| <= rate_margin * rate_limit,  |qdd5|, |qdd7| <= a_max,
               |tau_j| <= torque_margin * tau_max_j, j = q4..q10, at both ends of every interval,
               |u_p| <= platform_margin * (F_max, F_max, tau_z_max),
               hardware profile: |qdot_j| <= speed_margin * qdot_max_j, j = q4..q10 (q10 included).

The initial guess is reproducible: a saturated pumping law run on the reduced model (elbows
driven towards ``+-A`` with the sign of the gravity-torque power ``-dg2/dq5 qdot2``), with the
start delay that gives the wanted final sign.

Cache and replay
----------------
Solutions live in ``models/trajopt/*.npz`` keyed by a hash of the MJCF bytes, the scenario,
the Kinova limits and the OCP settings; :class:`TrajOpt` replays one as a time-indexed
reference with velocity and acceleration feedforward.  ``workbench optimize`` computes them.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import time
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import mujoco
import numpy as np

from baselines._archive import zip_defect
from baselines.trajopt.casadi_model import CasadiModel
from workbench.errors import ReferenceProtocolError
from workbench.paths import TRAJOPT_DIR
from workbench.plant.model import (
    ARM,
    KINOVA_SPEED_LIMIT,
    KINOVA_TORQUE_LIMIT,
    NV,
    Q2,
    Q5,
    Q7,
    Q10,
    default_model_path,
)
from workbench.scenario import Scenario

CACHE_ENV = "WORKBENCH_TRAJOPT_DIR"
FORMAT_VERSION = 1
NX, NU = 6, 2
#: the arrays of a saved :class:`Solution`
SOLUTION_KEYS = ("t", "X", "A", "meta")
#: scenario fields that change the optimal-control problem (``seed`` does not)
SCENARIO_KEYS = ("q2_0", "duration_s", "mode", "ref_min", "ref_max", "rate_limit", "limits",
                 "platform_force_N", "platform_torque_Nm")


class TrajOptCacheMissing(ReferenceProtocolError):
    """No cached solution for this plant, scenario and limits."""


class TrajOptCacheCorrupt(ReferenceProtocolError):
    """A cached solution file that cannot be used: truncated, malformed or of another format."""


@dataclass(frozen=True)
class OCPSettings:
    """Transcription and safety margins of the optimal-control problem (part of the cache key)."""

    interval_s: float = 0.05  # shooting interval h [s]
    substeps: int = 2  # RK4 steps per interval for the swing
    accel_limit: float = 10.0 # |qdd5|, |qdd7| <= a_max [rad/s^2]
    torque_margin: float = 0.9  # fraction of Kinova's torque limits the plan may use
    speed_margin: float = 0.9   # fraction of Kinova's speed limits (hardware profile)
    rate_margin: float = 0.999  # fraction of the scenario's reference rate limit
    platform_margin: float = 0.8  # fraction of the platform wrench limits
    smooth_weight: float = 1e-3  # w: weight of the normalised acceleration effort
    max_iter: int = 3000
    tol: float = 1e-8

    @classmethod
    def for_scenario(cls, scenario: Scenario, rate_margin: float | None = None) -> OCPSettings:
        """The settings of ``scenario``'s problem: the plan keeps the scenario's acceleration bound
        (the one the workbench's shaping applies; a lifted bound, ``inf``, plans with the default);
        ``rate_margin``: the fraction of the rate limit the plan may use (default: the field's)."""
        accel = float(scenario.accel_limit)
        kw: dict[str, float] = {"accel_limit": accel} if math.isfinite(accel) else {}
        if rate_margin is not None:
            check_rate_margin(rate_margin)
            kw["rate_margin"] = float(rate_margin)
        return cls(**kw)


def check_rate_margin(value: Any) -> None:
    """Refuse a rate margin outside (0, 1] (a ``ValueError`` naming it)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value <= 1.0:
        raise ValueError(f"rate_margin = {value!r}: allowed range is (0, 1] (the fraction of the rate limit "
                         "the plan may use)")


def default_cache_dir() -> Path:
    """``models/trajopt`` beside the MJCF (``WORKBENCH_TRAJOPT_DIR`` overrides it)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    return TRAJOPT_DIR


# ====================================================================== reduced model
class PlanarSwing:
    """The reduced planar model ``q = q_home + B r``, ``r = (q2, q5, q7)`` (module docstring)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.cm = CasadiModel(model)
        self.q_home = np.array(model.key("home").qpos, dtype=float)
        fr = self.cm.frames(ca.DM(self.q_home))
        axes = {k: np.array(fr.axis[int(np.nonzero(model.jnt_dofadr == k)[0][0])]).ravel()
                for k in (Q2, Q5, Q7, Q10)}
        a10 = axes[Q10]
        for k, a in axes.items():
            if np.linalg.norm(np.cross(a, a10)) > 1e-12:
                raise ValueError(f"joint q{k + 1}'s axis {a} is not parallel to q10's {a10} at home: "
                                 "the planar reduction does not apply")
        B = np.zeros((NV, 3))
        for col, k in enumerate((Q2, Q5, Q7)):
            B[k, col] = 1.0
            B[Q10, col] = -float(np.dot(axes[k], a10))
        self.B = B
        cm = self.cm
        r, rd, a = ca.SX.sym("r", 3), ca.SX.sym("rd", 3), ca.SX.sym("a", 2)
        Bd = ca.DM(B)
        q = ca.DM(self.q_home) + ca.mtimes(Bd, r)
        qd = ca.mtimes(Bd, rd)
        fr = cm.frames(q)
        # M B, column by column: the generalised momentum of qdot = B e_j (M is linear in qdot)
        MB = ca.horzcat(*[cm.generalized_momentum(q, Bd[:, j], fr) for j in range(3)])
        row = MB[Q2, :]  # M[q2,:] B
        # dp2/dt = dL/dq2 = dT/dq2 - dV/dq2 in full coordinates.  dT/dq2 = 0 on this manifold:
        # q2's only ancestor joint q1 does not move (B's q1 row is zero), and turning q2 with
        # the other coordinates and velocities fixed moves the whole subtree rigidly about q2's
        # axis, velocities included, which leaves T unchanged.  So dp2/dt = -dV/dq2 = -g2(q).
        ancestors = self._ancestor_dofs(Q2)
        if np.any(B[ancestors] != 0.0):
            raise ValueError("an ancestor joint of q2 moves in the reduction: dT/dq2 != 0 in general")
        qs = ca.SX.sym("q", NV)
        e2 = ca.DM.zeros(NV)
        e2[Q2] = 1.0
        dV_dq2 = ca.Function("dV_dq2", [qs], [ca.jtimes(cm.potential_energy(qs), qs, e2)])
        # tau = ID(q, qd, B (qdd2, a5, a7)) with qdd2 from tau[q2] = 0
        tau0 = cm.inverse_dynamics(q, qd, ca.mtimes(Bd[:, 1:], a), fr=fr)
        qdd2 = -tau0[Q2] / row[0]
        tau = tau0 + MB[:, 0] * qdd2
        Ju = cm.actuator_moment(q, fr)[0:3, 0:3]
        self.m22_home = float(ca.Function("m", [r], [row[0]])(ca.DM([self.q_home[Q2], 0, 0])))
        self.row = ca.Function("row", [r], [row])
        self.p2dot = ca.Function("p2dot", [r, rd], [-dV_dq2(q)])
        self.dyn = ca.Function("dyn", [r, rd, a], [tau, qdd2, ca.solve(Ju.T, tau[0:3])],
                               ["r", "rd", "a"], ["tau", "qdd2", "u_p"])
        self.V = ca.Function("V", [r], [cm.potential_energy(q, fr)])  # potential energy (mj_energyPos)
        self.full_q = ca.Function("full_q", [r], [q])
        self.full_qd = ca.Function("full_qd", [rd], [qd])

    def _ancestor_dofs(self, dof: int) -> list[int]:
        """Dofs of the joints before ``dof`` on its chain to the world (same body first, then parents)."""
        m = self.model
        j = int(np.nonzero(m.jnt_dofadr == dof)[0][0])
        b = int(m.jnt_bodyid[j])
        out = [int(m.jnt_dofadr[i]) for i in self.cm.body_joints[b] if i < j]
        b = self.cm.parent[b]
        while b > 0:
            out += [int(m.jnt_dofadr[i]) for i in self.cm.body_joints[b]]
            b = self.cm.parent[b]
        return out

    # ----------------------------------------------------------- pieces (SX-friendly)
    def qd2(self, r: Any, p2: Any, qd57: Any) -> Any:
        """``qdot2 = (p2 - M[q2,:] B[:,1:] (qd5, qd7)) / (M[q2,:] B[:,0])``."""
        row = self.row(r)
        return (p2 - row[1] * qd57[0] - row[2] * qd57[1]) / row[0]

    def interval_function(self, settings: OCPSettings, a_max: float) -> ca.Function:
        """One shooting interval: ``(x0, u) -> (x1, path)``; ``path`` = torques, wrench, speeds."""
        h = settings.interval_s
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        a = a_max * u
        x1 = interval_step(self, x, a, h, settings.substeps)
        path = ca.vertcat(self.path_terms(x, a), self.path_terms(x1, a))
        return ca.Function("interval", [x, u], [x1, path], ["x0", "u"], ["x1", "path"])

    def path_terms(self, x: Any, a57: Any) -> Any:
        """``[tau[q4..q10] (7), u_p (3), qdot[q4..q10] (7)]`` at state ``x`` with elbow accelerations ``a57``."""
        r = ca.vertcat(x[0], x[2], x[3])
        qd2 = self.qd2(r, self.m22_home * x[1], x[4:6])
        rd = ca.vertcat(qd2, x[4], x[5])
        tau, _, u_p = self.dyn(r, rd, a57)
        return ca.vertcat(tau[ARM], u_p, self.full_qd(rd)[ARM])

    def numeric(self) -> dict[str, ca.Function]:
        """Numeric functions of the OCP state ``x`` and elbow accelerations ``a``: full ``q, qdot, qddot``,
        ``tau`` and ``u_p`` (for checks and reports)."""
        x = ca.SX.sym("x", NX)
        a = ca.SX.sym("a", NU)
        r = ca.vertcat(x[0], x[2], x[3])
        qd2 = self.qd2(r, self.m22_home * x[1], x[4:6])
        rd = ca.vertcat(qd2, x[4], x[5])
        tau, qdd2, u_p = self.dyn(r, rd, a)
        rdd = ca.vertcat(qdd2, a[0], a[1])
        return {"state": ca.Function("state", [x, a], [self.full_q(r), self.full_qd(rd), self.full_qd(rdd)]),
                "tau": ca.Function("tau", [x, a], [tau]),
                "u_p": ca.Function("u_p", [x, a], [u_p])}


def interval_step(swing: Any, x: Any, a: Any, h: float, substeps: int) -> Any:
    """The state after one interval ``h`` from ``x`` under elbow accelerations ``a`` (held): RK4 with
    ``substeps`` steps for the swing, from ``swing.qd2(r, p2, qd57)`` and ``swing.p2dot(r, rd)`` (a
    :class:`PlanarSwing` or its closed form), and the exact elbow kinematics of a constant acceleration."""
    m22 = swing.m22_home

    def rhs(xx: Any) -> Any:
        r = ca.vertcat(xx[0], xx[2], xx[3])
        qd2 = swing.qd2(r, m22 * xx[1], xx[4:6])
        rd = ca.vertcat(qd2, xx[4], xx[5])
        return ca.vertcat(qd2, swing.p2dot(r, rd) / m22, xx[4], xx[5], a[0], a[1])

    xs, dt = x, h / substeps
    for _ in range(substeps):
        k1 = rhs(xs)
        k2 = rhs(xs + dt / 2 * k1)
        k3 = rhs(xs + dt / 2 * k2)
        k4 = rhs(xs + dt * k3)
        xs = xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.vertcat(xs[0], xs[1], x[2] + h * x[4] + 0.5 * h * h * a[0], x[3] + h * x[5] + 0.5 * h * h * a[1],
                      x[4] + h * a[0], x[5] + h * a[1])


def measured_momentum(row: ca.Function, q: np.ndarray, qdot: np.ndarray) -> float:
    """The swing's momentum ``p2 = M[q2,:] B (qd2, qd5, qd7)`` from a sensed state, ``row`` the reduced model's
    ``M[q2,:] B`` (:attr:`PlanarSwing.row` or its closed form)."""
    r = np.array(row(ca.DM([q[Q2], q[Q5], q[Q7]]))).ravel()
    return float(r[0] * qdot[Q2] + r[1] * qdot[Q5] + r[2] * qdot[Q7])


# ====================================================================== the problem
@dataclass
class Solution:
    """One solved (or failed) optimal-control problem."""

    t: np.ndarray  # (N+1,) node times
    X: np.ndarray  # (N+1, 6) states (q2, p2/m22, q5, q7, qd5, qd7)
    A: np.ndarray  # (N, 2) elbow accelerations qdd5, qdd7 [rad/s^2]
    meta: dict[str, Any] = field(default_factory=dict)
    #: (interval, t, X, A) as Python floats, made by the first :meth:`sample`
    _nodes: tuple[float, list[float], list[list[float]], list[list[float]]] | None = field(
        default=None, init=False, repr=False, compare=False)

    @property
    def predicted_peak(self) -> float:
        return float(self.meta["predicted_peak_rad"])

    def save(self, path: Path) -> None:
        """Write as compressed ``.npz`` (float64 arrays and a JSON metadata string), atomically."""
        from workbench.io import atomic_write_bytes

        buf = io.BytesIO()
        np.savez_compressed(buf, t=self.t, X=self.X, A=self.A, meta=json.dumps(self.meta, sort_keys=True))
        atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Solution:
        """Read and check a saved solution; a file that cannot be replayed raises :class:`TrajOptCacheCorrupt`.

        Checked here, before any episode: the archive is complete, holds ``t, X, A, meta`` of
        the format this code writes, with shapes ``(N+1,), (N+1, 6), (N, 2)``, finite values,
        times from 0 increasing in steps of ``meta["interval_s"]``.
        """
        path = Path(path)

        def bad(what: str) -> TrajOptCacheCorrupt:
            return TrajOptCacheCorrupt(f"trajopt solution {str(path)!r}: {' '.join(what.split())}")

        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise bad("does not exist") from None
        except OSError as exc:
            raise bad(f"unreadable ({exc})") from None
        defect = zip_defect(data)
        if defect is not None:
            raise bad(f"not a complete .npz archive ({defect})")
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                missing = [k for k in SOLUTION_KEYS if k not in z.files]
                if missing:
                    raise bad(f"missing {', '.join(missing)} (a solution holds {', '.join(SOLUTION_KEYS)})")
                arrays = {k: z[k] for k in SOLUTION_KEYS}
        except TrajOptCacheCorrupt:
            raise
        except ValueError as exc:
            if "allow_pickle" in str(exc):
                raise bad("holds Python objects (pickled arrays), not the float arrays of a solution") from None
            raise bad(f"not a complete .npz archive (truncated or corrupt: {exc})") from None
        except (OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
            raise bad(f"not a complete .npz archive (truncated or corrupt: {type(exc).__name__}: {exc})") from None
        try:
            meta = json.loads(str(arrays["meta"])) if arrays["meta"].ndim == 0 else None
        except ValueError:
            meta = None
        if not isinstance(meta, dict):
            raise bad("meta is not a JSON object")
        if meta.get("format") != FORMAT_VERSION:
            raise bad(f"format {meta.get('format')!r}, this code reads format {FORMAT_VERSION} "
                      "(re-run `workbench optimize --force`)")
        for key in ("interval_s", "predicted_peak_rad"):
            value = meta.get(key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise bad(f"meta[{key!r}] = {value!r}: expected a finite number")
        if not isinstance(meta.get("key"), str):
            raise bad(f"meta['key'] = {meta.get('key')!r}: expected the problem's key (text)")
        h = float(meta["interval_s"])
        if not h > 0.0:
            raise bad(f"meta['interval_s'] = {h!r}: must be > 0 s")
        t, X, A = arrays["t"], arrays["X"], arrays["A"]
        for name, arr in (("t", t), ("X", X), ("A", A)):
            if not np.issubdtype(arr.dtype, np.floating):
                raise bad(f"{name} has dtype {arr.dtype}, expected floating point")
        n = t.shape[0] - 1 if t.ndim == 1 else -1
        if n < 1:
            raise bad(f"t has shape {t.shape}, expected (N+1,) node times with N >= 1")
        for name, arr, shape in (("X", X, (n + 1, NX)), ("A", A, (n, NU))):
            if arr.shape != shape:
                raise bad(f"{name} has shape {arr.shape}, expected {shape} for the {n + 1} node times of t")
        for name, arr in (("t", t), ("X", X), ("A", A)):
            if not np.all(np.isfinite(arr)):
                raise bad(f"{name} holds non-finite values ({int(np.sum(~np.isfinite(arr)))} of {arr.size})")
        if t[0] != 0.0 or not np.all(np.diff(t) > 0.0):
            raise bad("t is not increasing from 0")
        if not np.allclose(np.diff(t), h, rtol=1e-9, atol=1e-12):
            raise bad(f"t is not spaced by meta['interval_s'] = {h:g} s")
        return cls(t=t.astype(float), X=X.astype(float), A=A.astype(float), meta=meta)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd)`` of ``(q5, q7)`` at time ``t``: the piecewise-quadratic reference."""
        nodes = self._nodes
        if nodes is None:  # the nodes as Python floats, once: this runs at 1 kHz
            nodes = self._nodes = (float(self.meta["interval_s"]), self.t.tolist(), self.X.tolist(), self.A.tolist())
        h, t_nodes, X, A = nodes
        n = len(A)
        if t >= t_nodes[-1]:
            return np.array(X[-1][2:4]), np.zeros(2), np.zeros(2)
        # the interval holding t; t = k h sampled at 1 kHz may come out a rounding below k h, which
        # must not select interval k - 1 (its acceleration would leak one step into interval k)
        k = min(max(int(math.floor(t / h + 1e-9)), 0), n - 1)
        tau = max(t - t_nodes[k], 0.0)
        a5, a7 = A[k]
        _, _, q5, q7, v5, v7 = X[k]
        # the same float64 operations, in the same order, as q0 + v0 tau + a tau^2 / 2 on arrays
        return (np.array([q5 + v5 * tau + 0.5 * a5 * tau * tau, q7 + v7 * tau + 0.5 * a7 * tau * tau]),
                np.array([v5 + a5 * tau, v7 + a7 * tau]), np.array([a5, a7]))


def problem_key(scenario: Scenario, settings: OCPSettings, model_path: Path | None = None) -> str:
    """SHA-256 (first 16 hex digits) of the MJCF bytes, the scenario, Kinova's limits and the settings."""
    path = Path(model_path or default_model_path())
    h = hashlib.sha256()
    h.update(path.read_bytes())
    sc = {k: getattr(scenario, k) for k in SCENARIO_KEYS}
    payload = {"format": FORMAT_VERSION, "scenario": sc, "settings": asdict(settings),
               "torque_limit": KINOVA_TORQUE_LIMIT.tolist(), "speed_limit": KINOVA_SPEED_LIMIT.tolist()}
    h.update(json.dumps(payload, sort_keys=True, default=repr).encode())
    return h.hexdigest()[:16]


def cache_path(scenario: Scenario, settings: OCPSettings | None = None, cache_dir: Path | None = None,
               model_path: Path | None = None) -> Path:
    """Where the solution for ``scenario`` lives: ``<dir>/q2_<q2_0>_<limits>_<T>s_<key>.npz``."""
    settings = settings or OCPSettings.for_scenario(scenario)
    key = problem_key(scenario, settings, model_path)
    name = f"q2_{scenario.q2_0:+.3f}_{scenario.limits}_{scenario.duration_s:g}s_{key}.npz"
    return Path(cache_dir or default_cache_dir()) / name


class SwingUpOCP:
    """The optimal-control problem of the module docstring for one scenario."""

    def __init__(self, scenario: Scenario, settings: OCPSettings | None = None,
                 model: mujoco.MjModel | None = None, model_path: Path | None = None) -> None:
        if scenario.mode != "passive":
            raise ValueError(f"mode = {scenario.mode!r}: trajopt models the passive swing axis only "
                             "(tau[q2] = 0); use mode passive")
        self.scenario = scenario
        self.settings = settings or OCPSettings.for_scenario(scenario)
        self.model_path = Path(model_path or default_model_path())
        self.model = model or mujoco.MjModel.from_xml_path(str(self.model_path))
        self.swing = PlanarSwing(self.model)
        st = self.settings
        self.N = int(round(scenario.duration_s / st.interval_s))
        if self.N < 1 or abs(self.N * st.interval_s - scenario.duration_s) > 1e-9:
            raise ValueError(f"duration_s = {scenario.duration_s} is not a multiple of the interval "
                             f"{st.interval_s} s")
        self.h = st.interval_s
        self.a_max = st.accel_limit
        self.F = self.swing.interval_function(st, self.a_max)
        self.n_path = int(self.F.size1_out(1))

    # ------------------------------------------------------------------ bounds
    def bounds(self) -> dict[str, np.ndarray]:
        """Variable bounds (``lbx, ubx``) and per-interval path bounds (``lbp, ubp``)."""
        sc, st = self.scenario, self.settings
        N = self.N
        d = self.a_max * self.h ** 2 / 8.0
        v = st.rate_margin * sc.rate_limit
        lbX = np.tile([-np.inf, -np.inf, sc.ref_min + d, sc.ref_min + d, -v, -v], (N + 1, 1))
        ubX = np.tile([np.inf, np.inf, sc.ref_max - d, sc.ref_max - d, v, v], (N + 1, 1))
        lbX[0] = ubX[0] = [sc.q2_0, 0.0, 0.0, 0.0, 0.0, 0.0]
        lbU, ubU = -np.ones((N, NU)), np.ones((N, NU))
        tau = st.torque_margin * KINOVA_TORQUE_LIMIT
        up = st.platform_margin * np.array([sc.platform_force_N, sc.platform_force_N, sc.platform_torque_Nm])
        speed = st.speed_margin * KINOVA_SPEED_LIMIT if sc.limits == "hardware" else np.full(7, np.inf)
        one = np.concatenate([tau, up, speed])
        ubp = np.concatenate([one, one])
        return {"lbX": lbX, "ubX": ubX, "lbU": lbU, "ubU": ubU, "lbp": -ubp, "ubp": ubp}

    # ------------------------------------------------------------------ guess
    def simulate(self, policy: Callable[[float, np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Roll the interval function out under ``u = policy(t, x)`` (clipped to [-1, 1])."""
        X = np.zeros((self.N + 1, NX))
        U = np.zeros((self.N, NU))
        X[0] = [self.scenario.q2_0, 0, 0, 0, 0, 0]
        for k in range(self.N):
            U[k] = np.clip(policy(k * self.h, X[k]), -1.0, 1.0)
            X[k + 1] = np.array(self.F(X[k], U[k])[0]).ravel()
        return X, U

    def pumping_policy(self, sign: float, delay_s: float, amplitude: float) -> Callable:
        """A saturated pumping law for the guess: elbows towards ``+-amplitude`` in phase with qdot2.

        The target of joint ``j`` is ``amplitude * sign * sgn(-dg2/dq_j * qdot2)`` (the gravity
        torque on the swing then does positive work), reached with a critically damped servo
        within the acceleration, rate and position limits; before ``delay_s`` (and while
        ``qdot2 = 0``) the elbows go to ``+amplitude`` as a start-up excitation.
        """
        sc = self.scenario
        v = self.settings.rate_margin * sc.rate_limit
        sw = self.swing
        r = ca.SX.sym("r", 3)
        g2 = -sw.p2dot(r, ca.DM.zeros(3))  # g2(q) = -dp2/dt at rest
        dg = ca.Function("dg", [r], [ca.jacobian(g2, r)])
        m22 = sw.m22_home
        a_max, h = self.a_max, self.h
        wn = 6.0

        def policy(t: float, x: np.ndarray) -> np.ndarray:
            rr = np.array([x[0], x[2], x[3]])
            qd2 = float(sw.qd2(ca.DM(rr), m22 * x[1], ca.DM(x[4:6])))
            grad = np.array(dg(rr)).ravel()[1:]
            if t < delay_s or abs(qd2) < 1e-6:
                target = np.full(2, amplitude)
            else:
                target = amplitude * sign * np.sign(-grad * qd2)
            target = np.clip(target, sc.ref_min + 0.05, sc.ref_max - 0.05)
            acc = wn * wn * (target - x[2:4]) - 2 * wn * x[4:6]
            acc = np.clip(acc, (-v - x[4:6]) / h, (v - x[4:6]) / h)
            return acc / a_max

        return policy

    def initial_guess(self, sign: float) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """The pumping-law rollout (law sign and start delay searched on a fixed grid) whose
        ``sign * q2(T)`` is largest: reproducible, no randomness."""
        return self.initial_guesses((sign,))[sign]

    def initial_guesses(self, signs: tuple[float, ...] = (1.0, -1.0)) -> dict[float, tuple[np.ndarray, np.ndarray,
                                                                                          dict[str, Any]]]:
        """:meth:`initial_guess` of every sign in ``signs`` from one pass over the rollouts (they do
        not depend on the sign; only which one is best does)."""
        best: dict[float, tuple[float, np.ndarray, np.ndarray, dict[str, Any]]] = {}
        amplitude = 0.8 * min(abs(self.scenario.ref_min), abs(self.scenario.ref_max))
        period = 2.48
        for law in (1.0, -1.0):
            for delay in np.arange(0.0, period, period / 8):
                X, U = self.simulate(self.pumping_policy(law, float(delay), amplitude))
                for sign in signs:
                    score = sign * X[-1, 0]
                    if sign not in best or score > best[sign][0]:
                        best[sign] = (score, X, U, {"law_sign": law, "delay_s": float(delay), "amplitude": amplitude,
                                                    "guess_q2_T": float(X[-1, 0]),
                                                    "guess_peak": float(np.max(np.abs(X[:, 0])))})
        return {sign: b[1:] for sign, b in best.items()}

    def warm_start(self, sol: Solution, source: str = "") -> tuple[tuple[np.ndarray, np.ndarray], dict[str, Any]]:
        """A cached solution of a nearby problem (:func:`nearest_cached`) as the guess ``(X, U)``.

        Its states and accelerations are used as they are (the solver clips them into this
        problem's bounds, the first state included); they must have this problem's nodes.
        """
        if sol.X.shape != (self.N + 1, NX) or sol.A.shape != (self.N, NU):
            raise ValueError(f"the warm start {source} has {len(sol.A)} intervals, this problem {self.N}")
        sc = sol.meta.get("scenario", {})
        info = {"warm_start": source, "from_q2_0": sc.get("q2_0"), "from_limits": sc.get("limits"),
                "from_sign": sol.meta.get("sign"), "from_q2_T": sol.meta.get("predicted_q2_T")}
        return (sol.X.copy(), sol.A / self.a_max), info

    # ------------------------------------------------------------------ solve
    def solve(self, sign: float, verbose: bool = False, guess: tuple[np.ndarray, np.ndarray] | None = None,
              guess_info: dict[str, Any] | None = None) -> Solution:
        """Maximise ``sign * q2(T)`` from ``guess = (X, U)`` (default: :meth:`initial_guess`).

        Returns the solution with the solver's status, iterations and wall time in ``meta``.
        """
        N, st = self.N, self.settings
        b = self.bounds()
        if guess is None:
            X0, U0, ginfo = self.initial_guess(sign)
        else:
            (X0, U0), ginfo = guess, dict(guess_info or {"given": True})
        nXv, nUv = NX * (N + 1), NU * N
        w = ca.MX.sym("w", nXv + nUv)
        X = ca.reshape(w[:nXv], NX, N + 1)
        U = ca.reshape(w[nXv:], NU, N)
        Fm = self.F.map(N, "serial")
        X1, P = Fm(X[:, :N], U)
        gap = ca.vec(X1 - X[:, 1:])
        path = ca.vec(P)
        effort = ca.sumsqr(U) * self.h / self.scenario.duration_s
        f = -sign * X[0, N] + st.smooth_weight * effort
        nlp = {"x": w, "f": f, "g": ca.vertcat(gap, path)}
        opts = {"ipopt.max_iter": st.max_iter, "ipopt.tol": st.tol, "ipopt.print_level": 5 if verbose else 0,
                "ipopt.print_frequency_iter": 25, "ipopt.mu_strategy": "adaptive",
                "ipopt.acceptable_tol": 1e-6, "ipopt.acceptable_iter": 15,
                "print_time": False, "ipopt.sb": "yes"}
        solver = ca.nlpsol("trajopt", "ipopt", nlp, opts)
        lbx = np.concatenate([b["lbX"].ravel(), b["lbU"].ravel()])
        ubx = np.concatenate([b["ubX"].ravel(), b["ubU"].ravel()])
        lbg = np.concatenate([np.zeros(NX * N), np.tile(b["lbp"], N)])
        ubg = np.concatenate([np.zeros(NX * N), np.tile(b["ubp"], N)])
        x0 = np.concatenate([np.clip(X0, b["lbX"], b["ubX"]).ravel(), np.clip(U0, -1, 1).ravel()])
        t0 = time.perf_counter()
        res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        wall = time.perf_counter() - t0
        stats = solver.stats()
        wv = np.array(res["x"]).ravel()
        Xs = wv[:nXv].reshape(N + 1, NX)
        As = wv[nXv:].reshape(N, NU) * self.a_max
        g = np.array(res["g"]).ravel()
        viol = max(float(np.max(np.maximum(lbg - g, 0.0))), float(np.max(np.maximum(g - ubg, 0.0))))
        meta = {
            "format": FORMAT_VERSION,
            "key": problem_key(self.scenario, st, self.model_path),
            "scenario": self.scenario.to_dict(),
            "settings": asdict(st),
            "interval_s": self.h,
            "accel_limit": self.a_max,
            "sign": sign,
            "status": str(stats.get("return_status")),
            "success": bool(stats.get("success")),
            "iterations": int(stats.get("iter_count", -1)),
            "solve_s": wall,
            "constraint_violation": viol,
            "predicted_q2_T": float(Xs[-1, 0]),
            "predicted_peak_rad": float(np.max(np.abs(Xs[:, 0]))),
            "guess": ginfo,
            "model": self.model_path.name,
        }
        return Solution(t=np.arange(N + 1) * self.h, X=Xs, A=As, meta=meta)

    def solve_best(self, verbose: bool = False, log: Callable[[str], None] | None = None,
                   warm: dict[float, tuple[Path, Solution]] | None = None, parallel: bool = True) -> Solution:
        """Solve for both signs of the final swing; keep the better successful one.

        ``warm``: per sign, a cached solution to start from (:func:`nearest_cached`) instead of
        the pumping-law guess (:meth:`initial_guesses`, computed once for the signs without one).
        ``parallel``: the two solves in two processes at once (forked; each solve is one thread),
        else one after the other.  Either way each solve is the same computation.
        """
        warm = dict(warm or {})
        guesses: dict[float, tuple[tuple[np.ndarray, np.ndarray], dict[str, Any]]] = {}
        for sign in (1.0, -1.0):
            if sign in warm:
                path, sol = warm[sign]
                try:
                    guesses[sign] = self.warm_start(sol, path.name)
                except ValueError:
                    del warm[sign]  # another horizon: the pumping-law guess
        cold = tuple(sign for sign in (1.0, -1.0) if sign not in guesses)
        for sign, (X0, U0, info) in (self.initial_guesses(cold) if cold else {}).items():
            guesses[sign] = ((X0, U0), info)
        for sign in (1.0, -1.0):
            info = guesses[sign][1]
            if log and "warm_start" in info:
                log(f"  sign {sign:+.0f}: from the cached solution {info['warm_start']} (q2_0 = "
                    f"{info['from_q2_0']:+.3f} rad, limits {info['from_limits']}, "
                    f"q2(T) = {info['from_q2_T']:+.3f} rad); maximising {'+' if sign > 0 else '-'}q2(T) ...")
            elif log:
                log(f"  sign {sign:+.0f}: pumping-law guess (law {info['law_sign']:+.0f}, "
                    f"delay {info['delay_s']:.2f} s) reaches q2(T) = {info['guess_q2_T']:+.3f} rad; "
                    f"maximising {'+' if sign > 0 else '-'}q2(T) ...")
        t0 = time.perf_counter()
        sols = self._solve_signs(guesses, verbose, parallel)
        wall = time.perf_counter() - t0
        for s in sols:
            if log:
                log(f"    sign {s.meta['sign']:+.0f}: {s.meta['status']}: {s.meta['iterations']} iterations, "
                    f"{s.meta['solve_s']:.1f} s, q2(T) = {s.meta['predicted_q2_T']:+.4f} rad, "
                    f"peak {s.predicted_peak:.4f} rad, violation {s.meta['constraint_violation']:.1e}")
        if log and parallel and len(sols) > 1:
            log(f"    both signs in {wall:.1f} s wall (in parallel; {sum(s.meta['solve_s'] for s in sols):.1f} s "
                "one after the other)")
        ok = [s for s in sols if s.meta["success"]] or sols
        best = max(ok, key=lambda s: s.meta["sign"] * s.meta["predicted_q2_T"])
        best.meta["alternatives"] = [{k: s.meta[k] for k in ("sign", "status", "iterations", "solve_s",
                                                             "predicted_q2_T")} for s in sols]
        return best

    def _solve_signs(self, guesses: dict[float, tuple[tuple[np.ndarray, np.ndarray], dict[str, Any]]],
                     verbose: bool, parallel: bool) -> list[Solution]:
        """:meth:`solve` for each sign of ``guesses`` (in that order), in forked processes when ``parallel``.

        A process that fails or dies without a result has its sign solved here instead.
        """
        import multiprocessing as mp

        from workbench.worker import can_fork

        signs = list(guesses)
        results: dict[float, Solution] = {}
        if parallel and len(signs) > 1 and can_fork():
            ctx = mp.get_context("fork")
            procs = []
            for sign in signs:
                recv, send = ctx.Pipe(duplex=False)
                p = ctx.Process(target=_solve_child, args=(self, sign, verbose, guesses[sign], send), daemon=True,
                                name=f"trajopt-sign{sign:+.0f}")
                p.start()
                send.close()
                procs.append((sign, p, recv))
            try:
                for sign, p, recv in procs:
                    try:
                        ok, value = recv.recv()
                    except EOFError:  # the process died without a result
                        ok, value = False, None
                    p.join()
                    if ok:
                        results[sign] = value
            finally:
                for _, p, recv in procs:
                    if p.is_alive():
                        p.terminate()
                        p.join()
                    recv.close()
        for sign in signs:
            if sign not in results:
                (X0, U0), info = guesses[sign]
                results[sign] = self.solve(sign, verbose=verbose, guess=(X0, U0), guess_info=info)
        return [results[sign] for sign in signs]

    # ------------------------------------------------------------------ checks
    def path_values(self, sol: Solution) -> np.ndarray:
        """The path terms (``N x n_path``) of a solution (torques, wrench, speeds at both ends)."""
        U = sol.A / self.a_max
        _, P = self.F.map(self.N, "serial")(sol.X[:-1].T, U.T)
        return np.array(P).T


def _solve_child(ocp: SwingUpOCP, sign: float, verbose: bool,
                 guess: tuple[tuple[np.ndarray, np.ndarray], dict[str, Any]], conn: Any) -> None:
    """In a forked process: one sign's :meth:`SwingUpOCP.solve`, sent back as ``(ok, solution)``."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C: the parent reports it
    try:
        (X0, U0), info = guess
        conn.send((True, ocp.solve(sign, verbose=verbose, guess=(X0, U0), guess_info=info)))
    except Exception as exc:  # the parent solves this sign itself
        conn.send((False, f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def nearest_cached(scenario: Scenario, settings: OCPSettings, sign: float, cache_dir: Path | None = None,
                   model_path: Path | None = None) -> tuple[Path, Solution] | None:
    """The cached solution to start ``scenario``'s ``sign`` solve from, or ``None``.

    Candidates: the readable solutions in the cache folder of this plant (same MJCF file name)
    that end with that sign (``sign * q2(T) > 0``) and have this problem's nodes (the same
    horizon and shooting interval).  Nearest first: the fewest differing scenario values and
    settings other than ``q2_0`` (the limit profile, bounds, rate, platform limits, margins), then
    the closest ``q2_0``, then the name (reproducible).  The problem itself, re-solved with
    ``--force``, is its own nearest (distance 0).
    """
    folder = Path(cache_dir or default_cache_dir())
    model_name = Path(model_path or default_model_path()).name
    want = {k: getattr(scenario, k) for k in SCENARIO_KEYS}
    best: tuple[tuple[int, float, str], Path, Solution] | None = None
    for path in sorted(folder.glob("*.npz")) if folder.is_dir() else []:
        try:
            sol = Solution.load(path)
        except TrajOptCacheCorrupt:
            continue
        meta = sol.meta
        sc, st = meta.get("scenario"), meta.get("settings")
        if not isinstance(sc, dict) or not isinstance(st, dict) or meta.get("model", model_name) != model_name:
            continue
        if not sign * float(meta.get("predicted_q2_T", sol.X[-1, 0])) > 0.0:
            continue
        if abs(float(meta["interval_s"]) - settings.interval_s) > 1e-12 \
                or abs(len(sol.A) * settings.interval_s - scenario.duration_s) > 1e-9:
            continue  # other nodes: not a guess for this problem
        differ = sum(1 for k, v in want.items() if k != "q2_0" and sc.get(k) != v)
        differ += sum(1 for k, v in asdict(settings).items() if st.get(k) != v)
        rank = (differ, abs(float(sc.get("q2_0", math.inf)) - scenario.q2_0), path.name)
        if best is None or rank < best[0]:
            best = (rank, path, sol)
    return None if best is None else (best[1], best[2])


__all__ = ["TrajOptCacheMissing", "TrajOptCacheCorrupt", "SwingUpOCP", "OCPSettings", "PlanarSwing", "Solution",
           "cache_path", "problem_key", "default_cache_dir", "nearest_cached", "interval_step", "measured_momentum",
           "Q5", "Q7"]
