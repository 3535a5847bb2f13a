"""Weighted least-squares allocation by the active-set method (docs/spec/allocation.md §9.5-9.7).

    min |W_u (u - u_p)|^2 + gamma |W_v (B u - v)|^2   subject to  lo <= u <= hi

solved exactly (to rounding) as a bounded least-squares problem on the stacked matrix
A = [sqrt(gamma) W_v B; W_u], b = [sqrt(gamma) W_v v; W_u u_p]. The free subproblem of each
iteration is solved by the normal equations (one small LU solve) while the proxy
max_i H_ii / W_u_i^2 of the condition number stays below :data:`NORMAL_EQ_LIMIT`, beyond it
by a column-scaled Householder least-squares solve. Multipliers are compared with their own
rounding noise, and an input that bounces straight back to the bound it was released from is
not released again until a real step is taken, so rounding cannot make the method cycle.

:func:`solve_into` is the compiled entry point (the control tick calls it); :func:`solve_wls`
the checked Python one.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from autopilot.control.allocation import active_set as A
from autopilot.control.allocation.linalg import lu_solve, qr_lstsq

# Above this proxy of cond(H) (max_i H_ii / W_u_i^2, which bounds the Jacobi-scaled condition
# number up to a factor n) WLS solves its subproblems by least squares instead of the normal
# equations. Measured on random mixed-unit cases: the normal equations match BVLS and the
# least-squares path to 1e-13 in cost up to a proxy of 1e15 and degrade from 1e16.
NORMAL_EQ_LIMIT = 1e14


class _System(NamedTuple):
    """The stacked problem of one solve and its work arrays."""

    Bs: np.ndarray      # (k, n) sqrt(gamma) W_v B
    vs: np.ndarray      # (k,) sqrt(gamma) W_v v
    wu2: np.ndarray     # (n,) W_u^2
    H: np.ndarray       # (n, n) A^T A
    hd: np.ndarray      # (n,) squared column norms of A
    f: np.ndarray       # (n,) A^T b (normal equations)
    use_ls: bool        # least-squares path
    d: np.ndarray       # (n,) column scaling (least-squares path)
    As: np.ndarray      # (k + n, n) A with unit columns (least-squares path)
    M: np.ndarray       # work matrix of the subproblem
    r: np.ndarray       # work vector of the subproblem
    t: np.ndarray       # (k,) scratch


@njit(cache=True)
def _system(B, v, u_p, W_u, W_v, gamma):
    """The stacked matrices, H, the conditioning proxy and the work arrays."""
    k, n = B.shape
    sg = math.sqrt(gamma)
    Bs = np.empty((k, n))
    vs = np.empty(k)
    for i in range(k):
        sw = sg * W_v[i]
        vs[i] = sw * v[i]
        for j in range(n):
            Bs[i, j] = B[i, j] * sw
    wu2 = np.empty(n)
    for j in range(n):
        wu2[j] = W_u[j] * W_u[j]
    H = np.empty((n, n))
    for a in range(n):
        for c in range(a, n):
            s = 0.0
            for i in range(k):
                s += Bs[i, a] * Bs[i, c]
            H[a, c] = s
            H[c, a] = s
        H[a, a] += wu2[a]
    hd = np.empty(n)
    proxy = 0.0
    for j in range(n):
        hd[j] = H[j, j]
        proxy = max(proxy, hd[j] / wu2[j])
    use_ls = proxy > NORMAL_EQ_LIMIT
    f = np.empty(n)
    if use_ls:
        d = np.empty(n)
        As = np.zeros((k + n, n))
        for j in range(n):
            d[j] = 1.0 / math.sqrt(hd[j])
            for i in range(k):
                As[i, j] = Bs[i, j] * d[j]
            As[k + j, j] = W_u[j] * d[j]
        return _System(Bs, vs, wu2, H, hd, f, True, d, As, np.empty((k + n, n)),
                       np.empty(k + n), np.empty(k))
    # Normal equations; LU with partial pivoting on this SPD matrix proved as accurate as
    # Jacobi scaling plus LU, and as the least-squares path, up to the limit above.
    for j in range(n):
        s = 0.0
        for i in range(k):
            s += Bs[i, j] * vs[i]
        f[j] = s + wu2[j] * u_p[j]
    return _System(Bs, vs, wu2, H, hd, f, False, hd, H, np.empty((n, n)), np.empty(n),
                   np.empty(k))


@njit(cache=True)
def _residual_into(Bs, vs, u, out):
    """``Bs u - vs`` into ``out[:k]`` (the weighted virtual-control residual)."""
    k, n = Bs.shape
    for i in range(k):
        s = 0.0
        for j in range(n):
            s += Bs[i, j] * u[j]
        out[i] = s - vs[i]


@njit(cache=True)
def _gradient(sy, u, u_p, g):
    """Half the cost gradient into g: ``H u - f`` (normal equations) or, from residuals,
    ``Bs^T (Bs u - vs) + W_u^2 (u - u_p)`` (least-squares path)."""
    Bs = sy.Bs
    k, n = Bs.shape
    if sy.use_ls:
        _residual_into(Bs, sy.vs, u, sy.t)
        for j in range(n):
            s = 0.0
            for i in range(k):
                s += Bs[i, j] * sy.t[i]
            g[j] = s + sy.wu2[j] * (u[j] - u_p[j])
    else:
        for j in range(n):
            s = 0.0
            for q in range(n):
                s += sy.H[j, q] * u[q]
            g[j] = s - sy.f[j]


@njit(cache=True)
def _direction(sy, W_u, u, u_p, grad, idx, m, p):
    """The step p[:m] of the free inputs idx[:m] to the minimum of the free subproblem."""
    M, r = sy.M, sy.r
    if sy.use_ls:
        k, n = sy.Bs.shape
        _residual_into(sy.Bs, sy.vs, u, r)
        for j in range(n):
            r[k + j] = W_u[j] * (u[j] - u_p[j])
        for c in range(m):
            for i in range(k + n):
                M[i, c] = sy.As[i, idx[c]]
        qr_lstsq(M, r, m)
        for c in range(m):
            p[c] = -sy.d[idx[c]] * r[c]
    else:
        for a in range(m):
            r[a] = -grad[idx[a]]
            for c in range(m):
                M[a, c] = sy.H[idx[a], idx[c]]
        lu_solve(M, r, m)
        for a in range(m):
            p[a] = r[a]


@njit(cache=True)
def _release(sy, u, u_p, ws, grad, lo, hi, excluded, cand, wg):
    """The held input to release, of largest predicted cost decrease lam^2 / H_ii among those
    whose multiplier -ws_i grad_i is negative beyond its rounding noise; -1: optimal.
    ``excluded`` (bool (n,) or None): inputs kept out (anti-cycling)."""
    Bs = sy.Bs
    k, n = Bs.shape
    any_cand = False
    for j in range(n):
        wg[j] = ws[j] * grad[j]
        cand[j] = wg[j] > 0.0 and lo[j] != hi[j] and not (excluded is not None
                                                          and excluded[j])
        any_cand = any_cand or cand[j]
    if not any_cand:
        return -1
    # Only now estimate the rounding noise of the gradient (most calls never get here).
    t = sy.t
    if sy.use_ls:
        for i in range(k):
            s = 0.0
            for j in range(n):
                s += abs(Bs[i, j]) * abs(u[j])
            t[i] = s + abs(sy.vs[i])
    released = -1
    best = 0.0
    for j in range(n):
        if not cand[j]:
            continue
        s = 0.0
        if sy.use_ls:
            for i in range(k):
                s += abs(Bs[i, j]) * t[i]
            noise = s + sy.wu2[j] * (abs(u[j]) + abs(u_p[j]))
        else:
            for q in range(n):
                s += abs(sy.H[j, q]) * abs(u[q])
            noise = s + abs(sy.f[j])
        if wg[j] > (A.NOISE_ULPS * A.EPS) * noise:
            score = wg[j] / math.sqrt(sy.hd[j])
            if released < 0 or score > best:
                best = score
                released = j
    return released


@njit(cache=True)
def solve_into(B, v, lo, hi, u_p, W_u, W_v, check_weights, gamma, u, ws, warm, max_iter):
    """One WLS solve, compiled: value checks, start, active-set iterations, result arrays.

    On entry ws holds the start working set and, when ``warm``, u the start point (else the
    middle of the box is used); on exit they hold the final u (clipped) and working set.
    Returns (status, u, active, iterations, converged), status 1 on a bad value (nothing
    else done; :func:`active_set.raise_bad_values` names it).
    """
    if A.bad_values(B, v, lo, hi, u_p, W_u, W_v, check_weights):
        return 1, np.empty(0), np.empty(0, dtype=np.int8), 0, False
    n = B.shape[1]
    if not warm:
        for j in range(n):
            u[j] = 0.5 * (lo[j] + hi[j])
    A.start(lo, hi, u, ws)
    sy = _system(B, v, u_p, W_u, W_v, gamma)
    idx = np.empty(n, dtype=np.int64)
    p, wg, grad = np.empty(n), np.empty(n), np.empty(n)
    cand = np.zeros(n, dtype=np.bool_)
    free = np.empty(n, dtype=np.bool_)
    for j in range(n):
        free[j] = ws[j] == 0.0
    tabu = np.zeros(n, dtype=np.bool_)
    has_tabu = False
    released = -1
    _gradient(sy, u, u_p, grad)
    converged = False
    it = 0
    while it < max_iter:
        it += 1
        m = A.free_indices(free, idx)
        if m:
            _direction(sy, W_u, u, u_p, grad, idx, m, p)
            i, alpha = A.step(u, ws, free, idx, m, p, lo, hi)
            _gradient(sy, u, u_p, grad)
            if i >= 0:
                if i == released and alpha <= A.ZERO_STEP:
                    if not has_tabu:
                        tabu[:] = False
                        has_tabu = True
                    tabu[i] = True          # rounding made it bounce straight back
                elif has_tabu and A.moved(alpha, p, idx, m, lo, hi):
                    has_tabu = False
                released = -1
                continue
            if has_tabu and A.moved(1.0, p, idx, m, lo, hi):
                has_tabu = False
        released = _release(sy, u, u_p, ws, grad, lo, hi, tabu if has_tabu else None, cand,
                            wg)
        if released < 0:
            converged = True
            break
        ws[released] = 0.0
        free[released] = True
    x, active = A.finish(lo, hi, u, ws, grad)
    for j in range(n):
        u[j] = x[j]
    return 0, x, active, it, converged


def solve_arrays(B, v, lo, hi, u_p, W_u, W_v, check_weights, gamma, u, ws, warm, max_iter):
    """WLS solve on checked shapes; u and ws as for :func:`solve_into` (updated in place)."""
    status, x, active, it, ok = solve_into(B, v, lo, hi, u_p, W_u, W_v, check_weights, gamma,
                                           u, ws, warm, max_iter)
    if status:
        A.raise_bad_values(B, v, lo, hi, u_p, W_u, W_v, check_weights)
    return A.result(B, v, x, active, it, ok)


def solve_wls(
    B: np.ndarray,
    v: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    u_p: np.ndarray | None = None,
    W_u: np.ndarray | None = None,
    W_v: np.ndarray | None = None,
    *,
    gamma: float = 1e4,
    u0: np.ndarray | None = None,
    active0: np.ndarray | None = None,
    max_iter: int = 100,
) -> A.AllocationResult:
    """Weighted least-squares allocation by the active-set method (docs/spec/allocation.md §9.5).

    Minimises ``|W_u (u - u_p)|^2 + gamma |W_v (B u - v)|^2`` subject to ``lo <= u <= hi``.

    Parameters
    ----------
    B : array_like, shape (k, n)
        Control effectiveness, virtual channel per row (N or N m per input unit).
    v : array_like, shape (k,)
        Demanded virtual control (N, N m).
    lo, hi : array_like, shape (n,)
        Bounds with rate limits already folded in: ``lo = max(u_min, u_prev - rate dt)``.
    u_p : array_like, shape (n,), optional
        Preferred input (default zeros).
    W_u : array_like, shape (n,), optional
        Diagonal input weights, > 0 (default ones; normalise them by the actuator ranges,
        docs/spec/allocation.md §9.4).
    W_v : array_like, shape (k,), optional
        Diagonal channel weights, >= 0 (default ones).
    gamma : float
        Weight of the virtual-control error, > 0.
    u0 : array_like, shape (n,), optional
        Start point (clipped into the bounds). Default: the middle of the box with an
        empty working set (Haerkegaard's choice; far fewer iterations than ``clip(u_p)``
        when rate limits put ``u_p`` outside the box).
    active0 : array_like of {-1, 0, 1}, shape (n,), optional
        Start working set (-1 at lo, +1 at hi), e.g. the previous ``result.active``.
    max_iter : int
        Bound on active-set iterations; when it runs out the best point so far is returned
        with ``converged=False``.

    Returns
    -------
    AllocationResult

    Raises
    ------
    ValueError
        On a shape mismatch, NaN or inf anywhere, lo > hi, W_u <= 0, W_v < 0 or gamma <= 0.
    """
    arrays = A.prepare(B, v, lo, hi, u_p, W_u, W_v)
    if not (math.isfinite(gamma) and gamma > 0.0):
        raise ValueError(f"gamma must be finite and > 0, got {gamma}")
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    n = arrays[0].shape[1]
    u0, ws0 = A.check_start(u0, active0, n)
    u = np.empty(n) if u0 is None else u0.copy()
    ws = np.zeros(n) if ws0 is None else ws0
    return solve_arrays(*arrays, False, float(gamma), u, ws, u0 is not None, int(max_iter))
