"""CLF velocity loop, paper eqs. (53)-(55) (docs/spec/control.md §12).

nu_d is v_c seen from the desired attitude, nu_d = R(eta_d)^T v_c, and
nu_dot_a,d = nu_dot_d - K3 (nu_a - nu_d) on the x and z axes; the side velocity is free (there
is no side force effector).
"""

from __future__ import annotations

from numba import njit

from airship.physics import frames


@njit(cache=True)
def desired_velocity(eta_d, eta_d_dot, v_c, a_c):
    """(nu_d, nu_d_dot): the desired body velocity R(eta_d)^T v_c (m/s) and its derivative
    R^T a_c - omega_d x nu_d (m/s^2), with omega_d = J(eta_d)^-1 eta_d_dot.

    The desired attitude, not the present one: an attitude error is the attitude loop's to
    correct, and projecting through the present attitude would make the velocity loop push
    the hull sideways and up against it.
    """
    r_d = frames.rotation_from_euler(eta_d[0], eta_d[1], eta_d[2])
    w_d = frames.body_rates(eta_d[0], eta_d[1], eta_d_dot)
    v_d = frames.to_body(r_d, v_c)
    rt_a = frames.to_body(r_d, a_c)
    wxv = (w_d[1] * v_d[2] - w_d[2] * v_d[1], w_d[2] * v_d[0] - w_d[0] * v_d[2],
           w_d[0] * v_d[1] - w_d[1] * v_d[0])
    return v_d, (rt_a[0] - wxv[0], rt_a[1] - wxv[1], rt_a[2] - wxv[2])


@njit(cache=True)
def accel(k3, v_b, v_d, v_d_dot):
    """Desired body acceleration (3-tuple, m/s^2) on x and z, eq. (55); y is left at 0."""
    return (v_d_dot[0] - k3 * (v_b[0] - v_d[0]), 0.0, v_d_dot[2] - k3 * (v_b[2] - v_d[2]))
