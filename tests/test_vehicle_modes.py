"""The vehicle's state machine in process: arming, modes, the references they fly."""

from __future__ import annotations

import math

import numpy as np

from airship.physics import frames
from airship.mission import geodesy as geo
from airship.mission import wpl as mf
from airship.physics import vehicle as V
from airship.mission.items import item_at
from autopilot.control.core import Measurement
from autopilot.flight.vehicle import AUTO, HOLD, MANUAL, Say, Severity, Vehicle
from params import table

HOME = geo.Home(0.0, 0.0, 0.0)


def measurement(t=0.0, p=(0.0, 0.0, -20000.0), yaw=0.0, speed=18.0) -> Measurement:
    return Measurement(t=t, p_n=np.array(p), q=np.array(frames.quat_from_euler(0.0, 0.0, yaw)),
                       v_b=np.array([speed, 0.0, 0.0]), w_b=np.zeros(3), airspeed=speed,
                       alpha=0.0, beta=0.0)


def vehicle(**kw) -> Vehicle:
    return Vehicle(V.PAPER_DT, table.load_set("do-bsmc2"), **kw)


def test_arming_needs_data_and_disarmed_rests():
    v = vehicle()
    assert v.arm() == (False, "PreArm: no sensor data from the SITL", ())
    assert not v.step(measurement()).cmd.any()  # disarmed: no thrust, surfaces centred
    out = v.arm()
    assert out.ok and v.armed and out.said == (Say(Severity.INFO, "Armed in HOLD"),)
    assert v.arm() == (True, "already armed", ())
    assert v.set_mode(AUTO) == (False, "AUTO refused: no mission loaded", ())
    assert not v.set_mode(0).ok and not v.set_mode(42).ok
    assert v.set_mode(MANUAL) == (True, "MANUAL", (Say(Severity.INFO, "Mode MANUAL"),))
    v.set_manual(0.0, 500.0, 0.0)
    cmd = v.step(measurement(0.01)).cmd
    assert cmd[0] == cmd[1] == 0.5 * V.PAPER_DT.thrust_max
    assert v.disarm().said == (Say(Severity.INFO, "Disarmed"),) and v.disarm().said == ()


def test_a_new_simulation_disarms_and_the_failsafe_says_when_it_changes():
    v = vehicle(arm_at_first_data=True)
    tick = v.step(measurement())
    assert v.armed and tick.said == (Say(Severity.INFO, "Armed in HOLD"),)
    said = v.new_simulation(0.0)
    assert not v.armed and [s.severity for s in said] == [Severity.INFO, Severity.WARNING]
    assert v.set_failsafe(True, "quiet") == (Say(Severity.CRITICAL, "quiet"),)
    assert v.set_failsafe(True, "still quiet") == ()
    assert v.set_failsafe(False, "back") == (Say(Severity.NOTICE, "back"),)


def test_the_severities_are_mavlinks():
    from airship.io import mavlink as mav

    for s in Severity:
        assert s == getattr(mav.dialect, "MAV_SEVERITY_" + s.name)


def test_hold_circles_through_the_present_position_along_the_course():
    v = vehicle()
    v.step(measurement())
    v.arm()
    yaw = math.radians(30.0)
    v.step(measurement(5.0, p=(100.0, 200.0, -20010.0), yaw=yaw, speed=20.0))
    ref = v.reference
    r = table.defaults()["MIS_HOLD_RADIUS"]
    p0, v0, _ = ref.sample(5.0)
    assert np.linalg.norm(p0 - [100.0, 200.0, -20010.0]) < 0.1
    # Tangent to the course (within 0.02 rad: the centre travels as degE7, about 1 cm, and
    # the reference joins the circle from where the point lies against it).
    assert abs(math.atan2(v0[1], v0[0]) - yaw) < 0.02
    ps = np.array([ref.sample(5.0 + k * 10.0)[0] for k in range(100)])
    centre = np.array([100.0 - r * math.sin(yaw), 200.0 + r * math.cos(yaw)])
    radial = np.linalg.norm(ps[:, :2] - centre, axis=1)
    assert np.all(np.abs(radial - r) < 0.5) and np.all(np.abs(ps[:, 2] + 20010.0) < 1e-6)
    speeds = [np.linalg.norm(ref.sample(5.0 + k * 10.0)[1]) for k in range(50, 100)]
    assert np.allclose(speeds, table.defaults()["MIS_SPEED"], atol=1e-6)  # never at rest


def test_a_mission_ends_circling_at_speed_and_reports_only_its_own_items():
    items = [item_at([0.0, 0.0, -20000.0], HOME), item_at([3000.0, 0.0, -20000.0], HOME),
             item_at([3000.0, 3000.0, -20000.0], HOME)]
    v = vehicle()
    v.set_mission(items)
    v.step(measurement())
    assert v.set_mode(AUTO).ok and v.arm().ok
    reached = []
    for k in range(3):
        reached += v.step(measurement(0.01 * k)).reached
    ref = v.reference
    t_last = max(t for t, seq in ref.passages if seq == 2)
    for t in np.linspace(t_last, t_last + 2000.0, 50):
        assert np.linalg.norm(ref.sample(t)[1]) > 19.0  # no braking to rest at the end
    # Flown on to past the last item: each item is reached once, in order, and the end
    # orbit's is not reported.
    reached += v.step(measurement(t_last + 3000.0)).reached
    assert reached == [0, 1, 2] and v.mission_current == 2


def test_the_loiter_form_ends_on_its_own_circle():
    items = mf.helix_mission(HOME, form="loiter", turns=0.5)
    v = vehicle()
    v.set_mission(items)
    v.step(measurement())
    v.set_mode(AUTO)
    v.arm()
    v.step(measurement())
    ref = v.reference
    loiter = items[-1]
    centre = loiter.ned(HOME)
    t_end_turns = max(t for t, seq in ref.passages if seq == len(items) - 1)
    for t in np.linspace(t_end_turns + 10.0, t_end_turns + 3000.0, 40):
        p, vel, _ = ref.sample(t)
        assert abs(np.linalg.norm(p[:2] - centre[:2]) - loiter.param3) < 1.0
        assert abs(p[2] - centre[2]) < 1e-6 and np.linalg.norm(vel) > 19.0


def test_mode_names_and_numbers_are_blimps():
    from autopilot.flight.vehicle import MODES

    assert MODES == {0: "LAND", 1: "MANUAL", 2: "VELOCITY", 3: "LOITER", 4: "RTL", 5: "AUTO",
                     6: "HOLD"}
    assert (MANUAL, AUTO, HOLD) == (1, 5, 6)
