"""Rotations between NED and body axes (paper eqs. 3-4, docs/spec/frames.md), compiled once.

Quaternions are scalar first, rotating body vectors into NED: v_n = R(q) v_b. Euler angles are
ZYX (yaw psi, pitch theta, roll phi): R = Rz(psi) Ry(theta) Rx(phi), paper eq. (3). Matrices
travel as 9-tuples, row major, inside compiled code; the ``*_matrix`` functions give the same
numbers as 3x3 arrays for Python callers.

Every other module takes its rotations, Euler rates and angle wrap from here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def wrap(a):
    """An angle in [-pi, pi) (docs/spec/frames.md §1.7)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def wrap_angles(a):
    """:func:`wrap` of every angle of the array ``a`` (a new array of its shape)."""
    out = np.empty_like(a)
    flat, src = out.ravel(), a.ravel()
    for i in range(src.size):
        flat[i] = wrap(src[i])
    return out


@njit(cache=True)
def quat_from_euler(phi, theta, psi):
    """Unit quaternion of the ZYX Euler angles (rad)."""
    c1, s1 = math.cos(0.5 * psi), math.sin(0.5 * psi)
    c2, s2 = math.cos(0.5 * theta), math.sin(0.5 * theta)
    c3, s3 = math.cos(0.5 * phi), math.sin(0.5 * phi)
    q = np.empty(4)
    q[0] = c1 * c2 * c3 + s1 * s2 * s3
    q[1] = c1 * c2 * s3 - s1 * s2 * c3
    q[2] = c1 * s2 * c3 + s1 * c2 * s3
    q[3] = s1 * c2 * c3 - c1 * s2 * s3
    return q


@njit(cache=True)
def euler_from_quat(q):
    """ZYX Euler angles (phi, theta, psi) in rad of a unit quaternion."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    phi = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    s = 2.0 * (q0 * q2 - q3 * q1)
    s = min(1.0, max(-1.0, s))
    theta = math.asin(s)
    psi = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return phi, theta, psi


@njit(cache=True)
def rotation(q):
    """R(q) as a tuple of its nine entries, row major (body to NED)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    return (
        1.0 - 2.0 * (q2 * q2 + q3 * q3), 2.0 * (q1 * q2 - q0 * q3), 2.0 * (q1 * q3 + q0 * q2),
        2.0 * (q1 * q2 + q0 * q3), 1.0 - 2.0 * (q1 * q1 + q3 * q3), 2.0 * (q2 * q3 - q0 * q1),
        2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2),
    )


@njit(cache=True)
def rotation_from_euler(phi, theta, psi):
    """R(eta) of paper eq. (3) as a row-major 9-tuple (body to NED)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (ct * cp, -cf * sp + sf * st * cp, sp * sf + cf * st * cp,
            ct * sp, cf * cp + sf * st * sp, -sf * cp + cf * st * sp,
            -st, sf * ct, ct * cf)


@njit(cache=True)
def entry(m, row, col):
    """The entry (row, col) of a 3 x 3 matrix given row major as a 9-tuple."""
    return m[3 * row + col]


@njit(cache=True)
def to_body(r, a):
    """R^T a, with R given row major as a 9-tuple (NED to body)."""
    return (r[0] * a[0] + r[3] * a[1] + r[6] * a[2],
            r[1] * a[0] + r[4] * a[1] + r[7] * a[2],
            r[2] * a[0] + r[5] * a[1] + r[8] * a[2])


@njit(cache=True)
def to_ned(r, a):
    """R a, with R given row major as a 9-tuple (body to NED)."""
    return (r[0] * a[0] + r[1] * a[1] + r[2] * a[2],
            r[3] * a[0] + r[4] * a[1] + r[5] * a[2],
            r[6] * a[0] + r[7] * a[1] + r[8] * a[2])


@njit(cache=True)
def euler_rates(phi, theta, w):
    """eta_dot = J(eta) omega, paper eq. (4): (phi_dot, theta_dot, psi_dot) of the body rates
    ``w`` = (p, q, r) at roll phi and pitch theta (singular at theta = +-90 deg)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    tt = st / ct
    return (w[0] + (sf * w[1] + cf * w[2]) * tt, cf * w[1] - sf * w[2],
            (sf * w[1] + cf * w[2]) / ct)


@njit(cache=True)
def body_rates(phi, theta, eta_dot):
    """omega = J(eta)^-1 eta_dot, the inverse of :func:`euler_rates`."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    e = eta_dot
    return (e[0] - st * e[2], cf * e[1] + sf * ct * e[2], -sf * e[1] + cf * ct * e[2])


@njit(cache=True)
def euler_rate_matrix(phi, theta):
    """J(eta) of paper eq. (4) as a row-major 9-tuple (with tan theta; :func:`euler_rates`
    forms J omega with sin theta / cos theta, which rounds differently: the attitude laws
    use each where they always have, so that flights stay the same to the bit)."""
    sf, cf = math.sin(phi), math.cos(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    return (1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf / ct, cf / ct)


@njit(cache=True)
def euler_rate_matrix_dot(phi, theta, phi_dot, theta_dot):
    """dJ(eta)/dt as a row-major 9-tuple, at the Euler rates phi_dot and theta_dot."""
    sf, cf = math.sin(phi), math.cos(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    sec2 = 1.0 / ct**2
    return (0.0, cf * tt * phi_dot + sf * sec2 * theta_dot,
            -sf * tt * phi_dot + cf * sec2 * theta_dot,
            0.0, -sf * phi_dot, -cf * phi_dot,
            0.0, cf / ct * phi_dot + sf * tt / ct * theta_dot,
            -sf / ct * phi_dot + cf * tt / ct * theta_dot)


def _matrix(entries) -> np.ndarray:
    return np.array(entries, dtype=float).reshape(3, 3)


def rotation_matrix(q) -> np.ndarray:
    """R(q) as a 3x3 array (body to NED)."""
    return _matrix(rotation(np.asarray(q, dtype=float)))


def rotation_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """R(eta) of paper eq. (3) as a 3x3 array."""
    return _matrix(rotation_from_euler(phi, theta, psi))


def euler_rates_matrix(phi: float, theta: float) -> np.ndarray:
    """J(eta) of paper eq. (4) as a 3x3 array: eta_dot = J omega."""
    return _matrix(euler_rate_matrix(phi, theta))


def ned_from_body(q, v_b) -> list[float]:
    """R(q) v_b as plain floats (telemetry and ground messages)."""
    q = np.asarray(q, dtype=float)
    return list(to_ned(rotation(q), (float(v_b[0]), float(v_b[1]), float(v_b[2]))))
