"""Prioritised (sequential least-squares) allocation (docs/spec/allocation.md §9.8).

    u = argmin |W_u (u - u_p)|  over  argmin_{lo <= u <= hi} |W_v (B u - v)|

the gamma -> infinity limit of WLS, run as one active-set method whose inner problem is the
lexicographic least-squares solution on the free inputs (a pseudo-inverse by SVD) and whose
Lagrange multipliers are compared level by level. Whenever v is attainable within the bounds
it returns ``B u = v`` to rounding. Costlier than WLS (one small SVD per iteration) and, on
degenerate problems (multipliers of the secondary level not unique), it may stop at a point
that meets the first priority exactly and the second one only nearly. NumPy around the
compiled start, step and finish of :mod:`active_set`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from autopilot.control.allocation import active_set as A

# Relative singular-value cut-off of the SLS pseudo-inverse (column-scaled).
SLS_RCOND = 1e-12


class _Scaled(NamedTuple):
    """The problem in the coordinates of the method."""

    C: np.ndarray       # W_v B
    c: np.ndarray       # W_v v
    D: np.ndarray       # C in the coordinates w = W_u (u - u_p)
    sc: np.ndarray      # column scaling of D for the SVD
    aC: np.ndarray      # |C|
    ac: np.ndarray      # |c|
    cnorm: np.ndarray   # column norms of C


def _scaled(B, v, W_u, W_v) -> _Scaled:
    C = W_v[:, None] * B
    c = W_v * v
    D = C / W_u
    dn = np.sqrt(np.einsum("ij,ij->j", D, D))
    # Column scaling for the SVD: with inputs in mixed units (N and rad) an unscaled SVD
    # leaves a residual of eps |D| |w| instead of eps sum_i |D_i| |w_i|.
    sc = 1.0 / np.where(dn > 0.0, dn, 1.0)
    return _Scaled(C, c, D, sc, np.abs(C), np.abs(c), np.where(dn > 0.0, dn * W_u, 1.0))


def _direction(p: _Scaled, u, u_p, W_u, idx):
    """The step of the free inputs ``idx`` to the lexicographic minimum, and the SVD pieces
    (Ur, Sr, Vr, s_f) the multipliers need."""
    s_f = p.sc[idx]
    U, S, Vt = np.linalg.svd(p.D[:, idx] * s_f, full_matrices=True)
    r = int(np.count_nonzero(S > SLS_RCOND * S[0])) if S[0] > 0.0 else 0
    Ur, Sr, Vr = U[:, :r], S[:r], Vt[:r]
    w_f = W_u[idx] * (u[idx] - u_p[idx])
    # Lexicographic inner problem in z = w / s: first any minimiser of |D_s z - t| (a step
    # from the current point, driven by the current residual), then the one of least
    # |w| = |s z| along the null space of D_s.
    z = w_f / s_f + Vr.T @ ((Ur.T @ (p.c - p.C @ u)) / Sr)
    if r < idx.size:
        N = Vt[r:].T
        M = s_f[:, None] * N
        try:
            a = np.linalg.solve(M.T @ M, -(M.T @ (s_f * z)))
        except np.linalg.LinAlgError:
            a = np.linalg.lstsq(M, -(s_f * z), rcond=None)[0]
        z = z + N @ a
    return (s_f * z - w_f) / W_u[idx], (Ur, Sr, Vr, s_f)


def _release(p: _Scaled, u, u_p, W_u, ws, held, idx, svd):
    """The held input to release (level 1 multipliers first, then level 2), or -1 when
    optimal; and the gradient the result's working set reports."""
    Ur, Sr, Vr, s_f = svd
    # Level 1: gradient of |C u - c|^2 / 2. Level 2: of |W_u (u - u_p)|^2 / 2 plus C^T y,
    # with y the multiplier the gamma -> infinity limit of WLS picks (y in range(D_F)):
    # w_F + D_F^T y = 0, i.e. D_s^T y = -s w_F.
    w = W_u * (u - u_p)
    g1 = p.C.T @ (p.C @ u - p.c)
    if Sr.size:
        y = -(Ur @ ((Vr @ (s_f * w[idx])) / Sr))
        cond = float(Sr[0] / Sr[-1])
    else:
        y = np.zeros(p.C.shape[0])
        cond = 1.0
    g2 = W_u * w + p.C.T @ y
    tol1 = p.aC.T @ ((A.NOISE_ULPS * A.EPS) * (p.aC @ np.abs(u) + p.ac))
    grad = np.where(np.abs(g1) > tol1, g1, g2)
    tol2 = (A.NOISE_ULPS * A.EPS) * (W_u * np.abs(w) + cond * (p.aC.T @ np.abs(y)))
    wg1 = ws * g1                         # multiplier of level 1 is -wg1
    cand = held & (wg1 > tol1)
    if True in cand.tolist():
        score = np.where(cand, -wg1 / p.cnorm, np.inf)
    else:
        wg2 = ws * g2
        cand = held & (wg1 >= -tol1) & (wg2 > tol2)
        if True not in cand.tolist():
            return -1, grad
        score = np.where(cand, -wg2 / W_u, np.inf)
    return int(score.argmin()), grad


def _sls_core(B, v, lo, hi, u_p, W_u, W_v, u, ws, pinned, max_iter):
    p = _scaled(B, v, W_u, W_v)
    free = ws == 0.0
    tabu = None
    released = -1
    converged = False
    grad = W_u * W_u * (u - u_p)
    no_svd = (np.zeros((B.shape[0], 0)), np.zeros(0), np.zeros((0, 0)), np.zeros(0))
    it = 0
    while it < max_iter:
        it += 1
        idx = free.nonzero()[0]
        svd = no_svd
        if idx.size:
            step, svd = _direction(p, u, u_p, W_u, idx)
            i, alpha = A.step(u, ws, free, idx, idx.size, step, lo, hi)
            if i >= 0:
                if i == released and alpha <= A.ZERO_STEP:
                    if tabu is None:
                        tabu = np.zeros(B.shape[1], dtype=bool)
                    tabu[i] = True          # bounced straight back: rounding, or degenerate
                elif tabu is not None and A.moved(alpha, step, idx, idx.size, lo, hi):
                    tabu = None
                released = -1
                continue
            if tabu is not None and A.moved(1.0, step, idx, idx.size, lo, hi):
                tabu = None
        held = ~free
        if pinned is not None:
            held &= ~pinned
        if tabu is not None:
            held &= ~tabu
        if pinned is None and True not in held.tolist():
            converged = True                  # nothing to release (the unsaturated case)
            break
        released, grad = _release(p, u, u_p, W_u, ws, held, idx, svd)
        if released < 0:
            converged = True
            break
        ws[released] = 0.0
        free[released] = True
    return u, ws, grad, it, converged


def sls(B, v, lo, hi, u_p, W_u, W_v, u0, ws0, max_iter):
    """SLS solve on checked arrays from the start ``u0``, ``ws0`` (None: the middle of the
    box, nothing held); returns the result and the final working set."""
    u = 0.5 * (lo + hi) if u0 is None else np.array(u0)
    ws = np.zeros(lo.shape[0]) if ws0 is None else np.array(ws0)
    pinned = (lo == hi) if A.start(lo, hi, u, ws) else None
    u, ws, grad, it, ok = _sls_core(B, v, lo, hi, u_p, W_u, W_v, u, ws, pinned, max_iter)
    x, active = A.finish(lo, hi, u, ws, grad)
    return A.result(B, v, x, active, it, ok), ws


def solve_sls(
    B: np.ndarray,
    v: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    u_p: np.ndarray | None = None,
    W_u: np.ndarray | None = None,
    W_v: np.ndarray | None = None,
    *,
    u0: np.ndarray | None = None,
    active0: np.ndarray | None = None,
    max_iter: int = 100,
) -> A.AllocationResult:
    """Prioritised (sequential least-squares) allocation, exact whenever v is attainable.

    Returns ``argmin |W_u (u - u_p)|`` over the set ``argmin_{lo <= u <= hi} |W_v (B u - v)|``,
    the gamma -> infinity limit of :func:`solve_wls`. If some ``lo <= u0 <= hi`` has
    ``B u0 = v`` then ``B u = v`` to rounding. Rows with ``W_v = 0`` are ignored.

    Parameters
    ----------
    B : array_like, shape (k, n)
        Control effectiveness.
    v : array_like, shape (k,)
        Demanded virtual control.
    lo, hi : array_like, shape (n,)
        Bounds (rate limits folded in).
    u_p : array_like, shape (n,), optional
        Preferred input (default zeros).
    W_u : array_like, shape (n,), optional
        Input weights of the second priority, > 0 (default ones).
    W_v : array_like, shape (k,), optional
        Channel weights of the first priority, >= 0 (default ones).
    u0, active0 : array_like, shape (n,), optional
        Warm start, as for :func:`solve_wls`.
    max_iter : int
        Bound on active-set iterations.

    Returns
    -------
    AllocationResult

    Raises
    ------
    ValueError
        As :func:`solve_wls`.
    """
    arrays = A.prepare(B, v, lo, hi, u_p, W_u, W_v)
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    u0, ws0 = A.check_start(u0, active0, arrays[0].shape[1])
    return sls(*arrays, u0, ws0, int(max_iter))[0]
