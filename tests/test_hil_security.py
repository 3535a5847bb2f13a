"""The HIL link takes datagrams from its peer only.

An attacker on loopback floods the SITL's port with HIL_ACTUATOR_CONTROLS answering every
time of the flight (armed, full thrust, surfaces at their limits) and the autopilot's HIL port
with spoofed sensor datagrams (time 0, 1000 s ahead, a position of 3e38 m, a zero quaternion).
The flight is the quiet harness flight to the bit, and both processes count what they dropped.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading

import numpy as np

from airship.io import mavlink as mav
from airship.io.udp import PeerSocket
from airship.physics import vehicle as V
from gcs_tools.rig import free_udp_ports
from gcs_tools.sim import fly
from sitl.scenarios import get_scenario

DURATION = 20.0


def _attack_datagrams(duration: float) -> tuple[list[bytes], list[bytes]]:
    codec = mav.Codec(1, 1)
    bad_cmd = [1e5, 1e5, 0.5, 0.4, -0.4, 0.4, -0.4]
    answers = [codec.encode(mav.encode_actuators(k * 10_000, bad_cmd, V.PAPER_DT, armed=True,
                                                 period_us=10_000))
               for k in range(int(duration * 100) + 1)]
    sitl = mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1)
    good = ((0.0, 0.0, -20000.0), (1.0, 0.0, 0.0, 0.0), (18.0, 0.0, 0.0), (0.0, 0.0, 0.0),
            18.0, 0.0, 0.0)
    sensors = [sitl.encode_datagram(mav.encode_sensors(0, *good)),
               sitl.encode_datagram(mav.encode_sensors(1000_000_000, *good))]
    odo = mav.encode_sensors(0, *good)
    odo[0].x = odo[0].y = odo[0].z = 3e38
    odo[0].q = [0.0, 0.0, 0.0, 0.0]
    sensors.append(sitl.encode_datagram(odo))
    return answers, sensors


def test_spoofed_sensors_and_an_actuator_flood_change_nothing(tmp_path):
    sitl_port, hil_port = free_udp_ports(2)
    answers, sensors = _attack_datagrams(DURATION)
    stop = threading.Event()
    sent = [0]

    def attack():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        while not stop.is_set():
            for k, a in enumerate(answers):
                s.sendto(a, ("127.0.0.1", sitl_port))
                s.sendto(sensors[k % len(sensors)], ("127.0.0.1", hil_port))
                sent[0] += 2
                if stop.is_set():
                    break
        s.close()

    log = tmp_path / "sitl.npz"
    autopilot = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--controller", "do-bsmc2", "--sitl-port",
         str(sitl_port), "--hil-port", str(hil_port), "--idle-timeout", "3",
         "--reference", "helix", "--mode", "AUTO", "--arm", "--telemetry", "off",
         "--state-dir", str(tmp_path / "state")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    attacker = threading.Thread(target=attack, daemon=True)
    attacker.start()
    try:
        sitl = subprocess.run(
            [sys.executable, "-m", "sitl", "--scenario", "I", "--disturbance-scale", "0.0127",
             "--duration", str(DURATION), "--sitl-port", str(sitl_port), "--autopilot-port",
             str(hil_port), "--log", str(log), "--telemetry", "off"],
            capture_output=True, text=True, timeout=600)
        stop.set()
        out, err = autopilot.communicate(timeout=60)
    finally:
        stop.set()
        autopilot.kill()
    attacker.join(5)
    assert sitl.returncode == 0, sitl.stderr
    f = fly("do-bsmc2", get_scenario("I", disturbance_scale=0.0127), V.PAPER_DT,
            duration=DURATION, wire=True)
    # Every actuator sample the plant took was the autopilot's: the flight is the quiet one.
    np.testing.assert_array_equal(np.load(log)["states"][-1], f.final_state)
    sitl_stats, ap_stats = json.loads(sitl.stdout), json.loads(out)
    assert sent[0] > 1000
    assert sitl_stats["link"]["strangers"] > 100, sitl_stats
    assert ap_stats["strangers"] > 100, ap_stats
    assert "datagrams from strangers" in sitl.stderr
    assert "Traceback" not in sitl.stderr + err


def test_a_port_in_use_is_refused_and_strangers_are_counted():
    a, b, c = free_udp_ports(3)
    link = PeerSocket(a, b)
    try:
        try:
            PeerSocket(a, c)
            raise AssertionError("a second link on the same port was accepted")
        except OSError:
            pass
        peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        peer.bind(("127.0.0.1", b))
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for k in range(20):
            peer.sendto(b"peer%d" % k, ("127.0.0.1", a))
            stranger.sendto(b"stranger%d" % k, ("127.0.0.1", a))
        link.sock.settimeout(1.0)
        got = [link.sock.recv(100) for _ in range(20)]
        assert all(g.startswith(b"peer") for g in got)
        import time

        deadline = time.monotonic() + 2.0
        while link.strangers < 20 and time.monotonic() < deadline:
            link.drain()
        assert link.strangers == 20 and link.last_stranger[1] == stranger.getsockname()[1]
        peer.close()
        stranger.close()
    finally:
        link.close()


def test_a_flood_while_the_link_opens_never_reaches_the_connected_socket():
    """Between the bind and the connect of a link's socket any sender's datagram is queued on
    it; the link drops what was queued (counting the strangers) before it is used, so that a
    stranger flooding the port while a process starts is not read as the peer (a spoofed
    "1000 s ahead" sensor datagram taken at the start held a whole lockstep flight)."""
    import subprocess
    import sys
    import time

    port, peer_port = free_udp_ports(2)
    # Another process, so that the flood does not wait for this one's GIL to hit the window.
    attacker = subprocess.Popen([sys.executable, "-c", (
        "import socket\ns = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
        f"while True:\n    s.sendto(b'stranger', ('127.0.0.1', {port}))\n")])
    read, counted, opened = [], 0, 0
    end = time.monotonic() + 30.0
    try:
        # Open the link until the window between bind and connect has been hit a few times
        # (a busy machine gives it fewer chances), at least 300 times.
        while opened < 300 or (counted < 5 and time.monotonic() < end):
            opened += 1
            link = PeerSocket(port, peer_port)
            link.sock.setblocking(False)
            try:
                while True:
                    read.append(link.sock.recvfrom(100)[1])
            except BlockingIOError:
                pass
            counted += link.strangers
            link.close()
    finally:
        attacker.kill()
        attacker.wait(5)
    assert read == []  # nothing from anyone but the peer, ever
    assert counted > 0  # and what came in that window was counted as strangers


def _answered(sock, tu: int, codec, timeout: float = 0.5) -> bool:
    """Whether an answer for ``tu`` comes within ``timeout`` s (others are skipped)."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        sock.settimeout(max(1e-3, end - time.monotonic()))
        try:
            data = sock.recv(65536)
        except (TimeoutError, socket.timeout):
            return False
        except ConnectionRefusedError:  # the autopilot's port is not open yet
            time.sleep(0.05)
            continue
        for msg in codec.decode(data):
            if msg.get_type() == "HIL_ACTUATOR_CONTROLS" and msg.time_usec == tu:
                return True
    return False


def test_the_peer_sensor_datagrams_an_airship_cannot_have_are_refused(tmp_path):
    """From the SITL's own port: non-physical values and leaps in time are refused, counted
    and not answered; a run of datagrams on a new clock is taken; time back to 0 is a new
    simulation."""
    sitl_port, hil_port = free_udp_ports(2)
    autopilot = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--sitl-port", str(sitl_port), "--hil-port",
         str(hil_port), "--idle-timeout", "3", "--telemetry", "off", "--state-dir",
         str(tmp_path / "state")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sitl.bind(("127.0.0.1", sitl_port))
    sitl.connect(("127.0.0.1", hil_port))
    enc = mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1)
    dec = mav.Codec(255, 190)

    def send(t, p=(0.0, 0.0, -20000.0), q=(1.0, 0.0, 0.0, 0.0), airspeed=18.0):
        tu = mav.usec(t)
        sitl.send(enc.encode_datagram(mav.encode_sensors(
            tu, p, q, (18.0, 0.0, 0.0), (0.0, 0.0, 0.0), airspeed, 0.0, 0.0)))
        return tu

    try:
        import time

        deadline = time.monotonic() + 60
        while not _answered(sitl, send(0.0), dec, 0.3):  # the autopilot is up
            assert time.monotonic() < deadline and autopilot.poll() is None
        for k in range(1, 301):
            assert _answered(sitl, send(k * 0.01), dec)
        bad = [dict(p=(5e7, 0.0, -20000.0)), dict(q=(0.0, 0.0, 0.0, 0.0)),
               dict(airspeed=1e6)]
        for kw in bad:
            assert not _answered(sitl, send(3.0, **kw), dec, 0.3), kw
        assert not _answered(sitl, send(1003.0), dec, 0.3)  # a leap ahead
        assert not _answered(sitl, send(2.0), dec, 0.3)  # back, not to a new start
        assert _answered(sitl, send(3.01), dec)  # the flight goes on
        # a clock moved for good: refused until RUN_ACCEPT in a row, then taken
        from autopilot.link.sanity import RUN_ACCEPT

        got = [_answered(sitl, send(500.0 + 0.01 * k), dec, 0.01 if k < RUN_ACCEPT - 1 else 1.0)
               for k in range(RUN_ACCEPT)]
        assert not any(got[:-1]) and got[-1]
        assert _answered(sitl, send(0.0), dec)  # time back to the start: a new simulation
    finally:
        sitl.close()
        out, err = autopilot.communicate(timeout=60)
    refused = json.loads(out)["refused"]
    assert refused == {"a position out of range": 1, "a quaternion far from unit": 1,
                       "a speed out of range": 1, "a leap ahead in time": RUN_ACCEPT,
                       "time going back": 1}, refused
    assert "Traceback" not in err
