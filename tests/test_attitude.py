"""Contract of every attitude law, and the Lyapunov function of BSMC2 (eq. 48)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.attitude import LAWS, BSMC2, euler_rate_matrices, switching
from params import table

LAW_NAMES = sorted(LAWS)


def make(name, **over):
    return LAWS[name](table.validated(over))


def rate_matrix(eta):
    j, _ = euler_rate_matrices(eta[0], eta[1], 0.0, 0.0)
    return j


def fly_attitude(law, eta0, d, seconds, dt=1e-3, record=None):
    """Attitude-only loop: omega_dot = law + d, eta_dot = J omega; eta_d = 0."""
    eta, omega = np.array(eta0, dtype=float), np.zeros(3)
    zero = np.zeros(3)
    for _ in range(int(seconds / dt)):
        if record is not None:
            record(eta, omega)
        acc = law.omega_dot(dt, eta, omega, zero, zero, zero) + d
        omega = omega + dt * acc
        eta = eta + dt * (rate_matrix(eta) @ omega)
    return eta, omega


@pytest.mark.parametrize("name", LAW_NAMES)
def test_no_error_no_correction(name):
    law = make(name)
    out = law.omega_dot(0.01, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(out, 0.0, atol=1e-15)


@pytest.mark.parametrize("name", LAW_NAMES)
def test_feed_forward_passes_through(name):
    # On the desired trajectory the law asks for the desired acceleration, nothing more.
    law = make(name)
    eta_dd = np.array([0.01, -0.02, 0.03])
    out = law.omega_dot(0.01, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), eta_dd)
    np.testing.assert_allclose(out, eta_dd, atol=1e-15)


@pytest.mark.parametrize("name", LAW_NAMES)
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_an_attitude_error_is_opposed(name, axis):
    law = make(name)
    eta = np.zeros(3)
    eta[axis] = 0.05
    out = law.omega_dot(0.01, eta, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    assert out[axis] < 0.0
    # A rate that already closes the error is opposed less.
    omega = np.zeros(3)
    omega[axis] = -0.05
    out2 = law.omega_dot(0.01, eta, omega, np.zeros(3), np.zeros(3), np.zeros(3))
    assert out2[axis] > out[axis]


@pytest.mark.parametrize("name", LAW_NAMES)
def test_every_law_settles_the_attitude_loop(name):
    law = make(name)
    with np.errstate(all="raise"):
        eta, omega = fly_attitude(law, [0.2, -0.1, 0.3], np.zeros(3), 30.0, dt=2e-3)
    assert np.max(np.abs(eta)) < 1e-3 and np.max(np.abs(omega)) < 1e-3


def test_yaw_error_wraps_the_short_way():
    law = make("bsmc2")
    eta = np.array([0.0, 0.0, math.pi - 0.01])
    eta_d = np.array([0.0, 0.0, -math.pi + 0.01])  # 0.02 rad apart across the seam
    out = law.omega_dot(0.01, eta, np.zeros(3), eta_d, np.zeros(3), np.zeros(3))
    ref = make("bsmc2").omega_dot(0.01, np.array([0, 0, -0.01]), np.zeros(3),
                                  np.array([0, 0, 0.01]), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-12)


def test_switching_has_a_boundary_layer():
    s = np.array([-1.0, -0.01, 0.0, 0.02, 3.0])
    np.testing.assert_array_equal(switching(s, 0.0), np.sign(s))
    np.testing.assert_allclose(switching(s, 0.05), [-1.0, -0.2, 0.0, 0.4, 1.0])


def test_bsmc2_lyapunov_function_decreases_outside_the_boundary_layer():
    layer = 0.02
    law = BSMC2(table.validated({"ATT_BLAYER": layer}))
    p = law.p
    d = np.array([0.05, -0.02, 0.03])
    h21, k1, gamma = p["ATT_H1"], p["ATT_K1"], p["ATT_GAMMA_D"]
    vs, outside = [], []

    def record(eta, omega):
        j = rate_matrix(eta)
        z1 = eta.copy()
        z2 = j @ omega + k1 * z1
        dt_ = d - law.d_hat
        vs.append(0.5 * h21 * z1 @ z1 + 0.5 * z2 @ z2 + dt_ @ dt_ / (2 * gamma))  # eq. (48)
        outside.append(np.max(np.abs(z2)) > layer)

    fly_attitude(law, [0.3, -0.2, 0.4], d, 12.0, dt=2e-4, record=record)
    vs, outside = np.array(vs), np.array(outside)
    dv = np.diff(vs)
    assert outside[:100].all() and (~outside).any()
    # Strictly decreasing while |s| is outside the layer (up to integration error).
    assert np.all(dv[outside[:-1]] < 1e-12)
    assert vs[-1] < 0.05 * vs[0]
    # The adaptive estimate of eq. (51) moves toward the disturbance.
    assert np.linalg.norm(d - law.d_hat) < np.linalg.norm(d)


def random_states(rng, n):
    for _ in range(n):
        yield (rng.uniform(0.001, 0.05), rng.normal(0.0, 0.4, 3), rng.normal(0.0, 0.2, 3),
               rng.normal(0.0, 0.4, 3), rng.normal(0.0, 0.1, 3), rng.normal(0.0, 0.1, 3))


@pytest.mark.parametrize("name", LAW_NAMES)
@pytest.mark.parametrize("layer", [0.0, 0.05])
@pytest.mark.parametrize("adapt", [0, 1])
def test_compiled_law_is_its_numpy_form(name, layer, adapt):
    # omega_dot (compiled) against eta_ddot and adapt composed in NumPy, tick after tick.
    over = {"ATT_BLAYER": layer, "ATT_ADAPT": adapt, "ATT_GAMMA_D": 1.5, "ATT_K1": 0.7}
    fast, ref = make(name, **over), make(name, **over)
    rng = np.random.default_rng(7)
    for args in random_states(rng, 200):
        np.testing.assert_allclose(fast.omega_dot(*args), ref.omega_dot_numpy(*args),
                                   rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(fast.last_z1, ref.last_z1, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(fast.last_z1_dot, ref.last_z1_dot, rtol=1e-14, atol=1e-15)
        if hasattr(ref, "d_hat"):
            np.testing.assert_allclose(fast.d_hat, ref.d_hat, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name", LAW_NAMES)
def test_gains_set_in_place_take_effect_at_the_next_call(name):
    # As AutopilotCore.set_params does: a new parameter dict, k1 and layer set on the law.
    law = make(name)
    rng = np.random.default_rng(3)
    states = list(random_states(rng, 20))
    for args in states[:10]:
        law.omega_dot(*args)
    new = table.validated({"ATT_K1": 1.1, "ATT_BLAYER": 0.0, "ATT_K2": 3.0, "SMC_LAMBDA": 0.9,
                           "SMC_K": 2.0, "ATT_ZETA": 0.3, "ATT_LAMBDA1": 0.8, "ATT_H1": 2.0,
                           "ATT_H2": 0.4, "ATT_ZETA0": 0.1, "ATT_GAMMA_D": 0.7})
    law.p = new
    law.k1, law.layer = new["ATT_K1"], new["ATT_BLAYER"]
    twin = LAWS[name](new)
    if hasattr(law, "d_hat"):
        twin.d_hat = law.d_hat.copy()  # the estimate carries on
    for args in states[10:]:
        np.testing.assert_allclose(law.omega_dot(*args), twin.omega_dot(*args), rtol=1e-15)


def test_each_tick_gives_new_arrays():
    # Logs keep the arrays of each tick: a later tick must not change them.
    law = make("bsmc2", ATT_GAMMA_D=1.0)
    rng = np.random.default_rng(5)
    states = list(random_states(rng, 2))
    out, d_hat = law.omega_dot(*states[0]), law.d_hat
    kept = out.copy(), d_hat.copy()
    law.omega_dot(*states[1])
    assert law.d_hat is not d_hat
    np.testing.assert_array_equal(out, kept[0])
    np.testing.assert_array_equal(d_hat, kept[1])
