"""The reference each flight mode flies (docs/spec/guidance.md): AUTO the mission from where
the vehicle is, ending on a station-keeping circle; HOLD a circle through the present
position. Pure: no clock, no sockets.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from airship.mission import items as msn
from airship.mission.geodesy import Home
from autopilot.control.reference import MissionReference

# Station keeping. An airship this size has no control authority at rest (the surfaces need
# airspeed; the in-process check braked to rest, stalled at 2 m/s and drifted off at 15 m/s), so
# it keeps station as a fixed-wing aircraft does: circling at speed, on a circle of
# MIS_HOLD_RADIUS (the helix's 955 m by default, which it flies well).

ORBIT_TURNS = 1000.0
"""Turns of a station-keeping circle: about 80 h at 20 m/s, for ever for a flight."""


def home_of(params: dict) -> Home:
    """The geodetic origin of the NED frame from the HOME_* parameters."""
    return Home(params["HOME_LAT"], params["HOME_LON"], params["HOME_ALT"])


def orbit_item(params: dict, p_on, course: float, alt_ned: float) -> msn.MissionItem:
    """A loiter item whose circle of MIS_HOLD_RADIUS passes through ``p_on`` (NED) tangent to
    ``course`` (rad), turning right, at the height ``alt_ned`` (NED down)."""
    r = params["MIS_HOLD_RADIUS"]
    centre = [p_on[0] - r * math.sin(course), p_on[1] + r * math.cos(course), alt_ned]
    return msn.item_at(centre, home_of(params), command=msn.NAV_LOITER_TURNS,
                       param1=ORBIT_TURNS, param3=r)


def end_orbit(params: dict, nav: list[msn.MissionItem], p0) -> msn.MissionItem:
    """Where the mission's position items ``nav`` end: the last loiter's circle again, or a
    circle through the last waypoint along the course that arrives there."""
    home = home_of(params)
    last = nav[-1]
    if last.command == msn.NAV_LOITER_TURNS:
        return replace(last, param1=ORBIT_TURNS)
    before = nav[-2].ned(home) if len(nav) > 1 else np.asarray(p0, dtype=float)
    end = last.ned(home)
    d = end - before
    course = math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1.0 else 0.0
    return orbit_item(params, end, course, end[2])


def _reference(params: dict, items, t0: float, p0, v0, start_seq: int = 0) -> MissionReference:
    """The reference through ``items`` with the MIS_* speed and acceleration bounds."""
    p = params
    return MissionReference(items, home_of(p), t0, p0, v0, speed=p["MIS_SPEED"],
                            accel_lat=p["MIS_ACC_LAT"], accel_lon=p["MIS_ACC_LON"],
                            climb_max=p["MIS_CLIMB_MAX"], start_seq=start_seq)


def hold_reference(params: dict, t: float, p_n, v_n, yaw: float) -> MissionReference:
    """HOLD: a circle through the present position ``p_n`` along the present course (of the
    velocity ``v_n``, NED; the heading ``yaw`` when hardly moving), from time ``t``."""
    course = math.atan2(v_n[1], v_n[0]) if math.hypot(v_n[0], v_n[1]) > 0.5 else yaw
    orbit = orbit_item(params, p_n, course, float(p_n[2]))
    return _reference(params, [orbit], t, p_n, v_n)


def _on_circle(item: msn.MissionItem, centre, p0, within: float):
    """For a loiter item whose circle passes within ``within`` (m, horizontally) of ``p0``,
    the point of the circle nearest ``p0`` at ``p0``'s altitude; else None."""
    if item.command != msn.NAV_LOITER_TURNS:
        return None
    off = np.asarray(p0[:2], dtype=float) - centre[:2]
    d, r = float(np.linalg.norm(off)), abs(float(item.param3))
    if not (d > 0.0 and abs(d - r) < within):
        return None
    return np.array([centre[0] + off[0] * r / d, centre[1] + off[1] * r / d, float(p0[2])])


def auto_reference(params: dict, mission: list[msn.MissionItem], current: int, t: float, p_n,
                   v_n) -> MissionReference | None:
    """AUTO: the mission from item ``current`` on, flown from the present position ``p_n``
    and velocity ``v_n`` (NED) from time ``t``, ending on a station-keeping circle; None when
    no position item is left. ValueError when the mission cannot be flown."""
    home = home_of(params)
    p0 = np.array(p_n, dtype=float)
    nav = [it for it in mission[current:] if it.is_nav]
    if not nav:  # cleared, or current past the last position item
        return None
    first = nav[0]
    target = first.ned(home)
    near = _on_circle(first, target, p0, params["MIS_JOIN_DIST"])
    if near is not None or np.linalg.norm(target - p0) < params["MIS_JOIN_DIST"]:
        # Close to the first item (for a loiter, to its circle): the reference starts on it
        # at the mission speed and the vehicle joins it, as the paper's helix starts 64 m
        # from the airship at V_h; an approach leg that short would force the reference
        # through a corner far slower than the hull can fly (resumed just inside a loiter's
        # circle, it stopped and took 400 s to regain the speed the airship flew on at).
        p0 = target if near is None else near
        v_n = np.array([params["MIS_SPEED"], 0.0, 0.0])  # only its magnitude is used
    return _reference(params, list(mission) + [end_orbit(params, nav, p0)], t, p0, v_n,
                      start_seq=current)
