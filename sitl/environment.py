"""What the plant meets and the controller does not know (docs/spec/scenarios.md §6).

- the constant disturbance f of paper eq. (62), added to nu_dot, times a disturbance scale s;
- the aerodynamic uncertainty of paper eq. (67), on the plant's hull aerodynamics only;
- the 1-cosine gust of paper eqs. (68)-(69): north, east and down legs in turn, driven by the
  distance flown through the air since the gust start;
- an optional seeded turbulence field, a sum of sinusoids with a Dryden spectrum;
- an optional steady wind.

:class:`Environment` is the frozen description; :meth:`Environment.pack` gives the two arrays
that the compiled plant reads (indices ``E_*``, turbulence rows ``[axis, amp, omega, phase]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

PAPER_DISTURBANCE = (0.4, -0.5, 0.4, 0.05, 0.1, 0.1)
"""Paper eq. (62): m/s^2 for u, v, w and rad/s^2 for p, q, r."""

GUST_H_REF = 106.68
"""Reference gust gradient distance of eq. (69), m."""

(E_F0, E_F1, E_F2, E_F3, E_F4, E_F5, E_UNCERTAIN, E_GUST_ON, E_GUST_T0, E_GUST_H, E_GUST_UDS,
 E_WIND_N, E_WIND_E, E_WIND_D) = range(14)
N_ENV = 14


@dataclass(frozen=True)
class Gust:
    """1-cosine gust, paper eqs. (68)-(69).

    ``u_ref`` is taken as true airspeed (docs/spec/scenarios.md §6.3); ``start`` in s of
    simulated time.
    """

    start: float = 200.0
    h: float = GUST_H_REF
    u_ref: float = 6.3
    f_w: float = 1.0

    @property
    def u_ds(self) -> float:
        """Design gust velocity U_ds = U_ref F_w (H / 106.68)^(1/6), m/s (eq. 69)."""
        return self.u_ref * self.f_w * (self.h / GUST_H_REF) ** (1.0 / 6.0)

    def __post_init__(self):
        if not (self.h > 0.0 and math.isfinite(self.h)):
            raise ValueError(f"gust H must be a positive distance, got {self.h!r}")
        if not (self.start >= 0.0 and math.isfinite(self.start)):
            raise ValueError(f"gust start must be a time >= 0, got {self.start!r}")


@dataclass(frozen=True)
class Turbulence:
    """Seeded Dryden-spectrum turbulence as a sum of sinusoids in time.

    Each NED axis gets ``n_modes`` sinusoids at log-spaced frequencies between ``omega_min``
    and ``omega_max`` (rad/s), amplitudes from the Dryden spectrum of intensity ``sigma`` (m/s)
    and scale length ``length`` (m) seen at ``airspeed`` (m/s), rescaled so the standard
    deviation per axis is exactly ``sigma``, and phases drawn from the seeded generator. Smooth
    in time, so the fixed-step integrator sees it exactly.
    """

    seed: int = 0
    sigma: float = 0.5
    length: float = 533.0
    airspeed: float = 20.0
    n_modes: int = 24
    omega_min: float = 0.005
    omega_max: float = 2.0

    def modes(self) -> np.ndarray:
        """Rows ``[axis, amplitude m/s, omega rad/s, phase rad]``, 3 * n_modes of them."""
        if self.n_modes < 1 or not (0.0 < self.omega_min < self.omega_max):
            raise ValueError("turbulence needs n_modes >= 1 and 0 < omega_min < omega_max")
        rng = np.random.default_rng(self.seed)
        edges = np.geomspace(self.omega_min, self.omega_max, self.n_modes + 1)
        omega = np.sqrt(edges[:-1] * edges[1:])
        d_omega = np.diff(edges)
        lv = self.length / self.airspeed
        rows = []
        for axis in range(3):
            x = lv * omega
            if axis == 0:
                psd = 2.0 * lv / math.pi / (1.0 + x**2)
            else:
                psd = lv / math.pi * (1.0 + 3.0 * x**2) / (1.0 + x**2) ** 2
            amp = np.sqrt(2.0 * psd * d_omega)
            amp *= self.sigma / math.sqrt(0.5 * np.sum(amp**2))
            phase = rng.uniform(0.0, 2.0 * math.pi, self.n_modes)
            rows.append(np.column_stack([np.full(self.n_modes, axis), amp, omega, phase]))
        return np.vstack(rows)


@dataclass(frozen=True)
class Environment:
    """Disturbance, uncertainty and wind of one flight."""

    disturbance: tuple[float, ...] = (0.0,) * 6
    disturbance_scale: float = 1.0
    uncertainty: bool = False
    gust: Gust | None = None
    turbulence: Turbulence | None = None
    wind_n: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if len(self.disturbance) != 6:
            raise ValueError("disturbance must have 6 components (u, v, w, p, q, r)")
        if not (self.disturbance_scale >= 0.0 and math.isfinite(self.disturbance_scale)):
            raise ValueError(
                f"disturbance scale must be a finite number >= 0, got {self.disturbance_scale!r}"
            )

    @property
    def scaled_disturbance(self) -> np.ndarray:
        """s f, the disturbance added to nu_dot (m/s^2, rad/s^2)."""
        return self.disturbance_scale * np.asarray(self.disturbance, dtype=float)

    def pack(self) -> tuple[np.ndarray, np.ndarray]:
        """``(E, turb)`` for the compiled plant."""
        e = np.zeros(N_ENV)
        e[E_F0:E_F5 + 1] = self.scaled_disturbance
        e[E_UNCERTAIN] = 1.0 if self.uncertainty else 0.0
        if self.gust is not None:
            e[E_GUST_ON] = 1.0
            e[E_GUST_T0] = self.gust.start
            e[E_GUST_H] = self.gust.h
            e[E_GUST_UDS] = self.gust.u_ds
        e[E_WIND_N:E_WIND_D + 1] = self.wind_n
        turb = self.turbulence.modes() if self.turbulence is not None else np.zeros((0, 4))
        return e, np.ascontiguousarray(turb, dtype=np.float64)


@njit(cache=True)
def gust_profile(xd, h, u_ds):
    """1-cosine gust speed and its slope along x_d for one leg (eq. 68): (V, dV/dx_d)."""
    if xd <= 0.0 or xd >= 2.0 * h:
        return 0.0, 0.0
    k = math.pi / h
    return 0.5 * u_ds * (1.0 - math.cos(k * xd)), 0.5 * u_ds * k * math.sin(k * xd)


@njit(cache=True)
def wind(x_air, E, turb, t, gust_on):
    """Wind in NED at air distance x_air since the gust start and time t.

    Returns ``(v_w, dv_w_dx, dv_w_dt)`` as 3-tuples: the wind (m/s), its gradient along the
    air distance (1/s, the gust) and its explicit time derivative (m/s^2, the turbulence); the
    wind's acceleration is dv_w_dx * d(x_air)/dt + dv_w_dt.
    """
    vn, ve, vd = E[E_WIND_N], E[E_WIND_E], E[E_WIND_D]
    gn = ge = gd = 0.0
    if gust_on and E[E_GUST_ON] > 0.0:
        h = E[E_GUST_H]
        leg = int(x_air // (2.0 * h))
        if 0 <= leg < 3:
            g, dg = gust_profile(x_air - 2.0 * h * leg, h, E[E_GUST_UDS])
            if leg == 0:
                vn, gn = vn + g, dg
            elif leg == 1:
                ve, ge = ve + g, dg
            else:
                vd, gd = vd + g, dg
    tn = te = td = 0.0
    for k in range(turb.shape[0]):
        amp, om, ph = turb[k, 1], turb[k, 2], turb[k, 3]
        arg = om * t + ph
        v, a = amp * math.sin(arg), amp * om * math.cos(arg)
        axis = int(turb[k, 0])
        if axis == 0:
            vn, tn = vn + v, tn + a
        elif axis == 1:
            ve, te = ve + v, te + a
        else:
            vd, td = vd + v, td + a
    return (vn, ve, vd), (gn, ge, gd), (tn, te, td)
