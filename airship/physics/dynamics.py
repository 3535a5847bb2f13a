"""The dynamics terms of the airship model (paper eq. 5; docs/spec/vehicle.md §3,
docs/spec/dynamics.md §4).

Every term is a pure compiled function of the state and the packed profile ``P`` (see
:mod:`airship.physics.vehicle`), returning a tuple of generalised force components in body axes
at the CV: ``(X, Y, Z, L, M, N)`` in N and N m (``f_wind`` returns forces only; n_w = 0). The plant
(``sitl``) and the controller's nominal model (``autopilot``) both build on these; what makes
the plant differ from the model (uncertainty, wind, disturbance) lives in ``sitl`` only; the
actuators' dynamics, part of the vehicle's configuration, are :mod:`airship.physics.actuators`.

Actuator vector ``act`` (physical inputs, docs/spec/dynamics.md §4), indices ``A_*``:
``[T_p, T_s, mu, d_eL, d_eR, d_rU, d_rB]`` in N, N, rad, rad, rad, rad, rad.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from airship.physics import frames
from airship.physics import state as S
from airship.physics import vehicle as V
from airship.physics.vehicle import VehicleProfile

A_TP, A_TS, A_MU, A_EL, A_ER, A_RU, A_RB = range(7)
N_ACT = 7
ACT_NAMES = ("T_p_N", "T_s_N", "mu_rad", "d_eL_rad", "d_eR_rad", "d_rU_rad", "d_rB_rad")

AXIS_NAMES = ("X", "Y", "Z", "L", "M", "N")
AX_X, AX_Y, AX_Z, AX_L, AX_M, AX_N = range(6)
"""Indices of the generalised force components (and of nu: u, v, w, p, q, r)."""


def mass_matrix(profile: VehicleProfile) -> np.ndarray:
    """M_a = M_RB + M_A, 6x6, kg and kg m^2 (paper eq. 5, docs/spec/vehicle.md §3)."""
    m = profile.m
    r_g = np.array([profile.x_g, 0.0, profile.z_g])
    s_rg = skew(r_g)
    i0 = np.array([
        [profile.ix, 0.0, -profile.ixz],
        [0.0, profile.iy, 0.0],
        [-profile.ixz, 0.0, profile.iz],
    ])
    a11, a22 = V.added_mass(profile)
    out = np.zeros((6, 6))
    out[:3, :3] = m * np.eye(3) + np.diag(a11)
    out[:3, 3:] = -m * s_rg
    out[3:, :3] = m * s_rg
    out[3:, 3:] = i0 + np.diag(a22)
    return out


def skew(a) -> np.ndarray:
    """S(a) with S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@njit(cache=True)
def air_data(ur, vr, wr, P):
    """Airspeed (m/s), dynamic pressure (Pa), angle of attack and sideslip (rad)."""
    va = math.sqrt(ur * ur + vr * vr + wr * wr)
    if va < P[V.I_VA_MIN]:
        return va, 0.0, 0.0, 0.0
    qbar = 0.5 * P[V.I_RHO] * va * va
    alpha = math.atan2(wr, ur)
    beta = math.asin(min(1.0, max(-1.0, vr / va)))
    return va, qbar, alpha, beta


@njit(cache=True)
def f_aero(ur, vr, wr, p, q, r, P):
    """Hull aerodynamics from the air-relative velocity (docs/spec/dynamics.md §4)."""
    va, qbar, alpha, beta = air_data(ur, vr, wr, P)
    if qbar == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    s2a, s2b = math.sin(2.0 * alpha), math.sin(2.0 * beta)
    ca2, cb2 = math.cos(0.5 * alpha), math.cos(0.5 * beta)
    lf = P[V.I_LF]
    z_damp = 2.0 * P[V.I_CZ1] * qbar * lf * q / va
    y_damp = -2.0 * P[V.I_CY1] * qbar * lf * r / va
    x = qbar * P[V.I_CX1] * ca * ca * cb * cb
    y = qbar * (P[V.I_CY1] * cb2 * s2b + P[V.I_CY3] * sb * abs(sb)) + y_damp
    z = qbar * (P[V.I_CZ1] * ca2 * s2a + P[V.I_CZ3] * sa * abs(sa)) + z_damp
    ll = -4.0 * abs(P[V.I_CZ1]) * P[V.I_RS] ** 2 * qbar * p / va
    m = qbar * (P[V.I_CM1] * ca2 * s2a + P[V.I_CM2] * s2a + P[V.I_CM3] * sa * abs(sa))
    m += lf * z_damp
    n = qbar * (P[V.I_CN1] * cb2 * s2b + P[V.I_CN2] * s2b + P[V.I_CN3] * sb * abs(sb))
    n -= lf * y_damp
    return x, y, z, ll, m, n


@njit(cache=True)
def f_kinetic(u, v, w, p, q, r, P):
    """Kinetic (Coriolis and centripetal) terms f_k, n_k (docs/spec/dynamics.md §4, Gomes form)."""
    m, xg, zg = P[V.I_M], P[V.I_XG], P[V.I_ZG]
    a1x, a1y, a1z = P[V.I_A11X] * u, P[V.I_A11Y] * v, P[V.I_A11Z] * w
    # w x v
    cx, cy, cz = q * w - r * v, r * u - p * w, p * v - q * u
    # w x r_G (r_G = [x_g, 0, z_g]) and w x (w x r_G)
    gx, gy, gz = q * zg, r * xg - p * zg, -q * xg
    ggx, ggy, ggz = q * gz - r * gy, r * gx - p * gz, p * gy - q * gx
    # w x (A11 v)
    ax, ay, az = q * a1z - r * a1y, r * a1x - p * a1z, p * a1y - q * a1x
    fx = -m * cx - m * ggx - ax
    fy = -m * cy - m * ggy - ay
    fz = -m * cz - m * ggz - az
    # I0 w with I0 = [[Ix, 0, -Ixz], [0, Iy, 0], [-Ixz, 0, Iz]]
    ixz = P[V.I_IXZ]
    hx = P[V.I_IX] * p - ixz * r + P[V.I_A22X] * p
    hy = P[V.I_IY] * q + P[V.I_A22Y] * q
    hz = -ixz * p + P[V.I_IZ] * r + P[V.I_A22Z] * r
    # -w x ((I0 + A22) w) - m r_G x (w x v)
    nx = -(q * hz - r * hy) - m * (0.0 * cz - zg * cy)
    ny = -(r * hx - p * hz) - m * (zg * cx - xg * cz)
    nz = -(p * hy - q * hx) - m * (xg * cy - 0.0 * cx)
    return fx, fy, fz, nx, ny, nz


@njit(cache=True)
def f_gravity(ex, ey, ez, P):
    """Gravity and buoyancy f_GB, n_GB; e = R^T [0, 0, 1] is down in body axes."""
    w, b = P[V.I_W], P[V.I_B]
    xg, zg = P[V.I_XG], P[V.I_ZG]
    net = w - b
    # r_G x (W e), r_G = [x_g, 0, z_g]
    return (net * ex, net * ey, net * ez,
            w * (0.0 * ez - zg * ey), w * (zg * ex - xg * ez), w * (xg * ey - 0.0 * ex))


@njit(cache=True)
def f_wind(v_b, w_b, vw_b, aw_b, P):
    """Wind-induced force f_w of a uniform wind (docs/spec/dynamics.md §4); n_w = 0.

    f_w = (rho Vol I3 + A11) a_w_b - A11 (w x v_w_b) + w x (A11 v_w_b).
    """
    rv = P[V.I_RHO] * P[V.I_VOL]
    a11x, a11y, a11z = P[V.I_A11X], P[V.I_A11Y], P[V.I_A11Z]
    p, q, r = w_b[0], w_b[1], w_b[2]
    vx, vy, vz = vw_b[0], vw_b[1], vw_b[2]
    cx, cy, cz = q * vz - r * vy, r * vx - p * vz, p * vy - q * vx
    ax, ay, az = a11x * vx, a11y * vy, a11z * vz
    dx, dy, dz = q * az - r * ay, r * ax - p * az, p * ay - q * ax
    return ((rv + a11x) * aw_b[0] - a11x * cx + dx,
            (rv + a11y) * aw_b[1] - a11y * cy + dy,
            (rv + a11z) * aw_b[2] - a11z * cz + dz)


@njit(cache=True)
def f_control(act, qbar, P):
    """Force and moment of the physical actuators at dynamic pressure qbar
    (docs/spec/dynamics.md §4.6).

    Each propeller's force T_i [cos mu, 0, -sin mu] acts at [d_x, -+d_y, d_z] (port, starboard),
    so with differential thrust the tilted propellers also make a small roll moment.
    """
    tp, ts, mu = act[A_TP], act[A_TS], act[A_MU]
    el, er, ru, rb = act[A_EL], act[A_ER], act[A_RU], act[A_RB]
    cm, sm = math.cos(mu), math.sin(mu)
    tsum, tdif = tp + ts, tp - ts
    dx, dy, dz = P[V.I_DX], P[V.I_DY], P[V.I_DZ]
    x = tsum * cm
    y = qbar * P[V.I_CY] * (ru + rb)
    z = -tsum * sm + qbar * P[V.I_CZ] * (el + er)
    ll = dy * sm * tdif + qbar * P[V.I_CL] * (el - er + ru - rb)
    m = (dz * cm + dx * sm) * tsum + qbar * P[V.I_CM] * (el + er)
    n = dy * cm * tdif + qbar * P[V.I_CN] * (ru + rb)
    return x, y, z, ll, m, n


@njit(cache=True)
def control_jacobian_into(out, act, qbar, P):
    """d f_control / d act at ``act`` into ``out`` (6 x 7, rows X..N): exact for the surfaces,
    local for the thrusts (docs/spec/allocation.md §9.2).

    f_control is linear in the surfaces and in each thrust, bilinear in thrust and tilt; the
    allocator linearises it about the present command, which keeps the per-propeller limits
    exact and lets it see the roll that tilted differential thrust makes.
    """
    tp, ts, mu = act[A_TP], act[A_TS], act[A_MU]
    cm, sm = math.cos(mu), math.sin(mu)
    tsum, tdif = tp + ts, tp - ts
    dx, dy, dz = P[V.I_DX], P[V.I_DY], P[V.I_DZ]
    out[:, :] = 0.0
    out[0, A_TP], out[2, A_TP], out[3, A_TP] = cm, -sm, dy * sm
    out[4, A_TP], out[5, A_TP] = dz * cm + dx * sm, dy * cm
    out[0, A_TS], out[2, A_TS], out[3, A_TS] = cm, -sm, -dy * sm
    out[4, A_TS], out[5, A_TS] = dz * cm + dx * sm, -dy * cm
    out[0, A_MU], out[2, A_MU], out[3, A_MU] = -tsum * sm, -tsum * cm, dy * cm * tdif
    out[4, A_MU], out[5, A_MU] = (dx * cm - dz * sm) * tsum, -dy * sm * tdif
    out[1, A_RU] = out[1, A_RB] = qbar * P[V.I_CY]
    out[2, A_EL] = out[2, A_ER] = qbar * P[V.I_CZ]
    c_l = qbar * P[V.I_CL]
    out[3, A_EL], out[3, A_ER], out[3, A_RU], out[3, A_RB] = c_l, -c_l, c_l, -c_l
    out[4, A_EL] = out[4, A_ER] = qbar * P[V.I_CM]
    out[5, A_RU] = out[5, A_RB] = qbar * P[V.I_CN]


def control_jacobian(act, qbar: float, profile: VehicleProfile) -> np.ndarray:
    """:func:`control_jacobian_into` as a new (6, 7) array, for a profile."""
    out = np.empty((6, N_ACT))
    control_jacobian_into(out, np.asarray(act, dtype=float), float(qbar), V.pack(profile))
    return out


@njit(cache=True)
def body_forces(x, act, vw_n, aw_n, P):
    """Sum of all modelled terms of eq. (5) at state ``x`` with wind ``vw_n``, ``aw_n`` (NED).

    Returns ``(F, fa, va, alpha)``: the total generalised force and the aerodynamic part alone
    (6-tuples; the plant scales the latter in Scenario II), the airspeed (m/s) and the angle
    of attack (rad).
    """
    r = frames.rotation(x[S.QUAT])
    v_b, w_b = x[S.VB], x[S.WB]
    u, v, w = v_b[0], v_b[1], v_b[2]
    p, q, rr = w_b[0], w_b[1], w_b[2]
    vwb = frames.to_body(r, vw_n)
    awb = frames.to_body(r, aw_n)
    ur, vr, wr = u - vwb[0], v - vwb[1], w - vwb[2]
    fa = f_aero(ur, vr, wr, p, q, rr, P)
    va, qbar, alpha, _ = air_data(ur, vr, wr, P)
    fk = f_kinetic(u, v, w, p, q, rr, P)
    fg = f_gravity(r[6], r[7], r[8], P)
    fw = f_wind((u, v, w), (p, q, rr), vwb, awb, P)
    fc = f_control(act, qbar, P)
    total = (fk[0] + fg[0] + fc[0] + fa[0] + fw[0], fk[1] + fg[1] + fc[1] + fa[1] + fw[1],
             fk[2] + fg[2] + fc[2] + fa[2] + fw[2], fk[3] + fg[3] + fc[3] + fa[3],
             fk[4] + fg[4] + fc[4] + fa[4], fk[5] + fg[5] + fc[5] + fa[5])
    return total, fa, va, alpha
