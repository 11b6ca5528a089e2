"""The compiled implementation of the hierarchical controller (paper eqs. 5-10): its Python side.

:class:`FastHierarchicalController` computes what the clear
:class:`~workbench.control.clear.HierarchicalController` computes and returns the same
:class:`~workbench.control.types.ControlOutput`, in one numba kernel per step
(:func:`workbench.control.kernels.hierarchy.control`) from the position-stage quantities
MuJoCo already holds in ``d``.  It is composed with a clear controller, which holds the
settings and answers the analysis queries it does not re-implement (``decompose``,
``mu_product``, ``tau_u``, ``J_bar_at``); ``J_bar_dot`` is analytic here.  The clear
implementation stays the oracle (``tests/control/test_compiled.py``).

What makes it fast, and the derivations behind the kernels: ``docs/compiled_controller.md``;
the kernels: :mod:`workbench.control.kernels`; the buffer layout: :mod:`workbench.control.layout`.
Requires numba (compiled kernels, cached on disk).
"""

from __future__ import annotations

from operator import attrgetter
from typing import Any, Literal

import mujoco
import numpy as np

from workbench.control.clear import HierarchicalController
from workbench.control.kernels.hierarchy import control
from workbench.control.kernels.newton_euler import dynamics_matrices, dynamics_vectors
from workbench.control.layout import (
    N_W2,
    N_W6,
    N_WV,
    O_CTRL,
    O_E1,
    O_F,
    O_G,
    O_JF,
    O_LEN,
    O_TAU,
    O_TAUU,
    O_UP,
    O_V,
    P_ARM,
    P_C1,
    P_C2,
    P_COMP,
    P_GRAV,
    P_K1,
    P_K2,
    P_LEN,
    P_LIMIT,
    P_PASSIVE,
    P_PROJ,
    P_Q1REF,
    P_RREF,
    P_YREF,
    S_JB,
)
from workbench.control.types import ControlOutput, Decomposition, Gains, Mode, SingularJacobian, TaskReference
from workbench.numba_compat import entry_point, fingerprints
from workbench.plant.model import NV, Plant
from workbench.plant.tasks import M1, M2, Task1Reference


class FastControlOutput(ControlOutput):
    """A :class:`ControlOutput` whose parts are views of one buffer the kernel wrote.

    The parts are read as attributes like the clear version's (each read is a fresh view of
    the same memory), which spares building nine arrays per step; ``ctrl`` is
    :meth:`FastHierarchicalController.actuator_controls`'s result.
    """

    __slots__ = ("buf", "cond")  # one a step: set faster than instance-dict entries

    def __init__(self, buf: np.ndarray, cond: float) -> None:
        self.buf = buf
        self.cond = cond

    tau = property(lambda self: self.buf[O_TAU:O_TAU + NV], doc="joint torque (eq. 9)")
    g = property(lambda self: self.buf[O_G:O_G + NV], doc="gravity g(q) (eq. 2)")
    tau_u = property(lambda self: self.buf[O_TAUU:O_TAUU + NV], doc="cross-coupling compensation (eq. 9)")
    JbarT_F = property(lambda self: self.buf[O_JF:O_JF + NV], doc="J_bar^T F (eq. 9)")
    u_p = property(lambda self: self.buf[O_UP:O_UP + 3], doc="platform wrench (F_x, F_y, tau_z) (eq. 1)")
    e1 = property(lambda self: self.buf[O_E1:O_E1 + M1], doc="task-1 error")
    v = property(lambda self: self.buf[O_V:O_V + NV], doc="task velocities J_bar qdot (eq. 7)")
    F = property(lambda self: self.buf[O_F:O_F + NV], doc="task forces")
    ctrl = property(lambda self: self.buf[O_CTRL:O_CTRL + NV], doc="MuJoCo ctrl")

    def as_buffer(self) -> np.ndarray:
        """The kernel's buffer itself (no copy)."""
        return self.buf

    def __repr__(self) -> str:
        return f"FastControlOutput(tau={self.tau!r}, cond={self.cond!r})"


class _DataViews:
    """Cached numpy views of the ``MjData`` arrays the kernel reads (the buffers never move), and
    the kernel's entry points found for them (by the fingerprints of the other arrays that vary)."""

    __slots__ = ("d", "args", "entries")

    def __init__(self, d: mujoco.MjData) -> None:
        self.d = d
        self.args = (d.qpos, d.qvel, d.cdof, d.cinert, d.crb, d.subtree_com, d.site_xpos, d.site_xmat,
                     d.actuator_moment, d.moment_rowadr, d.moment_colind, d.moment_rownnz)
        self.entries: dict[tuple, Any] = {}


#: compute_ctrl's prepared call: (d, ref q, qd, qdd, ctrl) it was made for (compared by identity),
#: the function (the compiled entry point) and all its arguments; none made yet
_NO_CALL = (None, None, None, None, None, None, ())


def _setting(name: str, invalidates: bool = True) -> property:
    """A setting held by the clear controller; changing it makes the kernel's parameters be rebuilt."""

    def set(self: FastHierarchicalController, value: Any) -> None:
        setattr(self._clear, name, value)
        if invalidates:
            self._params_fresh = False

    return property(attrgetter(f"_clear.{name}"), set, doc=f"``{name}`` (see :class:`HierarchicalController`)")


class FastHierarchicalController:
    """The hierarchical controller of paper eq. 9 with a compiled per-step kernel.

    Same constructor, settings and results as :class:`HierarchicalController` (to ~1e-12
    relative per step; ``tests/control/test_compiled.py``); ``compute`` reads ``d``'s position-stage
    quantities (``cdof``, ``cinert``, ``crb``, site pose, actuator moments) and ``qpos``/``qvel``.

    ``ControlOutput.cond`` is ``sigma_max(J_bar) sigma_max(J_bar^-1)`` by a Newton iteration
    warm-started from the previous calls (the 2-norm condition number to rounding); :meth:`reset`
    restarts it, so that episodes are reproducible bit for bit (the closed loop calls it).
    Refusal is exact: a state is refused iff the SVD condition number exceeds ``cond_limit``
    (``docs/compiled_controller.md``).  Not thread-safe (a workspace is reused).
    """

    def __init__(self, plant: Plant, mode: Mode = "passive", gains: Gains | None = None,
                 task1_ref: Task1Reference | None = None, projection: bool = True,
                 compensation: Literal["tau_u", "none"] = "tau_u", cond_limit: float = 1e4,
                 fd_step: float = 1e-6) -> None:
        self._params_fresh = False
        self._ref_seen: Task1Reference | None = None
        self._clear = HierarchicalController(plant, mode=mode, gains=gains, task1_ref=task1_ref,
                                             projection=projection, compensation=compensation,
                                             cond_limit=cond_limit, fd_step=fd_step)
        self.plant = plant
        m = plant.model
        if np.any(m.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
            raise ValueError("the fast controller supports hinge joints only")
        nb, nv = m.nbody, m.nv
        if nv != NV:  # the kernels are compiled for the buffer layout's width
            raise ValueError(f"the fast controller is compiled for nv = {NV} degrees of freedom, not {nv}")
        chain = np.zeros(nv, dtype=np.int64)
        j = int(m.body_dofadr[plant.ee_body] + m.body_dofnum[plant.ee_body] - 1)
        b = plant.ee_body
        while m.body_dofnum[b] == 0 and b > 0:  # site on a body without dofs
            b = int(m.body_parentid[b])
            j = int(m.body_dofadr[b] + m.body_dofnum[b] - 1)
        while j >= 0:
            chain[j] = 1
            j = int(m.dof_parentid[j])
        self._topo = np.concatenate([  # layout: workbench.control.layout (TOPO_HEAD)
            np.array([nb, nv, plant.ee_site, plant.ee_body, m.body_rootid[plant.ee_body]], dtype=np.int64),
            m.body_parentid.astype(np.int64), m.body_dofadr.astype(np.int64), m.body_dofnum.astype(np.int64),
            m.dof_bodyid.astype(np.int64), m.dof_parentid.astype(np.int64), chain])
        self._W2 = np.zeros((N_W2, nv, nv))
        self._W6 = np.zeros((N_W6, max(nb, nv), 6))
        self._WV = np.zeros((N_WV, nv))
        self._warm = np.zeros((2, 2 + NV))
        self._views: _DataViews | None = None
        self._params = np.zeros(P_LEN)
        self._limit = float(cond_limit)  # cond_limit as the parameters last read it
        self._no_ctrl = np.zeros(NV)  # compute()'s ctrl target (unused)
        # the kernel's arguments after the reference: the same arrays for the controller's lifetime
        self._state = (self._params, self._topo, self._W2, self._W6, self._WV, self._warm)
        self._call = _NO_CALL  # compute_ctrl's last prepared call
        self._buf = np.empty(O_LEN)  # compute_ctrl's output buffer (each output gets a copy)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled and copied without the prepared calls (numba's entry points do not pickle; found again)."""
        state = self.__dict__.copy()
        state["_views"], state["_call"] = None, _NO_CALL
        return state

    #: the per-step kernel (a variant's may run more after it: :mod:`workbench.control.robust`)
    _kernel = staticmethod(control)

    # ------------------------------------------------------------ settings (held by the clear controller)
    mode = _setting("mode")
    projection = _setting("projection")
    compensation = _setting("compensation")
    gains = _setting("gains")
    cond_limit = _setting("cond_limit")
    fd_step = _setting("fd_step", invalidates=False)  # the clear controller's difference step (unused here)
    task1 = _setting("task1", invalidates=False)  # a new task1.ref is noticed by identity
    task2 = _setting("task2", invalidates=False)

    # ------------------------------------------------------------ parameters
    def reset(self) -> None:
        """Restart the warm-started conditioning iteration (the episode loop calls this)."""
        self._warm[:] = 0.0

    def _refresh_params(self) -> np.ndarray:
        """The kernel's parameter vector, rebuilt after a change of a controller setting or of
        ``task1.ref`` (model constants, gravity and armature, are read here too)."""
        ref = self.task1.ref
        g = self.gains
        p = self._params
        p[P_K1], p[P_C1] = g.omega1 ** 2, 2.0 * g.zeta * g.omega1
        p[P_K2], p[P_C2] = g.omega2 ** 2, 2.0 * g.zeta * g.omega2
        p[P_YREF] = ref.y_e
        p[P_RREF:P_RREF + 9] = np.asarray(ref.R, dtype=float).reshape(9)
        p[P_Q1REF] = ref.q1
        p[P_PASSIVE] = 1.0 if self.mode == "passive" else 0.0
        p[P_PROJ] = 1.0 if self.projection else 0.0
        p[P_COMP] = 0.0 if self.compensation == "none" else 1.0
        p[P_GRAV:P_GRAV + 3] = self.plant.model.opt.gravity
        p[P_LIMIT] = self.cond_limit
        p[P_ARM:P_ARM + NV] = self.plant.model.dof_armature
        self._ref_seen = ref
        self._params_fresh = True
        self._limit = float(self.cond_limit)
        return p

    # ------------------------------------------------------------ eq. 9
    def compute(self, d: mujoco.MjData, ref: TaskReference) -> ControlOutput:
        """Joint torque ``tau = g + tau_u + J_bar^T F`` (eq. 9) at the state held in ``d``.

        ``d`` must hold consistent position-stage kinematics for its ``qpos`` (``mj_step1``,
        ``mj_forward`` or :meth:`Plant.set_state`).  Raises :class:`SingularJacobian` past
        ``cond_limit``.
        """
        return self.compute_ctrl(d, ref, self._no_ctrl)

    def compute_ctrl(self, d: mujoco.MjData, ref: TaskReference, ctrl: np.ndarray) -> ControlOutput:
        """:meth:`compute`, also writing :meth:`actuator_controls` into ``ctrl`` (e.g. ``d.ctrl``).

        ``ctrl`` is written only when the state is accepted (unchanged when this raises); the
        closed loop's one-call path.  Calls on the same ``d``, reference arrays and ``ctrl`` (the
        closed loop's) reuse one prepared call of the kernel's compiled entry point, without numba's
        typing of 23 arguments (:func:`~workbench.numba_compat.entry_point`; such an array must keep its
        dtype and shape).
        """
        if not (self._params_fresh and self._clear.task1.ref is self._ref_seen):
            self._refresh_params()
        c, q, qd, qdd = self._call, ref.q, ref.qd, ref.qdd
        if c[0] is not d or c[1] is not q or c[2] is not qd or c[3] is not qdd or c[4] is not ctrl:
            fn, args = self._prepare(d, q, qd, qdd, self._buf, ctrl)
            c = self._call = (d, q, qd, qdd, ctrl, fn, (*args, self._buf, ctrl))
        status, cond, kappa_f = c[5](*c[6])  # into the controller's buffer, copied to the output's own
        out = self._buf.copy()
        if status != 0 or not kappa_f <= self._limit:
            cond = self.settle(status, out, ctrl)
        return FastControlOutput(out, cond)

    def _prepare(self, d: mujoco.MjData, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, out: np.ndarray,
                 ctrl: np.ndarray) -> tuple[Any, tuple]:
        """``(fn, args)``: the kernel for these arrays (its compiled entry point, found by their numba
        fingerprints) and its arguments before ``out, ctrl`` (the ``MjData`` views, the reference, the
        controller's arrays).  Calls on the same arrays reuse both (an array's type does not change)."""
        views = self._views
        if views is None or views.d is not d:
            views = self._views = _DataViews(d)
        args = (*views.args, q, qd, qdd, *self._state)
        # the views' and the controller's own arrays keep their types: the others name the entry
        key = fingerprints(q, qd, qdd, out, ctrl)
        if key is None:  # not arrays (no fingerprint), or a numba without them: through the dispatcher
            return self._kernel, args
        fn = views.entries.get(key)
        if fn is None:
            fn = views.entries[key] = entry_point(self._kernel, (*args, out, ctrl))
        return fn, args

    def settle(self, status: int, out: np.ndarray, ctrl: np.ndarray) -> float:
        """After a kernel call that did not decide (``status != 0`` or the bound above ``cond_limit``):
        the condition number by the SVD, as the clear version; ``ctrl`` written if the state is accepted.

        Raises :class:`SingularJacobian` where it exceeds ``cond_limit`` (or a factorisation failed).
        """
        if status == 2:
            raise SingularJacobian(f"cond(J_bar) = inf exceeds {self.cond_limit:.3g}")
        cond = float(np.linalg.cond(self._W2[S_JB]))
        if not np.isfinite(cond) or cond > self.cond_limit:
            raise SingularJacobian(f"cond(J_bar) = {cond:.3g} exceeds {self.cond_limit:.3g}")
        ctrl[:] = out[O_CTRL:O_CTRL + NV]
        return cond

    def kernel_call(self, d: mujoco.MjData, ref: TaskReference, out: np.ndarray,
                    ctrl: np.ndarray) -> tuple[Any, tuple, float]:
        """``(kernel, args, cond_limit)`` for the closed loop's own calls of the kernel on ``d`` and ``ref``.

        ``kernel(*args)`` is :meth:`compute_ctrl` without its Python layer (``kernel`` the compiled
        entry point for these arrays' types, :func:`~workbench.numba_compat.entry_point`): it reads ``ref``'s
        arrays (updated in place by the caller), writes the output buffer into ``out`` and the
        controls into ``ctrl``, and returns ``(status, cond, bound)``; where ``status != 0`` or
        ``not bound <= cond_limit``, :meth:`settle` decides.  Valid while no setting changes
        (the parameters are refreshed here).
        """
        if not (self._params_fresh and self._clear.task1.ref is self._ref_seen):
            self._refresh_params()
        fn, args = self._prepare(d, ref.q, ref.qd, ref.qdd, out, ctrl)
        return fn, (*args, out, ctrl), self._limit

    @staticmethod
    def actuator_controls(out: ControlOutput) -> np.ndarray:
        """MuJoCo ``ctrl``: the platform wrench then the seven arm torques."""
        if type(out) is FastControlOutput:
            return out.buf[O_CTRL:O_CTRL + NV]
        return np.concatenate([out.u_p, out.tau[3:]])

    # ------------------------------------------------------------ the kernel's passes, for analysis and tests
    def dynamics_at(self, q: np.ndarray, qdot: np.ndarray) -> dict[str, np.ndarray]:
        """``M``, ``M_dot``, ``J1``, ``J1_dot`` at ``(q, qdot)`` from the kernel's Newton-Euler passes."""
        d = self.plant.set_state(q, qdot)
        M = np.zeros((NV, NV))
        J1 = np.zeros((M1, NV))
        J1d = np.zeros((M1, NV))
        Mdot = np.zeros((NV, NV))
        dynamics_matrices(d.qvel, d.cdof, d.cinert, d.crb, d.subtree_com, d.site_xpos,
                          np.ascontiguousarray(self.plant.model.dof_armature), self._topo,
                          np.zeros_like(self._W6), np.zeros_like(self._WV), M, J1, J1d, Mdot)
        return {"M": M, "M_dot": Mdot, "J1": J1, "J1_dot": J1d}

    def gravity_and_coriolis(self, q: np.ndarray, qdot: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``g(q)`` and ``C(q, qdot) x`` from the kernel's Newton-Euler passes (eq. 2)."""
        d = self.plant.set_state(q, qdot)
        g = np.zeros(NV)
        cx = np.zeros(NV)
        dynamics_vectors(d.qvel, d.cdof, d.cinert, self._topo, np.ascontiguousarray(self.plant.model.opt.gravity),
                         np.ascontiguousarray(x, dtype=float), np.zeros_like(self._W6), np.zeros_like(self._WV), g, cx)
        return g, cx

    def J_bar_dot(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Analytic ``J_bar_dot``: ``J1_dot`` and the derivative of ``N`` (eqs. 5-6).

        With ``A = M^-1``, ``A_dot = -A M_dot A``, differentiating ``Lambda1``, ``J1^{M+}`` and
        ``N`` in turn (``docs/compiled_controller.md``); ``J_bar2_dot = J2 N_dot^T``.
        """
        k = self.dynamics_at(q, qdot)
        M, Md, J1, J1d = k["M"], k["M_dot"], k["J1"], k["J1_dot"]
        J2 = self.task2.jacobian()
        A = np.linalg.inv(M)
        Ad = -A @ Md @ A
        if not self.projection:
            return np.vstack([J1d, np.zeros((M2, NV))])
        Lam1 = np.linalg.inv(J1 @ A @ J1.T)
        Lam1d = -Lam1 @ (J1d @ A @ J1.T + J1 @ A @ J1d.T + J1 @ Ad @ J1.T) @ Lam1
        J1Mp = A @ J1.T @ Lam1
        J1Mpd = Ad @ J1.T @ Lam1 + A @ J1d.T @ Lam1 + A @ J1.T @ Lam1d
        Nd = -(J1d.T @ J1Mp.T + J1.T @ J1Mpd.T)
        return np.vstack([J1d, J2 @ Nd.T])

    # ------------------------------------------------------------ analysis: the clear controller's (eqs. 5-9)
    def decompose(self, d: mujoco.MjData) -> Decomposition:
        """:meth:`HierarchicalController.decompose`."""
        return self._clear.decompose(d)

    def J_bar_at(self, q: np.ndarray) -> np.ndarray:
        """:meth:`HierarchicalController.J_bar_at`."""
        return self._clear.J_bar_at(q)

    def mu_product(self, dec: Decomposition, q: np.ndarray, qdot: np.ndarray, J_bar_dot: np.ndarray,
                   w: np.ndarray) -> np.ndarray:
        """:meth:`HierarchicalController.mu_product`."""
        return self._clear.mu_product(dec, q, qdot, J_bar_dot, w)

    def mu_matrix(self, d: mujoco.MjData) -> np.ndarray:
        """:meth:`HierarchicalController.mu_matrix` with the analytic :meth:`J_bar_dot`."""
        return self._clear.mu_matrix(d, J_bar_dot=self.J_bar_dot)

    def tau_u(self, dec: Decomposition, q: np.ndarray, qdot: np.ndarray, J_bar_dot: np.ndarray,
              v: np.ndarray) -> np.ndarray:
        """:meth:`HierarchicalController.tau_u`."""
        return self._clear.tau_u(dec, q, qdot, J_bar_dot, v)


__all__ = ["FastHierarchicalController", "FastControlOutput"]
