"""Tests of autopilot.control.allocation: active-set WLS and SLS (docs/spec/allocation.md §9).

Oracles, in order: closed forms (the unsaturated WLS residual), cross-implementation
agreement (``scipy.optimize.lsq_linear(method="bvls")`` for WLS and for the first level of SLS,
brute-force enumeration of active sets for the second level of SLS), invariants (bounds never
violated).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from allocation_cases import (GAMMA, N_CASES, SEED, airship_problem, bvls_wls, level1,
                              level1_scale, level2, make_cases, solve, wls_cost)
from scipy.optimize import lsq_linear

from autopilot.control.allocation import solve_sls, solve_wls


@pytest.fixture(scope="module")
def cases() -> list[dict]:
    return make_cases(SEED, N_CASES)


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


