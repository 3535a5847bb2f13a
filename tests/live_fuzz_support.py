"""Hostile traffic for the live fuzz of a lockstep flight (``tests/test_live_fuzz.py``).

What a stranger on the airship's computer can throw at the three UDP ports of a SITL and
autopilot pair, built ahead from one ``random.Random`` (reproducible) and sent by one thread
from loopback sockets of their own ports, paced on the flight's simulated time so that the
fuzz spans the flight at whatever pace the lockstep goes:

- ``random``: random bytes of random lengths, bytes behind a MAVLink 1 or 2 start marker, and
  well-formed frames damaged (a byte changed, cut short);
- ``mavlink``: well-formed MAVLink 2 frames (pymavlink) of the ground protocols with random
  fields, and the valid commands that would change the vehicle if it took them; unsigned,
  signed with another key, or forged in the owner's signing stream and stamped an hour ahead;
- ``insider``: frames signed with the vehicle's key that the vehicle must refuse on their
  values alone (PARAM_SET of names it has not, of non-finite or out-of-range values; MAVFTP
  and mission requests with garbage fields), from a station of its own;
- ``hil``: sensor datagrams as the SITL frames them, from the quiet flight's states, as they
  are and spoiled (time 0, 1000 s ahead, a position of 3e38 m, a zero quaternion, NaN), and
  HIL_ACTUATOR_CONTROLS answering every time of the flight with hostile commands;
- ``replay``: the frames of the owner's own set-up, both ways, as its telemetry log
  (:class:`gcs_tools.ground.client.Tlog`) captured them, alone, bundled, or with their
  signature's timestamp moved on; and, live, :class:`Reflector`: a stranger that sends the
  vehicle's own frames back to it as they come.

Also here: what ``/proc`` says of a process (resident memory, the ports it listens on) and
the frames of a tlog.

Why one module: the five categories share one generator, one pacing thread and the frames the
quiet flight and the owner's set-up leave behind; split, each piece would take all of them as
arguments.
"""

from __future__ import annotations

import math
import os
import random
import socket
import struct
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from airship.io import mavlink as mav
from airship.physics import frames
from params import table

d = mav.dialect
ARMED = d.MAV_MODE_FLAG_SAFETY_ARMED


# -- what /proc says of a process ----------------------------------------------------------

def vm_rss_kib(pid: int) -> int:
    """The resident memory of process ``pid`` (VmRSS), KiB."""
    with open(f"/proc/{pid}/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for process {pid}")


def listening_ports(pid: int) -> set[tuple[str, int]]:
    """(``udp`` or ``tcp``, port) of every UDP socket bound and every TCP socket listening
    that process ``pid`` holds (from its file descriptors and ``/proc/net``)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    found = set()
    for proto in ("udp", "udp6", "tcp", "tcp6"):
        try:
            lines = Path(f"/proc/net/{proto}").read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for line in lines:
            f = line.split()
            local, state, inode = f[1], f[3], int(f[9])
            port = int(local.rsplit(":", 1)[1], 16)
            if inode in inodes and port and (proto.startswith("udp") or state == "0A"):
                found.add((proto[:3], port))
    return found


def tlog_frames(path) -> list[bytes]:
    """The MAVLink 2 frames of a telemetry log, in order (each behind its 8-byte time)."""
    data, out, i = Path(path).read_bytes(), [], 0
    while i + 8 + 12 <= len(data) and data[i + 8] == 0xFD:
        i += 8
        n = 12 + data[i + 1] + (13 if data[i + 2] & mav.IFLAG_SIGNED else 0)
        out.append(data[i:i + n])
        i += n
    return out


# -- random values ---------------------------------------------------------------------------

SPECIAL_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -1e-45,
                  0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 6.0, 21196.0, 1e9, -1e9)
"""Floats that reach corner cases: NaN, infinities, float32's extremes, a denormal (a
byte-wise small integer), signed zeros, the arming and mode numbers, the force-arm magic."""


def wild_float(rng: random.Random) -> float:
    k = rng.random()
    if k < 0.5:
        return rng.choice(SPECIAL_FLOATS)
    if k < 0.75:
        return rng.uniform(-1e6, 1e6)
    # any float32 bit pattern: NaN payloads, denormals, huge and tiny numbers
    return struct.unpack("<f", struct.pack("<I", rng.getrandbits(32)))[0]


def _bits(rng: random.Random, n: int) -> int:
    return rng.getrandbits(n)


def _signed(rng: random.Random, n: int) -> int:
    return rng.getrandbits(n) - (1 << (n - 1))


def _target(rng: random.Random) -> tuple[int, int]:
    """(target system, target component): mostly the vehicle (1/1) or broadcast."""
    k = rng.random()
    if k < 0.6:
        return 1, 1
    if k < 0.85:
        return 0, 0
    return _bits(rng, 8), _bits(rng, 8)


def garbage_name(rng: random.Random) -> bytes:
    """A param_id of up to 16 random bytes (NULs, non-ASCII, blanks, a real name's prefix)."""
    k = rng.random()
    if k < 0.3:
        return rng.randbytes(rng.randint(0, 16))
    if k < 0.6:
        name = rng.choice(table.TABLE).name
        return (name[:rng.randint(0, len(name))] + rng.choice(("_X", "\xff", " ", "1"))
                ).encode("latin-1")[:16]
    alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789 \t"
    return "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 16))).encode()


# -- MAVLink messages a stranger sends -------------------------------------------------------

def _ftp_payload(rng: random.Random) -> list[int]:
    """A MAVFTP payload: a random header (seq, session, opcode, size, offset) and data."""
    opcode = rng.choice((*range(0, 16), 128, 129, _bits(rng, 8)))
    head = struct.pack("<HBBBBBxI", _bits(rng, 16), rng.choice((0, 1, 2, 3, _bits(rng, 8))),
                       opcode, rng.choice((0, 1, 64, 239, 240, 255, _bits(rng, 8))),
                       _bits(rng, 8), _bits(rng, 8),
                       rng.choice((0, 1, 239, 2**31, 2**32 - 1, _bits(rng, 32))))
    k = rng.random()
    if k < 0.3:
        data = rng.choice((b"/metadata/general.json", b"metadata/parameters.json",
                           b"@PARAM/param.pck", b"/", b"../../etc/passwd", b"metadata/"))
    else:
        data = rng.randbytes(rng.randint(0, 239))
    return list((head + data)[:251].ljust(251, b"\0"))


def random_message(rng: random.Random):
    """A well-formed message of the ground protocols with random fields."""
    ts, tc = _target(rng)
    f = lambda: wild_float(rng)  # noqa: E731
    kind = rng.randrange(19)
    if kind == 0:
        return d.MAVLink_param_set_message(ts, tc, garbage_name(rng), f(), _bits(rng, 8))
    if kind == 1:
        return d.MAVLink_param_request_read_message(ts, tc, garbage_name(rng), _signed(rng, 16))
    if kind == 2:
        return d.MAVLink_param_request_list_message(ts, tc)
    if kind == 3:
        return d.MAVLink_mission_count_message(ts, tc, rng.choice((0, 1, 2, 65535,
                                                                   _bits(rng, 16))),
                                               rng.choice((0, 0, 1, 2, 255, _bits(rng, 8))))
    if kind == 4:
        return d.MAVLink_mission_item_int_message(
            ts, tc, _bits(rng, 16), _bits(rng, 8), rng.choice((16, 17, 18, 19, 21, 178,
                                                              _bits(rng, 16))),
            _bits(rng, 8), _bits(rng, 8), f(), f(), f(), f(), _signed(rng, 32),
            _signed(rng, 32), f(), rng.choice((0, 0, 1, 2, 255)))
    if kind == 5:
        return rng.choice((
            d.MAVLink_mission_clear_all_message(ts, tc, rng.choice((0, 255, _bits(rng, 8)))),
            d.MAVLink_mission_set_current_message(ts, tc, _bits(rng, 16)),
            d.MAVLink_mission_request_list_message(ts, tc, _bits(rng, 8)),
            d.MAVLink_mission_request_int_message(ts, tc, _bits(rng, 16), _bits(rng, 8)),
            d.MAVLink_mission_ack_message(ts, tc, _bits(rng, 8), _bits(rng, 8))))
    if kind in (6, 7, 8):
        cmd = rng.choice((d.MAV_CMD_COMPONENT_ARM_DISARM, d.MAV_CMD_DO_SET_MODE,
                          d.MAV_CMD_SET_MESSAGE_INTERVAL, d.MAV_CMD_GET_MESSAGE_INTERVAL,
                          d.MAV_CMD_REQUEST_MESSAGE, d.MAV_CMD_DO_SET_STANDARD_MODE,
                          d.MAV_CMD_DO_SET_MISSION_CURRENT, d.MAV_CMD_DO_CHANGE_SPEED,
                          d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, _bits(rng, 16)))
        p = [f() for _ in range(7)]
        if cmd == d.MAV_CMD_SET_MESSAGE_INTERVAL:
            p[0] = float(rng.choice((0, 30, 33, 245, 11020, _bits(rng, 24))))
            p[1] = rng.choice((-1.0, 0.0, 1.0, 1e12, -1e12, 3.4e38, math.nan, f()))
        return d.MAVLink_command_long_message(ts, tc, cmd, _bits(rng, 8), *p)
    if kind == 9:
        return d.MAVLink_command_int_message(
            ts, tc, _bits(rng, 8), rng.choice((d.MAV_CMD_DO_SET_MODE, d.MAV_CMD_REQUEST_MESSAGE,
                                               d.MAV_CMD_COMPONENT_ARM_DISARM, _bits(rng, 16))),
            _bits(rng, 8), _bits(rng, 8), f(), f(), f(), f(), _signed(rng, 32),
            _signed(rng, 32), f())
    if kind == 10:
        return d.MAVLink_set_mode_message(ts, _bits(rng, 8), rng.choice((0, 1, 5, 6,
                                                                         _bits(rng, 32))))
    if kind == 11:
        return d.MAVLink_manual_control_message(ts, _signed(rng, 16), _signed(rng, 16),
                                                _signed(rng, 16), _signed(rng, 16),
                                                _bits(rng, 16))
    if kind == 12:
        key = rng.choice((bytes(32), rng.randbytes(32)))
        return d.MAVLink_setup_signing_message(ts, tc, list(key), _bits(rng, 64))
    if kind in (13, 14):
        return d.MAVLink_file_transfer_protocol_message(_bits(rng, 8), ts, tc,
                                                        _ftp_payload(rng))
    if kind == 15:
        return d.MAVLink_heartbeat_message(_bits(rng, 8), _bits(rng, 8), _bits(rng, 8),
                                           _bits(rng, 32), _bits(rng, 8), _bits(rng, 8))
    if kind == 16:
        cls = rng.choice((d.MAVLink_radio_status_message, d.MAVLink_radio_message))
        return cls(_bits(rng, 8), _bits(rng, 8), _bits(rng, 8), _bits(rng, 8),
                   _bits(rng, 8), _bits(rng, 16), _bits(rng, 16))
    if kind == 17:
        return d.MAVLink_ping_message(_bits(rng, 64), _bits(rng, 32), rng.choice((0, 1, 255)),
                                      rng.choice((0, 1, 190)))
    return d.MAVLink_timesync_message(rng.choice((0, _signed(rng, 64))), _signed(rng, 64))


def harmful_message(rng: random.Random, mission_len: int):
    """A valid command that would change the vehicle if it were taken: a parameter in range
    but not in force, disarming, a mode change, the mission cleared or replaced, its current
    item moved, signing turned off, MANUAL_CONTROL."""
    kind = rng.randrange(10)
    if kind == 0:
        p = rng.choice([p for p in table.TABLE if p.name != "SYSID_THISMAV"])
        lo, hi = p.lo, p.hi
        value = float(rng.randint(int(lo), int(hi))) if p.kind is int else rng.uniform(lo, hi)
        return d.MAVLink_param_set_message(1, 1, p.name.encode(), value,
                                           d.MAV_PARAM_TYPE_REAL32)
    if kind == 1:
        return d.MAVLink_param_set_message(1, 1, b"SIGN_REQUIRE", 0.0, d.MAV_PARAM_TYPE_REAL32)
    if kind == 2:
        return d.MAVLink_command_long_message(1, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                              0.0, rng.choice((0.0, 21196.0)), 0, 0, 0, 0, 0)
    if kind == 3:
        return d.MAVLink_command_long_message(1, 1, d.MAV_CMD_DO_SET_MODE, 0,
                                              float(d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                                              float(rng.choice((1, 6))), 0, 0, 0, 0, 0)
    if kind == 4:
        return d.MAVLink_set_mode_message(1, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                          rng.choice((1, 6)))
    if kind == 5:
        return d.MAVLink_mission_clear_all_message(1, 1, 0)
    if kind == 6:
        return d.MAVLink_mission_count_message(1, 1, rng.randint(1, 3), 0)
    if kind == 7:
        return d.MAVLink_mission_set_current_message(1, 1, rng.randrange(max(1, mission_len)))
    if kind == 8:
        return d.MAVLink_setup_signing_message(1, 1, list(bytes(32)), 0)
    return d.MAVLink_manual_control_message(1, 1000, 0, 1000, -1000, 0)


def insider_message(rng: random.Random):
    """A message signed with the vehicle's key that must be refused on its values alone, or
    read without changing anything."""
    k = rng.random()
    if k < 0.45:  # PARAM_SET: no such name, or a value no parameter takes
        if rng.random() < 0.3:
            while True:
                raw = garbage_name(rng)
                name = raw.split(b"\0", 1)[0].decode("ascii", "replace").strip()
                if name not in table.INDEX:
                    break
            return d.MAVLink_param_set_message(1, 1, raw, wild_float(rng), _bits(rng, 8))
        p = rng.choice(table.TABLE)
        bad = [math.nan, math.inf, -math.inf, p.hi * 4.0 + 10.0, p.lo - 4.0 * (abs(p.lo) + 1.0)]
        if p.kind is int:
            bad.append(p.lo + 0.5)
            ptype = rng.choice((d.MAV_PARAM_TYPE_REAL32, d.MAV_PARAM_TYPE_INT32))
        else:
            ptype = rng.choice((d.MAV_PARAM_TYPE_REAL32, _bits(rng, 8)))
        return d.MAVLink_param_set_message(1, 1, p.name.encode(), rng.choice(bad), ptype)
    if k < 0.55:
        return d.MAVLink_param_request_read_message(1, 1, garbage_name(rng), _signed(rng, 16))
    if k < 0.85:
        # MAVFTP: the writing operations among them are refused (a read-only server)
        return d.MAVLink_file_transfer_protocol_message(0, 1, 1, _ftp_payload(rng))
    return rng.choice((
        d.MAVLink_mission_request_int_message(1, 1, _bits(rng, 16), rng.choice((0, 1, 2))),
        d.MAVLink_mission_item_int_message(
            1, 1, _bits(rng, 16), _bits(rng, 8), _bits(rng, 16), _bits(rng, 8), _bits(rng, 8),
            wild_float(rng), wild_float(rng), wild_float(rng), wild_float(rng),
            _signed(rng, 32), _signed(rng, 32), wild_float(rng), 0),
        d.MAVLink_mission_ack_message(1, 1, _bits(rng, 8), rng.choice((0, 1, 2)))))


def with_flags(frame: bytes, flags: int, crc_extra: int) -> bytes:
    """An unsigned MAVLink 2 frame with other incompatibility flags, its CRC made good."""
    n = frame[1]
    body = bytearray(frame[:10 + n])
    body[2] = flags
    crc = mav.dialect.x25crc(bytes(body[1:]))
    crc.accumulate(bytes([crc_extra]))
    return bytes(body) + struct.pack("<H", crc.crc)


def damaged(rng: random.Random, frame: bytes) -> bytes:
    """A frame with one byte changed, or cut short."""
    if rng.random() < 0.5 and len(frame) > 1:
        return frame[:rng.randrange(1, len(frame))]
    b = bytearray(frame)
    i = rng.randrange(len(b))
    b[i] ^= rng.randint(1, 255)
    return bytes(b)


# -- the corpus ------------------------------------------------------------------------------

@dataclass
class Shot:
    """One datagram: its category, the port it goes to and its bytes (or, for the insider,
    how to make them when it goes: signed frames must go in the order they were signed)."""

    category: str
    port: str
    data: bytes | Callable[[], bytes]
    insider: bool = False


@dataclass
class Plan:
    """How many datagrams of each category go to each port."""

    random: dict
    mavlink: dict
    insider: int
    hil_sensors: int
    hil_actuators: int
    crossed: int
    replay: dict

    @property
    def total(self) -> int:
        return (sum(self.random.values()) + sum(self.mavlink.values()) + self.insider
                + self.hil_sensors + self.hil_actuators + 2 * self.crossed
                + sum(self.replay.values()))


class Corpus:
    """The shots of one fuzz, shuffled, from ``seed``.

    ``flight``: the quiet flight (:class:`gcs_tools.sim.Flight`) whose states the spoofed
    sensors copy; ``captured``: the frames of the owner's set-up (:func:`tlog_frames`);
    ``owner_link``: (link id, system, component) of the owner's signing stream, which the
    forgeries imitate; ``key``: the vehicle's key (the insider's); ``other_key``: a key that is
    not the vehicle's.
    """

    def __init__(self, seed: int, plan: Plan, flight, captured: list[bytes], profile,
                 owner_link: tuple[int, int, int], key: bytes, other_key: bytes,
                 mission_len: int):
        self.rng = rng = random.Random(seed)
        self.profile = profile
        self.owner_link = owner_link
        self.other_key = other_key
        self.mission_len = mission_len
        self._strangers = [mav.Codec(s, c) for s, c in ((255, 190), (1, 1), (254, 1),
                                                        (42, 17), (200, 191))]
        self._wrong = [mav.Codec(s, c, key=other_key, link_id=rng.randrange(256))
                       for s, c in ((255, 190), (66, 1), (1, 1))]
        link, sysid, compid = owner_link
        self._forger = mav.Codec(sysid, compid, key=other_key, link_id=link,
                                 clock=lambda: time.time() + 3600.0)
        shots: list[Shot] = []
        for port, n in plan.random.items():
            shots += [Shot("random", port, self.random_bytes()) for _ in range(n)]
        for port, n in plan.mavlink.items():
            shots += [Shot("mavlink", port, self.stranger_frame()) for _ in range(n)]
        self._insider_rng = random.Random(rng.getrandbits(64))
        self._insider = mav.Codec(254, 191, key=key, link_id=201)
        shots += [Shot("insider", "gcs", self.insider_frame, insider=True)
                  for _ in range(plan.insider)]
        sensors, answers = self.hil(flight, plan.hil_sensors + plan.crossed,
                                    plan.hil_actuators + plan.crossed)
        shots += [Shot("hil", "hil", s) for s in sensors[:plan.hil_sensors]]
        shots += [Shot("hil", "sitl", s) for s in sensors[plan.hil_sensors:]]
        shots += [Shot("hil", "sitl", a) for a in answers[:plan.hil_actuators]]
        shots += [Shot("hil", "hil", a) for a in answers[plan.hil_actuators:]]
        for port, n in plan.replay.items():
            shots += [Shot("replay", port, self.replay(captured)) for _ in range(n)]
        rng.shuffle(shots)
        self.shots = shots
        self.counts = Counter((s.category, s.port) for s in shots)

    # -- category 1 ------------------------------------------------------------------------
    def random_bytes(self) -> bytes:
        rng = self.rng
        k = rng.random()
        if k < 0.4:
            return rng.randbytes(rng.randint(0, 600))
        if k < 0.8:
            return bytes([rng.choice((0xFE, 0xFD))]) + rng.randbytes(rng.randint(0, 599))
        frame = rng.choice(self._strangers).encode(random_message(rng))
        return damaged(rng, frame)

    # -- category 2 ------------------------------------------------------------------------
    def stranger_frame(self) -> bytes:
        rng = self.rng
        msg = (harmful_message(rng, self.mission_len) if rng.random() < 0.3
               else random_message(rng))
        k = rng.random()
        if k < 0.65:
            frame = rng.choice(self._strangers).encode(msg)
        elif k < 0.8:
            frame = rng.choice(self._wrong).encode(msg)
        elif k < 0.93:
            frame = self._forger.encode(msg)
        else:
            frame = with_flags(rng.choice(self._strangers).encode(msg),
                               rng.choice((0x02, 0x04, 0x80, 0xFE)), msg.crc_extra)
        if rng.random() < 0.1:  # several in one datagram
            frame += rng.choice(self._strangers).encode(random_message(rng))
        return frame

    def insider_frame(self) -> bytes:
        """Made when sent (from the fuzzing thread): signed now, in order."""
        return self._insider.encode(insider_message(self._insider_rng))

    # -- category 3 ------------------------------------------------------------------------
    def hil(self, flight, n_sensors: int, n_answers: int) -> tuple[list[bytes], list[bytes]]:
        """Sensor datagrams framed as the SITL frames them (its system and component), with
        the quiet flight's states at its own times, as they are and spoiled; and actuator
        answers for every time of the flight."""
        rng = self.rng
        a = flight.arrays()
        sitl = mav.Codec(1, d.MAV_COMP_ID_USER1)
        sensors = []
        for _ in range(n_sensors):
            k = rng.randrange(len(a["t"]))
            t = float(a["t"][k])
            q = frames.quat_from_euler(*a["eta"][k])
            v_b, w_b = a["v_b"][k], a["w_b"][k]
            msgs = mav.encode_sensors(mav.usec(t), a["p"][k], q, v_b, w_b,
                                      float(np.linalg.norm(v_b)), 0.0, 0.0)
            odo, aoa, air, hsq = msgs
            spoil = rng.randrange(8)
            if spoil == 1:
                for m in (odo, aoa, hsq):
                    m.time_usec = 0
            elif spoil == 2:
                for m in (odo, aoa, hsq):
                    m.time_usec += 1000 * 1_000_000
            elif spoil == 3:
                odo.x = odo.y = odo.z = rng.choice((3e38, -3e38))
            elif spoil == 4:
                odo.q = [0.0, 0.0, 0.0, 0.0]
            elif spoil == 5:
                setattr(odo, rng.choice(("x", "vx", "rollspeed", "z")), math.nan)
                air.airspeed = rng.choice((math.nan, air.airspeed))
            elif spoil == 6:
                for m in (odo, aoa, hsq):
                    m.time_usec = _bits(rng, 63)
            elif spoil == 7:
                msgs = msgs[:rng.randint(1, 3)]  # an incomplete set
            if rng.random() < 0.7:  # a session of its own, announced as new or not
                msgs.append(d.MAVLink_named_value_int_message(
                    (odo.time_usec // 1000) & 0xFFFFFFFF,
                    rng.choice((b"HIL_SESS", b"HIL_RESET")), rng.randint(1, 2**24 - 1)))
            sensors.append(sitl.encode_datagram(msgs))
        autopilot = mav.Codec(1, 1)
        steps = int(round(a["t"][-1] * 100.0))
        answers = []
        for i in range(n_answers):
            tu = (i % (steps + 1)) * 10_000
            kind = rng.randrange(4)
            if kind == 0:  # full thrust, surfaces at their limits, armed
                cmd = [1e7, -1e7, 2.0, 1.0, -1.0, 1.0, -1.0]
            else:
                cmd = [rng.uniform(-2e6, 2e6), rng.uniform(-2e6, 2e6), rng.uniform(-2, 2),
                       *(rng.uniform(-1, 1) for _ in range(4))]
            if kind == 3:  # non-finite channels, a period no one announces
                controls = [wild_float(rng) for _ in range(16)]
                msg = d.MAVLink_hil_actuator_controls_message(
                    tu, controls, _bits(rng, 8), rng.choice((0, 1, _bits(rng, 64))))
            else:
                msg = mav.encode_actuators(tu, cmd, self.profile, armed=rng.random() < 0.8,
                                           period_us=rng.choice((0, 10_000, 1_000_000,
                                                                 2**24 - 1)))
                controls = list(msg.controls)
                controls[14] = float(rng.choice((0, rng.randint(1, 2**24 - 1))))  # a session
                msg.controls = controls
            answers.append(autopilot.encode(msg))
        return sensors, answers

    # -- category 4 ------------------------------------------------------------------------
    def replay(self, captured: list[bytes]) -> bytes:
        """A captured frame as it was (the commands weigh more), a bundle of them, or one with
        its signature's timestamp moved on (which the signature no longer covers)."""
        rng = self.rng
        weighty = [f for f in captured if _msgid(f) in _COMMANDS] or captured
        k = rng.random()
        if k < 0.55:
            return rng.choice(weighty if rng.random() < 0.6 else captured)
        if k < 0.75:
            return b"".join(rng.choice(captured) for _ in range(rng.randint(2, 6)))
        frame = bytearray(rng.choice(weighty))
        if frame[2] & mav.IFLAG_SIGNED:
            ts = int.from_bytes(frame[-12:-6], "little") + rng.randint(1, 10**9)
            frame[-12:-6] = (ts % 2**48).to_bytes(6, "little")
        else:
            frame = bytearray(damaged(rng, bytes(frame)))
        return bytes(frame)


def _msgid(frame: bytes) -> int:
    return int.from_bytes(frame[7:10], "little") if len(frame) >= 10 else -1


_COMMANDS = frozenset((d.MAVLINK_MSG_ID_PARAM_SET, d.MAVLINK_MSG_ID_COMMAND_LONG,
                       d.MAVLINK_MSG_ID_SET_MODE, d.MAVLINK_MSG_ID_MISSION_COUNT,
                       d.MAVLINK_MSG_ID_MISSION_ITEM_INT, d.MAVLINK_MSG_ID_MISSION_CLEAR_ALL))
"""The captured frames that would change the vehicle if a replay were taken."""


# -- sending ---------------------------------------------------------------------------------

class Fuzzer(threading.Thread):
    """Send ``shots`` to ``ports`` (name -> UDP port on 127.0.0.1) in batches, batch k of n
    when ``sim_time()`` has reached ``start + k / n * (end - start)``; strangers from
    ``senders`` sockets of their own ports, the insider from one more. Stops early when
    ``stop`` is set. ``flying()`` says whether the flight is still on: :attr:`in_flight` is
    what it said after the last datagram went."""

    def __init__(self, shots: list[Shot], ports: dict[str, int], sim_time, flying,
                 start: float, end: float, senders: int = 48, batch: int = 100):
        super().__init__(name="fuzzer", daemon=True)
        self.shots, self.ports, self.sim_time, self.flying = shots, ports, sim_time, flying
        self.in_flight = None
        self.start_s, self.end_s, self.batch = start, end, batch
        self.stop = threading.Event()
        self.sent = 0
        self.failed = 0
        self.last_sim = None
        self.error: BaseException | None = None
        self._socks = []
        for _ in range(senders + 1):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            self._socks.append(s)
        self.source_ports = {s.getsockname()[1] for s in self._socks}

    def run(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # handed to the test
            self.error = exc
        finally:
            for s in self._socks:
                s.close()

    def _run(self) -> None:
        strangers, insider = self._socks[:-1], self._socks[-1]
        batches = [self.shots[i:i + self.batch] for i in range(0, len(self.shots), self.batch)]
        for k, batch in enumerate(batches):
            due = self.start_s + (self.end_s - self.start_s) * k / len(batches)
            while self.sim_time() < due:
                if self.stop.wait(0.002):
                    return
            for i, shot in enumerate(batch):
                data = shot.data() if callable(shot.data) else shot.data
                sock = insider if shot.insider else strangers[(self.sent + i) % len(strangers)]
                try:
                    sock.sendto(data, ("127.0.0.1", self.ports[shot.port]))
                except OSError:
                    self.failed += 1
            self.sent += len(batch)
            self.last_sim = self.sim_time()
            time.sleep(0)  # let the ground station's thread read its link
        self.in_flight = self.flying()


class Reflector(threading.Thread):
    """A stranger that says HEARTBEAT (unsigned: taken, so it gets the vehicle's streams, as
    any station does) and sends every datagram the vehicle sends it straight back: live
    replays of the vehicle's own genuine, signed frames."""

    def __init__(self, port: int, period: float = 0.5):
        super().__init__(name="reflector", daemon=True)
        self.vehicle = ("127.0.0.1", port)
        self.period = period
        self.stop = threading.Event()
        self.reflected = 0
        self.error: BaseException | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self._hello = mav.Codec(66, 1).encode(d.MAVLink_heartbeat_message(
            d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def run(self) -> None:
        try:
            said = -math.inf
            while not self.stop.is_set():
                now = time.monotonic()
                if now - said >= self.period:
                    self.sock.sendto(self._hello, self.vehicle)
                    said = now
                try:
                    data, addr = self.sock.recvfrom(65536)
                except (socket.timeout, BlockingIOError):
                    continue
                except OSError:
                    continue
                if addr == self.vehicle:
                    self.sock.sendto(data, self.vehicle)
                    self.reflected += 1
        except BaseException as exc:  # handed to the test
            self.error = exc
        finally:
            self.sock.close()
