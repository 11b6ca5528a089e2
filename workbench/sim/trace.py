"""The trace of one episode: its time series, defined once, saved and loaded as ``.npz``.

The fields of :class:`Trace` are the column table: each array field carries its width (``None``:
one value per step) and meaning.  From it derive the validation of a trace, its ``.npz``
layout (:meth:`Trace.save`, :meth:`Trace.load`), the zero-length trace of a failed episode
(:meth:`Trace.empty`), and the per-step record the closed loop writes (:data:`RECORD`,
:meth:`Trace.from_record`).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import WorkbenchError
from workbench.io import atomic_write_bytes
from workbench.plant.model import NV
from workbench.plant.tasks import M1


class TraceError(WorkbenchError):
    """A trace array is missing or has the wrong shape (the message names the array)."""


def column(width: int | None, meaning: str, recorded: bool = True) -> Any:
    """A :class:`Trace` array: ``width`` values per step (``None``: a scalar per step).

    ``recorded``: written by the closed loop into its per-step record; the others (``t``,
    ``euler``) are derived from the record at the end of the episode.
    """
    return field(default=None, metadata={"width": width, "meaning": meaning, "recorded": recorded})


@dataclass
class Trace:
    """Time series of one episode (state at ``t[k]``, control applied over ``[t[k], t[k+1])``).

    Every array has one row per step; the constructor and :meth:`load` refuse a missing or
    ragged array with a :class:`TraceError` naming it.
    """

    t: np.ndarray = column(None, "time [s]", recorded=False)
    q: np.ndarray = column(NV, "joint positions q1..q10 [rad]")
    qdot: np.ndarray = column(NV, "joint velocities [rad/s]")
    tau: np.ndarray = column(NV, "commanded joint torque (before saturation)")
    tau_applied: np.ndarray = column(NV, "qfrc_actuator (after saturation)")
    e1: np.ndarray = column(M1, "task-1 error [y_e, rotvec(3), q1]")
    euler: np.ndarray = column(3, "Euler angles (phi, theta, psi) of the end-effector's deviation R R_ref^T",
                               recorded=False)
    ref_raw: np.ndarray = column(2, "what the reference asked for (q5, q7)")
    ref: np.ndarray = column(2, "what the controller got after clamping and rate limiting")
    u_p: np.ndarray = column(3, "commanded platform wrench (F_x, F_y, tau_z)")
    u_p_applied: np.ndarray = column(3, "delivered platform wrench (after saturation)")
    energy: np.ndarray = column(None, "swing energy relative to the hanging equilibrium [J]")
    cond: np.ndarray = column(None, "cond(J_bar) of the hierarchy")
    status: str = "ok"
    reason: str = ""
    wall_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = None  # the number of steps, from t
        for name, width in COLUMNS.items():
            value = getattr(self, name)
            if value is None:
                raise TraceError(f"trace array {name!r} is missing")
            a = np.asarray(value, dtype=float)
            if n is None:
                if a.ndim != 1:
                    raise TraceError(f"trace array {name!r} has shape {a.shape}, expected one value per step")
                n = a.shape[0]
            want = (n,) if width is None else (n, width)
            if a.shape != want:
                raise TraceError(f"trace array {name!r} has shape {a.shape}, expected {want} "
                                 f"({n} steps{'' if width is None else f' of {width} values'})")
            setattr(self, name, a)

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays, in column order."""
        return {name: getattr(self, name) for name in COLUMNS}

    @classmethod
    def empty(cls, status: str, reason: str = "", meta: dict[str, Any] | None = None) -> Trace:
        """A zero-length trace (an episode that produced no step), e.g. for a failed run's metrics."""
        arrays = {name: np.zeros((0,) if w is None else (0, w)) for name, w in COLUMNS.items()}
        return cls(status=status, reason=reason, meta=dict(meta or {}), **arrays)

    @classmethod
    def from_record(cls, rec: np.ndarray, dt: float, R_ref: np.ndarray, **kw: Any) -> Trace:
        """The trace of the closed loop's per-step record ``rec`` (rows in :data:`RECORD`'s layout)."""
        arrays = {name: rec[:, RECORD[name]].copy() for name in COLUMNS if name in RECORD}
        return cls(t=np.arange(rec.shape[0]) * dt, euler=euler_rows(rec[:, RECORD["R"]], R_ref), **arrays, **kw)

    def save(self, path: str | Path) -> None:
        """Write the trace as ``.npz`` atomically."""
        buf = io.BytesIO()
        np.savez_compressed(buf, status=self.status, reason=self.reason, wall_s=self.wall_s, **self.arrays)
        atomic_write_bytes(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """A trace from the ``.npz`` that :meth:`save` wrote (``meta`` is not stored)."""
        with np.load(path, allow_pickle=False) as z:
            missing = [name for name in COLUMNS if name not in z]
            if missing:
                raise TraceError(f"{path}: trace array {missing[0]!r} is missing"
                                 + (f" (and {', '.join(map(repr, missing[1:]))})" if missing[1:] else ""))
            arrays = {name: np.asarray(z[name]) for name in COLUMNS}
            status = str(z["status"]) if "status" in z else "ok"
            reason = str(z["reason"]) if "reason" in z else ""
            wall_s = float(z["wall_s"]) if "wall_s" in z else 0.0
        try:
            return cls(status=status, reason=reason, wall_s=wall_s, **arrays)
        except TraceError as exc:
            raise TraceError(f"{path}: {exc}") from None

    def truncated(self, n: int) -> Trace:
        """The first ``n`` steps."""
        arrays = {name: v[:n] for name, v in self.arrays.items()}
        return Trace(status=self.status, reason=self.reason, wall_s=self.wall_s, meta=self.meta, **arrays)


#: the column table: each array of a :class:`Trace` and its width (``None``: one value per step)
COLUMNS: dict[str, int | None] = {f.name: f.metadata["width"] for f in fields(Trace) if "width" in f.metadata}


def _record_layout() -> dict[str, int | slice]:
    """Columns of the closed loop's per-step record: the recorded trace arrays, then ``R``.

    ``R`` is the end-effector rotation (row-major, 9 values), from which ``euler`` is computed
    at the end.  A scalar array gets an int (``rec[:, i]`` is 1-D), a wider one a slice.
    """
    layout: dict[str, int | slice] = {}
    at = 0
    widths = [(f.name, f.metadata["width"]) for f in fields(Trace) if f.metadata.get("recorded")] + [("R", 9)]
    for name, width in widths:
        layout[name] = at if width is None else slice(at, at + width)
        at += 1 if width is None else width
    return layout


#: the per-step record's layout (column index or slice per name); :data:`RECORD_WIDTH` columns in all
RECORD: dict[str, int | slice] = _record_layout()
RECORD_WIDTH = max((v.stop if isinstance(v, slice) else v + 1) for v in RECORD.values())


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


__all__ = ["Trace", "TraceError", "COLUMNS", "RECORD", "RECORD_WIDTH", "column", "euler_rows"]
