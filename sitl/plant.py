"""The simulated airship: right-hand side, actuators and fixed-step RK4
(docs/spec/dynamics.md §4-5).

:func:`derivatives` is the one pure right-hand side ``x_dot = f(t, x, act, ...)`` (no clock,
no RNG, no I/O); :func:`rk4_step` integrates it with the actuators held over the step;
:func:`~airship.physics.actuators.actuator_step` applies position, rate and thrust limits (and
the optional lag) to a command; :func:`simulate` flies a command sequence inside compiled
code. :class:`Plant` is the thin object the SITL server and the in-process harness drive.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from airship.physics import dynamics as D
from airship.physics import frames
from airship.physics.actuators import actuator_step
from airship.physics import state as S
from airship.physics import vehicle as V
from airship.physics.vehicle import VehicleProfile
from sitl import environment as E
from sitl.environment import Environment


@njit(cache=True)
def air_motion(t, x, r, env, turb, gust_on):
    """The wind at state ``x`` (attitude matrix ``r``, :func:`airship.physics.frames.rotation`
    of its quaternion) and time ``t`` and what it does to the hull's air data.

    Returns ``(v_w, a_w, x_air_dot)``: the wind (NED, m/s), its acceleration along the flight
    (NED, m/s^2: the gust's gradient times the air distance's rate, plus the turbulence's time
    derivative) and the rate of the air distance (m/s: the airspeed once the gust has started,
    eq. 68's x_d; zero before).
    """
    vw, dvdx, dvdt = E.wind(x[S.X_AIR], env, turb, t, gust_on)
    vwb = frames.to_body(r, vw)
    v_b = x[S.VB]
    ur, vr, wr = v_b[0] - vwb[0], v_b[1] - vwb[1], v_b[2] - vwb[2]
    va = math.sqrt(ur * ur + vr * vr + wr * wr)
    xa = va if gust_on else 0.0
    aw = (dvdx[0] * xa + dvdt[0], dvdx[1] * xa + dvdt[1], dvdx[2] * xa + dvdt[2])
    return vw, aw, xa


@njit(cache=True)
def aero_uncertainty(fa, alpha, env):
    """Paper eq. (67): what the uncertain hull aerodynamics add to the model's ``fa`` (6-tuple,
    N and N m) at angle of attack ``alpha`` (rad): the factors, less the nominal 1, are
    delta + slope alpha from ``env`` (the paper's: 1.3 + 0.5 alpha on X and Y,
    1.3 - 0.5 alpha on Z, 0.7 - 0.5 alpha on L, M, N)."""
    kxy = env[E.E_AERO_DXY] + env[E.E_AERO_SXY] * alpha
    kz = env[E.E_AERO_DZ] + env[E.E_AERO_SZ] * alpha
    kmom = env[E.E_AERO_DM] + env[E.E_AERO_SM] * alpha
    return (kxy * fa[0], kxy * fa[1], kz * fa[2], kmom * fa[3], kmom * fa[4], kmom * fa[5])


@njit(cache=True)
def derivatives_into(out, t, x, act, P, Minv, env, turb, gust_on):
    """Write x_dot (14,) into ``out``: paper eqs. (1), (5), (12) with the environment of
    docs/spec/scenarios.md §6.

    ``gust_on`` says whether the gust has started; it is an event at a step boundary (see
    :func:`gust_started`), held over a step like the actuators, so that no RK4 stage straddles
    the start.
    """
    r = frames.rotation(x[S.QUAT])
    vw, aw, xa = air_motion(t, x, r, env, turb, gust_on)
    force, fa, _, alpha = D.body_forces(x, act, vw, aw, P)
    f0, f1, f2, f3, f4, f5 = force
    if env[E.E_UNCERTAIN] > 0.0:
        u = aero_uncertainty(fa, alpha, env)
        f0 += u[0]
        f1 += u[1]
        f2 += u[2]
        f3 += u[3]
        f4 += u[4]
        f5 += u[5]
    nu_dot = out[S.NU]
    for i in range(6):
        nu_dot[i] = env[E.E_F0 + i] + (Minv[i, 0] * f0 + Minv[i, 1] * f1 + Minv[i, 2] * f2
                                       + Minv[i, 3] * f3 + Minv[i, 4] * f4 + Minv[i, 5] * f5)
    pn = frames.to_ned(r, x[S.VB])
    p_dot = out[S.PN]
    p_dot[0], p_dot[1], p_dot[2] = pn[0], pn[1], pn[2]
    quat, w_b = x[S.QUAT], x[S.WB]
    q0, q1, q2, q3 = quat[0], quat[1], quat[2], quat[3]
    p, q, rr = w_b[0], w_b[1], w_b[2]
    q_dot = out[S.QUAT]
    q_dot[0] = 0.5 * (-q1 * p - q2 * q - q3 * rr)
    q_dot[1] = 0.5 * (q0 * p + q2 * rr - q3 * q)
    q_dot[2] = 0.5 * (q0 * q - q1 * rr + q3 * p)
    q_dot[3] = 0.5 * (q0 * rr + q1 * q - q2 * p)
    out[S.X_AIR] = xa


@njit(cache=True)
def derivatives(t, x, act, P, Minv, env, turb, gust_on):
    """x_dot of the plant (14,): the one pure right-hand side (see :func:`derivatives_into`)."""
    out = np.empty(S.N_STATE)
    derivatives_into(out, t, x, act, P, Minv, env, turb, gust_on)
    return out


@njit(cache=True)
def lumped_disturbance(t, x, act, P, Minv, env, turb, v_w_model):
    """The lumped disturbance (6,), m/s^2 and rad/s^2, body: what the true plant accelerates
    beyond the controller's nominal model at the same state and actuator positions.

    nu_dot (eqs. 1, 5, 12 with everything the scenario adds: the injected s f, the eq. (67)
    uncertainty, the wind's acceleration terms) less M_a^-1 F_model, the model forces in the
    wind ``v_w_model`` (NED) with no wind acceleration, as the autopilot evaluates them
    (:func:`autopilot.control.core.model_acceleration` with the command's force). With the
    autopilot's wind estimate for ``v_w_model`` this is what its disturbance observer
    estimates (eq. 13); with the true wind, the disturbance beyond a perfect wind estimate.
    """
    out = np.empty(S.N_STATE)
    derivatives_into(out, t, x, act, P, Minv, env, turb, gust_started(t, env))
    f_model = D.body_forces(x, act, v_w_model, (0.0, 0.0, 0.0), P)[0]
    lumped = np.empty(6)
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += Minv[i, j] * f_model[j]
        lumped[i] = out[S.NU][i] - s
    return lumped


@njit(cache=True)
def gust_started(t, env):
    """Whether the gust is running for a step that starts at time t."""
    return env[E.E_GUST_ON] > 0.0 and t >= env[E.E_GUST_T0]


@njit(cache=True)
def rk4_into(out, work, t, x, act, dt, P, Minv, env, turb):
    """One classical RK4 step of the plant with ``act`` held, into ``out``; renormalises q.

    ``work`` is a (5, 14) scratch array, so that a flight allocates nothing per step.
    """
    g = gust_started(t, env)
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    n = x.shape[0]
    derivatives_into(k1, t, x, act, P, Minv, env, turb, g)
    for i in range(n):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    derivatives_into(k2, t + 0.5 * dt, xs, act, P, Minv, env, turb, g)
    for i in range(n):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    derivatives_into(k3, t + 0.5 * dt, xs, act, P, Minv, env, turb, g)
    for i in range(n):
        xs[i] = x[i] + dt * k3[i]
    derivatives_into(k4, t + dt, xs, act, P, Minv, env, turb, g)
    for i in range(n):
        out[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    nq = math.sqrt(out[3] ** 2 + out[4] ** 2 + out[5] ** 2 + out[6] ** 2)
    for i in range(3, 7):
        out[i] /= nq


@njit(cache=True)
def rk4_step(t, x, act, dt, P, Minv, env, turb):
    """One RK4 step of the plant with ``act`` held (see :func:`rk4_into`); a new state."""
    out = np.empty(S.N_STATE)
    rk4_into(out, np.empty((5, S.N_STATE)), t, x, act, dt, P, Minv, env, turb)
    return out


@njit(cache=True)
def simulate(t0, step0, x0, act0, cmds, dt, P, Minv, env, turb, record_every):
    """Fly ``cmds`` (n, 7), one command per step, inside compiled code.

    Step k starts at t0 + k dt (k from ``step0``), as in :class:`Plant`, so a flight split
    between calls, or flown step by step, is the same to the bit.

    Returns ``(times, states, acts, x, act)``: the record every ``record_every`` steps (the
    initial state first) and the final state and actuator positions.
    """
    n = cmds.shape[0]
    n_rec = n // record_every + 1
    times = np.empty(n_rec)
    states = np.empty((n_rec, S.N_STATE))
    acts = np.empty((n_rec, D.N_ACT))
    x, act = x0.copy(), act0.copy()
    xn, work = np.empty(S.N_STATE), np.empty((5, S.N_STATE))
    times[0], states[0], acts[0] = t0 + step0 * dt, x, act
    k = 1
    for i in range(n):
        t = t0 + (step0 + i) * dt
        act = actuator_step(act, cmds[i], dt, P)
        rk4_into(xn, work, t, x, act, dt, P, Minv, env, turb)
        x, xn = xn, x
        if (i + 1) % record_every == 0:
            times[k] = t0 + (step0 + i + 1) * dt
            states[k] = x
            acts[k] = act
            k += 1
    return times, states, acts, x, act


@njit(cache=True)
def plant_step_into(act_out, x_out, act, x, cmd, t, dt, P, Minv, env, turb):
    """One :meth:`Plant.step` in one compiled call: the actuators and the state after it.

    :func:`actuator_step` then :func:`rk4_step` from ``(act, x)`` at time ``t``, written into
    ``act_out`` (7,) and ``x_out`` (14,): the same arithmetic as calling them in turn.
    """
    a = actuator_step(act, cmd, dt, P)
    for i in range(D.N_ACT):
        act_out[i] = a[i]
    rk4_into(x_out, np.empty((5, S.N_STATE)), t, x, a, dt, P, Minv, env, turb)


@njit(cache=True)
def wind_at(x, t, env, turb):
    """True wind NED (3-tuple, m/s) at state ``x`` and time ``t``, the gust as in
    :func:`gust_started`."""
    vw, _, _ = E.wind(x[S.X_AIR], env, turb, t, gust_started(t, env))
    return vw


@njit(cache=True)
def air_data_at(x, t, P, env, turb):
    """``(airspeed, alpha, beta, v_w)`` of state ``x`` at time ``t`` (see :class:`Plant`).

    ``v_w`` is the true wind, NED, as a 3-tuple; the gust runs as in :func:`gust_started`.
    """
    vw = wind_at(x, t, env, turb)
    vwb = frames.to_body(frames.rotation(x[S.QUAT]), vw)
    v_b = x[S.VB]
    va, _, alpha, beta = D.air_data(v_b[0] - vwb[0], v_b[1] - vwb[1], v_b[2] - vwb[2], P)
    return va, alpha, beta, vw


@njit(cache=True)
def sense_into(out, wind, x, t, P, env, turb):
    """The sensors and the wind in one compiled call; whether the state ``x`` is finite.

    ``out`` (17,) takes the sensor sample at time ``t`` (the layout of
    :mod:`airship.physics.state`: the state's position, attitude and velocities as they are,
    and airspeed, alpha, beta as :meth:`Plant.sensors`), ``wind`` (3,) the true wind NED
    (as :meth:`Plant.wind`).
    """
    out[S.S_T] = t
    out[S.S_PN] = x[S.PN]
    out[S.S_Q] = x[S.QUAT]
    out[S.S_VB] = x[S.VB]
    out[S.S_WB] = x[S.WB]
    va, alpha, beta, vw = air_data_at(x, t, P, env, turb)
    out[S.S_AIRSPEED], out[S.S_ALPHA], out[S.S_BETA] = va, alpha, beta
    wind[0], wind[1], wind[2] = vw[0], vw[1], vw[2]
    finite = True
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            finite = False
    return finite


@njit(cache=True)
def step_sense_into(act_out, x_out, out, wind, act, x, cmd, t, t_next, dt, P, Minv, env, turb):
    """:func:`plant_step_into` from time ``t``, then :func:`sense_into` the new state at
    ``t_next`` (the time after the step as the plant counts it, see :meth:`Plant.step_sense`).
    """
    plant_step_into(act_out, x_out, act, x, cmd, t, dt, P, Minv, env, turb)
    return sense_into(out, wind, x_out, t_next, P, env, turb)


PLANT_DT = 0.01
"""The integration step, s: 100 Hz."""


class Plant:
    """One simulated airship: state, actuators, environment and simulated time.

    Parameters
    ----------
    profile : VehicleProfile
        The vehicle (paper Table 1 and the profiles of docs/spec/vehicle.md).
    env : Environment
        Disturbance, uncertainty and wind.
    x0 : ndarray, shape (14,)
        Initial state (:mod:`airship.physics.state` layout).
    act0 : ndarray, shape (7,), optional
        Initial actuator positions (default: all zero).
    dt : float
        Integration step, s (default 0.01: 100 Hz).
    """

    def __init__(self, profile: VehicleProfile, env: Environment, x0, act0=None,
                 dt: float = PLANT_DT, t0: float = 0.0):
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"integration step must be a positive time, got {dt!r}")
        self.profile = profile
        self.env = env
        self.dt = float(dt)
        self.P = V.pack(profile)
        self.M = D.mass_matrix(profile)
        self.Minv = np.linalg.inv(self.M)
        self.E, self.turb = env.pack()
        self.x = np.array(x0, dtype=np.float64)
        if self.x.shape != (S.N_STATE,):
            raise ValueError(f"initial state must have shape ({S.N_STATE},)")
        self.act = np.zeros(D.N_ACT) if act0 is None else np.array(act0, dtype=np.float64)
        self.t0 = float(t0)
        self.steps = 0

    @property
    def t(self) -> float:
        """Simulated time, s (counted in steps, so it never drifts)."""
        return self.t0 + self.steps * self.dt

    def step(self, cmd) -> np.ndarray:
        """Apply ``cmd`` (7,) through the actuators and advance one step; returns the state."""
        cmd = np.asarray(cmd, dtype=np.float64)
        act, x = np.empty(D.N_ACT), np.empty(S.N_STATE)
        plant_step_into(act, x, self.act, self.x, cmd, self.t0 + self.steps * self.dt, self.dt,
                        self.P, self.Minv, self.E, self.turb)
        self.act, self.x = act, x
        self.steps += 1
        return self.x

    def step_sense(self, cmd, out, wind) -> bool:
        """:meth:`step`, then :meth:`sense` into ``out`` (17,) and ``wind`` (3,), in one
        compiled call."""
        cmd = np.asarray(cmd, dtype=np.float64)
        act, x = np.empty(D.N_ACT), np.empty(S.N_STATE)
        t0, steps, dt = self.t0, self.steps, self.dt
        finite = step_sense_into(act, x, out, wind, self.act, self.x, cmd, t0 + steps * dt,
                                 t0 + (steps + 1) * dt, dt, self.P, self.Minv, self.E,
                                 self.turb)
        self.act, self.x = act, x
        self.steps = steps + 1
        return finite

    def run(self, cmds, record_every: int = 1):
        """Fly ``cmds`` (n, 7), one command per step; returns ``(times, states, acts)``."""
        cmds = np.ascontiguousarray(np.atleast_2d(np.asarray(cmds, dtype=np.float64)))
        if cmds.shape[1] != D.N_ACT:
            raise ValueError(f"commands must have {D.N_ACT} columns, got {cmds.shape[1]}")
        if record_every < 1:
            raise ValueError("record_every must be at least 1")
        times, states, acts, self.x, self.act = simulate(
            self.t0, self.steps, self.x, self.act, cmds, self.dt, self.P, self.Minv, self.E,
            self.turb, int(record_every))
        self.steps += cmds.shape[0]
        return times, states, acts

    def lumped(self, v_w_model) -> np.ndarray:
        """The lumped disturbance now (6,), with the nominal model in the wind ``v_w_model``
        (NED, m/s; see :func:`lumped_disturbance`)."""
        return lumped_disturbance(self.t, self.x, self.act, self.P, self.Minv, self.E,
                                  self.turb, np.asarray(v_w_model, dtype=np.float64))

    def wind(self) -> np.ndarray:
        """True wind at the current time and place, NED (m/s)."""
        return np.array(wind_at(self.x, self.t, self.E, self.turb))

    def air_data(self) -> tuple[float, float, float]:
        """True airspeed (m/s), angle of attack and sideslip (rad)."""
        va, alpha, beta, _ = air_data_at(self.x, self.t, self.P, self.E, self.turb)
        return va, alpha, beta

    def sensors(self) -> tuple:
        """What the vehicle's sensors report now (true values, no noise yet):
        ``(p_n, q, v_b, w_b, airspeed, alpha, beta)`` in m, -, m/s, rad/s, m/s, rad, rad."""
        x = self.x
        va, alpha, beta, _ = air_data_at(x, self.t, self.P, self.E, self.turb)
        return (x[S.PN].copy(), x[S.QUAT].copy(), x[S.VB].copy(), x[S.WB].copy(), va, alpha,
                beta)

    def sense(self, out, wind) -> bool:
        """The sensor sample now into ``out`` (17,) and the true wind into ``wind`` (3,) (see
        :func:`sense_into`); whether the state is finite. The values of :meth:`sensors` and
        :meth:`wind`."""
        return sense_into(out, wind, self.x, self.t, self.P, self.E, self.turb)

    def derivatives(self) -> np.ndarray:
        """x_dot at the current state and actuator positions."""
        return derivatives(self.t, self.x, self.act, self.P, self.Minv, self.E, self.turb,
                           gust_started(self.t, self.E))
