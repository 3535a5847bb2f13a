"""Observers: the nonlinear disturbance observer (paper eqs. 13-16) and the wind observer
(eqs. 70-71), advanced once per control tick (docs/spec/observers.md §8, §10).

NDO with p(x) = L nu, l(x) = L diagonal, g3 = I::

    w_hat_dot = -L w_hat - L (L nu + F(x) + G U),   f_hat = w_hat + L nu

F = M_a^-1 (model forces), G U = M_a^-1 U. Eliminating w_hat gives
f_hat_dot = L (nu_dot - F - G U - f_hat), so the error obeys e_dot = -L e + f_dot (eq. 15) and
each component converges with time constant 1 / L_i. At the tick this is advanced exactly over
the step, with nu_dot the mean over the step (the change of nu, which is what L nu carries in
eq. 13), F the mean of its values at both ends (trapezoid) and G U that of the commands held
over the step: f_hat += (1 - exp(-L dt)) (dnu / dt - F_mean - G U - f_hat). The discrete
observer thus keeps the time constant 1 / L_i whatever L dt is.

Per tick: :func:`ndo_correct` with the new nu and F, the control, then :func:`ndo_record` of
the G U of the commands. Wind observer::

    xi_hat_dot = R v_a + L_xi (xi - xi_hat) + v_w_hat,   v_w_hat_dot = L_w (xi - xi_hat)

advanced by :func:`wind_update` (explicit Euler over the tick).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NDO_STATE = np.dtype([
    ("f_hat", np.float64, 6),    # the estimate, m/s^2 and rad/s^2 (u, v, w, p, q, r)
    ("has_prev", np.bool_),      # a correction has run: nu and F below are the last tick's
    ("nu", np.float64, 6),
    ("f_model", np.float64, 6),
    ("has_g_u", np.bool_),       # commands have been recorded
    ("g_u", np.float64, 6),      # G U of the commands held since the last tick
])
"""The disturbance observer's estimate and memory."""

WIND_GAINS = np.dtype([("l_xi", np.float64), ("l_w", np.float64), ("on", np.bool_)])
"""WOBS_L_XI (1/s), WOBS_L_W (1/s^2) and WOBS_ENABLE."""

WIND_STATE = np.dtype([
    ("started", np.bool_),
    ("xi_hat", np.float64, 3),   # position estimate, NED m
    ("v_w", np.float64, 3),      # wind estimate, NED m/s
])
"""The wind observer's estimates."""


@njit(cache=True)
def ndo_correct(L, s, dt, nu, f_model):
    """Advance the estimate ``s.f_hat`` over ``dt`` with the new nu (6,) and F(x) (6,).

    The first call (or a tick without recorded commands, or dt <= 0) only takes nu and F in.
    ``L``: the gains (6,), 1/s.
    """
    f_hat = s.f_hat
    if s.has_prev and s.has_g_u and dt > 0.0:
        for i in range(6):
            gain = 1.0 - math.exp(-L[i] * dt)
            mean_f = 0.5 * (s.f_model[i] + f_model[i])
            f_hat[i] = f_hat[i] + gain * ((nu[i] - s.nu[i]) / dt - mean_f - s.g_u[i]
                                          - f_hat[i])
    for i in range(6):
        s.nu[i] = nu[i]
        s.f_model[i] = f_model[i]
    s.has_prev = True


@njit(cache=True)
def ndo_record(s, g_u):
    """G U (6,) of the commands that will be held until the next tick."""
    for i in range(6):
        s.g_u[i] = g_u[i]
    s.has_g_u = True


@njit(cache=True)
def wind_update(g, s, dt, xi, v_air_n):
    """Eqs. (70)-(71) over ``dt`` with the measured position ``xi`` and air velocity R v_a
    (NED); returns the new wind estimate (3-tuple, m/s). The first call starts the position
    estimate at ``xi``."""
    if not s.started:
        for i in range(3):
            s.xi_hat[i] = xi[i]
        s.started = True
    for i in range(3):
        err = xi[i] - s.xi_hat[i]
        s.xi_hat[i] = s.xi_hat[i] + dt * (v_air_n[i] + g.l_xi * err + s.v_w[i])
        s.v_w[i] = s.v_w[i] + dt * g.l_w * err
    return s.v_w[0], s.v_w[1], s.v_w[2]
