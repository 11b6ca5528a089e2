"""The trace of one episode: its time series, defined once, saved and loaded as ``.npz``.

The fields of :class:`Trace` are the column table: each array field carries its width (``None``:
one value per step) and meaning.  From it derive the validation of a trace, its ``.npz``
layout (:meth:`Trace.save`, :meth:`Trace.load`), the zero-length trace of a failed episode
(:meth:`Trace.empty`), and the per-step record the closed loop writes (:data:`RECORD`,
:meth:`Trace.from_record`).

Two ``.npz`` layouts, both read by :meth:`Trace.load`:

* ``full``: every column as a float64 array under its name (``np.load(path)["q"]`` reads it);
* ``compact`` (:data:`COMPACT_FORMAT`; what ``workbench compare`` writes unless
  ``--full-traces``): every column in float32 -- ``t`` in float64, exactly -- which is what
  the report's plots and frames need (a relative 6e-8, far below what they show; the metrics are
  computed from the float64 trace in memory before it is saved).  Stored losslessly for those
  values, each column's bit patterns as second differences along time, byte planes apart
  (:func:`encode_column`): smooth series then compress ~4x better than plain float32 (a 15 s
  episode: ~0.8 MB instead of ~6 MB).  ``tau_applied`` and ``u_p_applied`` are stored as their
  bitwise difference from ``tau`` and ``u_p`` (:data:`COMPACT_XOR`): zero unless a limit acted.
"""

from __future__ import annotations

import io
import math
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

    def save(self, path: str | Path, compact: bool = False) -> None:
        """Write the trace as ``.npz`` atomically: float64 columns, or ``compact`` (see the module docstring)."""
        head = {"status": np.array(self.status), "reason": np.array(self.reason), "wall_s": np.array(self.wall_s)}
        if compact:
            arrays = self.arrays
            members = {"format": np.array(COMPACT_FORMAT), **head}
            for name, a in arrays.items():
                base = COMPACT_XOR.get(name)
                members[name] = encode_column(a, _compact_dtype(name), None if base is None else arrays[base])
        else:
            members = {**head, **self.arrays}
        buf = io.BytesIO()
        np.savez_compressed(buf, **members)
        atomic_write_bytes(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """A trace from the ``.npz`` that :meth:`save` wrote, either layout (``meta`` is not stored).

        A missing array, or one of the wrong shape or type, is refused with a :class:`TraceError`
        naming the file and the array.
        """
        with np.load(path, allow_pickle=False) as z:
            missing = [name for name in COLUMNS if name not in z]
            if missing:
                raise TraceError(f"{path}: trace array {missing[0]!r} is missing"
                                 + (f" (and {', '.join(map(repr, missing[1:]))})" if missing[1:] else ""))
            stored = {name: np.asarray(z[name]) for name in COLUMNS}
            layout = str(z["format"]) if "format" in z else "full"
            status = str(z["status"]) if "status" in z else "ok"
            reason = str(z["reason"]) if "reason" in z else ""
            wall_s = float(z["wall_s"]) if "wall_s" in z else 0.0
        try:
            if layout == COMPACT_FORMAT:
                arrays = _decode_columns(stored)
            elif layout == "full":
                arrays = stored
            else:
                raise TraceError(f"unknown trace format {layout!r} (this version reads {COMPACT_FORMAT!r} and full)")
            return cls(status=status, reason=reason, wall_s=wall_s, **arrays)
        except TraceError as exc:
            raise TraceError(f"{path}: {exc}") from None

    def truncated(self, n: int) -> Trace:
        """The first ``n`` steps."""
        arrays = {name: v[:n] for name, v in self.arrays.items()}
        return Trace(status=self.status, reason=self.reason, wall_s=self.wall_s, meta=self.meta, **arrays)


#: the column table: each array of a :class:`Trace` and its width (``None``: one value per step)
COLUMNS: dict[str, int | None] = {f.name: f.metadata["width"] for f in fields(Trace) if "width" in f.metadata}

# ---- the compact layout
#: the ``format`` member of a compact trace (a full one has none)
COMPACT_FORMAT = "workbench-trace-compact-1"
#: columns stored as their bitwise difference (xor of the float32 bit patterns) from another column
COMPACT_XOR = {"tau_applied": "tau", "u_p_applied": "u_p"}
#: columns kept in float64 in the compact layout (``t``: exact times, so instants are found exactly)
COMPACT_FLOAT64 = ("t",)
_UINT = {4: np.uint32, 8: np.uint64}
_FLOAT = {4: np.float32, 8: np.float64}


def _compact_dtype(name: str) -> type:
    return np.float64 if name in COMPACT_FLOAT64 else np.float32


def _bits(a: np.ndarray, dtype: type) -> np.ndarray:
    """The bit patterns of ``a`` in ``dtype`` (float32 or float64), one row per column: (width, steps)."""
    a = np.asarray(a, dtype=float)
    with np.errstate(over="ignore"):  # beyond float32's range (a diverged state): inf, as the cast gives
        x = a.astype(dtype)
    x = x.reshape(x.shape[0], math.prod(x.shape[1:])).T  # (width, steps); not -1: a trace of no step too
    return np.ascontiguousarray(x).view(_UINT[np.dtype(dtype).itemsize])


def encode_column(a: np.ndarray, dtype: type = np.float32, base: np.ndarray | None = None) -> np.ndarray:
    """One column of the compact layout: a ``uint8`` array of shape (itemsize, width x steps).

    The bit patterns of ``a`` in ``dtype`` (xor those of ``base``, where given) as second
    differences along time (modulo 2^bits, so exactly invertible), each column's series after
    the other's, split into byte planes (all first bytes, then all second bytes, ...): the
    slowly varying high bytes of a smooth signal then compress to almost nothing.
    :func:`decode_column` inverts it.
    """
    u = _bits(a, dtype)
    if base is not None:
        u = u ^ _bits(base, dtype)
    d = u.astype(np.int64) if u.dtype.itemsize == 4 else u.view(np.int64)
    d = np.diff(np.diff(d, axis=1, prepend=0), axis=1, prepend=0)  # wraps modulo 2^64: exact
    size = u.dtype.itemsize
    planes = d.astype(u.dtype).reshape(-1).view(np.uint8).reshape(-1, size)
    return np.ascontiguousarray(planes.T)


def decode_column(planes: np.ndarray, width: int | None, base_bits: np.ndarray | None = None,
                  *, bits: bool = False) -> np.ndarray:
    """The float64 array of shape (steps,) or (steps, width) that :func:`encode_column` encoded.

    ``base_bits``: the bit patterns (``bits=True`` output) of the column it was xor-ed with.
    ``bits=True`` returns the bit patterns, (width, steps), instead.
    """
    size = planes.shape[0]
    w = 1 if width is None else width
    flat = np.ascontiguousarray(planes.T).view(_UINT[size]).reshape(w, planes.shape[1] // w).astype(np.uint64)
    u = np.cumsum(np.cumsum(flat, axis=1, dtype=np.uint64), axis=1, dtype=np.uint64).astype(_UINT[size])
    if base_bits is not None:
        u = u ^ base_bits
    if bits:
        return u
    x = u.view(_FLOAT[size]).T.astype(np.float64)
    return x[:, 0].copy() if width is None else np.ascontiguousarray(x)


def _decode_columns(stored: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The float64 columns of a compact trace's members; a member of the wrong type or shape is refused."""
    bits: dict[str, np.ndarray] = {}
    n = None
    for name, width in COLUMNS.items():
        p = stored[name]
        size = np.dtype(_compact_dtype(name)).itemsize
        w = 1 if width is None else width
        if p.dtype != np.uint8 or p.ndim != 2 or p.shape[0] != size or (n is not None and p.shape[1] != n * w) \
                or p.shape[1] % w:
            want = f"({size}, {'n' if n is None else n * w})"
            raise TraceError(f"trace array {name!r} has shape {p.shape} and type {p.dtype}, expected uint8 {want} "
                             f"(the compact layout of {'one value' if width is None else f'{width} values'} per step"
                             f"{'' if n is None else f', {n} steps'})")
        if n is None:
            n = p.shape[1] // w
        base = COMPACT_XOR.get(name)
        bits[name] = decode_column(p, width, bits[base] if base is not None else None, bits=True)
    out = {}
    for name, width in COLUMNS.items():
        x = bits[name].view(_FLOAT[bits[name].dtype.itemsize]).T.astype(np.float64)
        out[name] = x[:, 0].copy() if width is None else np.ascontiguousarray(x)
    return out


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


__all__ = ["Trace", "TraceError", "COLUMNS", "RECORD", "RECORD_WIDTH", "COMPACT_FORMAT", "column", "euler_rows",
           "encode_column", "decode_column"]
