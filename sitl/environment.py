"""What the plant meets and the controller does not know (docs/spec/scenarios.md §6).

- the constant disturbance f of paper eq. (62), added to nu_dot, times a disturbance scale s;
- the aerodynamic uncertainty of paper eq. (67), on the plant's hull aerodynamics only, its
  factors as fields (the paper's by default) so that campaigns can draw them;
- the 1-cosine gust of paper eqs. (68)-(69): along its heading (north by default), then across
  it (east), then down, driven by the distance flown through the air since the gust start;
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

PAPER_AERO_DELTA = (0.3, 0.3, -0.3)
"""Eq. (67): the factors on the hull's X and Y, Z, and L, M, N are 1 + delta + slope alpha;
these are the deltas (1.3, 1.3 and 0.7 less the nominal 1)."""
PAPER_AERO_SLOPE = (0.5, -0.5, -0.5)
"""Eq. (67): the factors' slopes in the angle of attack alpha (per rad)."""

(E_F0, E_F1, E_F2, E_F3, E_F4, E_F5, E_UNCERTAIN, E_GUST_ON, E_GUST_T0, E_GUST_H, E_GUST_UDS,
 E_WIND_N, E_WIND_E, E_WIND_D, E_GUST_COS, E_GUST_SIN, E_AERO_DXY, E_AERO_DZ, E_AERO_DM,
 E_AERO_SXY, E_AERO_SZ, E_AERO_SM) = range(22)
N_ENV = 22


@dataclass(frozen=True)
class Gust:
    """1-cosine gust, paper eqs. (68)-(69).

    ``u_ref`` is taken as true airspeed (docs/spec/scenarios.md §6.3); ``start`` in s of
    simulated time. ``heading`` (rad from north, clockwise) turns the two horizontal legs: the
    first blows along it, the second across it (90 deg to the right); the third is down.
    """

    start: float = 200.0
    h: float = GUST_H_REF
    u_ref: float = 6.3
    f_w: float = 1.0
    heading: float = 0.0

    @property
    def u_ds(self) -> float:
        """Design gust velocity U_ds = U_ref F_w (H / 106.68)^(1/6), m/s (eq. 69)."""
        return self.u_ref * self.f_w * (self.h / GUST_H_REF) ** (1.0 / 6.0)

    def __post_init__(self):
        if not (self.h > 0.0 and math.isfinite(self.h)):
            raise ValueError(f"gust H must be a positive distance, got {self.h!r}")
        if not (self.start >= 0.0 and math.isfinite(self.start)):
            raise ValueError(f"gust start must be a time >= 0, got {self.start!r}")
        if not (math.isfinite(self.u_ref) and math.isfinite(self.f_w)
                and math.isfinite(self.heading)):
            raise ValueError("gust u_ref, f_w and heading must be finite numbers")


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
    """Disturbance, uncertainty and wind of one flight.

    ``disturbance_azimuth`` (rad) turns the constant disturbance about the body z axis: its
    (u, v) and (p, q) components rotate together, so the same push comes from another side
    (0: as given). ``aero_delta`` and ``aero_slope`` are eq. (67)'s factors when
    ``uncertainty`` is on (X and Y, Z, and L, M, N: 1 + delta + slope alpha).
    """

    disturbance: tuple[float, ...] = (0.0,) * 6
    disturbance_scale: float = 1.0
    uncertainty: bool = False
    gust: Gust | None = None
    turbulence: Turbulence | None = None
    wind_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbance_azimuth: float = 0.0
    aero_delta: tuple[float, float, float] = PAPER_AERO_DELTA
    aero_slope: tuple[float, float, float] = PAPER_AERO_SLOPE

    def __post_init__(self):
        if len(self.disturbance) != 6:
            raise ValueError("disturbance must have 6 components (u, v, w, p, q, r)")
        if not (self.disturbance_scale >= 0.0 and math.isfinite(self.disturbance_scale)):
            raise ValueError(
                f"disturbance scale must be a finite number >= 0, got {self.disturbance_scale!r}"
            )
        if len(self.aero_delta) != 3 or len(self.aero_slope) != 3:
            raise ValueError("aero_delta and aero_slope have 3 components (X and Y, Z, moments)")
        if not all(math.isfinite(v) for v in (self.disturbance_azimuth, *self.aero_delta,
                                                *self.aero_slope)):
            raise ValueError("disturbance azimuth and eq. (67) factors must be finite numbers")

    @property
    def scaled_disturbance(self) -> np.ndarray:
        """s f, the disturbance added to nu_dot (m/s^2, rad/s^2), turned by its azimuth."""
        f = self.disturbance_scale * np.asarray(self.disturbance, dtype=float)
        if self.disturbance_azimuth != 0.0:
            c, s = math.cos(self.disturbance_azimuth), math.sin(self.disturbance_azimuth)
            for i in (0, 3):
                f[i], f[i + 1] = c * f[i] - s * f[i + 1], s * f[i] + c * f[i + 1]
        return f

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
            e[E_GUST_COS] = math.cos(self.gust.heading)
            e[E_GUST_SIN] = math.sin(self.gust.heading)
        e[E_AERO_DXY:E_AERO_DM + 1] = self.aero_delta
        e[E_AERO_SXY:E_AERO_SM + 1] = self.aero_slope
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
    wind's acceleration is dv_w_dx * d(x_air)/dt + dv_w_dt. The gust's horizontal legs
    blow along (c, s) = (cos, sin) of its heading and across it, (-s, c); at heading 0 the
    products by 1 and 0 leave north and east as they were.
    """
    vn, ve, vd = E[E_WIND_N], E[E_WIND_E], E[E_WIND_D]
    gn = ge = gd = 0.0
    if gust_on and E[E_GUST_ON] > 0.0:
        h = E[E_GUST_H]
        leg = int(x_air // (2.0 * h))
        if 0 <= leg < 3:
            g, dg = gust_profile(x_air - 2.0 * h * leg, h, E[E_GUST_UDS])
            c, s = E[E_GUST_COS], E[E_GUST_SIN]
            if leg == 0:
                vn, ve, gn, ge = vn + g * c, ve + g * s, dg * c, dg * s
            elif leg == 1:
                vn, ve, gn, ge = vn - g * s, ve + g * c, -dg * s, dg * c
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
