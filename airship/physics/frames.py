"""Rotations between NED and body axes (paper eqs. 3-4), as compiled scalar kernels.

Quaternions are scalar first, rotating body vectors into NED: v_n = R(q) v_b. Euler angles are
ZYX (yaw psi, pitch theta, roll phi): R = Rz(psi) Ry(theta) Rx(phi), paper eq. (3).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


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


def rotation_matrix(q) -> np.ndarray:
    """R(q) as a 3x3 array (body to NED)."""
    return np.array(rotation(np.asarray(q, dtype=float))).reshape(3, 3)


def rotation_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """Paper eq. (3), written out, for tests and the edges."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [ct * cp, -cf * sp + sf * st * cp, sp * sf + cf * st * cp],
        [ct * sp, cf * cp + sf * st * sp, -sf * cp + cf * st * sp],
        [-st, sf * ct, ct * cf],
    ])


def euler_rates_matrix(phi: float, theta: float) -> np.ndarray:
    """J(eta) of paper eq. (4): eta_dot = J omega (singular at theta = +-90 deg)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])
