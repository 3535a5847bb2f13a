"""Observers: the nonlinear disturbance observer (paper eqs. 13-16) and the wind observer
(eqs. 70-71), advanced once per control tick."""

from __future__ import annotations

import numpy as np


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
        self.L = np.asarray(gains, dtype=float)
        self.f_hat = np.zeros(6)
        self._prev: tuple | None = None
        self._g_u: np.ndarray | None = None

    def correct(self, dt: float, nu, f_model) -> np.ndarray:
        """Take the new nu (6,) and F(x) = M_a^-1 (model forces) (6,) after dt.

        Returns f_hat (m/s^2, rad/s^2).
        """
        nu = np.array(nu, dtype=float)
        f_model = np.asarray(f_model, dtype=float)
        if self._prev is not None and self._g_u is not None and dt > 0.0:
            nu0, f0 = self._prev
            gain = 1.0 - np.exp(-self.L * dt)
            mean_f = 0.5 * (f0 + f_model)
            self.f_hat = self.f_hat + gain * ((nu - nu0) / dt - mean_f - self._g_u - self.f_hat)
        self._prev = (nu, f_model)
        return self.f_hat

    def record(self, g_u) -> None:
        """G U (6,) of the commands that will be held until the next tick."""
        self._g_u = np.asarray(g_u, dtype=float)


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
        err = xi - self.xi_hat
        self.xi_hat = self.xi_hat + dt * (v_air_n + self.l_xi * err + self.v_w)
        self.v_w = self.v_w + dt * self.l_w * err
        return self.v_w
