"""ARMING_CHECK, ArduPilot's pre-arm bitmask: 1 every check, 0 none (arming then warns), else
the checks whose bits are set; sensor data are needed whatever it says. In the vehicle, over
the ground link, and as MAVProxy's arm module reads it."""

from __future__ import annotations

import time

import numpy as np
import pytest

from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from airship.mission.items import item_at
from airship.physics import frames
from airship.physics import vehicle as V
from autopilot.control.core import Measurement
from autopilot.flight.vehicle import (ARMING_CHECK_MISSION, AUTO, CHECKS_DISABLED, HOLD,
                                      SITL_LINK_DOWN, Say, Severity, Vehicle)
from autopilot.link.gcs import GcsLink
from gcs_tools.ground.client import GroundClient
from link_serving import polled
from params import table

d = mav.dialect
HOME = geo.Home(0.0, 0.0, 0.0)
NO_MISSION = "PreArm: AUTO needs a mission"
FULL_MASK = 0b1111111111111111111111110
"""MAVProxy's mask for "all but some" (``full_arming_mask`` of ``mavproxy_arm.py``)."""


def cruising(t: float = 0.0) -> Measurement:
    return Measurement(t=t, p_n=np.array([0.0, 0.0, -20000.0]),
                       q=np.array(frames.quat_from_euler(0.0, 0.0, 0.0)),
                       v_b=np.array([18.0, 0.0, 0.0]), w_b=np.zeros(3), airspeed=18.0,
                       alpha=0.0, beta=0.0)


def in_auto_without_a_mission(v: Vehicle) -> Vehicle:
    """Measured, in AUTO, its mission cleared afterwards (MAVProxy's ``wp clear``)."""
    v.observe(cruising())
    v.set_mission([item_at([5000.0, 0.0, -20000.0], HOME)])
    assert v.set_mode(AUTO).ok
    v.set_mission([])
    return v


def vehicle(arming_check: int | None = None) -> Vehicle:
    params = table.load_set("do-bsmc2")
    if arming_check is not None:
        params["ARMING_CHECK"] = arming_check
    return Vehicle(V.PAPER_DT, params)


def test_the_parameter_is_ardupilots_all_checks_by_default():
    p = table.BY_NAME["ARMING_CHECK"]
    assert p.kind is int and p.default == 1 and (p.lo, p.hi) == (0, 2**25 - 1)
    assert p.check(FULL_MASK & ~ARMING_CHECK_MISSION) == FULL_MASK & ~ARMING_CHECK_MISSION
    with pytest.raises(ValueError, match="outside"):
        p.check(2**25)


def test_a_failing_check_refuses_arming_with_all_checks_on():
    v = in_auto_without_a_mission(vehicle())
    assert v.arm_check() == NO_MISSION
    assert v.arm() == (False, NO_MISSION, ())
    assert not v.armed


def test_with_checks_off_it_arms_says_so_and_flies_what_it_can():
    v = in_auto_without_a_mission(vehicle(0))
    assert v.arm_check() == ""  # SYS_STATUS's PREARM_CHECK healthy: arming would be accepted
    out = v.arm()
    assert out.ok and v.armed
    assert out.said == (Say(Severity.WARNING, CHECKS_DISABLED), Say(Severity.INFO, "Armed in AUTO"))
    # AUTO with nothing to fly keeps station in HOLD, as it does when a mission runs out.
    tick = v.step(cruising(0.01))
    assert v.mode == HOLD and any("HOLD" in s.text for s in tick.said)


def test_sensor_data_are_needed_with_every_check_off():
    # ArduPilot's mandatory checks (attitude, position, altitude estimates) run whatever
    # ARMING_CHECK says: no data, no arming, and no warning said.
    v = vehicle(0)
    assert v.arm() == (False, "PreArm: no sensor data from the SITL", ())


@pytest.mark.parametrize("arming_check", [1, 0])
def test_arming_is_refused_while_the_sitl_link_is_in_failsafe(arming_check):
    v = vehicle(arming_check)
    v.observe(cruising())
    v.set_failsafe(True, "Failsafe: no data from the SITL")
    assert v.arm() == (False, SITL_LINK_DOWN, ())
    assert v.arm_check() == SITL_LINK_DOWN and not v.armed
    v.set_failsafe(False, "SITL link back")
    assert v.arm().ok and v.armed
    assert v.arm_check() == ""


@pytest.mark.parametrize("mask, refused", [
    (1, True),                                   # all
    (ARMING_CHECK_MISSION, True),                # the mission check alone
    (FULL_MASK, True),                           # every bit but ALL: the mission's among them
    (FULL_MASK & ~ARMING_CHECK_MISSION, False),  # MAVProxy's `arm uncheck mission`
    (1 << 3, False),                             # GPS lock only: nothing the airship checks
])
def test_the_bits_gate_the_checks_as_ardupilots_check_enabled(mask, refused):
    v = in_auto_without_a_mission(vehicle(mask))
    out = v.arm()
    assert out.ok is not refused
    if out.ok:  # some checks on: no warning (ArduPilot warns only for ARMING_CHECK 0)
        assert out.said == (Say(Severity.INFO, "Armed in AUTO"),)


def test_arm_at_first_data_with_checks_off_warns_too():
    params = {**table.load_set("do-bsmc2"), "ARMING_CHECK": 0}
    v = Vehicle(V.PAPER_DT, params, arm_at_first_data=True)
    tick = v.step(cruising())
    assert v.armed and tick.said[0] == Say(Severity.WARNING, CHECKS_DISABLED)


# ---------------------------------------------------------------------------------------------
# Over the ground link: PARAM_SET, the arming command's answer, what every station hears.


@pytest.fixture
def link():
    v = in_auto_without_a_mission(vehicle())
    gcs = GcsLink(v, gcs_port=9)  # port 9: nobody listens
    g = GroundClient(port=gcs.sock.getsockname()[1])
    try:
        with polled(gcs, 0.005):
            g.pump(0.1)
            yield v, g
    finally:
        g.close()
        gcs.close()


def _prearm_healthy(g: GroundClient) -> bool:
    """SYS_STATUS's PREARM_CHECK health in the next SYS_STATUS (built after what came before)."""
    status = g.wait("SYS_STATUS", timeout=3.0)
    return bool(status.onboard_control_sensors_health & d.MAV_SYS_STATUS_PREARM_CHECK)


def test_over_mavlink_refused_then_armed_with_checks_off_and_a_warning(link):
    v, g = link
    ack = g.arm()
    assert ack.result == d.MAV_RESULT_TEMPORARILY_REJECTED
    assert NO_MISSION in g.texts and not v.armed
    assert not _prearm_healthy(g)

    assert g.param_set("ARMING_CHECK", 0) == (0.0, "")
    assert v.params["ARMING_CHECK"] == 0 and _prearm_healthy(g)
    ack = g.arm()
    assert ack.result == d.MAV_RESULT_ACCEPTED and v.armed
    end = time.monotonic() + 2.0
    while CHECKS_DISABLED not in g.texts and time.monotonic() < end:
        g.pump(0.05)
    assert CHECKS_DISABLED in g.texts, g.texts


def test_run_prearm_checks_says_what_fails_and_is_refused_while_armed(link):
    """MAV_CMD_RUN_PREARM_CHECKS as ArduPilot answers it: ACCEPTED when disarmed whether or
    not the checks pass (the failing one said as a CRITICAL STATUSTEXT), TEMPORARILY_REJECTED
    while armed; it never arms."""
    v, g = link
    ack = g.command(d.MAV_CMD_RUN_PREARM_CHECKS)
    assert ack.result == d.MAV_RESULT_ACCEPTED and not v.armed
    text = g.wait("STATUSTEXT", lambda m: NO_MISSION in m.text, timeout=3.0)
    assert text.severity == d.MAV_SEVERITY_CRITICAL
    v.set_mode(HOLD)  # a mode with nothing to check: the checks pass, nothing is said
    before = len(g.texts)
    assert g.command(d.MAV_CMD_RUN_PREARM_CHECKS).result == d.MAV_RESULT_ACCEPTED
    g.pump(0.3)
    assert not any("PreArm" in t for t in g.texts[before:]) and not v.armed
    assert g.arm().result == d.MAV_RESULT_ACCEPTED and v.armed
    assert g.command(d.MAV_CMD_RUN_PREARM_CHECKS).result == d.MAV_RESULT_TEMPORARILY_REJECTED


# ---------------------------------------------------------------------------------------------
# MAVProxy's arm module: what makes it say "Arming checks disabled" when the vehicle arms.


@pytest.mark.parametrize("value, all_on", [
    (None, False),                                      # no parameter: "disabled" at every arm
    (table.BY_NAME["ARMING_CHECK"].default, True),      # this vehicle's default, 1
    (0, False),
    (FULL_MASK, True),
    (FULL_MASK & ~ARMING_CHECK_MISSION, False),         # after `arm uncheck mission`
])
def test_mavproxy_takes_the_default_for_all_checks_on(value, all_on):
    from MAVProxy.modules.mavproxy_arm import ArmModule

    params = {} if value is None else {"ARMING_CHECK": float(value)}  # MAVProxy keeps floats
    arm = ArmModule.__new__(ArmModule)  # all_checks_enabled reads the parameters only
    arm.get_mav_param = lambda name, default=None: params.get(name, default)
    assert arm.all_checks_enabled() is all_on
