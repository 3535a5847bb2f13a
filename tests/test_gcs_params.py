"""The parameter protocol over MAVLink, against a running autopilot and SITL."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from airship.io import mavlink as mav
from params import table
from gcs_tools.rig import free_udp_ports as free_ports


class Ground:
    """A minimal ground station on a UDP port: what a pymavlink script does."""

    def __init__(self, port):
        self.codec = mav.Codec(src_system=255, src_component=190)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.vehicle = None

    def recv(self, seconds, want=None):
        """Messages (of type ``want``) until ``seconds`` pass, or 0.5 s after the last one."""
        out, end = [], time.monotonic() + seconds
        last = time.monotonic()
        while time.monotonic() < end:
            if out and time.monotonic() - last > 0.5:
                break
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            self.vehicle = addr
            for m in self.codec.decode(data):
                if want is None or m.get_type() == want:
                    out.append(m)
                    last = time.monotonic()
        return out

    def send(self, msg):
        self.sock.sendto(self.codec.encode(msg), self.vehicle)


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    state = tmp_path_factory.mktemp("state")
    sitl_port, hil_port, gcs_port = free_ports(3)
    ground = Ground(gcs_port)
    autopilot = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--sitl-port", str(sitl_port), "--hil-port",
         str(hil_port), "--gcs-port", str(gcs_port), "--idle-timeout", "60",
         "--gcs-listen-port", "0", "--telemetry", "off", "--state-dir", str(state)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--duration", "600", "--sitl-port", str(sitl_port),
         "--autopilot-port", str(hil_port), "--telemetry", "off"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        beats = ground.recv(20.0, "HEARTBEAT")
        assert beats, "no heartbeat"
        yield ground, beats
    finally:
        sitl.kill()
        autopilot.kill()
        ground.sock.close()


def d():
    return mav.dialect


def test_a_set_of_an_unknown_name_is_refused_in_words(vehicle):
    ground, _ = vehicle
    ground.send(d().MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, d().MAV_PARAM_TYPE_REAL32))
    texts = [m.text for m in ground.recv(2.0, "STATUSTEXT")]
    assert any("NO_SUCH" in t for t in texts), texts


def test_heartbeat_is_an_airship_from_component_1(vehicle):
    _, beats = vehicle
    hb = beats[-1]
    assert hb.type == mav.MAV_TYPE_AIRSHIP and hb.autopilot == mav.MAV_AUTOPILOT_GENERIC
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def test_list_reads_and_sets(vehicle):
    ground, _ = vehicle
    ground.send(d().MAVLink_param_request_list_message(1, 1))
    values = ground.recv(3.0, "PARAM_VALUE")
    n = len(table.TABLE)
    assert {v.param_index for v in values} == set(range(n))
    assert all(v.param_count == n for v in values)
    by_name = {v.param_id: v for v in values}
    assert by_name["VEL_K3"].param_value == 4.0
    assert by_name["CTRL_LAW"].param_type == d().MAV_PARAM_TYPE_INT32

    ground.send(d().MAVLink_param_set_message(1, 1, b"VEL_K3", 2.5,
                                              d().MAV_PARAM_TYPE_REAL32))
    echo = [v for v in ground.recv(2.0, "PARAM_VALUE") if v.param_id == "VEL_K3"]
    assert echo and echo[-1].param_value == 2.5
    ground.send(d().MAVLink_param_request_read_message(1, 1, b"VEL_K3", -1))
    read = [v for v in ground.recv(2.0, "PARAM_VALUE") if v.param_id == "VEL_K3"]
    assert read and read[-1].param_value == 2.5
    index = by_name["VEL_K3"].param_index
    ground.send(d().MAVLink_param_request_read_message(1, 1, b"", index))
    read = ground.recv(2.0, "PARAM_VALUE")
    assert read and read[-1].param_id == "VEL_K3" and read[-1].param_value == 2.5


@pytest.mark.parametrize("value, words", [(1e9, "outside"), (float("nan"), "not finite")])
def test_a_refused_set_echoes_the_unchanged_value_and_says_why(vehicle, value, words):
    ground, _ = vehicle
    ground.send(d().MAVLink_param_request_read_message(1, 1, b"ATT_K1", -1))
    before = [v for v in ground.recv(2.0, "PARAM_VALUE") if v.param_id == "ATT_K1"][-1]
    ground.send(d().MAVLink_param_set_message(1, 1, b"ATT_K1", value,
                                              d().MAV_PARAM_TYPE_REAL32))
    got = ground.recv(2.0)
    echo = [m for m in got if m.get_type() == "PARAM_VALUE" and m.param_id == "ATT_K1"]
    texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
    assert echo and echo[-1].param_value == before.param_value
    assert any("ATT_K1" in t and words in t for t in texts), texts
