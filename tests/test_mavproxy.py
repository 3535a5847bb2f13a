"""A real MAVProxy process against SITL and autopilot: parameters, refusal, arm, AUTO, and
its arm module reading ARMING_CHECK."""

from __future__ import annotations

import re

import pytest
from mavproxy_driver import MavProxy

from airship.io import mavlink as mav
from params import table


@pytest.fixture
def mavproxy(rig, tmp_path):
    r = rig(scenario="I", disturbance_scale=0.0127, reference="helix")
    mp = MavProxy(r.gcs_port, tmp_path / "mavproxy")
    try:
        mp.expect("Detected vehicle 1:1", 30)
        yield r, mp
    finally:
        mp.close()


def shown(mp: MavProxy, name: str, value: str) -> None:
    """Until MAVProxy's cache holds ``value`` (a regex) for ``name``: `param show` prints the
    cache, which the vehicle's echo of a set updates."""
    for _ in range(20):
        mp.send(f"param show {name}")
        line = mp.expect(lambda s: re.search(rf"{name}\s+\S+", s) is not None)
        if re.search(rf"{name}\s+{value}\b", line):
            return
    raise AssertionError(f"{name} never became {value}: {line!r}")


def test_mavproxy_lists_sets_is_refused_arms_and_flies_auto(mavproxy):
    r, mp = mavproxy
    # MAVProxy fetches the table on connection (MAVFTP is refused at once, so it falls back
    # to the parameter protocol without waiting).
    line = mp.expect(re.compile(r"Received (\d+) parameters").search, 30)
    assert int(re.search(r"(\d+)", line).group(1)) == len(table.TABLE)

    mp.send("param set VEL_K3 2.5")
    shown(mp, "VEL_K3", r"2\.5")
    assert r.ground.param_get("VEL_K3") == 2.5  # a second station sees the new value

    mp.send("param set ATT_K1 1000")
    mp.expect("PARAM_SET refused: ATT_K1: 1000 is outside")
    mp.expect("Failed to set ATT_K1 to 1000 (invalid returned value 0.5)")
    assert r.ground.param_get("ATT_K1") == 0.5

    mp.send("mode AUTO")
    mp.expect("DO_SET_MODE: ACCEPTED")
    mp.send("arm throttle")
    mp.expect("COMPONENT_ARM_DISARM: ACCEPTED")
    mp.expect(re.compile(r"(?<!DIS)ARMED").search)  # the armed HEARTBEAT, as MAVProxy saw it
    hb = r.ground.wait("HEARTBEAT", lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED,
                       10)
    assert hb.custom_mode == 5  # AUTO in the Blimp numbering
    # It flies: the simulation advances under the autopilot's control.
    t0 = r.ground.sim_time
    r.ground.wait_sim_time(t0 + 5.0, 60)

    mp.send("mode LAND")
    mp.expect("DO_SET_MODE: DENIED")
    # The reason is a STATUSTEXT, which MAVProxy may print before or after the DENIED.
    if not any("Mode LAND is not supported" in x for x in mp.seen):
        mp.expect("Mode LAND is not supported", 5)

    # ARMING_CHECK 1 (every check) is what MAVProxy's arm module wants to hear: it did not say
    # "Arming checks disabled" when the vehicle armed (it reads the parameter at the armed
    # HEARTBEAT, whose ARMED line came long before these).
    assert not [x for x in mp.drain() if "Arming checks disabled" in x]
    # With MAVProxy's `arm uncheck all` (ARMING_CHECK 0) the vehicle warns at arming as
    # ArduPilot does, and MAVProxy says its words.
    mp.send("disarm")
    mp.expect("DISARMED")
    mp.send("arm uncheck all")
    shown(mp, "ARMING_CHECK", "0")
    mp.send("arm throttle")
    mp.expect("Arming checks disabled")
    if not any("Warning: Arming Checks Disabled" in x for x in mp.seen):
        # MAVProxy prints what it read in order: behind a lockstep flight's streams, seconds late.
        mp.expect("Warning: Arming Checks Disabled", 20)
