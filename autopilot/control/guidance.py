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
from numba import njit

from airship.physics.constants import DEG, G0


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

    def packed(self) -> np.ndarray:
        """The gains as the float array the compiled guider reads (booleans as 0 or 1)."""
        return np.array([self.sigma1, self.sigma2, self.c_psi, self.c_phi,
                         1.0 if self.phi_ff else 0.0, 1.0 if self.pitch_ref else 0.0,
                         self.v_max, self.psi_max, self.beta_tau, self.dd_tau], dtype=float)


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


wrap_jit = njit(cache=True)(wrap)
""":func:`wrap` for compiled code."""

# The guider's state, one float array: the filtered sideslip, the previous heading command,
# the filtered command rate (each with a flag: 0 before the first tick) and the command's second
# derivative.
_S_HAS_BETA, _S_BETA, _S_HAS_PSI, _S_PSI, _S_HAS_RATE = 0, 1, 2, 3, 4
_S_RATE, _S_DDOT = 5, 8  # offsets of the two 3-vectors
_S_LEN = 11


@njit(cache=True)
def _guidance_step(dt, p_n, v_n, beta_m, p_r, v_r, a_r, gains, s, out):
    """One tick of the guider (the equations of the module docstring) on the state ``s``.

    ``gains`` is :meth:`GuidanceGains.packed`; ``out`` (6, 3) receives the rows eta_d,
    eta_d_dot, eta_d_ddot, v_c, a_c, e_p.
    """
    sigma1, sigma2, c_psi, c_phi = gains[0], gains[1], gains[2], gains[3]
    phi_ff, pitch_ref, v_max, psi_max = gains[4], gains[5], gains[6], gains[7]
    beta_tau, dd_tau = gains[8], gains[9]
    e_p, v_c, a_c = out[5], out[3], out[4]
    v_c_dot = np.empty(3)
    for i in range(3):
        e_p[i] = p_n[i] - p_r[i]
        v_c[i] = v_r[i] - sigma1 * e_p[i]
        v_c_dot[i] = a_r[i] - sigma1 * (v_n[i] - v_r[i])
    speed = math.sqrt(v_c[0] * v_c[0] + v_c[1] * v_c[1] + v_c[2] * v_c[2])
    if speed > v_max:
        for i in range(3):
            v_c[i] = v_c[i] * (v_max / speed)
            v_c_dot[i] = v_c_dot[i] * (v_max / speed)
    for i in range(3):
        a_c[i] = v_c_dot[i] - sigma2 * (v_n[i] - v_c[i])
    # Sideslip filter (first order, exact discretisation).
    if s[_S_HAS_BETA] == 0.0 or beta_tau == 0.0:
        s[_S_BETA] = beta_m
        s[_S_HAS_BETA] = 1.0
    else:
        s[_S_BETA] += (1.0 - math.exp(-dt / beta_tau)) * (beta_m - s[_S_BETA])
    h2 = v_c[0] ** 2 + v_c[1] ** 2
    h = math.sqrt(h2)
    if h > 0.5:
        chi = math.atan2(v_c[1], v_c[0])
        chi_dot = (v_c[0] * a_c[1] - v_c[1] * a_c[0]) / h2
        e_perp = -math.sin(chi) * (v_n[0] - v_c[0]) + math.cos(chi) * (v_n[1] - v_c[1])
        corr = max(-psi_max, min(psi_max, c_psi * e_perp))
        psi = chi - s[_S_BETA] - corr
    else:  # hovering: hold the heading
        chi_dot, e_perp = 0.0, 0.0
        psi = s[_S_PSI] if s[_S_HAS_PSI] != 0.0 else 0.0
    if s[_S_HAS_PSI] != 0.0:  # unwrap against the previous command
        psi = s[_S_PSI] + wrap_jit(psi - s[_S_PSI])
    s[_S_PSI] = psi
    s[_S_HAS_PSI] = 1.0
    # Pitch on the path angle of v_c (spec section 7), or of the reference: then the
    # height error goes to the velocity loop (w_d, vectored thrust) instead of asking the
    # weakest attitude axis (elevators against the pendulum) to correct it.
    if pitch_ref != 0.0:
        pv0, pv1, vd, pa0, pa1, pa2 = v_r[0], v_r[1], v_r[2], a_r[0], a_r[1], a_r[2]
    else:
        pv0, pv1, vd, pa0, pa1, pa2 = v_c[0], v_c[1], v_c[2], a_c[0], a_c[1], a_c[2]
    ph2 = pv0 ** 2 + pv1 ** 2
    ph = math.sqrt(ph2)
    theta = math.atan2(-vd, ph)
    h_dot = (pv0 * pa0 + pv1 * pa1) / ph if ph > 0.5 else 0.0
    theta_dot = (ph * -pa2 + vd * h_dot) / (ph2 + vd * vd) if ph2 + vd * vd > 0 else 0.0
    phi = -c_phi * e_perp
    if phi_ff != 0.0:
        # The hull hangs below its CV like a pendulum: in a steady turn it banks to
        # atan(V chi_dot / g); commanding wings level would spend the roll authority.
        phi += math.atan(h * chi_dot / G0)
    out[0, 0], out[0, 1], out[0, 2] = phi, theta, psi
    out[1, 0], out[1, 1], out[1, 2] = 0.0, theta_dot, chi_dot
    # The command's second derivative: filtered difference of its rate.
    if s[_S_HAS_RATE] == 0.0:
        for i in range(3):
            s[_S_RATE + i] = out[1, i]
        s[_S_HAS_RATE] = 1.0
    else:
        k = 1.0 - math.exp(-dt / dd_tau)
        for i in range(3):
            prev = s[_S_RATE + i]
            s[_S_RATE + i] += k * (out[1, i] - s[_S_RATE + i])
            s[_S_DDOT + i] = (s[_S_RATE + i] - prev) / dt
    for i in range(3):
        out[2, i] = s[_S_DDOT + i]


class Guidance:
    """The trajectory guider; call :meth:`step` once per tick with the tick's time step."""

    def __init__(self, gains: GuidanceGains):
        self.g = gains
        self._s = np.zeros(_S_LEN)

    @property
    def g(self) -> GuidanceGains:
        """The gains; assigning new ones takes effect from the next tick, the filters carry on."""
        return self._g

    @g.setter
    def g(self, gains: GuidanceGains) -> None:
        self._g = gains
        self._gv = gains.packed()

    @property
    def beta_f(self) -> float | None:
        """The filtered sideslip (rad); None before the first tick."""
        return float(self._s[_S_BETA]) if self._s[_S_HAS_BETA] else None

    @beta_f.setter
    def beta_f(self, value: float | None) -> None:
        self._s[_S_HAS_BETA] = value is not None
        self._s[_S_BETA] = 0.0 if value is None else value

    @property
    def psi_prev(self) -> float | None:
        """The previous heading command (rad, unwrapped); None before the first tick."""
        return float(self._s[_S_PSI]) if self._s[_S_HAS_PSI] else None

    @psi_prev.setter
    def psi_prev(self, value: float | None) -> None:
        self._s[_S_HAS_PSI] = value is not None
        self._s[_S_PSI] = 0.0 if value is None else value

    @property
    def rate_f(self) -> np.ndarray | None:
        """The filtered command rate (3,) (the filter's own state); None before the first tick."""
        return self._s[_S_RATE:_S_RATE + 3] if self._s[_S_HAS_RATE] else None

    @rate_f.setter
    def rate_f(self, value) -> None:
        self._s[_S_HAS_RATE] = value is not None
        self._s[_S_RATE:_S_RATE + 3] = 0.0 if value is None else value

    @property
    def ddot(self) -> np.ndarray:
        """The command's second derivative (3,) of the last tick."""
        return self._s[_S_DDOT:_S_DDOT + 3].copy()

    @ddot.setter
    def ddot(self, value) -> None:
        self._s[_S_DDOT:_S_DDOT + 3] = value

    def step(self, dt: float, p_n, v_n, beta_m: float, p_r, v_r, a_r) -> GuidanceOutput:
        out = np.empty((6, 3))
        _guidance_step(dt, p_n, v_n, beta_m, p_r, v_r, a_r, self._gv, self._s, out)
        return GuidanceOutput(out[0], out[1], out[2], out[3], out[4], out[5])
