"""The trace of one episode: its time series, defined once, saved and loaded as ``.npz``."""

from __future__ import annotations

import io
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from workbench.io import atomic_write_bytes


@dataclass
class Trace:
    """Time series of one episode (state at ``t[k]``, control applied over ``[t[k], t[k+1])``)."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray  # commanded joint torque (before saturation)
    tau_applied: np.ndarray  # qfrc_actuator (after saturation)
    e1: np.ndarray  # task-1 error [y_e, rotvec(3), q1]
    euler: np.ndarray  # Euler angles (phi, theta, psi) of the end-effector's deviation R R_ref^T
    ref_raw: np.ndarray  # what the reference asked for (q5, q7)
    ref: np.ndarray  # what the controller got after clamping and rate limiting
    u_p: np.ndarray  # commanded platform wrench (F_x, F_y, tau_z)
    u_p_applied: np.ndarray  # delivered platform wrench (after saturation)
    energy: np.ndarray  # swing energy relative to the hanging equilibrium
    cond: np.ndarray
    status: str = "ok"
    reason: str = ""
    wall_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def save(self, path: str | Path) -> None:
        """Write the trace as ``.npz`` atomically."""
        buf = io.BytesIO()
        arrays = {k: v for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}
        np.savez_compressed(buf, status=self.status, reason=self.reason, wall_s=self.wall_s, **arrays)
        atomic_write_bytes(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """A trace from the ``.npz`` that :meth:`save` wrote (``meta`` is not stored)."""
        kw: dict[str, Any] = {}
        with np.load(path, allow_pickle=False) as z:
            for f in fields(cls):
                if f.name in ("status", "reason"):
                    kw[f.name] = str(z[f.name]) if f.name in z else ""
                elif f.name == "wall_s":
                    kw[f.name] = float(z[f.name]) if f.name in z else 0.0
                elif f.name == "meta":
                    continue
                else:
                    kw[f.name] = np.asarray(z[f.name]) if f.name in z else np.zeros((0,))
        return cls(**kw)

    def truncated(self, n: int) -> Trace:
        kw = {k: (v[:n] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return Trace(**kw)



def euler_rows(R: np.ndarray, R_ref: np.ndarray | None = None) -> np.ndarray:
    """:func:`~workbench.plant.tasks.euler_xyz` of each row of ``R`` (n x 9, row-major rotation matrices).

    With ``R_ref``, of the deviation ``R R_ref^T`` instead: the held home orientation sits at
    ``theta = -pi/2`` (gimbal lock of the x-y-z convention), where absolute angles are
    ill-defined; the deviation is near the identity, where they are well defined.
    """
    if R_ref is not None:
        R = (R.reshape(-1, 3, 3) @ R_ref.T).reshape(-1, 9)
    theta = np.arcsin(np.clip(-R[:, 6], -1.0, 1.0))
    phi = np.arctan2(R[:, 7], R[:, 8])
    psi = np.arctan2(R[:, 3], R[:, 0])
    return np.stack([phi, theta, psi], axis=1)

