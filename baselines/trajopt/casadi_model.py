"""A CasADi model of the plant built from the ``MjModel`` arrays (nothing typed in by hand).

Kinematics follow MuJoCo's ``mj_kinematics``: a body's frame is its parent's frame composed
with ``body_pos``/``body_quat``; each of its joints ``j`` (in order) then turns the frame about
``jnt_axis[j]`` through the anchor ``jnt_pos[j]`` (both in the body frame):

    R <- R Rot(axis_j, q_j - qpos0_j),    p <- (p + R_old jnt_pos_j) - R jnt_pos_j.

Dynamics are the recursive Newton-Euler algorithm (RNEA) in *world-frame* Plücker coordinates
at the world origin (Featherstone, "Rigid Body Dynamics Algorithms", ch. 2-5), so no frame
transforms are needed between bodies:

* hinge motion subspace ``S_j = [z_j; o_j x z_j]`` (world axis ``z_j``, world anchor ``o_j``);
* velocities ``V_b = V_parent + sum_j S_j qd_j``;
* accelerations ``A_b = A_parent + sum_j (S_j qdd_j + V_{before j} x S_j qd_j)`` with the
  root at ``A_0 = [0; -gravity]`` (gravity as a fictitious upward acceleration);
* body force ``F_b = I_b A_b + V_b x* (I_b V_b)``, with the spatial inertia at the origin
  ``I_b = [[I_c - m [c]x^2, m [c]x], [-m [c]x, m 1]]`` (``c`` the world centre of mass,
  ``I_c`` the world inertia about it, from ``body_ipos, body_iquat, body_inertia``);
* backward pass ``F_parent += F_b``, ``tau_j = S_j^T F_b`` (the subtree force of ``j``'s body)
  plus ``dof_armature qdd - qfrc_passive`` (damping and stiffness; zero in ``sam.xml``).

From the RNEA: ``tau = ID(q, qd, qdd) = M(q) qdd + c(q, qd) + g(q)`` (paper eq. 2), so
``g = ID(q, 0, 0)``, ``c = ID(q, qd, 0) - g`` and ``M = d ID(q, 0, qdd) / d qdd`` without
gravity (exact: ``ID`` is affine in ``qdd``).  Works with ``SX`` and ``MX`` symbols alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import mujoco
import numpy as np

Sym = Any  # casadi SX/MX or DM


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``(w, x, y, z)`` (normalised here)."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _skew(v: Sym) -> Sym:
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def _axis_angle(axis: np.ndarray, angle: Sym) -> Sym:
    """Rodrigues: ``Rot(a, th) = I + sin th [a]x + (1 - cos th) [a]x^2`` (unit ``a``)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return ca.DM(np.eye(3)) + ca.sin(angle) * ca.DM(K) + (1 - ca.cos(angle)) * ca.DM(K @ K)


def _cross_motion(V: Sym, m: Sym) -> Sym:
    """``V x m`` for spatial motion vectors ``(w, v)``: ``[w x m_w; w x m_v + v x m_w]``."""
    w, v = V[0:3], V[3:6]
    return ca.vertcat(ca.cross(w, m[0:3]), ca.cross(w, m[3:6]) + ca.cross(v, m[0:3]))


def _cross_force(V: Sym, f: Sym) -> Sym:
    """``V x* f`` for a spatial force ``(n, f)``: ``[w x n + v x f; w x f]``."""
    w, v = V[0:3], V[3:6]
    return ca.vertcat(ca.cross(w, f[0:3]) + ca.cross(v, f[3:6]), ca.cross(w, f[3:6]))


@dataclass
class BodyFrames:
    """World poses per body and world joint axes/anchors (symbolic)."""

    R: list[Sym]  # body rotation, world
    p: list[Sym]  # body origin, world
    axis: list[Sym]  # per joint, world axis
    anchor: list[Sym]  # per joint, world anchor
    inertia: list[Sym] | None = None  # per body, spatial inertia at the world origin (lazy)


class CasadiModel:
    """Symbolic kinematics and dynamics of an ``MjModel`` with hinge (and slide) joints.

    ``inverse_dynamics(q, qd, qdd)`` is the RNEA; ``mass_matrix``, ``bias``, ``gravity`` follow
    from it (module docstring).  ``functions()`` gives compiled-free ``casadi.Function`` objects
    (``SX``) for numeric use and for embedding in optimal-control problems.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        m = model
        self.model = m
        self.nq, self.nv, self.nbody = int(m.nq), int(m.nv), int(m.nbody)
        if self.nq != self.nv:
            raise ValueError(f"nq = {self.nq} != nv = {self.nv}: only hinge and slide joints are supported")
        allowed = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        for j in range(m.njnt):
            if int(m.jnt_type[j]) not in allowed:
                raise ValueError(f"joint {j} has type {int(m.jnt_type[j])}: only hinge and slide are supported")
        self.parent = [int(b) for b in m.body_parentid]
        self.body_pos = np.array(m.body_pos, dtype=float)
        self.body_R = [quat_to_mat(qt) for qt in m.body_quat]
        self.body_ipos = np.array(m.body_ipos, dtype=float)
        self.body_iR = [quat_to_mat(qt) for qt in m.body_iquat]
        self.body_mass = np.array(m.body_mass, dtype=float)
        self.body_inertia = np.array(m.body_inertia, dtype=float)
        self.jnt_type = np.array(m.jnt_type, dtype=int)
        self.jnt_axis = np.array(m.jnt_axis, dtype=float)
        self.jnt_pos = np.array(m.jnt_pos, dtype=float)
        self.jnt_qposadr = np.array(m.jnt_qposadr, dtype=int)
        self.jnt_dofadr = np.array(m.jnt_dofadr, dtype=int)
        self.qpos0 = np.array(m.qpos0, dtype=float)
        self.body_joints = [list(range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])))
                            if m.body_jntnum[b] > 0 else [] for b in range(self.nbody)]
        self.gravity_vec = np.array(m.opt.gravity, dtype=float)
        self.armature = np.array(m.dof_armature, dtype=float)
        self.damping = np.array(m.dof_damping, dtype=float)
        self.stiffness = np.array(m.jnt_stiffness, dtype=float)
        self.springref = np.array(m.qpos_spring, dtype=float)
        self.site_body = np.array(m.site_bodyid, dtype=int)
        self.site_pos = np.array(m.site_pos, dtype=float)
        self.site_R = [quat_to_mat(qt) for qt in m.site_quat]
        self._functions: dict[str, ca.Function] | None = None

    # ------------------------------------------------------------------ kinematics
    def frames(self, q: Sym) -> BodyFrames:
        """World body poses and joint axes/anchors (``mj_kinematics``)."""
        R: list[Sym] = [ca.DM(np.eye(3))]
        p: list[Sym] = [ca.DM(np.zeros(3))]
        axis: list[Sym] = [None] * self.model.njnt
        anchor: list[Sym] = [None] * self.model.njnt
        for b in range(1, self.nbody):
            pa = self.parent[b]
            Rb = ca.mtimes(R[pa], ca.DM(self.body_R[b]))
            pb = p[pa] + ca.mtimes(R[pa], ca.DM(self.body_pos[b]))
            for j in self.body_joints[b]:
                anc = pb + ca.mtimes(Rb, ca.DM(self.jnt_pos[j]))
                ax = ca.mtimes(Rb, ca.DM(self.jnt_axis[j]))
                axis[j], anchor[j] = ax, anc
                qj = q[self.jnt_qposadr[j]] - self.qpos0[self.jnt_qposadr[j]]
                if self.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_HINGE):
                    Rb = ca.mtimes(Rb, _axis_angle(self.jnt_axis[j], qj))
                    pb = anc - ca.mtimes(Rb, ca.DM(self.jnt_pos[j]))
                else:  # slide
                    pb = pb + ax * qj
            R.append(Rb)
            p.append(pb)
        return BodyFrames(R, p, axis, anchor)

    def _motion_subspace(self, fr: BodyFrames, j: int) -> Sym:
        z = fr.axis[j]
        if self.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_HINGE):
            return ca.vertcat(z, ca.cross(fr.anchor[j], z))
        return ca.vertcat(ca.DM.zeros(3), z)

    def site_pose(self, q: Sym, site: int, fr: BodyFrames | None = None) -> tuple[Sym, Sym]:
        """World position and rotation of a site."""
        fr = fr or self.frames(q)
        b = int(self.site_body[site])
        return fr.p[b] + ca.mtimes(fr.R[b], ca.DM(self.site_pos[site])), ca.mtimes(fr.R[b], ca.DM(self.site_R[site]))

    def site_jacobian(self, q: Sym, site: int, fr: BodyFrames | None = None) -> tuple[Sym, Sym]:
        """Translational and rotational (world angular velocity) Jacobians of a site (``mj_jacSite``)."""
        fr = fr or self.frames(q)
        b = int(self.site_body[site])
        x = fr.p[b] + ca.mtimes(fr.R[b], ca.DM(self.site_pos[site]))
        jp = [ca.DM.zeros(3, 1) for _ in range(self.nv)]
        jr = [ca.DM.zeros(3, 1) for _ in range(self.nv)]
        while b > 0:
            for j in self.body_joints[b]:
                k = int(self.jnt_dofadr[j])
                z = fr.axis[j]
                if self.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_HINGE):
                    jr[k] = z
                    jp[k] = ca.cross(z, x - fr.anchor[j])
                else:
                    jp[k] = z
            b = self.parent[b]
        return ca.horzcat(*jp), ca.horzcat(*jr)

    def actuator_moment(self, q: Sym, fr: BodyFrames | None = None) -> Sym:
        """Actuator moment matrix (nu x nv) for joint and site transmissions: ``qfrc = moment^T force``."""
        m = self.model
        fr = fr or self.frames(q)
        rows = []
        for i in range(m.nu):
            trn, tid = int(m.actuator_trntype[i]), int(m.actuator_trnid[i, 0])
            gear = np.array(m.actuator_gear[i], dtype=float)
            if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
                row = ca.DM.zeros(1, self.nv)
                row[int(self.jnt_dofadr[tid])] = gear[0]
                rows.append(row)
            elif trn == int(mujoco.mjtTrn.mjTRN_SITE) and int(m.actuator_trnid[i, 1]) < 0:
                _, Rs = self.site_pose(q, tid, fr)
                jp, jr = self.site_jacobian(q, tid, fr)
                wrench = ca.vertcat(ca.mtimes(Rs, ca.DM(gear[0:3])), ca.mtimes(Rs, ca.DM(gear[3:6])))
                rows.append(ca.mtimes(wrench.T, ca.vertcat(jp, jr)))
            else:
                raise ValueError(f"actuator {i}: transmission type {trn} is not supported")
        return ca.vertcat(*rows)

    # ------------------------------------------------------------------ dynamics
    def spatial_inertias(self, fr: BodyFrames) -> list[Sym]:
        """``I_b = [[I_c - m [c]x^2, m [c]x], [-m [c]x, m 1]]`` at the world origin (cached in ``fr``)."""
        if fr.inertia is None:
            out: list[Sym] = [ca.DM.zeros(6, 6)]
            for b in range(1, self.nbody):
                Rc = ca.mtimes(fr.R[b], ca.DM(self.body_iR[b]))
                Ic = ca.mtimes(ca.mtimes(Rc, ca.DM(np.diag(self.body_inertia[b]))), Rc.T)
                c = fr.p[b] + ca.mtimes(fr.R[b], ca.DM(self.body_ipos[b]))
                mass = float(self.body_mass[b])
                cx = _skew(c)
                out.append(ca.vertcat(ca.horzcat(Ic - mass * ca.mtimes(cx, cx), mass * cx),
                                      ca.horzcat(-mass * cx, mass * ca.DM.eye(3))))
            fr.inertia = out
        return fr.inertia

    def generalized_momentum(self, q: Sym, qd: Sym, fr: BodyFrames | None = None) -> Sym:
        """``M(q) qd = dT/dqd``: ``p_j = S_j^T sum_{b in subtree(j)} I_b V_b`` (velocity pass only)."""
        fr = fr or self.frames(q)
        inertia = self.spatial_inertias(fr)
        V: list[Sym] = [ca.DM.zeros(6, 1)] * self.nbody
        H: list[Sym] = [ca.DM.zeros(6, 1)] * self.nbody
        for b in range(1, self.nbody):
            Vb = V[self.parent[b]]
            for j in self.body_joints[b]:
                Vb = Vb + self._motion_subspace(fr, j) * qd[int(self.jnt_dofadr[j])]
            V[b] = Vb
            H[b] = ca.mtimes(inertia[b], Vb)
        p: list[Sym] = [0] * self.nv
        for b in range(self.nbody - 1, 0, -1):
            for j in self.body_joints[b]:
                p[int(self.jnt_dofadr[j])] = ca.dot(self._motion_subspace(fr, j), H[b])
            if self.parent[b] > 0:
                H[self.parent[b]] = H[self.parent[b]] + H[b]
        out = ca.vertcat(*p)
        for k in range(self.nv):
            if self.armature[k] != 0.0:
                out[k] = out[k] + self.armature[k] * qd[k]
        return out

    def kinetic_energy(self, q: Sym, qd: Sym, fr: BodyFrames | None = None) -> Sym:
        """``T = qd^T M(q) qd / 2``."""
        return 0.5 * ca.dot(qd, self.generalized_momentum(q, qd, fr))

    def inverse_dynamics(self, q: Sym, qd: Sym, qdd: Sym, gravity: bool = True,
                         fr: BodyFrames | None = None) -> Sym:
        """RNEA: ``tau = M(q) qdd + c(q, qd) + g(q) - qfrc_passive`` (module docstring).

        ``fr`` (the :meth:`frames` of ``q``) may be passed to share the kinematics between calls.
        """
        fr = fr or self.frames(q)
        inertia = self.spatial_inertias(fr)
        nb = self.nbody
        V: list[Sym] = [ca.DM.zeros(6, 1)] * nb
        A: list[Sym] = [ca.DM.zeros(6, 1)] * nb
        if gravity:
            A[0] = ca.vertcat(ca.DM.zeros(3), ca.DM(-self.gravity_vec))
        S: dict[int, Sym] = {}
        F: list[Sym] = [ca.DM.zeros(6, 1)] * nb
        for b in range(1, nb):
            Vb, Ab = V[self.parent[b]], A[self.parent[b]]
            for j in self.body_joints[b]:
                k = int(self.jnt_dofadr[j])
                Sj = self._motion_subspace(fr, j)
                S[j] = Sj
                Ab = Ab + Sj * qdd[k] + _cross_motion(Vb, Sj) * qd[k]
                Vb = Vb + Sj * qd[k]
            V[b], A[b] = Vb, Ab
            I_o = inertia[b]
            F[b] = ca.mtimes(I_o, Ab) + _cross_force(Vb, ca.mtimes(I_o, Vb))
        tau: list[Sym] = [0] * self.nv
        for b in range(nb - 1, 0, -1):
            for j in self.body_joints[b]:
                k = int(self.jnt_dofadr[j])
                tau[k] = ca.dot(S[j], F[b])
            pa = self.parent[b]
            if pa > 0:
                F[pa] = F[pa] + F[b]
        out = ca.vertcat(*tau)
        for j in range(self.model.njnt):
            k, a = int(self.jnt_dofadr[j]), int(self.jnt_qposadr[j])
            if self.armature[k] != 0.0:
                out[k] = out[k] + self.armature[k] * qdd[k]
            if self.damping[k] != 0.0:
                out[k] = out[k] + self.damping[k] * qd[k]
            if self.stiffness[j] != 0.0:
                out[k] = out[k] + self.stiffness[j] * (q[a] - self.springref[a])
        return out

    def gravity(self, q: Sym) -> Sym:
        """``g(q) = ID(q, 0, 0)``."""
        z = ca.DM.zeros(self.nv)
        return self.inverse_dynamics(q, z, z)

    def bias(self, q: Sym, qd: Sym) -> Sym:
        """``c(q, qd) = ID(q, qd, 0) - g(q)`` without gravity (velocity-product terms)."""
        return self.inverse_dynamics(q, qd, ca.DM.zeros(self.nv), gravity=False)

    def mass_matrix(self, q: Sym) -> Sym:
        """``M(q) = d ID(q, 0, qdd) / d qdd`` (gravity off; exact since ``ID`` is affine in ``qdd``)."""
        a = (ca.MX if isinstance(q, ca.MX) else ca.SX).sym("a", self.nv)
        tau = self.inverse_dynamics(q, ca.DM.zeros(self.nv), a, gravity=False)
        J = ca.jacobian(tau, a)
        return ca.substitute(J, a, ca.DM.zeros(self.nv)) if ca.depends_on(J, a) else J

    def potential_energy(self, q: Sym, fr: BodyFrames | None = None) -> Sym:
        """``V(q) = -sum_b m_b gravity . c_b`` (``mj_energyPos``)."""
        fr = fr or self.frames(q)
        V = 0
        for b in range(1, self.nbody):
            c = fr.p[b] + ca.mtimes(fr.R[b], ca.DM(self.body_ipos[b]))
            V = V - float(self.body_mass[b]) * ca.dot(ca.DM(self.gravity_vec), c)
        return V

    # ------------------------------------------------------------------ numeric functions
    def functions(self) -> dict[str, ca.Function]:
        """``M(q)``, ``bias(q, qd)``, ``gravity(q)``, ``id(q, qd, qdd)`` as SX ``casadi.Function``s."""
        if self._functions is None:
            q, qd, qdd = (ca.SX.sym(n, self.nv) for n in ("q", "qd", "qdd"))
            self._functions = {
                "M": ca.Function("M", [q], [self.mass_matrix(q)]),
                "bias": ca.Function("bias", [q, qd], [self.bias(q, qd)]),
                "gravity": ca.Function("gravity", [q], [self.gravity(q)]),
                "id": ca.Function("id", [q, qd, qdd], [self.inverse_dynamics(q, qd, qdd)]),
                "moment": ca.Function("moment", [q], [self.actuator_moment(q)]),
                "V": ca.Function("V", [q], [self.potential_energy(q)]),
                "momentum": ca.Function("momentum", [q, qd], [self.generalized_momentum(q, qd)]),
            }
        return self._functions


__all__ = ["CasadiModel", "BodyFrames", "quat_to_mat"]
