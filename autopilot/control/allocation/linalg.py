"""Small dense solves for the active-set iterations, compiled: LU with partial pivoting (as
LAPACK's dgesv) and Householder least squares, on the leading m columns of a work matrix."""

from __future__ import annotations

import math

from numba import njit

@njit(cache=True)
def back_substitute(A, b, m):
    """Solve the upper-triangular ``A[:m, :m] x = b[:m]`` in place (x in b[:m])."""
    for c in range(m - 1, -1, -1):
        s = b[c]
        for q in range(c + 1, m):
            s -= A[c, q] * b[q]
        b[c] = s / A[c, c]


@njit(cache=True)
def lu_solve(A, b, m):
    """Solve ``A[:m, :m] x = b[:m]`` in place (x in b) by LU with partial pivoting, as
    LAPACK's dgesv; A is overwritten."""
    for c in range(m):
        piv = c
        big = abs(A[c, c])
        for r in range(c + 1, m):
            if abs(A[r, c]) > big:
                big = abs(A[r, c])
                piv = r
        if piv != c:
            for q in range(c, m):
                A[c, q], A[piv, q] = A[piv, q], A[c, q]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, m):
            f = A[r, c] / A[c, c]
            if f != 0.0:
                for q in range(c + 1, m):
                    A[r, q] -= f * A[c, q]
                b[r] -= f * b[c]
    back_substitute(A, b, m)


@njit(cache=True)
def qr_lstsq(A, b, m):
    """Least-squares solution of ``A[:, :m] x = b`` by Householder QR, in place (x in b[:m]);
    A and b are overwritten. A must have full column rank (the stacked WLS matrix has: its
    lower block is diagonal and positive)."""
    rows = A.shape[0]
    for c in range(m):
        s = 0.0
        for r in range(c, rows):
            s += A[r, c] * A[r, c]
        nrm = math.sqrt(s)
        if nrm == 0.0:
            continue
        x0 = A[c, c]
        diag = -nrm if x0 >= 0.0 else nrm
        # Reflector I - beta w w^T with w = a - diag e_c, |w|^2 = 2 nrm (nrm + |x0|).
        A[c, c] = x0 - diag
        beta = 1.0 / (nrm * (nrm + abs(x0)))
        for q in range(c + 1, m):
            t = 0.0
            for r in range(c, rows):
                t += A[r, c] * A[r, q]
            t *= beta
            for r in range(c, rows):
                A[r, q] -= t * A[r, c]
        t = 0.0
        for r in range(c, rows):
            t += A[r, c] * b[r]
        t *= beta
        for r in range(c, rows):
            b[r] -= t * A[r, c]
        A[c, c] = diag
    back_substitute(A, b, m)
