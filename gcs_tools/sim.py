"""In-process harness: the autopilot core flies the plant core, no sockets.

One flight = one scenario, one vehicle profile, one parameter set. The plant steps at its
100 Hz; the autopilot ticks at SCHED_CTRL_HZ with the measurements of that instant and its
command is held between ticks, as in the autopilot process. A
flight that loses control (position error beyond ``LOST_ERROR_M``, pitch beyond 80 deg, or a
non-finite state) stops there and says so; its metrics cover what was flown.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from airship.io import mavlink as mav
from airship.physics import vehicle as V
from autopilot.control.core import AutopilotCore, Measurement
from params import table
from sitl.environment import Environment, Turbulence
from sitl.plant import N_SENSE, Plant
from sitl.scenarios import Scenario, get_scenario

LOST_ERROR_M = 2000.0
LOST_PITCH = 80.0 * math.pi / 180.0
RECORD_EVERY = 10  # ticks: 10 Hz records
_new = object.__new__
_LOST_ERROR_SQ = (LOST_ERROR_M * (1.0 - 1e-9)) ** 2  # below: surely not lost (see fly)


@dataclass
class Flight:
    """Recorded signals of one flight at 10 Hz (SI; angles in rad)."""

    controller: str
    scenario: str
    profile: str
    disturbance_scale: float
    t: list = field(default_factory=list)
    p: list = field(default_factory=list)
    p_r: list = field(default_factory=list)
    eta: list = field(default_factory=list)
    eta_d: list = field(default_factory=list)
    w_b: list = field(default_factory=list)
    v_b: list = field(default_factory=list)
    f_hat: list = field(default_factory=list)
    d_hat: list = field(default_factory=list)
    f_true: list = field(default_factory=list)
    v_w_hat: list = field(default_factory=list)
    v_w: list = field(default_factory=list)
    cmd: list = field(default_factory=list)
    saturated: list = field(default_factory=list)
    lost_control_at: float | None = None
    lost_reason: str = ""
    wall_s: float = 0.0
    final_state: np.ndarray | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in (
            "t", "p", "p_r", "eta", "eta_d", "w_b", "v_b", "f_hat", "d_hat", "f_true",
            "v_w_hat", "v_w", "cmd", "saturated")}


_M_FIELDS = ("t", "p_n", "q", "v_b", "w_b", "airspeed", "alpha", "beta")
# Measurement is a plain frozen dataclass: filling its __dict__ makes the same object as its
# __init__ does (object.__setattr__ per field), in a third of the time.
_M_PLAIN = (tuple(f.name for f in dataclasses.fields(Measurement)) == _M_FIELDS
            and not hasattr(Measurement, "__post_init__")
            and "__slots__" not in vars(Measurement))


def _measurement(plant: Plant, out: np.ndarray, wire: bool) -> Measurement:
    """The Measurement from :meth:`Plant.sense`'s ``out`` (rounded in place with ``wire``)."""
    t = plant.t
    if wire:
        tu = mav.usec(t)
        if tu > mav._UINT64_MAX or not mav.wire_round_sensors(out):
            # The reference path, for its errors (the wire refuses these values).
            return Measurement(**mav.wire_round_trip_measurement(tu, *plant.sensors()).as_dict())
        t = tu / 1e6
    va, alpha, beta = out[13:16].tolist()
    if _M_PLAIN:
        m = _new(Measurement)
        m.__dict__.update(t=t, p_n=out[0:3], q=out[3:7], v_b=out[7:10], w_b=out[10:13],
                          airspeed=va, alpha=alpha, beta=beta)
        return m
    return Measurement(t=t, p_n=out[0:3], q=out[3:7], v_b=out[7:10], w_b=out[10:13],
                       airspeed=va, alpha=alpha, beta=beta)


def measure(plant: Plant, wire: bool = False) -> Measurement:
    """The autopilot's measurements of the plant; with ``wire``, as MAVLink delivers them.

    The values of ``plant.sensors()`` (with ``wire``, of
    :func:`airship.io.mavlink.wire_round_trip_measurement` of them) to the bit, from one compiled
    call (:meth:`Plant.sense`).
    """
    out = np.empty(N_SENSE)
    plant.sense(out)
    return _measurement(plant, out, wire)


def fly(controller: str, scenario: Scenario, profile: V.VehicleProfile,
        duration: float = 600.0, params: dict | None = None, progress=None,
        wire: bool = False) -> Flight:
    """Fly ``scenario`` with the ready parameter set ``controller`` (``params`` overrides).

    With ``wire`` the measurements and commands take the float32 rounding of the MAVLink HIL
    link (``airship.io.mavlink``), so the flight is the one SITL and autopilot fly as separate
    processes in lockstep, to the bit.
    """
    values = table.load_set(controller)
    if params:
        values = table.validated({**values, **params})
    plant = Plant(profile, scenario.env, scenario.x0)
    core = AutopilotCore(profile, values, scenario.reference)
    n = int(round(duration / plant.dt))
    rec = Flight(controller, scenario.name, profile.name, scenario.env.disturbance_scale)
    f_true = scenario.env.scaled_disturbance
    t0 = time.perf_counter()
    period = 1.0 / values["SCHED_CTRL_HZ"]
    next_ctrl = -1.0
    cmd = None
    scales = None
    # The plant's step and the next measurement are one compiled call (Plant.step_sense);
    # out holds the sensors and the true wind of this step (sitl.plant.sense_into).
    out = np.empty(N_SENSE)
    finite = plant.sense(out)
    empty, step_sense, measurement = np.empty, plant.step_sense, _measurement
    for k in range(n + 1):
        m = measurement(plant, out, wire)
        # The control task at SCHED_CTRL_HZ, the command held between ticks: the same
        # schedule as the autopilot process (autopilot.link.hil).
        if m.t >= next_ctrl - 1e-6:
            cmd = core.step(m)
            next_ctrl = m.t + period
            if wire:
                # mav.wire_round_trip_actuators (m.t is a valid wire time), the profile's
                # scales computed once.
                if scales is None:
                    scales = mav.actuator_scales(profile)
                cmd = mav.wire_round_actuators(cmd, scales)
        log = core.last
        if k % RECORD_EVERY == 0:
            rec.t.append(m.t)
            rec.p.append(m.p_n)
            rec.p_r.append(log.p_r)
            rec.eta.append(log.eta)
            rec.eta_d.append(log.eta_d)
            rec.w_b.append(m.w_b)
            rec.v_b.append(m.v_b)
            rec.f_hat.append(log.f_hat)
            rec.d_hat.append(log.d_hat)
            rec.f_true.append(f_true)
            rec.v_w_hat.append(log.v_w_hat)
            rec.v_w.append(out[16:19])
            rec.cmd.append(cmd)
            rec.saturated.append(log.saturated)
            if progress is not None:
                progress(m.t, duration)
        # The position error, first as plain floats: np.linalg.norm only near the limit.
        p0, p1, p2 = m.p_n.tolist()
        r0, r1, r2 = np.asarray(log.p_r).tolist()
        d0, d1, d2 = p0 - r0, p1 - r1, p2 - r2
        far = d0 * d0 + d1 * d1 + d2 * d2 > _LOST_ERROR_SQ
        if not finite or far or abs(log.eta[1]) > LOST_PITCH:
            err = float(np.linalg.norm(m.p_n - log.p_r))
            reason = ""
            if not finite:
                reason = "non-finite state"
            elif err > LOST_ERROR_M:
                reason = f"position error {err:.0f} m"
            elif abs(log.eta[1]) > LOST_PITCH:
                reason = f"pitch {math.degrees(log.eta[1]):.0f} deg"
            if reason:
                rec.lost_control_at, rec.lost_reason = m.t, reason
                break
        if k < n:
            out = empty(N_SENSE)
            finite = step_sense(cmd, out)
    rec.wall_s = time.perf_counter() - t0
    rec.final_state = plant.x.copy()
    return rec


def warm_kernels() -> None:
    """Compile (or load from numba's on-disk cache) the plant's, the wire's and the control
    tick's kernels by flying a few ticks in process. Processes started afterwards load them
    from the cache in milliseconds instead of compiling for 10-20 s each on a fresh checkout,
    which would stall a SITL and autopilot pair that start together."""
    fly("do-bsmc2", get_scenario("I", disturbance_scale=0.0127), V.PAPER_DT, duration=0.05,
        wire=True)


def metrics(f: Flight, after: float = 60.0) -> dict:
    """Tracking and effort figures of a flight (the fields of ``airship compare``)."""
    a = f.arrays()
    t = a["t"]
    err = np.linalg.norm(a["p"] - a["p_r"], axis=1)
    late = t >= after
    att_err = a["eta"] - a["eta_d"]
    att_err[:, 2] = (att_err[:, 2] + math.pi) % (2 * math.pi) - math.pi
    settle = None
    bad = np.where(err > 2.0)[0]
    if len(bad) == 0:
        settle = 0.0
    elif bad[-1] + 1 < len(t):
        settle = float(t[bad[-1] + 1])
    obs_err = a["f_hat"] - a["f_true"]
    thrust = np.abs(a["cmd"][:, :2]).max() if len(t) else 0.0
    duration = float(t[-1]) if len(t) else 0.0
    return {
        "controller": f.controller, "scenario": f.scenario, "profile": f.profile,
        "disturbance_scale": f.disturbance_scale,
        "duration_s": duration,
        "lost_control_at_s": f.lost_control_at, "lost_control_reason": f.lost_reason,
        "rms_error_after_60s_m": float(np.sqrt(np.mean(err[late] ** 2))) if late.any() else None,
        "max_error_after_60s_m": float(err[late].max()) if late.any() else None,
        "final_error_m": float(err[-1]),
        "settling_time_2m_s": settle,
        "rms_attitude_error_deg": [float(v) for v in np.degrees(
            np.sqrt(np.mean(att_err[late] ** 2, axis=0)))] if late.any() else None,
        "observer_rms_error": [float(v) for v in np.sqrt(np.mean(obs_err[late] ** 2, axis=0))]
        if late.any() else None,
        "saturated_fraction": float(np.mean(a["saturated"])),
        "peak_thrust_N": float(thrust),
        "wall_s": f.wall_s,
        "realtime_factor": duration / f.wall_s if f.wall_s > 0 else None,
    }


def scenario_for(name: str, disturbance_scale: float, seed: int | None) -> Scenario:
    """A preset scenario, with seeded turbulence when a seed is given."""
    sc = get_scenario(name, disturbance_scale=disturbance_scale)
    if seed is None:
        return sc
    env = Environment(**{**sc.env.__dict__, "turbulence": Turbulence(seed=seed, sigma=0.3)})
    return Scenario(sc.name, env, sc.initial, sc.reference)


