"""The active-set machinery WLS and SLS share (Haerkegaard 2002; docs/spec/allocation.md §9.6).

The result type, the input checks (the only source of exceptions) and the compiled pieces of
one active-set iteration: the feasible start and working set, the step along a direction up
to the first bound, the result arrays, the anti-cycling test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

EPS = float(np.finfo(np.float64).eps)
# Multipliers within this many ulps of their computed rounding noise count as zero.
NOISE_ULPS = 64.0
# A blocked step shorter than this fraction is a "bounce": the input just released hit its own
# bound again. It is then kept out of the release candidates until a real step is taken
# (anti-cycling; only rounding or degeneracy produces it).
ZERO_STEP = 1e-9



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



# ---------------------------------------------------------------------------------------------
# Input checks (the only source of exceptions).


def _vector(name: str, x, size: int, what: str, shape_b=None) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (size,):
        of_b = "" if shape_b is None else f" of B {shape_b}"
        raise ValueError(f"{name} has shape {a.shape}, expected ({size},) ({what}{of_b})")
    # The compiled kernels take contiguous writable arrays (one machine-code version).
    return a if a.flags.carray else np.array(a)


def as_arrays(B, v, lo, hi, u_p, W_u, W_v):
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


def raise_bad_values(B, v, lo, hi, u_p, W_u, W_v, check_weights):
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
        validate_weights(W_u, W_v)


def prepare(B, v, lo, hi, u_p, W_u, W_v, check_weights=True):
    """Arrays as float64 with checked shapes and values (the only source of exceptions)."""
    arrays = as_arrays(B, v, lo, hi, u_p, W_u, W_v)
    # One compiled scan on the fast path; name the culprit only on failure.
    if bad_values(*arrays, check_weights):
        raise_bad_values(*arrays, check_weights)
    return arrays


def validate_weights(W_u, W_v):
    if W_u is not None and not np.all((W_u > 0.0) & np.isfinite(W_u)):
        raise ValueError(f"W_u must be finite and > 0, got {np.asarray(W_u).tolist()}")
    if W_v is not None and not np.all((W_v >= 0.0) & np.isfinite(W_v)):
        raise ValueError(f"W_v must be finite and >= 0, got {np.asarray(W_v).tolist()}")


def check_start(u0, active0, n):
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


def result(B, v, u, active, iterations, converged) -> AllocationResult:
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
def bad_values(B, v, lo, hi, u_p, W_u, W_v, check_weights):
    """Whether :func:`raise_bad_values` raises: NaN or inf, lo > hi, or (with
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
def start(lo, hi, u, ws):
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
def finish(lo, hi, u, ws, grad):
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
def free_indices(free, idx):
    """The free inputs into idx[:m]; returns m."""
    m = 0
    for j in range(free.shape[0]):
        if free[j]:
            idx[m] = j
            m += 1
    return m


@njit(cache=True)
def moved(alpha, p, idx, m, lo, hi):
    """Whether the step ``alpha p`` of the free inputs ``idx[:m]`` is more than a bounce
    (relative to their box widths)."""
    for t in range(m):
        j = idx[t]
        if abs(alpha * p[t]) > ZERO_STEP * (hi[j] - lo[j]):
            return True
    return False


@njit(cache=True)
def step(u, ws, free, idx, m, p, lo, hi):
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
