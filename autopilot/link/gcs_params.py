"""The parameter protocol of the ground link, over the one table of ``params/table.py``.

PARAM_REQUEST_LIST, PARAM_REQUEST_READ (by name and by index) and PARAM_SET, each answered with
PARAM_VALUE (param_count, unique param_index). A refused set is answered to the setter with
PARAM_ERROR (VALUE_OUT_OF_RANGE; DOES_NOT_EXIST for a name not in the table), then with the
unchanged value to every station, and a STATUSTEXT that says why; an accepted one takes effect
at the next control tick and is saved (``on_param_change``). PARAM_ERROR comes first because
MAVSDK ends a set with the error it names (``MavlinkParameterClient::process_param_error``),
whereas a PARAM_VALUE that differs from what it asked for makes it send the set again and
report a timeout after its retries (``process_param_value``).

**Integers for every client.** An integer travels in PARAM_VALUE's float field in one of two
ways (https://mavlink.io/en/services/parameter.html#parameter-encoding): byte-wise (the int32's
bytes as the float's: 3 is 4.2e-45) or C-cast (the number as a float: 3.0). For an autopilot
that says MAV_AUTOPILOT_GENERIC, QGroundControl and MAVSDK read and write byte-wise, MAVProxy
and pymavlink scripts C-cast (docs/ground-stations.md, "Parameters", has the clients' code).
So the link encodes per station (per UDP address), by what the station has shown:

- an integer PARAM_SET decides it: byte-wise when the float's exponent bits are all 0 or
  all 1 (a denormal, an infinity or a NaN: what every byte-wise int32 below 2^23 in magnitude
  looks like, and no C-cast integer does), C-cast when they are not (or when the set says
  REAL32), no evidence for 0 (the same bits either way). The set is read in its own encoding,
  whatever the station was thought to use;
- before any such set, its first request that only one convention's clients make:
  AUTOPILOT_VERSION (MAVSDK asks for it at discovery and QGroundControl before the parameters;
  its capabilities say PARAM_ENCODE_BYTEWISE) or component metadata -> byte-wise; ArduPilot's
  ``@PARAM/`` files over MAVFTP (MAVProxy asks at connection) -> C-cast;
- a station that has shown nothing, such as ``airship param``, is answered C-cast.

The capability bits tell a station that reads them (and so has shown byte-wise) the truth.

A mixin of :class:`autopilot.link.gcs.GcsLink`: it uses the link's ``vehicle``, ``codec``,
``peers``, ``_send``, ``statustext``, ``on_param_change`` and ``refused``. The command
protocol tells it of every message a station asks for (:meth:`ParamProtocol._request_shows`)
before it answers the request; the MAVFTP mixin of the ``@PARAM/`` files a station opens.
"""

from __future__ import annotations

import struct

from airship.io import mavlink as mav
from params import table

d = mav.dialect
# AUTOPILOT_VERSION.capabilities: what the ground link offers. PARAM_FLOAT is the deprecated
# name of C_CAST (common.xml), so it is not set either.
CAPABILITIES = (d.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | d.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | d.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | d.MAV_PROTOCOL_CAPABILITY_FTP
                | d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
BYTEWISE, CAST = "bytewise", "c-cast"
DEFAULT_ENCODING = CAST
MAX_STATIONS = 64  # stations whose encoding is remembered; the oldest gone quiet go first
_F32, _U32 = struct.Struct("<f"), struct.Struct("<I")
# MAV_PARAM_TYPE of integers: (bits, signed).
_INT_TYPES = {d.MAV_PARAM_TYPE_UINT8: (8, False), d.MAV_PARAM_TYPE_INT8: (8, True),
              d.MAV_PARAM_TYPE_UINT16: (16, False), d.MAV_PARAM_TYPE_INT16: (16, True),
              d.MAV_PARAM_TYPE_UINT32: (32, False), d.MAV_PARAM_TYPE_INT32: (32, True)}
_ASKS_BYTEWISE = (d.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mav.MSG_ID_COMPONENT_METADATA,
                  mav.MSG_ID_COMPONENT_INFORMATION)
"""Messages only byte-wise clients ask for (the module doc)."""


def _param_type(p: table.Param) -> int:
    return d.MAV_PARAM_TYPE_INT32 if p.kind is int else d.MAV_PARAM_TYPE_REAL32


def param_name(raw) -> str:
    """A param_id field as text: up to its first NUL, surrounding blanks removed."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0].strip()


def wire_value(p: table.Param, value, encoding: str) -> float:
    """PARAM_VALUE.param_value of ``value`` in ``encoding`` (floats are floats either way)."""
    if p.kind is int and encoding == BYTEWISE:
        return _F32.unpack(struct.pack("<i", int(value)))[0]
    return float(value)


def read_set(p: table.Param, f: float, param_type: int) -> tuple[float, str | None]:
    """(the number a PARAM_SET of ``p`` carries, the encoding its form shows or None)."""
    if p.kind is not int:
        return f, None
    try:
        bits = _U32.unpack(_F32.pack(f))[0]
    except OverflowError:  # beyond float32: no wire carries it; checked as the number it is
        return f, None
    if bits & 0x7FFFFFFF == 0:
        return 0.0, None
    if param_type not in _INT_TYPES:
        return f, CAST
    if (bits >> 23) & 0xFF not in (0, 0xFF):
        return f, CAST
    width, signed = _INT_TYPES[param_type]
    n = bits & ((1 << width) - 1)
    if signed and n >= 1 << (width - 1):
        n -= 1 << width
    return float(n), BYTEWISE


class ParamProtocol:
    """PARAM_* messages of :class:`autopilot.link.gcs.GcsLink`."""

    # -- which encoding each station reads ----------------------------------------------------
    def _encodings(self) -> dict:
        """Station address -> (encoding, decided by a PARAM_SET)."""
        return self.__dict__.setdefault("_param_encodings", {})

    def encoding_of(self, addr) -> str:
        return self._encodings().get(addr, (DEFAULT_ENCODING, False))[0]

    def _station_shows(self, addr, encoding: str, decided: bool) -> None:
        """Take note of what a station has shown: a PARAM_SET's form decides, a request only
        sets the encoding of a station that has shown nothing yet."""
        known = self._encodings()
        if addr in known and not decided:
            return
        known.pop(addr, None)
        known[addr] = (encoding, decided)
        if len(known) > MAX_STATIONS:
            gone = [a for a in known if a not in self.peers] or list(known)
            del known[gone[0]]

    def _request_shows(self, mid: int | None, addr) -> None:
        """The station at ``addr`` asks for message ``mid``: AUTOPILOT_VERSION and the
        component metadata show a byte-wise client (taken when the station has shown nothing
        yet)."""
        if mid in _ASKS_BYTEWISE:
            self._station_shows(addr, BYTEWISE, decided=False)

    # -- the protocol -----------------------------------------------------------------------
    def _param_message(self, mid: str, msg, addr) -> None:
        if mid == "PARAM_REQUEST_LIST":
            enc = self.encoding_of(addr)
            self._send([self._value(i, enc) for i in range(len(table.TABLE))], to=addr)
        elif mid == "PARAM_REQUEST_READ":
            index = msg.param_index
            if index < 0:
                index = table.INDEX.get(param_name(msg.param_id), -1)
            if 0 <= index < len(table.TABLE):
                self._send([self._value(index, self.encoding_of(addr))], to=addr)
            else:
                self._send([self._error(msg, msg.param_index, d.MAV_PARAM_ERROR_DOES_NOT_EXIST),
                            *self.codec.statustext(
                                d.MAV_SEVERITY_WARNING, "PARAM_REQUEST_READ: no parameter "
                                f"{param_name(msg.param_id)!r} / {index}")], to=addr)
        elif mid == "PARAM_SET":
            self._set(msg, addr)

    def _value(self, index: int, encoding: str):
        p = table.TABLE[index]
        return d.MAVLink_param_value_message(
            p.name.encode(), wire_value(p, self.vehicle.params[p.name], encoding),
            _param_type(p), len(table.TABLE), index)

    def _error(self, msg, index: int, error: int):
        """PARAM_ERROR to the station that sent ``msg``, about its param_id."""
        h = msg.get_header()
        return d.MAVLink_param_error_message(h.srcSystem, h.srcComponent,
                                             param_name(msg.param_id).encode()[:16],
                                             max(-1, min(index, 32767)), error)

    def _set(self, msg, addr) -> None:
        name = param_name(msg.param_id)
        index = table.INDEX.get(name)
        if index is None:
            self.refused += 1
            self.statustext(d.MAV_SEVERITY_WARNING, f"PARAM_SET refused: no parameter {name!r}",
                            to=addr)
            self._send([self._error(msg, -1, d.MAV_PARAM_ERROR_DOES_NOT_EXIST)], to=addr)
            return
        value, shown = read_set(table.TABLE[index], msg.param_value, msg.param_type)
        if shown is not None:
            self._station_shows(addr, shown, decided=True)
        error = None
        try:
            self.vehicle.set_params({**self.vehicle.params, name: value})
        except ValueError as exc:
            self.refused += 1
            self.statustext(d.MAV_SEVERITY_WARNING, f"PARAM_SET refused: {exc}", to=addr)
            error = self._error(msg, index, d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
        else:
            self._saved(name)
        # Accepted or not, every station hears the value in force (the protocol's rule), each
        # in its encoding; the setter hears a refusal's PARAM_ERROR first.
        for peer in list(self.peers):
            first = [error] if error is not None and peer == addr else []
            self._send(first + [self._value(index, self.encoding_of(peer))], to=peer)

    def _saved(self, name: str) -> None:
        if self.on_param_change is None:
            return
        try:
            self.on_param_change(self.vehicle.params)
        except OSError as exc:  # in force, but not kept: say so
            self.statustext(d.MAV_SEVERITY_ERROR,
                            f"PARAM_SET {name} in force but not saved: {exc.strerror}")
