"""The SITL's HIL server on UDP (docs/sitl-interface.md): lockstep or real time.

**Lockstep** (default). Per step: send the sensor datagram for time t to the autopilot, wait
for the HIL_ACTUATOR_CONTROLS that answers t (same time_usec), apply it and integrate to
t + dt. The next datagram goes out as soon as the plant has integrated, before the truth is
published, so that the two processes work at once rather than in turn. A missing answer is
asked for again by resending the datagram; stale or malformed packets are counted and dropped.
Any speed-up flies the same trajectory, because the autopilot's answer for t is the only input
to the step.

``speedup`` caps the pace of a lockstep flight (ArduPilot's ``--speedup``).

**Real time** (``realtime=True``). Steps are paced on the monotonic clock at ``speedup`` times
real time; each step applies the latest actuator packet received (or holds the last) and does
not wait. The achieved speed-up and the lateness of the steps are reported.

In both, with ``wait_armed`` the plant holds its initial state (time stays 0) until an answer
says the vehicle is armed: the scenario starts when the autopilot takes over, so the flight
does not depend on how long the ground station took to set it up.

The socket is connected to the autopilot's HIL port (:class:`airship.io.udp.PeerSocket`): a
stranger's datagram (a spoofed HIL_ACTUATOR_CONTROLS, say) never reaches the exchange; such
datagrams are counted (``strangers`` in the final JSON's ``link``) and reported
on stderr at most every STRANGERS_SAY_S s.

The server owns the simulation's session (docs/sitl-interface.md, "Sessions"): a random id,
drawn at its start, that every sensor datagram carries (announced as new until the autopilot
answers in it) and that an answer must echo to be taken; answers of another session are
counted (``other_session``) and reported the same way. With ``hil_key`` every frame is signed
with MAVLink 2 signing and only answers signed with the key, not replayed, are taken (the
codec's ``unsigned``, ``bad_signature``, ``replayed`` ... count the others); a resent datagram
is signed anew.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from airship.io import hil_wire, udp
from airship.io import mavlink as mav
from airship.physics import state as S
from airship.physics.vehicle import VehicleProfile
from sitl.plant import Plant
from sitl.scenarios import Scenario

HOLD_RESEND = 0.05  # s between sensor datagrams while the plant waits for arming
SPIN_S = float(os.environ.get("AIRSHIP_SPIN_S", "0.002"))  # s polled before sleeping
STRANGERS_SAY_S = 10.0  # s of wall time between reports of strangers' datagrams
WATCH_EVERY = 100  # plant steps between counts of strangers' datagrams


def _sleep_until(target: float) -> float:
    """Sleep (in slices of at most 2 ms) until ``perf_counter()`` reaches ``target``; the
    time at waking."""
    while (now := time.perf_counter()) < target:
        time.sleep(min(target - now, 0.002))
    return now


def _spin_recv(sock, seconds: float) -> bytes | None:
    """A datagram if one arrives within ``seconds`` of busy polling, else None."""
    if seconds <= 0.0:
        return None
    sock.setblocking(False)
    end = time.perf_counter() + seconds
    while True:
        try:
            return sock.recv(65536)
        except BlockingIOError:
            if time.perf_counter() > end:
                return None
        except OSError:
            return None


@dataclass
class ServerStats:
    steps: int = 0
    resends: int = 0
    stale: int = 0
    wall_s: float = 0.0
    wait_s: float = 0.0
    late_p99_ms: float = 0.0
    link: dict = field(default_factory=dict)


class LinkLost(RuntimeError):
    """The autopilot stopped answering."""


class Server:
    """One plant behind one UDP socket."""

    def __init__(self, profile: VehicleProfile, scenario: Scenario, sitl_port: int,
                 autopilot_port: int, truth=None, hil_key: bytes | None = None,
                 session: int | None = None):
        self.profile = profile
        self.plant = Plant(profile, scenario.env, scenario.x0)
        self.codec = mav.Codec(src_system=1, src_component=mav.dialect.MAV_COMP_ID_USER1,
                               key=hil_key)
        self.link = hil_wire.SensorLink(self.codec, profile, session=hil_wire.new_session()
                                        if session is None else session)
        self._told = (0, 0)  # other-session answers and signing refusals last reported
        self._sample, self._wind = np.empty(S.N_SENSORS), np.empty(3)
        self.stats = ServerStats()
        # Connected to the autopilot's port: no one else's datagram reaches the exchange.
        self.link_socket = udp.PeerSocket(sitl_port, autopilot_port)
        self.sock = self.link_socket.sock
        self.truth = truth
        self.stop = False
        self.stopped_waiting = False
        self.period = 0.0  # the autopilot's control period, s (channel 15)
        self._told_at = -float("inf")

    def close(self) -> None:
        self.link_socket.close()

    def watch_strangers(self) -> None:
        """Count the datagrams strangers sent to the SITL's port; say so on stderr, at most
        every STRANGERS_SAY_S s of wall time."""
        now = time.monotonic()
        news = self.link_socket.news(now, STRANGERS_SAY_S)
        if news is not None:
            print(f"sitl: HIL port: {news}", file=sys.stderr, flush=True)
        if now - self._told_at < STRANGERS_SAY_S:
            return
        refused = self.link.refused()
        told = (self.link.other_session, sum(refused.values()))
        if told[0] > self._told[0]:
            print(f"sitl: HIL: {told[0] - self._told[0]} answers of another session dropped "
                  f"(ours {self.session_name}), {told[0]} in all", file=sys.stderr,
                  flush=True)
        if told[1] > self._told[1]:
            print(f"sitl: HIL: {told[1] - self._told[1]} frames refused by signing "
                  f"({hil_wire.refusals_text(refused)} in all)", file=sys.stderr, flush=True)
        if told != self._told:
            self._told, self._told_at = told, now

    def link_stats(self) -> dict:
        """The HIL link's counters: the codec's, strangers, the session and its refusals."""
        return {**self.codec.stats(), "strangers": self.link_socket.strangers,
                "session": self.session_name, "other_session": self.link.other_session,
                "hil_signed": self.codec.key is not None}

    @property
    def session_name(self) -> str:
        """The session id as the reports write it (six hexadecimal digits, or none)."""
        return hil_wire.session_name(self.link.session)

    def _datagram(self) -> tuple[int, bytes]:
        tu = mav.usec(self.plant.t)
        self.plant.sense(self._sample, self._wind)
        return tu, self.link.datagram(self._sample, tu)

    def _answer(self, timeout: float, tu: int):
        """``(act, period s, armed)`` of the HIL_ACTUATOR_CONTROLS answering ``tu`` that arrives
        within ``timeout`` s, or None; answers to other times are counted as stale.

        The first SPIN_S of the wait polls without sleeping: the answer usually comes within
        a control cycle, and a process woken from sleep takes longer to answer than the cycle
        itself (lockstep is about the round trip).
        """
        data = _spin_recv(self.sock, min(SPIN_S, timeout))
        if data is None:
            self.sock.settimeout(timeout)
            try:
                data = self.sock.recv(65536)
            except (socket.timeout, BlockingIOError):
                return None
            except OSError:  # ICMP port unreachable: the autopilot is not there (yet)
                return None
        act, period, armed, stale = self.link.answers(data, tu)
        self.stats.stale += stale
        return None if act is None else (act, period, armed)

    def wait_armed(self, give_up_after: float) -> np.ndarray | None:
        """Hold the initial state, sending its sensors, until an answer says armed (None:
        stopped first)."""
        t0 = time.monotonic()
        heard = t0
        tu, datagram = self._datagram()
        announced = self.link.reset
        while not self.stop:
            self.watch_strangers()
            self.link_socket.send(datagram)
            if self.link.reset != announced:  # answered in the session: no longer new
                announced = self.link.reset
                datagram = self.link.datagram(self._sample, tu)
            else:
                datagram = self.link.fresh(datagram)  # with a key: signed anew
            end = time.monotonic() + HOLD_RESEND
            while time.monotonic() < end:
                stale = self.stats.stale
                got = self._answer(max(1e-3, end - time.monotonic()), tu)
                if got is not None or self.stats.stale > stale:
                    heard = time.monotonic()
                if got is not None and got[2]:
                    self.stats.wait_s = time.monotonic() - t0
                    self.period = got[1]
                    return got[0]
            if time.monotonic() - heard > give_up_after:
                raise LinkLost(f"no answer from the autopilot for {give_up_after:g} s")
        return None  # stopped before the vehicle armed

    def lockstep(self, duration: float, resend_after: float = 0.5, give_up_after: float = 30.0,
                 record_every: int = 10, wait_armed: bool = True,
                 speedup: float | None = None):
        """Fly ``duration`` s; returns ``(times, states)`` every ``record_every`` steps.

        ``speedup`` caps the pace at that many times real time (None: as fast as the
        autopilot answers); the trajectory is the same either way. The next exchange
        comes after the control period the autopilot announces in channel 15 of its answer
        (the command held meanwhile; the answers in between would only repeat it), or at the
        next step when it announces none.
        """
        plant, stats = self.plant, self.stats
        n = int(round(duration / plant.dt))
        times, states = [], []
        act = self.wait_armed(give_up_after) if wait_armed else None
        held_from_arming = act is not None  # the arming answer is the command for t = 0
        hold = 0
        sent = None  # (time_usec, datagram) of the exchange under way
        t0 = time.perf_counter()
        for k in range(n + 1):
            if k % record_every == 0:
                times.append(plant.t)
                states.append(plant.x.copy())
                if k % WATCH_EVERY == 0:
                    self.watch_strangers()
            if k == n or self.stop:
                break
            if speedup is not None and sent is None:
                _sleep_until(t0 + k * plant.dt / speedup)
            if hold == 0:
                if held_from_arming:
                    held_from_arming = False
                else:
                    act = self._await(sent or self._send_sensors(), resend_after,
                                      give_up_after)
                    sent = None
                    if act is None:  # stopped while waiting: the flight so far stands
                        times.append(plant.t)
                        states.append(plant.x.copy())
                        break
                hold = self._hold_steps()
            hold -= 1
            plant.step(act)
            stats.steps += 1
            if hold == 0 and k + 1 < n and not self.stop:
                # The next sensors go out before the truth is published: the autopilot
                # computes its tick while this process publishes, on the other core.
                if speedup is not None:
                    _sleep_until(t0 + (k + 1) * plant.dt / speedup)
                sent = self._send_sensors()
            if self.truth is not None:
                self.truth.publish(plant.t, plant)
        stats.wall_s = time.perf_counter() - t0
        self._told_at = -float("inf")
        self.watch_strangers()
        stats.link = self.link_stats()
        return np.array(times), np.array(states)

    def _hold_steps(self) -> int:
        """Plant steps until the next exchange: the autopilot's announced control period in
        steps (channel 15), or 1 when it announces none or a fraction of a step."""
        steps = self.period / self.plant.dt
        k = int(round(steps))
        return k if k >= 1 and abs(steps - k) < 1e-6 else 1

    def _send_sensors(self) -> tuple[int, bytes]:
        """Send the sensors for the present time: the exchange's (time_usec, datagram)."""
        sent = self._datagram()
        self.link_socket.send(sent[1])
        return sent

    def _await(self, sent: tuple[int, bytes], resend_after, give_up_after):
        """The actuator command answering the sensors ``sent``, resending them while none
        comes; None if the server is stopped meanwhile (``stopped_waiting`` then says so)."""
        tu, datagram = sent
        now = time.monotonic()
        deadline, resend_at = now + give_up_after, now + resend_after
        while True:
            ignored = self.link.ignored
            got = self._answer(max(1e-3, resend_at - now), tu)
            if got is not None:
                act, self.period, _ = got
                return act
            now = time.monotonic()
            if self.link.ignored > ignored and now < resend_at and not self.stop:
                # An answer to an earlier time, of another session or refused by signing:
                # wait on for this one, resending when it is due.
                continue
            if self.stop:
                self.stopped_waiting = True
                return None
            if now > deadline:
                raise LinkLost(f"no answer from the autopilot for {give_up_after:g} s")
            self.stats.resends += 1
            self.link_socket.send(self.link.fresh(datagram))
            resend_at = now + resend_after

    def realtime(self, duration: float, speedup: float = 1.0, give_up_after: float = 30.0,
                 record_every: int = 10, wait_armed: bool = True):
        """Fly ``duration`` s paced at ``speedup`` times real time, never waiting."""
        plant, stats = self.plant, self.stats
        act = self.wait_armed(give_up_after) if wait_armed else np.zeros(7)
        if act is None:
            act = np.zeros(7)
        n = int(round(duration / plant.dt))
        period = plant.dt / speedup
        times, states = [], []
        late = deque(maxlen=100_000)  # the last 1000 s at 100 Hz
        self.sock.setblocking(False)
        t0 = time.perf_counter()
        for k in range(n + 1):
            if k % record_every == 0:
                times.append(plant.t)
                states.append(plant.x.copy())
                if k % WATCH_EVERY == 0:
                    self.watch_strangers()
            if k == n or self.stop:
                break
            target = t0 + k * period
            late.append(_sleep_until(target) - target)
            self.link_socket.send(self._datagram()[1])
            while True:
                try:
                    data = self.sock.recv(65536)
                except (BlockingIOError, OSError):
                    break
                latest = self.link.latest(data)
                if latest is not None:
                    act = latest
            plant.step(act)
            stats.steps += 1
            if self.truth is not None:
                self.truth.publish(plant.t, plant)
        stats.wall_s = time.perf_counter() - t0
        stats.late_p99_ms = float(np.percentile(late, 99) * 1e3) if late else 0.0
        self._told_at = -float("inf")
        self.watch_strangers()
        stats.link = self.link_stats()
        return np.array(times), np.array(states)
