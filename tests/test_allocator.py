"""The stateful allocator and the allocators' input handling: warm starts, immutable
results, array layouts, bad input (docs/spec/allocation.md §9.6)."""

from __future__ import annotations


import numpy as np
import pytest
from allocation_cases import GAMMA, N_CASES, SEED, airship_problem, demand, make_cases

from autopilot.control.allocation import ActiveSetAllocator, solve_sls, solve_wls


@pytest.fixture(scope="module")
def cases() -> list[dict]:
    return make_cases(SEED, N_CASES)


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
    alloc = ActiveSetAllocator()
    with pytest.raises(ValueError, match=r"v contains NaN"):
        alloc.solve(B, np.full(5, np.nan), -umax, umax)
