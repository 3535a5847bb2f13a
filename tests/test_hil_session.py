"""The HIL link's sessions and its signing.

The SITL names its simulation with a random session id that every sensor datagram carries and
every answer echoes. The autopilot takes the session of the first datagram it hears (so that a
restarted one joins the flight under way) and then no other: a stale SITL's datagrams or a
replay of another flight are counted, said and dropped, and only the SITL's explicit reset
starts a new simulation. With ``--hil-key-file`` on both processes every HIL frame is signed
(MAVLink 2 signing) and the unsigned, the wrongly signed and the replayed are refused and
counted, the flight unchanged to the bit.
"""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from airship.io import hil_wire as W
from airship.io import mavlink as mav
from airship.io import signing
from airship.physics import vehicle as V
from airship.physics.state import Measurement
from autopilot.flight.vehicle import Vehicle
from autopilot.link.gcs import GcsLink
from autopilot.link.hil import Autopilot
from gcs_tools.rig import free_udp_ports
from gcs_tools.sim import fly
from params import table
from sitl.scenarios import get_scenario

DURATION = 30.0
SITL_COMP = mav.dialect.MAV_COMP_ID_USER1
KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(100, 132))


def _cruise(t: float) -> np.ndarray:
    return Measurement(t, (0.0, 0.0, -20000.0), (1.0, 0.0, 0.0, 0.0), (18.0, 0.0, 0.0),
                       (0.0, 0.0, 0.0), 18.0, 0.0, 0.0).values


class _Texts:
    """STATUSTEXTs the autopilot's ground link sends to a port, read on a thread."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.texts: list[str] = []
        self._stop = threading.Event()
        self._codec = mav.Codec()
        self._chunks: dict = {}
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, socket.timeout, OSError):
                continue
            for m in self._codec.decode(data):
                if m.get_type() != "STATUSTEXT":
                    continue
                if not m.id:
                    self.texts.append(str(m.text))
                    continue
                chunks = self._chunks.setdefault(m.id, {})  # a longer text, in chunks
                chunks[m.chunk_seq] = str(m.text)
                if len(str(m.text)) < 50:
                    self.texts.append("".join(chunks[k] for k in sorted(chunks)))
                    del self._chunks[m.id]

    def wait(self, words: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(words in t for t in self.texts):
                return True
            time.sleep(0.02)
        return False

    def close(self):
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


# -- the loop in process, against a SITL's end on its port ------------------------------------

class _Sitl:
    """The SITL's port: datagrams of any session sent to the autopilot, its answers read."""

    def __init__(self, sitl_port: int, hil_port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", sitl_port))
        self.sock.connect(("127.0.0.1", hil_port))
        self.codec = mav.Codec()

    def send(self, data: bytes) -> None:
        self.sock.send(data)

    def answer(self, tu: int, timeout: float):
        """The HIL_ACTUATOR_CONTROLS answering ``tu`` within ``timeout`` s, or None."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.sock.settimeout(max(1e-3, end - time.monotonic()))
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, socket.timeout):
                return None
            except ConnectionRefusedError:
                time.sleep(0.02)
                continue
            for m in self.codec.decode(data):
                if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == tu:
                    return m
        return None

    def exchange(self, link: W.SensorLink, t: float, timeout: float = 1.0):
        tu = mav.usec(t)
        self.send(link.datagram(_cruise(t), tu))
        msg = self.answer(tu, timeout)
        if msg is not None:
            link.answers(self.codec_bytes(msg), tu)  # the link learns it was answered
        return msg

    def first_answer(self, datagram: bytes, tu: int, timeout: float = 60.0):
        """Send ``datagram`` (of time ``tu``) until the autopilot answers it: it is up."""
        deadline = time.monotonic() + timeout
        while True:
            self.send(datagram)
            msg = self.answer(tu, 0.3)
            if msg is not None:
                return msg
            assert time.monotonic() < deadline, "the autopilot never answered"

    @staticmethod
    def codec_bytes(msg) -> bytes:
        return mav.Codec(1, 1).encode(msg)

    def close(self):
        self.sock.close()


@contextlib.contextmanager
def looping(ap: Autopilot, idle_timeout: float, closing=()):
    """``ap.run(idle_timeout)`` on a thread; yields the dict its summary fills when it
    returns. After: the loop stopped and joined, then each of ``closing`` closed, in order."""
    result: dict = {}
    runner = threading.Thread(target=lambda: result.update(ap.run(idle_timeout=idle_timeout)),
                              daemon=True)
    runner.start()
    try:
        yield result
    finally:
        ap.stop = True
        runner.join(10)
        for c in closing:
            c.close()


@pytest.fixture
def loop():
    """The autopilot's loop (armed at the first data, HOLD) on a thread, its ground link
    speaking to a listener; yields (sitl, autopilot, texts, vehicle)."""
    sitl_port, hil_port = free_udp_ports(2)
    texts = _Texts()
    v = Vehicle(V.PAPER_DT, table.load_set("do-bsmc2"), arm_at_first_data=True)
    gcs = GcsLink(v, gcs_port=texts.port)
    ap = Autopilot(v, gcs, hil_port, sitl_port)
    sitl = _Sitl(sitl_port, hil_port)
    with looping(ap, 5.0, closing=(sitl, ap, gcs, texts)) as result:
        yield sitl, ap, texts, v, result


def _stopped(ap, result, timeout: float = 10.0) -> dict:
    ap.stop = True
    end = time.monotonic() + timeout
    while not result and time.monotonic() < end:
        time.sleep(0.02)
    return result


def test_datagrams_of_another_session_are_dropped_counted_and_said(loop):
    """A stale SITL's datagrams (another session, mid-flight), datagrams of no session and,
    after the SITL's explicit reset, the old session's (its very first datagram replayed
    too): none answered, each counted, the flight on; the reset is a new simulation."""
    sitl, ap, texts, v, result = loop
    a = W.SensorLink(mav.Codec(1, SITL_COMP), V.PAPER_DT, session=W.new_session())
    first_a = a.datagram(_cruise(0.0), 0)
    msg = sitl.first_answer(first_a, 0)  # the autopilot is up: the session's first answered
    assert msg.controls[W.SESSION_CHANNEL] == a.session  # the session echoed
    a.answers(sitl.codec_bytes(msg), 0)
    for k in range(1, 21):
        assert sitl.exchange(a, 0.01 * k) is not None
    assert v.armed
    stale = W.SensorLink(mav.Codec(1, SITL_COMP), V.PAPER_DT,
                         session=(a.session % W.SESSION_MAX) + 1)
    stale.reset = 0  # a SITL of an earlier run, mid-flight
    for t in (0.21, 0.22, 300.0):
        stale_tu = mav.usec(t)
        sitl.send(stale.datagram(_cruise(t), stale_tu))
        assert sitl.answer(stale_tu, 0.3) is None, t
    plain = W.SensorLink(mav.Codec(1, SITL_COMP), V.PAPER_DT)  # no session at all
    sitl.send(plain.datagram(_cruise(0.21), mav.usec(0.21)))
    assert sitl.answer(mav.usec(0.21), 0.3) is None
    assert sitl.exchange(a, 0.21) is not None and v.armed  # the flight goes on
    assert texts.wait(f"of another session dropped (last {stale.session:06x}, ours "
                      f"{a.session:06x})", 5.0), texts.texts
    # The SITL's explicit reset: a session announced as new. A new simulation, disarmed.
    b = W.SensorLink(mav.Codec(1, SITL_COMP), V.PAPER_DT, session=W.new_session())
    assert b.session != a.session
    msg = sitl.exchange(b, 0.0)
    assert msg is not None and msg.controls[W.SESSION_CHANNEL] == b.session
    assert not v.armed
    assert texts.wait(f"the SITL started session {b.session:06x}", 5.0), texts.texts
    sitl.send(a.datagram(_cruise(0.22), mav.usec(0.22)))  # the old session: dropped now
    assert sitl.answer(mav.usec(0.22), 0.3) is None
    sitl.send(first_a)  # its start replayed: a session left is never taken back
    assert sitl.answer(0, 0.3) is None
    assert sitl.exchange(b, 0.01) is not None
    stats = _stopped(ap, result)
    assert stats["other_session"] == 6 and stats["sessions"] == 2
    assert stats["session"] == f"{b.session:06x}"


def test_a_fresh_autopilot_joins_the_session_under_way(loop):
    """The SITL owns the session: an autopilot that starts while it flies (a restart in
    flight) takes the session of the first datagram, not announced as new, and answers in it;
    then no other."""
    sitl, ap, texts, v, result = loop
    a = W.SensorLink(mav.Codec(1, SITL_COMP), V.PAPER_DT, session=W.new_session())
    a.reset = 0  # answered long ago, by the autopilot that was killed
    deadline = time.monotonic() + 60
    t = 250.0
    while (msg := sitl.exchange(a, t, 0.3)) is None:
        assert time.monotonic() < deadline
    assert msg.controls[W.SESSION_CHANNEL] == a.session
    assert sitl.exchange(a, t + 0.1) is not None
    other = W.SensorLink(mav.Codec(1, SITL_COMP), V.PAPER_DT, session=W.new_session())
    other.reset = 0
    assert sitl.exchange(other, t + 0.2, 0.3) is None
    assert sitl.exchange(a, t + 0.2) is not None
    stats = _stopped(ap, result)
    assert stats["session"] == f"{a.session:06x}" and stats["sessions"] == 1
    assert stats["other_session"] == 1


# -- the two processes -------------------------------------------------------------------------

def _shared(port: int) -> socket.socket:
    """A socket on a port a process holds, as another process of its user can have one
    (SO_REUSEPORT), sending from the peer's address."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    s.bind(("127.0.0.1", port))
    return s


def _fly_attacked(tmp_path, to_autopilot, to_sitl, args=()):
    """A lockstep flight of DURATION s (paced at most 5 times real time, so that it lasts) in
    which, once the vehicle has armed, datagrams from ``to_autopilot(k)`` reach the autopilot
    from the SITL's own port and ``to_sitl(k)`` the SITL from the autopilot's; (SITL log,
    SITL stats, autopilot stats, SITL stderr, STATUSTEXTs, datagrams sent)."""
    sitl_port, hil_port = free_udp_ports(2)
    texts = _Texts()
    log = tmp_path / "sitl.npz"
    autopilot = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--controller", "do-bsmc2", "--sitl-port",
         str(sitl_port), "--hil-port", str(hil_port), "--idle-timeout", "3",
         "--reference", "helix", "--mode", "AUTO", "--arm", "--telemetry", "off",
         "--gcs-port", str(texts.port), "--gcs-listen-port", "0",
         "--state-dir", str(tmp_path / "state"), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--scenario", "I", "--disturbance-scale", "0.0127",
         "--duration", str(DURATION), "--speedup", "5", "--sitl-port", str(sitl_port),
         "--autopilot-port", str(hil_port), "--log", str(log), "--telemetry", "off", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop, sent = threading.Event(), [0]

    def attack():
        as_sitl, as_autopilot = _shared(sitl_port), _shared(hil_port)
        k = 0
        while not stop.is_set():
            as_sitl.sendto(to_autopilot(k), ("127.0.0.1", hil_port))
            as_autopilot.sendto(to_sitl(k), ("127.0.0.1", sitl_port))
            sent[0] += 2
            k += 1
            time.sleep(0.002)
        as_sitl.close()
        as_autopilot.close()

    attacker = threading.Thread(target=attack, daemon=True)
    try:
        # Armed: both processes hold their HIL ports, and each has heard the other.
        assert texts.wait("Armed in AUTO", 120.0), texts.texts
        time.sleep(0.5)  # the answer that armed has reached the SITL
        attacker.start()
        sitl_out, sitl_err = sitl.communicate(timeout=600)
        stop.set()
        out, err = autopilot.communicate(timeout=60)
    finally:
        stop.set()
        for p in (sitl, autopilot):
            if p.poll() is None:
                p.kill()
        texts.close()
    attacker.join(5)
    assert sitl.returncode == 0, sitl_err
    assert "Traceback" not in sitl_err + err
    f = fly("do-bsmc2", get_scenario("I", disturbance_scale=0.0127), V.PAPER_DT,
            duration=DURATION, wire=True)
    # Every actuator sample the plant took was the autopilot's: the harness flight.
    np.testing.assert_array_equal(np.load(log)["states"][-1], f.final_state)
    return json.loads(sitl_out)["link"], json.loads(out), sitl_err, texts.texts, sent[0]


@pytest.mark.slow
def test_a_stale_sitl_and_a_stale_autopilot_change_nothing(tmp_path):
    """Datagrams of another session from the SITL's own port (a SITL of an earlier run, a
    flight replayed) and answers of another session from the autopilot's, all through the
    flight: the flight is the quiet harness flight to the bit, both processes count them and
    the autopilot says so to its ground stations."""
    stale = W.SensorLink(mav.Codec(1, SITL_COMP), V.PAPER_DT, session=W.new_session())
    stale.reset = 0
    theirs = W.ActuatorLink(mav.Codec(1, 1), V.PAPER_DT)
    bad_cmd = np.array([1e5, 1e5, 0.5, 0.4, -0.4, 0.4, -0.4])

    def to_autopilot(k):
        t = 0.1 * (k % int(DURATION * 10))
        return stale.datagram(_cruise(t), mav.usec(t))

    def to_sitl(k):  # an answer for every time of the flight, full thrust, another session
        tu = (k % int(DURATION * 10)) * 100_000
        return theirs.answer(tu, bad_cmd, True, True, 100_000, session=stale.session)

    sitl, ap, sitl_err, texts, sent = _fly_attacked(tmp_path, to_autopilot, to_sitl)
    assert sent > 100
    assert sitl["session"] == ap["session"] != f"{stale.session:06x}"
    assert ap["sessions"] == 1 and ap["other_session"] > 20, ap
    assert sitl["other_session"] > 20, sitl
    assert any("datagrams of another session dropped" in t for t in texts), texts
    assert "answers of another session dropped" in sitl_err


@pytest.mark.slow
def test_a_signed_hil_link_flies_the_same_and_refuses_unsigned_forged_and_replayed(tmp_path):
    """Both processes with --hil-key-file: every HIL frame signed, the flight the harness's to
    the bit; unsigned frames, frames signed with another key and frames replayed (signed with
    the key, stamped 30 s in the past) sent to both ports are refused, each counted by
    reason, and said."""
    key_file = tmp_path / "hil.key"
    key_file.write_text(KEY.hex() + "\n")
    key_file.chmod(0o600)
    late = time.time

    def sitl_end(key, clock=late):
        return W.SensorLink(mav.Codec(1, SITL_COMP, key=key, clock=clock), V.PAPER_DT,
                            session=W.new_session())

    def autopilot_end(key, clock=late):
        return W.ActuatorLink(mav.Codec(1, 1, key=key, clock=clock), V.PAPER_DT)

    def past():
        return time.time() - 30.0

    sensors = [sitl_end(None), sitl_end(OTHER_KEY), sitl_end(KEY, past)]
    answers = [autopilot_end(None), autopilot_end(OTHER_KEY), autopilot_end(KEY, past)]

    def to_autopilot(k):
        t = 0.1 * (k % int(DURATION * 10))
        return sensors[k % 3].datagram(_cruise(t), mav.usec(t))

    def to_sitl(k):
        tu = (k // 3 % int(DURATION * 10)) * 100_000
        return answers[k % 3].answer(tu, np.full(7, 0.3), True, True, 100_000)

    sitl, ap, sitl_err, texts, sent = _fly_attacked(
        tmp_path, to_autopilot, to_sitl, ["--hil-key-file", str(key_file)])
    assert sent > 100
    assert sitl["hil_signed"] and ap["hil_signed"] and ap["session"] == sitl["session"]
    assert ap["signed"] > 5 * 100 and sitl["signed"] > 100
    for reason in ("unsigned", "bad_signature", "replayed"):
        assert ap[reason] > 20, (reason, ap)
        assert sitl[reason] > 4, (reason, sitl)
    assert ap["other_session"] == 0 and ap["refused"] == {}  # nothing got that far
    assert any("frames refused by signing" in t for t in texts), texts
    assert "frames refused by signing" in sitl_err


# -- the key file --------------------------------------------------------------------------

def test_a_hil_key_file_is_checked_like_the_ground_key(tmp_path):
    path = tmp_path / "k"
    path.write_text(KEY.hex())
    path.chmod(0o644)
    key, note = signing.load_key_file(path)
    assert key == KEY and "mode 0644; now 0600" in note
    assert path.stat().st_mode & 0o777 == 0o600
    assert signing.load_key_file(path) == (KEY, "")
    path.write_bytes(KEY)  # the 32 bytes themselves
    assert signing.load_key_file(path)[0] == KEY
    for text, words in (("zz" * 32, "not a key"), ("00" * 32, "all zeros"), ("ab", "not a key")):
        path.write_text(text)
        with pytest.raises(ValueError, match=words):
            signing.load_key_file(path)
    with pytest.raises(ValueError, match="cannot read"):
        signing.load_key_file(tmp_path / "missing")


@pytest.mark.parametrize("program", ["sitl", "autopilot"])
def test_a_bad_hil_key_file_is_refused_at_start(program, tmp_path):
    bad = tmp_path / "bad.key"
    bad.write_text("00" * 32)
    extra = ["--state-dir", str(tmp_path / "state")] if program == "autopilot" else []
    run = subprocess.run([sys.executable, "-m", "gcs_tools.cli", program, "--hil-key-file",
                          str(bad), "--telemetry", "off", *extra], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 2 and "--hil-key-file" in run.stderr and "all zeros" in run.stderr
