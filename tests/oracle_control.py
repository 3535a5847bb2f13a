"""NumPy forms of the control laws, written from the paper's equations with matrices: the
oracles the compiled blocks of ``autopilot.control`` are tested against.

Attitude laws (paper section 3.2, docs/spec/control.md §11): each gives the desired eta_ddot
from z1 = eta - eta_d (eq. 18) and z1_dot = J omega - eta_d_dot (eq. 19), and
omega_dot_d = J^-1 (eta_ddot - J_dot omega) (eq. 39), BSMC2 less its adaptive estimate
(eqs. 41, 51).
"""

from __future__ import annotations

import math

import numpy as np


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


def eta_ddot(name: str, p: dict, z1, z1_dot, dd) -> np.ndarray:
    """The desired eta_ddot of law ``name`` with the parameters ``p``."""
    k1, layer = p["ATT_K1"], p["ATT_BLAYER"]
    z2 = z1_dot + k1 * z1
    if name == "bs":
        return dd - k1 * z1_dot - z1 - p["ATT_K2"] * z2
    if name == "smc":
        lam = p["SMC_LAMBDA"]
        s = z1_dot + lam * z1
        return dd - lam * z1_dot - p["SMC_K"] * s - p["ATT_ZETA"] * switching(s, layer)
    if name == "bsmc1":
        lam = p["ATT_LAMBDA1"]
        s = lam * z1 + z1_dot + k1 * z1                                    # eq. (29)
        return dd - k1 * z1_dot - lam * z1_dot - p["ATT_H1"] * s - p["ATT_ZETA"] * switching(
            s, layer)
    zeta = p["ATT_ZETA0"] + float(np.max(np.abs(z1)))                      # eq. (46)
    return dd - k1 * z1_dot - p["ATT_H1"] * z1 - p["ATT_H2"] * z2 - zeta * switching(z2, layer)


class Law:
    """One attitude law in NumPy with its adaptive estimate (BSMC2) as state."""

    def __init__(self, name: str, p: dict):
        self.name, self.p = name, p
        self.d_hat = np.zeros(3)
        self.z1 = self.z1_dot = None

    def omega_dot(self, dt, eta, omega, eta_d, eta_d_dot, eta_d_ddot) -> np.ndarray:
        phi, theta = eta[0], eta[1]
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        p, q, r = omega
        tt = st / ct
        eta_dot = np.array([p + (sf * q + cf * r) * tt, cf * q - sf * r, (sf * q + cf * r) / ct])
        j, j_dot = euler_rate_matrices(phi, theta, eta_dot[0], eta_dot[1])
        yaw = (eta[2] - eta_d[2] + math.pi) % (2.0 * math.pi) - math.pi
        z1 = np.array([eta[0] - eta_d[0], eta[1] - eta_d[1], yaw])
        z1_dot = eta_dot - eta_d_dot
        self.z1, self.z1_dot = z1, z1_dot
        a = eta_ddot(self.name, self.p, z1, z1_dot, eta_d_ddot) - j_dot @ omega
        out = np.linalg.solve(j, a)                                        # eq. (39)
        if self.name == "bsmc2" and self.p["ATT_ADAPT"]:
            d = self.d_hat.copy()
            z2 = z1_dot + self.p["ATT_K1"] * z1
            self.d_hat = self.d_hat + dt * self.p["ATT_GAMMA_D"] * (j.T @ z2)  # eq. (51)
            out = out - d
        return out
