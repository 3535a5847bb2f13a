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

from autopilot.guidance import wrap


def switching(s: np.ndarray, layer: float) -> np.ndarray:
    """sgn(s), or sat(s / layer) with a boundary layer."""
    if layer <= 0.0:
        return np.sign(s)
    return np.clip(s / layer, -1.0, 1.0)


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


class AttitudeLaw:
    """Interface: ``omega_dot(...)`` gives omega_dot_d (3,) in rad/s^2."""

    name = "base"

    def __init__(self, p: dict):
        self.k1 = p["ATT_K1"]
        self.layer = p["ATT_BLAYER"]
        self.p = p

    def eta_ddot(self, z1, z1_dot, eta_d_ddot) -> np.ndarray:
        raise NotImplementedError

    def adapt(self, dt, j, z1, z1_dot) -> np.ndarray:
        """Extra omega_dot term (adaptive estimate); none by default."""
        return np.zeros(3)

    def surface(self, z1, z1_dot) -> np.ndarray:
        """The law's sliding (or last backstepping) variable, for logs and tests."""
        return z1_dot + self.k1 * z1

    def omega_dot(self, dt, eta, omega, eta_d, eta_d_dot, eta_d_ddot) -> np.ndarray:
        phi, theta = eta[0], eta[1]
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        p, q, r = omega[0], omega[1], omega[2]
        tt = st / ct
        eta_dot = np.array([p + (sf * q + cf * r) * tt, cf * q - sf * r, (sf * q + cf * r) / ct])
        j, j_dot = euler_rate_matrices(phi, theta, eta_dot[0], eta_dot[1])
        z1 = np.array([eta[0] - eta_d[0], eta[1] - eta_d[1], wrap(eta[2] - eta_d[2])])
        z1_dot = eta_dot - eta_d_dot
        self.last_z1, self.last_z1_dot = z1, z1_dot
        a = self.eta_ddot(z1, z1_dot, eta_d_ddot) - j_dot @ omega
        # J^-1 of eq. (4), written out.
        inv = np.array([a[0] - st * a[2], cf * a[1] + sf * ct * a[2], -sf * a[1] + cf * ct * a[2]])
        return inv - self.adapt(dt, j, z1, z1_dot)


class Backstepping(AttitudeLaw):
    name = "bs"

    def eta_ddot(self, z1, z1_dot, eta_d_ddot):
        k1, k2 = self.k1, self.p["ATT_K2"]
        z2 = z1_dot + k1 * z1
        return eta_d_ddot - k1 * z1_dot - z1 - k2 * z2


class SlidingMode(AttitudeLaw):
    name = "smc"

    def surface(self, z1, z1_dot):
        return z1_dot + self.p["SMC_LAMBDA"] * z1

    def eta_ddot(self, z1, z1_dot, eta_d_ddot):
        lam = self.p["SMC_LAMBDA"]
        s = z1_dot + lam * z1
        return (eta_d_ddot - lam * z1_dot - self.p["SMC_K"] * s
                - self.p["ATT_ZETA"] * switching(s, self.layer))


class BSMC1(AttitudeLaw):
    name = "bsmc1"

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
