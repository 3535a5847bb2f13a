"""Mission reference: a smooth, time-parameterised xi_r(t) flown from a waypoint mission.

:class:`MissionReference` turns a mission (a list of :class:`airship.mission.items.MissionItem`)
into the interface of the paper's helix (:class:`airship.mission.trajectory.Helix`, eq. 66):
``sample(t) -> (3, 3)`` position, velocity, acceleration, NED, SI; the guider follows it
unchanged. Pure: everything is precomputed in the constructor, ``sample`` is a bisection plus
a few lines of scalar arithmetic. The geometry is :mod:`autopilot.control.route`.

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
from typing import NamedTuple

import numpy as np

from airship.mission import items as msn
from airship.mission.geodesy import Home
from autopilot.control.atoms import Atom, eval_atom, sample_atoms
from autopilot.control.atoms import table as atoms_table
from autopilot.control.route import Knot, Piece, Route, lay_out

BLEND_SHARE = 0.25
"""Altitude blends are sized for a vertical acceleration of this share of accel_lat."""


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


class _Blend(NamedTuple):
    """One piece of the altitude profile from ``s_from`` on: d = d_ref + slope w + q w^2 with
    w = s - s_ref (m, down)."""

    s_from: float
    s_ref: float
    d_ref: float
    slope: float
    q: float


class _Interval(NamedTuple):
    """[sa, sb] of path length on which the piece, the altitude blend and the speed cap are
    each one formula, with the path acceleration allowed there."""

    sa: float
    sb: float
    piece: Piece
    blend: _Blend
    cap: float
    alpha: float


def _atom(ta, tb, sa, v, acc, pc, al: _Blend) -> Atom:
    return Atom(ta, tb, sa, v, acc, pc.arc, pc.x0, pc.y0, pc.tx, pc.ty, pc.nx, pc.ny,
                 pc.rho if pc.arc else 1.0, pc.s0, al.s_ref, al.d_ref, al.slope, al.q)


class MissionReference:
    """Smooth reference xi_r(t) from a mission; see the module docstring for the semantics.

    ``sample(t) -> (3, 3)`` position, velocity, acceleration (NED m, m/s, m/s^2), like
    :class:`airship.mission.trajectory.Helix`.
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
        route = Route([float(c) for c in p0])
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

    def _build(self, route: Route, v_start: float):
        pieces, knots, passes, stops, s = lay_out(route)
        self._pieces = pieces
        self._s_total = s
        # 3. Altitude (down, m) as a function of s: linear between knots, parabolic blends.
        alt = self._altitude(knots)
        self._alt = alt
        self._alt_s = [a.s_from for a in alt]
        b, ivals, v_max = self._intervals(pieces, alt, v_start, s)
        vb = self._speeds(b, ivals, v_start, stops)
        atoms = self._stamp(ivals, vb)
        if pieces:
            atoms.append(_atom(self.t_end, self.t_end, s, 0.0, 0.0, pieces[-1], alt[-1]))
        else:
            s0 = route.st[0]
            atoms.append(Atom(self.t_end, self.t_end, 0.0, 0.0, 0.0, False, s0.x, s0.y, 0.0,
                               0.0, 0.0, 0.0, 1.0, 0.0, 0.0, s0.d, 0.0, 0.0))
        self._atoms = atoms
        self._ta = [a.ta for a in atoms]
        self._rows, self._ta_rows = atoms_table(atoms), np.array(self._ta)
        self._sa = [a.sa for a in atoms]
        self._ivals = ivals
        p, v, _ = self._eval(atoms[0], 0.0)
        self._p_start, self._v_start = p, v
        # 7. Passages and segments.
        self.passages: list[tuple[float, int]] = [(self._time_at(x), q) for x, q in passes]
        self._pass_t = [tp for tp, _ in self.passages]
        self._segments = self._make_segments(pieces, v_max, s)

    def _intervals(self, pieces, alt, v_start, s):
        """4. The breakpoints of s and the intervals between them on which geometry, altitude
        and speed target are each one formula, with their speed cap and acceleration."""
        windows = []          # (from, to, allowed speed): decelerations start at the change
        if pieces:
            prev = v_start
            for pc in pieces:
                if pc.v < prev:
                    windows.append((pc.s0, pc.s0 + (prev * prev - pc.v * pc.v)
                                    / (2.0 * self.accel_lon), prev))
                prev = pc.v
        bps = sorted({0.0, s} | {pc.s0 for pc in pieces}
                     | {a.s_from for a in alt if 0.0 < a.s_from < s}
                     | {w[1] for w in windows if w[1] < s})
        b = [bps[0]]
        for x in bps[1:]:
            if x - b[-1] > 1e-9:
                b.append(x)
        if len(b) > 1 and s - b[-1] <= 1e-9:
            b[-1] = s
        piece_s = [pc.s0 for pc in pieces]
        ivals = []
        v_max = [0.0] * len(pieces)
        for j in range(len(b) - 1):
            sa, sb = b[j], b[j + 1]
            mid = 0.5 * (sa + sb)
            ip = max(0, bisect_right(piece_s, mid) - 1)
            pc = pieces[ip]
            al = alt[max(0, bisect_right(self._alt_s, mid) - 1)]
            allow = max([w[2] for w in windows if w[0] <= mid < w[1]], default=0.0)
            cap, alpha = self._cap(pc, al, sa, sb, allow)
            v_max[ip] = max(v_max[ip], cap)
            ivals.append(_Interval(sa, sb, pc, al, cap, alpha))
        return b, ivals, v_max

    def _cap(self, pc, al, sa, sb, allow):
        """The speed cap on [sa, sb] of piece ``pc`` and blend ``al`` (climb, curvature and
        the speed targets) and the path acceleration there."""
        dmax = max(abs(al.slope + 2.0 * al.q * (sa - al.s_ref)),
                   abs(al.slope + 2.0 * al.q * (sb - al.s_ref)))
        cap = max(pc.v, allow) / pc.h if pc.h > 0.0 else math.inf
        if dmax > 0.0:
            cap = min(cap, self.climb_max / dmax)
        curv = math.hypot(1.0 / pc.rho if pc.arc else 0.0, 2.0 * al.q)
        if curv > 0.0:
            cap = min(cap, math.sqrt(self.accel_lat / curv))
        return cap, self.accel_lon / math.sqrt(pc.h * pc.h + dmax * dmax)

    @staticmethod
    def _speeds(b, ivals, v_start, stops):
        """5. Speed at each breakpoint: the largest under the caps with |dV/dt| <= alpha,
        zero at stops."""
        m = len(b)
        ub = [0.0] * m
        if ivals:
            ub[0] = min(v_start, ivals[0].cap)
            for j in range(1, m - 1):
                ub[j] = min(ivals[j - 1].cap, ivals[j].cap)
        for x in stops:
            j = bisect_right(b, x + 1e-6) - 1
            if j >= 0 and abs(b[j] - x) <= 1e-6:
                ub[j] = 0.0
        vb = ub[:]
        for j in range(1, m):
            iv = ivals[j - 1]
            vb[j] = min(vb[j], math.sqrt(vb[j - 1] ** 2 + 2.0 * iv.alpha * (iv.sb - iv.sa)))
        for j in range(m - 2, -1, -1):
            iv = ivals[j]
            vb[j] = min(vb[j], math.sqrt(vb[j + 1] ** 2 + 2.0 * iv.alpha * (iv.sb - iv.sa)))
        return vb

    def _stamp(self, ivals, vb):
        """6. Atoms: constant-acceleration phases in one interval, stamped with time; sets
        :attr:`t_end`."""
        atoms = []
        t = self.t0
        for j, iv in enumerate(ivals):
            va, vz, cap, alpha = vb[j], vb[j + 1], iv.cap, iv.alpha
            L = iv.sb - iv.sa
            x1 = (cap * cap - va * va) / (2.0 * alpha)
            x2 = (cap * cap - vz * vz) / (2.0 * alpha)
            if x1 + x2 <= L:
                phases = ((x1, va, cap), (L - x1 - x2, cap, cap), (x2, cap, vz))
            else:
                x = min(L, max(0.0, (vz * vz - va * va + 2.0 * alpha * L) / (4.0 * alpha)))
                vp = math.sqrt(max(va * va + 2.0 * alpha * x, 0.0))
                phases = ((x, va, vp), (L - x, vp, vz))
            s_ph = iv.sa
            for length, v1, v2 in phases:
                if length > 1e-12 and v1 + v2 > 0.0:
                    dur = 2.0 * length / (v1 + v2)
                    acc = (v2 * v2 - v1 * v1) / (2.0 * length)
                    atoms.append(_atom(t, t + dur, s_ph, v1, acc, iv.piece, iv.blend))
                    t += dur
                s_ph += length
        self.t_end = t
        return atoms

    def _make_segments(self, pieces, v_max, s) -> list[Segment]:
        segments = []
        for pc, vmax in zip(pieces, v_max, strict=True):
            segments.append(Segment(
                kind=pc.label, seq=pc.seq, t_start=self._time_at(pc.s0),
                t_end=self._time_at(pc.s0 + pc.L), s_start=pc.s0, s_end=pc.s0 + pc.L,
                p_start=self._point(pc.s0), p_end=self._point(pc.s0 + pc.L), heading=pc.chi,
                radius=pc.rho, turn=int(pc.sigma),
                centre=(np.array([pc.x0 + pc.rho * pc.nx, pc.y0 + pc.rho * pc.ny])
                        if pc.arc else None), v_max=vmax))
        end = self._eval(self._atoms[-1], 0.0)[0]
        segments.append(Segment(
            kind="hold", seq=self._seq_at_end(), t_start=self.t_end, t_end=math.inf,
            s_start=s, s_end=s, p_start=end, p_end=end, heading=0.0, radius=0.0, turn=0,
            centre=None, v_max=0.0))
        return segments

    def _altitude(self, knots: list[Knot]) -> list[_Blend]:
        """The altitude profile: linear between the knots, with parabolic blends around the
        slope changes."""
        n = len(knots)
        slopes = []
        for j in range(n - 1):
            ds = knots[j + 1].s - knots[j].s
            slopes.append((knots[j + 1].d - knots[j].d) / ds if ds > 1e-12 else 0.0)
        w = [0.0] * n
        for j in range(1, n - 1):
            k = knots[j]
            dk = slopes[j] - slopes[j - 1]
            if k.blend and dk != 0.0:
                w[j] = min(0.5 * (k.s - knots[j - 1].s), 0.5 * (knots[j + 1].s - k.s),
                           abs(dk) * k.v_near * k.v_near / (2.0 * BLEND_SHARE * self.accel_lat))
        alt = []
        for j in range(n):
            sj, dj = knots[j].s, knots[j].d
            if w[j] > 0.0:
                k1, k2 = slopes[j - 1], slopes[j]
                alt.append(_Blend(sj - w[j], sj - w[j], dj - k1 * w[j], k1,
                                  (k2 - k1) / (4.0 * w[j])))
            if j < n - 1:
                alt.append(_Blend(sj + w[j], sj, dj, slopes[j], 0.0))
            else:
                alt.append(_Blend(sj, sj, dj, 0.0, 0.0))
        return alt

    def _time_at(self, s: float) -> float:
        """When the reference passes path length s."""
        i = max(0, bisect_right(self._sa, s) - 1)
        a = self._atoms[i]
        ta, tb, sa, v, acc = a.ta, a.tb, a.sa, a.v0, a.acc
        ds = s - sa
        if ds <= 0.0:
            return ta
        den = v + math.sqrt(max(v * v + 2.0 * acc * ds, 0.0))
        return ta + (min(2.0 * ds / den, tb - ta) if den > 0.0 else tb - ta)

    def _point(self, s: float) -> np.ndarray:
        """Position at path length s."""
        i = max(0, bisect_right(self._sa, s) - 1)
        # Re-evaluate the atom's formula at speed 0 after moving its origin to s.
        return self._eval(self._atoms[i]._replace(sa=s, v0=0.0, acc=0.0), 0.0)[0]

    def _seq_at_end(self) -> int:
        return self._nav_seqs[-1] if self._nav_seqs else self._idle_seq

    # -- evaluation ---------------------------------------------------------------------------

    @staticmethod
    def _eval(a: Atom, tau: float) -> np.ndarray:
        """(3, 3) position, velocity, acceleration a time ``tau`` into the atom."""
        return eval_atom(atoms_table([a])[0], tau)

    def sample(self, t) -> np.ndarray:
        """(3, 3): the rows position (m), velocity (m/s) and acceleration (m/s^2) in NED at
        time t (finite), as :meth:`airship.mission.trajectory.Helix.sample`."""
        if t < self.t0:
            dt = t - self.t0
            v = self._v_start
            return np.array((self._p_start + dt * v, v, (0.0, 0.0, 0.0)))
        return sample_atoms(self._rows, self._ta_rows, t)

    def current(self, t) -> int:
        """Seq of the mission item being flown to at time t (the last nav item once done)."""
        if not self._nav_seqs:
            return self._idle_seq
        k = bisect_right(self._pass_t, t)
        return self._nav_seqs[min(k, len(self._nav_seqs) - 1)]

    def segments(self) -> list[Segment]:
        """The path's pieces in order, ending with the hold (see :class:`Segment`)."""
        return list(self._segments)
