"""Steady flight (trim) and actuator authority of a vehicle profile.

A trim is a steady level, climbing or turning flight in still air: body velocities and rates
constant, so nu_dot = 0 in paper eq. (5). For a requested ground speed, climb rate and turn
radius the solver chooses attitude (roll, pitch), aerodynamic angles (alpha, beta) and the
physical actuators ``[T_p, T_s, mu, d_eL, d_eR, d_rU, d_rB]`` that balance all six force and
moment components, plus an optional constant external generalised force (a disturbance).

The problem has more unknowns than equations; the trim reported is the one of least weighted
effort: thrust in units of ``THRUST_UNIT``, surfaces in units of ``SURFACE_UNIT`` and attitude
and aerodynamic angles in units of ``ANGLE_UNIT``. Feasibility is decided honestly: first the
least-effort balance without actuator limits; if it is inside the limits it is the trim,
otherwise the same problem is solved again inside the limits, and only when that also fails is
the flight reported infeasible, with the actuators the unlimited balance drives past their
limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from airship.physics import dynamics as D
from airship.physics import frames
from airship.physics import state as S
from airship.physics import vehicle as V
from airship.physics.constants import DEG
from airship.physics.state import State
from airship.physics.vehicle import VehicleProfile

THRUST_UNIT = 1e4
"""N: a thrust of this size costs as much as SURFACE_UNIT of surface deflection."""
SURFACE_UNIT = 0.1
"""rad."""
ANGLE_UNIT = 0.1
"""rad, for roll, pitch, alpha and beta."""

FORCE_SCALE = 1e3
MOMENT_SCALE = 1e5
RESIDUAL_TOL = 1e-6
ATTITUDE_LIMIT = 60.0 * DEG
AERO_ANGLE_LIMIT = 45.0 * DEG


@dataclass(frozen=True)
class TrimRequest:
    """What steady flight to trim for.

    speed : horizontal ground speed, m/s (> 0); climb : climb rate, m/s; turn_radius :
    horizontal turn radius, m (positive turns right, ``inf`` straight); disturbance :
    external generalised force (X, Y, Z, L, M, N) in N and N m that the trim must also hold;
    roll, pitch : attitude in rad, or None to let the trim choose (within +-60 deg);
    attitude_tolerance : with roll or pitch given, how far (rad) the trim may leave them.
    """

    speed: float
    climb: float = 0.0
    turn_radius: float = math.inf
    disturbance: tuple[float, ...] = (0.0,) * 6
    roll: float | None = None
    pitch: float | None = None
    attitude_tolerance: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.attitude_tolerance) and self.attitude_tolerance >= 0.0):
            raise ValueError("attitude tolerance must be a finite angle >= 0")
        if not (math.isfinite(self.speed) and self.speed > 0.0):
            raise ValueError(f"speed must be a positive number of m/s, got {self.speed!r}")
        if not math.isfinite(self.climb):
            raise ValueError(f"climb rate must be finite, got {self.climb!r}")
        r = self.turn_radius
        if math.isnan(r) or r == 0.0 or (math.isfinite(r) and abs(r) < 1.0):
            raise ValueError(f"turn radius must be at least 1 m (or inf), got {r!r}")
        if len(self.disturbance) != 6 or not all(math.isfinite(d) for d in self.disturbance):
            raise ValueError("disturbance must be 6 finite numbers")

    @property
    def airspeed(self) -> float:
        return math.hypot(self.speed, self.climb)

    @property
    def turn_rate(self) -> float:
        """Course rate psi_dot, rad/s."""
        return 0.0 if math.isinf(self.turn_radius) else self.speed / self.turn_radius


@dataclass(frozen=True)
class Limit:
    """One actuator past its limit."""

    name: str
    value: float
    limit: float
    unit: str


@dataclass(frozen=True)
class TrimResult:
    """A trimmed flight (or the closest balance when infeasible)."""

    profile: str
    request: TrimRequest
    feasible: bool
    balanced: bool
    roll: float
    pitch: float
    alpha: float
    beta: float
    act: tuple[float, ...]
    t_x: float
    t_z: float
    t_d: float
    qbar: float
    residual: float
    beyond: tuple[Limit, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict:
        """Plain, JSON-ready, in degrees and newtons."""
        a = self.act
        return {
            "profile": self.profile,
            "speed_m_s": self.request.speed,
            "climb_m_s": self.request.climb,
            "turn_radius_m": None if math.isinf(self.request.turn_radius)
            else self.request.turn_radius,
            "feasible": self.feasible,
            "balanced": self.balanced,
            "roll_deg": self.roll / DEG,
            "pitch_deg": self.pitch / DEG,
            "alpha_deg": self.alpha / DEG,
            "sideslip_deg": self.beta / DEG,
            "thrust_port_N": a[D.A_TP],
            "thrust_starboard_N": a[D.A_TS],
            "tilt_deg": a[D.A_MU] / DEG,
            "T_x_N": self.t_x,
            "T_z_N": self.t_z,
            "T_d_N": self.t_d,
            "elevator_left_deg": a[D.A_EL] / DEG,
            "elevator_right_deg": a[D.A_ER] / DEG,
            "rudder_upper_deg": a[D.A_RU] / DEG,
            "rudder_lower_deg": a[D.A_RB] / DEG,
            "dynamic_pressure_Pa": self.qbar,
            "residual": self.residual,
            "beyond_limits": [
                {"actuator": b.name, "value": b.value, "limit": b.limit, "unit": b.unit}
                for b in self.beyond
            ],
        }


def flight_state(req: TrimRequest, roll: float, pitch: float,
                 alpha: float, beta: float) -> np.ndarray:
    """Plant state (14,) of the steady flight: heading north, rates of the steady turn."""
    va = req.airspeed
    psi_dot = req.turn_rate
    return State(
        p_n=(0.0, 0.0, 0.0), euler=(roll, pitch, 0.0),
        v_b=(va * math.cos(alpha) * math.cos(beta), va * math.sin(beta),
             va * math.sin(alpha) * math.cos(beta)),
        # omega = J^-1 [0, 0, psi_dot] (eq. 4)
        w_b=(-math.sin(pitch) * psi_dot, math.sin(roll) * math.cos(pitch) * psi_dot,
             math.cos(roll) * math.cos(pitch) * psi_dot)).pack()


class _Problem:
    """The trim as an optimisation over z = [free angles..., actuators...]."""

    def __init__(self, profile: VehicleProfile, req: TrimRequest):
        self.profile, self.req = profile, req
        self.P = V.pack(profile)
        self.centre = {0: req.roll, 1: req.pitch}
        tol = req.attitude_tolerance
        self.fixed = {i: c for i, c in self.centre.items() if c is not None and tol == 0.0}
        self.angle_idx = [i for i in range(4) if i not in self.fixed]
        # Without differential thrust one thrust variable drives both propellers.
        self.thrust_vars = 2 if profile.diff_thrust else 1
        self.n_angles = len(self.angle_idx)
        self.n = self.n_angles + self.thrust_vars + 5
        self.scale = np.array([FORCE_SCALE] * 3 + [MOMENT_SCALE] * 3)
        self.dist = np.asarray(req.disturbance, dtype=float)

    def unpack(self, z):
        ang = [self.fixed.get(i, 0.0) for i in range(4)]
        for k, i in enumerate(self.angle_idx):
            ang[i] = z[k]
        j = self.n_angles
        tp = z[j] * THRUST_UNIT
        ts = z[j + 1] * THRUST_UNIT if self.thrust_vars == 2 else tp
        rest = z[j + self.thrust_vars:]
        act = np.array([tp, ts, rest[0], rest[1], rest[2], rest[3], rest[4]])
        return ang, act

    def equations(self, z) -> np.ndarray:
        """Scaled force balance (6) and the climb-rate condition."""
        (roll, pitch, alpha, beta), act = self.unpack(z)
        x = flight_state(self.req, roll, pitch, alpha, beta)
        force, _, _, _ = D.body_forces(x, act, np.zeros(3), np.zeros(3), self.P)
        bal = (force + self.dist) / self.scale
        r = frames.rotation_matrix(x[S.QUAT])
        climb = (-(r @ x[S.VB])[2] - self.req.climb) / max(1.0, self.req.airspeed) * 100.0
        return np.append(bal, climb)

    def effort(self, z) -> float:
        j = self.n_angles
        ang = z[:j] / ANGLE_UNIT
        thrust = z[j:j + self.thrust_vars]
        mu = z[j + self.thrust_vars]
        surf = z[j + self.thrust_vars + 1:] / SURFACE_UNIT
        return float(ang @ ang + thrust @ thrust + 1e-6 * mu * mu + surf @ surf)

    def bounds(self, limited: bool):
        p = self.profile
        b = []
        for i in self.angle_idx:
            centre = self.centre.get(i)
            if centre is not None:
                tol = self.req.attitude_tolerance
                b.append((centre - tol, centre + tol))
            else:
                lim = ATTITUDE_LIMIT if i < 2 else AERO_ANGLE_LIMIT
                b.append((-lim, lim))
        if limited:
            tb = (p.thrust_min / THRUST_UNIT, p.thrust_max / THRUST_UNIT)
            sb = (-p.surf_max, p.surf_max)
        else:
            tb = (-1e6, 1e6)
            sb = (-80.0 * DEG, 80.0 * DEG)
        b += [tb] * self.thrust_vars
        b.append((-p.tilt_max, p.tilt_max))
        b += [sb] * 4
        return b

    def solve(self, limited: bool, starts, maxiter: int = 400):
        best = None
        cons = [{"type": "eq", "fun": self.equations}]
        bounds = self.bounds(limited)
        lo = np.array([b[0] for b in bounds])
        hi = np.array([b[1] for b in bounds])
        for z0 in starts:
            z0 = np.clip(z0, lo, hi)
            res = minimize(self.effort, z0, method="SLSQP", bounds=bounds, constraints=cons,
                           options={"maxiter": maxiter, "ftol": 1e-12})
            z = np.clip(res.x, lo, hi)
            resid = float(np.max(np.abs(self.equations(z))))
            key = (resid > RESIDUAL_TOL, self.effort(z) if resid <= RESIDUAL_TOL else resid)
            if best is None or key < best[0]:
                best = (key, z, resid)
            if resid <= RESIDUAL_TOL:
                break
        return best[1], best[2]

    def starts(self):
        p = self.profile
        drag = 0.5 * p.rho * self.req.airspeed**2 * abs(p.cx1) + abs(self.dist[0])
        lift = p.buoyancy - p.weight + self.dist[2]
        out = []
        for beta0 in (0.0, -0.2, 0.2, -0.4, 0.4):
            z = np.zeros(self.n)
            for k, i in enumerate(self.angle_idx):
                if i == 3:
                    z[k] = beta0 if self.req.turn_radius > 0 else -beta0
            j = self.n_angles
            per_prop = math.hypot(drag, lift) / 2.0 / THRUST_UNIT
            z[j:j + self.thrust_vars] = per_prop
            z[j + self.thrust_vars] = math.atan2(-lift, drag)
            out.append(z)
        return out


def trim(profile: VehicleProfile, req: TrimRequest) -> TrimResult:
    """The least-effort steady flight of ``profile`` for ``req`` (see module docstring)."""
    prob = _Problem(profile, req)
    starts = prob.starts()
    z_free, resid_free = prob.solve(limited=False, starts=starts)
    (_, _, _, _), act_free = prob.unpack(z_free)
    beyond = _beyond_limits(profile, act_free) if resid_free <= RESIDUAL_TOL else ()
    if resid_free <= RESIDUAL_TOL and not beyond:
        return _result(prob, z_free, resid_free, feasible=True, beyond=())
    z_lim, resid_lim = prob.solve(limited=True, starts=[z_free] + starts[:2], maxiter=150)
    if resid_lim <= RESIDUAL_TOL:
        return _result(prob, z_lim, resid_lim, feasible=True, beyond=())
    if resid_free > RESIDUAL_TOL:
        return _result(prob, z_free, resid_free, feasible=False, beyond=())
    return _result(prob, z_free, resid_free, feasible=False, beyond=beyond)


def _beyond_limits(profile: VehicleProfile, act) -> tuple[Limit, ...]:
    out = []
    tol = 1e-9
    for i, name in ((D.A_TP, "thrust_port"), (D.A_TS, "thrust_starboard")):
        if act[i] > profile.thrust_max * (1 + tol):
            out.append(Limit(name, float(act[i]), profile.thrust_max, "N"))
        elif act[i] < profile.thrust_min - tol * max(1.0, abs(profile.thrust_min)):
            out.append(Limit(name, float(act[i]), profile.thrust_min, "N"))
    names = {D.A_EL: "elevator_left", D.A_ER: "elevator_right", D.A_RU: "rudder_upper",
             D.A_RB: "rudder_lower"}
    for i, name in names.items():
        if abs(act[i]) > profile.surf_max * (1 + tol):
            out.append(Limit(name, float(act[i]) / DEG, profile.surf_max / DEG, "deg"))
    return tuple(out)


def _result(prob: _Problem, z, resid, feasible, beyond) -> TrimResult:
    (roll, pitch, alpha, beta), act = prob.unpack(z)
    tsum, tdif, mu = act[0] + act[1], act[0] - act[1], act[2]
    return TrimResult(
        profile=prob.profile.name, request=prob.req, feasible=feasible,
        balanced=resid <= RESIDUAL_TOL, roll=roll, pitch=pitch, alpha=alpha, beta=beta,
        act=tuple(float(a) for a in act),
        t_x=tsum * math.cos(mu), t_z=-tsum * math.sin(mu), t_d=tdif * math.cos(mu),
        qbar=0.5 * prob.profile.rho * prob.req.airspeed**2, residual=resid, beyond=beyond,
    )
