"""The autopilot's main loop: the HIL link to the SITL, a fixed-rate scheduler, the GCS link.

Tasks and their rates (parameters, Hz of simulated time):

- **control** (SCHED_CTRL_HZ): guidance, observers, attitude and velocity laws and allocation,
  one :meth:`Vehicle.step`; between ticks the last command is held (zero-order hold);
- **telemetry** (SCHED_TELEM_HZ): Zenoh topics, decimated by the publisher;
- **ground station** (``autopilot.link.gcs``): polled after every step and whenever the loop
  waits, each poll's work bounded (datagrams read and sent); its streams follow simulated
  time in lockstep (the step's time is given to the poll) and the wall clock in real time.

Two clocks:

- **lockstep** (default): each sensor datagram from the SITL is one scheduler step at the
  packet's time; the answer is HIL_ACTUATOR_CONTROLS echoing that time, with the control
  period in channel 15 so that the SITL comes back when the next tick is due. A repeated datagram
  (the SITL resends when an answer is lost, and while it holds the initial state until the
  vehicle arms) gets the same answer without ticking twice, unless the vehicle armed since.
- **real time** (``realtime=True``): the control task runs on the monotonic clock at
  SCHED_CTRL_HZ times ``speedup`` with the latest measurement (a tick without a new
  measurement holds the command); the scheduler keeps jitter (start against schedule) and
  overrun statistics.

The SITL link is watched on the wall clock: quiet for FS_TIMEOUT s, the vehicle enters its
failsafe (STATUSTEXT, HEARTBEAT state CRITICAL); the next sensor packet ends it. The HIL socket
is connected to the SITL's port (:class:`airship.io.udp.PeerSocket`): no one else's datagram
reaches the loop; strangers' datagrams are counted (``hil_strangers`` in the timing topic and
the loop's summary) and reported by STATUSTEXT at most every STRANGERS_SAY_S s. Sensor
datagrams with values no airship has or a leap in time are refused, counted by reason
(``refused``, ``hil_refused``), reported the same way and not answered
(:mod:`autopilot.link.sanity`).

Sessions: every datagram of the SITL names its session; the loop takes the first one it hears
(its start, or a restart in flight, which so joins the SITL's flight) and from then on only
that one, echoed in each answer. A datagram of another session is counted (``other_session``,
``hil_other_session``), reported by STATUSTEXT at most every STRANGERS_SAY_S s and dropped;
only the SITL's explicit reset (a new session announced as such) is a new simulation, and for
a peer that sends no session, as before, time going back to the start. With ``hil_key`` every
frame is signed and only frames signed with it, not replayed, are taken: the refused are
counted by reason (the codec's ``unsigned``, ``bad_signature``, ``replayed``, ``stale``;
``hil_signing_refused``) and reported the same way (docs/sitl-interface.md).
"""

from __future__ import annotations

import os
import select
import sys
import time
from collections import deque

import numpy as np

from airship.io import hil_wire, udp
from airship.io import mavlink as mav
from autopilot.control.core import Measurement
from autopilot.flight.scheduler import ControlSchedule
from autopilot.link import sanity, store
from autopilot.flight.vehicle import MODES, Say, Severity, Vehicle


SPIN_S = float(os.environ.get("AIRSHIP_SPIN_S", "0.002"))  # s polled before sleeping
STATUS_REPEAT_S = 1.0  # s of wall time between repeats of an unchanged status topic
STRANGERS_SAY_S = 10.0  # s of wall time between reports of strangers' datagrams
WATCH_S = 0.2  # s of wall time between counts of strangers' datagrams
GCS_CHECK_S = 0.005  # s of wall time between checks of the ground-station-loss failsafe


def _spin_ready(sock, seconds: float) -> bool:
    """True as soon as ``sock`` is readable, polling for at most ``seconds`` without sleep."""
    end = time.perf_counter() + seconds
    while True:
        if select.select([sock], [], [], 0)[0]:
            return True
        if time.perf_counter() > end:
            return False


class LoopStats:
    """Cycle time of the control task and, in real time, the start jitter, in microseconds,
    since the vehicle last armed (the counters of ticks, holds and repeats since the start)."""

    def __init__(self, keep: int = 20000):
        self.cycle_us: deque = deque(maxlen=keep)
        self.jitter_us: deque = deque(maxlen=keep)
        self.ticks = 0
        self.holds = 0
        self.repeats = 0
        self.overruns = 0
        self.refused: dict[str, int] = {}  # sensor datagrams refused, by reason

    @staticmethod
    def _pct(values, q) -> float:
        return float(np.percentile(np.fromiter(values, float), q)) if values else 0.0

    def summary(self) -> dict:
        out = {"ticks": self.ticks, "holds": self.holds, "repeats": self.repeats,
               "overruns": self.overruns, "refused": dict(self.refused),
               "cycle_us_p50": self._pct(self.cycle_us, 50),
               "cycle_us_p99": self._pct(self.cycle_us, 99),
               "cycle_us_max": max(self.cycle_us, default=0.0)}
        if self.jitter_us:
            out.update(jitter_us_p50=self._pct(self.jitter_us, 50),
                       jitter_us_p99=self._pct(self.jitter_us, 99),
                       jitter_us_max=max(self.jitter_us))
        return out


class Autopilot:
    """The loop's state: vehicle, links, scheduler. :meth:`run` until the SITL stays away."""

    def __init__(self, vehicle: Vehicle, gcs, hil_port: int, sitl_port: int,
                 telemetry=None, realtime: bool = False, speedup: float = 1.0,
                 flight_store=None, resume: dict | None = None, hil_key: bytes | None = None,
                 writer: store.Writer | None = None):
        self.vehicle = vehicle
        self.gcs = gcs
        if gcs is not None:
            gcs.sim_clock = not realtime  # lockstep: streams by the SITL's time too
        self.telemetry = telemetry
        self.realtime = realtime
        self.speedup = speedup
        self.codec = mav.Codec(src_system=1, src_component=1, key=hil_key)
        self.wire = hil_wire.ActuatorLink(self.codec, vehicle.profile)
        self.gate = sanity.SessionGate()
        self._other_said, self._other_wall = 0, -float("inf")
        self._signing_refused, self._signing_said, self._signing_wall = 0, 0, -float("inf")
        # Connected to the SITL's port: no one else's datagram reaches the exchange.
        self.link_socket = udp.PeerSocket(hil_port, sitl_port)
        self.sock = self.link_socket.sock
        self.sock.setblocking(False)
        self._strangers_watched = 0.0
        self._last_t = -1.0  # s, the last sensor datagram taken (-1: none yet)
        self._gcs_last: float | None = None  # wall clock: the last word from any station
        # The flight state a restart resumes from, written off the control task on change by
        # the process's store writer (``writer``; else one of the loop's own). The loop says
        # what any store of that writer failed to write.
        self.flight_store = flight_store
        self._own_writer = writer is None and flight_store is not None
        self.writer = store.Writer() if self._own_writer else writer
        self._flight_saved = vehicle.flight_state() if resume is None else None
        self._resume = resume
        self._gcs_check = 0.0
        self._time_run = sanity.TimeRun()
        self._refused_said = 0
        self._refused_wall = 0.0
        self.stats = LoopStats()
        self.last_tu: int | None = None
        self.last_armed = False
        self.last_reply = b""
        self.schedule = ControlSchedule(vehicle.params["SCHED_CTRL_HZ"])
        self.last_packet_wall: float | None = None
        self.latest: Measurement | None = None
        self.fresh = False
        self.stop = False
        self._status_sent = None
        self._status_wall = 0.0

    def close(self) -> None:
        self.link_socket.close()
        if self._own_writer:
            self.writer.close()

    def _persist(self, t: float) -> None:
        """Queue the flight state for the store when it changed (armed, mode, item)."""
        state = self.vehicle.flight_state()
        if state != self._flight_saved and self.flight_store is not None:
            self._flight_saved = state
            armed, mode, current = state
            self.writer.save(self.flight_store, store.FLIGHT_FORMAT,
                             {"armed": armed, "mode": mode, "mission_current": current,
                              "t": float(t)})

    def _try_resume(self, m: Measurement) -> None:
        """At the first sensor datagram: resume the stored flight if the SITL is flying it (its
        time past the start and not before the state was stored)."""
        r, self._resume = self._resume, None
        if r.get("armed") and m.t > sanity.RESET_T_S and m.t >= r["t"]:
            said = self.vehicle.resume(r, m)
            self._say(said)
            for s in said:
                print(f"autopilot: {s.text}", file=sys.stderr, flush=True)

    def _watch_gcs(self, now_wall: float) -> None:
        """The ground-station-loss failsafe: how long since any station was heard (wall
        clock, as the stations' heartbeats go), checked every GCS_CHECK_S."""
        self._gcs_check = now_wall + GCS_CHECK_S
        if self.gcs.heard:
            self._gcs_last = max(self.gcs.heard.values())
        if self._gcs_last is not None:
            self._say(self.vehicle.gcs_quiet(now_wall - self._gcs_last))

    def _refused(self, fault: int, m: Measurement, now_wall: float) -> bool:
        """Count a sensor datagram refused for ``fault`` and say so (at most every
        STRANGERS_SAY_S s); True when it is taken after all: a run of them refused for their
        time alone means the SITL's clock has moved for good (autopilot.link.sanity)."""
        reason = sanity.REASONS[fault]
        if fault in (sanity.LEAP, sanity.BACK) and self._time_run.take(m.t):
            self._say((Say(Severity.WARNING,
                           f"HIL: SITL time moved from {self._last_t:.2f} to {m.t:.2f} s "
                           f"for {sanity.RUN_ACCEPT} datagrams: taken"),))
            return True
        self.stats.refused[reason] = self.stats.refused.get(reason, 0) + 1
        n = sum(self.stats.refused.values())
        if n > self._refused_said and now_wall - self._refused_wall >= STRANGERS_SAY_S:
            self._say((Say(Severity.WARNING,
                           f"HIL: {n - self._refused_said} sensor datagrams refused "
                           f"(last: {reason} at t = {m.t:.6g} s)"),))
            self._refused_said, self._refused_wall = n, now_wall
        return False

    def _watch_strangers(self, now_wall: float) -> None:
        """Count the datagrams strangers sent to the HIL port; say so (STATUSTEXT to every
        station) at most every STRANGERS_SAY_S s of wall time."""
        news = self.link_socket.news(now_wall, STRANGERS_SAY_S)
        if news is not None:
            self._say((Say(Severity.WARNING, f"HIL: {news}"),))
        g = self.gate
        if g.other > self._other_said and now_wall - self._other_wall >= STRANGERS_SAY_S:
            self._say((Say(Severity.WARNING,
                           f"HIL: {g.other - self._other_said} datagrams of another session "
                           f"dropped (last {hil_wire.session_name(g.last_other)}, ours "
                           f"{hil_wire.session_name(g.session)}), {g.other} in all"),))
            self._other_said, self._other_wall = g.other, now_wall
        refused = self.wire.refused()
        self._signing_refused = n = sum(refused.values())
        if n > self._signing_said and now_wall - self._signing_wall >= STRANGERS_SAY_S:
            self._say((Say(Severity.WARNING,
                           f"HIL: {n - self._signing_said} frames refused by signing "
                           f"({hil_wire.refusals_text(refused)} in all)"),))
            self._signing_said, self._signing_wall = n, now_wall

    # -- one scheduler step ------------------------------------------------------------------
    def _control(self, m: Measurement) -> np.ndarray:
        """The control task at measurement ``m``: tick when due, else hold."""
        v = self.vehicle
        rate = v.params["SCHED_CTRL_HZ"]
        if self.realtime or self.schedule.due(m.t) or v.armed != self.last_armed:
            c0 = time.perf_counter()
            tick = v.step(m)
            cmd = tick.cmd
            if self.gcs is not None:
                self.gcs.say(tick.said)
                self.gcs.items_reached(tick.reached)
            if v.armed and not self.last_armed:
                # Timing statistics describe the flight: afresh at arming.
                self.stats.cycle_us.clear()
                self.stats.jitter_us.clear()
                self.stats.overruns = 0
            self.stats.cycle_us.append((time.perf_counter() - c0) * 1e6)
            self.stats.ticks += 1
            self.schedule.ran(m.t, rate)
            if self.gcs is not None:
                self.gcs.load = self.stats.cycle_us[-1] * 1e-6 * rate * (
                    self.speedup if self.realtime else 1.0)
        else:
            v.observe(m)
            cmd = v.cmd
            self.stats.holds += 1
        return cmd

    def _publish(self, m: Measurement) -> None:
        """Telemetry of the step at ``m``, after its answer has gone out (the SITL integrates
        meanwhile, on the other core)."""
        if self.telemetry is not None:  # topics without a controller tick (disarmed) wait
            self.telemetry.publish(m.t, m, self.vehicle.log, self.status(),
                                   self.stats_for_telemetry())

    def status(self) -> dict:
        v = self.vehicle
        return {"mode": MODES[v.mode], "armed": v.armed, "failsafe": v.failsafe,
                "gcs_failsafe": v.gcs_lost, "mission_current": v.mission_current,
                "mission_count": len(v.mission)}

    def stats_for_telemetry(self) -> dict:
        s = self.stats
        last = s.cycle_us[-1] if s.cycle_us else 0.0
        return {"ticks": s.ticks, "holds": s.holds, "overruns": s.overruns, "cycle_us": last,
                "jitter_us": s.jitter_us[-1] if s.jitter_us else 0.0,
                "hil_strangers": self.link_socket.strangers,
                "hil_refused": sum(s.refused.values()),
                "hil_other_session": self.gate.other,
                "hil_signing_refused": self._signing_refused}

    def _reply(self, tu: int, cmd) -> None:
        period_us = int(round(1e6 / self.vehicle.params["SCHED_CTRL_HZ"]))
        self.last_reply = self.wire.answer(tu, cmd, not self.realtime, self.vehicle.armed,
                                           period_us, self.gate.session or 0)
        self.last_tu, self.last_armed = tu, self.vehicle.armed
        self.link_socket.send(self.last_reply)

    def _receive(self, now_wall: float) -> None:
        """Every sensor datagram waiting; in lockstep each new one is a scheduler step."""
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            w = self.wire
            m = w.measurement(data)
            if m is None:
                continue
            verdict = sanity.IN_SESSION if w.session == self.gate.session else \
                self.gate.check(w.session, w.reset)
            if verdict == sanity.OTHER_SESSION:
                continue  # counted by the gate, said by _watch_strangers
            last_t = self._last_t if verdict == sanity.IN_SESSION else -1.0
            fault = sanity.sensor_fault(m.values, last_t)
            if fault == sanity.OK and m.t < last_t and self.gate.session:
                fault = sanity.BACK  # in a session only the SITL's reset starts again
            if fault != sanity.OK and not self._refused(fault, m, now_wall):
                continue
            if verdict == sanity.NEW_SESSION:
                self._join(w.session, m)
            self._time_run.clear()
            self._last_t = m.t
            if self._resume is not None:
                self._try_resume(m)
            self._link_alive(now_wall)
            tu = mav.usec(m.t)
            if self.realtime:
                self.latest, self.fresh = m, True
                continue
            if tu == self.last_tu and self.vehicle.armed == self.last_armed:
                self.stats.repeats += 1
                self.link_socket.send(self.wire.fresh(self.last_reply))
                continue
            if self.last_tu is not None and tu < self.last_tu:
                self._time_went_back(m)
            self._reply(tu, self._control(m))
            self._persist(m.t)
            self._publish(m)
            if self.gcs is not None:
                self.gcs.poll(m.t)
                if now_wall >= self._gcs_check:
                    self._watch_gcs(now_wall)
            if now_wall - self._strangers_watched >= WATCH_S:  # also while the flight runs
                self._strangers_watched = now_wall
                self._watch_strangers(now_wall)

    def _publish_status(self) -> None:
        """Telemetry's status topic when the status changed outside a control tick, and again
        every STATUS_REPEAT_S of wall time: before arming, simulated time stands still at the
        scenario's start, and a subscriber that joins then still learns the vehicle's state."""
        v = self.vehicle
        if self.telemetry is None:
            return
        status = self.status()
        now = time.monotonic()
        t = v.measurement.t if v.measurement is not None else 0.0
        if status != self._status_sent:
            self._status_sent, self._status_wall = status, now
            self.telemetry.publish(t, None, None, status, self.stats_for_telemetry())
        elif now - self._status_wall >= STATUS_REPEAT_S:
            self._status_wall = now
            self.telemetry.publish_status(t, status)

    def _join(self, session: int, m: Measurement) -> None:
        """Fly in the SITL's ``session`` from now on: the first one heard, or a new one it
        announced (an explicit reset), which is a new simulation."""
        if self.gate.join(session):
            self._say((Say(Severity.NOTICE,
                           f"HIL: the SITL started session {hil_wire.session_name(session)}"),))
            self._time_went_back(m)

    def _time_went_back(self, m: Measurement) -> None:
        """A new simulation (a restarted SITL): a new flight, which starts disarmed."""
        self.schedule.reset()
        self.last_tu = None
        self._say(self.vehicle.new_simulation(m.t))

    def _link_alive(self, now_wall: float) -> None:
        v = self.vehicle
        if v.failsafe and self.last_packet_wall is not None:
            self._say(v.set_failsafe(False, f"SITL link back after "
                                            f"{now_wall - self.last_packet_wall:.1f} s: "
                                            "failsafe cleared"))
        self.last_packet_wall = now_wall

    def _watch_link(self, now_wall: float) -> None:
        v = self.vehicle
        if self.last_packet_wall is None or v.failsafe:
            return
        quiet = now_wall - self.last_packet_wall
        if quiet > v.params["FS_TIMEOUT"]:
            self._say(v.set_failsafe(True, f"Failsafe: no data from the SITL for {quiet:.1f} s"))
            self._publish_status()

    def _say(self, said) -> None:
        if self.gcs is not None:
            self.gcs.say(said)

    def _store_failures(self) -> None:
        """Say the writer's failed writes (parameters, mission, flight state, signing
        timestamp: which store, its file and why) to every station and on stderr."""
        for text in self.writer.take_texts():
            self._say((Say(Severity.ERROR, text),))
            print(f"autopilot: {text}", file=sys.stderr, flush=True)

    # -- the loop ----------------------------------------------------------------------------
    def run(self, idle_timeout: float | None = None, max_ticks: int | None = None) -> dict:
        """Serve until the SITL has been quiet ``idle_timeout`` s (None: until :attr:`stop`)."""
        start = time.monotonic()
        period = None
        next_tick = None
        waits = [self.sock] + ([self.gcs] if self.gcs is not None else [])
        while not self.stop and (max_ticks is None or self.stats.ticks < max_ticks):
            now = time.monotonic()
            if self.realtime:
                period = 1.0 / (self.vehicle.params["SCHED_CTRL_HZ"] * self.speedup)
                if next_tick is None:
                    next_tick = now + period
                timeout = max(0.0, min(0.02, next_tick - now))
            else:
                timeout = 0.02
                if self.last_tu is not None and _spin_ready(self.sock, SPIN_S):
                    # The next sensor datagram usually follows within the SITL's step: poll
                    # for it rather than sleep (waking from sleep costs more than the step).
                    self._receive(time.monotonic())  # the ground link is polled there too
                    continue
            try:
                ready, _, _ = select.select(waits, [], [], timeout)
            except InterruptedError:
                continue
            now = time.monotonic()
            if self.sock in ready:
                self._receive(now)
            if self.realtime and now >= next_tick:
                self._realtime_tick(now, next_tick, period)
                next_tick += period
                late = time.monotonic() - next_tick
                if late > 0.0:  # the tick ran into the next one's slot: an overrun
                    self.stats.overruns += 1
                    if late > period:  # more than a whole period behind: skip ahead
                        next_tick = time.monotonic() + period
            if self.gcs is not None:
                self.gcs.poll()
                self._publish_status()  # a mode or arming change from the ground, at once
            if self.telemetry is not None:
                self.telemetry.flush_due()  # samples waiting for their burst while idle
            self._watch_link(now)
            if self.gcs is not None and now >= self._gcs_check:
                self._watch_gcs(now)
            if now - self._strangers_watched >= WATCH_S:
                self._strangers_watched = now
                self._watch_strangers(now)
                if self.writer is not None:
                    self._store_failures()
            quiet_since = self.last_packet_wall if self.last_packet_wall is not None else start
            if idle_timeout is not None and now - quiet_since > idle_timeout:
                break
        self.link_socket.drain()
        v = self.vehicle
        err = (float(np.linalg.norm(v.measurement.p_n - v.log.p_r))
               if v.measurement is not None and v.log is not None else None)
        return {**self.stats.summary(), **self.codec.stats(),
                "strangers": self.link_socket.strangers,
                "session": hil_wire.session_name(self.gate.session),
                "sessions": self.gate.joined, "other_session": self.gate.other,
                "hil_signed": self.codec.key is not None, "tracking_error_m": err,
                "armed": v.armed, "mode": MODES[v.mode], "mission_current": v.mission_current}

    def _realtime_tick(self, now: float, scheduled: float, period: float) -> None:
        self.stats.jitter_us.append((now - scheduled) * 1e6)
        if self.latest is None:
            return
        if not self.fresh:
            self.stats.holds += 1
            return
        self.fresh = False
        m = self.latest
        self._reply(mav.usec(m.t), self._control(m))
        self._persist(m.t)
        self._publish(m)
