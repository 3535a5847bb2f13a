"""MAVLink 2 signing: the codec's check, the key store, the ground link's policy (a stranger's
commands refused with SIGN_REQUIRE 1, the vehicle unchanged), replays and forged signatures
dropped, and the ``airship signing`` tool, over real UDP against the two processes."""

from __future__ import annotations

import socket
import stat
import time

import pytest

from airship.io import mavlink as mav
from airship.io import signing
from airship.mission.wpl import helix_mission
from airship.physics import vehicle as V
from autopilot.control.modes import home_of
from autopilot.flight.vehicle import HOLD, Vehicle
from autopilot.link import store
from autopilot.link.gcs import GcsLink
from gcs_tools.cli import main as airship
from gcs_tools.cli.signing import passphrase_key
from gcs_tools.ground.client import KEY_FILE_ENV, GroundClient, Timeout
from gcs_tools.rig import last_json
from params import table

d = mav.dialect
KEY = passphrase_key("owner-passphrase")
OTHER = passphrase_key("stranger-passphrase")


def heartbeat():
    return d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


# -- the codec -----------------------------------------------------------------------------

def test_signed_frames_verify_both_ways_with_pymavlink():
    ours = mav.Codec(255, 190, key=KEY, link_id=7)
    frame = ours.encode(heartbeat())
    assert frame[2] & mav.IFLAG_SIGNED and len(frame) == 12 + 9 + signing.SIGNATURE_LEN
    theirs = d.MAVLink(None)
    theirs.signing.secret_key = KEY  # pymavlink's own check of our signature
    assert theirs.decode(bytearray(frame)).get_signed()
    tx = d.MAVLink(None, 1, 1)
    tx.signing.secret_key, tx.signing.sign_outgoing = KEY, True
    tx.signing.timestamp = signing.clock_timestamp()
    rx = mav.Codec(1, 1, key=KEY)
    (m,) = rx.decode(heartbeat().pack(tx))
    assert m.get_signed() and rx.signed == 1


def test_replayed_forged_and_stale_frames_are_dropped_and_counted():
    tx, rx = mav.Codec(255, 190, key=KEY), mav.Codec(1, 1, key=KEY)
    first = tx.encode(heartbeat())
    assert rx.decode(first)[0].get_signed()
    assert rx.decode(first) == [] and rx.replayed == 1
    forged = bytearray(tx.encode(heartbeat()))
    forged[-1] ^= 0x55
    assert rx.decode(bytes(forged)) == [] and rx.bad_signature == 1
    # signed with another key: as bad as garbage
    assert rx.decode(mav.Codec(255, 190, key=OTHER).encode(heartbeat())) == []
    assert rx.bad_signature == 2
    # a new stream more than a minute behind the receiver's clock
    old = mav.Codec(255, 191, key=KEY, clock=lambda: time.time() - 120.0)
    assert rx.decode(old.encode(heartbeat())) == [] and rx.stale == 1
    assert rx.stats()["replayed"] == 1 and rx.received == 1 and rx.bad == 0


def test_a_forged_frame_does_not_advance_its_stream():
    """pymavlink's check_signature notes the timestamp before it compares the signature: one
    forged frame stamped far ahead would make the stream's genuine frames look replayed."""
    tx, rx = mav.Codec(255, 190, key=KEY, link_id=3), mav.Codec(1, 1, key=KEY)
    assert rx.decode(tx.encode(heartbeat()))
    ahead = mav.Codec(255, 190, key=OTHER, link_id=3, clock=lambda: time.time() + 3600.0)
    assert rx.decode(ahead.encode(heartbeat())) == [] and rx.bad_signature == 1
    assert rx.decode(tx.encode(heartbeat()))[0].get_signed()


def test_without_a_key_a_signed_frame_is_taken_unsigned_and_nothing_slows():
    frame = mav.Codec(255, 190, key=KEY).encode(heartbeat())
    rx = mav.Codec(1, 1)
    (m,) = rx.decode(frame)
    assert not m.get_signed() and rx.unsigned == 0 and rx.key is None
    plain = mav.Codec(1, 1).encode(heartbeat())
    assert not plain[2] & mav.IFLAG_SIGNED
    c = mav.Codec(1, 1, key=KEY)
    c.set_key(bytes(32))  # all zeros: off
    assert c.key is None and not c.encode(heartbeat())[2] & mav.IFLAG_SIGNED
    with pytest.raises(ValueError, match="32 bytes"):
        mav.Codec(1, 1, key=b"short")


# -- the key store -------------------------------------------------------------------------

def test_key_store_is_owner_only_and_falls_back_saying_which(tmp_path):
    path = tmp_path / "signing.json"
    store.save_key(path, OTHER, 5)
    store.save_key(path, KEY, 7)
    for p in (path, store.previous(path)):
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert store.load_key(path) == (KEY, 7, "")
    path.write_text(path.read_text().replace("7", "8", 1))  # edited: checksum mismatch
    key, stamp, note = store.load_key(path)
    assert (key, stamp) == (OTHER, 5) and "signing.json.prev" in note
    store.previous(path).write_bytes(b'{"format": "signing", "ver')  # cut off
    key, stamp, note = store.load_key(path)
    assert key is None and "no key (signing off)" in note
    store.save(path, store.SIGNING_FORMAT, {"key": "00" * 32, "timestamp": 1})
    assert store.load_key(path)[0] is None and "not 64 hexadecimal" in store.load_key(path)[2]
    store.save_key(path, KEY, 9)
    path.chmod(0o644)
    key, _, note = store.load_key(path)
    assert key == KEY and "mode 0644" in note and stat.S_IMODE(path.stat().st_mode) == 0o600


def _stamp_of(frame: bytes) -> int:
    return int.from_bytes(frame[-12:-6], "little")


def test_the_signing_timestamp_is_kept_every_minute_and_at_the_end(tmp_path):
    """The specification: the timestamp is saved periodically and on shutdown, so that after a
    restart it never goes back, even where the clock has (here the link's timestamp is set
    1000 s ahead of the clock, as after a clock stepped back)."""
    from autopilot.link.gcs import SIGNING_KEEP_S

    path = tmp_path / "signing.json"
    store.save_key(path, KEY, 0)
    now = [100.0]
    v = Vehicle(V.PAPER_DT, table.load_set("do-bsmc2"))
    gcs = GcsLink(v, gcs_port=9, clock=lambda: now[0], signing_key=KEY, key_path=path)
    try:
        ahead = signing.clock_timestamp() + 1000 * signing.TICKS_PER_S
        gcs.codec._verifier.timestamp = ahead
        now[0] += SIGNING_KEEP_S / 2
        gcs.poll()
        assert gcs._stamps._writer is None and store.load_key(path)[1] == 0  # not yet
        now[0] += SIGNING_KEEP_S / 2
        gcs.poll()
        assert gcs._stamps._writer.flush()  # written by the writer's thread
        key, stamp, _ = store.load_key(path)
        assert key == KEY and stamp >= ahead  # what it had sent (its HEARTBEAT) included
        for _ in range(5):
            last = _stamp_of(gcs.codec.encode(heartbeat()))
        assert last > ahead and store.load_key(path)[1] < last
    finally:
        gcs.close()  # the end: the last timestamp kept
    key, stamp, note = store.load_key(path)
    assert key == KEY and stamp >= last and note == ""
    again = GcsLink(v, gcs_port=9, signing_key=key, signing_timestamp=stamp, key_path=path)
    try:
        assert _stamp_of(again.codec.encode(heartbeat())) > last
    finally:
        again.close()
    # Without a key nothing is written.
    off = tmp_path / "off.json"
    quiet = GcsLink(v, gcs_port=9, clock=lambda: now[0], key_path=off)
    now[0] += 2 * SIGNING_KEEP_S
    quiet.poll()
    quiet.close()
    assert not off.exists()


# -- the policy, in process ----------------------------------------------------------------

def test_only_trusted_traffic_keeps_a_station_heard_for_the_failsafe():
    v = Vehicle(V.PAPER_DT, {**table.load_set("do-bsmc2"), "SIGN_REQUIRE": 1})
    gcs = GcsLink(v, gcs_port=9, signing_key=KEY)
    port = gcs.sock.getsockname()[1]
    try:
        with GroundClient(port=port, signing_key=None) as stranger, \
                GroundClient(port=port, signing_key=KEY) as owner:
            stranger.send(heartbeat())
            stranger.send(d.MAVLink_param_request_list_message(1, 1))
            time.sleep(0.05)
            gcs.poll()
            addr = stranger.sock.getsockname()
            assert addr in gcs.seen and addr not in gcs.heard and not gcs.routes
            assert gcs.refusals == {"PARAM_REQUEST_LIST": 1}
            owner.send(heartbeat())
            time.sleep(0.05)
            gcs.poll()
            assert owner.sock.getsockname() in gcs.heard and (255, 190) in gcs.routes
    finally:
        gcs.close()


def test_the_vehicles_own_signed_frames_sent_back_are_not_a_station():
    """A stranger that reflects the vehicle's own signed telemetry passes the signature check
    (same key, a stream new to the vehicle): the frames are dropped and counted, the stranger is
    never heard (it cannot hold the ground-station failsafe off) and takes no route."""
    v = Vehicle(V.PAPER_DT, {**table.load_set("do-bsmc2"), "SIGN_REQUIRE": 1})
    gcs = GcsLink(v, gcs_port=9, signing_key=KEY)
    port = gcs.sock.getsockname()[1]
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.settimeout(2.0)
            s.sendto(mav.Codec(66, 1).encode(heartbeat()), ("127.0.0.1", port))
            for _ in range(20):
                gcs.poll()
                time.sleep(0.02)
            frame = s.recv(65536)  # the vehicle's own signed frame, to the stranger
            assert mav.Codec(255, 190, key=KEY).decode(frame)[0].get_signed()
            s.sendto(frame, ("127.0.0.1", port))
            time.sleep(0.05)
            gcs.poll()
            assert s.getsockname() not in gcs.heard and not gcs.routes
            assert gcs.link_stats()["own_frames"] >= 1
            assert gcs._link_errors()[0] >= 1
    finally:
        gcs.close()


# -- the two processes ---------------------------------------------------------------------

def _raw(port: int, data: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(data, ("127.0.0.1", port))


def _sys_status(g: GroundClient):
    g.wait("SYS_STATUS", None, 5)  # the one under way may predate the last frame
    return g.wait("SYS_STATUS", None, 5)


@pytest.fixture
def signed_rig(rig, tmp_path, monkeypatch):
    """Both processes, the vehicle's key installed from its command line and the rig's ground
    client signing with it (the key file named as ``airship --signing-key-file`` names it)."""
    key_file = tmp_path / "owner.key"
    key_file.write_text(KEY.hex() + "\n")
    monkeypatch.setenv(KEY_FILE_ENV, str(key_file))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    r = rig(autopilot_args=["--signing-key-file", str(key_file)])
    return r


def test_with_signing_required_a_stranger_changes_nothing(signed_rig):
    r = signed_rig
    owner = r.ground
    assert owner.heartbeat.get_signed()  # the vehicle signs what it sends
    assert owner.param_set("SIGN_REQUIRE", 1)[1] == ""
    port = r.listen_port
    with GroundClient(port=port, signing_key=None) as stranger:
        stranger.wait_heartbeat(10)  # HEARTBEAT is taken unsigned: it still gets the streams
        stranger.send(d.MAVLink_param_set_message(1, 1, b"VEL_K3", 2.5,
                                                  d.MAV_PARAM_TYPE_REAL32))
        with pytest.raises(Timeout):
            stranger.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout=1.0)
        with pytest.raises(Timeout):
            stranger.command(d.MAV_CMD_DO_SET_MODE, 1.0, 5.0, timeout=1.0)
        stranger.send(d.MAVLink_set_mode_message(1, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5))
        stranger.send(d.MAVLink_manual_control_message(1, 500, 0, 1000, 500, 0))
        with pytest.raises(Timeout):
            stranger.mission_upload(helix_mission(home_of(table.defaults()), turns=0.25),
                                    timeout=1.0)
        with pytest.raises(Timeout):  # reads refused too
            stranger.param_get("VEL_K3", timeout=1.0)
        time.sleep(1.1)  # the refusals' STATUSTEXT: at most one a second
        stranger.send(d.MAVLink_setup_signing_message(1, 1, list(OTHER), 0))
        stranger.wait("STATUSTEXT", lambda m: "SETUP_SIGNING" in str(m.text), 3)
        assert any("unsigned, SIGN_REQUIRE is 1" in t for t in stranger.texts)
        assert any("SETUP_SIGNING refused: not signed" in t for t in stranger.texts)
    with GroundClient(port=port, signing_key=OTHER) as wrong:  # a key, but not the vehicle's
        wrong.send(d.MAVLink_param_set_message(1, 1, b"VEL_K3", 2.5, d.MAV_PARAM_TYPE_REAL32))
        wrong.send(d.MAVLink_setup_signing_message(1, 1, list(OTHER), 0))
        with pytest.raises(Timeout):
            wrong.wait_heartbeat(1.0)  # dropped unread: not even a station
    # A signed PARAM_SET, replayed later, and one with a garbage signature.
    frame = owner.codec.encode(d.MAVLink_param_set_message(1, 1, b"VEL_K3", 2.5,
                                                           d.MAV_PARAM_TYPE_REAL32))
    owner.sock.sendto(frame, owner.vehicle)
    owner.wait("PARAM_VALUE", lambda m: m.param_id == "VEL_K3" and m.param_value == 2.5, 5)
    assert owner.param_set("VEL_K3", 4.0)[1] == ""
    _raw(port, frame)
    garbage = bytearray(owner.codec.encode(d.MAVLink_param_set_message(
        1, 1, b"VEL_K3", 3.5, d.MAV_PARAM_TYPE_REAL32)))
    garbage[-3:] = b"\x00\x00\x00"
    _raw(port, bytes(garbage))
    status = _sys_status(owner)
    assert status.errors_count1 >= 6 and status.errors_comm >= 2
    assert owner.param_get("VEL_K3") == 4.0 and owner.param_get("SIGN_REQUIRE") == 1
    hb = owner.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 5)
    assert hb.get_signed() and hb.custom_mode == HOLD
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert owner.mission_download() == []
    assert owner.command(d.MAV_CMD_REQUEST_MESSAGE, 148).result == d.MAV_RESULT_ACCEPTED
    r.stop()
    stats = last_json(r.log_text("autopilot"))["signing"]
    assert stats["bad_signature"] >= 3 and stats["replayed"] >= 1
    refused = stats["refused_unsigned"]
    for mid in ("PARAM_SET", "COMMAND_LONG", "SET_MODE", "MANUAL_CONTROL", "MISSION_COUNT",
                "PARAM_REQUEST_READ", "SETUP_SIGNING"):
        assert refused.get(mid, 0) >= 1, (mid, refused)


def test_airship_signing_sets_changes_and_removes_the_key(rig, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.delenv(KEY_FILE_ENV, raising=False)
    r = rig()
    port = ["--port", str(r.listen_port), "--timeout", "10"]
    kept = tmp_path / "config" / "airship" / "signing" / f"127.0.0.1-{r.listen_port}.json"
    assert airship(["signing", "setup", "first-passphrase", *port]) == 0
    assert stat.S_IMODE(kept.stat().st_mode) == 0o600
    assert store.load_key(kept)[0] == passphrase_key("first-passphrase")
    vehicle_key = r.dir / "state" / "signing.json"
    assert store.load_key(vehicle_key)[0] == passphrase_key("first-passphrase")
    # A change is signed with the key kept so far; the tools then sign with the new one.
    assert airship(["signing", "setup", "second-passphrase", *port]) == 0
    assert airship(["param", "set", "SIGN_REQUIRE", "1", *port]) == 0
    with GroundClient(port=r.listen_port) as g:  # the key kept for this port
        assert g.codec.key == passphrase_key("second-passphrase")
        assert g.param_set("VEL_K3", 3.5)[1] == ""
    with GroundClient(port=r.listen_port, signing_key=None) as stranger:
        with pytest.raises(Timeout):
            stranger.param_get("VEL_K3", timeout=1.0)
    assert airship(["param", "set", "SIGN_REQUIRE", "0", *port]) == 0
    assert airship(["signing", "off", *port]) == 0
    assert store.load_key(vehicle_key)[0] is None and store.load_key(kept)[0] is None
    r.ground.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                  and not m.get_header().incompat_flags & mav.IFLAG_SIGNED, 5)


@pytest.mark.parametrize("argv, words", [
    (["signing", "setup"], "give a PASSPHRASE or --key-file"),
    (["signing", "setup", "two words"], "no blanks"),
    (["signing", "setup", "café"], "printable ASCII"),
    (["signing", "setup", ""], "empty"),
    (["signing", "setup", "pass", "--key-file", "k"], "one of them"),
    (["signing", "setup", "--key-file", "{missing}"], "cannot read"),
    (["signing", "setup", "--key-file", "{hex:zz}"], "not a key"),
    (["signing", "setup", "--key-file", "{hex:" + "00" * 32 + "}"], "airship signing off"),
    (["signing", "setup", "pass", "--port", "0"], "port"),
    (["signing", "bogus"], "invalid choice"),
])
def test_airship_signing_bad_arguments_exit_2_naming_the_problem(argv, words, tmp_path,
                                                                 capsys):
    args = []
    for a in argv:
        if a == "{missing}":
            a = str(tmp_path / "missing.key")
        elif a.startswith("{hex:"):
            (tmp_path / "k.key").write_text(a[5:-1])
            a = str(tmp_path / "k.key")
        args.append(a)
    try:
        code = airship(args)
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err
