"""Dense linear algebra of the hierarchy: Cholesky factors, solves, Gram inverses, LU, ``sigma_max``.

Small dense kernels on the leading blocks of preallocated workspaces (n = 10).  Cholesky
factors store the reciprocal of their diagonal, so the solves multiply instead of divide.
``sigma_max`` is Newton's method on ``det(lam I - A^T A)`` from above with an inverse-iteration
lower bound (Golub & Van Loan, *Matrix Computations*, ch. 8; the bracket is derived in
``docs/compiled_controller.md``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from workbench.control.layout import JIT

_NEWTON_MAXIT = 200


@njit(**JIT)
def cholesky(A: np.ndarray, n: int, L: np.ndarray) -> bool:
    """``A = L L^T`` (lower ``L``, leading ``n x n`` blocks); False if ``A`` is not positive definite.

    The diagonal of ``L`` is stored as its reciprocal (the solves multiply instead of divide).
    """
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        inv = 1.0 / d
        L[j, j] = inv
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    return True


@njit(**JIT)
def solve_rows(L: np.ndarray, n: int, B: np.ndarray, r0: int, m: int, X: np.ndarray,
               forward_only: bool) -> None:
    """``X[r] = L^-1 B[r]`` (or ``(L L^T)^-1 B[r]``) for the rows ``r0 .. r0 + m - 1``."""
    for r in range(r0, r0 + m):
        b = B[r]
        x = X[r]
        for i in range(n):
            s = b[i]
            for k in range(i):
                s -= L[i, k] * x[k]
            x[i] = s * L[i, i]
        if not forward_only:
            for i in range(n - 1, -1, -1):
                s = x[i]
                for k in range(i + 1, n):
                    s -= L[k, i] * x[k]
                x[i] = s * L[i, i]


@njit(**JIT)
def back_rows(L: np.ndarray, n: int, X: np.ndarray, r0: int, m: int) -> None:
    """``X[r] = L^-T X[r]`` in place for the rows ``r0 .. r0 + m - 1``."""
    for r in range(r0, r0 + m):
        x = X[r]
        for i in range(n - 1, -1, -1):
            s = x[i]
            for k in range(i + 1, n):
                s -= L[k, i] * x[k]
            x[i] = s * L[i, i]


@njit(**JIT)
def solve_vec(L: np.ndarray, n: int, b: np.ndarray, x: np.ndarray) -> None:
    """``x = (L L^T)^-1 b``."""
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s * L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s * L[i, i]


@njit(**JIT)
def gram_inverse(W: np.ndarray, r0: int, m: int, n: int, S: np.ndarray, Ls: np.ndarray, Out: np.ndarray) -> bool:
    """``Out = (W_r W_r^T)^-1`` for the rows ``W[r0:r0+m]`` (an ``m x m`` SPD inverse); False if singular."""
    for a in range(m):
        for b in range(a + 1):
            s = 0.0
            for i in range(n):
                s += W[r0 + a, i] * W[r0 + b, i]
            S[a, b] = s
            S[b, a] = s
    if not cholesky(S, m, Ls):
        return False
    # inverse from the factor: columns of (Ls Ls^T)^-1
    for c in range(m):
        for i in range(m):  # forward: Ls y = e_c
            s = 1.0 if i == c else 0.0
            for k in range(i):
                s -= Ls[i, k] * Out[k, c]
            Out[i, c] = s * Ls[i, i]
        for i in range(m - 1, -1, -1):
            s = Out[i, c]
            for k in range(i + 1, m):
                s -= Ls[k, i] * Out[k, c]
            Out[i, c] = s * Ls[i, i]
    for a in range(m):
        for b in range(a + 1, m):
            s = 0.5 * (Out[a, b] + Out[b, a])
            Out[a, b] = s
            Out[b, a] = s
    return True


@njit(**JIT)
def lu_inverse(A: np.ndarray, n: int, W: np.ndarray, out: np.ndarray) -> bool:
    """``A^-1`` by Gauss-Jordan elimination with partial pivoting; False if singular."""
    for i in range(n):
        for j in range(n):
            W[i, j] = A[i, j]
            out[i, j] = 1.0 if i == j else 0.0
    for c in range(n):
        p = c
        best = abs(W[c, c])
        for r in range(c + 1, n):
            if abs(W[r, c]) > best:
                best = abs(W[r, c])
                p = r
        if not best > 0.0:
            return False
        if p != c:
            for j in range(n):
                W[c, j], W[p, j] = W[p, j], W[c, j]
                out[c, j], out[p, j] = out[p, j], out[c, j]
        piv = 1.0 / W[c, c]
        for j in range(n):
            W[c, j] *= piv
            out[c, j] *= piv
        for r in range(n):
            if r != c:
                f = W[r, c]
                if f != 0.0:
                    for j in range(n):
                        W[r, j] -= f * W[c, j]
                        out[r, j] -= f * out[c, j]
    return True


@njit(**JIT)
def _shifted_cholesky(G: np.ndarray, lam: float, n: int, L: np.ndarray) -> bool:
    """Cholesky factor of ``lam I - G`` (reciprocal diagonal); False unless it is positive definite,
    i.e. unless ``lam`` exceeds the largest eigenvalue of the symmetric ``G``."""
    for j in range(n):
        s = lam - G[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        inv = 1.0 / math.sqrt(s)
        L[j, j] = inv
        for i in range(j + 1, n):
            t = -G[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    return True


@njit(**JIT)
def _trace_inverse(L: np.ndarray, n: int, y: np.ndarray) -> float:
    """``tr((L L^T)^-1) = ||L^-1||_F^2`` from a factor with reciprocal diagonal."""
    total = 0.0
    for c in range(n):
        y[c] = L[c, c]
        total += y[c] * y[c]
        for i in range(c + 1, n):
            s = 0.0
            for k in range(c, i):
                s -= L[i, k] * y[k]
            y[i] = s * L[i, i]
            total += y[i] * y[i]
    return total


@njit(**JIT)
def sigma_max(A: np.ndarray, n: int, G: np.ndarray, L: np.ndarray, y: np.ndarray,
              warm: np.ndarray) -> tuple[float, bool]:
    """Largest singular value of ``A`` (bracketed to 1e-9 relative, ~1e-14 typical), warm-started.

    ``lam_max(G)``, ``G = A^T A``, is bracketed: ``lam I - G`` is positive definite (its
    Cholesky factor exists) exactly while ``lam > lam_max``; from there a Newton step on
    ``det(lam I - G)``, ``lam - 1 / tr((lam I - G)^-1)``, stays above ``lam_max`` (an upper
    bound), and the Rayleigh quotient of one inverse-iteration step ``(lam I - G)^-1 u`` from the
    previous eigenvector ``u`` is a lower bound, returned once the bracket is 1e-9 wide.  The
    start is the linear extrapolation of the previous two values raised by a margin until the
    factor exists (or the trace bound).  ``warm = (lam_k-1, lam_k-2, u)`` is
    updated; returns ``(sigma, converged)``.
    """
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(n):
                s += A[k, i] * A[k, j]
            G[i, j] = s
            G[j, i] = s
    tr = 0.0
    for i in range(n):
        tr += G[i, i]
    if not (tr >= 0.0 and tr < math.inf):
        return math.nan, False
    if tr == 0.0:
        return 0.0, True
    ub = tr * (1.0 + 1e-12)  # >= lam_max (G is positive semi-definite)
    guess = 2.0 * warm[0] - warm[1] if warm[1] > 0.0 else warm[0]
    margin = 1e-7
    lam = guess * (1.0 + margin) if guess > 0.0 else ub
    lam = min(lam, ub)
    while not _shifted_cholesky(G, lam, n, L):
        if lam >= ub:
            return math.nan, False
        margin *= 100.0
        lam = min(guess * (1.0 + margin), ub)
    u = warm[2:2 + n]
    nu = 0.0
    for i in range(n):
        nu += u[i] * u[i]
    if not (nu > 0.0 and nu < math.inf):
        for i in range(n):
            u[i] = 1.0
    for _ in range(_NEWTON_MAXIT):
        upper = lam - 1.0 / _trace_inverse(L, n, y)
        for i in range(n):  # y = (lam I - G)^-1 u (reciprocal diagonal in L)
            s = u[i]
            for k in range(i):
                s -= L[i, k] * y[k]
            y[i] = s * L[i, i]
        for i in range(n - 1, -1, -1):
            s = y[i]
            for k in range(i + 1, n):
                s -= L[k, i] * y[k]
            y[i] = s * L[i, i]
        ny = 0.0
        for i in range(n):
            ny += y[i] * y[i]
        if not (ny > 0.0 and ny < math.inf):
            return math.nan, False
        inv = 1.0 / math.sqrt(ny)
        for i in range(n):
            u[i] = y[i] * inv
        lower = 0.0
        for i in range(n):
            s = 0.0
            for k in range(n):
                s += G[i, k] * u[k]
            lower += u[i] * s
        if upper - lower <= 1e-9 * upper or not _shifted_cholesky(G, upper, n, L):
            # bracketed to 1e-9 (the Rayleigh quotient, after an inverse-iteration step from a
            # nearby vector, is typically exact to rounding), or lam I - G is no longer
            # numerically definite at the upper bound (within rounding of lam_max)
            value = max(lower, 0.0) if upper - lower <= 1e-9 * upper else upper
            warm[1] = warm[0]
            warm[0] = value
            return math.sqrt(value), True
        lam = upper
    return math.sqrt(lam), False


__all__ = ["cholesky", "solve_rows", "back_rows", "solve_vec", "gram_inverse", "lu_inverse", "sigma_max"]
