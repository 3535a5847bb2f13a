"""The autopilot's ground-station link: heartbeat and the MAVLink parameter protocol.

By default it sends to UDP 127.0.0.1:14550 (plus 10 per instance) and answers every ground
station that speaks to it, from whatever address. Parameters come from the one table in
``params/table.py``: PARAM_REQUEST_LIST, PARAM_REQUEST_READ (by name and by index) and
PARAM_SET, each answered with PARAM_VALUE (param_count, unique param_index). A refused set is
answered with the unchanged value and a STATUSTEXT that says why; an accepted one takes effect
at the next control tick. Integer parameters travel as MAV_PARAM_TYPE_INT32 with the value
cast to float (PARAM_ENCODE_C_CAST).
"""

from __future__ import annotations

import socket

from airship import mavlink as mav
from autopilot.core import AutopilotCore
from params import table

GCS_PORT = 14550
HEARTBEAT_PERIOD = 1.0  # s of the autopilot's time


def _param_type(p: table.Param) -> int:
    return (mav.dialect.MAV_PARAM_TYPE_INT32 if p.kind is int
            else mav.dialect.MAV_PARAM_TYPE_REAL32)


class GcsLink:
    """One UDP socket for every ground station; :meth:`poll` once per tick or when idle."""

    def __init__(self, core: AutopilotCore, gcs_port: int = GCS_PORT, bind_port: int = 0,
                 custom_mode: int = 0):
        self.core = core
        self.codec = mav.Codec(src_system=1, src_component=1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", bind_port))
        self.sock.setblocking(False)
        self.peers = {("127.0.0.1", gcs_port)}
        self.custom_mode = custom_mode
        self.armed = False
        self.last_heartbeat: float | None = None
        self.refused = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    def _send(self, msgs, to=None) -> None:
        data = self.codec.encode_datagram(msgs)
        for peer in ([to] if to is not None else list(self.peers)):
            try:
                self.sock.sendto(data, peer)
            except OSError:
                pass  # nobody listening there: UDP, keep flying

    def poll(self, t: float) -> None:
        """Answer what arrived; send the heartbeat when it is due (t in s)."""
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            self.peers.add(addr)
            for msg in self.codec.decode(data):
                self._handle(msg, addr)
        if self.last_heartbeat is None or t - self.last_heartbeat >= HEARTBEAT_PERIOD:
            self.last_heartbeat = t
            self._send([mav.heartbeat(self.custom_mode, self.armed)])

    # -- parameters ---------------------------------------------------------------------------
    def _value(self, index: int):
        p = table.TABLE[index]
        return mav.dialect.MAVLink_param_value_message(
            p.name.encode(), float(self.core.params[p.name]), _param_type(p), len(table.TABLE),
            index)

    def _handle(self, msg, addr) -> None:
        mid = msg.get_type()
        if mid == "PARAM_REQUEST_LIST":
            for i in range(len(table.TABLE)):
                self._send([self._value(i)], to=addr)
        elif mid == "PARAM_REQUEST_READ":
            index = msg.param_index
            if index < 0:
                name = _name(msg.param_id)
                index = table.INDEX.get(name, -1)
            if 0 <= index < len(table.TABLE):
                self._send([self._value(index)], to=addr)
            else:
                self._send(self.codec.statustext(
                    mav.dialect.MAV_SEVERITY_WARNING,
                    f"PARAM_REQUEST_READ: no parameter {_name(msg.param_id)!r} / {index}"),
                    to=addr)
        elif mid == "PARAM_SET":
            self._set(_name(msg.param_id), msg.param_value)

    def _set(self, name: str, value: float) -> None:
        index = table.INDEX.get(name)
        if index is None:
            self.refused += 1
            self._send(self.codec.statustext(mav.dialect.MAV_SEVERITY_WARNING,
                                             f"PARAM_SET refused: no parameter {name!r}"))
            return
        try:
            self.core.set_params({**self.core.params, name: value})
        except ValueError as exc:
            self.refused += 1
            self._send(self.codec.statustext(mav.dialect.MAV_SEVERITY_WARNING,
                                             f"PARAM_SET refused: {exc}"))
        # Accepted or not, every station hears the value in force (the protocol's rule).
        self._send([self._value(index)])


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0].strip()
