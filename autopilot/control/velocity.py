"""CLF velocity loop, paper eqs. (53)-(55): z3 = nu_a - nu_d, nu_dot_a,d = nu_dot_d - K3 z3."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _velocity_accel(k3, v_b, v_d, v_d_dot, out):
    for i in range(3):
        out[i] = v_d_dot[i] - k3 * (v_b[i] - v_d[i])
    out[1] = 0.0


def velocity_accel(k3: float, v_b, v_d, v_d_dot) -> np.ndarray:
    """Desired body acceleration (3,) for the x and z axes (the y entry is left at 0)."""
    acc = np.empty(3)
    _velocity_accel(k3, v_b, v_d, v_d_dot, acc)
    return acc
