"""Trajectory guider (paper section 3.4; the project's law, docs/spec/guidance.md §7).

From the reference (position, velocity, acceleration in NED) and the measured state, a
spring-damper cascade gives the commanded velocity v_c and acceleration a_c; from them the
desired attitude eta_d = (phi_d, theta_d, psi_d) with its first and second derivatives.

    e_p = p - p_r,  v_c = p_r_dot - sigma1 e_p  (|v_c| <= V_max)
    a_c = v_c_dot - sigma2 (p_dot - v_c)
    chi_c = atan2(v_cE, v_cN),  psi_d = chi_c - beta_m - c_psi e_perp
    theta_d = atan2(-v_D, |v_NE|) of v_c, or of the reference (GUID_PITCH_REF)
    phi_d = -c_phi e_perp + atan(|v_cNE| chi_c_dot / g)   (bank feed-forward: GUID_PHI_FF)

beta_m is the measured sideslip, filtered: the airship turns by sideslipping, so the heading
that flies the course is the course less the crab. e_perp is the horizontal velocity error to
the right of chi_c (m/s). The attitude command's second derivative comes from a filtered
difference of its first derivative.

The block: :data:`GAINS` and :data:`STATE` (structured records), :func:`gains` (from the
parameter table), :func:`step` (compiled, one tick) returning a :class:`Command`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from airship.physics import dynamics as D
from airship.physics import frames
from airship.physics import vehicle as V
from airship.physics.constants import DEG, G0

GAINS = np.dtype([
    ("sigma1", np.float64),     # 1/s, position loop
    ("sigma2", np.float64),     # 1/s, velocity loop
    ("c_psi", np.float64),      # rad s/m, heading per cross-track velocity error
    ("c_phi", np.float64),      # rad s/m, bank per cross-track velocity error
    ("phi_ff", np.bool_),       # bank feed-forward on
    ("pitch_ref", np.bool_),    # pitch on the reference's path angle (else on v_c's)
    ("v_max", np.float64),      # m/s, bound on |v_c|
    ("psi_max", np.float64),    # rad, bound on the heading correction
    ("beta_tau", np.float64),   # s, sideslip filter (0: none)
    ("dd_tau", np.float64),     # s, filter of the command rate's derivative
    ("bank_free", np.bool_),    # the bank floats on the pendulum (GUID_BANK_FREE)
    ("bank_tau", np.float64),   # s, filter of the floating bank
    ("bank_max", np.float64),   # rad, bound on the floating bank
])
"""The guider's constants, SI."""

STATE = np.dtype([
    ("has_beta", np.bool_), ("beta", np.float64),      # the filtered sideslip, rad
    ("has_psi", np.bool_), ("psi", np.float64),        # the last heading command, unwrapped
    ("has_rate", np.bool_), ("rate", np.float64, 3),   # the filtered command rate, rad/s
    ("ddot", np.float64, 3),                           # the command's second derivative
    ("bank", np.float64),                              # the floating bank, rad
])
"""What the guider carries from tick to tick (all False / zero before the first)."""


class Command(NamedTuple):
    """One tick's output of the guider (NED for v_c, a_c, e_p; rad for the attitude)."""

    eta_d: np.ndarray       # (3,) rad
    eta_d_dot: np.ndarray   # (3,) rad/s
    eta_d_ddot: np.ndarray  # (3,) rad/s^2
    v_c: np.ndarray         # (3,) m/s
    a_c: np.ndarray         # (3,) m/s^2
    e_p: np.ndarray         # (3,) m


def gains(p: dict) -> np.ndarray:
    """The :data:`GAINS` record (shape (1,)) of a validated parameter set."""
    g = np.zeros(1, GAINS)
    g["sigma1"], g["sigma2"] = p["GUID_SIGMA1"], p["GUID_SIGMA2"]
    g["c_psi"], g["c_phi"] = p["GUID_C_PSI"] * DEG, p["GUID_C_PHI"] * DEG
    g["phi_ff"], g["pitch_ref"] = bool(p["GUID_PHI_FF"]), bool(p["GUID_PITCH_REF"])
    g["v_max"], g["psi_max"] = p["GUID_VMAX"], p["GUID_PSI_MAX"] * DEG
    g["beta_tau"], g["dd_tau"] = p["GUID_BETA_TAU"], p["GUID_DD_TAU"]
    g["bank_free"] = bool(p["GUID_BANK_FREE"])
    g["bank_tau"], g["bank_max"] = p["GUID_BANK_TAU"], p["GUID_BANK_MAX"] * DEG
    return g


@njit(cache=True)
def bank_for_moment(g, s, dt, roll_moment, theta, w_zg):
    """The bank at which the pendulum carries ``roll_moment`` (N m), filtered and bounded
    (§7.11): the hull's weight W acts z_G below its centre of volume, so a bank phi gives the
    roll moment -W z_G sin(phi) cos(theta), and a roll moment L is held by banking to
    sin(phi_b) = L / (W z_G cos(theta)) instead of by the surfaces."""
    c = math.cos(theta)
    x = roll_moment / (w_zg * c) if w_zg * c > 0.0 else 0.0
    target = math.asin(min(1.0, max(-1.0, x)))
    target = min(g.bank_max, max(-g.bank_max, target))
    if g.bank_tau > 0.0:
        s.bank += (1.0 - math.exp(-dt / g.bank_tau)) * (target - s.bank)
    else:
        s.bank = target
    return s.bank


@njit(cache=True)
def floating_bank(g, s, dt, act, airspeed, f_hat, M, theta, P):
    """The floating bank (§7.11) for the roll moment of the last command ``act`` (7,) at the
    measured ``airspeed`` and of the estimated disturbance M ``f_hat`` (6,)."""
    qbar = 0.5 * P[V.I_RHO] * airspeed**2
    roll = D.f_control(act, qbar, P)[D.AX_L]
    for j in range(6):
        roll += M[D.AX_L, j] * f_hat[j]
    return bank_for_moment(g, s, dt, roll, theta, P[V.I_W] * P[V.I_ZG])


@njit(cache=True)
def _cascade(g, p_n, v_n, p_r, v_r, a_r, v_c, a_c, e_p):
    """The spring-damper cascade (§7.2): v_c, a_c and e_p, in place."""
    v_c_dot = np.empty(3)
    for i in range(3):
        e_p[i] = p_n[i] - p_r[i]
        v_c[i] = v_r[i] - g.sigma1 * e_p[i]
        v_c_dot[i] = a_r[i] - g.sigma1 * (v_n[i] - v_r[i])
    speed = math.sqrt(v_c[0] * v_c[0] + v_c[1] * v_c[1] + v_c[2] * v_c[2])
    if speed > g.v_max:
        for i in range(3):
            v_c[i] = v_c[i] * (g.v_max / speed)
            v_c_dot[i] = v_c_dot[i] * (g.v_max / speed)
    for i in range(3):
        a_c[i] = v_c_dot[i] - g.sigma2 * (v_n[i] - v_c[i])


@njit(cache=True)
def _heading(g, s, v_n, v_c, a_c):
    """Course, heading (unwrapped against the last one) and cross-track error (§7.4):
    (psi_d, chi_c_dot, e_perp, |v_c horizontal|)."""
    h2 = v_c[0] ** 2 + v_c[1] ** 2
    h = math.sqrt(h2)
    if h > 0.5:
        chi = math.atan2(v_c[1], v_c[0])
        chi_dot = (v_c[0] * a_c[1] - v_c[1] * a_c[0]) / h2
        e_perp = -math.sin(chi) * (v_n[0] - v_c[0]) + math.cos(chi) * (v_n[1] - v_c[1])
        corr = max(-g.psi_max, min(g.psi_max, g.c_psi * e_perp))
        psi = chi - s.beta - corr
    else:  # hovering: hold the heading (§7.8)
        chi_dot, e_perp = 0.0, 0.0
        psi = s.psi if s.has_psi else 0.0
    if s.has_psi:  # unwrap against the previous command
        psi = s.psi + frames.wrap(psi - s.psi)
    s.psi = psi
    s.has_psi = True
    return psi, chi_dot, e_perp, h


@njit(cache=True)
def _pitch(g, v_r, a_r, v_c, a_c):
    """Pitch on the path angle of v_c, or of the reference (§7.5): then the height error goes
    to the velocity loop (w_d, vectored thrust) instead of asking the weakest attitude axis
    (elevators against the pendulum) to correct it. Returns (theta_d, theta_d_dot)."""
    if g.pitch_ref:
        pv0, pv1, vd, pa0, pa1, pa2 = v_r[0], v_r[1], v_r[2], a_r[0], a_r[1], a_r[2]
    else:
        pv0, pv1, vd, pa0, pa1, pa2 = v_c[0], v_c[1], v_c[2], a_c[0], a_c[1], a_c[2]
    ph2 = pv0 ** 2 + pv1 ** 2
    ph = math.sqrt(ph2)
    theta = math.atan2(-vd, ph)
    h_dot = (pv0 * pa0 + pv1 * pa1) / ph if ph > 0.5 else 0.0
    theta_dot = (ph * -pa2 + vd * h_dot) / (ph2 + vd * vd) if ph2 + vd * vd > 0 else 0.0
    return theta, theta_dot


@njit(cache=True)
def _second_derivative(g, s, dt, rate, ddot):
    """The command's second derivative: a filtered difference of its rate (§7.7)."""
    if not s.has_rate:
        for i in range(3):
            s.rate[i] = rate[i]
        s.has_rate = True
    else:
        k = 1.0 - math.exp(-dt / g.dd_tau)
        for i in range(3):
            prev = s.rate[i]
            s.rate[i] += k * (rate[i] - s.rate[i])
            s.ddot[i] = (s.rate[i] - prev) / dt
    for i in range(3):
        ddot[i] = s.ddot[i]


@njit(cache=True)
def step(g, s, dt, p_n, v_n, beta_m, p_r, v_r, a_r):
    """One tick of the guider (the equations of the module docstring).

    Parameters
    ----------
    g, s : :data:`GAINS` and :data:`STATE` records (``s`` is advanced in place).
    dt : float
        Time since the last tick, s (> 0).
    p_n, v_n : (3,)
        Measured position (m) and inertial velocity (m/s), NED.
    beta_m : float
        Measured sideslip, rad.
    p_r, v_r, a_r : (3,)
        The reference's position, velocity and acceleration, NED.

    Returns
    -------
    Command
    """
    v_c, a_c, e_p = np.empty(3), np.empty(3), np.empty(3)
    _cascade(g, p_n, v_n, p_r, v_r, a_r, v_c, a_c, e_p)
    # Sideslip filter (§7.3: first order, exact discretisation).
    if not s.has_beta or g.beta_tau == 0.0:
        s.beta = beta_m
        s.has_beta = True
    else:
        s.beta += (1.0 - math.exp(-dt / g.beta_tau)) * (beta_m - s.beta)
    psi, chi_dot, e_perp, h = _heading(g, s, v_n, v_c, a_c)
    theta, theta_dot = _pitch(g, v_r, a_r, v_c, a_c)
    phi = -g.c_phi * e_perp
    if g.phi_ff:
        # The hull hangs below its CV like a pendulum: in a steady turn it banks to
        # atan(V chi_dot / g); commanding wings level would spend the roll authority.
        phi += math.atan(h * chi_dot / G0)
    eta_d = np.empty(3)
    eta_d[0], eta_d[1], eta_d[2] = phi, theta, psi
    eta_d_dot = np.empty(3)
    eta_d_dot[0], eta_d_dot[1], eta_d_dot[2] = 0.0, theta_dot, chi_dot
    eta_d_ddot = np.empty(3)
    _second_derivative(g, s, dt, eta_d_dot, eta_d_ddot)
    return Command(eta_d, eta_d_dot, eta_d_ddot, v_c, a_c, e_p)
