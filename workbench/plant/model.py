"""The plant: MJCF loading and the dynamics quantities of paper eq. (2).

Physics quantities have one home, this module.  Everything that depends on the MuJoCo
version (MuJoCo 4 removed ``MjData.qM``; ``mj_fullM`` is the call) is wrapped here.

Conventions (``docs/plant.md``): generalised coordinates in the paper's order
``q = (q1, ..., q10)``; ``q1..q3`` the suspension hinges about z, y, x; ``q4..q10`` Kinova
joint_1..joint_7.  Index constants ``Q1..Q10`` are 0-based positions in ``q``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from workbench.errors import UsageError
from workbench.paths import default_model_path

NV = 10
Q1, Q2, Q3, Q4, Q5, Q6, Q7, Q8, Q9, Q10 = range(NV)
ARM = slice(Q4, Q10 + 1)
PLATFORM = slice(Q1, Q3 + 1)
JOINT_NAMES = tuple(f"q{i}" for i in range(1, NV + 1))

#: Kinova Gen3 published actuator limits (plant.md): q4..q7 large, q8..q10 small actuators.
KINOVA_TORQUE_LIMIT = np.array([39.0, 39.0, 39.0, 39.0, 9.0, 9.0, 9.0])
KINOVA_SPEED_LIMIT = np.array([1.40, 1.40, 1.40, 1.40, 1.22, 1.22, 1.22])


@dataclass(frozen=True)
class PlatformLimits:
    """Platform wrench limits: |F_x|, |F_y| <= force_N, |tau_z| <= torque_Nm."""

    force_N: float = 20.0
    torque_Nm: float = 2.0


@dataclass
class Plant:
    """A loaded MuJoCo model of the SAM plant with scratch data for dynamics queries.

    ``data`` is the simulation state; ``scratch`` is used for queries at other states
    (gravity, Coriolis products, finite differences) so that ``data`` is never disturbed.
    """

    model: mujoco.MjModel
    platform_limits: PlatformLimits = field(default_factory=PlatformLimits)
    path: Path | None = None  # the MJCF file it was loaded from (None: built in memory)

    def __post_init__(self) -> None:
        from workbench.plant.checks import check_model

        m = self.model
        lim = self.platform_limits
        self.data = mujoco.MjData(m)
        self.scratch = mujoco.MjData(m)  # the check's home pose is computed in it (every query sets its own state)
        check_model(m, str(self.path) if self.path else "(built in memory)", KINOVA_TORQUE_LIMIT,
                    (lim.force_N, lim.force_N, lim.torque_Nm), self.scratch)
        self.ee_site = m.site("end_effector").id
        self.ee_body = int(m.site_bodyid[self.ee_site])
        self.platform_site = m.site("platform_site").id
        self.home_q = np.array(m.key("home").qpos, dtype=float)
        # Apply the platform wrench limits to the three site actuators.
        fr = m.actuator_forcerange
        fr[0] = (-self.platform_limits.force_N, self.platform_limits.force_N)
        fr[1] = (-self.platform_limits.force_N, self.platform_limits.force_N)
        fr[2] = (-self.platform_limits.torque_Nm, self.platform_limits.torque_Nm)
        self.torque_limit = KINOVA_TORQUE_LIMIT.copy()
        self.speed_limit = KINOVA_SPEED_LIMIT.copy()
        self._M = np.zeros((NV, NV))
        self._zeros = np.zeros(NV)

    # ---------------------------------------------------------------- loading
    @classmethod
    def load(cls, path: str | os.PathLike | None = None,
             platform_limits: PlatformLimits | None = None) -> Plant:
        """Load the MJCF (default ``models/sam.xml`` or ``WORKBENCH_MODEL``) and check it.

        A missing or unparsable file, or a model of the wrong structure (:mod:`~workbench.plant.checks`):
        a one-line :class:`UsageError`.
        """
        path = Path(path or default_model_path())
        if not path.is_file():
            where = " (WORKBENCH_MODEL)" if os.environ.get("WORKBENCH_MODEL") and path == default_model_path() else ""
            raise UsageError(f"model {str(path)!r}{where} " + ("is a folder: expected an MJCF file" if path.is_dir()
                                                             else "does not exist"))
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as exc:  # MuJoCo's parse/compile error, on several lines
            raise UsageError(f"model {path}: MuJoCo cannot load it: {' '.join(str(exc).split())}") from None
        return cls(model, platform_limits or PlatformLimits(), path)

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    # ---------------------------------------------------------------- state
    def set_state(self, q: np.ndarray, qdot: np.ndarray, d: mujoco.MjData | None = None) -> mujoco.MjData:
        """Write ``(q, qdot)`` into ``d`` (default: scratch) and run position/velocity stages."""
        d = self.scratch if d is None else d
        d.qpos[:] = q
        d.qvel[:] = qdot
        mujoco.mj_fwdPosition(self.model, d)
        mujoco.mj_fwdVelocity(self.model, d)
        return d

    # ---------------------------------------------------------------- dynamics, eq. (2)
    def mass_matrix(self, d: mujoco.MjData) -> np.ndarray:
        """Dense ``M(q)`` of eq. (2) from ``d`` (positions already propagated)."""
        M = np.zeros((NV, NV))
        mujoco.mj_fullM(self.model, d, M) if _FULLM_TAKES_DATA else mujoco.mj_fullM(self.model, M, d.qM)
        return M

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``g(q)`` of eq. (2): generalised gravity force (RNE at zero velocity and acceleration)."""
        d = self.set_state(q, self._zeros)
        out = np.zeros(NV)
        mujoco.mj_rne(self.model, d, 0, out)
        return out

    def bias(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """``c(q, qdot) = C(q, qdot) qdot`` of eq. (2) (velocity product terms, gravity removed)."""
        d = self.set_state(q, qdot)
        out = np.zeros(NV)
        mujoco.mj_rne(self.model, d, 0, out)
        return out - self.gravity(q)

    def coriolis_product(self, q: np.ndarray, qdot: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``C(q, qdot) w`` with the Christoffel-consistent ``C`` (controller.md).

        The velocity terms are a symmetric bilinear form ``B(a, b)`` with ``c = B(qdot, qdot)``
        and ``C(qdot) w = B(qdot, w)``; by polarisation
        ``C(q, qdot) w = (c(q, qdot + w) - c(q, qdot - w)) / 4`` (gravity cancels).
        """
        d = self.set_state(q, qdot + w)
        a = np.zeros(NV)
        mujoco.mj_rne(self.model, d, 0, a)
        d = self.set_state(q, qdot - w)
        b = np.zeros(NV)
        mujoco.mj_rne(self.model, d, 0, b)
        return (a - b) / 4.0

    def coriolis_matrix(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """The full Christoffel-consistent ``C(q, qdot)``, column by column (tests, analysis)."""
        C = np.empty((NV, NV))
        eye = np.eye(NV)
        for k in range(NV):
            C[:, k] = self.coriolis_product(q, qdot, eye[k])
        return C

    def mass_matrix_at(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` at an arbitrary configuration (uses scratch data)."""
        d = self.set_state(q, self._zeros)
        return self.mass_matrix(d)

    # ---------------------------------------------------------------- kinematics
    def ee_pose(self, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (world) and rotation matrix."""
        return d.site_xpos[self.ee_site].copy(), d.site_xmat[self.ee_site].reshape(3, 3).copy()

    def ee_jacobian(self, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """End-effector translational and rotational (world-frame angular velocity) Jacobians."""
        jp = np.zeros((3, NV))
        jr = np.zeros((3, NV))
        mujoco.mj_jacSite(self.model, d, jp, jr, self.ee_site)
        return jp, jr

    def ee_jacobian_dot(self, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Time derivatives of the end-effector Jacobians (``mj_jacDot``; velocities propagated)."""
        jp = np.zeros((3, NV))
        jr = np.zeros((3, NV))
        mujoco.mj_jacDot(self.model, d, jp, jr, d.site_xpos[self.ee_site], self.ee_body)
        return jp, jr

    def J_u(self, d: mujoco.MjData) -> np.ndarray:
        """``J_u`` of eq. (1): ``tau_p = J_u^T u_p`` with ``u_p = (F_x, F_y, tau_z)``."""
        moment = _actuator_moment_dense(self.model, d)
        return moment[0:3, 0:3].copy()

    def actuator_moment(self, d: mujoco.MjData) -> np.ndarray:
        """Dense actuator moment matrix (nu x nv): ``qfrc_actuator = moment^T force``."""
        return _actuator_moment_dense(self.model, d)

    # ---------------------------------------------------------------- energy
    def potential_energy(self, q: np.ndarray) -> float:
        """Gravitational potential energy ``sum m_b g z_b`` at ``q``."""
        d = self.set_state(q, self._zeros)
        mujoco.mj_energyPos(self.model, d)
        return float(d.energy[0])

    def kinetic_energy(self, q: np.ndarray, qdot: np.ndarray) -> float:
        """``qdot^T M(q) qdot / 2``."""
        M = self.mass_matrix_at(q)
        return 0.5 * float(qdot @ M @ qdot)

    def com(self, q: np.ndarray) -> np.ndarray:
        """Whole-system centre of mass (world)."""
        d = self.set_state(q, self._zeros)
        return d.subtree_com[1].copy()

    def pivot(self) -> np.ndarray:
        """The suspension point (world)."""
        return self.model.body("cable").pos.copy()

    def total_mass(self) -> float:
        return float(mujoco.mj_getTotalmass(self.model))

    def arm_mass(self) -> float:
        first = self.model.body("base_link").id
        return float(self.model.body_mass[first:].sum())


def _actuator_moment_dense(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """Dense actuator moment; MuJoCo >= 3 stores it sparse (``moment_rownnz`` ...)."""
    out = np.zeros((m.nu, m.nv))
    if hasattr(d, "moment_rownnz"):
        for i in range(m.nu):
            adr, nnz = d.moment_rowadr[i], d.moment_rownnz[i]
            out[i, d.moment_colind[adr:adr + nnz]] = d.actuator_moment[adr:adr + nnz]
    else:  # pragma: no cover - MuJoCo 2.x dense layout
        out[:] = d.actuator_moment.reshape(m.nu, m.nv)
    return out


def _fullm_takes_data() -> bool:
    doc = mujoco.mj_fullM.__doc__ or ""
    return "d: mujoco._structs.MjData" in doc.split("->")[0]


_FULLM_TAKES_DATA = _fullm_takes_data()
