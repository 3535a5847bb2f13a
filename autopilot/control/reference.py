"""Mission reference: a smooth, time-parameterised xi_r(t) flown from a waypoint mission.

:class:`MissionReference` turns a mission (a list of :class:`airship.mission.items.MissionItem`) into
the same interface as the paper's analytic helix (:class:`airship.mission.trajectory.Helix`, eq. 66):
``sample(t) -> (p, v, a)``, NED, SI. The guider (paper section 3.4, spec section 7) follows it
unchanged. Pure: no clock, no sockets; everything is precomputed in the constructor and
``sample`` is a bisection plus a few lines of scalar arithmetic.

Semantics
---------
Clock and start.
    The mission clock starts at ``t0`` (the moment AUTO is entered) at the vehicle's position
    ``p0``, moving along the first leg at the horizontal speed ``|v0_h|`` (the direction of
    ``v0`` and its vertical component are not used; None means at rest), then ramps to the
    target speed at accel_lon (down too, if |v0_h| is above it). If the path ahead cannot take
    the start speed (a corner, a stop or the end too close), it is reduced to what it can.
    Before ``t0`` the reference coasts on its start state: p = p(t0) + (t - t0) v(t0),
    v = v(t0), a = 0, so that p and v are continuous for all t.
Items.
    Flying starts at the first nav item at or after ``start_seq``; the DO items between
    ``start_seq`` and it are applied (those before ``start_seq`` are not: pass their speed as
    ``speed``). DO_CHANGE_SPEED param2 > 0 sets the target horizontal ground speed (param1,
    the speed type, is not looked at); param2 <= 0 (-1) is no change. The change takes effect
    when the reference passes the nav item before it (from the start for one before the first
    nav item): an increase ramps up from there, a decrease ramps down from there at accel_lon.
    Commands other than NAV_WAYPOINT, NAV_LOITER_TURNS and DO_CHANGE_SPEED are ignored. A
    waypoint within 1 m of the previous waypoint (or of ``p0``) is reached there and adds no
    leg. An empty mission, or one with no nav item at or after ``start_seq``, holds ``p0``
    (station keeping: p = p0, v = a = 0 for all t, t_end = t0).
Speed.
    ``speed`` is the horizontal ground speed V_h of eq. (66). The vertical speed follows the
    geometry (slope times V_h), capped at ``climb_max`` by reducing V_h on that stretch.
    Every speed change is a ramp: |dV/dt| <= accel_lon along the path (so the horizontal
    ramp is accel_lon / sqrt(1 + slope^2) on a slope). Curvature caps the speed so that the
    centripetal acceleration is at most accel_lat; hence |a| <= accel_lat + accel_lon always.
Waypoints.
    Legs are straight; a corner between two legs gets a horizontal circular fillet whose
    radius is the largest one whose tangent length fits within half of each adjacent leg (the
    whole leg if its other end has no fillet: the start, a stop, a circle's tangent point). A
    polygon sampled from a circle therefore reproduces the circle (inscribed, R cos(dtheta/2)).
    If that radius is below V^2 / accel_lat the speed is reduced through the corner to
    sqrt(accel_lat * radius), with accel_lon ramps either side. A reversal (> 179.94 deg) is a
    stop: the reference comes to rest at the waypoint and leaves it from rest. A waypoint is
    reached (``passages``) at the fillet's midpoint, or at the waypoint itself.
Altitude.
    The altitude is a function of path length: linear between the nav points' altitudes
    (the waypoint's altitude is attained at its passage point), with parabolic blends around
    slope changes so that the vertical velocity is continuous: blend half-width
    |dslope| V^2 / (0.5 accel_lat), at most half of each neighbouring stretch (so a blend
    misses the corner's altitude by |dslope| * half-width / 4). The blend's curvature counts in
    the accel_lat budget together with any turn. A steep leg (climb larger than its horizontal
    length, e.g. a purely vertical one) is flown as a straight 3-D line from rest to rest,
    climbing at most at climb_max.
Loiters (NAV_LOITER_TURNS).
    param1 turns (> 0, fractional allowed), param3 signed radius (> 0 clockwise seen from
    above, a right turn in NED; < 0 counter-clockwise), centre at the item's lat/lon; anything
    else raises ValueError. The reference joins the circle on the straight line tangent to it
    in the turning direction; the corner at the previous point between the incoming leg and
    that tangent line gets a fillet like any waypoint corner. A previous point on the circle
    (less than 5 cm outside it, or inside it by at most 5 m, r/2 for small circles) is first
    moved radially out to r + 5 cm so that the tangent exists: the arc then starts about
    sqrt(0.1 r) m on (10 m for r = 955 m), and its turns are counted from the moved point, so
    that they end there ("starts the arc right there"). This applies to ``p0`` too: p(t0) may
    then differ from p0 by up to 5 m. A previous point deeper inside goes out radially to the
    circle, stops there and starts the circle from rest (as does a point that may not be
    moved: a stop, or the end of a tangent off a previous circle). On the circle the reference
    flies ``turns`` full turns as the analytic helix of eq. (66): horizontal speed constant
    (reduced to sqrt(accel_lat |r|) if V^2/|r| > accel_lat, or to climb_max / slope), altitude
    linear in arc length up to the item's altitude. The join line climbs at the same slope as
    the helix (altitude linear from the previous point's to the item's), so the velocity is
    continuous at the tangent point. The loiter is reached when its turns are complete; the
    reference then stays on the circle (up to one more turn, or up to min(5 m, r/2) of arc
    less) to the point where the tangent towards the next nav point leaves it, and follows
    that tangent; a next point on the circle is moved out to r + 5 cm as above. If the next
    point is deeper inside the circle the reference stops on the circle at the point nearest
    to it and goes in on a straight line. Loiter to loiter: the same circle (centre, radius,
    direction) is carried on; otherwise the common tangent in the two turning directions,
    and if there is none (overlapping circles) a stop where the first one's turns end. A
    loiter as the last item ends at the point where its turns are complete.
End.
    After the last nav point the reference decelerates (accel_lon) to rest at it and holds it
    (p constant, v = a = 0) from ``t_end`` on.

Continuity: p and v are continuous for all t; the acceleration is bounded and piecewise
continuous (it jumps where a line meets an arc, like any line-arc path).
"""

from __future__ import annotations

import math
import operator
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from airship.mission import items as msn
from airship.mission.geodesy import Home

MERGE_DIST = 1.0
"""A waypoint this close (m, 3-D) to the previous waypoint or p0 is reached there."""
ON_CIRCLE = 5.0
"""A point this close (m) to a loiter circle counts as on it (see the module docstring)."""
NUDGE = 0.05
"""How far outside a loiter circle (m) a point on it is moved so that its tangent exists."""
BLEND_SHARE = 0.25
"""Altitude blends are sized for a vertical acceleration of this share of accel_lat."""
REVERSAL = math.pi - 1e-3
"""Corners turning more than this (rad) are stops, not fillets."""
STRAIGHT = 1e-9
"""Corners turning less than this (rad) are straight."""
_TINY = 1e-9
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Segment:
    """One piece of the path, for plots, logs and tests (``MissionReference.segments()``).

    kind: "line", "fillet" (a corner's arc; a fillet is two segments split at its midpoint),
    "loiter" (a loiter's turns), "exit" (the arc from a loiter's end to its departure
    tangent) or "hold" (station keeping at the end). seq: the item being flown to. Times (s),
    path length s (m: horizontal, or 3-D on a steep leg), start and end positions (NED, m),
    heading at the start (rad), arc radius (m, 0 for a line), turn (+1 clockwise/right, -1
    counter-clockwise/left, 0 straight), centre (N, E of an arc's centre, m; None for a line),
    v_max: the largest speed (path parameter's rate) on it.
    """

    kind: str
    seq: int
    t_start: float
    t_end: float
    s_start: float
    s_end: float
    p_start: np.ndarray
    p_end: np.ndarray
    heading: float
    radius: float
    turn: int
    centre: np.ndarray | None
    v_max: float


# ---------------------------------------------------------------------------------------------
# Plane geometry (N, E). A heading chi is measured from north towards east; an arc with turn
# sign sigma (+1 right) has its centre at p + sigma r (-sin chi, cos chi).


def _arc_point(x0, y0, chi, sigma, r, phi):
    """Point and heading after an arc of ``phi`` rad from (x0, y0) heading ``chi``."""
    tx, ty = math.cos(chi), math.sin(chi)
    h = math.sin(0.5 * phi)
    om = 2.0 * h * h                  # 1 - cos(phi), without cancellation for large radii
    sn = math.sin(phi)
    return (x0 + r * (sn * tx - om * sigma * ty), y0 + r * (sn * ty + om * sigma * tx),
            chi + sigma * phi)


def _tangent_heading(x1, y1, q1, x2, y2, q2):
    """Heading of the directed line tangent to circle 1 then circle 2, or None.

    q = sigma r, signed radii (0 for a point). The tangent point on circle i is
    c_i - q_i (-sin psi, cos psi); the line runs from circle 1 to circle 2.
    """
    dx, dy = x2 - x1, y2 - y1
    dist = math.hypot(dx, dy)
    q = q2 - q1
    if dist < _TINY or abs(q) > dist:
        return None
    return math.atan2(dy, dx) - math.asin(q / dist)


def _tangent_point(cx, cy, q, psi):
    return cx + q * math.sin(psi), cy - q * math.cos(psi)


def _circle_heading(ux, uy, sigma):
    """Heading on a circle turning ``sigma`` at the point of radial unit vector (ux, uy)."""
    return math.atan2(sigma * ux, -sigma * uy)


# ---------------------------------------------------------------------------------------------
# Route: stations (points) joined by links (lines and arcs), before fillets.


class _Station:
    __slots__ = ("x", "y", "d", "knot", "passes", "stop", "corner", "fixed", "fl", "fillet")

    def __init__(self, x, y, d=0.0, knot=False, passes=None, stop=False, corner=False,
                 fixed=False):
        self.x, self.y, self.d = x, y, d
        self.knot = knot          # d is an altitude the profile goes through
        self.passes = passes if passes is not None else []   # item seqs reached here
        self.stop = stop          # the reference is at rest here
        self.corner = corner      # a waypoint between two lines: may get a fillet
        self.fixed = fixed        # the end of an arc or a tangent: may not be moved
        self.fl = 0.0             # fillet tangent length, m
        self.fillet = None        # (chi_in, sigma, rho, theta)


class _Link:
    __slots__ = ("arc", "steep", "seq", "v", "label", "chi", "sigma", "r", "angle")

    def __init__(self, arc, steep, seq, v, label, chi=0.0, sigma=0.0, r=0.0, angle=0.0):
        self.arc, self.steep, self.seq, self.v, self.label = arc, steep, seq, v, label
        self.chi, self.sigma, self.r, self.angle = chi, sigma, r, angle


class _Route:
    def __init__(self, p0):
        self.st = [_Station(p0[0], p0[1], p0[2], knot=True)]
        self.links: list[_Link] = []
        self.loiter = None          # (cx, cy, r, sigma) while the route ends on a circle

    def _line(self, seq, v, steep=False):
        self.links.append(_Link(False, steep, seq, v, "line"))

    def _arc(self, chi, sigma, r, angle, seq, v, label):
        a = self.st[-1]
        self.links.append(_Link(True, False, seq, v, label, chi, sigma, r, angle))
        x, y, _ = _arc_point(a.x, a.y, chi, sigma, r, angle)
        st = _Station(x, y, fixed=True)
        self.st.append(st)
        return st

    def add_wp(self, seq, p, v):
        x, y, d = p
        if self.loiter is not None:
            x, y = self._leave_loiter(x, y, seq, v)
            self._line(seq, v)
            self.st.append(_Station(x, y, d, knot=True, passes=[seq], corner=True, fixed=True))
            return
        a = self.st[-1]
        dh = math.hypot(x - a.x, y - a.y)
        if math.hypot(dh, d - a.d) < MERGE_DIST:
            a.passes.append(seq)
            return
        steep = abs(d - a.d) > dh
        self._line(seq, v, steep)
        if steep:
            a.stop, a.corner = True, False
        self.st.append(_Station(x, y, d, knot=True, passes=[seq], corner=not steep, stop=steep))

    def add_loiter(self, seq, c, radius, turns, v):
        cx, cy, cd = c
        r, sg = abs(radius), (1.0 if radius > 0.0 else -1.0)
        behind = 0.0                  # the turns count from this far before the arc's start
        if self.loiter is not None:
            c1x, c1y, r1, s1 = self.loiter
            self.loiter = None
            last = self.links[-1]
            if math.hypot(cx - c1x, cy - c1y) < 1e-6 and abs(r - r1) < 1e-6 and sg == s1:
                chi0 = last.chi + last.sigma * last.angle       # same circle: carry on
            else:
                psi = _tangent_heading(c1x, c1y, s1 * r1, cx, cy, sg * r)
                if psi is not None:                             # common tangent
                    self._extend(psi, seq, v, stop=False)
                    tx, ty = _tangent_point(cx, cy, sg * r, psi)
                    self._line(seq, v)
                    self.st.append(_Station(tx, ty, fixed=True))
                    chi0 = psi
                else:
                    self.st[-1].stop = True
                    chi0, behind = self._enter(cx, cy, r, sg, seq, v)
        else:
            chi0, behind = self._enter(cx, cy, r, sg, seq, v)
        angle = TWO_PI * turns
        if angle - behind > 0.0:
            angle -= behind
        end = self._arc(chi0, sg, r, angle, seq, v, "loiter")
        end.d, end.knot, end.passes = cd, True, [seq]
        self.loiter = (cx, cy, r, sg)

    def _enter(self, cx, cy, r, sg, seq, v):
        """Links from the last station to a circle.

        Returns the heading where the arc starts and, for a point moved onto the circle, the
        angle from it to the arc's start (its turns are counted from the point).
        """
        p = self.st[-1]
        eps = min(ON_CIRCLE, 0.5 * r)
        dx, dy = p.x - cx, p.y - cy
        d = math.hypot(dx, dy)
        moved = not (p.fixed or p.stop) and r - eps <= d < r + NUDGE
        if moved:
            k = (r + NUDGE) / d
            dx, dy = dx * k, dy * k
            p.x, p.y, d = cx + dx, cy + dy, r + NUDGE
        if d > r * (1.0 + 1e-12):
            psi = _tangent_heading(p.x, p.y, 0.0, cx, cy, sg * r)
            if psi is not None:
                tx, ty = _tangent_point(cx, cy, sg * r, psi)
                self._line(seq, v)
                self.st.append(_Station(tx, ty, fixed=True))
                behind = 0.0
                if moved:
                    behind = (sg * (psi - _circle_heading(dx / d, dy / d, sg))) % TWO_PI
                    behind = behind if behind < math.pi else 0.0
                return psi, behind
        # Inside (or a fixed point on the circle): out radially, stop, start the arc from rest.
        if d > _TINY:
            ux, uy = dx / d, dy / d
        else:
            h = 0.0
            if len(self.st) > 1:
                q = self.st[-2]
                h = math.atan2(p.y - q.y, p.x - q.x)
            ux, uy = math.cos(h), math.sin(h)
        if abs(d - r) > _TINY:
            self._line(seq, v)
            self.st.append(_Station(cx + r * ux, cy + r * uy, stop=True, fixed=True))
        else:
            p.stop, p.corner = True, False
        return _circle_heading(ux, uy, sg), 0.0

    def _leave_loiter(self, x, y, seq, v):
        """Links from the end of the pending loiter towards (x, y); returns (x, y), moved."""
        cx, cy, r, sg = self.loiter
        self.loiter = None
        eps = min(ON_CIRCLE, 0.5 * r)
        dx, dy = x - cx, y - cy
        dw = math.hypot(dx, dy)
        if r - eps <= dw < r + NUDGE:
            k = (r + NUDGE) / dw
            dx, dy, dw = dx * k, dy * k, r + NUDGE
            x, y = cx + dx, cy + dy
        psi = _tangent_heading(cx, cy, sg * r, x, y, 0.0) if dw > r else None
        if psi is not None:
            self._extend(psi, seq, v, stop=False)
        elif dw > _TINY:
            self._extend(_circle_heading(dx / dw, dy / dw, sg), seq, v, stop=True)
        else:
            self.st[-1].stop = True
        return x, y

    def _extend(self, chi, seq, v, stop):
        """Continue the last loiter arc to the point of heading ``chi`` (its departure)."""
        link, end = self.links[-1], self.st[-1]
        chi_x = link.chi + link.sigma * link.angle
        e = (link.sigma * (chi - chi_x)) % TWO_PI
        if e > TWO_PI - min(ON_CIRCLE / link.r, 0.5):
            e -= TWO_PI                           # just behind: cut the turns that short
        if link.angle + e <= 0.0:
            e += TWO_PI
        if e < 0.0:
            link.angle += e
            a = self.st[-2]
            end.x, end.y, _ = _arc_point(a.x, a.y, link.chi, link.sigma, link.r, link.angle)
        elif e > 1e-12:
            end = self._arc(chi_x, link.sigma, link.r, e, seq, v, "exit")
        end.stop = stop

    def finish(self):
        last = self.st[-1]
        last.stop, last.corner = True, False


def _fillets(st, links):
    """Decide every corner: straight, fillet (sets fl, fillet) or stop."""
    n = len(st)
    dirs = [None] * len(links)
    for i, ln in enumerate(links):
        if not ln.arc and not ln.steep:
            a, b = st[i], st[i + 1]
            L = math.hypot(b.x - a.x, b.y - a.y)
            dirs[i] = ((b.x - a.x) / L, (b.y - a.y) / L, L) if L > _TINY else None
    cand = [False] * n
    geo = {}
    for i in range(1, n - 1):
        s = st[i]
        if not s.corner:
            continue
        d1, d2 = dirs[i - 1], dirs[i]
        if d1 is None or d2 is None:
            s.corner, s.stop = False, True
            continue
        cross = d1[0] * d2[1] - d1[1] * d2[0]
        th = math.atan2(abs(cross), d1[0] * d2[0] + d1[1] * d2[1])
        s.corner = False
        if th < STRAIGHT:
            continue
        if th > REVERSAL:
            s.stop = True
            continue
        cand[i] = True
        geo[i] = (th, 1.0 if cross > 0.0 else -1.0, math.atan2(d1[1], d1[0]))
    for i, (th, sg, chi) in geo.items():
        l_in = dirs[i - 1][2] * (0.5 if cand[i - 1] else 1.0)
        l_out = dirs[i][2] * (0.5 if cand[i + 1] else 1.0)
        ell = min(l_in, l_out)
        if ell < _TINY:
            st[i].stop = True
            continue
        st[i].fl = ell
        st[i].fillet = (chi, sg, ell / math.tan(0.5 * th), th)
    return dirs


# ---------------------------------------------------------------------------------------------


class _Piece:
    """A horizontal piece over path length [s0, s0 + L]: a line or an arc."""

    __slots__ = ("arc", "x0", "y0", "tx", "ty", "nx", "ny", "rho", "s0", "L", "seq", "v",
                 "label", "h", "sigma", "chi")

    def __init__(self, arc, x0, y0, chi_or_tx, ty_or_sigma, rho, s0, L, seq, v, label, h=1.0):
        self.arc, self.x0, self.y0, self.s0, self.L = arc, x0, y0, s0, L
        self.seq, self.v, self.label, self.h = seq, v, label, h
        if arc:
            chi, sg = chi_or_tx, ty_or_sigma
            self.tx, self.ty = math.cos(chi), math.sin(chi)
            self.nx, self.ny = -sg * self.ty, sg * self.tx       # towards the centre
            self.rho, self.sigma, self.chi = rho, sg, chi
        else:
            self.tx, self.ty = chi_or_tx, ty_or_sigma            # |t| = h (< 1 if steep)
            self.nx = self.ny = 0.0
            self.rho, self.sigma = 0.0, 0.0
            self.chi = math.atan2(self.ty, self.tx) if h > 0.0 else 0.0


class MissionReference:
    """Smooth reference xi_r(t) from a mission; see the module docstring for the semantics.

    ``sample(t) -> (p, v, a)`` (NED m, m/s, m/s^2), like :class:`airship.mission.trajectory.Helix`.
    ``current(t)``: seq of the item being flown to. ``passages``: (time, seq) of every nav item
    at or after ``start_seq``, in time order. ``t_end``: when the reference comes to rest at
    the last point. ``segments()``: the path's pieces.
    """

    def __init__(self, items: list[msn.MissionItem], home: Home, t0: float, p0, v0=None, *,
                 speed: float = 20.0, accel_lat: float = 0.5, accel_lon: float = 0.05,
                 climb_max: float = 2.0, start_seq: int = 0):
        for name, val in (("speed", speed), ("accel_lat", accel_lat),
                          ("accel_lon", accel_lon), ("climb_max", climb_max)):
            if not (math.isfinite(val) and val > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {val!r}")
        t0 = float(t0)
        if not math.isfinite(t0):
            raise ValueError("t0 must be finite")
        p0 = np.asarray(p0, dtype=np.float64)
        if p0.shape != (3,) or not np.all(np.isfinite(p0)):
            raise ValueError("p0 must be a finite NED 3-vector")
        v_start = 0.0
        if v0 is not None:
            v0 = np.asarray(v0, dtype=np.float64).ravel()
            if v0.size < 2 or not np.all(np.isfinite(v0)):
                raise ValueError("v0 must be a finite NED vector")
            v_start = math.hypot(v0[0], v0[1])
        start_seq = operator.index(start_seq)
        if start_seq < 0:
            raise ValueError("start_seq must be >= 0")
        self.t0 = t0
        self.accel_lat, self.accel_lon, self.climb_max = accel_lat, accel_lon, climb_max

        # 1. Nav items from start_seq, each with the target speed of the leg that flies to it.
        route = _Route([float(c) for c in p0])
        self._nav_seqs: list[int] = []
        v_tgt = float(speed)
        for seq in range(start_seq, len(items)):
            it = items[seq]
            if it.command == msn.DO_CHANGE_SPEED:
                if not math.isfinite(it.param2):
                    raise ValueError(f"item {seq}: DO_CHANGE_SPEED speed must be finite")
                if it.param2 > 0.0:
                    v_tgt = float(it.param2)
            elif it.command == msn.NAV_WAYPOINT:
                route.add_wp(seq, [float(c) for c in it.ned(home)], v_tgt)
                self._nav_seqs.append(seq)
            elif it.command == msn.NAV_LOITER_TURNS:
                turns, radius = it.param1, it.param3
                if not (math.isfinite(turns) and turns > 0.0):
                    raise ValueError(f"item {seq}: LOITER_TURNS needs turns > 0, got {turns}")
                if not (math.isfinite(radius) and radius != 0.0):
                    raise ValueError(f"item {seq}: LOITER_TURNS needs a non-zero radius")
                route.add_loiter(seq, [float(c) for c in it.ned(home)], float(radius),
                                 float(turns), v_tgt)
                self._nav_seqs.append(seq)
        self._idle_seq = min(start_seq, len(items) - 1) if items else 0
        route.finish()
        self._build(route, v_start)

    # -- construction -------------------------------------------------------------------------

    def _build(self, route: _Route, v_start: float):
        st, links = route.st, route.links
        dirs = _fillets(st, links)

        # 2. Horizontal pieces, altitude knots, passages and stops along the path length s.
        pieces: list[_Piece] = []
        s = 0.0

        def arc(x0, y0, chi, sg, r, ang, seq, v, label):
            pieces.append(_Piece(True, x0, y0, chi, sg, r, s, r * ang, seq, v, label))
            return s + r * ang

        s0 = st[0]
        knots = [(0.0, s0.d, False, 0.0)]
        passes = [(0.0, q) for q in s0.passes]
        stops = [0.0] if s0.stop else []
        for i, ln in enumerate(links):
            a, b = st[i], st[i + 1]
            if ln.arc:
                s = arc(a.x, a.y, ln.chi, ln.sigma, ln.r, ln.angle, ln.seq, ln.v, ln.label)
            elif ln.steep:
                dx, dy, dd = b.x - a.x, b.y - a.y, b.d - a.d
                L3 = math.sqrt(dx * dx + dy * dy + dd * dd)
                pieces.append(_Piece(False, a.x, a.y, dx / L3, dy / L3, 0.0, s, L3, ln.seq,
                                     ln.v, "line", h=math.hypot(dx, dy) / L3))
                s += L3
            elif dirs[i] is not None:
                ux, uy, L = dirs[i]
                length = L - a.fl - b.fl
                if length > 1e-12:
                    pieces.append(_Piece(False, a.x + a.fl * ux, a.y + a.fl * uy, ux, uy, 0.0,
                                         s, length, ln.seq, ln.v, "line"))
                    s += length
            s_b = s
            if b.fillet is not None:
                chi, sg, rho, th = b.fillet
                ux, uy, _ = dirs[i]
                x0, y0 = b.x - b.fl * ux, b.y - b.fl * uy
                s = s_b = arc(x0, y0, chi, sg, rho, 0.5 * th, ln.seq, ln.v, "fillet")
                xm, ym, chim = _arc_point(x0, y0, chi, sg, rho, 0.5 * th)
                nxt = links[i + 1]
                s = arc(xm, ym, chim, sg, rho, 0.5 * th, nxt.seq, nxt.v, "fillet")
            if b.knot:
                v_near = max(ln.v, links[i + 1].v if i + 1 < len(links) else 0.0)
                knots.append((s_b, b.d, not b.stop, v_near))
            passes += [(s_b, q) for q in b.passes]
            if b.stop:
                stops.append(s_b)
        self._pieces = pieces
        self._s_total = s

        # 3. Altitude (down, m) as a function of s: linear between knots, parabolic blends.
        alt = self._altitude(knots)
        self._alt = alt
        self._alt_s = [a[0] for a in alt]

        # 4. Intervals on which geometry, altitude and speed target are all one formula.
        windows = []          # (from, to, allowed speed): decelerations start at the change
        if pieces:
            prev = v_start
            for pc in pieces:
                if pc.v < prev:
                    windows.append((pc.s0, pc.s0 + (prev * prev - pc.v * pc.v)
                                    / (2.0 * self.accel_lon), prev))
                prev = pc.v
        bps = sorted({0.0, s} | {pc.s0 for pc in pieces}
                     | {a[0] for a in alt if 0.0 < a[0] < s}
                     | {w[1] for w in windows if w[1] < s})
        b = [bps[0]]
        for x in bps[1:]:
            if x - b[-1] > 1e-9:
                b.append(x)
        if len(b) > 1 and s - b[-1] <= 1e-9:
            b[-1] = s
        piece_s = [pc.s0 for pc in pieces]
        ivals = []            # (s_a, s_b, piece, alt, cap, alpha)
        v_max = [0.0] * len(pieces)
        for j in range(len(b) - 1):
            sa, sb = b[j], b[j + 1]
            mid = 0.5 * (sa + sb)
            ip = max(0, bisect_right(piece_s, mid) - 1)
            pc = pieces[ip]
            al = alt[max(0, bisect_right(self._alt_s, mid) - 1)]
            allow = max([w[2] for w in windows if w[0] <= mid < w[1]], default=0.0)
            _, s_ref, _, k, q = al
            dmax = max(abs(k + 2.0 * q * (sa - s_ref)), abs(k + 2.0 * q * (sb - s_ref)))
            cap = max(pc.v, allow) / pc.h if pc.h > 0.0 else math.inf
            if dmax > 0.0:
                cap = min(cap, self.climb_max / dmax)
            curv = math.hypot(1.0 / pc.rho if pc.arc else 0.0, 2.0 * q)
            if curv > 0.0:
                cap = min(cap, math.sqrt(self.accel_lat / curv))
            alpha = self.accel_lon / math.sqrt(pc.h * pc.h + dmax * dmax)
            v_max[ip] = max(v_max[ip], cap)
            ivals.append((sa, sb, pc, al, cap, alpha))

        # 5. Speed profile: largest speed under the caps with |dV/dt| <= alpha, zero at stops.
        m = len(b)
        ub = [0.0] * m
        if ivals:
            ub[0] = min(v_start, ivals[0][4])
            for j in range(1, m - 1):
                ub[j] = min(ivals[j - 1][4], ivals[j][4])
        for x in stops:
            j = bisect_right(b, x + 1e-6) - 1
            if j >= 0 and abs(b[j] - x) <= 1e-6:
                ub[j] = 0.0
        vb = ub[:]
        for j in range(1, m):
            sa, sb_, _, _, _, al_ = ivals[j - 1]
            vb[j] = min(vb[j], math.sqrt(vb[j - 1] ** 2 + 2.0 * al_ * (sb_ - sa)))
        for j in range(m - 2, -1, -1):
            sa, sb_, _, _, _, al_ = ivals[j]
            vb[j] = min(vb[j], math.sqrt(vb[j + 1] ** 2 + 2.0 * al_ * (sb_ - sa)))

        # 6. Atoms: constant-acceleration phases in one interval, stamped with time.
        atoms = []
        t = self.t0
        for j, (sa, sb_, pc, al, cap, alpha) in enumerate(ivals):
            va, vz = vb[j], vb[j + 1]
            L = sb_ - sa
            x1 = (cap * cap - va * va) / (2.0 * alpha)
            x2 = (cap * cap - vz * vz) / (2.0 * alpha)
            if x1 + x2 <= L:
                phases = ((x1, va, cap), (L - x1 - x2, cap, cap), (x2, cap, vz))
            else:
                x = min(L, max(0.0, (vz * vz - va * va + 2.0 * alpha * L) / (4.0 * alpha)))
                vp = math.sqrt(max(va * va + 2.0 * alpha * x, 0.0))
                phases = ((x, va, vp), (L - x, vp, vz))
            s_ph = sa
            for length, v1, v2 in phases:
                if length > 1e-12 and v1 + v2 > 0.0:
                    dur = 2.0 * length / (v1 + v2)
                    acc = (v2 * v2 - v1 * v1) / (2.0 * length)
                    atoms.append(self._atom(t, t + dur, s_ph, v1, acc, pc, al))
                    t += dur
                s_ph += length
        self.t_end = t
        if pieces:
            atoms.append(self._atom(t, t, s, 0.0, 0.0, pieces[-1], alt[-1]))
        else:
            atoms.append((t, t, 0.0, 0.0, 0.0, 0, s0.x, s0.y, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0,
                          0.0, s0.d, 0.0, 0.0))
        self._atoms = atoms
        self._ta = [a[0] for a in atoms]
        self._sa = [a[2] for a in atoms]
        self._ivals = ivals
        p, v, _ = self._eval(atoms[0], 0.0)
        self._p_start, self._v_start = p, v

        # 7. Passages and segments.
        self.passages: list[tuple[float, int]] = [(self._time_at(x), q) for x, q in passes]
        self._pass_t = [tp for tp, _ in self.passages]
        self._segments = []
        for pc, vmax in zip(pieces, v_max, strict=True):
            self._segments.append(Segment(
                kind=pc.label, seq=pc.seq, t_start=self._time_at(pc.s0),
                t_end=self._time_at(pc.s0 + pc.L), s_start=pc.s0, s_end=pc.s0 + pc.L,
                p_start=self._point(pc.s0), p_end=self._point(pc.s0 + pc.L), heading=pc.chi,
                radius=pc.rho, turn=int(pc.sigma),
                centre=(np.array([pc.x0 + pc.rho * pc.nx, pc.y0 + pc.rho * pc.ny])
                        if pc.arc else None), v_max=vmax))
        last = self._seq_at_end()
        self._segments.append(Segment(
            kind="hold", seq=last, t_start=self.t_end, t_end=math.inf, s_start=s, s_end=s,
            p_start=self._eval(atoms[-1], 0.0)[0], p_end=self._eval(atoms[-1], 0.0)[0],
            heading=0.0, radius=0.0, turn=0, centre=None, v_max=0.0))

    def _altitude(self, knots):
        """Pieces (s_from, s_ref, d_ref, slope, q): d = d_ref + slope w + q w^2, w = s - s_ref."""
        n = len(knots)
        slopes = []
        for j in range(n - 1):
            ds = knots[j + 1][0] - knots[j][0]
            slopes.append((knots[j + 1][1] - knots[j][1]) / ds if ds > 1e-12 else 0.0)
        w = [0.0] * n
        for j in range(1, n - 1):
            sj, _, ok, v = knots[j]
            dk = slopes[j] - slopes[j - 1]
            if ok and dk != 0.0:
                w[j] = min(0.5 * (sj - knots[j - 1][0]), 0.5 * (knots[j + 1][0] - sj),
                           abs(dk) * v * v / (2.0 * BLEND_SHARE * self.accel_lat))
        alt = []
        for j in range(n):
            sj, dj = knots[j][0], knots[j][1]
            if w[j] > 0.0:
                k1, k2 = slopes[j - 1], slopes[j]
                alt.append((sj - w[j], sj - w[j], dj - k1 * w[j], k1, (k2 - k1) / (4.0 * w[j])))
            if j < n - 1:
                alt.append((sj + w[j], sj, dj, slopes[j], 0.0))
            else:
                alt.append((sj, sj, dj, 0.0, 0.0))
        return alt

    @staticmethod
    def _atom(ta, tb, sa, v, acc, pc, al):
        return (ta, tb, sa, v, acc, 1 if pc.arc else 0, pc.x0, pc.y0, pc.tx, pc.ty, pc.nx,
                pc.ny, pc.rho if pc.arc else 1.0, pc.s0, al[1], al[2], al[3], al[4])

    def _time_at(self, s: float) -> float:
        """When the reference passes path length s."""
        i = max(0, bisect_right(self._sa, s) - 1)
        ta, tb, sa, v, acc = self._atoms[i][:5]
        ds = s - sa
        if ds <= 0.0:
            return ta
        den = v + math.sqrt(max(v * v + 2.0 * acc * ds, 0.0))
        return ta + (min(2.0 * ds / den, tb - ta) if den > 0.0 else tb - ta)

    def _point(self, s: float) -> np.ndarray:
        """Position at path length s."""
        i = max(0, bisect_right(self._sa, s) - 1)
        a = self._atoms[i]
        # Re-evaluate the atom's formula at speed 0 after moving its origin to s.
        return self._eval((a[0], a[1], s) + (0.0, 0.0) + a[5:], 0.0)[0]

    def _seq_at_end(self) -> int:
        return self._nav_seqs[-1] if self._nav_seqs else self._idle_seq

    # -- evaluation ---------------------------------------------------------------------------

    @staticmethod
    def _eval(atom, tau):
        (_, _, sa, v0, acc, kind, x0, y0, tx, ty, nx, ny, rho, sg, sr, dr, k, q) = atom
        v = v0 + acc * tau
        s = sa + tau * (v0 + 0.5 * acc * tau)
        u = s - sg
        if kind:
            phi = u / rho
            c, sn = math.cos(phi), math.sin(phi)
            h = math.sin(0.5 * phi)
            om = 2.0 * h * h
            px, py = x0 + rho * (sn * tx + om * nx), y0 + rho * (sn * ty + om * ny)
            cx, cy = c * tx + sn * nx, c * ty + sn * ny          # unit tangent
            kx, ky = c * nx - sn * tx, c * ny - sn * ty          # unit normal (inward)
            cen = v * v / rho
            vx, vy = v * cx, v * cy
            ax, ay = acc * cx + cen * kx, acc * cy + cen * ky
        else:
            px, py = x0 + u * tx, y0 + u * ty
            vx, vy = v * tx, v * ty
            ax, ay = acc * tx, acc * ty
        w = s - sr
        slope = k + 2.0 * q * w
        return (np.array((px, py, dr + w * (k + q * w))),
                np.array((vx, vy, slope * v)),
                np.array((ax, ay, 2.0 * q * v * v + slope * acc)))

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (m), velocity (m/s) and acceleration (m/s^2) in NED at time t (finite)."""
        if t < self.t0:
            dt = t - self.t0
            v = self._v_start
            return self._p_start + dt * v, v.copy(), np.zeros(3)
        i = bisect_right(self._ta, t) - 1
        a = self._atoms[i]
        return self._eval(a, (t if t < a[1] else a[1]) - a[0])

    def current(self, t) -> int:
        """Seq of the mission item being flown to at time t (the last nav item once done)."""
        if not self._nav_seqs:
            return self._idle_seq
        k = bisect_right(self._pass_t, t)
        return self._nav_seqs[min(k, len(self._nav_seqs) - 1)]

    def segments(self) -> list[Segment]:
        """The path's pieces in order, ending with the hold (see :class:`Segment`)."""
        return list(self._segments)
