"""The ground link's stations: who gets the streams, at which rates, and how many there may be.

A station is a UDP address that has sent the link a well-formed MAVLink frame. Each has its
own stream intervals and next-due times (SET_MESSAGE_INTERVAL and GET_MESSAGE_INTERVAL apply
to the station that asks, as each ArduPilot or PX4 MAVLink channel has its own stream rates)
and its own refusal-text clock. Due times lie on a grid of each stream's period, common to
every station (:func:`next_due`): stations with the same intervals are due at the same polls
and share one encoded datagram, as the one broadcast did before, so their sequence numbers
run on without gaps but for the replies to others (in lockstep, while simulated time stands
still, the wall clock's sends are a period apart for each station instead).

**Bounded.** At most ``GCS_STATIONS_MAX`` stations, the default peer (127.0.0.1:14550 + 10 N,
where MAVProxy and QGroundControl listen) always among them. A newcomer to a full table takes
the place of the station ranked lowest by, in order:

1. with signing on (the link has a key), a station that has sent a frame with a good
   signature outranks one that has not;
2. a station heard (trusted traffic, ``heard`` in :mod:`autopilot.link.gcs`) within
   :data:`LIVE_S` outranks one gone quiet;
3. then the least recently heard goes first.

The newcomer takes that place only when it outranks that station on the first two (it is
live, so the other must be quiet, or it is signed and the other not). Otherwise the newcomer
is refused, counted, and gets no streams: its requests are still answered, to its address. So
a flood of new addresses cannot push out a station that keeps its heartbeat going, and with
signing on a signed station can always get in. This is ArduPilot's rule for its routing table
(``MAVLink_routing::learn_route``: a full table learns no new route) with room made by the
stations that left.

A station not heard for :data:`PEER_TIMEOUT` is forgotten (the default peer keeps its place
and its intervals).
"""

from __future__ import annotations

import math

from airship.io import mavlink as mav
from autopilot.link.gcs_messages import DEFAULT_STREAMS

LIVE_S = 5.0
"""s (wall): a station heard within this long holds its place against newcomers. Five missed
heartbeats at MAVLink's 1 Hz, the heartbeat protocol's "a number of expected messages not
received", and FS_GCS_TIMEOUT's default."""
PEER_TIMEOUT = 10.0
"""s (wall): a station not heard from this long is forgotten."""
HEARTBEAT = mav.dialect.MAVLINK_MSG_ID_HEARTBEAT
BUILD_BUDGET = 2
"""Stream messages a poll builds at most, shared by the stations due them (a due HEARTBEAT is
always built): streams due together go out over the next polls, most overdue first, so that
no poll holds the control task (in lockstep, the SITL's next datagram) for long. At 100 Hz
control that is 200 messages a second, five times the default streams with ATTITUDE at
12.5 Hz; more asked for come later, as ArduPilot carries over what a loop had no time for."""


class Station:
    """One ground station: its address, when it was seen and heard, its streams."""

    __slots__ = ("addr", "seen", "heard", "signed", "intervals", "due_wall", "due_sim", "told")

    def __init__(self, addr, now: float | None):
        self.addr = addr
        self.seen = now                # any well-formed traffic (None: never, the default peer)
        self.heard: float | None = None  # trusted traffic: the GCS failsafe's, the ranking's
        self.signed = False            # has sent a frame with a good signature
        self.intervals: dict[int, float | None] = dict(DEFAULT_STREAMS)
        self.due_wall: dict[int, float] = {}  # message id -> next due, wall clock (s)
        self.due_sim: dict[int, float] = {}   # message id -> next due, simulated time (s)
        self.told = -math.inf          # when it was last told of its refused frames

    # -- streams -------------------------------------------------------------------------
    def due(self, now: float, t_sim: float | None, gcs_period: float) -> list[int]:
        """The streams due at wall time ``now`` or simulated time ``t_sim`` (None: the wall
        clock alone); HEARTBEAT goes by the wall clock alone (module doc of
        :mod:`autopilot.link.gcs`)."""
        out = []
        for mid, p in self.intervals.items():
            if p is not None and p < 0:
                continue
            if now >= self.due_wall.get(mid, -math.inf) or (
                    t_sim is not None and mid != HEARTBEAT
                    and t_sim >= self.due_sim.get(mid, -math.inf)):
                out.append(mid)
        return out

    def sent(self, mids, now: float, t_sim: float | None, gcs_period: float) -> None:
        """Move each stream of ``mids`` on: in real time to the next point of its wall grid
        (:func:`next_due`); in lockstep to the next point of its simulated grid when it was
        due there (a send the wall clock made never skips a simulated sample), and a wall
        period from now."""
        for mid in mids:
            p = self.intervals.get(mid)
            p = gcs_period if p is None else p
            if t_sim is None:
                self.due_wall[mid] = next_due(now, p)
                continue
            self.due_wall[mid] = now + p
            if t_sim >= self.due_sim.get(mid, -math.inf):
                self.due_sim[mid] = next_due(t_sim, p)

    def wake(self, t_sim: float | None) -> tuple[float, float]:
        """(wall, simulated) time of the next stream due; -inf when one is due at once."""
        live = [m for m, p in self.intervals.items() if p is None or p >= 0]
        wall = min((self.due_wall.get(m, -math.inf) for m in live), default=math.inf)
        if t_sim is None:
            return wall, math.inf
        sim = min((self.due_sim.get(m, -math.inf) for m in live if m != HEARTBEAT),
                  default=math.inf)
        return wall, sim

    def rank(self, now: float, signing: bool) -> tuple:
        """Larger is kept: (signed with signing on, heard within LIVE_S, last heard)."""
        heard = -math.inf if self.heard is None else self.heard
        return (signing and self.signed, now - heard < LIVE_S, heard)


def to_build(turn, dues, now: float, t_sim: float | None, budget: int = BUILD_BUDGET) -> set:
    """The stream messages a poll builds for the stations ``turn`` due ``dues`` (one list of
    message ids each): HEARTBEAT when due, then at most ``budget`` others, the most overdue
    first (on the clock that made each due, at any station)."""
    since: dict[int, float] = {}
    for st, due in zip(turn, dues, strict=True):
        for mid in due:
            at = st.due_wall.get(mid, -math.inf) - now
            if t_sim is not None:
                at = min(at, st.due_sim.get(mid, -math.inf) - t_sim)
            since[mid] = min(since.get(mid, math.inf), at)
    allowed = {HEARTBEAT} if HEARTBEAT in since else set()
    others = sorted((at, mid) for mid, at in since.items() if mid != HEARTBEAT)
    allowed.update(mid for _, mid in others[:budget])
    return allowed


def next_due(now: float, period: float) -> float:
    """The next point of the grid k * ``period`` at least half a period after ``now``: one a
    period, never drifting, the same for every station."""
    return (math.floor(now / period + 0.5) + 1.0) * period


class StationTable:
    """The stations by address, in the order they came; the default peer is never removed.

    Counters: ``refused`` newcomers turned away by a full table, ``evicted`` stations that
    gave their place to a newcomer, ``expired`` stations forgotten after PEER_TIMEOUT,
    ``peak`` the most stations held at once.
    """

    def __init__(self, default_peer):
        self.default_peer = default_peer
        self.stations: dict[tuple, Station] = {default_peer: Station(default_peer, None)}
        self.refused = self.evicted = self.expired = 0
        self.peak = 1

    def __len__(self) -> int:
        return len(self.stations)

    def __contains__(self, addr) -> bool:
        return addr in self.stations

    def __iter__(self):
        return iter(list(self.stations))

    def get(self, addr) -> Station | None:
        return self.stations.get(addr)

    def values(self) -> list[Station]:
        return list(self.stations.values())

    def admit(self, addr, now: float, bound: int, signed: bool, signing: bool
              ) -> tuple[Station | None, bool]:
        """The station of ``addr`` and whether it is new; (None, False) when the table is
        full and the newcomer outranks nobody (module doc). ``signed``: the frame that
        brought it had a good signature; ``signing``: the link has a key."""
        st = self.stations.get(addr)
        if st is not None:
            return st, False
        if len(self.stations) >= bound and not self._make_room(now, bound, signed, signing):
            self.refused += 1
            return None, False
        st = self.stations[addr] = Station(addr, now)
        self.peak = max(self.peak, len(self.stations))
        return st, True

    def _make_room(self, now: float, bound: int, signed: bool, signing: bool) -> bool:
        newcomer = (signing and signed, True)
        while len(self.stations) >= bound:
            others = [s for s in self.stations.values() if s.addr != self.default_peer]
            if not others:
                return False
            victim = min(others, key=lambda s: s.rank(now, signing))
            if victim.rank(now, signing)[:2] >= newcomer:
                return False
            del self.stations[victim.addr]
            self.evicted += 1
        return True

    def expire(self, now: float, bound: int) -> list:
        """Forget the stations quiet for PEER_TIMEOUT, and the lowest ranked beyond ``bound``
        (a lowered GCS_STATIONS_MAX); the addresses forgotten."""
        gone = [a for a, s in self.stations.items() if a != self.default_peer
                and s.seen is not None and now - s.seen > PEER_TIMEOUT]
        for a in gone:
            del self.stations[a]
        self.expired += len(gone)
        while len(self.stations) > max(1, bound):
            victim = min((s for s in self.stations.values() if s.addr != self.default_peer),
                         key=lambda s: s.rank(now, False))
            del self.stations[victim.addr]
            gone.append(victim.addr)
            self.evicted += 1
        peer = self.stations[self.default_peer]
        if peer.seen is not None and now - peer.seen > PEER_TIMEOUT:
            peer.seen = peer.heard = None  # keeps its place and intervals
        return gone

    def stats(self) -> dict:
        return {"stations": len(self.stations), "stations_peak": self.peak,
                "stations_refused": self.refused, "stations_evicted": self.evicted,
                "stations_expired": self.expired}
