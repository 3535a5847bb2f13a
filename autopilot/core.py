"""The autopilot core: one control tick from measurements to actuator commands.

Per tick (paper Fig. 2 and section 3, spec sections 7-10):

1. reference xi_r(t) -> trajectory guider -> eta_d and its derivatives, v_c, a_c;
2. wind observer (eqs. 70-71) from air data and position;
3. attitude law (BS / SMC / BSMC1 / BSMC2) -> omega_dot_d; CLF velocity loop -> v_dot_d;
4. force and moment demand, eq. (56): U = M_a nu_dot_d - F(x), minus M_a f_hat when the
   disturbance observer compensates (u_f of eq. 16), with the actuators' share of the
   acceleration bounded by the command limits;
5. active-set allocation on [X, Z, L, M, N] under position and rate limits, thrust recovery
   (eq. 11) -> physical actuator commands;
6. disturbance observer update (eq. 13) with the force the commands produce.

The side velocity is not commanded (no lateral force effector): its acceleration in the demand
is the one that leaves the side force at zero, so that the coupling of sway with roll through
the CG offset is accounted for. Time is an argument; the core reads no clock and
never imports ``sitl``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airship import dynamics as D
from airship import frames
from airship import vehicle as V
from airship.vehicle import VehicleProfile
from autopilot.allocation import ActiveSetAllocator
from autopilot.control.attitude import LAWS
from autopilot.control.velocity import velocity_accel
from autopilot.guidance import Guidance, GuidanceGains
from autopilot.observers import DisturbanceObserver, WindObserver
from params import table

ALLOC_ROWS = [0, 2, 3, 4, 5]  # X, Z, L, M, N: Y has no effector of its own


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _body_rates(eta, eta_dot) -> np.ndarray:
    """omega = J(eta)^-1 eta_dot (eq. 4, inverted by hand)."""
    sf, cf = math.sin(eta[0]), math.cos(eta[0])
    st, ct = math.sin(eta[1]), math.cos(eta[1])
    a = eta_dot
    return np.array([a[0] - st * a[2], cf * a[1] + sf * ct * a[2], -sf * a[1] + cf * ct * a[2]])


@dataclass(frozen=True)
class Measurement:
    """What the autopilot sees at one tick (SI, NED and body axes)."""

    t: float
    p_n: np.ndarray      # (3,) m
    q: np.ndarray        # (4,) body to NED
    v_b: np.ndarray      # (3,) m/s, inertial velocity in body axes
    w_b: np.ndarray      # (3,) rad/s
    airspeed: float      # m/s
    alpha: float         # rad
    beta: float          # rad


@dataclass(frozen=True)
class TickLog:
    """Signals of one tick for telemetry and reports."""

    t: float
    p_r: np.ndarray
    eta: np.ndarray
    eta_d: np.ndarray
    f_hat: np.ndarray
    d_hat: np.ndarray
    v_w_hat: np.ndarray
    demand: np.ndarray
    achieved: np.ndarray
    saturated: bool
    cmd: np.ndarray


class AutopilotCore:
    """Guidance, observers, control and allocation for one airship.

    Parameters
    ----------
    profile : VehicleProfile
        The controller's nominal model (the plant may differ).
    params : dict
        Values for every entry of ``params.table`` (see :func:`params.table.validated`).
    reference : object with ``sample(t) -> (p, v, a)``
        The trajectory to follow, NED.
    """

    def __init__(self, profile: VehicleProfile, params: dict, reference):
        self.profile = profile
        self.P = V.pack(profile)
        self.M = D.mass_matrix(profile)
        self.Minv = np.linalg.inv(self.M)
        self.reference = reference
        self.set_params(params)
        self.act = np.zeros(D.N_ACT)
        self.t_prev: float | None = None
        self.last: TickLog | None = None

    def set_params(self, params: dict) -> None:
        """Take a new parameter set (validated), effective from the next tick.

        Gains change in place: the guidance filters, the observers' estimates and the
        adaptive estimate carry on; only a change of CTRL_LAW starts a new attitude law.
        """
        p = table.validated(params)
        old = getattr(self, "params", None)
        self.params = p
        gains = GuidanceGains.from_params(p)
        if old is None:
            self.guidance = Guidance(gains)
            self.ndo = DisturbanceObserver([p[f"NDO_L{i}"] for i in range(1, 7)])
            self.wobs = WindObserver(p["WOBS_L_XI"], p["WOBS_L_W"])
        else:
            self.guidance.g = gains
            self.ndo.L = np.array([p[f"NDO_L{i}"] for i in range(1, 7)])
            self.wobs.l_xi, self.wobs.l_w = p["WOBS_L_XI"], p["WOBS_L_W"]
        if old is None or old["CTRL_LAW"] != p["CTRL_LAW"]:
            self.law = LAWS[table.CONTROLLERS[p["CTRL_LAW"]]](p)
        else:
            self.law.p = p
            self.law.k1, self.law.layer = p["ATT_K1"], p["ATT_BLAYER"]
        prof = self.profile
        t_max = max(abs(prof.thrust_min), abs(prof.thrust_max))
        ranges = [t_max, t_max, prof.tilt_max] + [prof.surf_max] * 4
        self.w_u = 1.0 / np.array(ranges if prof.diff_thrust else ranges[1:])
        self.w_v = 1.0 / np.array([p["ALLOC_W_X"], p["ALLOC_W_Z"], p["ALLOC_W_L"],
                                   p["ALLOC_W_M"], p["ALLOC_W_N"]])
        keys = ("ALLOC_GAMMA", "ALLOC_ITER", "ALLOC_W_X", "ALLOC_W_Z", "ALLOC_W_L", "ALLOC_W_M",
                "ALLOC_W_N")
        if old is None or any(old[k] != p[k] for k in keys):
            # Weights checked once here, not on every tick; the warm start restarts.
            self.alloc = ActiveSetAllocator(gamma=p["ALLOC_GAMMA"], max_iter=p["ALLOC_ITER"],
                                            W_u=self.w_u, W_v=self.w_v)

    # -----------------------------------------------------------------------------------------
    def step(self, m: Measurement) -> np.ndarray:
        """Actuator command (7,) for the tick at time ``m.t``."""
        p = self.params
        dt = 0.0 if self.t_prev is None else m.t - self.t_prev
        dt_obs = dt if dt > 0.0 else 0.0
        self.t_prev = m.t
        r = frames.rotation_matrix(m.q)
        eta = np.array(frames.euler_from_quat(m.q))
        v_n = r @ m.v_b
        nu = np.concatenate([m.v_b, m.w_b])

        # 1. reference and guidance
        p_r, v_r, a_r = self.reference.sample(m.t)
        g = self.guidance.step(max(dt, 1e-3), m.p_n, v_n, m.beta, p_r, v_r, a_r)

        # 2. wind observer from air data
        ca, sa, cb, sb = math.cos(m.alpha), math.sin(m.alpha), math.cos(m.beta), math.sin(m.beta)
        v_air_b = m.airspeed * np.array([ca * cb, sb, sa * cb])
        if p["WOBS_ENABLE"]:
            v_w = self.wobs.update(dt_obs, m.p_n, r @ v_air_b)
        else:
            v_w = np.zeros(3)

        # 3. control laws
        omega_dot = self.law.omega_dot(dt_obs, eta, m.w_b, g.eta_d, g.eta_d_dot, g.eta_d_ddot)
        # nu_d is v_c seen from the desired attitude, not the present one: an attitude error
        # is the attitude loop's to correct, and projecting through the present attitude would
        # make the velocity loop push the hull sideways and up against it.
        r_d = frames.rotation_euler(*g.eta_d)
        w_d = _body_rates(g.eta_d, g.eta_d_dot)
        v_d = r_d.T @ g.v_c
        v_d_dot = r_d.T @ g.a_c - _cross(w_d, v_d)
        v_dot = velocity_accel(p["VEL_K3"], m.v_b, v_d, v_d_dot)

        # 4. force and moment demand, eq. (56)
        x = np.zeros(14)
        x[3:7] = m.q
        x[7:10] = m.v_b
        x[10:13] = m.w_b
        f_model = np.array(D.body_forces(x, np.zeros(D.N_ACT), v_w, np.zeros(3), self.P)[0])
        f_hat = self.ndo.correct(dt_obs, nu, self.Minv @ f_model).copy()
        # U = U_BSMC + u_f (eq. 17): U_BSMC = M_a nu_dot_d - F (eq. 56) and the compensator
        # u_f = -M_a f_hat (eq. 16). The command limits bound either the law's output nu_dot_d
        # (CTRL_LIMIT 0) or its share beyond the model, nu_dot_d - M_a^-1 F (CTRL_LIMIT 1: the
        # actuators then never fight the pendulum to hold a bounded total acceleration).
        lim = np.array([p["VEL_ACC_MAX"]] * 3 + [p["ATT_ACC_MAX_R"], p["ATT_ACC_MAX_P"],
                                                 p["ATT_ACC_MAX_Y"]])
        law = np.concatenate([v_dot, omega_dot])
        free = self.Minv @ f_model
        if p["CTRL_LIMIT"] == 0:
            share = np.clip(law, -lim, lim) - free  # the law's output bounded (eq. 56 as is)
        else:
            share = np.clip(law - free, -lim, lim)  # the law's share beyond the model bounded
        if p["CTRL_DO"]:
            share = share - f_hat
        # No side force effector: the side acceleration is whatever leaves U_Y = 0.
        row = self.M[1]
        share[1] = -(row @ share - row[1] * share[1]) / row[1]
        demand = self.M @ share

        # 5. allocation on the physical actuators
        qbar = 0.5 * self.profile.rho * m.airspeed**2
        cmd, achieved, saturated = self._allocate(demand, qbar, dt)

        # 6. observer update with the force the commands produce
        u_applied = np.array(D.f_control(cmd, qbar, self.P))
        self.ndo.record(self.Minv @ u_applied)
        self.act = cmd
        self.last = TickLog(m.t, p_r, eta, g.eta_d, f_hat, getattr(self.law, "d_hat", np.zeros(3)),
                            v_w, demand, achieved, saturated, cmd)
        return cmd

    def _allocate(self, demand, qbar, dt):
        """Active-set WLS on the physical actuators, linearised about the last command.

        The thrust force is bilinear in thrust and tilt (eq. 11), so instead of allocating the
        virtual T_x, T_z, T_d and recovering the propellers afterwards, each tick solves for
        [T_p, T_s, mu, surfaces] with the Jacobian at the previous command: the per-propeller
        limits are then exact boxes, and the roll of tilted differential thrust is seen. The
        tilt moves at most ALLOC_MU_STEP per tick (the trust region of the linearisation);
        without differential thrust one thrust drives both propellers.
        """
        prof, p = self.profile, self.params
        u0 = self.act
        jac = D.control_jacobian(u0, qbar, prof)[ALLOC_ROWS]
        f0 = np.array(D.f_control(u0, qbar, self.P))[ALLOC_ROWS]
        v = demand[ALLOC_ROWS] - f0 + jac @ u0
        step = prof.surf_rate * dt if dt > 0.0 else 0.0
        mu_step = p["ALLOC_MU_STEP"]
        tilt = min(prof.tilt_max, math.radians(p["ALLOC_TILT_MAX"]))
        lo = np.array([prof.thrust_min, prof.thrust_min,
                       min(tilt, max(-tilt, u0[D.A_MU] - mu_step))]
                      + list(np.maximum(-prof.surf_max, u0[D.A_EL:] - step)))
        hi = np.array([prof.thrust_max, prof.thrust_max,
                       max(-tilt, min(tilt, u0[D.A_MU] + mu_step))]
                      + list(np.minimum(prof.surf_max, u0[D.A_EL:] + step)))
        u_p = np.clip(np.zeros(D.N_ACT), lo, hi)  # rest: no thrust, no tilt, surfaces centred
        if prof.diff_thrust:
            res = self.alloc.solve(jac, v, lo, hi, u_p=u_p)
            cmd = res.u.copy()
        else:  # T_p = T_s = T: one column for both
            tied = np.column_stack([jac[:, 0] + jac[:, 1], jac[:, 2:]])
            keep = [0] + list(range(2, D.N_ACT))
            res = self.alloc.solve(tied, v, lo[keep], hi[keep], u_p=u_p[keep])
            cmd = np.concatenate([[res.u[0], res.u[0]], res.u[1:]])
        achieved = np.array(D.f_control(cmd, qbar, self.P))
        # Saturated: an actuator at a position limit (rate limits and the tilt trust region
        # bind on most ticks while the commands move, and are not counted).
        c = cmd.tolist()
        at_limit = (max(c[0], c[1]) >= prof.thrust_max or min(c[0], c[1]) <= prof.thrust_min
                    or abs(c[D.A_MU]) >= tilt or max(map(abs, c[D.A_EL:])) >= prof.surf_max)
        return cmd, achieved, at_limit
