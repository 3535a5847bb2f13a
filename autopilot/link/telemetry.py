"""The autopilot's Zenoh telemetry: the signals of every control tick, decimated.

:class:`Telemetry` is called on every control tick (100 Hz) with the tick's
:class:`~autopilot.control.core.Measurement` and :class:`~autopilot.control.core.TickLog`,
the scheduler's timing dict and the vehicle's status dict; it publishes each topic of
:data:`airship.topics.AUTOPILOT`
at its rate in **simulated** time (``t``), and ``status`` also at once when it changes. A tick
with nothing due costs two comparisons and a dict comparison; a due tick builds the payloads,
encodes them (:func:`airship.io.zenoh_link.encode`) and hands them to zenoh with congestion
control DROP, so that no subscriber, slow or absent, ever holds the control loop.

The topics are declared once, in :mod:`airship.topics` (docs/telemetry.md is generated from
them).
"""

from __future__ import annotations

import functools
import math
import time

from airship.physics import dynamics as D
from airship.physics import frames
from airship.io import zenoh_link as Z
from airship import topics

LOG_TOPICS = ("reference", "observer", "wind_estimate")
"""Topics whose every field is the tick log's signal of that name."""


def _log_fields(names, m, log):
    """The signals ``names`` of the tick ``log`` by name (None before the first tick)."""
    if log is None:
        return None
    return {name: Z.vec(getattr(log, name)) for name in names}


class Telemetry(Z.RatePublisher):
    """The autopilot's telemetry publisher (see the module doc and docs/telemetry.md).

    Parameters
    ----------
    sysid : int
        MAVLink system id, 1..255 (the autopilot's SYSID_THISMAV): keys are
        ``airship/<sysid>/v1/<topic>``, so vehicles side by side never share a key.
    session : zenoh.Session, optional
        An open session (:func:`airship.io.zenoh_link.open_session`); without one, a peer session
        listening on ``endpoints(instance)["autopilot"]`` is opened and closed by :meth:`close`.
    rates : dict, optional
        Rates in Hz of simulated time, by topic, replacing the defaults; 0 turns a topic off.
    instance : int
        Only used to open a session.
    log : airship.io.samplelog.SampleLog, optional
        The onboard log, which gets every sample as it is put.

    ``stats``: ``published`` (count per topic), ``due_calls``, ``cost_us_last``,
    ``cost_us_mean``, ``cost_us_max`` (wall cost of the calls that published, us), ``errors``
    and ``last_error``.
    """

    TOPICS = topics.AUTOPILOT
    KEY = Z.AUTOPILOT_KEY
    ENDPOINT = "autopilot"

    def __init__(self, sysid: int = 1, session=None, rates: dict | None = None, *,
                 instance: int = 0, log=None):
        super().__init__(sysid, session, rates, instance=instance, log=log)
        self._status_prev = None
        self._status_on = self.rates["status"] > 0.0
        self._build = {"state": self._state, "tracking_error": self._tracking_error,
                       "actuators": self._actuators}
        for name in LOG_TOPICS:
            fields = tuple(f.name for f in self.TOPICS[name].fields)
            self._build[name] = functools.partial(_log_fields, fields)

    def publish(self, t: float, m, log, status: dict | None, timing: dict | None) -> None:
        """Publish what is due at simulated time ``t`` (call on every control tick).

        ``m`` (Measurement) and ``log`` (TickLog) may be None before the first tick: the
        topics that need them wait. ``status`` holds plain values (str, int, float, bool); a
        change publishes ``status`` on this tick. ``timing`` is published as given, at 1 Hz.
        Never raises: a failure (a bad input, a closed session) is counted in ``stats``.
        """
        try:
            if self._t_last <= t < self._next_any and status == self._status_prev:
                if self._pending:
                    self.flush_due()
                return
            if not self.closed:
                self._publish_due(t, m, log, status, timing)
        except Exception as exc:  # noqa: BLE001 - telemetry must never stop the control loop
            self._error("publish", exc)

    def publish_status(self, t: float, status: dict) -> None:
        """The status topic now, changed or not (for a subscriber that joined since). Never
        raises, as :meth:`publish`."""
        try:
            if not self.closed and self._status_on:
                self._status_prev = dict(status)
                self._send("status", float(t), dict(status))
        except Exception as exc:  # noqa: BLE001 - telemetry must never stop the control loop
            self._error("status", exc)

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
        self.flush_due()
        self._account(t0)

    # -- payload builders (None: inputs not there yet) -----------------------------------------
    @staticmethod
    def _state(m, log):
        if m is None:
            return None
        q = Z.vec(m.q)
        v_b = Z.vec(m.v_b)
        eta = Z.vec(log.eta) if log is not None else list(frames.euler_from_quat(m.q))
        return {"p_n": Z.vec(m.p_n), "v_n": frames.ned_from_body(m.q, v_b), "v_b": v_b,
                "euler": eta, "q": q,
                "w_b": Z.vec(m.w_b), "airspeed": float(m.airspeed), "alpha": float(m.alpha),
                "beta": float(m.beta)}

    @staticmethod
    def _tracking_error(m, log):
        if log is None or m is None:
            return None
        e = [a - b for a, b in zip(Z.vec(m.p_n), Z.vec(log.p_r), strict=True)]
        de = Z.vec(frames.wrap_angles(log.eta - log.eta_d))
        return {"e_p": e, "e_p_norm": math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]),
                "e_eta": de}

    @staticmethod
    def _actuators(m, log):
        if log is None:
            return None
        out = dict(zip(D.ACT_NAMES, Z.vec(log.cmd), strict=True))
        out.update(demand=Z.vec(log.demand), achieved=Z.vec(log.achieved),
                   saturated=bool(log.saturated), short=Z.vec(log.short),
                   clipped=Z.vec(log.clipped))
        return out

