"""Observers: the nonlinear disturbance observer (paper eqs. 13-16) and the wind observer
(eqs. 70-71), advanced once per control tick."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


# The disturbance observer's memory of the previous tick, one float array: a flag (0 before the
# first correction), then nu and F(x).
_HAS_PREV, _NU0, _F0 = 0, 1, 7
_MEM_LEN = 13
_NO_COMMANDS = np.zeros(6)  # G U before the first record (never read)


@njit(cache=True)
def _ndo_correct(dt, nu, f_model, L, f_hat, g_u, has_g_u, mem, out):
    """One correction of the NDO (the exact-over-the-step update of the class docstring).

    The estimate after the tick goes to ``out``; ``mem`` takes the new nu and F.
    """
    if mem[_HAS_PREV] != 0.0 and has_g_u and dt > 0.0:
        for i in range(6):
            gain = 1.0 - math.exp(-L[i] * dt)
            mean_f = 0.5 * (mem[_F0 + i] + f_model[i])
            out[i] = f_hat[i] + gain * ((nu[i] - mem[_NU0 + i]) / dt - mean_f - g_u[i] - f_hat[i])
    else:
        for i in range(6):
            out[i] = f_hat[i]
    for i in range(6):
        mem[_NU0 + i] = nu[i]
        mem[_F0 + i] = f_model[i]
    mem[_HAS_PREV] = 1.0


@njit(cache=True)
def _wind_update(dt, xi, v_air_n, l_xi, l_w, xi_hat, v_w, v_w_next):
    """Eqs. (70)-(71), explicit Euler over dt: ``xi_hat`` in place, the new wind estimate to
    ``v_w_next``."""
    for i in range(3):
        err = xi[i] - xi_hat[i]
        xi_hat[i] = xi_hat[i] + dt * (v_air_n[i] + l_xi * err + v_w[i])
        v_w_next[i] = v_w[i] + dt * l_w * err


class DisturbanceObserver:
    """NDO of eq. (13) with p(x) = L nu, l(x) = L diagonal, g3 = I (spec section 8).

        w_hat_dot = -L w_hat - L (L nu + F(x) + G U),   f_hat = w_hat + L nu

    F = M_a^-1 (model forces), G U = M_a^-1 U. Eliminating w_hat gives
    f_hat_dot = L (nu_dot - F - G U - f_hat), so the error obeys e_dot = -L e + f_dot
    (eq. 15) and each component converges with time constant 1 / L_i. At the tick this is
    advanced exactly over the step, with nu_dot the mean over the step (the change of nu, which
    is what L nu carries in eq. 13), F the mean of its values at both ends (trapezoid) and G U
    that of the commands held over the step:
    f_hat += (1 - exp(-L dt)) (dnu / dt - F_mean - G U - f_hat). The discrete observer thus
    keeps the time constant 1 / L_i whatever L dt is.

    Per tick: :meth:`correct` with the new nu and F, read :attr:`f_hat`, compute the control,
    then :meth:`record` the G U of the commands.
    """

    def __init__(self, gains):
        self.L = gains
        self.f_hat = np.zeros(6)
        self._mem = np.zeros(_MEM_LEN)
        self._g_u: np.ndarray | None = None

    @property
    def L(self) -> np.ndarray:
        """Observer gains (6,) in 1/s; assigning new ones keeps the estimate."""
        return self._L

    @L.setter
    def L(self, gains) -> None:
        self._L = np.asarray(gains, dtype=float)

    def correct(self, dt: float, nu, f_model) -> np.ndarray:
        """Take the new nu (6,) and F(x) = M_a^-1 (model forces) (6,) after dt.

        Returns f_hat (m/s^2, rad/s^2).
        """
        out = np.empty(6)
        g_u = self._g_u
        _ndo_correct(dt, np.asarray(nu, dtype=float), np.asarray(f_model, dtype=float),
                     self._L, self.f_hat, _NO_COMMANDS if g_u is None else g_u, g_u is not None,
                     self._mem, out)
        self.f_hat = out
        return out

    def record(self, g_u) -> None:
        """G U (6,) of the commands that will be held until the next tick."""
        self._g_u = np.asarray(g_u, dtype=float)

    def _correct_args(self):
        """(L, f_hat, G U, whether G U was recorded, memory): the arguments after dt, nu and
        F of :func:`_ndo_correct`, for a compiled caller that runs the correction itself (the
        autopilot's control tick); it then assigns the new :attr:`f_hat`."""
        g_u = self._g_u
        return (self._L, self.f_hat, _NO_COMMANDS if g_u is None else g_u, g_u is not None,
                self._mem)


class WindObserver:
    """Wind observer of eqs. (70)-(71): position and wind estimates from air data.

        xi_hat_dot = R v_a + L_xi (xi - xi_hat) + v_w_hat,   v_w_hat_dot = L_w (xi - xi_hat)
    """

    def __init__(self, l_xi: float, l_w: float):
        self.l_xi, self.l_w = float(l_xi), float(l_w)
        self.xi_hat: np.ndarray | None = None
        self.v_w = np.zeros(3)

    def update(self, dt: float, xi, v_air_n) -> np.ndarray:
        """Advance with the measured position xi (NED) and air velocity R v_a; returns v_w_hat."""
        if self.xi_hat is None:
            self.xi_hat = np.array(xi, dtype=float)
        v_w = np.empty(3)
        _wind_update(dt, xi, v_air_n, self.l_xi, self.l_w, self.xi_hat, self.v_w, v_w)
        self.v_w = v_w
        return v_w
