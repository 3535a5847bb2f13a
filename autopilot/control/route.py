"""The route of a mission: its stations and links, with the corners' fillets, in the
horizontal plane (the geometry of :class:`autopilot.control.reference.MissionReference`; its
docstring states the semantics).

A route is a list of stations (points the path passes: waypoints, tangent points, stops) and
the links between them (straight legs, or arcs on a loiter circle); :func:`fillets` sizes each
corner's circular fillet, the largest whose tangent length fits within half of each adjacent
leg; :func:`lay_out` turns the route into horizontal pieces along the path length with the
altitude knots, passages and stops that the reference's timing is built on.
"""

from __future__ import annotations

import math
from typing import NamedTuple

MERGE_DIST = 1.0
"""A waypoint this close (m, 3-D) to the previous waypoint or p0 is reached there."""
ON_CIRCLE = 5.0
"""A point this close (m) to a loiter circle counts as on it (see the module docstring)."""
NUDGE = 0.05
"""How far outside a loiter circle (m) a point on it is moved so that its tangent exists."""
REVERSAL = math.pi - 1e-3
"""Corners turning more than this (rad) are stops, not fillets."""
STRAIGHT = 1e-9
"""Corners turning less than this (rad) are straight."""
_TINY = 1e-9
TWO_PI = 2.0 * math.pi


def arc_point(x0, y0, chi, sigma, r, phi):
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


class Station:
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


class Link:
    __slots__ = ("arc", "steep", "seq", "v", "label", "chi", "sigma", "r", "angle")

    def __init__(self, arc, steep, seq, v, label, chi=0.0, sigma=0.0, r=0.0, angle=0.0):
        self.arc, self.steep, self.seq, self.v, self.label = arc, steep, seq, v, label
        self.chi, self.sigma, self.r, self.angle = chi, sigma, r, angle


class Route:
    def __init__(self, p0):
        self.st = [Station(p0[0], p0[1], p0[2], knot=True)]
        self.links: list[Link] = []
        self.loiter = None          # (cx, cy, r, sigma) while the route ends on a circle

    def _line(self, seq, v, steep=False):
        self.links.append(Link(False, steep, seq, v, "line"))

    def _arc(self, chi, sigma, r, angle, seq, v, label):
        a = self.st[-1]
        self.links.append(Link(True, False, seq, v, label, chi, sigma, r, angle))
        x, y, _ = arc_point(a.x, a.y, chi, sigma, r, angle)
        st = Station(x, y, fixed=True)
        self.st.append(st)
        return st

    def add_wp(self, seq, p, v):
        x, y, d = p
        if self.loiter is not None:
            x, y = self._leave_loiter(x, y, seq, v)
            self._line(seq, v)
            self.st.append(Station(x, y, d, knot=True, passes=[seq], corner=True, fixed=True))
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
        self.st.append(Station(x, y, d, knot=True, passes=[seq], corner=not steep, stop=steep))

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
                    self.st.append(Station(tx, ty, fixed=True))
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
                self.st.append(Station(tx, ty, fixed=True))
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
            self.st.append(Station(cx + r * ux, cy + r * uy, stop=True, fixed=True))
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
            end.x, end.y, _ = arc_point(a.x, a.y, link.chi, link.sigma, link.r, link.angle)
        elif e > 1e-12:
            end = self._arc(chi_x, link.sigma, link.r, e, seq, v, "exit")
        end.stop = stop

    def finish(self):
        last = self.st[-1]
        last.stop, last.corner = True, False


def fillets(st, links):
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


class Knot(NamedTuple):
    """A point of the altitude profile: path length, altitude (down), whether a slope change
    there may be blended, and the speed near it."""

    s: float
    d: float
    blend: bool
    v_near: float


class Piece:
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


def lay_out(route: Route):
    """2. The horizontal pieces along the path length s, with the altitude knots, the
    passages (s, seq) and the stops: ``(pieces, knots, passes, stops, s_total)``."""
    st, links = route.st, route.links
    dirs = fillets(st, links)
    pieces: list[Piece] = []
    s = 0.0

    def arc(x0, y0, chi, sg, r, ang, seq, v, label):
        pieces.append(Piece(True, x0, y0, chi, sg, r, s, r * ang, seq, v, label))
        return s + r * ang

    s0 = st[0]
    knots = [Knot(0.0, s0.d, False, 0.0)]
    passes = [(0.0, q) for q in s0.passes]
    stops = [0.0] if s0.stop else []
    for i, ln in enumerate(links):
        a, b = st[i], st[i + 1]
        if ln.arc:
            s = arc(a.x, a.y, ln.chi, ln.sigma, ln.r, ln.angle, ln.seq, ln.v, ln.label)
        elif ln.steep:
            dx, dy, dd = b.x - a.x, b.y - a.y, b.d - a.d
            L3 = math.sqrt(dx * dx + dy * dy + dd * dd)
            pieces.append(Piece(False, a.x, a.y, dx / L3, dy / L3, 0.0, s, L3, ln.seq, ln.v,
                                 "line", h=math.hypot(dx, dy) / L3))
            s += L3
        elif dirs[i] is not None:
            ux, uy, L = dirs[i]
            length = L - a.fl - b.fl
            if length > 1e-12:
                pieces.append(Piece(False, a.x + a.fl * ux, a.y + a.fl * uy, ux, uy, 0.0, s,
                                     length, ln.seq, ln.v, "line"))
                s += length
        s_b = s
        if b.fillet is not None:
            chi, sg, rho, th = b.fillet
            ux, uy, _ = dirs[i]
            x0, y0 = b.x - b.fl * ux, b.y - b.fl * uy
            s = s_b = arc(x0, y0, chi, sg, rho, 0.5 * th, ln.seq, ln.v, "fillet")
            xm, ym, chim = arc_point(x0, y0, chi, sg, rho, 0.5 * th)
            nxt = links[i + 1]
            s = arc(xm, ym, chim, sg, rho, 0.5 * th, nxt.seq, nxt.v, "fillet")
        if b.knot:
            v_near = max(ln.v, links[i + 1].v if i + 1 < len(links) else 0.0)
            knots.append(Knot(s_b, b.d, not b.stop, v_near))
        passes += [(s_b, q) for q in b.passes]
        if b.stop:
            stops.append(s_b)
    return pieces, knots, passes, stops, s
