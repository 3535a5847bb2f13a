"""Actuator authority against a disturbance (docs/spec/scenarios.md §6, "Authority check").

Two questions, both answered from the model alone:

1. Per axis (X, Y, Z, L, M, N), the largest *pure* acceleration the actuators can produce at a
   given airspeed: the largest a with M_a^-1 F_act(u) = a e_k and u inside its limits, every
   other component zero. Thrust cannot make a pure moment (it always brings a force), and
   without differential thrust nothing makes a pure side force. Written with each
   propeller's force components as unknowns, the actuator force is linear and the thrust
   limits are discs: a linear programme per axis and sign (see :func:`_pure_axis`).
2. The largest disturbance scale s for which the vehicle can still hold a steady flight (the
   paper's helix: 20 m/s, 1 m/s climb, 955 m radius) with s M_a f added, by bisection on the
   trim of :mod:`airship.analysis.trim`, at the attitude the guidance commands on the helix (wings
   level, pitch on the flight path), as the paper's controller flies it; an attitude tolerance
   lets the trim bank and pitch the hull that far from it (the pendulum then helps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from airship.physics import dynamics as D
from airship.physics import vehicle as V
from airship.analysis.trim import TrimRequest, trim
from airship.physics.vehicle import VehicleProfile

HELIX_SPEED = 20.0
HELIX_CLIMB = 1.0
HELIX_RADIUS = 20.0 * 300.0 / (2.0 * math.pi)


@dataclass(frozen=True)
class AxisAuthority:
    """Largest pure accelerations along one axis, both signs (m/s^2 or rad/s^2)."""

    axis: str
    positive: float
    negative: float
    disturbance: float
    common_tilt: bool = True

    @property
    def needed(self) -> float:
        """Acceleration the actuators must make to cancel the disturbance (-f_k)."""
        return -self.disturbance

    @property
    def beyond(self) -> bool:
        """True when cancelling the disturbance component needs more than the actuators give."""
        need = self.needed
        if need > 0.0:
            return need > self.positive
        if need < 0.0:
            return -need > self.negative
        return False

    def as_dict(self) -> dict:
        return {"axis": self.axis, "max_positive": self.positive,
                "max_negative": self.negative, "disturbance": self.disturbance,
                "beyond_authority": self.beyond, "common_tilt": self.common_tilt}


def _cartesian_columns(profile: VehicleProfile, P, qbar: float) -> np.ndarray:
    """6 x 8 map from [X_p, Z_p, X_s, Z_s, d_eL, d_eR, d_rU, d_rB] to force, exact.

    X_i, Z_i are each propeller's force components in body axes; a common tilt makes them
    parallel, which :func:`_pure_axis` imposes as a constraint.
    """
    cols = []
    for i, mu in ((D.A_TP, 0.0), (D.A_TP, -0.5 * math.pi), (D.A_TS, 0.0),
                  (D.A_TS, -0.5 * math.pi), (D.A_EL, 0.0), (D.A_ER, 0.0), (D.A_RU, 0.0),
                  (D.A_RB, 0.0)):
        act = np.zeros(D.N_ACT)
        act[D.A_MU] = mu
        act[i] = 1.0
        cols.append(D.f_control(act, qbar, P))
    out = np.array(cols).T
    out[np.abs(out) < 1e-9 * np.abs(out).max()] = 0.0  # cos(pi/2) is not exactly 0
    return out


def _pure_axis(profile: VehicleProfile, cols, m_col, sign: float, n_facets: int = 72):
    """Largest a >= 0 with F_act = sign a M_a[:, k] inside the limits, as a linear programme.

    Each propeller's force (X_i, Z_i) lies in the disc of its thrust limit, taken as the
    inscribed polygon of ``n_facets`` sides (within 0.1 %), and in the half plane X_i >= 0
    for propellers that do not reverse. Without differential thrust the two are equal (one
    tilt, one thrust). With it, each propeller's tilt is left free: that is a relaxation of the
    common tilt of eq. (11), so the result is an upper bound, and ``common_tilt`` says whether
    the optimum happens to have parallel propeller forces (then it is exact).

    Returns ``(a, common_tilt)``.
    """
    t_max = max(abs(profile.thrust_min), abs(profile.thrust_max))
    n_u = cols.shape[1]
    ang = 2.0 * math.pi * np.arange(n_facets) / n_facets
    a_ub, b_ub = [], []
    for x_i, z_i in ((0, 1), (2, 3)):
        for th in ang:
            row = np.zeros(n_u + 1)
            row[x_i], row[z_i] = math.cos(th), math.sin(th)
            a_ub.append(row)
            b_ub.append(t_max * math.cos(math.pi / n_facets))
    a_eq = np.hstack([cols, -sign * m_col[:, None]])
    b_eq = [0.0] * 6
    if not profile.diff_thrust:
        for i in (0, 1):
            tie = np.zeros(n_u + 1)
            tie[i], tie[i + 2] = 1.0, -1.0
            a_eq = np.vstack([a_eq, tie])
            b_eq.append(0.0)
    x_lo = 0.0 if profile.thrust_min >= 0.0 else -t_max
    bounds = ([(x_lo, t_max), (-t_max, t_max)] * 2
              + [(-profile.surf_max, profile.surf_max)] * 4 + [(0.0, None)])
    # Rows in newtons and newton metres span many decades: equilibrate them.
    row_scale = np.maximum(np.abs(a_eq).max(axis=1), 1e-300)
    c = np.zeros(n_u + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.array(a_ub) / t_max, b_ub=np.array(b_ub) / t_max,
                  A_eq=a_eq / row_scale[:, None], b_eq=np.array(b_eq), bounds=bounds,
                  method="highs")
    if res.status != 0:
        return 0.0, True
    xp, zp, xs, zs = res.x[:4]
    cross = abs(xp * zs - xs * zp)
    common = cross <= 1e-6 * max(1.0, math.hypot(xp, zp) * math.hypot(xs, zs))
    return float(res.x[-1]), bool(common)


def axis_authority(profile: VehicleProfile, speed: float,
                   disturbance=(0.0,) * 6) -> list[AxisAuthority]:
    """Per-axis pure acceleration authority at airspeed ``speed`` (m/s)."""
    if not (math.isfinite(speed) and speed >= 0.0):
        raise ValueError(f"speed must be a number >= 0, got {speed!r}")
    P = V.pack(profile)
    m_a = D.mass_matrix(profile)
    cols = _cartesian_columns(profile, P, 0.5 * profile.rho * speed**2)
    out = []
    for k, axis in enumerate(D.AXIS_NAMES):
        (pos, cp), (neg, cn) = (_pure_axis(profile, cols, m_a[:, k], sign)
                                for sign in (1.0, -1.0))
        out.append(AxisAuthority(axis, pos, neg, float(disturbance[k]), cp and cn))
    return out


def helix_request(profile: VehicleProfile, scale: float, disturbance,
                  attitude_tolerance: float = 0.0, speed: float = HELIX_SPEED,
                  climb: float = HELIX_CLIMB, radius: float = HELIX_RADIUS) -> TrimRequest:
    """Trim request for the helix with s M_a f added, at the guidance attitude (rad tol.)."""
    force = scale * D.mass_matrix(profile) @ np.asarray(disturbance, dtype=float)
    return TrimRequest(speed=speed, climb=climb, turn_radius=radius,
                       disturbance=tuple(float(f) for f in force), roll=0.0,
                       pitch=math.atan2(climb, speed), attitude_tolerance=attitude_tolerance)


def largest_scale(profile: VehicleProfile, disturbance, attitude_tolerance: float = 0.0,
                  tol: float = 1e-3, **helix) -> float:
    """Largest s in [0, 1] at which the helix still trims inside the actuator limits.

    Resolved to ``tol``; 0 when the helix cannot be flown even without disturbance.
    """

    def ok(s):
        req = helix_request(profile, s, disturbance, attitude_tolerance, **helix)
        return trim(profile, req).feasible

    if not ok(0.0):
        return 0.0
    if ok(1.0):
        return 1.0
    lo, hi = 0.0, 1.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def disturbance_forces(profile: VehicleProfile, disturbance) -> np.ndarray:
    """M_a f: the disturbance as generalised force (N, N m)."""
    return D.mass_matrix(profile) @ np.asarray(disturbance, dtype=float)
