"""The ground-station-loss failsafe: FS_GCS_ENABLE's action when no station has been heard for
FS_GCS_TIMEOUT s, in the HIL loop with its real links on loopback, and the vehicle's rules."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from airship.io import hil_wire
from airship.io import mavlink as mav
from airship.physics import vehicle as V
from airship.physics.state import Measurement
from autopilot.flight.vehicle import AUTO, HOLD, MANUAL, Vehicle
from autopilot.link.gcs import GcsLink
from autopilot.link.hil import Autopilot
from gcs_tools.ground.client import GroundClient
from gcs_tools.rig import free_udp_ports
from params import table

TIMEOUT = 1.0


def _cruise(t: float) -> Measurement:
    return Measurement(t, (0.0, 0.0, -20000.0), (1.0, 0.0, 0.0, 0.0), (18.0, 0.0, 0.0),
                       (0.0, 0.0, 0.0), 18.0, 0.0, 0.0)


def _fake_sitl(sitl_port: int, hil_port: int, steps: int, sent: list) -> None:
    """The SITL's end in real time: one sensor datagram every 10 ms of wall and simulated
    time, each waiting for its answer; ``sent`` gets (wall, t) of each."""
    link = hil_wire.SensorLink(mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1), V.PAPER_DT)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", sitl_port))
    s.connect(("127.0.0.1", hil_port))
    s.settimeout(1.0)
    t0 = time.monotonic()
    try:
        for k in range(steps):
            while time.monotonic() < t0 + 0.01 * k:
                time.sleep(0.001)
            t = 0.01 * k
            tu = mav.usec(t)
            sent.append((time.monotonic(), t))
            s.send(link.datagram(_cruise(t).values, tu))
            try:
                while link.answers(s.recv(65536), tu)[0] is None:
                    pass
            except (TimeoutError, ConnectionRefusedError):
                pass
    finally:
        s.close()


@pytest.mark.parametrize("action, start, mode_after, armed_after", [
    (1, MANUAL, HOLD, True),       # HOLD
    (2, MANUAL, HOLD, True),       # continue AUTO, else HOLD
    (3, MANUAL, MANUAL, False),    # disarm
])
def test_a_lost_ground_station_gets_the_configured_action_on_time(action, start, mode_after,
                                                                  armed_after):
    sitl_port, hil_port = free_udp_ports(2)
    params = {**table.load_set("do-bsmc2"), "FS_GCS_ENABLE": action,
              "FS_GCS_TIMEOUT": TIMEOUT}
    v = Vehicle(V.PAPER_DT, params, arm_at_first_data=True)
    assert v.set_mode(start).ok
    gcs = GcsLink(v, gcs_port=9)
    g = GroundClient(port=gcs.sock.getsockname()[1])
    loop = Autopilot(v, gcs, hil_port, sitl_port)
    sent: list = []
    sitl = threading.Thread(target=_fake_sitl, args=(sitl_port, hil_port, 300, sent))
    try:
        g.pump(0.05)  # the station speaks (its heartbeat), then falls silent
        sitl.start()
        loop.run(idle_timeout=1.0)
        sitl.join(10)
    finally:
        loop.close()
        g.close()
        gcs.close()
    last_heard = max(gcs.heard.values()) if gcs.heard else None
    assert last_heard is not None and v.gcs_lost and v.gcs_lost_at is not None
    assert v.mode == mode_after and v.armed == armed_after
    # The action within one second of the timeout, in simulated time.
    due = next(t for wall, t in sent if wall >= last_heard + TIMEOUT)
    assert 0.0 <= v.gcs_lost_at - due <= 1.0, (v.gcs_lost_at, due)


def test_the_failsafe_rules():
    params = {**table.load_set("do-bsmc2"), "FS_GCS_ENABLE": 2, "FS_GCS_TIMEOUT": 5.0}
    v = Vehicle(V.PAPER_DT, params)
    v.observe(_cruise(3.0))
    assert v.gcs_quiet(10.0) == ()  # disarmed: nothing to do
    assert v.arm().ok
    assert v.gcs_quiet(4.9) == () and not v.gcs_lost
    said = v.gcs_quiet(5.5)
    assert v.gcs_lost and v.mode == HOLD and v.gcs_lost_at == 3.0
    assert any("no ground station for 5.5 s" in s.text for s in said)
    assert v.gcs_quiet(9.0) == ()  # entered once
    said = v.gcs_quiet(0.1)
    assert not v.gcs_lost and v.mode == HOLD  # the mode stays
    assert any("GCS failsafe cleared" in s.text for s in said)
    # continue: AUTO flies on
    v.set_mission([])
    v.params = {**v.params, "FS_GCS_ENABLE": 0}
    assert v.gcs_quiet(100.0) == () and not v.gcs_lost  # off
    v.mode = AUTO
    v.params = {**v.params, "FS_GCS_ENABLE": 2}
    said = v.gcs_quiet(6.0)
    assert v.mode == AUTO and any("continuing the mission" in s.text for s in said)
