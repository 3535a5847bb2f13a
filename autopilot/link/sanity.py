"""Sensor datagrams the autopilot refuses: values no airship has, and leaps in time.

Only the SITL's port reaches the HIL socket (:class:`airship.io.udp.PeerSocket`), so what is
refused here is the peer's fault (a diverged plant, a bug), not a stranger's. A refused datagram
is counted by reason, reported and not answered: the vehicle flies on with the last good
measurement, and if nothing good comes for FS_TIMEOUT s its failsafe takes over.

Time: a datagram's time may repeat the last one (a resend), go ahead of it by at most
MAX_LEAP_S, or go back to at most RESET_T_S (a restarted SITL: a new simulation). Any other
step in time is refused, unless RUN_ACCEPT datagrams in a row are refused for time alone, each
within MAX_LEAP_S of the one before: the peer's clock has moved for good, and that is taken,
and said.

Sessions (:class:`SessionGate`, docs/sitl-interface.md "Sessions"): the SITL owns the
simulation and names it with a session id its every datagram carries. The autopilot takes the
session of the first datagram it hears (at its start, or after a restart in flight), then only
datagrams of that session; a datagram of another session (a stale SITL, a replay of another
flight) is counted and dropped, never acted on. Only the SITL's explicit reset, a new session
announced as new (HIL_RESET) that this process has not flown before, starts a new simulation.
"""

from __future__ import annotations

import math
from collections import deque

from numba import njit

from airship.physics import state as S

MAX_HORIZONTAL_M = 2.0e7  # from home: half the Earth's circumference
MIN_DOWN_M, MAX_DOWN_M = -1.0e5, 1.0e4  # NED down: 100 km above home, 10 km below
MAX_SPEED = 300.0  # m/s, body velocity components and airspeed
MAX_RATE = 20.0  # rad/s
QUAT_NORM_TOL = 0.1  # |q| within 1 +- this
MAX_ANGLE = math.pi  # rad, angle of attack and sideslip
MAX_LEAP_S = 10.0  # s of simulated time a datagram may be ahead of the last
RESET_T_S = 1.0  # s: time going back to at most this is a new simulation
RUN_ACCEPT = 100  # datagrams refused in a row for time alone before the new time is taken

OK, NON_FINITE, POSITION, QUATERNION, SPEED, RATE, ANGLE, LEAP, BACK = range(9)
REASONS = ("", "non-finite values", "a position out of range", "a quaternion far from unit",
           "a speed out of range", "a body rate out of range",
           "an angle of attack or sideslip out of range", "a leap ahead in time",
           "time going back")


@njit(cache=True)
def sensor_fault(v, last_t):
    """Why the sample ``v`` (the ``S_*`` layout) is refused after one at ``last_t`` (< 0:
    none yet): a code of REASONS, OK (0) when it is taken."""
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            return NON_FINITE
    p = S.S_PN.start
    if abs(v[p]) > MAX_HORIZONTAL_M or abs(v[p + 1]) > MAX_HORIZONTAL_M:
        return POSITION
    if not MIN_DOWN_M <= v[p + 2] <= MAX_DOWN_M:
        return POSITION
    q = S.S_Q.start
    norm = math.sqrt(v[q] ** 2 + v[q + 1] ** 2 + v[q + 2] ** 2 + v[q + 3] ** 2)
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        return QUATERNION
    b, w = S.S_VB.start, S.S_WB.start
    for i in range(3):
        if abs(v[b + i]) > MAX_SPEED:
            return SPEED
        if abs(v[w + i]) > MAX_RATE:
            return RATE
    if not 0.0 <= v[S.S_AIRSPEED] <= MAX_SPEED:
        return SPEED
    if abs(v[S.S_ALPHA]) > MAX_ANGLE or abs(v[S.S_BETA]) > MAX_ANGLE:
        return ANGLE
    t = v[S.S_T]
    if t < 0.0:
        return BACK
    if last_t >= 0.0:
        if t > last_t + MAX_LEAP_S:
            return LEAP
        if t < last_t and t > RESET_T_S:
            return BACK
    return OK


class TimeRun:
    """Datagrams refused in a row for time alone; :meth:`take` says when to accept their
    clock (RUN_ACCEPT of them, each within MAX_LEAP_S of the one before)."""

    def __init__(self):
        self.n, self.last = 0, -1.0

    def take(self, t: float) -> bool:
        if self.n and abs(t - self.last) <= MAX_LEAP_S:
            self.n += 1
        else:
            self.n = 1
        self.last = t
        if self.n >= RUN_ACCEPT:
            self.n = 0
            return True
        return False

    def clear(self) -> None:
        self.n = 0


IN_SESSION, OTHER_SESSION, NEW_SESSION = range(3)
PAST_SESSIONS = 64  # sessions left that a reset may not bring back (a replay of their start)


class SessionGate:
    """The HIL session the autopilot flies in: None until the first datagram, then the
    SITL's id (0: a peer that sends none, the plain HIL messages); ``other`` counts the
    datagrams of other sessions, ``last_other`` is the last of their ids."""

    def __init__(self):
        self.session: int | None = None
        self.past: deque = deque(maxlen=PAST_SESSIONS)
        self.joined = 0
        self.other = 0
        self.last_other = 0

    def check(self, session: int, reset: bool) -> int:
        """IN_SESSION for a datagram of the session flown; NEW_SESSION for the first one
        heard, or a reset to a session not flown before; else OTHER_SESSION, counted."""
        if session == self.session:
            return IN_SESSION
        if self.session is None or (reset and session and session not in self.past):
            return NEW_SESSION
        self.other += 1
        self.last_other = session
        return OTHER_SESSION

    def join(self, session: int) -> bool:
        """Fly in ``session`` from now on; True when it ends another (a new simulation)."""
        ends = self.session is not None
        if ends:
            self.past.append(self.session)
        self.session = session
        self.joined += 1
        return ends
