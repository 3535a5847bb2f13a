"""What the autopilot accepts in a mission: airship.mission.items.check_item and check_mission,
field by field with the MAV_MISSION_RESULT of each refusal."""

from __future__ import annotations

import math

import pytest

from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from airship.mission import items as ms
from airship.mission.items import MissionItem

D = mav.dialect
HOME = geo.Home(47.0, 8.0, 500.0)


def _mission():
    """Four acceptable items: a waypoint, a speed change, a loiter, a waypoint above MSL."""
    return [ms.item_at([0.0, 0.0, -100.0], HOME, param2=30.0),
            MissionItem(ms.DO_CHANGE_SPEED, frame=ms.FRAME_MISSION, param1=0.0, param2=12.5),
            ms.item_at([2000.0, 1000.0, -120.0], HOME, ms.NAV_LOITER_TURNS, param1=2.0,
                       param3=-500.0),
            ms.item_at([-3000.0, 500.0, -80.0], HOME, relative=False, param1=10.0)]


def _wp(**kw):
    base = ms.item_at([0.0, 0.0, -100.0], HOME)
    return MissionItem(**{**base.__dict__, **kw})


def _loiter(**kw):
    base = ms.item_at([0.0, 0.0, -100.0], HOME, ms.NAV_LOITER_TURNS, param1=1.0,
                      param3=200.0)
    return MissionItem(**{**base.__dict__, **kw})


def _speed(**kw):
    return MissionItem(**{"command": ms.DO_CHANGE_SPEED, "frame": ms.FRAME_MISSION,
                          "param1": 1.0, "param2": 10.0, **kw})


R = D
CASES = [
    (_wp(), None),
    (_wp(param4=math.nan, param1=5.0, param2=0.0, param3=-10.0), None),
    (MissionItem(22), R.MAV_MISSION_UNSUPPORTED),
    (MissionItem(9999), R.MAV_MISSION_UNSUPPORTED),
    (_wp(frame=D.MAV_FRAME_LOCAL_NED), R.MAV_MISSION_UNSUPPORTED_FRAME),
    (_wp(frame=D.MAV_FRAME_GLOBAL), None),
    (_wp(x=900_000_001), R.MAV_MISSION_INVALID_PARAM5_X),
    (_wp(x=-900_000_000), None),
    (_wp(x=math.nan), R.MAV_MISSION_INVALID_PARAM5_X),
    (_wp(y=-1_800_000_001), R.MAV_MISSION_INVALID_PARAM6_Y),
    (_wp(z=math.inf), R.MAV_MISSION_INVALID_PARAM7),
    (_wp(param1=-1.0), R.MAV_MISSION_INVALID_PARAM1),
    (_wp(param1=math.nan), R.MAV_MISSION_INVALID_PARAM1),
    (_wp(param2=-0.5), R.MAV_MISSION_INVALID_PARAM2),
    (_wp(param3=math.inf), R.MAV_MISSION_INVALID_PARAM3),
    (_wp(param4=math.inf), R.MAV_MISSION_INVALID_PARAM4),
    (_loiter(), None),
    (_loiter(param1=1000.0, param2=1.0, param3=-100e3, param4=math.nan), None),
    (_loiter(param1=0.0), R.MAV_MISSION_INVALID_PARAM1),
    (_loiter(param1=1000.5), R.MAV_MISSION_INVALID_PARAM1),
    (_loiter(param2=0.5), R.MAV_MISSION_INVALID_PARAM2),
    (_loiter(param3=49.9), R.MAV_MISSION_INVALID_PARAM3),
    (_loiter(param3=-100.1e3), R.MAV_MISSION_INVALID_PARAM3),
    (_loiter(param3=math.nan), R.MAV_MISSION_INVALID_PARAM3),
    (_loiter(param4=-math.inf), R.MAV_MISSION_INVALID_PARAM4),
    (_loiter(frame=D.MAV_FRAME_MISSION), R.MAV_MISSION_UNSUPPORTED_FRAME),
    (_speed(), None),
    (_speed(frame=D.MAV_FRAME_GLOBAL_RELATIVE_ALT, param1=3.0, param2=-1.0), None),
    (_speed(param2=-2.0), None),
    (_speed(param2=100.0), None),
    (_speed(param1=4.0), R.MAV_MISSION_INVALID_PARAM1),
    (_speed(param1=math.nan), R.MAV_MISSION_INVALID_PARAM1),
    (_speed(param2=0.0), R.MAV_MISSION_INVALID_PARAM2),
    (_speed(param2=100.5), R.MAV_MISSION_INVALID_PARAM2),
    (_speed(param2=-3.0), R.MAV_MISSION_INVALID_PARAM2),
    (_speed(param2=math.nan), R.MAV_MISSION_INVALID_PARAM2),
    (_speed(x=2**31), R.MAV_MISSION_INVALID_PARAM5_X),
]


@pytest.mark.parametrize("item,code", CASES)
def test_check_item(item, code):
    got = ms.check_item(item)
    if code is None:
        assert got is None
    else:
        assert got is not None and got[0] == code
        assert f"MAV_CMD {item.command}" in got[1]


def test_check_item_names_the_command():
    # The pure check knows numbers; the MAVLink adapter's names make the label readable.
    assert ms.check_item(MissionItem(22)) == (
        D.MAV_MISSION_UNSUPPORTED, "MAV_CMD 22 is not supported")
    assert ms.check_item(MissionItem(22), mav.enum_name) == (
        D.MAV_MISSION_UNSUPPORTED, "MAV_CMD 22 (NAV_TAKEOFF) is not supported")
    assert "(NAV_LOITER_TURNS)" in ms.check_item(_loiter(param1=0.0), mav.enum_name)[1]
    bad_frame = ms.check_item(_loiter(frame=1), mav.enum_name)[1]
    assert "frame 1 (LOCAL_NED)" in bad_frame


def test_the_mission_numbers_are_the_dialects():
    for name in ("NAV_WAYPOINT", "NAV_LOITER_TURNS", "DO_CHANGE_SPEED"):
        assert getattr(ms, name) == getattr(D, "MAV_CMD_" + name)
    for name in ("GLOBAL", "MISSION", "GLOBAL_RELATIVE_ALT", "GLOBAL_INT",
                 "GLOBAL_RELATIVE_ALT_INT", "GLOBAL_TERRAIN_ALT", "GLOBAL_TERRAIN_ALT_INT"):
        assert getattr(ms, "FRAME_" + name) == getattr(D, "MAV_FRAME_" + name)
    for result in ms.Result:
        assert result == getattr(D, "MAV_MISSION_" + result.name)


def test_check_mission():
    items = _mission()
    assert ms.check_mission(items) is None
    assert ms.check_mission(items, max_items=3)[0] == D.MAV_MISSION_NO_SPACE
    code, text = ms.check_mission([items[0], items[1], MissionItem(22)], names=mav.enum_name)
    assert code == D.MAV_MISSION_UNSUPPORTED
    assert text == "item 2: MAV_CMD 22 (NAV_TAKEOFF) is not supported"
    assert ms.check_mission([]) is None


def test_a_home_row_as_item_0_is_kept_and_not_flown():
    """MAVProxy's `wp load` uploads a WPL file's row 0 (home) as item 0, as ArduPilot expects:
    the vehicle keeps it and flies from item 1."""
    from airship.physics import vehicle as V
    from autopilot.flight.vehicle import Vehicle
    from params import table

    params = {**table.load_set("do-bsmc2"), "HOME_LAT": HOME.lat_deg, "HOME_LON": HOME.lon_deg,
              "HOME_ALT": HOME.alt_m}
    home_row = ms.item_at([0.0, 0.0, 0.0], HOME, relative=False)
    home_rel = ms.item_at([0.3, -0.2, 0.0], HOME)  # 6 decimals of a degree, above home
    first = ms.item_at([500.0, 0.0, -20000.0], HOME)
    assert ms.is_home_row([home_row, first], HOME) and ms.is_home_row([home_rel, first], HOME)
    # not a home row: alone, followed by no position item, high above home, or not a waypoint
    assert not ms.is_home_row([home_row], HOME)
    speed = MissionItem(ms.DO_CHANGE_SPEED, frame=ms.FRAME_MISSION, param1=0.0, param2=12.5)
    assert not ms.is_home_row([home_row, speed], HOME)
    assert not ms.is_home_row([ms.item_at([0.0, 0.0, -20000.0], HOME), first], HOME)
    loiter = ms.item_at([0.0, 0.0, 0.0], HOME, ms.NAV_LOITER_TURNS, param1=1.0, param3=500.0)
    assert not ms.is_home_row([loiter, first], HOME)
    v = Vehicle(V.PAPER_DT, params)
    v.set_mission([home_row, first])
    assert v.mission_current == 1 and len(v.mission) == 2
    assert v.set_current(0) and v.mission_current == 1
    v.set_mission([first, home_row])
    assert v.mission_current == 0
