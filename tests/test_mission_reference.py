"""The mission reference: a smooth xi_r(t) from waypoints and loiters (autopilot guidance)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airship.io import mavlink as mav
from airship.mission import items as msn
from airship.mission.geodesy import Home
from airship.mission.trajectory import Helix
from autopilot.control.reference import MissionReference

HOME0 = Home(0.0, 0.0, 0.0)
HOME1 = Home(47.3, 8.5, 512.0)
LAT, LON, CLIMB = 0.5, 0.05, 2.0


def wp(p, home=HOME0):
    return msn.item_at(p, home)


def loiter(c, radius, turns, home=HOME0):
    return msn.item_at(c, home, msn.NAV_LOITER_TURNS, param1=turns, param3=radius)


def change_speed(v):
    return msn.MissionItem(command=msn.DO_CHANGE_SPEED, frame=mav.dialect.MAV_FRAME_MISSION,
                           param1=1, param2=v, param3=-1)


def grid(ref, t_a, t_b, dt):
    ts = np.arange(t_a, t_b, dt)
    out = [ref.sample(t) for t in ts]
    return ts, np.array([o[0] for o in out]), np.array([o[1] for o in out]), \
        np.array([o[2] for o in out])


def check_smooth(ref, speed=20.0, dt=0.05, lat=LAT, lon=LON, climb=CLIMB):
    """p and v continuous, the bounds respected, on a grid over the whole mission and across
    every segment boundary."""
    amax = lat + lon
    ts, p, v, a = grid(ref, ref.t0 - 10.0, ref.t_end + 20.0, dt)
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))
    assert np.linalg.norm(a, axis=1).max() <= amax + 1e-9
    assert np.hypot(v[:, 0], v[:, 1]).max() <= speed + 1e-9
    assert np.abs(v[:, 2]).max() <= climb + 1e-9
    # v is the derivative of p (trapezoid rule, error <= amax dt^2 / 4) and is Lipschitz.
    dp = np.diff(p, axis=0) - 0.5 * dt * (v[1:] + v[:-1])
    assert np.abs(dp).max() <= 0.25 * amax * dt * dt + 1e-9
    assert np.linalg.norm(np.diff(v, axis=0), axis=1).max() <= amax * dt + 1e-9
    # No jump anywhere the path changes formula.
    for seg in ref.segments():
        t = seg.t_start
        if not math.isfinite(t):
            continue
        p1, v1, _ = ref.sample(t - 1e-7)
        p2, v2, _ = ref.sample(t + 1e-7)
        assert np.linalg.norm(p2 - p1) < 1e-5 and np.linalg.norm(v2 - v1) < 1e-5, seg
    # At rest at the end, forever.
    p_end, v_end, a_end = ref.sample(ref.t_end)
    for t in (ref.t_end + 1.0, ref.t_end + 1e6):
        p1, v1, a1 = ref.sample(t)
        assert np.array_equal(p1, p_end) and not v1.any() and not a1.any()
    assert not v_end.any()
    # passages in time order, each once
    times = [tp for tp, _ in ref.passages]
    assert times == sorted(times)
    return ts, p, v, a


def speed_h(v):
    return float(math.hypot(v[0], v[1]))


# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("home", [HOME0, HOME1])
def test_straight_two_waypoints_ramps_up_cruises_and_stops(home):
    items = [wp([1000.0, 0.0, -100.0], home), wp([20000.0, 0.0, -100.0], home)]
    ref = MissionReference(items, home, 10.0, [0.0, 0.0, -100.0])
    ts, p, v, a = check_smooth(ref)
    # Ramp 0 -> 20 m/s at accel_lon: 400 s over 4000 m, the same to stop.
    assert ref.sample(10.0)[1] == pytest.approx([0.0, 0.0, 0.0])
    assert speed_h(ref.sample(210.0)[1]) == pytest.approx(10.0, abs=1e-9)
    assert speed_h(ref.sample(410.0)[1]) == pytest.approx(20.0, abs=1e-9)
    assert ref.sample(300.0)[2][0] == pytest.approx(LON)
    end = items[1].ned(home)
    assert ref.t_end == pytest.approx(10.0 + 400.0 + (20000.0 - 8000.0) / 20.0 + 400.0,
                                      abs=1e-3)
    np.testing.assert_allclose(ref.sample(ref.t_end)[0], end, atol=1e-9)
    # Straight along north at constant altitude, never beyond the end.
    assert np.abs(p[:, 1]).max() < 1e-6 and np.abs(p[:, 2] + 100.0).max() < 1e-6
    assert p[:, 0].max() <= end[0] + 1e-9
    # A collinear waypoint is reached at the point itself, while ramping: s = a t^2 / 2.
    (t1, s1), (t2, s2) = ref.passages
    assert (s1, s2) == (0, 1)
    assert t1 == pytest.approx(10.0 + math.sqrt(2.0 * items[0].ned(home)[0] / LON), abs=1e-6)
    assert t2 == ref.t_end
    assert ref.current(0.0) == 0 and ref.current(t1 - 1e-6) == 0 and ref.current(t1) == 1
    assert ref.current(ref.t_end + 100.0) == 1
    # Before t0 the reference is at rest at p0 (its start velocity is zero).
    p_b, v_b, a_b = ref.sample(-100.0)
    assert np.array_equal(p_b, [0.0, 0.0, -100.0]) and not v_b.any() and not a_b.any()


def test_start_at_speed_climbs_with_the_leg_and_coasts_before_t0():
    items = [wp([6000.0, 0.0, -400.0])]            # 300 m up over 6 km: 1 m/s at 20 m/s
    ref = MissionReference(items, HOME0, 0.0, [0.0, 0.0, -100.0], v0=[0.0, 20.0, 3.0])
    check_smooth(ref)
    p, v, a = ref.sample(0.0)
    np.testing.assert_allclose(v, [20.0, 0.0, -1.0], atol=1e-6)   # along the leg, |v0_h|
    p_b, v_b, a_b = ref.sample(-2.0)
    np.testing.assert_allclose(p_b, p - 2.0 * v, atol=1e-12)
    np.testing.assert_allclose(v_b, v)
    assert not a_b.any()
    assert ref.sample(50.0)[1][2] == pytest.approx(-1.0, abs=1e-6)
    # Decelerating over the last 4 km, still on the slope: v_z = slope * V_h; the ramp is
    # accel_lon along the path, so accel_lon / sqrt(1 + slope^2) horizontally.
    p, v, a = ref.sample(ref.t_end - 100.0)
    assert v[2] / v[0] == pytest.approx(-0.05, abs=1e-6)
    assert speed_h(v) == pytest.approx(100.0 * LON / math.hypot(1.0, 0.05), rel=1e-6)


def test_start_faster_than_the_target_ramps_down():
    items = [change_speed(10.0), wp([20000.0, 0.0, 0.0])]
    ref = MissionReference(items, HOME0, 0.0, [0.0, 0.0, 0.0], v0=[20.0, 0.0, 0.0])
    ts, p, v, a = check_smooth(ref)
    vh = np.hypot(v[:, 0], v[:, 1])
    assert vh[ts >= 0.0][0] == pytest.approx(20.0)
    assert speed_h(ref.sample(200.0)[1]) == pytest.approx(10.0)
    assert vh[(ts > 200.0) & (ts < ref.t_end - 200.0)] == pytest.approx(10.0)


def helix_polygon(h: Helix, t_total: float, step_deg: float, home: Home):
    n = int(round(t_total / abs(h.period) * 360.0 / step_deg))
    return [msn.item_at(h.sample(k * t_total / n)[0], home) for k in range(1, n + 1)]


@pytest.mark.parametrize("period", [300.0, -300.0])
def test_helix_as_a_waypoint_polygon_reproduces_the_helix(period):
    h = Helix((40.0, -50.0, -19960.0), 20.0, 1.0, period)
    items = helix_polygon(h, 600.0, 10.0, HOME1)          # two turns, a point every 10 deg
    p0, v0, _ = h.sample(0.0)
    ref = MissionReference(items, HOME1, 0.0, p0, v0)
    ts, p, v, a = check_smooth(ref)
    sign = 1.0 if period > 0 else -1.0
    centre = np.array(h.start[:2]) + sign * np.array([0.0, h.radius])
    radial = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) - h.radius
    # Past the first corner and before the last: the fillets (largest radius fitting half of
    # each leg) are the inscribed circle, R cos 5 deg, 3.63 m inside the helix.
    flying = (ts > 20.0) & (ts < ref.t_end - 20.0)
    inscribed = h.radius * (1.0 - math.cos(math.radians(5.0)))
    print(f"polygon helix: radial error {radial[flying].min():.3f} .. "
          f"{radial[flying].max():.3f} m (R(1 - cos 5 deg) = {inscribed:.3f} m)")
    assert radial[flying].min() > -inscribed - 0.01
    assert radial[flying].max() < 0.01
    assert radial[(ts > 20.0) & (ts < 150.0)] == pytest.approx(-inscribed, abs=0.01)
    # At 20 m/s and climbing ~1 m/s (0.4 % more: the inscribed circle is 0.4 % shorter).
    cruise = (ts > 20.0) & (ts < 150.0)
    assert np.hypot(v[cruise, 0], v[cruise, 1]) == pytest.approx(20.0, abs=1e-9)
    assert -v[cruise, 2] == pytest.approx(1.0 / math.cos(math.radians(5.0)), rel=1e-3)
    # Turning the right way: the course rate has the sign of the period.
    chi_dot = (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / np.maximum(v[:, 0] ** 2 + v[:, 1] ** 2,
                                                                     1e-9)
    assert np.all(np.sign(chi_dot[cruise]) == sign)
    # Every vertex is passed in order, near its own position.
    assert [q for _, q in ref.passages] == list(range(len(items)))
    for tp, q in ref.passages:
        assert np.linalg.norm(ref.sample(tp)[0] - items[q].ned(HOME1)) < inscribed + 0.01


@pytest.mark.parametrize("ppt", [3, 12, 36, 72])
@pytest.mark.parametrize("direction", [+1, -1])
def test_the_helix_mission_waypoint_form_flies_the_analytic_helix(ppt, direction):
    """``airship mission helix --form waypoints`` circumscribes the circle, so the largest-fit
    fillets are the helix itself: joined at its start at speed, the reference is eq. (66) to
    the resolution of the items (degE7, mm) from the first metre (until it brakes for the
    end, which the autopilot replaces with an orbit)."""
    from airship.mission.wpl import helix_mission

    h = Helix((40.0, -50.0, -19960.0), 20.0, 1.0, direction * 300.0)
    items = helix_mission(HOME1, turns=4, points_per_turn=ppt, direction=direction)
    ref = MissionReference(items, HOME1, 0.0, items[1].ned(HOME1), np.array([20.0, 0.0, 0.0]))
    check_smooth(ref)
    ts, p, v, a = grid(ref, 0.0, 600.0, 0.25)
    want = [h.sample(t) for t in ts]
    assert np.abs(p - [w[0] for w in want]).max() < 0.05
    assert np.abs(v - [w[1] for w in want]).max() < 0.01
    # The items' resolution (1 cm, 1 mm) leaves straight stretches of a few mm between some
    # fillets (no centripetal acceleration there) and slope changes of a few 1e-5 (altitude
    # blends a few cm long at the vertical budget): only a rare sample sees them.
    off = np.linalg.norm(a[:, :2] - [w[2][:2] for w in want], axis=1)
    assert np.mean(off > 1e-3) < 0.01 and off.max() < 20.0**2 / h.radius + 1e-9
    assert np.mean(np.abs(a[:, 2]) > 1e-3) < 0.02
    # Each vertex is reached in order at its fillet's midpoint, on the helix.
    assert [q for _, q in ref.passages] == list(range(1, len(items)))


def helix_loiter_mission(h: Helix, home: Home):
    """Waypoint at the helix start, one turn around its centre up 300 m, then on north."""
    start = np.array(h.start)
    sign = 1.0 if h.period > 0 else -1.0
    centre = start + np.array([0.0, sign * h.radius, 0.0])
    items = [msn.item_at(start, home),
             msn.item_at(centre + [0.0, 0.0, -300.0], home, msn.NAV_LOITER_TURNS, param1=1,
                         param3=sign * h.radius),
             msn.item_at(start + [5000.0, 0.0, -550.0], home)]
    # Approach on the helix's tangent, climbing at its slope, at its speed.
    return items, start + [-1000.0, 0.0, 50.0], [20.0, 0.0, -1.0]


@pytest.mark.parametrize("home", [HOME0, HOME1])
@pytest.mark.parametrize("period", [300.0, -300.0])
def test_loiter_turns_is_the_analytic_helix(home, period):
    h = Helix((40.0, -50.0, -19960.0), 20.0, 1.0, period)
    items, p0, v0 = helix_loiter_mission(h, home)
    ref = MissionReference(items, home, 5.0, p0, v0)
    check_smooth(ref)
    (lo,) = [s for s in ref.segments() if s.kind == "loiter"]
    assert lo.turn == (1 if period > 0 else -1)
    # The realised helix: the waypoint moved 5 cm out so that the tangent exists, the arc
    # starts 10 m on from it; the centre and waypoint are quantised to 1e-7 deg (1 cm).
    centre = items[1].ned(home)
    assert lo.radius == h.radius
    np.testing.assert_allclose(lo.centre, centre[:2], atol=1e-9)
    assert np.linalg.norm(lo.p_start - np.array(h.start)) < 10.5
    assert abs(lo.heading) < 0.02
    assert lo.t_end - lo.t_start == pytest.approx(300.0 - 0.49, abs=0.01)   # less the 10 m
    v_z = -(lo.p_end[2] - lo.p_start[2]) / (lo.t_end - lo.t_start)
    assert v_z == pytest.approx(1.0, abs=1e-6)
    # Eq. (66) from the arc's start, rotated to its heading: equal to rounding error.
    ana = Helix(tuple(lo.p_start), 20.0, v_z, math.copysign(2.0 * math.pi * lo.radius / 20.0,
                                                          period))
    c, s = math.cos(lo.heading), math.sin(lo.heading)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    err = np.zeros(3)
    for tau in np.linspace(1e-3, lo.t_end - lo.t_start - 1e-3, 2001):
        p, v, a = ref.sample(lo.t_start + tau)
        hp, hv, ha = ana.sample(tau)
        err = np.maximum(err, [np.abs(p - lo.p_start - rot @ (hp - lo.p_start)).max(),
                               np.abs(v - rot @ hv).max(), np.abs(a - rot @ ha).max()])
    print(f"loiter vs eq. 66: |dp| {err[0]:.2e} m, |dv| {err[1]:.2e} m/s, "
          f"|da| {err[2]:.2e} m/s^2")
    assert err[0] < 1e-6 and err[1] < 1e-8 and err[2] < 1e-8
    # Reached when the turn is complete, back at the waypoint's bearing, then off north.
    (t0, q0), (t1, q1), (t2, q2) = ref.passages
    assert (q0, q1, q2) == (0, 1, 2)
    assert t1 == pytest.approx(lo.t_end)
    np.testing.assert_allclose(ref.sample(t1)[0], items[0].ned(home) + [0.0, 0.0, -300.0],
                               atol=0.06)
    assert ref.current(t1 - 1.0) == 1 and ref.current(t1 + 1.0) == 2
    assert ref.sample(t1 + 10.0)[1] == pytest.approx([20.0, 0.0, -1.0], abs=1e-3)


def test_loiter_left_from_outside_joins_on_the_tangent_and_slows_for_a_small_circle():
    items = [loiter([0.0, 0.0, -200.0], -150.0, 2.0), wp([3000.0, 3000.0, -200.0])]
    ref = MissionReference(items, HOME0, 0.0, [-3000.0, 500.0, -200.0], v0=[20.0, 0.0, 0.0])
    ts, p, v, a = check_smooth(ref)
    (lo,) = [s for s in ref.segments() if s.kind == "loiter"]
    assert lo.turn == -1 and lo.radius == 150.0
    v_circle = math.sqrt(LAT * 150.0)                       # 8.66 m/s: 20 m/s would need 2.7 g
    assert lo.v_max == pytest.approx(v_circle)
    on = (ts > lo.t_start) & (ts < lo.t_end)
    r = np.hypot(p[on, 0], p[on, 1])
    assert r == pytest.approx(150.0, abs=1e-6)
    assert np.hypot(v[on, 0], v[on, 1]) == pytest.approx(v_circle, abs=1e-9)
    # counter-clockwise seen from above: the course decreases
    assert np.all(v[on, 0] * a[on, 1] - v[on, 1] * a[on, 0] < 0.0)
    assert lo.t_end - lo.t_start == pytest.approx(2.0 * 2.0 * math.pi * 150.0 / v_circle)
    # Joins tangentially: the segment before the arc is the straight tangent line.
    segs = ref.segments()
    k = segs.index(lo)
    assert segs[k - 1].kind == "line" and segs[k - 1].heading == pytest.approx(lo.heading)
    # Leaves on the tangent towards the waypoint (possibly after part of another turn).
    assert segs[k + 1].kind in ("exit", "line")
    line = [s for s in segs[k + 1:] if s.kind == "line"][0]
    to_wp = np.array([3000.0, 3000.0]) - line.p_start[:2]
    assert line.heading == pytest.approx(math.atan2(to_wp[1], to_wp[0]))
    assert abs(np.hypot(*line.p_start[:2]) - 150.0) < 1e-6


def test_loiter_climbing_faster_than_climb_max_slows_down():
    items = [loiter([0.0, 0.0, -1100.0], 1000.0, 1.0)]       # 1000 m up in one turn
    ref = MissionReference(items, HOME0, 0.0, [-1000.0, 0.0, -100.0])
    ts, p, v, a = check_smooth(ref)
    (lo,) = [s for s in ref.segments() if s.kind == "loiter"]
    slope = 1000.0 / (2.0 * math.pi * 1000.0)
    mid = ref.sample(0.5 * (lo.t_start + lo.t_end))[1]
    assert -mid[2] == pytest.approx(CLIMB) and speed_h(mid) == pytest.approx(CLIMB / slope)
    np.testing.assert_allclose(ref.sample(ref.t_end)[0][2], -1100.0, atol=1e-9)


def test_loiter_from_inside_goes_out_radially_stops_and_starts_from_rest():
    items = [loiter([0.0, 0.0, -100.0], 500.0, 1.0)]
    ref = MissionReference(items, HOME0, 0.0, [100.0, 0.0, -100.0])
    check_smooth(ref)
    segs = ref.segments()
    assert segs[0].kind == "line" and segs[1].kind == "loiter"
    np.testing.assert_allclose(segs[1].p_start, [500.0, 0.0, -100.0], atol=1e-9)
    assert not ref.sample(segs[1].t_start)[1].any()
    assert segs[1].heading == pytest.approx(math.pi / 2)          # clockwise: east at north
    # Last item: rest where the turn is complete.
    np.testing.assert_allclose(ref.sample(ref.t_end)[0], [500.0, 0.0, -100.0], atol=1e-6)


def test_two_loiters_follow_their_common_tangent():
    items = [loiter([0.0, 0.0, -100.0], 300.0, 1.0), loiter([0.0, 3000.0, -100.0], -300.0, 0.5)]
    ref = MissionReference(items, HOME0, 0.0, [-2000.0, 0.0, -100.0], v0=[10.0, 0.0, 0.0])
    check_smooth(ref)
    kinds = [s.kind for s in ref.segments()]
    assert kinds.count("loiter") == 2 and "exit" in kinds
    k = kinds.index("loiter", kinds.index("loiter") + 1)
    tangent = ref.segments()[k - 1]
    assert tangent.kind == "line"
    c1, c2 = items[0].ned(HOME0)[:2], items[1].ned(HOME0)[:2]
    assert np.linalg.norm(tangent.p_start[:2] - c1) == pytest.approx(300.0, abs=1e-6)
    assert np.linalg.norm(tangent.p_end[:2] - c2) == pytest.approx(300.0, abs=1e-6)


def test_do_change_speed_mid_mission_ramps_from_the_passage():
    items = [wp([5000.0, 0.0, 0.0]), change_speed(10.0), wp([20000.0, 0.0, 0.0]),
             change_speed(15.0), change_speed(-1.0), wp([40000.0, 0.0, 0.0])]
    ref = MissionReference(items, HOME0, 0.0, [0.0, 0.0, 0.0], v0=[20.0, 0.0, 0.0])
    ts, p, v, a = check_smooth(ref)
    (t0, q0), (t2, q2), (t5, q5) = ref.passages
    assert (q0, q2, q5) == (0, 2, 5)
    vh = np.hypot(v[:, 0], v[:, 1])
    assert vh[ts < t0] == pytest.approx(20.0)                   # full speed to the waypoint
    # then down to 10 m/s at accel_lon, starting there: (20 - 10) / 0.05 = 200 s
    assert speed_h(ref.sample(t0 + 100.0)[1]) == pytest.approx(15.0)
    assert ref.sample(t0 + 100.0)[2][0] == pytest.approx(-LON)
    assert vh[(ts > t0 + 200.0) & (ts < t2)] == pytest.approx(10.0)
    # up to 15 m/s from the next passage (param2 -1 changes nothing)
    assert speed_h(ref.sample(t2 + 50.0)[1]) == pytest.approx(12.5)
    assert vh[(ts > t2 + 100.0) & (ts < ref.t_end - 300.0)] == pytest.approx(15.0)
    assert np.abs(np.diff(vh) / 0.05).max() <= LON + 1e-9
    assert [ref.current(t) for t in (t0 - 1.0, t0 + 1.0, t2 + 1.0, ref.t_end + 1.0)] == \
        [0, 2, 5, 5]


def test_a_corner_too_sharp_for_the_legs_slows_down_and_a_reversal_stops():
    # 90 deg corner with a 200 m leg after it: fillet radius 200 m (tangent 200 m fits the
    # second leg, its far end being the end), 10 m/s through it.
    items = [wp([5000.0, 0.0, 0.0]), wp([5000.0, 200.0, 0.0])]
    ref = MissionReference(items, HOME0, 0.0, [0.0, 0.0, 0.0], v0=[20.0, 0.0, 0.0])
    check_smooth(ref)
    (fa, fb) = [s for s in ref.segments() if s.kind == "fillet"]
    assert fa.radius == pytest.approx(200.0, rel=1e-4)
    assert fa.v_max == pytest.approx(10.0, rel=1e-4)
    assert speed_h(ref.sample(fa.t_end)[1]) <= 10.0 + 1e-9
    # Back the way it came: rest at the turning point, then back.
    items = [wp([3000.0, 0.0, 0.0]), wp([0.0, 0.0, 0.0])]
    ref = MissionReference(items, HOME0, 0.0, [0.0, 0.0, 0.0], v0=[20.0, 0.0, 0.0])
    check_smooth(ref)
    tp = ref.passages[0][0]
    p, v, a = ref.sample(tp)
    np.testing.assert_allclose(p, items[0].ned(HOME0), atol=1e-9)
    assert np.linalg.norm(v) < 1e-12


def test_a_vertical_leg_is_flown_from_rest_to_rest_at_climb_max():
    items = [wp([2000.0, 0.0, -100.0]), wp([2000.0, 0.0, -600.0]), wp([4000.0, 0.0, -600.0])]
    ref = MissionReference(items, HOME0, 0.0, [0.0, 0.0, -100.0])
    ts, p, v, a = check_smooth(ref)
    (t1, _), (t2, _), _ = ref.passages
    assert np.linalg.norm(ref.sample(t1)[1]) < 1e-12 and np.linalg.norm(ref.sample(t2)[1]) < 1e-12
    up = (ts > t1) & (ts < t2)
    assert np.abs(p[up, :2] - items[0].ned(HOME0)[:2]).max() < 1e-9
    assert v[up, 2].min() == pytest.approx(-CLIMB)
    # 500 m at 2 m/s with 40 s ramps at the ends: 290 s
    assert t2 - t1 == pytest.approx(500.0 / CLIMB + CLIMB / LON)


def test_start_seq_skips_items_and_only_applies_the_do_items_after_it():
    items = [wp([5000.0, 0.0, 0.0]), change_speed(8.0), wp([5000.0, 5000.0, 0.0]),
             change_speed(12.0), wp([10000.0, 5000.0, 0.0])]
    ref = MissionReference(items, HOME0, 0.0, [0.0, 0.0, 0.0], start_seq=3)
    check_smooth(ref)
    assert [q for _, q in ref.passages] == [4]
    assert ref.current(0.0) == 4
    assert ref.segments()[0].v_max == pytest.approx(12.0)
    seg = ref.segments()[0]
    to = items[4].ned(HOME0)[:2]
    assert seg.heading == pytest.approx(math.atan2(to[1], to[0]))
    # start_seq on a DO item applies it; beyond the last nav item: hold.
    ref = MissionReference(items, HOME0, 0.0, [0.0, 0.0, 0.0], start_seq=1)
    assert [q for _, q in ref.passages] == [2, 4]
    assert ref.segments()[0].v_max == pytest.approx(8.0)


@pytest.mark.parametrize("items, start_seq", [([], 0), ([wp([100.0, 0.0, 0.0])], 1),
                                              ([change_speed(5.0)], 0)])
def test_no_nav_item_holds_p0(items, start_seq):
    p0 = [12.0, -7.0, -300.0]
    ref = MissionReference(items, HOME1, 42.0, p0, v0=[5.0, 0.0, 0.0], start_seq=start_seq)
    for t in (-1e3, 0.0, 42.0, 43.0, 1e9):
        p, v, a = ref.sample(t)
        np.testing.assert_array_equal(p, p0)
        assert not v.any() and not a.any()
    assert ref.passages == [] and ref.t_end == 42.0
    assert ref.current(50.0) == (min(start_seq, len(items) - 1) if items else 0)
    assert [s.kind for s in ref.segments()] == ["hold"]


def test_a_waypoint_at_p0_is_reached_at_once():
    items = [wp([0.3, 0.2, -50.0]), wp([4000.0, 0.0, -50.0])]
    ref = MissionReference(items, HOME0, 3.0, [0.0, 0.0, -50.0], v0=[20.0, 0.0, 0.0])
    check_smooth(ref)
    assert ref.passages[0] == (3.0, 0) and ref.current(3.0) == 1
    assert speed_h(ref.sample(3.0)[1]) == pytest.approx(20.0)


def test_invalid_input_raises():
    with pytest.raises(ValueError):
        MissionReference([loiter([0.0, 0.0, 0.0], 0.0, 1.0)], HOME0, 0.0, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        MissionReference([loiter([0.0, 0.0, 0.0], 100.0, 0.0)], HOME0, 0.0, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        MissionReference([], HOME0, 0.0, [0.0, 0.0, 0.0], speed=0.0)
    with pytest.raises(ValueError):
        MissionReference([], HOME0, 0.0, [0.0, math.nan, 0.0])


def test_random_missions_are_smooth_and_bounded():
    rng = np.random.default_rng(7)
    for _ in range(25):
        items = []
        for _ in range(rng.integers(1, 8)):
            c = rng.uniform(-3000.0, 3000.0, 3) * [1.0, 1.0, 0.05] - [0.0, 0.0, 300.0]
            kind = rng.uniform()
            if kind < 0.6:
                items.append(wp(c, HOME1))
            elif kind < 0.85:
                items.append(msn.item_at(c, HOME1, msn.NAV_LOITER_TURNS,
                                         param1=float(rng.uniform(0.3, 2.0)),
                                         param3=float(rng.choice([-1, 1])
                                                      * rng.uniform(50.0, 800.0))))
            else:
                items.append(change_speed(float(rng.uniform(3.0, 20.0))))
        p0 = rng.uniform(-3000.0, 3000.0, 3) * [1.0, 1.0, 0.05] - [0.0, 0.0, 300.0]
        v0 = rng.uniform(-15.0, 15.0, 3) if rng.uniform() < 0.7 else None
        ref = MissionReference(items, HOME1, float(rng.uniform(0.0, 100.0)), p0, v0)
        check_smooth(ref, speed=max(20.0, 0.0 if v0 is None else math.hypot(v0[0], v0[1])),
                     dt=0.25)
        assert len(ref.passages) == sum(it.is_nav for it in items)


@pytest.mark.parametrize("off", [-47.0, 0.0, 60.0])  # m off the circle, inward negative
def test_a_reference_resumed_near_a_loiters_circle_starts_on_it_at_the_mission_speed(off):
    """AUTO resumed at a loiter item with the airship near its circle (an autopilot restarted
    just after the helix began): the reference starts on the circle at the mission speed. It
    used to plan a 47 m leg to the circle from just inside it, stop at the corner and take
    400 s to regain the speed, 5 km ahead of the airship by the end of the flight."""
    from airship.mission import wpl
    from autopilot.control import modes
    from params import table

    p = table.validated({})
    items = wpl.helix_mission(Home(), form="loiter", turns=3)
    loiter = items[2]
    assert loiter.command == msn.NAV_LOITER_TURNS
    centre = loiter.ned(modes.home_of(p))
    r = abs(loiter.param3)
    p0 = np.array([centre[0], centre[1] - (r + off), -20000.0])
    ref = modes.auto_reference(p, items, 2, 5.5, p0, np.array([20.0, 0.0, 0.0]))
    for t in (5.5, 20.0, 50.0, 100.0, 300.0):
        pos, vel, _ = ref.sample(t)
        assert np.linalg.norm(vel) > 0.95 * p["MIS_SPEED"], (t, vel)
        assert abs(np.linalg.norm(pos[:2] - centre[:2]) - r) < 1.0, (t, pos)
    assert np.linalg.norm(ref.sample(5.5)[0] - p0) <= abs(off) + 1.0
