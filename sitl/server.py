"""The SITL's HIL server on UDP, in lockstep (docs/sitl-interface.md).

Per step: send the sensor datagram for time t to the autopilot, wait for the
HIL_ACTUATOR_CONTROLS that answers t (same time_usec), apply it and integrate to t + dt. A
missing answer is asked for again by resending the datagram; stale or malformed packets are
counted and dropped. Any speed-up flies the same trajectory, because the autopilot's answer
for t is the only input to the step.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass, field

import numpy as np

from airship import mavlink as mav
from airship.vehicle import VehicleProfile
from sitl.plant import Plant
from sitl.scenarios import Scenario

@dataclass
class ServerStats:
    steps: int = 0
    resends: int = 0
    stale: int = 0
    wall_s: float = 0.0
    link: dict = field(default_factory=dict)


class LinkLost(RuntimeError):
    """The autopilot stopped answering."""


def serve_lockstep(profile: VehicleProfile, scenario: Scenario, duration: float,
                   sitl_port: int, autopilot_port: int, resend_after: float = 0.5,
                   give_up_after: float = 30.0, record_every: int = 10):
    """Fly ``duration`` seconds in lockstep with the autopilot at ``autopilot_port``.

    Returns ``(times, states, stats)``: the plant's state every ``record_every`` steps.
    Raises :class:`LinkLost` when no answer comes within ``give_up_after`` seconds.
    """
    plant = Plant(profile, scenario.env, scenario.x0)
    codec = mav.Codec(src_system=1, src_component=mav.dialect.MAV_COMP_ID_USER1)
    stats = ServerStats()
    n = int(round(duration / plant.dt))
    times, states = [], []
    peer = ("127.0.0.1", autopilot_port)
    t0 = time.perf_counter()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", sitl_port))
        sock.settimeout(resend_after)
        for k in range(n + 1):
            if k % record_every == 0:
                times.append(plant.t)
                states.append(plant.x.copy())
            if k == n:
                break
            tu = mav.usec(plant.t)
            datagram = codec.encode_datagram(mav.encode_sensors(tu, *plant.sensors()))
            act = _exchange(sock, codec, datagram, peer, tu, profile, stats, give_up_after)
            plant.step(act)
            stats.steps += 1
    stats.wall_s = time.perf_counter() - t0
    stats.link = codec.stats()
    return np.array(times), np.array(states), stats


def _exchange(sock, codec, datagram, peer, tu, profile, stats, give_up_after):
    """Send the sensors for time tu and wait for the actuator packet that answers them."""
    deadline = time.monotonic() + give_up_after
    sock.sendto(datagram, peer)
    while True:
        try:
            data, _ = sock.recvfrom(65536)
        except socket.timeout:
            if time.monotonic() > deadline:
                raise LinkLost(f"no answer from the autopilot for {give_up_after:g} s") from None
            stats.resends += 1
            sock.sendto(datagram, peer)
            continue
        for msg in codec.decode(data):
            if msg.get_msgId() != mav.MSG_ID_HIL_ACTUATOR_CONTROLS:
                continue
            msg_tu, act = mav.decode_actuators(msg, profile)
            if msg_tu == tu:
                return act
            stats.stale += 1
