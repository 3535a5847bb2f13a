"""The actuators' own dynamics (docs/spec/dynamics.md §5.1): what the positions do under a
command over one step.

The plant (:mod:`sitl.plant`) moves its actuators with :func:`actuator_step`; the autopilot
runs the same function on its own commands for the positions its disturbance observer takes
as applied (:func:`has_dynamics`: only where the profile gives the propellers or the tilt a
lag or a rate limit, or the surfaces a lag). The profile is the vehicle's configuration, known
to both; what the plant has beyond it (uncertainty, wind, disturbance) stays in ``sitl``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from airship.physics import dynamics as D
from airship.physics import vehicle as V


@njit(cache=True)
def has_dynamics(P) -> bool:
    """Whether the positions of profile ``P`` lag their commands (a thrust or tilt lag or rate
    limit, or a surface lag); without, a command inside the allocation's bounds is reached
    within the step."""
    return (P[V.I_THRUST_TAU] > 0.0 or P[V.I_THRUST_RATE] > 0.0 or P[V.I_TILT_TAU] > 0.0
            or P[V.I_TILT_RATE] > 0.0 or P[V.I_SURF_TAU] > 0.0)


@njit(cache=True)
def _clip(a, lo, hi):
    return lo if a < lo else (hi if a > hi else a)


@njit(cache=True)
def actuator_step(act, cmd, dt, P):
    """Actuator positions after ``dt`` under command ``cmd`` (both physical, ``A_*``).

    Thrusts and tilt follow their command inside the profile's box limits (without
    differential thrust both propellers get the mean of the two commands), through the
    profile's lag and rate limit where it has them (:func:`_follow`); surfaces go through the
    optional first-order lag, then the rate limit, then the position limit. A non-finite
    command component holds that actuator where it is.
    """
    out = np.empty(D.N_ACT)
    c = np.empty(D.N_ACT)
    for i in range(D.N_ACT):
        c[i] = cmd[i] if math.isfinite(cmd[i]) else act[i]
    if P[V.I_DIFF_THRUST] == 0.0:
        c[D.A_TP] = c[D.A_TS] = 0.5 * (c[D.A_TP] + c[D.A_TS])
    t_lo, t_hi, t_tau, t_rate = (P[V.I_THRUST_MIN], P[V.I_THRUST_MAX], P[V.I_THRUST_TAU],
                                 P[V.I_THRUST_RATE])
    out[D.A_TP] = _follow(act[D.A_TP], c[D.A_TP], t_lo, t_hi, t_tau, t_rate, dt)
    out[D.A_TS] = _follow(act[D.A_TS], c[D.A_TS], t_lo, t_hi, t_tau, t_rate, dt)
    m = P[V.I_TILT_MAX]
    out[D.A_MU] = _follow(act[D.A_MU], c[D.A_MU], -m, m, P[V.I_TILT_TAU], P[V.I_TILT_RATE], dt)
    lim, rate, tau = P[V.I_SURF_MAX], P[V.I_SURF_RATE] * dt, P[V.I_SURF_TAU]
    gain = 1.0 - math.exp(-dt / tau) if tau > 0.0 else 1.0
    for i in range(D.A_EL, D.N_ACT):
        target = _clip(c[i], -lim, lim)
        step = _clip(gain * (target - act[i]), -rate, rate)
        out[i] = _clip(act[i] + step, -lim, lim)
    return out


@njit(cache=True)
def _follow(pos, cmd, lo, hi, tau, rate, dt):
    """A propeller's thrust or the tilt after ``dt``: the command inside [lo, hi], through a
    first-order lag ``tau`` (s) and a rate limit ``rate`` (per s) where they are positive; at
    once where both are 0."""
    target = _clip(cmd, lo, hi)
    if tau <= 0.0 and rate <= 0.0:
        return target
    step = target - pos
    if tau > 0.0:
        step *= 1.0 - math.exp(-dt / tau)
    if rate > 0.0:
        step = _clip(step, -rate * dt, rate * dt)
    return _clip(pos + step, lo, hi)
