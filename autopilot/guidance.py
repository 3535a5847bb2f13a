"""Trajectory guider (paper section 3.4; the law of spec section 7, ours, not the paper's).

From the reference (position, velocity, acceleration in NED) and the measured state, a
spring-damper cascade gives the commanded velocity v_c and acceleration a_c; from them the
desired attitude eta_d = (phi_d, theta_d, psi_d) with its first and second derivatives and the
desired body velocity nu_d (x and z components: there is no lateral force, v is free).

    e_p = p - p_r,  v_c = p_r_dot - sigma1 e_p  (|v_c| <= V_max)
    a_c = v_c_dot - sigma2 (p_dot - v_c)
    chi_c = atan2(v_cE, v_cN),  psi_d = chi_c - beta_m - c_psi e_perp
    theta_d = atan2(-v_D, |v_NE|) of v_c, or of the reference (GUID_PITCH_REF)
    phi_d = -c_phi e_perp + atan(|v_cNE| chi_c_dot / g)   (bank feed-forward: GUID_PHI_FF)

beta_m is the measured sideslip, filtered: the airship turns by sideslipping, so the heading
that flies the course is the course less the crab. e_perp is the horizontal velocity error to
the right of chi_c (m/s). The attitude command's second derivative comes from a filtered
difference of its first derivative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airship.constants import DEG, G0


@dataclass(frozen=True)
class GuidanceGains:
    """The guider's constants in SI (rad, s); defaults live in the parameter table only."""

    sigma1: float
    sigma2: float
    c_psi: float
    c_phi: float
    phi_ff: bool
    pitch_ref: bool
    v_max: float
    psi_max: float
    beta_tau: float
    dd_tau: float

    @classmethod
    def from_params(cls, p: dict) -> "GuidanceGains":
        return cls(sigma1=p["GUID_SIGMA1"], sigma2=p["GUID_SIGMA2"],
                   c_psi=p["GUID_C_PSI"] * DEG, c_phi=p["GUID_C_PHI"] * DEG,
                   phi_ff=bool(p["GUID_PHI_FF"]), pitch_ref=bool(p["GUID_PITCH_REF"]),
                   v_max=p["GUID_VMAX"], psi_max=p["GUID_PSI_MAX"] * DEG,
                   beta_tau=p["GUID_BETA_TAU"], dd_tau=p["GUID_DD_TAU"])


@dataclass(frozen=True)
class GuidanceOutput:
    eta_d: np.ndarray       # (3,) rad
    eta_d_dot: np.ndarray   # (3,) rad/s
    eta_d_ddot: np.ndarray  # (3,) rad/s^2
    v_c: np.ndarray         # (3,) NED m/s
    a_c: np.ndarray         # (3,) NED m/s^2
    e_p: np.ndarray         # (3,) NED m


def wrap(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Guidance:
    """The trajectory guider; call :meth:`step` once per tick with the tick's time step."""

    def __init__(self, gains: GuidanceGains):
        self.g = gains
        self.beta_f: float | None = None
        self.psi_prev: float | None = None
        self.rate_f: np.ndarray | None = None
        self.ddot = np.zeros(3)

    def step(self, dt: float, p_n, v_n, beta_m: float, p_r, v_r, a_r) -> GuidanceOutput:
        g = self.g
        e_p = p_n - p_r
        e_v = v_n - v_r
        v_c = v_r - g.sigma1 * e_p
        v_c_dot = a_r - g.sigma1 * e_v
        speed = float(np.linalg.norm(v_c))
        if speed > g.v_max:
            v_c = v_c * (g.v_max / speed)
            v_c_dot = v_c_dot * (g.v_max / speed)
        a_c = v_c_dot - g.sigma2 * (v_n - v_c)
        # Sideslip filter (first order, exact discretisation).
        if self.beta_f is None or g.beta_tau == 0.0:
            self.beta_f = beta_m
        else:
            self.beta_f += (1.0 - math.exp(-dt / g.beta_tau)) * (beta_m - self.beta_f)
        h2 = v_c[0] ** 2 + v_c[1] ** 2
        h = math.sqrt(h2)
        if h > 0.5:
            chi = math.atan2(v_c[1], v_c[0])
            chi_dot = (v_c[0] * a_c[1] - v_c[1] * a_c[0]) / h2
            e_perp = -math.sin(chi) * (v_n[0] - v_c[0]) + math.cos(chi) * (v_n[1] - v_c[1])
            corr = max(-g.psi_max, min(g.psi_max, g.c_psi * e_perp))
            psi = chi - self.beta_f - corr
        else:  # hovering: hold the heading
            chi_dot, e_perp = 0.0, 0.0
            psi = self.psi_prev if self.psi_prev is not None else 0.0
        if self.psi_prev is not None:  # unwrap against the previous command
            psi = self.psi_prev + wrap(psi - self.psi_prev)
        self.psi_prev = psi
        # Pitch on the path angle of v_c (spec section 7), or of the reference: then the
        # height error goes to the velocity loop (w_d, vectored thrust) instead of asking the
        # weakest attitude axis (elevators against the pendulum) to correct it.
        pv, pa = (v_r, a_r) if g.pitch_ref else (v_c, a_c)
        ph2 = pv[0] ** 2 + pv[1] ** 2
        ph = math.sqrt(ph2)
        vd = pv[2]
        theta = math.atan2(-vd, ph)
        h_dot = (pv[0] * pa[0] + pv[1] * pa[1]) / ph if ph > 0.5 else 0.0
        theta_dot = (ph * -pa[2] + vd * h_dot) / (ph2 + vd * vd) if ph2 + vd * vd > 0 else 0.0
        phi = -g.c_phi * e_perp
        if g.phi_ff:
            # The hull hangs below its CV like a pendulum: in a steady turn it banks to
            # atan(V chi_dot / g); commanding wings level would spend the roll authority.
            phi += math.atan(h * chi_dot / G0)
        eta_d = np.array([phi, theta, psi])
        rate = np.array([0.0, theta_dot, chi_dot])
        if self.rate_f is None:
            self.rate_f = rate.copy()
        else:
            k = 1.0 - math.exp(-dt / g.dd_tau)
            prev = self.rate_f.copy()
            self.rate_f += k * (rate - self.rate_f)
            self.ddot = (self.rate_f - prev) / dt
        return GuidanceOutput(eta_d, rate, self.ddot.copy(), v_c, a_c, e_p)
