"""Missions over MAVLink against the running processes: MAVProxy, the airship tools, bad input."""

from __future__ import annotations

import math
import re
import struct
import subprocess
import sys
import time

import pytest
from mavproxy_driver import MavProxy

from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from airship.mission import wpl as mf
from airship.mission.items import MAX_ITEMS, MissionItem

d = mav.dialect
HOME = geo.Home(0.0, 0.0, 0.0)


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same(a: MissionItem, b: MissionItem) -> bool:
    """Equal as MISSION_ITEM_INT carries them (float32 params and z; NaN equals NaN)."""
    floats = ("param1", "param2", "param3", "param4", "z")
    for name in floats:
        x, y = f32(getattr(a, name)), f32(getattr(b, name))
        if not (x == y or (math.isnan(x) and math.isnan(y))):
            return False
    return all(getattr(a, n) == getattr(b, n) for n in ("command", "frame", "x", "y",
                                                        "autocontinue"))


def assert_same_mission(got, want):
    assert len(got) == len(want)
    for i, (a, b) in enumerate(zip(got, want, strict=True)):
        assert same(a, b), (i, a, b)


def test_a_helix_file_round_trips_through_mavproxy_wp_load_and_wp_save(rig, tmp_path):
    r = rig()
    items = mf.helix_mission(HOME, form="waypoints", turns=0.5, points_per_turn=12)
    path = tmp_path / "helix.waypoints"
    mf.save_wpl(path, items, HOME)
    rows = len(items) + 1   # row 0 is home
    mp = MavProxy(r.gcs_port, tmp_path / "mavproxy")
    try:
        mp.expect("Detected vehicle 1:1", 30)
        mp.expect("parameters", 30)
        mp.send(f"wp load {path}")
        mp.expect(f"Loaded {rows} waypoints")
        mp.expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        mp.send("wp list")
        mp.expect(f"Requesting {rows} waypoints")
        listed = [mp.expect(re.compile(r"^\s*\d+ \d+ -?\d+\.\d+ -?\d+\.\d+ ").match)
                  for _ in range(rows)]
        back = tmp_path / "back.waypoints"
        mp.send(f"wp save {back}")
        mp.expect(f"Saved {rows} waypoints to {back}")
    finally:
        mp.close()
    for row, it in zip(listed, [mf.home_row(HOME), *items], strict=True):
        cmd, frame, lat, lon, alt = row.split()[:5]
        assert (int(cmd), int(frame)) == (it.command, it.frame)
        if it.is_nav:
            assert abs(float(lat) * 1e7 - it.x) < 0.5 and abs(float(lon) * 1e7 - it.y) < 0.5
            assert abs(float(alt) - it.z) < 1e-3
    # MAVProxy uploads every row, the home row included: on this vehicle, whose item 0 is an
    # ordinary item (docs/missions.md), the home row is item 0, a waypoint at home.
    held = r.ground.mission_download()
    assert_same_mission(held, [mf.home_row(HOME), *items])
    # `wp save` writes item k as row k, so the file reads back with its home and every item
    # (to the 6 decimals of MAVProxy's "%f": 11 cm of latitude).
    got = mf.load_text(back, mf.parse_wpl)
    assert got.home == HOME
    assert [(it.command, it.frame) for it in got.items] == [(it.command, it.frame)
                                                            for it in items]
    for a, b in zip(got.items, items, strict=True):
        assert abs(a.x - b.x) <= 5 and abs(a.y - b.y) <= 5 and a.z == pytest.approx(b.z)
        assert all((math.isnan(u) and math.isnan(v)) or u == pytest.approx(v, abs=1e-6)
                   for u, v in zip((a.param1, a.param2, a.param3, a.param4),
                                   (b.param1, b.param2, b.param3, b.param4), strict=True))


def test_the_airship_tools_upload_a_hand_written_file_and_download_it(rig, tmp_path):
    r = rig()
    text = ("QGC WPL 110\n"
            "# the start of the paper's helix, written by hand with spaces; row 0 is home\n"
            "0 1 0 16 0 0 0 0 0 0 0 1\n"
            "1 0 2 178 1 20 -1 0 0 0 0 1\n"
            "\n"
            "2 0 6 16 0 0 0 0   0.00035930 -0.00044920 19960 1\n"
            "   # a loiter of one turn that climbs 300 m\n"
            "3 0 6 18 1 0 954.93 0 0.00035930 0.00812910 20260 1\n")
    src = tmp_path / "hand.waypoints"
    src.write_text(text)
    cli = [sys.executable, "-m", "gcs_tools.cli"]
    port = ["--port", str(r.listen_port)]
    up = subprocess.run(cli + ["mission", "upload", str(src)] + port, capture_output=True,
                        text=True, timeout=60)
    assert up.returncode == 0, up.stderr
    assert "uploaded 3 items" in up.stdout
    back = tmp_path / "back.waypoints"
    down = subprocess.run(cli + ["mission", "download", str(back)] + port, capture_output=True,
                          text=True, timeout=60)
    assert down.returncode == 0, down.stderr
    assert_same_mission(mf.load_wpl(back), mf.read_wpl(text))
    assert mf.load_text(back, mf.parse_wpl).home == HOME   # the vehicle's HOME_POSITION
    clear = subprocess.run(cli + ["mission", "clear"] + port, capture_output=True, text=True,
                           timeout=60)
    assert clear.returncode == 0 and r.ground.mission_download() == []


def _ack(g, timeout=5.0):
    return g.wait("MISSION_ACK", lambda m: m.target_system == 255, timeout)


def _send_item(g, seq, it: MissionItem, legacy=False, lat=None):
    if legacy:
        g.send(d.MAVLink_mission_item_message(
            1, 1, seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x * 1e-7 if lat is None else lat, it.y * 1e-7, it.z, 0))
    else:
        g.send(d.MAVLink_mission_item_int_message(
            1, 1, seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z, 0))


@pytest.fixture
def vehicle_with_mission(rig):
    r = rig()
    items = mf.helix_mission(HOME, form="loiter", turns=1)
    assert r.ground.mission_upload(items) == d.MAV_MISSION_ACCEPTED
    return r.ground, items


def test_an_unsupported_command_is_refused_by_name_and_the_mission_kept(vehicle_with_mission):
    g, items = vehicle_with_mission
    bad = items[:2] + [MissionItem(command=d.MAV_CMD_NAV_TAKEOFF, x=1, y=1, z=100.0)]
    assert g.mission_upload(bad) == d.MAV_MISSION_UNSUPPORTED
    g.pump(0.3)
    assert any("NAV_TAKEOFF" in t for t in g.texts), g.texts
    assert_same_mission(g.mission_download(), items)


def test_a_nan_latitude_is_an_invalid_param5_and_the_mission_kept(vehicle_with_mission):
    g, items = vehicle_with_mission
    g.send(d.MAVLink_mission_count_message(1, 1, 2, 0))
    req = g.wait("MISSION_REQUEST_INT", lambda m: m.seq == 0)
    assert req.target_system == 255 and req.target_component == 190
    _send_item(g, 0, items[0])
    g.wait("MISSION_REQUEST_INT", lambda m: m.seq == 1)
    _send_item(g, 1, items[1], legacy=True, lat=float("nan"))
    assert _ack(g).type == d.MAV_MISSION_INVALID_PARAM5_X
    assert_same_mission(g.mission_download(), items)


def test_a_bad_frame_is_unsupported_frame(vehicle_with_mission):
    g, items = vehicle_with_mission
    local = MissionItem(command=d.MAV_CMD_NAV_WAYPOINT, frame=d.MAV_FRAME_LOCAL_NED, z=1.0)
    assert g.mission_upload([local]) == d.MAV_MISSION_UNSUPPORTED_FRAME
    assert_same_mission(g.mission_download(), items)


def test_more_items_than_allowed_is_no_space(vehicle_with_mission):
    g, items = vehicle_with_mission
    g.send(d.MAVLink_mission_count_message(1, 1, MAX_ITEMS + 1, 0))
    assert _ack(g).type == d.MAV_MISSION_NO_SPACE
    assert_same_mission(g.mission_download(), items)


def test_an_upload_abandoned_half_way_times_out_and_the_mission_is_kept(vehicle_with_mission):
    g, items = vehicle_with_mission
    new = mf.helix_mission(HOME, form="waypoints", turns=0.25, points_per_turn=12)
    g.send(d.MAVLink_mission_count_message(1, 1, len(new), 0))
    for seq in range(2):
        g.wait("MISSION_REQUEST_INT", lambda m, s=seq: m.seq == s)
        _send_item(g, seq, new[seq])
    # Silence: the vehicle asks for item 2 again a few times, then gives up.
    t0 = time.monotonic()
    repeats = 0
    while True:
        msgs = g.pump(0.2)
        repeats += sum(x.get_type() == "MISSION_REQUEST_INT" and x.seq == 2 for x in msgs)
        acks = [x for x in msgs if x.get_type() == "MISSION_ACK"]
        if acks:
            assert acks[-1].type == d.MAV_MISSION_OPERATION_CANCELLED
            break
        assert time.monotonic() - t0 < 30, "the vehicle never gave up"
    assert repeats >= 1
    g.pump(0.5)
    assert any("timed out" in t or "cancel" in t.lower() for t in g.texts), g.texts
    assert_same_mission(g.mission_download(), items)
