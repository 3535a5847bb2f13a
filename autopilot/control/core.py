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

The guider, the observers and the attitude law keep their own objects and state; the rest of
the arithmetic runs in two compiled kernels (numba, cached in ``__pycache__``):
:func:`_kinematics` (attitude and velocities in NED, before step 1) and :func:`_tick` (the
velocity loop of step 3 to the bookkeeping of step 6, the WLS solve included).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from airship.physics import dynamics as D
from airship.physics import frames
from airship.physics import vehicle as V
from airship.physics.vehicle import VehicleProfile
from autopilot.control.allocation import ActiveSetAllocator, _wls_kernel
from autopilot.control.attitude import LAWS
from autopilot.control.velocity import _velocity_accel
from autopilot.control.guidance import Guidance, GuidanceGains
from autopilot.control.observers import DisturbanceObserver, WindObserver, _ndo_correct
from params import table

ALLOC_ROWS = [0, 2, 3, 4, 5]  # X, Z, L, M, N: Y has no effector of its own

# Per-tick constants of the compiled tick (AutopilotCore._cst), set from the parameters.
_C_LIM = 0          # 6 acceleration bounds: VEL_ACC_MAX x 3, ATT_ACC_MAX_R, _P, _Y
_C_K3 = 6           # VEL_K3
_C_LIMIT = 7        # CTRL_LIMIT
_C_DO = 8           # CTRL_DO
_C_MU_STEP = 9      # ALLOC_MU_STEP, rad
_C_TILT = 10        # tilt limit of the allocation, rad
_C_LEN = 11

# One tick's output buffer (fresh every tick: the log's arrays are views of it).
_B_ETA, _B_VN, _B_VAIR = 0, 3, 6        # eta, R v_b and R v_air (NED)
_B_FHAT_LOG, _B_FHAT = 9, 15            # f_hat for the log, and the observer's own
_B_DEMAND, _B_ACHIEVED, _B_CMD, _B_GU = 21, 27, 33, 40
_B_LEN = 46


@njit(cache=True)
def _kinematics(q, v_b, airspeed, alpha, beta, buf):
    """eta (eq. 3), the inertial velocity R v_b and the air velocity R v_air in NED, into buf."""
    r = frames.rotation(q)
    eta = frames.euler_from_quat(q)
    v_n = frames.to_ned(r, v_b)
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    v_air_n = frames.to_ned(r, (airspeed * (ca * cb), airspeed * sb, airspeed * (sa * cb)))
    for i in range(3):
        buf[_B_ETA + i] = eta[i]
        buf[_B_VN + i] = v_n[i]
        buf[_B_VAIR + i] = v_air_n[i]


@njit(cache=True)
def _clip(x, lo, hi):
    """np.clip of one value (NaN passes)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True)
def _tick(dt, dt_obs, q, v_b, w_b, airspeed, v_w, eta_d, eta_d_dot, v_c, a_c, omega_dot,
          L, f_hat, g_u, has_g_u, mem, P, M, Minv, cst, W_u, W_v, gamma, max_iter,
          act, u, ws, warm, B, v, box, buf):
    """Steps 3 (velocity loop) to 6 of the tick, after the attitude law (module docstring).

    Writes into ``buf`` (offsets ``_B_*``) the observer's estimate, the demand, the achieved
    force, the command and the G U of the commands; the allocation problem goes to B (5, n),
    v (5,) and box (3, n): lo, hi, u_p. u, ws: the allocator's warm start (in place).
    Returns (status, u, active, iterations, converged, saturated) of the WLS solve; status 1:
    a bad value, nothing allocated.
    """
    # nu_d is v_c seen from the desired attitude, not the present one: an attitude error is
    # the attitude loop's to correct, and projecting through the present attitude would make
    # the velocity loop push the hull sideways and up against it.
    cf, sf = math.cos(eta_d[0]), math.sin(eta_d[0])
    ct, st = math.cos(eta_d[1]), math.sin(eta_d[1])
    cp, sp = math.cos(eta_d[2]), math.sin(eta_d[2])
    r_d = ((ct * cp, -cf * sp + sf * st * cp, sp * sf + cf * st * cp),
           (ct * sp, cf * cp + sf * st * sp, -sf * cp + cf * st * sp),
           (-st, sf * ct, ct * cf))                           # eq. (3)
    e = eta_d_dot                                             # omega_d = J^-1 eta_d_dot (eq. 4)
    w_d = (e[0] - st * e[2], cf * e[1] + sf * ct * e[2], -sf * e[1] + cf * ct * e[2])
    v_d = np.empty(3)
    rt_a = np.empty(3)
    for i in range(3):
        v_d[i] = r_d[0][i] * v_c[0] + r_d[1][i] * v_c[1] + r_d[2][i] * v_c[2]
        rt_a[i] = r_d[0][i] * a_c[0] + r_d[1][i] * a_c[1] + r_d[2][i] * a_c[2]
    wxv = (w_d[1] * v_d[2] - w_d[2] * v_d[1], w_d[2] * v_d[0] - w_d[0] * v_d[2],
           w_d[0] * v_d[1] - w_d[1] * v_d[0])
    v_d_dot = np.empty(3)
    law = np.empty(6)                                         # [v_dot_d, omega_dot_d]
    for i in range(3):
        v_d_dot[i] = rt_a[i] - wxv[i]
        law[3 + i] = omega_dot[i]
    _velocity_accel(cst[_C_K3], v_b, v_d, v_d_dot, law[:3])  # CLF loop, eq. (55)

    # 4. model forces F(x) at zero command, with the estimated wind, and the NDO correction
    x = np.zeros(14)
    nu = np.empty(6)
    for i in range(3):
        x[7 + i] = v_b[i]
        x[10 + i] = w_b[i]
        nu[i] = v_b[i]
        nu[3 + i] = w_b[i]
    for i in range(4):
        x[3 + i] = q[i]
    f_model = D.body_forces(x, np.zeros(D.N_ACT), v_w, np.zeros(3), P)[0]
    free = np.empty(6)                                        # M_a^-1 F
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += Minv[i, j] * f_model[j]
        free[i] = s
    f_new = buf[_B_FHAT:_B_FHAT + 6]
    _ndo_correct(dt_obs, nu, free, L, f_hat, g_u, has_g_u, mem, f_new)
    # U = U_BSMC + u_f (eq. 17): U_BSMC = M_a nu_dot_d - F (eq. 56) and the compensator
    # u_f = -M_a f_hat (eq. 16). The command limits bound either the law's output nu_dot_d
    # (CTRL_LIMIT 0) or its share beyond the model, nu_dot_d - M_a^-1 F (CTRL_LIMIT 1: the
    # actuators then never fight the pendulum to hold a bounded total acceleration).
    share = np.empty(6)
    for i in range(6):
        lim = cst[_C_LIM + i]
        if cst[_C_LIMIT] == 0.0:
            share[i] = _clip(law[i], -lim, lim) - free[i]     # the law's output bounded
        else:
            share[i] = _clip(law[i] - free[i], -lim, lim)     # its share beyond the model
        if cst[_C_DO] != 0.0:
            share[i] -= f_new[i]
        buf[_B_FHAT_LOG + i] = f_new[i]
    # No side force effector: the side acceleration is whatever leaves U_Y = 0.
    s = 0.0
    for j in range(6):
        s += M[1, j] * share[j]
    share[1] = -(s - M[1, 1] * share[1]) / M[1, 1]
    demand = buf[_B_DEMAND:_B_DEMAND + 6]
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += M[i, j] * share[j]
        demand[i] = s

    # 5. allocation on the physical actuators, linearised about the last command (eq. 11)
    qbar = 0.5 * P[V.I_RHO] * airspeed**2
    tp, ts, mu = act[D.A_TP], act[D.A_TS], act[D.A_MU]
    cm, sm = math.cos(mu), math.sin(mu)
    tsum, tdif = tp + ts, tp - ts
    dx, dy, dz = P[V.I_DX], P[V.I_DY], P[V.I_DZ]
    jac = np.zeros((5, D.N_ACT))     # rows X, Z, L, M, N of dynamics.control_jacobian
    jac[0, 0], jac[1, 0], jac[2, 0] = cm, -sm, dy * sm
    jac[3, 0], jac[4, 0] = dz * cm + dx * sm, dy * cm
    jac[0, 1], jac[1, 1], jac[2, 1] = cm, -sm, -dy * sm
    jac[3, 1], jac[4, 1] = dz * cm + dx * sm, -dy * cm
    jac[0, 2], jac[1, 2], jac[2, 2] = -tsum * sm, -tsum * cm, dy * cm * tdif
    jac[3, 2], jac[4, 2] = (dx * cm - dz * sm) * tsum, -dy * sm * tdif
    jac[1, 3] = jac[1, 4] = qbar * P[V.I_CZ]
    c_l = qbar * P[V.I_CL]
    jac[2, 3], jac[2, 4], jac[2, 5], jac[2, 6] = c_l, -c_l, c_l, -c_l
    jac[3, 3] = jac[3, 4] = qbar * P[V.I_CM]
    jac[4, 5] = jac[4, 6] = qbar * P[V.I_CN]
    f0 = D.f_control(act, qbar, P)
    f0r = (f0[0], f0[2], f0[3], f0[4], f0[5])
    dem = (demand[0], demand[2], demand[3], demand[4], demand[5])
    for i in range(5):
        s = 0.0
        for j in range(D.N_ACT):
            s += jac[i, j] * act[j]
        v[i] = (dem[i] - f0r[i]) + s
    step = P[V.I_SURF_RATE] * dt if dt > 0.0 else 0.0
    mu_step, tilt = cst[_C_MU_STEP], cst[_C_TILT]
    t_min, t_max, surf_max = P[V.I_THRUST_MIN], P[V.I_THRUST_MAX], P[V.I_SURF_MAX]
    lo = np.empty(D.N_ACT)
    hi = np.empty(D.N_ACT)
    lo[0] = lo[1] = t_min
    hi[0] = hi[1] = t_max
    lo[2] = min(tilt, max(-tilt, act[D.A_MU] - mu_step))      # tilt trust region
    hi[2] = max(-tilt, min(tilt, act[D.A_MU] + mu_step))
    for j in range(D.A_EL, D.N_ACT):                          # surface rate limits
        lo[j] = max(-surf_max, act[j] - step)
        hi[j] = min(surf_max, act[j] + step)
    lo_b, hi_b, up_b = box[0], box[1], box[2]
    cmd = buf[_B_CMD:_B_CMD + D.N_ACT]
    n = B.shape[1]
    if n == D.N_ACT:   # differential thrust: T_p and T_s apart
        for j in range(n):
            lo_b[j], hi_b[j] = lo[j], hi[j]
            for i in range(5):
                B[i, j] = jac[i, j]
    else:              # T_p = T_s = T: one column for both
        lo_b[0], hi_b[0] = lo[0], hi[0]
        for i in range(5):
            B[i, 0] = jac[i, 0] + jac[i, 1]
        for j in range(1, n):
            lo_b[j], hi_b[j] = lo[j + 1], hi[j + 1]
            for i in range(5):
                B[i, j] = jac[i, j + 1]
    for j in range(n):   # rest: no thrust, no tilt, surfaces centred
        up_b[j] = _clip(0.0, lo_b[j], hi_b[j])
    status, x_u, active, it, ok = _wls_kernel(B, v, lo_b, hi_b, up_b, W_u, W_v, False, gamma,
                                              u, ws, warm, max_iter)
    if status:
        return status, x_u, active, it, ok, False
    if n == D.N_ACT:
        for j in range(n):
            cmd[j] = x_u[j]
    else:
        cmd[0] = cmd[1] = x_u[0]
        for j in range(1, n):
            cmd[j + 1] = x_u[j]
    fc = D.f_control(cmd, qbar, P)
    for i in range(6):
        buf[_B_ACHIEVED + i] = fc[i]
    # Saturated: an actuator at a position limit (rate limits and the tilt trust region bind
    # on most ticks while the commands move, and are not counted).
    at_limit = (max(cmd[0], cmd[1]) >= t_max or min(cmd[0], cmd[1]) <= t_min
                or abs(cmd[D.A_MU]) >= tilt)
    for j in range(D.A_EL, D.N_ACT):
        at_limit = at_limit or abs(cmd[j]) >= surf_max

    # 6. G U of the force the commands produce, for the observer's next correction
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += Minv[i, j] * fc[j]
        buf[_B_GU + i] = s
    return status, x_u, active, it, ok, at_limit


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
        # The allocation problem of the tick (rows X, Z, L, M, N; one thrust column without
        # differential thrust), rewritten in place: B, v and the rows lo, hi, u_p.
        n = D.N_ACT if profile.diff_thrust else D.N_ACT - 1
        self._B, self._v, self._box = np.empty((5, n)), np.empty(5), np.empty((3, n))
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
        # The constants of the compiled tick.
        cst = np.empty(_C_LEN)
        cst[_C_LIM:_C_LIM + 6] = [p["VEL_ACC_MAX"]] * 3 + [
            p["ATT_ACC_MAX_R"], p["ATT_ACC_MAX_P"], p["ATT_ACC_MAX_Y"]]
        cst[_C_K3] = p["VEL_K3"]
        cst[_C_LIMIT] = p["CTRL_LIMIT"]
        cst[_C_DO] = p["CTRL_DO"]
        cst[_C_MU_STEP] = p["ALLOC_MU_STEP"]
        cst[_C_TILT] = min(prof.tilt_max, math.radians(p["ALLOC_TILT_MAX"]))
        self._cst = cst
        self._wobs_on = bool(p["WOBS_ENABLE"])

    # -----------------------------------------------------------------------------------------
    def step(self, m: Measurement) -> np.ndarray:
        """Actuator command (7,) for the tick at time ``m.t``.

        The arithmetic runs in two compiled kernels around the guider, the wind observer and
        the attitude law: :func:`_kinematics` (attitude and velocities in NED) and
        :func:`_tick` (velocity loop, demand, allocation, observer bookkeeping).
        """
        dt = 0.0 if self.t_prev is None else m.t - self.t_prev
        dt_obs = dt if dt > 0.0 else 0.0
        self.t_prev = m.t
        buf = np.empty(_B_LEN)
        _kinematics(m.q, m.v_b, m.airspeed, m.alpha, m.beta, buf)
        eta = buf[_B_ETA:_B_ETA + 3]

        # 1. reference and guidance
        p_r, v_r, a_r = self.reference.sample(m.t)
        g = self.guidance.step(max(dt, 1e-3), m.p_n, buf[_B_VN:_B_VN + 3], m.beta, p_r, v_r,
                               a_r)

        # 2. wind observer from air data
        if self._wobs_on:
            v_w = self.wobs.update(dt_obs, m.p_n, buf[_B_VAIR:_B_VAIR + 3])
        else:
            v_w = np.zeros(3)

        # 3. attitude law; its velocity loop and steps 4-6 in the compiled tick
        omega_dot = self.law.omega_dot(dt_obs, eta, m.w_b, g.eta_d, g.eta_d_dot, g.eta_d_ddot)
        alloc = self.alloc
        w_u, w_v, gamma, max_iter, u, ws, warm = alloc._wls_start(self._B.shape[1])
        B, v, box = self._B, self._v, self._box
        status, x_u, active, it, ok, saturated = _tick(
            dt, dt_obs, m.q, m.v_b, m.w_b, m.airspeed, v_w, g.eta_d, g.eta_d_dot, g.v_c, g.a_c,
            omega_dot, *self.ndo._correct_args(), self.P, self.M, self.Minv, self._cst, w_u,
            w_v, gamma, max_iter, self.act, u, ws, warm, B, v, box, buf)
        self.ndo.f_hat = buf[_B_FHAT:_B_FHAT + 6]
        alloc._wls_finish(status, B, v, box[0], box[1], box[2], x_u, active, it, ok, u, ws)
        self.ndo.record(buf[_B_GU:_B_GU + 6])
        cmd = buf[_B_CMD:_B_CMD + D.N_ACT]
        self.act = cmd
        d_hat = getattr(self.law, "d_hat", None)
        self.last = TickLog(m.t, p_r, eta, g.eta_d, buf[_B_FHAT_LOG:_B_FHAT_LOG + 6],
                            np.zeros(3) if d_hat is None else d_hat, v_w,
                            buf[_B_DEMAND:_B_DEMAND + 6], buf[_B_ACHIEVED:_B_ACHIEVED + 6],
                            saturated, cmd)
        return cmd
