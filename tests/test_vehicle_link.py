"""The autopilot as ground stations see it: commands, streams, persistence, failsafe."""

from __future__ import annotations

import os
import signal
import struct
import time

from airship.io import mavlink as mav
from autopilot.link import store as stores
from gcs_tools.ground.client import GroundClient

d = mav.dialect


def test_commands_are_answered_honestly(rig):
    r = rig(start=False)
    r.start_autopilot()  # no SITL yet: no sensor data
    g = r.ground = GroundClient(port=r.listen_port)
    g.wait_heartbeat(30)
    ack = g.arm()
    assert ack.result == d.MAV_RESULT_TEMPORARILY_REJECTED
    assert ack.target_system == 255 and ack.target_component == 190
    assert any("PreArm: no sensor data" in t for t in g.texts)
    assert g.set_mode(5).result == d.MAV_RESULT_DENIED  # AUTO without a mission
    assert any("no mission" in t for t in g.texts)
    assert g.set_mode(0).result == d.MAV_RESULT_DENIED  # LAND: not flown here
    assert g.set_mode(99).result == d.MAV_RESULT_DENIED
    assert g.command(d.MAV_CMD_NAV_TAKEOFF).result == d.MAV_RESULT_UNSUPPORTED
    assert g.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 7).result == d.MAV_RESULT_DENIED

    ack = g.command(d.MAV_CMD_REQUEST_MESSAGE, d.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == d.MAV_RESULT_ACCEPTED
    ver = g.wait("AUTOPILOT_VERSION")
    for cap in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE", "FTP"):
        assert ver.capabilities & getattr(d, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    for cap in ("PARAM_FLOAT", "PARAM_ENCODE_C_CAST"):  # asking made this station byte-wise
        assert not ver.capabilities & getattr(d, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    assert g.command(d.MAV_CMD_REQUEST_MESSAGE, 9999).result == d.MAV_RESULT_DENIED

    # MAVFTP: a file the vehicle does not have is refused at once with NAK FileNotFound
    # (MAVProxy then uses the parameter protocol).
    req = bytearray(251)
    req[0:2] = struct.pack("<H", 7)
    req[3] = 3  # ListDirectory of the empty path
    g.send(d.MAVLink_file_transfer_protocol_message(0, 1, 1, list(req)))
    nak = bytes(g.wait("FILE_TRANSFER_PROTOCOL").payload)
    assert struct.unpack("<H", nak[0:2])[0] == 8
    assert (nak[3], nak[5], nak[12]) == (129, 3, 10)


def test_streams_follow_set_message_interval(rig):
    r = rig()
    g = r.ground
    g.keep = True
    for kind in ("SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                 "VFR_HUD", "NAV_CONTROLLER_OUTPUT", "SERVO_OUTPUT_RAW", "MISSION_CURRENT"):
        g.wait(kind, timeout=5)
    pos = g.wait("GLOBAL_POSITION_INT")
    assert abs(pos.relative_alt - 20_000_000) < 1000  # 20 km above home, in mm

    def rate(kind, seconds=2.0):
        g.received.clear()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            g.pump(0.05)
        return sum(m.get_type() == kind for m in g.received) / seconds

    ack = g.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAVLINK_MSG_ID_ATTITUDE, 50_000)
    assert ack.result == d.MAV_RESULT_ACCEPTED
    assert 15 <= rate("ATTITUDE") <= 25
    g.command(d.MAV_CMD_GET_MESSAGE_INTERVAL, d.MAVLINK_MSG_ID_ATTITUDE)
    assert g.wait("MESSAGE_INTERVAL").interval_us == 50_000
    g.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert rate("ATTITUDE", 1.0) == 0
    g.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAVLINK_MSG_ID_ATTITUDE, 0)  # the default
    assert 2 <= rate("ATTITUDE") <= 6
    assert g.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAVLINK_MSG_ID_ATTITUDE,
                     10).result == d.MAV_RESULT_DENIED  # 100 kHz: refused


def test_manual_mode_drives_the_actuators_from_manual_control(rig):
    r = rig()
    g = r.ground
    assert g.set_mode(1).result == d.MAV_RESULT_ACCEPTED
    assert g.arm().result == d.MAV_RESULT_ACCEPTED
    g.send(d.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    servo = g.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw > 1600, timeout=10)
    assert servo.servo1_raw == servo.servo2_raw
    assert g.arm(False).result == d.MAV_RESULT_ACCEPTED
    g.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == 1500, timeout=10)


def _saved(path, name: str, value: float, timeout: float = 5.0) -> None:
    """Until the parameter store holds ``name`` = ``value``: the autopilot answers a PARAM_SET
    at once and its writer thread saves it right after (as ArduPilot's storage thread does)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if (stores.load(path, "params") or {}).get(name) == value:
                return
        except stores.StoreError:
            pass  # not there yet, or caught between the write and the rename
        time.sleep(0.01)
    raise AssertionError(f"{name} = {value} not saved to {path} within {timeout:g} s")


def test_a_set_value_survives_kill_9_and_a_cut_off_store_is_never_taken(rig):
    r = rig()
    g = r.ground
    params = r.dir / "state" / "params.json"
    assert g.param_set("VEL_K3", 2.5) == (2.5, "")
    _saved(params, "VEL_K3", 2.5)  # two saves, so that the previous version has VEL_K3 only
    assert g.param_set("ATT_K1", 0.75) == (0.75, "")
    _saved(params, "ATT_K1", 0.75)
    r.autopilot.send_signal(signal.SIGKILL)
    r.autopilot.wait()
    r.start_autopilot()
    g.wait_heartbeat(30)
    assert g.param_get("VEL_K3") == 2.5 and g.param_get("ATT_K1") == 0.75

    # Cut the store off in the middle of its text: the last good version loads, and it says so.
    store = r.dir / "state" / "params.json"
    r.autopilot.send_signal(signal.SIGKILL)
    r.autopilot.wait()
    raw = store.read_bytes()
    store.write_bytes(raw[: len(raw) // 2])
    r.start_autopilot()
    g2 = GroundClient(port=r.listen_port)
    try:
        g2.wait_heartbeat(30)
        assert g2.param_get("VEL_K3") == 2.5  # the previous version had it already
        assert g2.param_get("ATT_K1") == 0.5  # ... but not the last set
        g2.pump(0.5)
        assert any("not a complete store file" in t and "last good" in t for t in g2.texts)
    finally:
        g2.close()

    # Both versions damaged: the defaults load, and it says so.
    r.autopilot.send_signal(signal.SIGKILL)
    r.autopilot.wait()
    store.write_bytes(b'{"format": "params", "vers')
    (store.parent / "params.json.prev").write_bytes(b"")
    r.start_autopilot()
    g3 = GroundClient(port=r.listen_port)
    try:
        g3.wait_heartbeat(30)
        assert g3.param_get("VEL_K3") == 4.0
        g3.pump(0.5)
        assert any("using the defaults" in t for t in g3.texts)
    finally:
        g3.close()
    assert "using the defaults" in r.log_text("autopilot")


def test_a_quiet_sitl_sends_the_autopilot_to_failsafe_and_back(rig):
    r = rig(autopilot_args=["--arm", "--mode", "HOLD"])
    g = r.ground
    g.wait("HEARTBEAT", lambda m: m.system_status == d.MAV_STATE_ACTIVE, 20)
    os.kill(r.sitl.pid, signal.SIGSTOP)
    try:
        g.wait("HEARTBEAT", lambda m: m.system_status == d.MAV_STATE_CRITICAL, 10)
        assert any("Failsafe: no data from the SITL" in t for t in g.texts)
        sys_status = g.wait("SYS_STATUS", timeout=5)
        assert sys_status.onboard_control_sensors_health == 0
    finally:
        os.kill(r.sitl.pid, signal.SIGCONT)
    g.wait("HEARTBEAT", lambda m: m.system_status == d.MAV_STATE_ACTIVE, 10)
    assert any("SITL link back" in t for t in g.texts)
    t0 = g.sim_time
    g.wait_sim_time(t0 + 2.0, 30)  # and it flies on
