"""MAVLink 2 message signing: the key, the timestamp and the check of an incoming frame.

The MAVLink message-signing specification (mavlink.io, "Message Signing"): a signed frame has
incompatibility flag 0x01 and 13 more bytes, the link id (1 byte), a timestamp (6 bytes, little
endian, 10 us units since 1 January 2015 GMT) and the first 6 bytes of
``sha256(secret_key + header + payload + CRC + link id + timestamp)``. A receiver drops a signed
frame whose signature does not match, whose timestamp is not above the last one of its stream
``(link id, system, component)``, or, for a stream it has not heard, whose timestamp is more than
one minute (6,000,000 units) behind its own. The receiver's own timestamp is the largest of its
clock, what it has sent and every correctly signed timestamp it has received.

The order of the checks is the C library's (``mavlink_signature_check`` in mavlink_helpers.h):
the signature first, then the stream's timestamp, and only a frame that passes both moves the
stream's timestamp on. pymavlink's ``MAVLink.check_signature`` records the timestamp before it
compares the signature, so there one forged frame with a high timestamp would make the
stream's genuine frames look replayed; that is why the check is here and not left to pymavlink.

The encoding side (the incompatibility flag and the signature block) is pymavlink's
``MAVLink_message.sign_packet``, driven by :class:`airship.io.mavlink.Codec`; this module
imports no pymavlink.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import time

KEY_LEN = 32
"""Bytes in a secret key."""
SIGNATURE_LEN = 13
"""Link id, timestamp and signature: the bytes a signed frame carries after its CRC."""
EPOCH_2015 = 1420070400
"""1 January 2015 GMT in Unix seconds: the signing timestamp's origin."""
TICKS_PER_S = 100_000
"""Timestamp units (10 us) per second."""
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
"""How far behind its own timestamp a receiver takes the first frame of a new stream."""
TIMESTAMP_MAX = 2**48 - 1
MAX_STREAMS = 64
"""Streams remembered (the C library keeps 16); a frame of a further stream is dropped."""

REASONS = ("bad_signature", "replayed", "stale", "too_many_streams")
"""Why a signed frame is dropped, the names of the counters of :class:`Verifier`:
the signature does not match; the timestamp is not above its stream's last one; the first
frame of a stream more than a minute behind; a stream beyond :data:`MAX_STREAMS`."""


def check_key(key) -> bytes | None:
    """``key`` as 32 bytes, or None for no key (None, or 32 zero bytes: signing off, as
    ArduPilot's ``load_signing_key`` and MAVProxy's ``signing remove`` take them).
    ValueError for anything else."""
    if key is None:
        return None
    if not isinstance(key, (bytes, bytearray, memoryview)):
        raise ValueError(f"a signing key is {KEY_LEN} bytes, got {type(key).__name__}")
    key = bytes(key)
    if len(key) != KEY_LEN:
        raise ValueError(f"a signing key is {KEY_LEN} bytes, got {len(key)}")
    return None if not any(key) else key


OWNER_ONLY = 0o600


def load_key_file(path) -> tuple[bytes, str]:
    """``(key, note)``: the 32-byte key of a key file, written as 64 hexadecimal digits
    (``openssl rand -hex 32``) or as the 32 bytes themselves (``head -c 32 /dev/urandom``).
    A file others may read or write is made the owner's only (mode 0600), as the vehicle's
    key store is, and ``note`` says so (else it is empty). ValueError naming the problem: no
    such file, not a key, all zeros (no key), or open to others and not made 0600."""
    try:
        with open(path, "rb") as f:
            raw = f.read(4097)
            mode = stat.S_IMODE(os.fstat(f.fileno()).st_mode)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror})") from None
    key = raw if len(raw) == KEY_LEN else None
    if key is None:
        try:
            key = bytes.fromhex(raw.decode("ascii").strip())
        except (UnicodeDecodeError, ValueError):
            key = b""
    if len(key) != KEY_LEN:
        raise ValueError(f"{path}: not a key (64 hexadecimal digits, or 32 bytes)")
    if not any(key):
        raise ValueError(f"{path}: all zeros, which is no key")
    note = ""
    if mode & ~OWNER_ONLY:
        try:
            os.chmod(path, OWNER_ONLY)
        except OSError as exc:
            raise ValueError(f"{path}: mode {mode:04o} lets others read or write the key, and "
                             f"it cannot be made 0600 ({exc.strerror})") from None
        note = f"{path} was mode {mode:04o}; now 0600"
    return key, note


def clock_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of a Unix time (now by default): 10 us units since 2015."""
    now = time.time() if unix_s is None else unix_s
    return min(TIMESTAMP_MAX, int((max(now, EPOCH_2015) - EPOCH_2015) * TICKS_PER_S))


def signature(key: bytes, signed_part) -> bytes:
    """The 6 signature bytes of a frame whose bytes up to its timestamp are ``signed_part``."""
    return hashlib.sha256(key + bytes(signed_part)).digest()[:6]


class Verifier:
    """One end of a signed link: the key, this end's timestamp and the streams' last ones.

    ``timestamp`` is shared by what this end checks and what it sends (the encoder takes
    :meth:`next_timestamp` for each frame); it starts at the larger of ``timestamp`` (a stored
    one, or SETUP_SIGNING's initial timestamp) and the clock, as the specification asks.
    """

    def __init__(self, key: bytes, timestamp: int = 0, clock=time.time):
        self.key = key
        self.clock = clock
        self.timestamp = min(TIMESTAMP_MAX, max(int(timestamp), clock_timestamp(clock())))
        self.streams: dict[tuple[int, int, int], int] = {}

    def now(self) -> int:
        """This end's timestamp, not behind its clock."""
        self.timestamp = max(self.timestamp, clock_timestamp(self.clock()))
        return self.timestamp

    def next_timestamp(self) -> int:
        """The timestamp for the next frame sent: at least one above the last one used."""
        self.timestamp = max(self.timestamp + 1, clock_timestamp(self.clock()))
        return self.timestamp

    def reserve(self, count: int) -> int:
        """The first of ``count`` consecutive timestamps for frames sent together (one
        datagram), as ``count`` calls of :meth:`next_timestamp` would give them at once."""
        first = max(self.timestamp + 1, clock_timestamp(self.clock()))
        self.timestamp = min(TIMESTAMP_MAX, first + count - 1)
        return first

    def check(self, frame: bytes, src_system: int, src_component: int) -> str | None:
        """None when the signed ``frame`` (its CRC already checked) is genuine and new, and
        then its stream's timestamp moves on; else why it is dropped (one of :data:`REASONS`)."""
        sig = frame[-SIGNATURE_LEN:]
        if not hmac.compare_digest(signature(self.key, frame[:-6]), sig[7:]):
            return "bad_signature"
        stamp = int.from_bytes(sig[1:7], "little")
        stream = (sig[0], src_system, src_component)
        last = self.streams.get(stream)
        if last is None:
            if len(self.streams) >= MAX_STREAMS:
                return "too_many_streams"
            if stamp + NEW_STREAM_WINDOW < self.now():
                return "stale"
        elif stamp <= last:
            return "replayed"
        self.streams[stream] = stamp
        self.timestamp = max(self.timestamp, stamp)
        return None
