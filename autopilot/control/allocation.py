"""Control allocation (spec section 9) and thrust recovery (spec section 4, paper eq. 11).

Two allocators on the same active-set machinery (Haerkegaard 2002, "Efficient active set
algorithms for solving constrained least squares problems in aircraft control allocation"):

- **WLS** (:func:`solve_wls`, the default of :class:`ActiveSetAllocator`)::

      min |W_u (u - u_p)|^2 + gamma |W_v (B u - v)|^2   subject to  lo <= u <= hi

  solved exactly (to rounding) as a bounded least-squares problem; checked against
  ``scipy.optimize.lsq_linear(method="bvls")``. With a finite gamma it does **not** reach
  ``B u = v`` exactly even when v is attainable: the unsaturated residual is
  ``B u - v = -(I + gamma B W_u^-2 B^T W_v^2)^-1 (v - B u_p)``, of order 1/gamma in normalised
  units: 1e-4 to 1e-2 relative with gamma = 1e4 on the test cases, never 1e-9 (that would need
  gamma near 1e11 and more, squaring into the conditioning). That is the price of the
  one-level problem, and it is why the second mode exists.
- **SLS** (:func:`solve_sls`), the prioritised (sequential) problem::

      u = argmin |W_u (u - u_p)|  over  argmin_{lo <= u <= hi} |W_v (B u - v)|

  It is the gamma -> infinity limit of WLS, run as one active-set method whose inner problem
  is the lexicographic least-squares solution on the free inputs (a pseudo-inverse by SVD) and
  whose Lagrange multipliers are compared level by level. Whenever v is attainable within the
  bounds it returns ``B u = v`` to rounding (tests: 1e-9 relative). Costlier (one small SVD per
  iteration) and, on degenerate problems (multipliers of the secondary level not unique), it may
  stop at a point that meets the first priority exactly and the second one only nearly.

Both keep u inside [lo, hi] exactly: inputs in the working set sit on their bound bit for bit,
free ones are clipped by at most an ulp of rounding. Both accept rank-deficient B and zero
columns (W_u > 0 makes every subproblem well posed); only bad input raises ``ValueError``
(shapes, NaN/inf, lo > hi, non-positive W_u, negative W_v, gamma <= 0).

Numerics of WLS: the free subproblem is solved by the normal equations, one tiny LU solve
(partial pivoting, as LAPACK's dgesv) per iteration, while the proxy max_i H_ii / W_u_i^2 of the
condition number stays below 1e14 (weights normalised by actuator ranges and typical demands,
spec section 9, give about 1e8); beyond it (raw units with a large gamma) by a column-scaled
least-squares solve of the stacked matrix (Householder QR). Multipliers are compared with their
own rounding noise, and an input that bounces straight back to the bound it was released from
is not released again until a real step is taken, so rounding cannot make the method cycle.

The WLS solve (value checks, start, iterations, clip and working set) is one kernel compiled
with numba, as the plant is; SLS shares its compiled start, step and finish around its NumPy
SVD core. Shapes are checked in Python, values in the kernel; on a bad value the Python checks
run again to name it. The machine code is cached in ``__pycache__``: the first solve on a
machine compiles for about 6 s of CPU, later processes load it in about 0.3 s.

Timing (median of 2000 calls, best of 3 runs; AMD EPYC 2 cores, python 3.11, numpy 2.4,
numba 0.68; run to run spread on this VM about +-30 %). Profile paper-dt at 20 m/s, k = 5,
n = 7, normalised weights, a 100 Hz demand sequence with rate-limited boxes, unsaturated / 1.4
inputs saturated on average; every call includes the input checks:

    WLS warm (ActiveSetAllocator, 1.01 iterations)      9 us / 9 us
    WLS cold (solve_wls, 1.02 / 2.4 iterations)         10 us / 10.5 us
    SLS warm (ActiveSetAllocator(mode="sls"))           64 us / 83 us
    SLS cold (solve_sls)                                65 us / 155 us
    WLS warm with unit (raw-unit) weights, LS path      about 10.5 us

Of a warm WLS solve about 1.5 us is compiled work; entering the kernel costs about 1.8 us, and
the shape checks, ``B u - v`` and the result object the rest. Each further WLS iteration costs
about 0.5 us. Inside the autopilot's control cycle (DO-BSMC2, Scenario III, n = 7) a solve takes
about 12 us (median). Cold solves start from the middle of the box with an empty working set
(Haerkegaard's choice): from clip(u_p) they took 9-11 iterations on this sequence, because the
rate limits put u_p outside most surface boxes.

Thrust recovery (:func:`virtual_to_thrust`, :func:`thrust_to_virtual`) maps the virtual inputs
T_x, T_z (and T_d with differential thrust) to port and starboard thrusts and the common tilt mu.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = [
    "AllocationResult",
    "ActiveSetAllocator",
    "PropellerCommand",
    "solve_sls",
    "solve_wls",
    "thrust_to_virtual",
    "virtual_to_thrust",
    "weights_from_ranges",
]

_EPS = float(np.finfo(np.float64).eps)
# Above this proxy of cond(H) (max_i H_ii / W_u_i^2, which bounds the Jacobi-scaled condition
# number up to a factor n) WLS solves its subproblems by least squares instead of the normal
# equations. Measured on random mixed-unit cases: the normal equations match BVLS and the
# least-squares path to 1e-13 in cost up to a proxy of 1e15 and degrade from 1e16.
_NORMAL_EQ_LIMIT = 1e14
# Multipliers within this many ulps of their computed rounding noise count as zero.
_NOISE_ULPS = 64.0
# Relative singular-value cut-off of the SLS pseudo-inverse (column-scaled).
_SLS_RCOND = 1e-12
# A blocked step shorter than this fraction is a "bounce": the input just released hit its own
# bound again. It is then kept out of the release candidates until a real step is taken
# (anti-cycling; only rounding or degeneracy produces it).
_ZERO_STEP = 1e-9


@dataclass(frozen=True)
class AllocationResult:
    """Outcome of one allocation.

    Attributes
    ----------
    u : ndarray, shape (n,)
        Input, always inside [lo, hi] (units of the columns of B: N, rad, ...).
    active : ndarray of int8, shape (n,)
        Final working set: -1 held at ``lo``, +1 held at ``hi``, 0 free (a free input may
        still touch a bound with a zero multiplier).
    residual : ndarray, shape (k,)
        ``B u - v`` (units of the rows of B: N, N m).
    iterations : int
        Active-set iterations (one small linear solve each).
    converged : bool
        True when the optimality conditions hold to rounding; False when ``max_iter`` ran out,
        in which case ``u`` is the best feasible point reached (the cost never increases).
    """

    u: np.ndarray
    active: np.ndarray
    residual: np.ndarray
    iterations: int
    converged: bool


def weights_from_ranges(
    u_min: np.ndarray, u_max: np.ndarray, v_scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Normalising weights (spec section 9): W_u = 2 / (u_max - u_min), W_v = 1 / v_scale.

    Parameters
    ----------
    u_min, u_max : array_like, shape (n,)
        Actuator position limits (not the rate-folded bounds), u_max > u_min.
    v_scale : array_like, shape (k,)
        Typical demand per channel (N, N m), > 0.

    Returns
    -------
    W_u : ndarray, shape (n,)
    W_v : ndarray, shape (k,)
    """
    span = np.asarray(u_max, dtype=float) - np.asarray(u_min, dtype=float)
    scale = np.asarray(v_scale, dtype=float)
    if not (np.all(np.isfinite(span)) and np.all(span > 0.0)):
        raise ValueError("weights_from_ranges: need finite u_max > u_min for every input")
    if not (np.all(np.isfinite(scale)) and np.all(scale > 0.0)):
        raise ValueError("weights_from_ranges: v_scale must be finite and > 0")
    return 2.0 / span, 1.0 / scale


# ---------------------------------------------------------------------------------------------
# Input checks (the only source of exceptions).


def _vector(name: str, x, size: int, what: str, shape_b=None) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (size,):
        of_b = "" if shape_b is None else f" of B {shape_b}"
        raise ValueError(f"{name} has shape {a.shape}, expected ({size},) ({what}{of_b})")
    # The compiled kernels take contiguous writable arrays (one machine-code version).
    return a if a.flags.carray else np.array(a)


def _arrays(B, v, lo, hi, u_p, W_u, W_v):
    """Arrays as float64 with checked shapes, defaults filled in (u_p = 0, W_u = W_v = 1)."""
    B = np.asarray(B, dtype=np.float64)
    if B.ndim != 2 or B.shape[0] < 1 or B.shape[1] < 1:
        raise ValueError(f"B must be a non-empty 2-D array (k, n), got shape {B.shape}")
    if not B.flags.carray:
        B = np.array(B)
    k, n = B.shape
    sb = B.shape
    v = _vector("v", v, k, "rows", sb)
    lo = _vector("lo", lo, n, "columns", sb)
    hi = _vector("hi", hi, n, "columns", sb)
    u_p = np.zeros(n) if u_p is None else _vector("u_p", u_p, n, "columns", sb)
    W_u = np.ones(n) if W_u is None else _vector("W_u", W_u, n, "columns", sb)
    W_v = np.ones(k) if W_v is None else _vector("W_v", W_v, k, "rows", sb)
    return B, v, lo, hi, u_p, W_u, W_v


def _raise_bad_values(B, v, lo, hi, u_p, W_u, W_v, check_weights):
    """Raise the ValueError naming the first bad value (NaN or inf, lo > hi, bad weights);
    the order of the checks is that of the messages. Weights are checked only with
    ``check_weights``."""
    named = [("B", B), ("v", v), ("lo", lo), ("hi", hi), ("u_p", u_p)]
    if check_weights:
        named += [("W_u", W_u), ("W_v", W_v)]
    for name, a in named:
        bad = np.flatnonzero(~np.isfinite(a.ravel()))
        if bad.size:
            raise ValueError(f"{name} contains NaN or inf at flat indices {bad.tolist()}")
    bad = np.flatnonzero(lo > hi)
    if bad.size:
        raise ValueError(
            f"lo > hi at indices {bad.tolist()} (lo={lo[bad].tolist()}, hi={hi[bad].tolist()})"
        )
    if check_weights:
        _check_weights(W_u, W_v)


def _prepare(B, v, lo, hi, u_p, W_u, W_v, check_weights=True):
    """Arrays as float64 with checked shapes and values (the only source of exceptions)."""
    arrays = _arrays(B, v, lo, hi, u_p, W_u, W_v)
    # One compiled scan on the fast path; name the culprit only on failure.
    if _bad_values(*arrays, check_weights):
        _raise_bad_values(*arrays, check_weights)
    return arrays


def _check_weights(W_u, W_v):
    if W_u is not None and not np.all((W_u > 0.0) & np.isfinite(W_u)):
        raise ValueError(f"W_u must be finite and > 0, got {np.asarray(W_u).tolist()}")
    if W_v is not None and not np.all((W_v >= 0.0) & np.isfinite(W_v)):
        raise ValueError(f"W_v must be finite and >= 0, got {np.asarray(W_v).tolist()}")


def _check_start(u0, active0, n):
    """User-given start point and working set, as float64 arrays."""
    if u0 is not None:
        u0 = _vector("u0", u0, n, "columns of B")
        if not np.isfinite(u0).all():
            raise ValueError("u0 contains NaN or inf")
    if active0 is not None:
        a0 = np.asarray(active0)
        if a0.shape != (n,) or not ((a0 == 0) | (a0 == 1) | (a0 == -1)).all():
            raise ValueError(f"active0 must have shape ({n},) with values in {{-1, 0, 1}}")
        active0 = a0.astype(np.float64)
    return u0, active0


def _result(B, v, u, active, iterations, converged) -> AllocationResult:
    """The immutable result, with the residual ``B u - v`` as NumPy computes it."""
    res = B @ u
    res -= v
    u.setflags(write=False)
    active.setflags(write=False)
    res.setflags(write=False)
    return AllocationResult(u=u, active=active, residual=res, iterations=iterations,
                            converged=converged)


# ---------------------------------------------------------------------------------------------
# Compiled active-set machinery: scalar loops over at most k + n rows and n columns, shared by
# WLS (all of it) and SLS (start, step and finish).


@njit(cache=True)
def _bad_values(B, v, lo, hi, u_p, W_u, W_v, check_weights):
    """Whether :func:`_raise_bad_values` raises: NaN or inf, lo > hi, or (with
    ``check_weights``) W_u <= 0 or W_v < 0."""
    k, n = B.shape
    for i in range(k):
        if not math.isfinite(v[i]):
            return True
        for j in range(n):
            if not math.isfinite(B[i, j]):
                return True
    for j in range(n):
        if not (math.isfinite(lo[j]) and math.isfinite(hi[j]) and math.isfinite(u_p[j])):
            return True
        if lo[j] > hi[j]:
            return True
    if check_weights:
        for j in range(n):
            if not (W_u[j] > 0.0 and math.isfinite(W_u[j])):
                return True
        for i in range(k):
            if not (W_v[i] >= 0.0 and math.isfinite(W_v[i])):
                return True
    return False


@njit(cache=True)
def _start(lo, hi, u, ws):
    """Feasible start and a consistent working set (-1/0/+1 as floats), in place in u and ws:
    a warm start is clipped into the new bounds, and an input clipped there is held on that
    bound; a pinned input (lo == hi) is held at lo. Returns whether some input is pinned."""
    any_pinned = False
    for j in range(lo.shape[0]):
        if u[j] < lo[j]:
            ws[j] = -1.0
        if u[j] > hi[j]:
            ws[j] = 1.0
        if lo[j] == hi[j]:
            ws[j] = -1.0
            any_pinned = True
        # Free inputs are inside the bounds here (the others were just made held).
        if ws[j] < 0.0:
            u[j] = lo[j]
        elif ws[j] > 0.0:
            u[j] = hi[j]
    return any_pinned


@njit(cache=True)
def _finish(lo, hi, u, ws, grad):
    """Result arrays: u clipped into the box and the working set as int8."""
    n = lo.shape[0]
    x = np.empty(n)
    active = np.empty(n, dtype=np.int8)
    for j in range(n):
        # The cores keep held inputs on their bound bit for bit and free ones inside after
        # every step; this last clip only guards that invariant.
        x[j] = min(max(u[j], lo[j]), hi[j])
        if lo[j] == hi[j]:
            # A pinned input (lo == hi) reports the bound its gradient pushes against.
            active[j] = 1 if grad[j] < 0.0 else -1
        else:
            active[j] = int(ws[j])
    return x, active


@njit(cache=True)
def _free_indices(free, idx):
    """The free inputs into idx[:m]; returns m."""
    m = 0
    for j in range(free.shape[0]):
        if free[j]:
            idx[m] = j
            m += 1
    return m


@njit(cache=True)
def _moved(alpha, p, idx, m, lo, hi):
    """Whether the step ``alpha p`` of the free inputs ``idx[:m]`` is more than a bounce
    (relative to their box widths)."""
    for t in range(m):
        j = idx[t]
        if abs(alpha * p[t]) > _ZERO_STEP * (hi[j] - lo[j]):
            return True
    return False


@njit(cache=True)
def _step(u, ws, free, idx, m, p, lo, hi):
    """Move the free inputs ``idx[:m]`` along ``p`` as far as the bounds allow.

    Returns the blocking input (now held on its bound) and the step fraction, or (-1, 1.0)
    for a full step."""
    blocker = -1
    best = 1.0
    for t in range(m):
        j = idx[t]
        trial = u[j] + p[t]
        if trial < lo[j] or trial > hi[j]:
            # p[t] != 0 here; the first of the smallest fractions blocks.
            ratio = ((lo[j] - u[j]) if p[t] < 0.0 else (hi[j] - u[j])) / p[t]
            if blocker < 0 or ratio < best:
                best = ratio
                blocker = t
    if blocker < 0:
        for t in range(m):
            u[idx[t]] += p[t]
        return -1, 1.0
    alpha = min(max(best, 0.0), 1.0)
    for t in range(m):
        j = idx[t]
        u[j] = min(max(u[j] + alpha * p[t], lo[j]), hi[j])
    i = idx[blocker]
    if p[blocker] < 0.0:
        ws[i] = -1.0
        u[i] = lo[i]
    else:
        ws[i] = 1.0
        u[i] = hi[i]
    free[i] = False
    return i, alpha


@njit(cache=True)
def _back_substitute(A, b, m):
    """Solve the upper-triangular ``A[:m, :m] x = b[:m]`` in place (x in b[:m])."""
    for c in range(m - 1, -1, -1):
        s = b[c]
        for q in range(c + 1, m):
            s -= A[c, q] * b[q]
        b[c] = s / A[c, c]


@njit(cache=True)
def _lu_solve(A, b, m):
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
    _back_substitute(A, b, m)


@njit(cache=True)
def _qr_lstsq(A, b, m):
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
    _back_substitute(A, b, m)


# ---------------------------------------------------------------------------------------------
# WLS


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
def _wls_gradient(use_ls, H, f, Bs, vs, wu2, u, u_p, t, g):
    """Half the cost gradient into g: ``H u - f`` (normal equations) or, from residuals,
    ``Bs^T (Bs u - vs) + W_u^2 (u - u_p)`` (least-squares path); t is scratch of size k."""
    k, n = Bs.shape
    if use_ls:
        _residual_into(Bs, vs, u, t)
        for j in range(n):
            s = 0.0
            for i in range(k):
                s += Bs[i, j] * t[i]
            g[j] = s + wu2[j] * (u[j] - u_p[j])
    else:
        for j in range(n):
            s = 0.0
            for q in range(n):
                s += H[j, q] * u[q]
            g[j] = s - f[j]


@njit(cache=True)
def _wls_kernel(B, v, lo, hi, u_p, W_u, W_v, check_weights, gamma, u, ws, warm, max_iter):
    """One WLS solve: value checks, start, active-set iterations, result arrays.

    On entry ws holds the start working set and, when ``warm``, u the start point (else the
    middle of the box is used); on exit they hold the final u (clipped) and working set.
    Returns (status, u, active, iterations, converged), status 1 on a bad value (nothing
    else done)."""
    if _bad_values(B, v, lo, hi, u_p, W_u, W_v, check_weights):
        return 1, np.empty(0), np.empty(0, dtype=np.int8), 0, False
    k, n = B.shape
    if not warm:
        for j in range(n):
            u[j] = 0.5 * (lo[j] + hi[j])
    _start(lo, hi, u, ws)
    sg = math.sqrt(gamma)
    Bs = np.empty((k, n))                     # stacked A = [Bs; diag(W_u)], b = [vs; W_u u_p]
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
    hd = np.empty(n)                          # squared column norms of A
    proxy = 0.0
    for j in range(n):
        hd[j] = H[j, j]
        proxy = max(proxy, hd[j] / wu2[j])
    use_ls = proxy > _NORMAL_EQ_LIMIT
    f = np.empty(n)
    if use_ls:
        d = np.empty(n)
        As = np.zeros((k + n, n))             # unit columns
        for j in range(n):
            d[j] = 1.0 / math.sqrt(hd[j])
            for i in range(k):
                As[i, j] = Bs[i, j] * d[j]
            As[k + j, j] = W_u[j] * d[j]
        M = np.empty((k + n, n))
        r = np.empty(k + n)
    else:
        # Normal equations; LU with partial pivoting on this SPD matrix proved as accurate
        # as Jacobi scaling plus LU, and as the least-squares path, up to the limit above.
        d = hd                                # d, As: least-squares path only
        As = H
        for j in range(n):
            s = 0.0
            for i in range(k):
                s += Bs[i, j] * vs[i]
            f[j] = s + wu2[j] * u_p[j]
        M = np.empty((n, n))
        r = np.empty(n)
    t = np.empty(k)
    idx = np.empty(n, dtype=np.int64)
    p = np.empty(n)
    wg = np.empty(n)
    cand = np.zeros(n, dtype=np.bool_)
    free = np.empty(n, dtype=np.bool_)
    for j in range(n):
        free[j] = ws[j] == 0.0
    tabu = np.zeros(n, dtype=np.bool_)
    has_tabu = False
    released = -1
    grad = np.empty(n)
    _wls_gradient(use_ls, H, f, Bs, vs, wu2, u, u_p, t, grad)
    converged = False
    it = 0
    while it < max_iter:
        it += 1
        m = _free_indices(free, idx)
        if m:
            if use_ls:
                _residual_into(Bs, vs, u, r)
                for j in range(n):
                    r[k + j] = W_u[j] * (u[j] - u_p[j])
                for c in range(m):
                    for i in range(k + n):
                        M[i, c] = As[i, idx[c]]
                _qr_lstsq(M, r, m)
                for c in range(m):
                    p[c] = -d[idx[c]] * r[c]
            else:
                for a in range(m):
                    r[a] = -grad[idx[a]]
                    for c in range(m):
                        M[a, c] = H[idx[a], idx[c]]
                _lu_solve(M, r, m)
                for a in range(m):
                    p[a] = r[a]
            i, alpha = _step(u, ws, free, idx, m, p, lo, hi)
            _wls_gradient(use_ls, H, f, Bs, vs, wu2, u, u_p, t, grad)
            if i >= 0:
                if i == released and alpha <= _ZERO_STEP:
                    if not has_tabu:
                        for j in range(n):
                            tabu[j] = False
                        has_tabu = True
                    tabu[i] = True          # rounding made it bounce straight back
                elif has_tabu and _moved(alpha, p, idx, m, lo, hi):
                    has_tabu = False
                released = -1
                continue
            if has_tabu and _moved(1.0, p, idx, m, lo, hi):
                has_tabu = False
        # Held input i has multiplier -ws_i grad_i, >= 0 at the optimum.
        any_cand = False
        for j in range(n):
            wg[j] = ws[j] * grad[j]
            cand[j] = wg[j] > 0.0 and lo[j] != hi[j] and not (has_tabu and tabu[j])
            any_cand = any_cand or cand[j]
        if not any_cand:
            converged = True
            break
        # Only now estimate the rounding noise of the gradient (most calls never get here).
        any_cand = False
        if use_ls:
            for i in range(k):
                s = 0.0
                for j in range(n):
                    s += abs(Bs[i, j]) * abs(u[j])
                t[i] = s + abs(vs[i])
        for j in range(n):
            if not cand[j]:
                continue
            s = 0.0
            if use_ls:
                for i in range(k):
                    s += abs(Bs[i, j]) * t[i]
                noise = s + wu2[j] * (abs(u[j]) + abs(u_p[j]))
            else:
                for q in range(n):
                    s += abs(H[j, q]) * abs(u[q])
                noise = s + abs(f[j])
            cand[j] = wg[j] > (_NOISE_ULPS * _EPS) * noise
            any_cand = any_cand or cand[j]
        if not any_cand:
            converged = True
            break
        # Release the one of largest predicted cost decrease, lam^2 / H_ii.
        released = -1
        best = 0.0
        for j in range(n):
            if cand[j]:
                score = wg[j] / math.sqrt(hd[j])
                if released < 0 or score > best:
                    best = score
                    released = j
        ws[released] = 0.0
        free[released] = True
    x, active = _finish(lo, hi, u, ws, grad)
    for j in range(n):
        u[j] = x[j]
    return 0, x, active, it, converged


def _wls(B, v, lo, hi, u_p, W_u, W_v, check_weights, gamma, u, ws, warm, max_iter):
    """WLS solve on checked shapes; u and ws as for :func:`_wls_kernel` (updated in place)."""
    status, x, active, it, ok = _wls_kernel(B, v, lo, hi, u_p, W_u, W_v, check_weights, gamma,
                                            u, ws, warm, max_iter)
    if status:
        _raise_bad_values(B, v, lo, hi, u_p, W_u, W_v, check_weights)
    return _result(B, v, x, active, it, ok)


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
) -> AllocationResult:
    """Weighted least-squares allocation by the active-set method (spec section 9).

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
        Diagonal input weights, > 0 (default ones; normalise them, see
        :func:`weights_from_ranges`).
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
    arrays = _prepare(B, v, lo, hi, u_p, W_u, W_v)
    if not (math.isfinite(gamma) and gamma > 0.0):
        raise ValueError(f"gamma must be finite and > 0, got {gamma}")
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    n = arrays[0].shape[1]
    u0, ws0 = _check_start(u0, active0, n)
    u = np.empty(n) if u0 is None else u0.copy()
    ws = np.zeros(n) if ws0 is None else ws0
    return _wls(*arrays, False, float(gamma), u, ws, u0 is not None, int(max_iter))


# ---------------------------------------------------------------------------------------------
# SLS: lexicographic (gamma -> infinity) active set.


def _sls_core(B, v, lo, hi, u_p, W_u, W_v, u, ws, pinned, max_iter):
    k, n = B.shape
    C = W_v[:, None] * B
    c = W_v * v
    D = C / W_u                               # C in the coordinates w = W_u (u - u_p)
    dn = np.sqrt(np.einsum("ij,ij->j", D, D))
    # Column scaling for the SVD: with inputs in mixed units (N and rad) an unscaled SVD
    # leaves a residual of eps |D| |w| instead of eps sum_i |D_i| |w_i|.
    sc = 1.0 / np.where(dn > 0.0, dn, 1.0)
    aC = np.abs(C)
    ac = np.abs(c)
    cnorm = np.where(dn > 0.0, dn * W_u, 1.0)   # column norms of C
    free = ws == 0.0
    tabu = None
    released = -1
    converged = False
    grad = W_u * W_u * (u - u_p)
    it = 0
    while it < max_iter:
        it += 1
        idx = free.nonzero()[0]
        if idx.size:
            s_f = sc[idx]
            U, S, Vt = np.linalg.svd(D[:, idx] * s_f, full_matrices=True)
            r = int(np.count_nonzero(S > _SLS_RCOND * S[0])) if S[0] > 0.0 else 0
            Ur, Sr, Vr = U[:, :r], S[:r], Vt[:r]
            w_f = W_u[idx] * (u[idx] - u_p[idx])
            # Lexicographic inner problem in z = w / s: first any minimiser of |D_s z - t|
            # (a step from the current point, driven by the current residual), then the one
            # of least |w| = |s z| along the null space of D_s.
            z = w_f / s_f + Vr.T @ ((Ur.T @ (c - C @ u)) / Sr)
            if r < idx.size:
                N = Vt[r:].T
                M = s_f[:, None] * N
                try:
                    a = np.linalg.solve(M.T @ M, -(M.T @ (s_f * z)))
                except np.linalg.LinAlgError:
                    a = np.linalg.lstsq(M, -(s_f * z), rcond=None)[0]
                z = z + N @ a
            p = (s_f * z - w_f) / W_u[idx]
            i, alpha = _step(u, ws, free, idx, idx.size, p, lo, hi)
            if i >= 0:
                if i == released and alpha <= _ZERO_STEP:
                    if tabu is None:
                        tabu = np.zeros(n, dtype=bool)
                    tabu[i] = True          # bounced straight back: rounding, or degenerate
                elif tabu is not None and _moved(alpha, p, idx, idx.size, lo, hi):
                    tabu = None
                released = -1
                continue
            if tabu is not None and _moved(1.0, p, idx, idx.size, lo, hi):
                tabu = None
        else:
            Ur, Sr, Vr, s_f = np.zeros((k, 0)), np.zeros(0), np.zeros((0, 0)), np.zeros(0)
        held = ~free
        if pinned is not None:
            held &= ~pinned
        if tabu is not None:
            held &= ~tabu
        if pinned is None and True not in held.tolist():
            converged = True                  # nothing to release (the unsaturated case)
            break
        # Level 1: gradient of |C u - c|^2 / 2. Level 2: of |W_u (u - u_p)|^2 / 2 plus C^T y,
        # with y the multiplier the gamma -> infinity limit of WLS picks (y in range(D_F)):
        # w_F + D_F^T y = 0, i.e. D_s^T y = -s w_F.
        w = W_u * (u - u_p)
        g1 = C.T @ (C @ u - c)
        if Sr.size:
            y = -(Ur @ ((Vr @ (s_f * w[idx])) / Sr))
            cond = float(Sr[0] / Sr[-1])
        else:
            y = np.zeros(k)
            cond = 1.0
        g2 = W_u * w + C.T @ y
        tol1 = aC.T @ ((_NOISE_ULPS * _EPS) * (aC @ np.abs(u) + ac))
        grad = np.where(np.abs(g1) > tol1, g1, g2)
        tol2 = (_NOISE_ULPS * _EPS) * (W_u * np.abs(w) + cond * (aC.T @ np.abs(y)))
        wg1 = ws * g1                         # multiplier of level 1 is -wg1
        cand = held & (wg1 > tol1)
        if True in cand.tolist():
            score = np.where(cand, -wg1 / cnorm, np.inf)
        else:
            wg2 = ws * g2
            cand = held & (wg1 >= -tol1) & (wg2 > tol2)
            if True not in cand.tolist():
                converged = True
                break
            score = np.where(cand, -wg2 / W_u, np.inf)
        released = int(score.argmin())
        ws[released] = 0.0
        free[released] = True
    return u, ws, grad, it, converged


def _sls(B, v, lo, hi, u_p, W_u, W_v, u0, ws0, max_iter):
    u = 0.5 * (lo + hi) if u0 is None else np.array(u0)
    ws = np.zeros(lo.shape[0]) if ws0 is None else np.array(ws0)
    pinned = (lo == hi) if _start(lo, hi, u, ws) else None
    u, ws, grad, it, ok = _sls_core(B, v, lo, hi, u_p, W_u, W_v, u, ws, pinned, max_iter)
    x, active = _finish(lo, hi, u, ws, grad)
    return _result(B, v, x, active, it, ok), ws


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
) -> AllocationResult:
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
    arrays = _prepare(B, v, lo, hi, u_p, W_u, W_v)
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    u0, ws0 = _check_start(u0, active0, arrays[0].shape[1])
    return _sls(*arrays, u0, ws0, int(max_iter))[0]


class ActiveSetAllocator:
    """Stateful allocator: warm-starts each solve from the previous solution and working set.

    Parameters
    ----------
    mode : {"wls", "sls"}
        ``"wls"``: :func:`solve_wls`; ``"sls"``: :func:`solve_sls` (exact when attainable).
    gamma : float
        WLS weight of the virtual-control error (ignored by ``"sls"``).
    max_iter : int
        Iteration bound per solve: it sets the worst-case time (about 0.5 us per WLS
        iteration, 30-50 us per SLS iteration, for k = 5, n = 7). On running out the best
        feasible point so far is returned with ``converged=False``.
    W_u, W_v : array_like, optional
        Default weights, shapes (n,) and (k,); a call may override them.
    """

    def __init__(
        self,
        *,
        mode: str = "wls",
        gamma: float = 1e4,
        max_iter: int = 100,
        W_u: np.ndarray | None = None,
        W_v: np.ndarray | None = None,
    ) -> None:
        if mode not in ("wls", "sls"):
            raise ValueError(f"mode must be 'wls' or 'sls', got {mode!r}")
        if not (math.isfinite(gamma) and gamma > 0.0):
            raise ValueError(f"gamma must be finite and > 0, got {gamma}")
        if max_iter < 1:
            raise ValueError(f"max_iter must be >= 1, got {max_iter}")
        self.mode = mode
        self.gamma = float(gamma)
        self.max_iter = int(max_iter)
        self._W_u = None if W_u is None else np.array(W_u, dtype=float)
        self._W_v = None if W_v is None else np.array(W_v, dtype=float)
        _check_weights(self._W_u, self._W_v)
        self._last: AllocationResult | None = None
        # Warm start: previous u and working set (WLS updates them in place).
        self._u: np.ndarray | None = None
        self._ws: np.ndarray | None = None

    @property
    def last(self) -> AllocationResult | None:
        """The previous result (the warm start of the next solve), or None."""
        return self._last

    def reset(self) -> None:
        """Forget the warm start (the next solve starts cold, from the middle of the box)."""
        self._last = None
        self._u = None
        self._ws = None

    def solve(
        self,
        B: np.ndarray,
        v: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        u_p: np.ndarray | None = None,
        W_u: np.ndarray | None = None,
        W_v: np.ndarray | None = None,
    ) -> AllocationResult:
        """Allocate ``v``; same arguments and result as :func:`solve_wls` (shapes (k, n),
        (k,), (n,), (n,), (n,), (n,), (k,)). Warm-starts when the previous solve had the same n.
        """
        # The constructor's weights were checked once; a call's own weights are checked here.
        check = W_u is not None or W_v is not None
        W_u = self._W_u if W_u is None else W_u
        W_v = self._W_v if W_v is None else W_v
        arrays = _arrays(B, v, lo, hi, u_p, W_u, W_v)
        n = arrays[0].shape[1]
        warm = self._u is not None and self._u.shape[0] == n
        if self.mode == "wls":
            # Values are checked inside the compiled solve (before anything is changed).
            u = self._u if warm else np.empty(n)
            ws = self._ws if warm else np.zeros(n)
            res = _wls(*arrays, check, self.gamma, u, ws, warm, self.max_iter)
        else:
            if _bad_values(*arrays, check):
                _raise_bad_values(*arrays, check)
            u0, ws0 = (self._u, self._ws) if warm else (None, None)
            res, ws = _sls(*arrays, u0, ws0, self.max_iter)
            u = res.u
        self._last = res
        self._u = u
        self._ws = ws
        return res

    # Internal entry point for a compiled caller that runs :func:`_wls_kernel` itself (the
    # autopilot's control tick): the same solve as :meth:`solve`, without its Python around it.
    def _wls_start(self, n: int):
        """(W_u, W_v, gamma, max_iter, u, ws, warm) of a WLS solve on n inputs with the
        constructor's weights (checked there): pass them to :func:`_wls_kernel` with
        ``check_weights=False``, then the outcome to :meth:`_wls_finish`."""
        if self.mode != "wls" or self._W_u is None or self._W_v is None:
            raise ValueError("_wls_start: needs mode 'wls' and the constructor's W_u and W_v")
        warm = self._u is not None and self._u.shape[0] == n
        u = self._u if warm else np.empty(n)
        ws = self._ws if warm else np.zeros(n)
        return self._W_u, self._W_v, self.gamma, self.max_iter, u, ws, warm

    def _wls_finish(self, status, B, v, lo, hi, u_p, x, active, iterations, converged, u, ws):
        """Take the outcome of a :meth:`_wls_start` solve as :meth:`solve` does: raise on a
        bad value (nothing changed), else keep the result and the warm start u, ws."""
        if status:
            _raise_bad_values(B, v, lo, hi, u_p, self._W_u, self._W_v, False)
        res = _result(B, v, x, active, iterations, converged)
        self._last = res
        self._u = u
        self._ws = ws
        return res


# ---------------------------------------------------------------------------------------------
# Thrust recovery: spec section 4 and paper eq. (11).


@dataclass(frozen=True)
class PropellerCommand:
    """Physical thrust command, and the virtual inputs it actually produces.

    Attributes
    ----------
    t_p, t_s : float
        Port and starboard propeller thrust, N (negative: reversed), inside [t_min, t_max].
    mu : float
        Common tilt, rad, |mu| <= tilt_max.
    clipped : bool
        True when the demand was not reachable and was projected or clipped.
    t_x, t_z, t_d : float
        Virtual inputs produced by (t_p, t_s, mu), N (feed these back when clipped).
    """

    t_p: float
    t_s: float
    mu: float
    clipped: bool
    t_x: float
    t_z: float
    t_d: float


def thrust_to_virtual(t_p: float, t_s: float, mu: float) -> tuple[float, float, float]:
    """Forward map, spec section 4: (T_p, T_s, mu) -> (T_x, T_z, T_d).

    ``T_x = (T_p + T_s) cos mu``, ``T_z = -(T_p + T_s) sin mu``, ``T_d = (T_p - T_s) cos mu``.
    Thrusts in N, mu in rad; returns N.
    """
    s = t_p + t_s
    cm, sm = math.cos(mu), math.sin(mu)
    return s * cm, -s * sm, (t_p - t_s) * cm


def virtual_to_thrust(
    t_x: float,
    t_z: float,
    t_d: float | None = None,
    *,
    t_min: float,
    t_max: float,
    tilt_max: float = 0.5 * math.pi,
    mu_prev: float = 0.0,
    thrust_eps: float = 1e-6,
) -> PropellerCommand:
    """Inverse of :func:`thrust_to_virtual` with per-propeller limits (paper eq. 11).

    ``mu = atan2(-T_z, T_x)`` and ``T_p + T_s = |(T_x, T_z)|``; when the propellers reverse
    (``t_min < 0``) and ``T_x < 0`` the representation with ``|mu| <= 90 deg`` and negative
    total thrust is used. Without differential thrust (``t_d=None``) ``T_p = T_s``; with it
    ``T_p - T_s = T_d / cos(mu)``.

    Limits: a direction outside the tilt range is projected onto the nearest reachable ray;
    then the total thrust is clipped to [2 t_min, 2 t_max]; then the difference to what both
    propellers can still give. The net force (T_x, T_z) thus has priority over T_d.

    Parameters
    ----------
    t_x, t_z : float
        Virtual thrust along body x and z, N.
    t_d : float or None
        Differential thrust virtual input, N (profiles with differential thrust).
    t_min, t_max : float
        Per-propeller thrust limits, N (t_min < 0 for reversible propellers), t_min <= t_max.
    tilt_max : float
        Tilt limit |mu| <= tilt_max, rad, in [0, pi/2].
    mu_prev : float
        Tilt kept (clipped to the limit) when |(T_x, T_z)| <= thrust_eps, rad.
    thrust_eps : float
        Total thrust below which the direction is undefined, N.

    Returns
    -------
    PropellerCommand
    """
    vals = (t_x, t_z, 0.0 if t_d is None else t_d, t_min, t_max, tilt_max, mu_prev, thrust_eps)
    if not all(math.isfinite(x) for x in vals):
        raise ValueError(f"virtual_to_thrust: non-finite argument in {vals}")
    if t_min > t_max:
        raise ValueError(f"virtual_to_thrust: t_min {t_min} > t_max {t_max}")
    if not 0.0 <= tilt_max <= 0.5 * math.pi:
        raise ValueError(f"virtual_to_thrust: tilt_max {tilt_max} outside [0, pi/2]")
    reversible = t_min < 0.0
    clipped = False
    mag = math.hypot(t_x, t_z)
    if mag <= thrust_eps:
        mu = min(max(mu_prev, -tilt_max), tilt_max)
        s = 0.0
    else:
        sign = -1.0 if (reversible and t_x < 0.0) else 1.0
        mu = math.atan2(-t_z * sign, t_x * sign)
        s = sign * mag
        if abs(mu) > tilt_max:
            # Nearest reachable vector: project onto the rays at +-tilt_max (lines if reversible).
            best = None
            for m in (tilt_max, -tilt_max):
                proj = t_x * math.cos(m) - t_z * math.sin(m)
                if not reversible:
                    proj = max(proj, 0.0)
                if best is None or abs(proj) > abs(best[1]):
                    best = (m, proj)
            mu, s = best
            clipped = True
    if s > 2.0 * t_max or s < 2.0 * t_min:
        s = min(max(s, 2.0 * t_min), 2.0 * t_max)
        clipped = True
    cm = math.cos(mu)
    if t_d is None:
        delta = 0.0
    else:
        if abs(cm) > 1e-12:
            delta = t_d / cm
        else:
            delta = 0.0
            clipped = clipped or t_d != 0.0
        room = max(min(2.0 * t_max - s, s - 2.0 * t_min), 0.0)
        if abs(delta) > room:
            delta = math.copysign(room, delta)
            clipped = True
    t_p = min(max(0.5 * (s + delta), t_min), t_max)
    t_s = min(max(0.5 * (s - delta), t_min), t_max)
    fx, fz, fd = thrust_to_virtual(t_p, t_s, mu)
    return PropellerCommand(t_p=t_p, t_s=t_s, mu=mu, clipped=clipped, t_x=fx, t_z=fz, t_d=fd)
