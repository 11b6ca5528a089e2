"""Spatial algebra and rotations for the Newton-Euler passes (Featherstone's 6-vectors, MuJoCo's layout).

Motion and force vectors are ``(angular; linear)``; the 10-parameter spatial inertia is
MuJoCo's ``cinert``/``crb`` layout.  Each function mirrors the named ``mju_*`` routine; the
rotation vector is the log map of ``SO(3)`` with the branches of
:func:`workbench.plant.tasks.rotvec` (the task-1 orientation error, paper eq. 3).

The small products are ordinary compiled functions, not ``inline="always"``: numba's IR-level
inlining of their nine calls multiplies the compile time of
:func:`~workbench.control.kernels.newton_euler.velocity_products`, while LLVM inlines them
anyway, so the step costs the same and computes the same bits (``benchmarks/step.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from workbench.control.layout import JIT


@njit(**JIT)
def mul_inert(I: np.ndarray, v: np.ndarray, res: np.ndarray) -> None:
    """``res = I v``: MuJoCo's 10-parameter spatial inertia times a motion vector (mju_mulInertVec)."""
    res[0] = I[0] * v[0] + I[3] * v[1] + I[4] * v[2] - I[8] * v[4] + I[7] * v[5]
    res[1] = I[3] * v[0] + I[1] * v[1] + I[5] * v[2] + I[8] * v[3] - I[6] * v[5]
    res[2] = I[4] * v[0] + I[5] * v[1] + I[2] * v[2] - I[7] * v[3] + I[6] * v[4]
    res[3] = I[8] * v[1] - I[7] * v[2] + I[9] * v[3]
    res[4] = I[6] * v[2] - I[8] * v[0] + I[9] * v[4]
    res[5] = I[7] * v[0] - I[6] * v[1] + I[9] * v[5]


@njit(**JIT)
def cross_motion(a: np.ndarray, b: np.ndarray, res: np.ndarray) -> None:
    """``res = a x b`` for motion vectors ``(angular; linear)`` (mju_crossMotion)."""
    res[0] = -a[2] * b[1] + a[1] * b[2]
    res[1] = a[2] * b[0] - a[0] * b[2]
    res[2] = -a[1] * b[0] + a[0] * b[1]
    res[3] = -a[2] * b[4] + a[1] * b[5] - a[5] * b[1] + a[4] * b[2]
    res[4] = a[2] * b[3] - a[0] * b[5] + a[5] * b[0] - a[3] * b[2]
    res[5] = -a[1] * b[3] + a[0] * b[4] - a[4] * b[0] + a[3] * b[1]


@njit(**JIT)
def cross_force(a: np.ndarray, f: np.ndarray, res: np.ndarray) -> None:
    """``res = a x* f``: motion vector ``a`` acting on force vector ``f`` (mju_crossForce)."""
    res[0] = -a[2] * f[1] + a[1] * f[2] - a[5] * f[4] + a[4] * f[5]
    res[1] = a[2] * f[0] - a[0] * f[2] + a[5] * f[3] - a[3] * f[5]
    res[2] = -a[1] * f[0] + a[0] * f[1] - a[4] * f[3] + a[3] * f[4]
    res[3] = -a[2] * f[4] + a[1] * f[5]
    res[4] = a[2] * f[3] - a[0] * f[5]
    res[5] = -a[1] * f[3] + a[0] * f[4]


@njit(**JIT)
def rotvec(R: np.ndarray, out: np.ndarray) -> None:
    """Rotation vector of ``R`` (log map; tasks.rotvec, same branches)."""
    cos = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    cos = min(max(cos, -1.0), 1.0)
    angle = math.acos(cos)
    w0, w1, w2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if angle < 1e-7:
        out[0], out[1], out[2] = 0.5 * w0, 0.5 * w1, 0.5 * w2
        return
    if math.pi - angle < 1e-6:
        k = 0
        if R[1, 1] > R[k, k]:
            k = 1
        if R[2, 2] > R[k, k]:
            k = 2
        a0, a1, a2 = R[0, k], R[1, k], R[2, k]
        if k == 0:
            a0 += 1.0
        elif k == 1:
            a1 += 1.0
        else:
            a2 += 1.0
        n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        out[0], out[1], out[2] = angle * a0 / n, angle * a1 / n, angle * a2 / n
        return
    s = angle / (2.0 * math.sin(angle))
    out[0], out[1], out[2] = s * w0, s * w1, s * w2


__all__ = ["mul_inert", "cross_motion", "cross_force", "rotvec"]
