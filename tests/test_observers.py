"""Disturbance observer (eqs. 13-16) and wind observer (eqs. 70-71) on the plant."""

from __future__ import annotations

import numpy as np
import pytest

from airship.physics import dynamics as D
from airship.physics import frames
from airship.physics import vehicle as V
from airship.analysis.trim import TrimRequest, flight_state, trim
from autopilot.control import observers
from params import table
from sitl.environment import Environment, Gust
from sitl.plant import Plant

F_INJECTED = np.array([0.004, -0.005, 0.004, 0.0005, 0.001, 0.001])


class DisturbanceObserver:
    """The compiled NDO block with its gains and state, as the control tick runs it."""

    def __init__(self, gains):
        self.L = np.asarray(gains, dtype=float)
        self.s = np.zeros(1, observers.NDO_STATE)

    def correct(self, dt, nu, f_model) -> np.ndarray:
        observers.ndo_correct(self.L, self.s[0], dt, np.asarray(nu, float),
                              np.asarray(f_model, float))
        return self.f_hat

    def record(self, g_u) -> None:
        observers.ndo_record(self.s[0], np.asarray(g_u, float))

    @property
    def f_hat(self) -> np.ndarray:
        return self.s[0]["f_hat"].copy()


class WindObserver:
    """The compiled wind observer block with its gains and state."""

    def __init__(self, l_xi, l_w):
        self.g = np.array([(l_xi, l_w, True)], dtype=observers.WIND_GAINS)
        self.s = np.zeros(1, observers.WIND_STATE)

    def update(self, dt, xi, v_air_n) -> np.ndarray:
        return np.array(observers.wind_update(self.g[0], self.s[0], dt, np.asarray(xi, float),
                                              np.asarray(v_air_n, float)))


def trimmed_plant(env):
    prof = V.PAPER_DT
    res = trim(prof, TrimRequest(speed=20.0))
    x = flight_state(res.request, res.roll, res.pitch, res.alpha, res.beta)
    x[2] = -20000.0
    return Plant(prof, env, x, act0=np.array(res.act)), np.array(res.act)


def run_observer(gains, seconds):
    plant, act = trimmed_plant(Environment(disturbance=tuple(F_INJECTED)))
    ndo = DisturbanceObserver(gains)
    errs = []
    for _ in range(int(seconds / plant.dt)):
        x = plant.x
        nu = x[7:13].copy()
        force, _, va, _ = D.body_forces(x, np.zeros(D.N_ACT), np.zeros(3), np.zeros(3), plant.P)
        u = np.array(D.f_control(plant.act, 0.5 * plant.profile.rho * va**2, plant.P))
        errs.append(ndo.correct(plant.dt, nu, plant.Minv @ np.array(force)) - F_INJECTED)
        ndo.record(plant.Minv @ u)
        plant.step(act)
    return np.array(errs), plant.dt


def test_estimate_converges_with_the_time_constant_set_by_l():
    gains = np.array([table.defaults()[f"NDO_L{i}"] for i in range(1, 7)])
    gains[1] = 0.2  # the paper's 0.008 1/s would need minutes; any L sets its own constant
    errs, dt = run_observer(gains, 30.0)
    t = np.arange(len(errs)) * dt
    for i, li in enumerate(gains):
        e = np.abs(errs[:, i])
        # Fit log|e| over the part where it is well above the discretisation floor.
        window = (e > 1e-3 * e[0]) & (t < 5.0 / li)
        slope = np.polyfit(t[window], np.log(e[window]), 1)[0]
        assert -1.0 / slope == pytest.approx(1.0 / li, rel=0.10), f"axis {i}"
        assert e[-1] < 1e-3 * e[0] or li < 0.3


def test_estimate_reaches_the_injected_disturbance():
    gains = [1.0] * 6
    errs, _ = run_observer(gains, 20.0)
    # What is left is the change of the model forces within a tick: far below the disturbance.
    assert np.all(np.abs(errs[-1]) < 1e-3 * np.abs(F_INJECTED))
    assert np.all(np.abs(errs[0]) == np.abs(F_INJECTED))


def test_wind_observer_tracks_a_gust():
    gust = Gust(start=0.0, h=300.0)
    plant, act = trimmed_plant(Environment(gust=gust))
    wobs = WindObserver(1.0, 0.75)
    est, truth = [], []
    for _ in range(3000):
        x = plant.x
        va, alpha, beta = plant.air_data()
        ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
        r = frames.rotation_matrix(x[3:7])
        v_air_n = r @ (va * np.array([ca * cb, sb, sa * cb]))
        est.append(wobs.update(plant.dt, x[:3].copy(), v_air_n).copy())
        truth.append(plant.wind())
        plant.step(act)
    est, truth = np.array(est), np.array(truth)
    assert truth[:, 0].max() > 5.0  # the north leg went by
    # Error dynamics of eq. (71): a second-order lag, so it follows within about a metre
    # per second through a 6 m/s gust.
    assert np.max(np.abs(est - truth)) < 2.0
    assert np.max(np.abs(est[-1] - truth[-1])) < 0.5


def test_the_update_is_exact_over_the_tick_and_gains_change_in_place():
    # A gain change keeps the estimate and acts from the next tick, with the update of
    # eq. (13) over the step.
    rng = np.random.default_rng(2)
    dt = 0.01
    ndo = DisturbanceObserver([1.0] * 6)
    prev = None
    for k in range(6):
        nu, f, g_u = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
        if k == 3:
            ndo.L = np.array([0.5, 0.1, 2.0, 0.0, 3.0, 0.2])
        before = ndo.f_hat
        est = ndo.correct(dt, nu, f)
        if prev is not None:
            nu0, f0, g_u0 = prev
            gain = 1.0 - np.exp(-ndo.L * dt)
            want = before + gain * ((nu - nu0) / dt - 0.5 * (f0 + f) - g_u0 - before)
            np.testing.assert_allclose(est, want, rtol=1e-13, atol=1e-15)
        else:
            np.testing.assert_array_equal(est, before)
        ndo.record(g_u)
        prev = nu, f, g_u


def test_the_wind_observer_is_eqs_70_71_over_the_tick():
    rng = np.random.default_rng(4)
    dt, l_xi, l_w = 0.01, 1.0, 0.75
    wobs = WindObserver(l_xi, l_w)
    xi0 = rng.normal(size=3)
    xi_hat, v_w = xi0.copy(), np.zeros(3)
    for k in range(5):
        xi = xi0 if k == 0 else rng.normal(size=3)
        v_air = rng.normal(size=3)
        err = xi - xi_hat
        xi_hat, v_w = xi_hat + dt * (v_air + l_xi * err + v_w), v_w + dt * l_w * err
        np.testing.assert_allclose(wobs.update(dt, xi, v_air), v_w, rtol=1e-14, atol=1e-15)
