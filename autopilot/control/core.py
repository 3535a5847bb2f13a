"""The autopilot core: one control tick from measurements to actuator commands.

The tick is the block diagram of paper Fig. 2, one compiled call (:func:`tick`) composing the
blocks in order, each a compiled function with named inputs:

1. kinematics: eta, the inertial and the air velocity in NED (docs/spec/frames.md);
2. reference xi_r(t) -> guidance (:mod:`autopilot.control.guidance`) -> eta_d and its
   derivatives, v_c, a_c;
3. wind observer, eqs. (70)-(71) (:func:`observers.wind_update`);
4. attitude law (:func:`attitude.omega_dot`) -> omega_dot_d; CLF velocity loop
   (:mod:`autopilot.control.velocity`) -> v_dot_d;
5. the model's acceleration F(x) = M_a^-1 (model forces) (:func:`model_acceleration`) and
   the disturbance observer's correction (:func:`observers.ndo_correct`);
6. the force and moment demand, eqs. (17) and (56) with the command limits
   (:func:`force_demand`, docs/spec/control.md §13);
7. allocation on [X, Z, L, M, N] over the physical actuators
   (:mod:`autopilot.control.allocation`) -> the command;
8. the force the command gives; G U for the observer's next correction, of the positions it
   moves lagging actuators to (:func:`observers.ndo_record`, :mod:`airship.physics.actuators`).

Gains and states are structured records (:data:`CORE`, one field per block), set from the
parameter table by :meth:`AutopilotCore.set_params`; the measurement is the sensor sample of
:mod:`airship.physics.state`; each tick's signals come back as a :class:`TickLog`. Time is an
argument; the core reads no clock and never imports ``sitl``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from airship.physics import actuators, frames
from airship.physics import dynamics as D
from airship.physics import state as S
from airship.physics import vehicle as V
from airship.physics.state import Measurement
from airship.physics.vehicle import VehicleProfile
from airship.mission.trajectory import JoiningPath
from autopilot.control import attitude, guidance, observers, velocity
from autopilot.control.allocation import active_set, problem, wls
from params import table

__all__ = ["AutopilotCore", "Estimates", "Measurement", "TickLog", "tick"]

LIMITS = np.dtype([
    ("acc_max", np.float64, 6),   # VEL_ACC_MAX x 3 (m/s^2), ATT_ACC_MAX_R, _P, _Y (rad/s^2)
    ("k3", np.float64),           # VEL_K3, 1/s
    ("limit_share", np.bool_),    # CTRL_LIMIT 1: bound the law's share beyond the model
    ("compensate", np.bool_),     # CTRL_DO: add the observer's u_f (eq. 16)
    ("anti_windup", np.bool_),    # CTRL_AW: u_f inside the limits, the estimates conditioned
    ("typical", np.float64, 6),   # a typical demand per axis, N and N m (ALLOC_W_*; Y: X's)
])
"""The velocity loop's gain and the demand's command limits."""

CORE = np.dtype([
    ("guid_gains", guidance.GAINS), ("guid", guidance.STATE),
    ("att_gains", attitude.GAINS), ("att", attitude.STATE),
    ("ndo_l", np.float64, 6), ("ndo", observers.NDO_STATE),
    ("wind_gains", observers.WIND_GAINS), ("wind", observers.WIND_STATE),
    ("limits", LIMITS),
    ("alloc_gains", problem.GAINS), ("alloc", problem.STATE),
    ("started", np.bool_), ("t_prev", np.float64),   # the last tick's time, s
    ("act", np.float64, D.N_ACT),                    # the last command
    ("act_est", np.float64, D.N_ACT),                # positions under it, lagged profiles
    ("short", np.float64, 6),                        # the last shortfall (see shortfall)
    ("clipped", np.float64, 6),                      # the last cut of the command limits
])
"""Every block's gains and state, one record."""


def _layout(fields) -> dict:
    """Named slices (an int for a scalar) of consecutive float64 fields ``(name, size)``."""
    out, i = {}, 0
    for name, size in fields:
        out[name] = i if size == 1 else slice(i, i + size)
        i += size
    out["size"] = i
    return out


LOG_FIELDS = (
    ("t", 1), ("p_r", 3), ("p_path", 3), ("eta", 3), ("eta_d", 3), ("f_hat", 6), ("d_hat", 3),
    ("v_w_hat", 3),
    ("demand", 6), ("achieved", 6), ("g_u", 6), ("saturated", 1), ("cmd", D.N_ACT),
    ("short", 6), ("clipped", 6),
    ("B", problem.N_ROWS * D.N_ACT), ("v", problem.N_ROWS), ("lo", D.N_ACT), ("hi", D.N_ACT),
    ("u_p", D.N_ACT), ("u", D.N_ACT), ("active", D.N_ACT), ("iterations", 1),
    ("converged", 1), ("bad_value", 1),
)
"""One tick's signals (float64; flags 0 or 1), the layout of :class:`TickLog`; the allocation
problem and result in their first n columns (B row major, 5 x 7). ``short``: the demand the
allocation did not deliver, per axis (N, N m; 0 within SHORT_TOLERANCE of the typical demand);
``clipped``: the acceleration the command limits took off the demand (m/s^2, rad/s^2)."""
SHORT_TOLERANCE = 1e-3
"""A shortfall below this fraction of the axis's typical demand (ALLOC_W_*) counts as none."""
LOG = _layout(LOG_FIELDS)
L_T, L_P_R, L_P_PATH, L_ETA, L_ETA_D = (LOG[k] for k in ("t", "p_r", "p_path", "eta", "eta_d"))
L_F_HAT, L_D_HAT, L_V_W_HAT = LOG["f_hat"], LOG["d_hat"], LOG["v_w_hat"]
L_DEMAND, L_ACHIEVED, L_G_U = LOG["demand"], LOG["achieved"], LOG["g_u"]
L_SATURATED, L_CMD, L_SHORT, L_CLIPPED = (LOG[k] for k in ("saturated", "cmd", "short", "clipped"))
L_B, L_V, L_LO, L_HI, L_U_P = LOG["B"], LOG["v"], LOG["lo"], LOG["hi"], LOG["u_p"]
L_U, L_ACTIVE, L_ITERATIONS, L_CONVERGED, L_BAD = (LOG["u"], LOG["active"], LOG["iterations"],
                                                  LOG["converged"], LOG["bad_value"])


@njit(cache=True)
def kinematics(m):
    """(eta, v_n, v_air_n) of a sensor sample: ZYX Euler angles (rad), the inertial velocity
    R v_b and the air velocity R v_air in NED (m/s), v_air from airspeed, alpha and beta."""
    q = m[S.S_Q]
    r = frames.rotation(q)
    eta = frames.euler_from_quat(q)
    v_n = frames.to_ned(r, m[S.S_VB])
    va, alpha, beta = m[S.S_AIRSPEED], m[S.S_ALPHA], m[S.S_BETA]
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    v_air_n = frames.to_ned(r, (va * (ca * cb), va * sb, va * (sa * cb)))
    return eta, v_n, v_air_n


@njit(cache=True)
def model_acceleration(P, Minv, q, v_b, w_b, v_w):
    """F(x) = M_a^-1 (model forces) (6,) at zero command, in the estimated wind ``v_w``
    (NED): the controller's nominal model (eq. 56, docs/spec/observers.md §8.3)."""
    x = np.zeros(S.N_STATE)
    x[S.QUAT] = q
    x[S.VB] = v_b
    x[S.WB] = w_b
    f_model = D.body_forces(x, np.zeros(D.N_ACT), v_w, (0.0, 0.0, 0.0), P)[0]
    return _times(Minv, f_model)


@njit(cache=True)
def _times(A, x):
    """A x of a 6 x 6 matrix and a 6-vector (the sums in index order)."""
    out = np.empty(6)
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += A[i, j] * x[j]
        out[i] = s
    return out


@njit(cache=True)
def force_demand(lim, law, free, f_hat, M, clipped):
    """U = U_BSMC + u_f (eq. 17) with U_BSMC = M_a nu_dot_d - F (eq. 56) and u_f = -M_a f_hat
    (eq. 16), as the generalised force (6,), N and N m (docs/spec/control.md §13).

    The command limits bound either the law's output nu_dot_d (``limit_share`` off) or its
    share beyond the model, nu_dot_d - M_a^-1 F (on: the actuators then never fight the
    pendulum to hold a bounded total acceleration). Without ``anti_windup`` the observer's
    -f_hat is added after the limit, as eq. (17) adds u_f to U_BSMC; with it, the
    compensation is part of what is limited, so that nothing beyond the limits is asked for
    and what the limits took is known: ``clipped`` (6,) gets it. No side force effector: the
    side acceleration is whatever leaves U_Y = 0.
    """
    share = np.empty(6)
    for i in range(6):
        a = lim.acc_max[i]
        comp = f_hat[i] if lim.compensate else 0.0
        inside = comp if lim.anti_windup else 0.0
        want = law[i] - inside - (free[i] if lim.limit_share else 0.0)
        got = problem.clip(want, -a, a)
        clipped[i] = want - got
        share[i] = got - (0.0 if lim.limit_share else free[i]) - (comp - inside)
    y = D.AX_Y
    s = 0.0
    for j in range(6):
        s += M[y, j] * share[j]
    share[y] = -(s - M[y, y] * share[y]) / M[y, y]
    clipped[y] = 0.0
    return _times(M, share)


@njit(cache=True)
def shortfall(lim, demand, achieved, out):
    """demand - achieved per axis (N, N m) into ``out``, 0 where it is within SHORT_TOLERANCE
    of the axis's typical demand: what the allocation could not give."""
    for i in range(6):
        e = demand[i] - achieved[i]
        out[i] = e if abs(e) > SHORT_TOLERANCE * lim.typical[i] else 0.0


@njit(cache=True)
def allocate(g, s, act, demand, qbar, dt, P, out):
    """The command for ``demand`` at dynamic pressure ``qbar`` (:mod:`autopilot.control.
    allocation`), warm-started from ``s``; the problem, the result and the command go to the
    log ``out``. Returns False on a bad value in the problem (nothing allocated)."""
    n = g.n
    B, v, lo, hi, u_p = problem.build(act, demand, qbar, dt, P, g.mu_step, g.tilt, n)
    b = out[L_B]
    for i in range(problem.N_ROWS):
        for j in range(n):
            b[i * D.N_ACT + j] = B[i, j]
    out[L_V] = v
    out[L_LO][:n] = lo
    out[L_HI][:n] = hi
    out[L_U_P][:n] = u_p
    u, ws = np.empty(n), np.zeros(n)
    if s.warm:
        u[:] = s.u[:n]
        ws[:] = s.ws[:n]
    status, x, active, it, ok = wls.solve_into(B, v, lo, hi, u_p, g.w_u[:n].copy(),
                                               g.w_v.copy(), False, g.gamma, u, ws, s.warm,
                                               g.max_iter)
    out[L_BAD] = 1.0 if status else 0.0
    if status:
        return False
    s.u[:n] = u
    s.ws[:n] = ws
    s.warm = True
    out[L_U][:n] = x
    out[L_ACTIVE][:n] = active
    out[L_ITERATIONS] = it
    out[L_CONVERGED] = 1.0 if ok else 0.0
    cmd = problem.command(x, n)
    out[L_CMD] = cmd
    out[L_SATURATED] = 1.0 if problem.saturated(cmd, P, g.tilt) else 0.0
    return True


@njit(cache=True)
def _log_signals(out, t, eta, g, p_r, f_hat, d_hat, v_w, demand):
    """The tick's signals before the allocation, into the log ``out``."""
    out[L_T] = t
    out[L_P_R] = p_r
    out[L_ETA_D] = g.eta_d
    out[L_DEMAND] = demand
    out[L_F_HAT] = f_hat
    out[L_D_HAT] = d_hat
    e, w = out[L_ETA], out[L_V_W_HAT]
    for i in range(3):
        e[i] = eta[i]
        w[i] = v_w[i]


@njit(cache=True)
def _achieved(out, c, qbar, dt, P, Minv):
    """The force the command gives (into the log); G U for the observer: of the command, or
    where the actuators lag (``actuators.has_dynamics``) of the positions it moves them to."""
    cmd = out[L_CMD]
    c.act[:] = cmd
    fc = D.f_control(cmd, qbar, P)
    achieved = out[L_ACHIEVED]
    for i in range(6):
        achieved[i] = fc[i]
    if actuators.has_dynamics(P):  # the plant's own actuator model, on the commands
        c.act_est[:] = actuators.actuator_step(c.act_est, cmd, dt, P)
        fc = D.f_control(c.act_est, qbar, P)
    out[L_G_U] = g_u = _times(Minv, fc)
    observers.ndo_record(c.ndo, g_u)


@njit(cache=True)
def tick(core, meas, ref, P, M, Minv, log):
    """One control tick (the module docstring's steps) on the :data:`CORE` record ``core``
    (shape (1,), advanced in place) with the sensor sample ``meas`` (17,) and the reference
    ``ref`` (3, 3: position, velocity and acceleration, NED); the tick's signals go to ``log``
    (float64, the :data:`LOG_FIELDS` layout). Returns False on a bad value in the allocation
    problem."""
    c = core[0]
    p_r, v_r, a_r = ref[0], ref[1], ref[2]
    t = meas[S.S_T]
    dt = t - c.t_prev if c.started else 0.0
    dt_obs = dt if dt > 0.0 else 0.0
    c.t_prev, c.started = t, True
    p_n, v_b, w_b = meas[S.S_PN], meas[S.S_VB], meas[S.S_WB]
    eta, v_n, v_air_n = kinematics(meas)
    g = guidance.step(c.guid_gains, c.guid, max(dt, 1e-3), p_n, v_n, meas[S.S_BETA], p_r, v_r,
                      a_r)
    if c.guid_gains.bank_free:                         # guidance §7.11
        g.eta_d[0] += guidance.floating_bank(c.guid_gains, c.guid, max(dt, 1e-3), c.act,
                                             meas[S.S_AIRSPEED], c.ndo.f_hat, M, eta[1], P)
    v_w = (0.0, 0.0, 0.0)
    if c.wind_gains.on:
        v_w = observers.wind_update(c.wind_gains, c.wind, dt_obs, p_n, v_air_n)
    omega_dot = attitude.omega_dot(c.att_gains, c.att, dt_obs, eta, w_b, g.eta_d, g.eta_d_dot,
                                   g.eta_d_ddot, c.short[3:], c.clipped[3:])
    v_d, v_d_dot = velocity.desired_velocity(g.eta_d, g.eta_d_dot, g.v_c, g.a_c)
    v_dot = velocity.accel(c.limits.k3, v_b, v_d, v_d_dot)
    law = np.empty(6)                                   # nu_dot_d = [v_dot_d, omega_dot_d]
    for i in range(3):
        law[i], law[3 + i] = v_dot[i], omega_dot[i]
    free = model_acceleration(P, Minv, meas[S.S_Q], v_b, w_b, v_w)
    observers.ndo_correct(c.ndo_l, c.ndo, dt_obs, meas[S.S_NU], free)
    demand = force_demand(c.limits, law, free, c.ndo.f_hat, M, c.clipped)
    log[L_CLIPPED] = c.clipped
    _log_signals(log, t, eta, g, p_r, c.ndo.f_hat, c.att.d_hat, v_w, demand)
    qbar = 0.5 * P[V.I_RHO] * meas[S.S_AIRSPEED]**2
    if not allocate(c.alloc_gains, c.alloc, c.act, demand, qbar, dt, P, log):
        return False
    _achieved(log, c, qbar, dt, P, Minv)
    shortfall(c.limits, demand, log[L_ACHIEVED], c.short)
    log[L_SHORT] = c.short
    return True


class TickLog:
    """One tick's signals, a named view of its log (float64, :data:`LOG_FIELDS`); treat it as
    immutable.

    ``t`` (s); ``p_r`` (3,) m NED, the reference flown; ``p_path`` (3,) m NED, the path's
    own, which differs from ``p_r`` while a joining runs; ``eta`` and ``eta_d`` (3,) rad;
    ``f_hat`` (6,) m/s^2 and rad/s^2; ``d_hat`` (3,) rad/s^2; ``v_w_hat`` (3,) m/s NED;
    ``demand`` and ``achieved`` (6,) N and N m; ``g_u`` (6,) M_a^-1 achieved (what the
    observer records for its next correction); ``short`` (6,) what the allocation did not
    deliver (N, N m); ``clipped`` (6,) what the command limits took off (m/s^2, rad/s^2);
    ``saturated``; ``cmd`` (7,) the physical actuator command; and the allocation: ``B``
    (5, n), ``v`` (5,), ``lo``, ``hi``, ``u_p``, ``u``, ``active`` (n,), ``iterations``,
    ``converged``.
    """

    __slots__ = ("values", "n")

    def __init__(self, values: np.ndarray, n: int):
        self.values, self.n = values, n

    @classmethod
    def of(cls, n: int = D.N_ACT, **fields) -> "TickLog":
        """A log holding ``fields`` by name (the others zero): for tests and tools."""
        values = np.zeros(LOG["size"])
        for name, value in fields.items():
            if name not in LOG or name == "size":
                raise ValueError(f"a tick log has no field {name!r}")
            values[LOG[name]] = value
        return cls(values, n)

    t = property(lambda self: float(self.values[L_T]))
    p_r = property(lambda self: self.values[L_P_R])
    p_path = property(lambda self: self.values[L_P_PATH])
    eta = property(lambda self: self.values[L_ETA])
    eta_d = property(lambda self: self.values[L_ETA_D])
    f_hat = property(lambda self: self.values[L_F_HAT])
    d_hat = property(lambda self: self.values[L_D_HAT])
    v_w_hat = property(lambda self: self.values[L_V_W_HAT])
    demand = property(lambda self: self.values[L_DEMAND])
    achieved = property(lambda self: self.values[L_ACHIEVED])
    g_u = property(lambda self: self.values[L_G_U])
    short = property(lambda self: self.values[L_SHORT])
    clipped = property(lambda self: self.values[L_CLIPPED])
    saturated = property(lambda self: bool(self.values[L_SATURATED]))
    cmd = property(lambda self: self.values[L_CMD])
    B = property(lambda self: self.values[L_B].reshape(problem.N_ROWS, D.N_ACT)[:, :self.n])
    v = property(lambda self: self.values[L_V])
    lo = property(lambda self: self.values[L_LO][:self.n])
    hi = property(lambda self: self.values[L_HI][:self.n])
    u_p = property(lambda self: self.values[L_U_P][:self.n])
    u = property(lambda self: self.values[L_U][:self.n])
    active = property(lambda self: self.values[L_ACTIVE][:self.n].astype(np.int8))
    iterations = property(lambda self: int(self.values[L_ITERATIONS]))
    converged = property(lambda self: bool(self.values[L_CONVERGED]))


class Estimates(NamedTuple):
    """The core's estimates: f_hat (6,) m/s^2 and rad/s^2 (eq. 13), d_hat (3,) rad/s^2
    (eq. 51), v_w_hat (3,) m/s NED (eqs. 70-71)."""

    f_hat: np.ndarray
    d_hat: np.ndarray
    v_w_hat: np.ndarray


_ALLOC_KEYS = ("ALLOC_GAMMA", "ALLOC_ITER", "ALLOC_W_X", "ALLOC_W_Z", "ALLOC_W_L",
               "ALLOC_W_M", "ALLOC_W_N")


class AutopilotCore:
    """Guidance, observers, control and allocation for one airship.

    Parameters
    ----------
    profile : VehicleProfile
        The controller's nominal model (the plant may differ).
    params : dict
        Values for every entry of ``params.table`` (see :func:`params.table.validated`).
    reference : object with ``sample(t) -> (3, 3)``
        The trajectory to follow: position, velocity, acceleration, NED
        (:mod:`airship.mission.trajectory`). With GUID_JOIN the core flies a
        :class:`airship.mission.trajectory.JoiningPath` onto it from the airship's position at
        the first tick after the reference is set.
    """

    def __init__(self, profile: VehicleProfile, params: dict, reference):
        self.profile = profile
        self.P = V.pack(profile)
        self.M = D.mass_matrix(profile)
        self.Minv = np.linalg.inv(self.M)
        self._core = np.zeros(1, CORE)
        self.reference = reference
        self.params: dict | None = None
        self.set_params(params)
        self.last: TickLog | None = None

    def set_params(self, params: dict) -> None:
        """Take a new parameter set (validated), effective from the next tick.

        Gains change in place: the guidance filters, the observers' estimates and the
        adaptive estimate carry on; a change of CTRL_LAW starts the attitude law afresh, a
        change of the allocator's weights its warm start.
        """
        p = table.validated(params)
        old, self.params = self.params, p
        c = self._core[0]
        c["guid_gains"] = guidance.gains(p)[0]
        if old is None or old["CTRL_LAW"] != p["CTRL_LAW"]:
            c["att"] = np.zeros((), attitude.STATE)
        c["att_gains"] = attitude.gains(p, table.CONTROLLERS[p["CTRL_LAW"]])[0]
        c["ndo_l"] = [p[f"NDO_L{i}"] for i in range(1, 7)]
        c["wind_gains"] = (p["WOBS_L_XI"], p["WOBS_L_W"], bool(p["WOBS_ENABLE"]))
        lim = c["limits"]
        lim["acc_max"] = [p["VEL_ACC_MAX"]] * 3 + [p["ATT_ACC_MAX_R"], p["ATT_ACC_MAX_P"],
                                                   p["ATT_ACC_MAX_Y"]]
        lim["k3"] = p["VEL_K3"]
        lim["limit_share"], lim["compensate"] = bool(p["CTRL_LIMIT"]), bool(p["CTRL_DO"])
        lim["anti_windup"] = bool(p["CTRL_AW"])
        lim["typical"] = [p["ALLOC_W_X"], p["ALLOC_W_X"], p["ALLOC_W_Z"], p["ALLOC_W_L"],
                          p["ALLOC_W_M"], p["ALLOC_W_N"]]
        self._set_allocation(p, reset=old is None or any(old[k] != p[k] for k in _ALLOC_KEYS))

    def _set_allocation(self, p: dict, reset: bool) -> None:
        prof = self.profile
        t_max = max(abs(prof.thrust_min), abs(prof.thrust_max))
        span = [t_max, t_max, prof.tilt_max] + [prof.surf_max] * 4  # by actuator, A_*
        columns = range(D.N_ACT) if prof.diff_thrust else problem.EQUAL_COLUMNS
        ranges = [span[a] for a in columns]
        w_v = 1.0 / np.array([p["ALLOC_W_X"], p["ALLOC_W_Z"], p["ALLOC_W_L"], p["ALLOC_W_M"],
                              p["ALLOC_W_N"]])
        w_u = 1.0 / np.array(ranges)
        active_set.validate_weights(w_u, w_v)
        g = self._core[0]["alloc_gains"]
        g["n"], g["w_u"][:len(ranges)], g["w_v"] = len(ranges), w_u, w_v
        g["gamma"], g["max_iter"], g["mu_step"] = p["ALLOC_GAMMA"], p["ALLOC_ITER"], \
            p["ALLOC_MU_STEP"]
        g["tilt"] = min(prof.tilt_max, math.radians(p["ALLOC_TILT_MAX"]))
        self._n = len(ranges)
        if reset:
            self._core[0]["alloc"] = np.zeros((), problem.STATE)

    @property
    def reference(self):
        """The path to follow; setting it starts a new joining (GUID_JOIN) at the next tick."""
        return self._path

    @reference.setter
    def reference(self, reference) -> None:
        self._path, self._flown = reference, None

    @property
    def flown(self):
        """The reference flown: the path, or the joining onto it (None before a tick)."""
        return self._flown

    def _flown_at(self, m: Measurement):
        if self._flown is None:
            p = self.params
            self._flown = self._path if not p["GUID_JOIN"] else JoiningPath(
                self._path, m.t, m.p_n, p["GUID_JOIN_ACC"], p["GUID_JOIN_VEL"])
        return self._flown

    @property
    def law(self) -> str:
        """The attitude law flown (a name of ``params.table.CONTROLLERS``)."""
        return attitude.law_name(self._core[0]["att_gains"])

    act = property(lambda self: self._core[0]["act"].copy(),
                   doc="The last command (7,), zero before the first tick.")

    @property
    def estimates(self) -> Estimates:
        """The estimates now (copies): the disturbance observer's, the adaptive law's and
        the wind observer's."""
        c = self._core[0]
        return Estimates(c["ndo"]["f_hat"].copy(), c["att"]["d_hat"].copy(),
                         c["wind"]["v_w"].copy())

    @property
    def allocation_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """(W_u (n,), W_v (5,)): the allocation's input and channel weights
        (docs/spec/allocation.md §9.4)."""
        g = self._core[0]["alloc_gains"]
        return g["w_u"][:self._n].copy(), g["w_v"].copy()

    def step(self, m: Measurement) -> np.ndarray:
        """Actuator command (7,) for the tick at time ``m.t``; the tick's signals in
        :attr:`last`. ValueError when the allocation problem holds a bad value (NaN or inf:
        a non-finite measurement), naming it."""
        log = np.zeros(LOG["size"])
        flown = self._flown_at(m)
        ok = tick(self._core, m.values, flown.sample(m.t), self.P, self.M, self.Minv, log)
        log[L_P_PATH] = log[L_P_R] if flown is self._path else self._path.sample(m.t)[0]
        last = TickLog(log, self._n)
        if not ok:
            active_set.raise_bad_values(last.B, last.v, last.lo, last.hi, last.u_p, None, None,
                                        False)
        self.last = last
        return last.cmd
