"""Tests of autopilot.control.allocation: active-set WLS and SLS allocation (spec section 9) and thrust
recovery (spec section 4, paper eq. 11).

Oracles, in order: closed forms (the unsaturated WLS residual, thrust round trips),
cross-implementation agreement (``scipy.optimize.lsq_linear(method="bvls")`` for WLS and for
the first level of SLS, brute-force enumeration of active sets for the second level of SLS),
invariants (bounds never violated, warm start = cold start), and bad input.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from airship.physics.constants import DEG
from airship.physics.vehicle import PAPER_DT
from autopilot.control.allocation import (
    ActiveSetAllocator,
    AllocationResult,
    solve_sls,
    solve_wls,
    thrust_to_virtual,
    virtual_to_thrust,
    weights_from_ranges,
)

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


@pytest.fixture(scope="module")
def cases() -> list[dict]:
    return make_cases(SEED, N_CASES)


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
    """Profile paper-dt at 20 m/s (spec sections 2 and 4): B on [X, Z, L, M, N] and inputs
    [T_x, T_z, d_eL, d_eR, d_rU, d_rB, T_d], with normalised weights."""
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
    W_u, W_v = weights_from_ranges(-umax, umax, np.array([3e4, 3e4, 3e5, 3e6, 3e6]))
    return B, umax, rate, W_u, W_v


def demand(t: float, amp: float) -> np.ndarray:
    """A slowly varying demand [X, Z, L, M, N] (N, N m) that saturates surfaces at amp = 1."""
    return amp * np.array([2e4 * math.sin(0.3 * t), -1e4 * math.cos(0.2 * t),
                           2e5 * math.sin(0.5 * t + 1), 2e6 * math.sin(0.1 * t + 2),
                           1.5e6 * math.cos(0.4 * t)])


# ---------------------------------------------------------------------------------------------
# WLS


def test_cases_exercise_saturation_and_infeasibility(cases):
    """The random set is not trivial: many solutions saturate, many v are unattainable."""
    saturated = sum(np.count_nonzero(solve(solve_wls, c).active) > 0 for c in cases)
    unattainable = 0
    for c in cases:
        C = c["W_v"][:, None] * c["B"]
        x = lsq_linear(C, c["W_v"] * c["v"], bounds=(c["lo"], c["hi"]), method="bvls").x
        unattainable += level1(x, c) > 1e-12 * level1_scale(c)
    assert saturated > 0.5 * len(cases)
    assert unattainable > 0.3 * len(cases)


def test_wls_matches_bvls_cost(cases):
    worst = -np.inf
    for c in cases:
        res = solve(solve_wls, c, gamma=GAMMA)
        ours, ref = wls_cost(res.u, c), wls_cost(bvls_wls(c), c)
        rel = (ours - ref) / max(ref, 1e-300)
        worst = max(worst, rel)
        assert rel <= 1e-9, (rel, res)
        assert res.converged
    assert worst > -1.0   # the loop ran


def test_wls_and_sls_never_leave_the_bounds(cases):
    for c in cases:
        for res in (solve(solve_wls, c), solve(solve_sls, c)):
            u = res.u
            assert np.all(u >= c["lo"]) and np.all(u <= c["hi"])
            # Held inputs sit on their bound bit for bit.
            assert np.array_equal(u[res.active < 0], c["lo"][res.active < 0])
            assert np.array_equal(u[res.active > 0], c["hi"][res.active > 0])
            np.testing.assert_array_equal(res.residual, c["B"] @ u - c["v"])


def test_wls_unsaturated_residual_is_the_closed_form_not_zero():
    """With no bound active, B u - v = -(I + gamma B W_u^-2 B^T W_v^2)^-1 (v - B u_p): WLS does
    not reach B u = v (why SLS exists), and the residual shrinks as 1/gamma."""
    B, umax, _, W_u, W_v = airship_problem()
    v = np.array([1e3, -2e3, 1e4, 5e4, -3e4])
    u_p = np.zeros(7)
    rel = []
    for gamma in (1e4, 1e6):
        with np.errstate(all="raise"):
            res = solve_wls(B, v, -umax, umax, u_p, W_u, W_v, gamma=gamma)
        assert not res.active.any()
        M = B @ np.diag(W_u**-2) @ B.T @ np.diag(W_v**2)
        expected = -np.linalg.solve(np.eye(5) + gamma * M, v - B @ u_p)
        np.testing.assert_allclose(res.residual, expected, rtol=1e-7,
                                   atol=1e-9 * np.linalg.norm(v))
        rel.append(np.linalg.norm(res.residual) / np.linalg.norm(v))
    assert rel[0] > 1e-5          # far from the 1e-9 of the exact mode
    assert 50 < rel[0] / rel[1] < 200


def test_wls_degenerate_B_does_not_raise():
    rng = np.random.default_rng(SEED + 1)
    lo, hi = -np.ones(6), np.ones(6)
    base = rng.standard_normal((5, 6))
    dup = base.copy()
    dup[:, 3] = dup[:, 2]                     # two identical effectors
    zero_col = base.copy()
    zero_col[:, 4] = 0.0                      # an effector with no effect
    rank2 = rng.standard_normal((5, 2)) @ rng.standard_normal((2, 6))
    tall = rng.standard_normal((8, 3))        # more channels than inputs
    for B in (dup, zero_col, rank2, np.zeros((5, 6)), tall):
        n = B.shape[1]
        c = dict(B=B, v=3 * rng.standard_normal(B.shape[0]), lo=lo[:n], hi=hi[:n],
                 u_p=np.zeros(n), W_u=np.ones(n), W_v=np.ones(B.shape[0]))
        for fn in (solve_wls, solve_sls):
            res = solve(fn, c)
            assert res.converged
            assert np.all(res.u >= c["lo"]) and np.all(res.u <= c["hi"])
        res = solve(solve_wls, c)
        ref = wls_cost(bvls_wls(c), c)
        assert wls_cost(res.u, c) <= ref * (1 + 1e-9) + 1e-300


def test_pinned_inputs_lo_equals_hi():
    """lo == hi (rate limit collapsed, or a failed actuator): the input stays there and the
    rest solve the reduced problem (checked against BVLS on that problem)."""
    c = make_cases(SEED + 2, 1, raw_every=10**9)[0]
    lo, hi = c["lo"].copy(), c["hi"].copy()
    lo[2] = hi[2] = 0.5 * (c["lo"][2] + c["hi"][2])
    keep = np.arange(lo.size) != 2
    for fn in (solve_wls, solve_sls):
        res = solve(fn, dict(c, lo=lo, hi=hi))
        assert res.u[2] == lo[2] and res.active[2] != 0 and res.converged
    res = solve(solve_wls, dict(c, lo=lo, hi=hi))
    reduced = dict(B=c["B"][:, keep], v=c["v"] - c["B"][:, 2] * lo[2], lo=lo[keep],
                   hi=hi[keep], u_p=c["u_p"][keep], W_u=c["W_u"][keep], W_v=c["W_v"])
    ref = wls_cost(bvls_wls(reduced), reduced)
    assert wls_cost(res.u[keep], reduced) <= ref * (1 + 1e-9)


def test_max_iter_bounds_the_work_and_keeps_feasibility(cases):
    hard = max(cases, key=lambda c: solve(solve_wls, c).iterations)
    full = solve(solve_wls, hard)
    assert full.iterations >= 4
    start = 0.5 * (hard["lo"] + hard["hi"])      # the cold start
    res = solve(solve_wls, hard, max_iter=2)
    assert res.iterations == 2 and not res.converged
    assert np.all(res.u >= hard["lo"]) and np.all(res.u <= hard["hi"])
    assert wls_cost(full.u, hard) <= wls_cost(res.u, hard) <= wls_cost(start, hard)


# ---------------------------------------------------------------------------------------------
# SLS


def test_sls_exact_when_attainable():
    """v = B u0 with u0 strictly inside the bounds: B u = v to 1e-9 relative, with normalised
    and with raw (badly scaled) weights, for 5 x 7 and 5 x 6."""
    attainable = make_cases(SEED + 3, N_CASES, raw_every=2, kinds=(0,))
    # Plus the airship's own B with unit weights (N and rad mixed) and rate-limited boxes.
    B, umax, rate, _, _ = airship_problem()
    rng = np.random.default_rng(SEED + 7)
    for i in range(60):
        u_prev = rng.uniform(-umax, umax)
        lo = np.maximum(-umax, u_prev - rate * rng.uniform(0.01, 1.0))
        hi = np.minimum(umax, u_prev + rate * rng.uniform(0.01, 1.0))
        v = B @ (lo + (hi - lo) * rng.uniform(0.01, 0.99, 7))
        u_p = rng.uniform(-umax, umax) if i % 2 else np.zeros(7)
        attainable.append(dict(B=B, v=v, lo=lo, hi=hi, u_p=u_p, W_u=None, W_v=None))
    # Plus columns spread over 1 to 1e8 (N beside rad per N m) with unit weights: an
    # unscaled pseudo-inverse loses B u = v here in about one case in ten.
    for _ in range(200):
        scale = np.where(rng.random(7) < 0.5, 1.0, 10 ** rng.uniform(4, 8, 7))
        B = rng.standard_normal((5, 7)) * scale
        span = 1e6 / scale * rng.uniform(0.5, 2, 7)
        v = B @ rng.uniform(-0.9 * span, 0.9 * span)
        attainable.append(dict(B=B, v=v, lo=-span, hi=span, u_p=None, W_u=None, W_v=None))
    for c in attainable:
        res = solve(solve_sls, c)
        assert res.converged
        err = np.linalg.norm(c["B"] @ res.u - c["v"])
        assert err <= 1e-9 * max(1.0, float(np.linalg.norm(c["v"]))), err


def test_sls_first_priority_matches_bvls(cases):
    """min |W_v (B u - v)| within the bounds: the same optimum as BVLS (ours not worse)."""
    for c in cases:
        res = solve(solve_sls, c)
        C = c["W_v"][:, None] * c["B"]
        norms = np.linalg.norm(C, axis=0)
        norms[norms == 0] = 1.0
        # BVLS on column-scaled variables (it is unreliable on the raw mixed units).
        x = lsq_linear(C / norms, c["W_v"] * c["v"], bounds=(c["lo"] * norms, c["hi"] * norms),
                       method="bvls", tol=1e-14).x / norms
        ref = level1(np.clip(x, c["lo"], c["hi"]), c)
        assert level1(res.u, c) <= ref * (1 + 1e-9) + 1e-20 * level1_scale(c)


def sls_oracle(c) -> tuple[float, float]:
    """(level 1, level 2) of the SLS optimum by enumerating every active set (3^n patterns).

    For each pattern the held inputs sit on their bound and the free ones take the
    lexicographic solution of the unbounded problem (minimum-norm least squares in
    w = W_u (u - u_p)); the optimum is the best feasible candidate."""
    B, v, lo, hi, u_p, W_u, W_v = (c[k] for k in ("B", "v", "lo", "hi", "u_p", "W_u", "W_v"))
    C, cv = W_v[:, None] * B, W_v * v
    D = C / W_u
    tol = 1e-10 * (hi - lo)
    found = []
    for pattern in itertools.product((-1, 0, 1), repeat=B.shape[1]):
        pat = np.array(pattern)
        u = np.where(pat < 0, lo, np.where(pat > 0, hi, u_p))
        F = pat == 0
        if F.any():
            t = cv - C @ u
            u[F] = u_p[F] + np.linalg.lstsq(D[:, F], t, rcond=1e-12)[0] / W_u[F]
            if np.any(u[F] < lo[F] - tol[F]) or np.any(u[F] > hi[F] + tol[F]):
                continue
            u = np.clip(u, lo, hi)
        found.append((level1(u, c), level2(u, c)))
    f1 = np.array([a for a, _ in found])
    f2 = np.array([b for _, b in found])
    best1 = f1.min()
    near = f1 <= best1 * (1 + 1e-8) + 1e-16 * level1_scale(c)
    return best1, f2[near].min()


def test_sls_second_priority_matches_enumeration():
    for c in make_cases(SEED + 4, 40, raw_every=10**9):
        res = solve(solve_sls, c)
        f1, f2 = sls_oracle(c)
        assert level1(res.u, c) <= f1 * (1 + 1e-8) + 1e-16 * level1_scale(c)
        assert level2(res.u, c) <= f2 * (1 + 1e-9), (level2(res.u, c), f2)


def test_wls_tends_to_sls_as_gamma_grows():
    """SLS is the gamma -> infinity limit of WLS: the gap closes as 1/gamma."""
    c = make_cases(SEED + 5, 1, raw_every=10**9, kinds=(0,))[0]
    target = solve(solve_sls, c).u
    span = c["hi"] - c["lo"]
    gaps = [float(np.max(np.abs(solve(solve_wls, c, gamma=g).u - target) / span))
            for g in (1e4, 1e6, 1e8, 1e10)]
    assert gaps[0] > 1e-2 and gaps[-1] < 1e-6
    assert all(30 < gaps[i] / gaps[i + 1] < 300 for i in (1, 2))


# ---------------------------------------------------------------------------------------------
# Warm start


@pytest.mark.parametrize("mode", ["wls", "sls"])
@pytest.mark.parametrize("amp", [0.3, 1.5])
def test_warm_start_same_answer_fewer_iterations(mode, amp):
    """A 100 Hz sequence with rate-limited bounds: the warm-started allocator returns the cold
    solution, in no more iterations in total."""
    B, umax, rate, W_u, W_v = airship_problem()
    dt = 0.01
    alloc = ActiveSetAllocator(mode=mode, gamma=GAMMA, W_u=W_u, W_v=W_v)
    cold_fn = solve_wls if mode == "wls" else solve_sls
    kw = {"gamma": GAMMA} if mode == "wls" else {}
    u_prev = np.zeros(7)
    warm_its = cold_its = saturated = 0
    for step in range(400):
        v = demand(step * dt, amp)
        lo = np.maximum(-umax, u_prev - rate * dt)
        hi = np.minimum(umax, u_prev + rate * dt)
        with np.errstate(all="raise"):
            warm = alloc.solve(B, v, lo, hi)
            cold = cold_fn(B, v, lo, hi, None, W_u, W_v, **kw)
        assert warm.converged and cold.converged
        assert np.all(np.abs(warm.u - cold.u) <= 1e-9 * umax), (step, warm.u, cold.u)
        assert np.array_equal(warm.active, cold.active)
        warm_its += warm.iterations
        cold_its += cold.iterations
        saturated += bool(warm.active.any())
        u_prev = warm.u
    assert warm_its <= cold_its
    assert warm_its < 1.5 * 400        # mostly one iteration: the warm start is really used
    if amp > 1:
        assert saturated > 100         # the sequence exercises the working set


def test_warm_start_clipped_into_new_bounds():
    B, umax, _, W_u, W_v = airship_problem()
    alloc = ActiveSetAllocator(W_u=W_u, W_v=W_v)
    v = demand(1.0, 1.0)
    first = alloc.solve(B, v, -umax, umax)
    lo, hi = -0.1 * umax, 0.1 * umax          # the previous solution is now outside
    second = alloc.solve(B, v, lo, hi)
    cold = solve_wls(B, v, lo, hi, None, W_u, W_v)
    assert np.any(np.abs(first.u) > 0.1 * umax)
    assert np.all(np.abs(second.u - cold.u) <= 1e-9 * umax)
    alloc.reset()
    assert alloc.last is None


def test_result_is_immutable():
    B, umax, _, W_u, W_v = airship_problem()
    res = solve_wls(B, demand(0.0, 1.0), -umax, umax, None, W_u, W_v)
    with pytest.raises(ValueError):
        res.u[0] = 1.0
    with pytest.raises(AttributeError):
        res.iterations = 0


@pytest.mark.parametrize("mode", ["wls", "sls"])
def test_array_layout_and_lists_do_not_change_the_answer(mode):
    """Strided, Fortran-order, read-only and list inputs give the contiguous answer bit for
    bit, and the caller's arrays (u0, active0, a previous result) are left as they were."""
    B, umax, rate, W_u, W_v = airship_problem()
    fn = solve_wls if mode == "wls" else solve_sls
    v = demand(2.0, 1.5)
    u_prev = 0.3 * umax
    lo, hi = np.maximum(-umax, u_prev - 5 * rate * 0.01), np.minimum(umax, u_prev + 5 * rate * 0.01)
    u_p = np.clip(np.zeros(7), lo, hi)
    ref = fn(B, v, lo, hi, u_p, W_u, W_v)
    wide = np.zeros((5, 14))
    wide[:, ::2] = B
    ro = [a.copy() for a in (v, lo, hi, u_p)]
    for a in ro:
        a.flags.writeable = False
    variants = [
        (np.asfortranarray(B), v, lo, hi, u_p),
        (wide[:, ::2], v[::-1][::-1], lo, hi, u_p),
        (B, *ro),
        (B.tolist(), v.tolist(), lo.tolist(), hi.tolist(), u_p.tolist()),
    ]
    for args in variants:
        res = fn(*args, W_u, W_v)
        assert np.array_equal(res.u, ref.u)
        assert np.array_equal(res.active, ref.active)
        assert np.array_equal(res.residual, ref.residual)
    # A previous (read-only) result as the preferred input.
    again = fn(B, v, lo, hi, ref.u, W_u, W_v)
    assert np.array_equal(again.u, fn(B, v, lo, hi, ref.u.copy(), W_u, W_v).u)
    u0, a0 = ref.u.copy(), ref.active.copy()
    warm = fn(B, v, lo, hi, u_p, W_u, W_v, u0=u0, active0=a0)
    assert np.array_equal(u0, ref.u) and np.array_equal(a0, ref.active)
    assert np.all(np.abs(warm.u - ref.u) <= 1e-9 * umax)


@pytest.mark.parametrize("mode", ["wls", "sls"])
def test_bad_input_leaves_the_warm_start_alone(mode):
    """A solve that raises changes nothing: the next solve is the one without it."""
    B, umax, rate, W_u, W_v = airship_problem()
    alloc = ActiveSetAllocator(mode=mode, W_u=W_u, W_v=W_v)
    twin = ActiveSetAllocator(mode=mode, W_u=W_u, W_v=W_v)
    u_prev = np.zeros(7)
    for step in range(30):
        v = demand(step * 0.01, 1.5)
        lo = np.maximum(-umax, u_prev - rate * 0.01)
        hi = np.minimum(umax, u_prev + rate * 0.01)
        with pytest.raises(ValueError, match="lo > hi"):
            alloc.solve(B, v, hi + 1.0, hi)
        with pytest.raises(ValueError, match="W_u must be finite and > 0"):
            alloc.solve(B, v, lo, hi, None, -W_u)
        res = alloc.solve(B, v, lo, hi)
        ref = twin.solve(B, v, lo, hi)
        assert np.array_equal(res.u, ref.u) and np.array_equal(res.active, ref.active)
        assert res.iterations == ref.iterations
        u_prev = res.u


# ---------------------------------------------------------------------------------------------
# Bad input


@pytest.mark.parametrize("fn", [solve_wls, solve_sls])
def test_bad_input_raises_value_error_naming_the_problem(fn):
    B, umax, _, W_u, W_v = airship_problem()
    v = demand(0.0, 1.0)
    lo, hi = -umax, umax.copy()
    nan_v = v.copy()
    nan_v[3] = np.nan
    with pytest.raises(ValueError, match=r"v contains NaN or inf at flat indices \[3\]"):
        fn(B, nan_v, lo, hi)
    inf_B = B.copy()
    inf_B[1, 2] = np.inf
    with pytest.raises(ValueError, match=r"B contains NaN or inf"):
        fn(inf_B, v, lo, hi)
    bad_hi = hi.copy()
    bad_hi[4] = lo[4] - 1e-3
    with pytest.raises(ValueError, match=r"lo > hi at indices \[4\]"):
        fn(B, v, lo, bad_hi)
    with pytest.raises(ValueError, match=r"v has shape \(4,\), expected \(5,\)"):
        fn(B, v[:4], lo, hi)
    with pytest.raises(ValueError, match=r"lo has shape \(6,\), expected \(7,\)"):
        fn(B, v, lo[:6], hi)
    with pytest.raises(ValueError, match=r"B must be a non-empty 2-D array"):
        fn(B[0], v, lo, hi)
    with pytest.raises(ValueError, match=r"W_u must be finite and > 0"):
        fn(B, v, lo, hi, None, np.where(np.arange(7) == 1, 0.0, W_u), W_v)
    with pytest.raises(ValueError, match=r"W_v must be finite and >= 0"):
        fn(B, v, lo, hi, None, W_u, -W_v)
    with pytest.raises(ValueError, match=r"u_p contains NaN"):
        fn(B, v, lo, hi, np.full(7, np.nan))
    with pytest.raises(ValueError, match=r"active0 must have shape \(7,\)"):
        fn(B, v, lo, hi, active0=np.full(7, 2))
    with pytest.raises(ValueError, match=r"max_iter must be >= 1"):
        fn(B, v, lo, hi, max_iter=0)


def test_bad_configuration_raises_value_error():
    B, umax, _, _, _ = airship_problem()
    v = demand(0.0, 1.0)
    with pytest.raises(ValueError, match="gamma must be finite and > 0"):
        solve_wls(B, v, -umax, umax, gamma=0.0)
    with pytest.raises(ValueError, match="mode must be 'wls' or 'sls'"):
        ActiveSetAllocator(mode="pinv")
    with pytest.raises(ValueError, match="W_u must be finite and > 0"):
        ActiveSetAllocator(W_u=np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match="need finite u_max > u_min"):
        weights_from_ranges(np.zeros(2), np.array([1.0, 0.0]), np.ones(5))
    alloc = ActiveSetAllocator()
    with pytest.raises(ValueError, match=r"v contains NaN"):
        alloc.solve(B, np.full(5, np.nan), -umax, umax)


# ---------------------------------------------------------------------------------------------
# Thrust recovery (spec section 4, paper eq. 11)

PROFILES = {  # (t_min, t_max) per propeller, N: paper, paper-dt, physical (spec section 2)
    "paper": (0.0, 1.5e6),
    "paper-dt": (-1.5e6, 1.5e6),
    "physical": (-3e3, 3e3),
}


def test_forward_map_is_the_spec_formula():
    t_x, t_z, t_d = thrust_to_virtual(3.0, 1.0, 30 * DEG)
    assert t_x == pytest.approx(4 * math.cos(30 * DEG))
    assert t_z == pytest.approx(-4 * math.sin(30 * DEG))
    assert t_d == pytest.approx(2 * math.cos(30 * DEG))


@pytest.mark.parametrize("name", list(PROFILES))
@pytest.mark.parametrize("differential", [False, True])
def test_thrust_round_trip(name, differential):
    t_min, t_max = PROFILES[name]
    rng = np.random.default_rng(SEED + 6)
    done = 0
    while done < 300:
        mu = rng.uniform(-89.0, 89.0) * DEG
        t_p = rng.uniform(t_min, t_max)
        t_s = rng.uniform(t_min, t_max) if differential else t_p
        if abs(t_p + t_s) < 1e-3 * t_max:     # direction ill-defined near zero net thrust
            continue
        t_x, t_z, t_d = thrust_to_virtual(t_p, t_s, mu)
        cmd = virtual_to_thrust(t_x, t_z, t_d if differential else None, t_min=t_min,
                                t_max=t_max)
        assert not cmd.clipped
        assert cmd.mu == pytest.approx(mu, abs=1e-9)
        assert cmd.t_p == pytest.approx(t_p, abs=1e-9 * t_max)
        assert cmd.t_s == pytest.approx(t_s, abs=1e-9 * t_max)
        assert (cmd.t_x, cmd.t_z, cmd.t_d) == pytest.approx((t_x, t_z, t_d), abs=1e-9 * t_max)
        done += 1


def test_reverse_thrust_when_t_x_negative():
    t_min, t_max = PROFILES["paper-dt"]
    cmd = virtual_to_thrust(-1e5, 4e4, 2e4, t_min=t_min, t_max=t_max)
    assert not cmd.clipped
    assert abs(cmd.mu) <= 90 * DEG
    assert cmd.t_p + cmd.t_s == pytest.approx(-math.hypot(1e5, 4e4))
    assert (cmd.t_x, cmd.t_z, cmd.t_d) == pytest.approx((-1e5, 4e4, 2e4))


def test_no_reversal_projects_negative_t_x_and_reports_it():
    t_min, t_max = PROFILES["paper"]
    cmd = virtual_to_thrust(-1e5, -3e4, t_min=t_min, t_max=t_max)
    assert cmd.clipped
    assert cmd.mu == pytest.approx(90 * DEG) and cmd.t_p == cmd.t_s >= 0.0
    # Nearest reachable force: the T_z part is kept, the backward part dropped.
    assert (cmd.t_x, cmd.t_z) == pytest.approx((0.0, -3e4), abs=1e-6)


def test_tilt_limit_projects_direction():
    cmd = virtual_to_thrust(1e4, -1e4 * math.tan(60 * DEG), t_min=0.0, t_max=1e6,
                            tilt_max=30 * DEG)
    assert cmd.clipped and cmd.mu == pytest.approx(30 * DEG)
    assert cmd.t_p + cmd.t_s == pytest.approx(2e4 * math.cos(30 * DEG))


def test_propeller_limits_clip_total_then_differential():
    t_min, t_max = PROFILES["paper-dt"]
    cmd = virtual_to_thrust(5e6, 0.0, None, t_min=t_min, t_max=t_max)
    assert cmd.clipped and cmd.t_p == cmd.t_s == t_max
    cmd = virtual_to_thrust(2e6, 0.0, 2e6, t_min=t_min, t_max=t_max)
    assert cmd.clipped
    assert (cmd.t_p, cmd.t_s) == pytest.approx((1.5e6, 0.5e6))
    assert cmd.t_x == pytest.approx(2e6) and cmd.t_d == pytest.approx(1e6)
    within = virtual_to_thrust(2e6, 0.0, 1e6, t_min=t_min, t_max=t_max)
    assert not within.clipped


def test_zero_thrust_keeps_previous_tilt():
    t_min, t_max = PROFILES["paper-dt"]
    with np.errstate(all="raise"):
        cmd = virtual_to_thrust(0.0, 0.0, t_min=t_min, t_max=t_max)
        assert (cmd.t_p, cmd.t_s, cmd.mu, cmd.clipped) == (0.0, 0.0, 0.0, False)
        cmd = virtual_to_thrust(0.0, 0.0, t_min=t_min, t_max=t_max, mu_prev=0.4)
        assert cmd.mu == 0.4
        cmd = virtual_to_thrust(0.0, 0.0, t_min=t_min, t_max=t_max, mu_prev=2.0)
        assert cmd.mu == pytest.approx(90 * DEG)          # kept, but within the tilt range
        # Differential thrust with no net force: one propeller reversed.
        cmd = virtual_to_thrust(0.0, 0.0, 1e4, t_min=t_min, t_max=t_max, mu_prev=0.3)
        assert not cmd.clipped and cmd.t_p == pytest.approx(-cmd.t_s)
        assert cmd.t_d == pytest.approx(1e4) and cmd.mu == 0.3


def test_thrust_bad_input():
    with pytest.raises(ValueError, match="non-finite"):
        virtual_to_thrust(float("nan"), 0.0, t_min=0.0, t_max=1.0)
    with pytest.raises(ValueError, match="t_min"):
        virtual_to_thrust(1.0, 0.0, t_min=2.0, t_max=1.0)
