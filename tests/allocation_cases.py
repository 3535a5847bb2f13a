"""Allocation problems for the tests: random cases in airship-like mixed units, the airship's
own problem at 20 m/s, and the oracles (the WLS cost, scipy's BVLS)."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import lsq_linear

from airship.physics.vehicle import PAPER_DT
from autopilot.control.allocation import AllocationResult

SEED = 20260613
GAMMA = 1e4
N_CASES = 240  # per list below: half 5 x 7, half 5 x 6


# ---------------------------------------------------------------------------------------------
# Random problems with airship-like mixed units.


def random_case(rng: np.random.Generator, n: int, *, raw: bool, kind: int) -> dict:
    """A 5 x n allocation problem in physical units.

    Rows: forces X, Z (typical 1e3-1e6 N) and moments L, M, N (1e5-1e7 N m); columns: thrust
    inputs in N (ranges 1e3-3e6 N) and surfaces in rad. Full-range deflection of an input moves
    a channel by about its typical size, entries are sparse (a surface does not act on every
    axis) so zero columns and rank loss occur. Bounds fold a rate limit around a previous
    input. ``kind``: 0 v = B u0 with u0 strictly inside the bounds (attainable), 1 v = B u0
    with u0 up to 3 ranges out (mostly not attainable), 2 v random. ``raw``: unit weights in
    physical units (badly scaled on purpose); otherwise weights normalised by ranges and
    typical demands with a random factor.
    """
    k = 5
    row = np.concatenate([10 ** rng.uniform(3, 6, 2), 10 ** rng.uniform(5, 7, 3)])
    thrust = np.arange(n) < 2
    if n == 7:
        thrust[6] = True
    span = np.where(thrust, 10 ** rng.uniform(3, 6.5, n), rng.uniform(0.2, 0.9, n))
    gain = rng.standard_normal((k, n)) * (rng.random((k, n)) < 0.7)
    B = gain * row[:, None] / span[None, :]
    umax = span / 2
    u_prev = rng.uniform(-umax, umax)
    window = rng.uniform(0.05, 1.5, n) * span * rng.uniform(0.01, 0.3)
    lo = np.maximum(-umax, u_prev - window)
    hi = np.minimum(umax, u_prev + window)
    if raw:
        W_u, W_v = np.ones(n), np.ones(k)
    else:
        W_u = 2 / span * rng.uniform(0.3, 3, n)
        W_v = 1 / row * rng.uniform(0.3, 3, k)
    u_p = np.zeros(n) if rng.random() < 0.5 else rng.uniform(-umax, umax)
    if kind == 0:
        v = B @ (lo + (hi - lo) * rng.uniform(0.01, 0.99, n))
    elif kind == 1:
        v = B @ rng.uniform(-3 * umax, 3 * umax)
    else:
        v = rng.standard_normal(k) * row
    return dict(B=B, v=v, lo=lo, hi=hi, u_p=u_p, W_u=W_u, W_v=W_v)


def make_cases(seed: int, count: int, *, raw_every: int = 3, kinds=(0, 1, 2)) -> list[dict]:
    rng = np.random.default_rng(seed)
    return [
        random_case(rng, 7 if i % 2 else 6, raw=(i % raw_every == 0), kind=kinds[i % len(kinds)])
        for i in range(count)
    ]


def wls_cost(u, c, gamma=GAMMA) -> float:
    return float(np.sum((c["W_u"] * (u - c["u_p"])) ** 2)
                 + gamma * np.sum((c["W_v"] * (c["B"] @ u - c["v"])) ** 2))


def bvls_wls(c, gamma=GAMMA) -> np.ndarray:
    """The WLS problem stacked as in the brief and solved by scipy's BVLS."""
    sg = math.sqrt(gamma)
    A = np.vstack([sg * c["W_v"][:, None] * c["B"], np.diag(c["W_u"])])
    b = np.concatenate([sg * c["W_v"] * c["v"], c["W_u"] * c["u_p"]])
    x = lsq_linear(A, b, bounds=(c["lo"], c["hi"]), method="bvls", tol=1e-12).x
    return np.clip(x, c["lo"], c["hi"])   # BVLS itself may leave the box by an ulp


def level1(u, c) -> float:
    return float(np.sum((c["W_v"] * (c["B"] @ u - c["v"])) ** 2))


def level2(u, c) -> float:
    return float(np.sum((c["W_u"] * (u - c["u_p"])) ** 2))


def level1_scale(c) -> float:
    """Size of level-1 costs, for an absolute floor on comparisons."""
    C = c["W_v"][:, None] * c["B"]
    reach = np.abs(C) @ np.maximum(np.abs(c["lo"]), np.abs(c["hi"]))
    return float(np.sum((c["W_v"] * c["v"]) ** 2) + np.sum(reach**2))


def solve(fn, c, **kw) -> AllocationResult:
    with np.errstate(all="raise"):
        return fn(c["B"], c["v"], c["lo"], c["hi"], c["u_p"], c["W_u"], c["W_v"], **kw)


def airship_problem(mode: str = "wls"):
    """Profile paper-dt at 20 m/s (docs/spec/vehicle.md §2, docs/spec/dynamics.md §4): B on
    [X, Z, L, M, N] and inputs [T_x, T_z, d_eL, d_eR, d_rU, d_rB, T_d], with normalised
    weights."""
    p = PAPER_DT
    qb = 0.5 * p.rho * 20.0**2
    B = np.array([
        [1, 0, 0, 0, 0, 0, 0],
        [0, 1, qb * p.c_z, qb * p.c_z, 0, 0, 0],
        [0, 0, qb * p.c_l, -qb * p.c_l, qb * p.c_l, -qb * p.c_l, 0],
        [p.d_z, -p.d_x, qb * p.c_m, qb * p.c_m, 0, 0, 0],
        [0, 0, 0, 0, qb * p.c_n, qb * p.c_n, p.d_y],
    ], dtype=float)
    t2 = 2 * p.thrust_max
    umax = np.array([t2, t2, p.surf_max, p.surf_max, p.surf_max, p.surf_max, t2])
    rate = np.array([0.1 * t2, 0.1 * t2] + [p.surf_rate] * 4 + [0.1 * t2])
    # Normalised weights: 2 / (u_max - u_min) per input, 1 / typical demand per channel.
    W_u, W_v = 1.0 / umax, 1.0 / np.array([3e4, 3e4, 3e5, 3e6, 3e6])
    return B, umax, rate, W_u, W_v


def demand(t: float, amp: float) -> np.ndarray:
    """A slowly varying demand [X, Z, L, M, N] (N, N m) that saturates surfaces at amp = 1."""
    return amp * np.array([2e4 * math.sin(0.3 * t), -1e4 * math.cos(0.2 * t),
                           2e5 * math.sin(0.5 * t + 1), 2e6 * math.sin(0.1 * t + 2),
                           1.5e6 * math.cos(0.4 * t)])


