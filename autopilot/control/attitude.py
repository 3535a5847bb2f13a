"""Attitude laws of paper section 3.2, each giving the desired angular acceleration.

All share the errors z1 = eta - eta_d (eq. 18) and z1_dot = J omega - eta_d_dot (eq. 19), and
turn a desired eta_ddot into omega_dot_d = J^-1 (eta_ddot - J_dot omega) (eq. 39):

- BS, pure backstepping: alpha = eta_d_dot - K1 z1 (eq. 20), z2 = J omega - alpha (eq. 22),
  eta_ddot = alpha_dot - z1 - K2 z2.
- SMC: s = z1_dot + lambda z1, eta_ddot = eta_d_ddot - lambda z1_dot - k s - zeta sgn(s).
- BSMC1: the linear surface s = lambda1 z1 + z2 (eq. 29) with the reaching law
  s_dot = -h s - zeta sgn(s).
- BSMC2: the surface s = z2 (eq. 30) with the reaching law of eq. (34),
  z2_dot = -h21 z1 - h22 z2 - zeta sgn(z2), the switching gain of eq. (46),
  zeta = zeta_0 + max |z1| (the unknown estimation error of eq. 46 left out), and the adaptive
  estimate of eq. (51), d_hat_dot = gamma_d J^T z2, subtracted from omega_dot_d (eq. 41).

sgn is replaced by s / Phi inside a boundary layer Phi (ATT_BLAYER; 0 gives the pure sign),
against chattering.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.control.guidance import wrap, wrap_jit

# Law numbers of the compiled kernel.
_BS, _SMC, _BSMC1, _BSMC2 = 0, 1, 2, 3
_NO_ESTIMATE = np.zeros(3)  # d_hat of the laws without an adaptive estimate (never written)


def switching(s: np.ndarray, layer: float) -> np.ndarray:
    """sgn(s), or sat(s / layer) with a boundary layer."""
    if layer <= 0.0:
        return np.sign(s)
    return np.clip(s / layer, -1.0, 1.0)


@njit(cache=True)
def _switching(s, layer):
    """:func:`switching` of one component."""
    if layer <= 0.0:
        if s > 0.0:
            return 1.0
        if s < 0.0:
            return -1.0
        return s  # 0 (or NaN) passes
    x = s / layer
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


def euler_rate_matrices(phi: float, theta: float, phi_dot: float, theta_dot: float):
    """J(eta) of eq. (4) and its time derivative."""
    sf, cf = math.sin(phi), math.cos(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    j = np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])
    dj_dphi = np.array([[0.0, cf * tt, -sf * tt], [0.0, -sf, -cf], [0.0, cf / ct, -sf / ct]])
    sec2 = 1.0 / ct**2
    dj_dth = np.array([[0.0, sf * sec2, cf * sec2], [0.0, 0.0, 0.0],
                       [0.0, sf * tt / ct, cf * tt / ct]])
    return j, dj_dphi * phi_dot + dj_dth * theta_dot


@njit(cache=True)
def _omega_dot(law, dt, eta, omega, eta_d, eta_d_dot, eta_d_ddot, k1, layer, g0, g1, g2,
               adapt, gamma_d, d_hat, out):
    """omega_dot_d of the attitude law number ``law`` (the equations of the module docstring).

    Gains g0, g1, g2: BS K2; SMC lambda, k, zeta; BSMC1 lambda1, h1, zeta; BSMC2 zeta_0,
    h21, h22, with the adaptive estimate ``d_hat`` (eq. 51) when ``adapt``. ``out`` (4, 3)
    receives omega_dot_d, z1, z1_dot and d_hat after the tick.
    """
    phi, theta = eta[0], eta[1]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    p, q, r = omega[0], omega[1], omega[2]
    tt = st / ct
    phi_dot = p + (sf * q + cf * r) * tt
    theta_dot = cf * q - sf * r
    psi_dot = (sf * q + cf * r) / ct
    # J(eta) of eq. (4) and J_dot omega, as in euler_rate_matrices.
    tj = math.tan(theta)
    sec2 = 1.0 / ct**2
    j01, j02, j11, j12, j21, j22 = sf * tj, cf * tj, cf, -sf, sf / ct, cf / ct
    jd01 = cf * tj * phi_dot + sf * sec2 * theta_dot
    jd02 = -sf * tj * phi_dot + cf * sec2 * theta_dot
    jd11 = -sf * phi_dot
    jd12 = -cf * phi_dot
    jd21 = cf / ct * phi_dot + sf * tj / ct * theta_dot
    jd22 = -sf / ct * phi_dot + cf * tj / ct * theta_dot
    jdw0 = jd01 * q + jd02 * r
    jdw1 = jd11 * q + jd12 * r
    jdw2 = jd21 * q + jd22 * r
    z1, z1_dot = out[1], out[2]
    z1[0] = eta[0] - eta_d[0]
    z1[1] = eta[1] - eta_d[1]
    z1[2] = wrap_jit(eta[2] - eta_d[2])
    z1_dot[0] = phi_dot - eta_d_dot[0]
    z1_dot[1] = theta_dot - eta_d_dot[1]
    z1_dot[2] = psi_dot - eta_d_dot[2]
    zeta = 0.0
    if law == _BSMC2:
        zeta = g0 + max(abs(z1[0]), abs(z1[1]), abs(z1[2]))  # eq. (46)
    a = np.empty(3)
    z2 = np.empty(3)
    for i in range(3):
        e, e_dot, dd = z1[i], z1_dot[i], eta_d_ddot[i]
        z2[i] = e_dot + k1 * e
        if law == _BS:
            a[i] = dd - k1 * e_dot - e - g0 * z2[i]
        elif law == _SMC:
            s = e_dot + g0 * e
            a[i] = dd - g0 * e_dot - g1 * s - g2 * _switching(s, layer)
        elif law == _BSMC1:
            s = g0 * e + e_dot + k1 * e
            a[i] = dd - k1 * e_dot - g0 * e_dot - g1 * s - g2 * _switching(s, layer)
        else:
            a[i] = (dd - k1 * e_dot - g1 * e - g2 * z2[i]
                    - zeta * _switching(z2[i], layer))
    a[0] -= jdw0
    a[1] -= jdw1
    a[2] -= jdw2
    # J^-1 of eq. (4), written out.
    w_dot = out[0]
    w_dot[0] = a[0] - st * a[2]
    w_dot[1] = cf * a[1] + sf * ct * a[2]
    w_dot[2] = -sf * a[1] + cf * ct * a[2]
    d_next = out[3]
    if law == _BSMC2 and adapt:
        # d_hat_dot = gamma_d J^T z2 (eq. 51); omega_dot_d takes the estimate before the step.
        jtz0 = z2[0]
        jtz1 = j01 * z2[0] + j11 * z2[1] + j21 * z2[2]
        jtz2 = j02 * z2[0] + j12 * z2[1] + j22 * z2[2]
        gain = dt * gamma_d
        d_next[0] = d_hat[0] + gain * jtz0
        d_next[1] = d_hat[1] + gain * jtz1
        d_next[2] = d_hat[2] + gain * jtz2
        for i in range(3):
            w_dot[i] -= d_hat[i]
    else:
        for i in range(3):
            d_next[i] = d_hat[i]


class AttitudeLaw:
    """Interface: ``omega_dot(...)`` gives omega_dot_d (3,) in rad/s^2.

    A law is the methods :meth:`eta_ddot` and :meth:`adapt` (NumPy, readable, used by
    :meth:`omega_dot_numpy`); the four laws of the paper also run as one compiled kernel,
    which :meth:`omega_dot` calls with the gains read from :attr:`p` on every tick.
    """

    name = "base"

    def __init__(self, p: dict):
        self.k1 = p["ATT_K1"]
        self.layer = p["ATT_BLAYER"]
        self.p = p
        self._last = None

    def eta_ddot(self, z1, z1_dot, eta_d_ddot) -> np.ndarray:
        raise NotImplementedError

    def adapt(self, dt, j, z1, z1_dot) -> np.ndarray:
        """Extra omega_dot term (adaptive estimate); none by default."""
        return np.zeros(3)

    def surface(self, z1, z1_dot) -> np.ndarray:
        """The law's sliding (or last backstepping) variable, for logs and tests."""
        return z1_dot + self.k1 * z1

    def kernel_args(self) -> tuple | None:
        """(law number, g0, g1, g2, adapt, gamma_d) for the compiled kernel; None: no kernel."""
        return None

    @property
    def last_z1(self) -> np.ndarray:
        """z1 (eq. 18) of the last tick."""
        if self._last is None:
            raise AttributeError("last_z1: no tick yet")
        return self._last[1]

    @property
    def last_z1_dot(self) -> np.ndarray:
        """z1_dot (eq. 19) of the last tick."""
        if self._last is None:
            raise AttributeError("last_z1_dot: no tick yet")
        return self._last[2]

    def omega_dot(self, dt, eta, omega, eta_d, eta_d_dot, eta_d_ddot) -> np.ndarray:
        args = self.kernel_args()
        if args is None:
            return self.omega_dot_numpy(dt, eta, omega, eta_d, eta_d_dot, eta_d_ddot)
        law, g0, g1, g2, adapt, gamma_d = args
        out = np.empty((4, 3))
        d_hat = self.d_hat if adapt else _NO_ESTIMATE
        _omega_dot(law, dt, eta, omega, eta_d, eta_d_dot, eta_d_ddot, self.k1, self.layer,
                   g0, g1, g2, adapt, gamma_d, d_hat, out)
        self._last = out
        if adapt:
            self.d_hat = out[3]
        return out[0]

    def omega_dot_numpy(self, dt, eta, omega, eta_d, eta_d_dot, eta_d_ddot) -> np.ndarray:
        """:meth:`omega_dot` from :meth:`eta_ddot` and :meth:`adapt`, in NumPy."""
        phi, theta = eta[0], eta[1]
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        p, q, r = omega[0], omega[1], omega[2]
        tt = st / ct
        eta_dot = np.array([p + (sf * q + cf * r) * tt, cf * q - sf * r, (sf * q + cf * r) / ct])
        j, j_dot = euler_rate_matrices(phi, theta, eta_dot[0], eta_dot[1])
        z1 = np.array([eta[0] - eta_d[0], eta[1] - eta_d[1], wrap(eta[2] - eta_d[2])])
        z1_dot = eta_dot - eta_d_dot
        self._last = (None, z1, z1_dot)
        a = self.eta_ddot(z1, z1_dot, eta_d_ddot) - j_dot @ omega
        # J^-1 of eq. (4), written out.
        inv = np.array([a[0] - st * a[2], cf * a[1] + sf * ct * a[2], -sf * a[1] + cf * ct * a[2]])
        return inv - self.adapt(dt, j, z1, z1_dot)


class Backstepping(AttitudeLaw):
    name = "bs"

    def kernel_args(self):
        return _BS, self.p["ATT_K2"], 0.0, 0.0, 0, 0.0

    def eta_ddot(self, z1, z1_dot, eta_d_ddot):
        k1, k2 = self.k1, self.p["ATT_K2"]
        z2 = z1_dot + k1 * z1
        return eta_d_ddot - k1 * z1_dot - z1 - k2 * z2


class SlidingMode(AttitudeLaw):
    name = "smc"

    def kernel_args(self):
        p = self.p
        return _SMC, p["SMC_LAMBDA"], p["SMC_K"], p["ATT_ZETA"], 0, 0.0

    def surface(self, z1, z1_dot):
        return z1_dot + self.p["SMC_LAMBDA"] * z1

    def eta_ddot(self, z1, z1_dot, eta_d_ddot):
        lam = self.p["SMC_LAMBDA"]
        s = z1_dot + lam * z1
        return (eta_d_ddot - lam * z1_dot - self.p["SMC_K"] * s
                - self.p["ATT_ZETA"] * switching(s, self.layer))


class BSMC1(AttitudeLaw):
    name = "bsmc1"

    def kernel_args(self):
        p = self.p
        return _BSMC1, p["ATT_LAMBDA1"], p["ATT_H1"], p["ATT_ZETA"], 0, 0.0

    def surface(self, z1, z1_dot):
        return self.p["ATT_LAMBDA1"] * z1 + z1_dot + self.k1 * z1

    def eta_ddot(self, z1, z1_dot, eta_d_ddot):
        lam = self.p["ATT_LAMBDA1"]
        s = self.surface(z1, z1_dot)
        return (eta_d_ddot - self.k1 * z1_dot - lam * z1_dot - self.p["ATT_H1"] * s
                - self.p["ATT_ZETA"] * switching(s, self.layer))


class BSMC2(AttitudeLaw):
    name = "bsmc2"

    def __init__(self, p: dict):
        super().__init__(p)
        self.d_hat = np.zeros(3)

    def kernel_args(self):
        p = self.p
        return (_BSMC2, p["ATT_ZETA0"], p["ATT_H1"], p["ATT_H2"], p["ATT_ADAPT"],
                p["ATT_GAMMA_D"])

    def eta_ddot(self, z1, z1_dot, eta_d_ddot):
        z2 = z1_dot + self.k1 * z1
        zeta = self.p["ATT_ZETA0"] + float(np.max(np.abs(z1)))  # eq. (46)
        return (eta_d_ddot - self.k1 * z1_dot - self.p["ATT_H1"] * z1 - self.p["ATT_H2"] * z2
                - zeta * switching(z2, self.layer))

    def adapt(self, dt, j, z1, z1_dot):
        if not self.p["ATT_ADAPT"]:
            return np.zeros(3)
        z2 = z1_dot + self.k1 * z1
        d = self.d_hat.copy()
        self.d_hat = self.d_hat + dt * self.p["ATT_GAMMA_D"] * (j.T @ z2)  # eq. (51)
        return d


LAWS = {cls.name: cls for cls in (Backstepping, SlidingMode, BSMC1, BSMC2)}
