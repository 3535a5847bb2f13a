"""The autopilot's Zenoh telemetry: the signals of every control tick, decimated.

:class:`Telemetry` is called on every control tick (100 Hz) with the tick's
:class:`~autopilot.control.core.Measurement` and :class:`~autopilot.control.core.TickLog`, the scheduler's
timing dict and the vehicle's status dict; it publishes each topic of :attr:`Telemetry.TOPICS`
at its rate in **simulated** time (``t``), and ``status`` also at once when it changes. A tick
with nothing due costs two comparisons and a dict comparison; a due tick builds the payloads,
encodes them (:func:`airship.io.zenoh_link.encode`) and hands them to zenoh with congestion
control DROP, so that no subscriber, slow or absent, ever holds the control loop.

``Telemetry.TOPICS`` is the single declaration the topic documentation (docs/telemetry.md,
``gcs_tools.ground.telemetry.telemetry_md``) is generated from.
"""

from __future__ import annotations

import math
import time

from airship.physics import dynamics as D
from airship.physics import frames
from airship.io import zenoh_link as Z
from airship.io.zenoh_link import Field, TopicSpec

F = Field
_STATE = (
    F("p_n", "m", "NED", 3, "position of the centre of volume"),
    F("v_n", "m/s", "NED", 3, "inertial velocity"),
    F("v_b", "m/s", "body", 3, "inertial velocity in body axes (u, v, w)"),
    F("euler", "rad", "body to NED", 3, "ZYX Euler angles (roll, pitch, yaw)"),
    F("q", "", "body to NED", 4, "attitude quaternion, scalar first"),
    F("w_b", "rad/s", "body", 3, "body rates (p, q, r)"),
    F("airspeed", "m/s", "", 1, "true airspeed"),
    F("alpha", "rad", "body", 1, "angle of attack"),
    F("beta", "rad", "body", 1, "sideslip angle"),
)
_ACT = tuple(F(n, n.rsplit("_", 1)[1], "actuator", 1, text)
             for n, text in zip(D.ACT_NAMES, (
                 "port propeller thrust command", "starboard propeller thrust command",
                 "propeller tilt command", "left elevator command", "right elevator command",
                 "upper rudder command", "lower rudder command"), strict=True))

TOPICS: dict[str, TopicSpec] = {s.name: s for s in (
    TopicSpec("state", 10.0, _STATE, "the measurements the tick ran on"),
    TopicSpec("reference", 10.0, (
        F("p_r", "m", "NED", 3, "reference position xi_r(t)"),
        F("eta_d", "rad", "body to NED", 3, "desired ZYX attitude from the guidance"),
    ), "what the vehicle is asked to follow"),
    TopicSpec("tracking_error", 10.0, (
        F("e_p", "m", "NED", 3, "position error p_n - p_r"),
        F("e_p_norm", "m", "", 1, "norm of p_n - p_r"),
        F("e_eta", "rad", "body to NED", 3, "attitude error eta - eta_d, wrapped to [-pi, pi)"),
    ), "tracking errors of the tick"),
    TopicSpec("observer", 10.0, (
        F("f_hat", "m/s^2, rad/s^2", "body", 6,
          "disturbance observer estimate (u, v, w, p, q, r), eq. (13)"),
        F("d_hat", "rad/s^2", "body", 3,
          "adaptive estimate of the attitude law, eq. (51) (zero for laws without one)"),
    ), "disturbance estimates"),
    TopicSpec("wind_estimate", 10.0, (
        F("v_w_hat", "m/s", "NED", 3, "wind observer estimate, eqs. (70)-(71)"),
    ), "wind observer"),
    TopicSpec("actuators", 10.0, _ACT + (
        F("demand", "N, N m", "body", 6, "force and moment demand U (X, Y, Z, L, M, N), eq. (56)"),
        F("achieved", "N, N m", "body", 6, "force and moment the commands produce"),
        F("saturated", "", "", 1, "true when an actuator is at a position limit"),
    ), "allocated commands (order of airship.physics.dynamics.ACT_NAMES)"),
    TopicSpec("timing", 1.0, (
        F("...", "", "", 1, "every key of the scheduler's timing dict, as given (e.g. ticks, "
                            "overruns, jitter statistics)"),
        F("telemetry_cost_us_mean", "us", "", 1, "mean cost of a due publish call"),
        F("telemetry_cost_us_max", "us", "", 1, "largest cost of a due publish call"),
        F("telemetry_errors", "", "", 1, "puts that failed (counted, never raised)"),
    ), "control loop timing", priority="data_low", passthrough=True),
    TopicSpec("status", 1.0, (
        F("...", "", "", 1, "every key of the status dict, as given (e.g. mode, armed, "
                            "failsafe, mission_current, mission_count)"),
    ), "vehicle status; also published on the tick it changes", priority="interactive_high",
        express=True, on_change=True, passthrough=True),
)}
del F


class Telemetry(Z.RatePublisher):
    """The autopilot's telemetry publisher (see the module doc and docs/telemetry.md).

    Parameters
    ----------
    sysid : int
        MAVLink system id, 1..255: keys are ``airship/<sysid>/v1/<topic>``.
    session : zenoh.Session, optional
        An open session (:func:`airship.io.zenoh_link.open_session`); without one, a peer session
        listening on ``endpoints(instance)["autopilot"]`` is opened and closed by :meth:`close`.
    rates : dict, optional
        Rates in Hz of simulated time, by topic, replacing the defaults; 0 turns a topic off.
    instance : int
        Only used to open a session.

    ``stats``: ``published`` (count per topic), ``due_calls``, ``cost_us_last``,
    ``cost_us_mean``, ``cost_us_max`` (wall cost of the calls that published, us), ``errors``
    and ``last_error``.
    """

    TOPICS = TOPICS
    KEY = Z.AUTOPILOT_KEY
    ENDPOINT = "autopilot"

    def __init__(self, sysid: int = 1, session=None, rates: dict | None = None, *,
                 instance: int = 0):
        super().__init__(sysid, session, rates, instance=instance)
        self._status_prev = None
        self._status_on = self.rates["status"] > 0.0
        self._build = {"state": self._state, "reference": self._reference,
                       "tracking_error": self._tracking_error, "observer": self._observer,
                       "wind_estimate": self._wind, "actuators": self._actuators}

    def publish(self, t: float, m, log, status: dict | None, timing: dict | None) -> None:
        """Publish what is due at simulated time ``t`` (call on every control tick).

        ``m`` (Measurement) and ``log`` (TickLog) may be None before the first tick: the
        topics that need them wait. ``status`` holds plain values (str, int, float, bool); a
        change publishes ``status`` on this tick. ``timing`` is published as given, at 1 Hz.
        Never raises: a failure (a bad input, a closed session) is counted in ``stats``.
        """
        try:
            if self._t_last <= t < self._next_any and status == self._status_prev:
                return
            if not self.closed:
                self._publish_due(t, m, log, status, timing)
        except Exception as exc:  # noqa: BLE001 - telemetry must never stop the control loop
            self._error("publish", exc)

    def _publish_due(self, t, m, log, status, timing) -> None:
        t0 = time.perf_counter()
        t = float(t)
        due = self._due(t) if math.isfinite(t) else []
        if status != self._status_prev:
            status = {} if status is None else dict(status)
            if self._status_on and "status" not in due:
                due.append("status")
            self._status_prev = status
        for name in due:
            try:
                if name == "status":
                    fields = status or {}
                elif name == "timing":
                    fields = dict(timing) if timing else {}
                    s = self.stats
                    fields.update(telemetry_cost_us_mean=s["cost_us_mean"],
                                  telemetry_cost_us_max=s["cost_us_max"],
                                  telemetry_errors=s["errors"])
                else:
                    fields = self._build[name](m, log)
            except Exception as exc:  # noqa: BLE001 - one bad topic does not stop the others
                self._error(name, exc)
                continue
            if fields is not None:
                self._send(name, t, fields)
        self._account(t0)

    # -- payload builders (None: inputs not there yet) -----------------------------------------
    @staticmethod
    def _state(m, log):
        if m is None:
            return None
        q = Z.vec(m.q)
        v_b = Z.vec(m.v_b)
        eta = Z.vec(log.eta) if log is not None else list(frames.euler_from_quat(m.q))
        return {"p_n": Z.vec(m.p_n), "v_n": frames.ned_from_body(m.q, v_b), "v_b": v_b, "euler": eta, "q": q,
                "w_b": Z.vec(m.w_b), "airspeed": float(m.airspeed), "alpha": float(m.alpha),
                "beta": float(m.beta)}

    @staticmethod
    def _reference(m, log):
        if log is None:
            return None
        return {"p_r": Z.vec(log.p_r), "eta_d": Z.vec(log.eta_d)}

    @staticmethod
    def _tracking_error(m, log):
        if log is None or m is None:
            return None
        e = [a - b for a, b in zip(Z.vec(m.p_n), Z.vec(log.p_r), strict=True)]
        de = Z.vec(frames.wrap(log.eta - log.eta_d))
        return {"e_p": e, "e_p_norm": math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]),
                "e_eta": de}

    @staticmethod
    def _observer(m, log):
        if log is None:
            return None
        return {"f_hat": Z.vec(log.f_hat), "d_hat": Z.vec(log.d_hat)}

    @staticmethod
    def _wind(m, log):
        if log is None:
            return None
        return {"v_w_hat": Z.vec(log.v_w_hat)}

    @staticmethod
    def _actuators(m, log):
        if log is None:
            return None
        out = dict(zip(D.ACT_NAMES, Z.vec(log.cmd), strict=True))
        out.update(demand=Z.vec(log.demand), achieved=Z.vec(log.achieved),
                   saturated=bool(log.saturated))
        return out

