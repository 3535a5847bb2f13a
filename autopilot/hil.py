"""The autopilot's HIL link: sensors in, actuator commands out, over UDP (lockstep).

Each sensor datagram from the SITL is one tick: decode, run the core with the packet's time,
answer with HIL_ACTUATOR_CONTROLS echoing that time. A repeated datagram (the SITL resends when
an answer is lost) is answered again with the same command, without ticking twice. Malformed
datagrams are counted and dropped by the codec.
"""

from __future__ import annotations

import select
import socket

import numpy as np

from airship import mavlink as mav
from autopilot.core import AutopilotCore, Measurement


def serve_hil(core: AutopilotCore, hil_port: int, sitl_port: int, idle_timeout: float = 5.0,
              max_ticks: int | None = None, gcs=None) -> dict:
    """Answer the SITL until it has been quiet for ``idle_timeout`` s; returns counters.

    ``gcs`` (a :class:`autopilot.gcs.GcsLink`) is served after every tick and while waiting.
    """
    codec = mav.Codec(src_system=1, src_component=1)
    peer = ("127.0.0.1", sitl_port)
    last_tu, last_reply = None, b""
    ticks = repeats = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", hil_port))
        sock.setblocking(False)
        waited, t_now = 0.0, 0.0
        while max_ticks is None or ticks < max_ticks:
            ready, _, _ = select.select([sock] + ([gcs] if gcs else []), [], [], 0.1)
            if gcs is not None:
                gcs.poll(t_now)
            if sock not in ready:
                waited += 0.1
                if waited >= idle_timeout:
                    break
                continue
            waited = 0.0
            try:
                data, _ = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                continue
            pkt = mav.decode_sensors(codec.decode(data))
            if pkt is None:
                continue
            tu = mav.usec(pkt.t)
            if tu == last_tu:
                repeats += 1
                sock.sendto(last_reply, peer)
                continue
            cmd = core.step(Measurement(**pkt.as_dict()))
            last_tu, t_now = tu, pkt.t
            last_reply = codec.encode(mav.encode_actuators(tu, np.asarray(cmd), core.profile))
            sock.sendto(last_reply, peer)
            ticks += 1
    return {"ticks": ticks, "repeats": repeats, **codec.stats()}
