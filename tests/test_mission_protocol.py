"""The vehicle side of the MAVLink mission protocol (autopilot/link/missions.py).

The server is driven directly, with a fake clock. Every message in either direction goes
through real ``mav.Codec`` encode + decode, so what is checked is what would be on the wire.
Sequences follow mavlink.io/en/services/mission.html.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import replace

import pytest

from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from airship.mission import items as ms
from airship.mission.items import MissionItem
from autopilot.link import store
from autopilot.link.missions import MissionServer

D = mav.dialect
GCS = (255, 190)       # MAVProxy / pymavlink scripts
MAVSDK = (245, 190)    # docs/ground-stations.md: MAVSDK's ids
HOME = geo.Home(47.0, 8.0, 500.0)
A = D.MAV_MISSION_ACCEPTED


def _mission():
    return [
        # yaw NaN: "use the system default" (allowed by check_item; item_at wants finite)
        replace(ms.item_at([0.0, 0.0, -100.0], HOME, param2=30.0), param4=math.nan),
        MissionItem(ms.DO_CHANGE_SPEED, frame=ms.FRAME_MISSION, param1=0.0, param2=12.5),
        ms.item_at([2000.0, 1000.0, -120.0], HOME, ms.NAV_LOITER_TURNS, param1=2.0,
                   param3=-500.0),
        ms.item_at([-3000.0, 500.0, -80.0], HOME, relative=False, param1=10.0),
    ]


class Link:
    """The server behind a real MAVLink 2 link: ground codecs per sender, one vehicle codec."""

    def __init__(self, server: MissionServer):
        self.server = server
        self.vehicle = mav.Codec(src_system=server.sysid, src_component=server.compid)
        self.grounds: dict[tuple[int, int], mav.Codec] = {}
        self.t = 100.0

    def _ground(self, src):
        if src not in self.grounds:
            self.grounds[src] = mav.Codec(src_system=src[0], src_component=src[1])
        return self.grounds[src]

    def _out(self, out):
        """What the server returned, encoded by the vehicle and decoded by a ground."""
        for _, dest in out:
            assert dest is None or (isinstance(dest, tuple) and len(dest) == 2)
        data = self.vehicle.encode_datagram([m for m, _ in out])
        decoded = mav.Codec(src_system=200, src_component=1).decode(data)
        assert [m.get_type() for m in decoded] == [m.get_type() for m, _ in out]
        for m, dest in zip(decoded, (d for _, d in out), strict=True):
            h = m.get_header()
            assert (h.srcSystem, h.srcComponent) == (1, 1)
            if hasattr(m, "target_system"):  # addressed: to whoever it is for
                assert dest is not None and (m.target_system, m.target_component) == dest
        return list(zip(decoded, (d for _, d in out), strict=True))

    def send(self, msg, src=GCS):
        (m,) = self.vehicle.decode(self._ground(src).encode(msg))
        h = m.get_header()
        return self._out(self.server.handle(m, (h.srcSystem, h.srcComponent), self.t))

    def poll(self, dt=0.0):
        self.t += dt
        return self._out(self.server.poll(self.t))


def make(tmp_path=None, **kw):
    log = {"texts": [], "changes": [], "currents": []}

    def say(severity, text):
        mav.Codec().statustext(severity, text)  # encodable as STATUSTEXT (chunks)
        log["texts"].append((severity, text))

    path = None if tmp_path is None else str(tmp_path / "mission.json")
    server = MissionServer(path, statustext=say, on_change=log["changes"].append,
                           on_current=log["currents"].append, **kw)
    return Link(server), log


def item_int(seq, it: MissionItem, src=(1, 1), mission_type=0):
    return D.MAVLink_mission_item_int_message(
        src[0], src[1], seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
        it.param3, it.param4, it.x, it.y, it.z, mission_type)


def item_float(seq, it: MissionItem, lat=None, lon=None):
    scale = 1e-7 if it.is_nav else 1.0
    return D.MAVLink_mission_item_message(
        1, 1, seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2, it.param3,
        it.param4, it.x * scale if lat is None else lat, it.y * scale if lon is None else lon,
        it.z, 0)


def count(n, mission_type=0):
    return D.MAVLink_mission_count_message(1, 1, n, mission_type)


def upload(link, items, src=GCS, legacy=False):
    """A GCS uploading: answer each MISSION_REQUEST_INT; the vehicle's final answer."""
    out = link.send(count(len(items)), src)
    while True:
        assert out, "the vehicle stopped answering"
        msg, dest = out[0]
        if msg.get_type() != "MISSION_REQUEST_INT":
            return out
        assert dest == src and msg.mission_type == 0
        it = items[msg.seq]
        out = link.send(item_float(msg.seq, it) if legacy else item_int(msg.seq, it), src)


def download(link, src=GCS):
    (c, dest), = link.send(D.MAVLink_mission_request_list_message(1, 1, 0), src)
    assert c.get_type() == "MISSION_COUNT" and dest == src and c.mission_type == 0
    got = []
    for seq in range(c.count):
        (m, dest), = link.send(D.MAVLink_mission_request_int_message(1, 1, seq, 0), src)
        assert m.get_type() == "MISSION_ITEM_INT" and m.seq == seq and dest == src
        assert m.mission_type == 0
        got.append(m)
    assert link.send(D.MAVLink_mission_ack_message(1, 1, A, 0), src) == []
    return got


def as_item(m) -> MissionItem:
    return MissionItem(m.command, m.frame, m.param1, m.param2, m.param3, m.param4, m.x, m.y,
                       m.z, m.autocontinue)


def same(a: MissionItem, b: MissionItem) -> bool:
    """Equal field by field after float32 (NaN equal to NaN)."""
    def f32(v):
        return struct.unpack("<f", struct.pack("<f", v))[0]

    for name in ms.MissionItem.__dataclass_fields__:
        u, v = getattr(a, name), getattr(b, name)
        if isinstance(u, float) or isinstance(v, float):
            u, v = f32(float(u)), f32(float(v))
            if not (u == v or (math.isnan(u) and math.isnan(v))):
                return False
        elif u != v:
            return False
    return True


def assert_mission(link, items, src=GCS):
    got = [as_item(m) for m in download(link, src)]
    assert len(got) == len(items)
    assert all(same(g, it) for g, it in zip(got, items, strict=True)), (got, items)


def acked(out, result, src=GCS, mission_type=0):
    msg, dest = out[0]
    assert msg.get_type() == "MISSION_ACK", out
    assert (msg.type, msg.mission_type, dest) == (result, mission_type, src)
    return True


# ---------------------------------------------------------------------------------------------
# Upload and download.


def test_upload_download_round_trip(tmp_path):
    link, log = make(tmp_path)
    items = _mission()
    out = upload(link, items)
    assert acked(out, A)
    (cur, dest), = out[1:]
    assert cur.get_type() == "MISSION_CURRENT" and dest is None
    assert (cur.seq, cur.total) == (0, len(items))
    assert len(log["changes"]) == 1 and len(log["changes"][0]) == len(items)
    assert all(same(a, b) for a, b in zip(link.server.items, items, strict=True))
    got = download(link)
    assert [m.current for m in got] == [1, 0, 0, 0]
    assert all(same(as_item(m), it) for m, it in zip(got, items, strict=True))
    assert not link.server.uploading and log["texts"] == []


def test_mavsdk_requester_gets_everything_addressed_to_it(tmp_path):
    link, _ = make(tmp_path)
    items = _mission()
    out = upload(link, items, src=MAVSDK)
    assert acked(out, A, src=MAVSDK)
    got = download(link, src=MAVSDK)  # download() checks target (245, 190) on each item
    assert all(m.target_system == 245 and m.target_component == 190 for m in got)
    assert len(got) == len(items)


def test_legacy_float_items_upload_and_download(tmp_path):
    link, _ = make(tmp_path)
    items = _mission()
    assert acked(upload(link, items, legacy=True), A)
    for have, want in zip(link.server.items, items, strict=True):
        # float32 degrees carry latitude to about 4e-6 deg (40 degE7)
        assert abs(have.x - want.x) <= 40 and abs(have.y - want.y) <= 40
        assert have.command == want.command and have.frame == want.frame
    (m, dest), = link.send(D.MAVLink_mission_request_message(1, 1, 2, 0))
    assert m.get_type() == "MISSION_ITEM" and dest == GCS and m.seq == 2
    assert m.x == pytest.approx(link.server.items[2].x * 1e-7, abs=1e-5)
    (m, _), = link.send(D.MAVLink_mission_request_message(1, 1, 1, 0))
    assert m.command == ms.DO_CHANGE_SPEED and m.param2 == 12.5


def test_download_out_of_range_is_invalid_sequence(tmp_path):
    link, _ = make(tmp_path)
    upload(link, _mission()[:2])
    out = link.send(D.MAVLink_mission_request_int_message(1, 1, 2, 0))
    assert acked(out, D.MAV_MISSION_INVALID_SEQUENCE)
    out = link.send(D.MAVLink_mission_request_message(1, 1, 7, 0), MAVSDK)
    assert acked(out, D.MAV_MISSION_INVALID_SEQUENCE, src=MAVSDK)


def test_empty_mission_downloads_as_count_zero():
    link, _ = make()
    assert download(link) == []
    cur = link.server.mission_current_msg()
    assert (cur.total, cur.mission_state) == (65535, D.MISSION_STATE_NO_MISSION)


# ---------------------------------------------------------------------------------------------
# Clear and current item.


def test_clear_all_and_count_zero(tmp_path):
    link, log = make(tmp_path)
    upload(link, _mission())
    out = link.send(D.MAVLink_mission_clear_all_message(1, 1, 0))
    assert acked(out, A)
    assert out[1][0].get_type() == "MISSION_CURRENT" and out[1][0].total == 65535
    assert link.server.items == [] and log["changes"][-1] == []
    assert store.load(tmp_path / "mission.json", "mission")["items"] == []
    assert download(link) == []
    upload(link, _mission())
    assert acked(upload(link, []), A)  # "an empty mission ... same effect as clearing"
    assert link.server.items == [] and len(log["changes"]) == 4
    # MAV_MISSION_TYPE_ALL clears all plans: the mission is the only one; ack echoes 255
    out = link.send(D.MAVLink_mission_clear_all_message(1, 1, D.MAV_MISSION_TYPE_ALL))
    assert acked(out, A, mission_type=D.MAV_MISSION_TYPE_ALL)


def test_set_current(tmp_path):
    link, log = make(tmp_path)
    upload(link, _mission())
    (cur, dest), = link.send(D.MAVLink_mission_set_current_message(1, 1, 2))
    assert dest is None and (cur.seq, cur.total) == (2, 4)
    assert link.server.current == 2 and log["currents"] == [2]
    assert [m.current for m in download(link)] == [0, 0, 1, 0]
    assert link.send(D.MAVLink_mission_set_current_message(1, 1, 4)) == []
    assert link.server.current == 2 and "no item 4" in log["texts"][-1][1]
    assert link.server.set_current(1) and not link.server.set_current(-1)
    assert not link.server.set_current(99) and link.server.current == 1
    assert link.server.mission_current_msg().seq == 1
    assert store.load(tmp_path / "mission.json", "mission")["current"] == 1
    # a new mission starts again at item 0
    upload(link, _mission()[:2])
    assert link.server.current == 0 and log["currents"][-1] == 0


def test_mission_current_and_item_reached_are_valid_messages():
    link, _ = make()
    upload(link, _mission())
    server = link.server
    out = link._out([(server.mission_current_msg(mission_state=D.MISSION_STATE_ACTIVE,
                                                 mission_mode=1), None),
                     (server.item_reached_msg(3), None)])
    cur, reached = out[0][0], out[1][0]
    assert (cur.seq, cur.total, cur.mission_state, cur.mission_mode) == (0, 4, 3, 1)
    assert reached.get_type() == "MISSION_ITEM_REACHED" and reached.seq == 3
    assert server.mission_current_msg().mission_state == D.MISSION_STATE_UNKNOWN
    with pytest.raises(ValueError):
        server.item_reached_msg(-1)


# ---------------------------------------------------------------------------------------------
# Refused uploads leave the old mission.


def test_unsupported_command_keeps_previous_mission(tmp_path):
    link, log = make(tmp_path)
    old = _mission()
    upload(link, old)
    takeoff = MissionItem(22, x=old[0].x, y=old[0].y, z=50.0)  # MAV_CMD_NAV_TAKEOFF
    out = upload(link, [old[0], takeoff, old[2]])
    assert acked(out, D.MAV_MISSION_UNSUPPORTED) and len(out) == 1
    assert not link.server.uploading
    severity, text = log["texts"][-1]
    assert "item 1" in text and "NAV_TAKEOFF" in text and "22" in text
    assert severity == D.MAV_SEVERITY_WARNING
    assert len(log["changes"]) == 1
    assert_mission(link, old)
    restarted, _ = make(tmp_path)
    assert all(same(a, b) for a, b in zip(restarted.server.items, old, strict=True))


def test_nan_latitude_through_legacy_item(tmp_path):
    link, log = make(tmp_path)
    old = _mission()[:1]
    upload(link, old)
    link.send(count(2))
    (req, _), = link.send(item_float(0, _mission()[0]))
    assert req.seq == 1
    out = link.send(item_float(1, _mission()[3], lat=math.nan))
    assert acked(out, D.MAV_MISSION_INVALID_PARAM5_X)
    assert "latitude" in log["texts"][-1][1]
    link.send(count(1))
    out = link.send(item_float(0, _mission()[0], lon=math.inf))
    assert acked(out, D.MAV_MISSION_INVALID_PARAM6_Y)
    assert_mission(link, old)


@pytest.mark.parametrize("frame,ok", [(D.MAV_FRAME_LOCAL_NED, False), (D.MAV_FRAME_MISSION, False),
                                      (D.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, False),
                                      (D.MAV_FRAME_GLOBAL_RELATIVE_ALT, True),
                                      (D.MAV_FRAME_GLOBAL, True)])
def test_frames(frame, ok):
    link, _ = make()
    wp = _mission()[0]
    out = upload(link, [MissionItem(**{**wp.__dict__, "frame": frame})])
    assert acked(out, A if ok else D.MAV_MISSION_UNSUPPORTED_FRAME)
    assert len(link.server.items) == int(ok)


def test_too_many_items_no_space(tmp_path):
    link, log = make(tmp_path, max_items=4)
    old = _mission()[:2]
    upload(link, old)
    out = link.send(count(5))
    assert acked(out, D.MAV_MISSION_NO_SPACE) and len(out) == 1
    assert not link.server.uploading and "limit is 4" in log["texts"][-1][1]
    assert_mission(link, old)
    assert acked(upload(link, _mission()), A)  # exactly max_items is fine


def test_abandoned_upload_retries_then_gives_up(tmp_path):
    link, log = make(tmp_path, item_timeout=1.5, retries=5)
    old = _mission()[:2]
    upload(link, old)
    new = _mission()
    link.send(count(4))
    (req, _), = link.send(item_int(0, new[0]))
    assert req.seq == 1
    t0 = link.t  # item 0 arrived: item 1 is due by t0 + 1.5
    assert link.poll(1.4) == []  # not yet overdue
    for k in range(1, 6):  # re-requested 5 times, 1.5 s apart
        link.t = t0 + 1.5 * k + 1e-6
        (m, dest), = link.poll()
        assert m.get_type() == "MISSION_REQUEST_INT" and m.seq == 1 and dest == GCS
        assert link.poll(1.4) == [] and link.server.uploading
    link.t = t0 + 1.5 * 6 + 1e-6
    out = link.poll()
    assert acked(out, D.MAV_MISSION_OPERATION_CANCELLED)
    assert not link.server.uploading and link.poll(10.0) == []
    assert "timed out" in log["texts"][-1][1] and "unchanged" in log["texts"][-1][1]
    assert_mission(link, old)
    # the partner's late item 1 is told again that the upload is over
    assert acked(link.send(item_int(1, new[1])), D.MAV_MISSION_OPERATION_CANCELLED)
    assert link.send(item_int(2, new[2])) == []  # other strays: ignored
    assert len(log["changes"]) == 1


def test_progress_resets_the_retries():
    link, _ = make(item_timeout=1.0, retries=1)
    new = _mission()
    link.send(count(4))
    for seq in range(3):
        (m, _), = link.poll(1.0)  # one re-request per item is allowed
        assert m.seq == seq
        (m, _), = link.send(item_int(seq, new[seq]))
        assert m.seq == seq + 1
    assert acked(link.send(item_int(3, new[3])), A)


def test_duplicate_and_out_of_order_items():
    link, log = make()
    new = _mission()
    (m, _), = link.send(count(4))
    assert m.seq == 0
    (m, _), = link.send(item_int(0, new[0]))
    assert m.seq == 1
    (m, _), = link.send(item_int(0, new[0]))  # a repeat: re-request the wanted one
    assert m.get_type() == "MISSION_REQUEST_INT" and m.seq == 1
    (m, _), = link.send(item_int(2, new[2]))  # ahead of sequence: dropped, re-requested
    assert m.seq == 1
    (m, _), = link.send(item_int(9, new[2]))
    assert m.seq == 1
    for seq in (1, 2):
        (m, _), = link.send(item_int(seq, new[seq]))
        assert m.seq == seq + 1
    out = link.send(item_int(3, new[3]))
    assert acked(out, A)
    assert all(same(a, b) for a, b in zip(link.server.items, new, strict=True))
    # the final ACK was lost: the GCS re-sends the last item and hears ACCEPTED again
    assert acked(link.send(item_int(3, new[3])), A)
    assert len(log["changes"]) == 1


def test_count_again_restarts_and_other_partner_is_denied():
    link, log = make()
    new = _mission()
    link.send(count(4))
    link.send(item_int(0, new[0]))
    (m, dest), = link.send(count(2))  # the same partner starts over
    assert m.seq == 0 and dest == GCS
    out = link.send(count(3), MAVSDK)  # another one while busy
    assert acked(out, D.MAV_MISSION_DENIED, src=MAVSDK)
    out = link.send(D.MAVLink_mission_clear_all_message(1, 1, 0), MAVSDK)
    assert acked(out, D.MAV_MISSION_DENIED, src=MAVSDK)
    assert "in progress" in log["texts"][-1][1]
    assert link.send(item_int(0, new[0]), MAVSDK) == []  # not its transfer
    (m, _), = link.send(item_int(0, new[0]))
    assert m.seq == 1
    assert acked(link.send(item_int(1, new[1])), A)
    assert len(link.server.items) == 2
    assert acked(upload(link, new[:1], src=MAVSDK), A, src=MAVSDK)  # free again


def test_partner_error_ack_cancels_upload(tmp_path):
    link, log = make(tmp_path)
    old = _mission()[:1]
    upload(link, old)
    link.send(count(3))
    link.send(item_int(0, _mission()[1]))
    # another system's ACK does not touch the upload
    assert link.send(D.MAVLink_mission_ack_message(1, 1, 15, 0), MAVSDK) == []
    assert link.server.uploading
    out = link.send(D.MAVLink_mission_ack_message(1, 1, D.MAV_MISSION_OPERATION_CANCELLED, 0))
    assert out == [] and not link.server.uploading and link.poll(30.0) == []
    assert_mission(link, old)


def test_fence_and_rally_refused(tmp_path):
    link, _ = make(tmp_path)
    old = _mission()[:2]
    upload(link, old)
    fence, rally = D.MAV_MISSION_TYPE_FENCE, D.MAV_MISSION_TYPE_RALLY
    out = link.send(count(3, mission_type=fence))
    assert acked(out, D.MAV_MISSION_UNSUPPORTED, mission_type=fence) and len(out) == 1
    out = link.send(D.MAVLink_mission_request_list_message(1, 1, rally))
    assert acked(out, D.MAV_MISSION_UNSUPPORTED, mission_type=rally)
    out = link.send(D.MAVLink_mission_clear_all_message(1, 1, fence))
    assert acked(out, D.MAV_MISSION_UNSUPPORTED, mission_type=fence)
    out = link.send(D.MAVLink_mission_request_int_message(1, 1, 0, fence))
    assert acked(out, D.MAV_MISSION_UNSUPPORTED, mission_type=fence)
    assert not link.server.uploading
    assert_mission(link, old)
    # a fence item in the middle of a mission upload ends that upload
    link.send(count(2))
    out = link.send(item_int(0, old[0], mission_type=fence))
    assert acked(out, D.MAV_MISSION_UNSUPPORTED, mission_type=fence)
    assert not link.server.uploading


def test_messages_for_other_systems_are_ignored():
    link, _ = make()
    assert link.send(D.MAVLink_mission_request_list_message(2, 1, 0)) == []
    assert link.send(D.MAVLink_mission_count_message(7, 1, 3, 0)) == []
    assert not link.server.uploading
    (m, _), = link.send(D.MAVLink_mission_request_list_message(0, 0, 0))  # broadcast
    assert m.get_type() == "MISSION_COUNT"
    assert link.send(mav.heartbeat(0, False)) == []  # not a mission message
    assert link.poll() == []


# ---------------------------------------------------------------------------------------------
# Persistence.


def test_persistence_across_restart(tmp_path):
    link, _ = make(tmp_path)
    items = _mission()
    upload(link, items)
    link.server.set_current(2)
    again, log = make(tmp_path)
    assert log["texts"] == []
    assert all(same(a, b) for a, b in zip(again.server.items, items, strict=True))
    assert math.isnan(again.server.items[0].param4)  # NaN yaw survives strict JSON
    assert again.server.current == 2
    assert_mission(again, items)
    raw = json.loads((tmp_path / "mission.json").read_text())
    assert raw["format"] == "mission" and raw["data"]["fields"][0] == "command"
    assert raw["data"]["items"][0][:2] == [16, 6]


def test_cut_off_store_starts_empty_and_says_so(tmp_path):
    link, _ = make(tmp_path)
    upload(link, _mission())
    path = tmp_path / "mission.json"
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])  # a write cut off half-way
    again, log = make(tmp_path)
    assert again.server.items == [] and again.server.current == 0
    (severity, text), = log["texts"]
    assert severity == D.MAV_SEVERITY_ERROR
    assert "starting empty" in text and "truncated" in text
    assert acked(upload(again, _mission()[:1]), A)  # a new upload repairs the file
    assert len(make(tmp_path)[0].server.items) == 1


def test_stored_mission_that_fails_validation_is_not_used(tmp_path):
    path = tmp_path / "mission.json"
    bad = {"fields": ["command", "frame", "param1", "param2", "param3", "param4", "x", "y",
                      "z", "autocontinue"],
           "items": [[22, 6, 0, 0, 0, 0, 0, 0, 10.0, 1]], "current": 0}
    store.save(path, "mission", bad)
    link, log = make(tmp_path)
    assert link.server.items == [] and "NAV_TAKEOFF" in log["texts"][0][1]
    store.save(path, "mission", {"items": "x"})
    link, log = make(tmp_path)
    assert link.server.items == [] and "layout" in log["texts"][0][1]


def test_failed_save_refuses_the_upload(tmp_path):
    (tmp_path / "blocker").write_text("a file where the store's directory should be")
    path = str(tmp_path / "blocker" / "mission.json")
    texts = []
    link = Link(MissionServer(path, statustext=lambda s, t: texts.append(t)))
    assert "cannot read" in texts[0]
    out = upload(link, _mission())
    assert acked(out, D.MAV_MISSION_ERROR) and link.server.items == []
    assert "not saved" in texts[-1]


def test_constructor_checks_its_arguments():
    for kw in ({"sysid": 0}, {"compid": 256}, {"max_items": 0}, {"item_timeout": 0},
               {"item_timeout": math.inf}, {"retries": -1}):
        with pytest.raises(ValueError):
            MissionServer(None, **kw)


# ---------------------------------------------------------------------------------------------
# check_item / check_mission.


def _wp(**kw):
    base = ms.item_at([0.0, 0.0, -100.0], HOME)
    return MissionItem(**{**base.__dict__, **kw})


def _loiter(**kw):
    base = ms.item_at([0.0, 0.0, -100.0], HOME, ms.NAV_LOITER_TURNS, param1=1.0,
                      param3=200.0)
    return MissionItem(**{**base.__dict__, **kw})


def _speed(**kw):
    return MissionItem(**{"command": ms.DO_CHANGE_SPEED, "frame": ms.FRAME_MISSION,
                          "param1": 1.0, "param2": 10.0, **kw})


R = D
CASES = [
    (_wp(), None),
    (_wp(param4=math.nan, param1=5.0, param2=0.0, param3=-10.0), None),
    (MissionItem(22), R.MAV_MISSION_UNSUPPORTED),
    (MissionItem(9999), R.MAV_MISSION_UNSUPPORTED),
    (_wp(frame=D.MAV_FRAME_LOCAL_NED), R.MAV_MISSION_UNSUPPORTED_FRAME),
    (_wp(frame=D.MAV_FRAME_GLOBAL), None),
    (_wp(x=900_000_001), R.MAV_MISSION_INVALID_PARAM5_X),
    (_wp(x=-900_000_000), None),
    (_wp(x=math.nan), R.MAV_MISSION_INVALID_PARAM5_X),
    (_wp(y=-1_800_000_001), R.MAV_MISSION_INVALID_PARAM6_Y),
    (_wp(z=math.inf), R.MAV_MISSION_INVALID_PARAM7),
    (_wp(param1=-1.0), R.MAV_MISSION_INVALID_PARAM1),
    (_wp(param1=math.nan), R.MAV_MISSION_INVALID_PARAM1),
    (_wp(param2=-0.5), R.MAV_MISSION_INVALID_PARAM2),
    (_wp(param3=math.inf), R.MAV_MISSION_INVALID_PARAM3),
    (_wp(param4=math.inf), R.MAV_MISSION_INVALID_PARAM4),
    (_loiter(), None),
    (_loiter(param1=1000.0, param2=1.0, param3=-100e3, param4=math.nan), None),
    (_loiter(param1=0.0), R.MAV_MISSION_INVALID_PARAM1),
    (_loiter(param1=1000.5), R.MAV_MISSION_INVALID_PARAM1),
    (_loiter(param2=0.5), R.MAV_MISSION_INVALID_PARAM2),
    (_loiter(param3=49.9), R.MAV_MISSION_INVALID_PARAM3),
    (_loiter(param3=-100.1e3), R.MAV_MISSION_INVALID_PARAM3),
    (_loiter(param3=math.nan), R.MAV_MISSION_INVALID_PARAM3),
    (_loiter(param4=-math.inf), R.MAV_MISSION_INVALID_PARAM4),
    (_loiter(frame=D.MAV_FRAME_MISSION), R.MAV_MISSION_UNSUPPORTED_FRAME),
    (_speed(), None),
    (_speed(frame=D.MAV_FRAME_GLOBAL_RELATIVE_ALT, param1=3.0, param2=-1.0), None),
    (_speed(param2=-2.0), None),
    (_speed(param2=100.0), None),
    (_speed(param1=4.0), R.MAV_MISSION_INVALID_PARAM1),
    (_speed(param1=math.nan), R.MAV_MISSION_INVALID_PARAM1),
    (_speed(param2=0.0), R.MAV_MISSION_INVALID_PARAM2),
    (_speed(param2=100.5), R.MAV_MISSION_INVALID_PARAM2),
    (_speed(param2=-3.0), R.MAV_MISSION_INVALID_PARAM2),
    (_speed(param2=math.nan), R.MAV_MISSION_INVALID_PARAM2),
    (_speed(x=2**31), R.MAV_MISSION_INVALID_PARAM5_X),
]


@pytest.mark.parametrize("item,code", CASES)
def test_check_item(item, code):
    got = ms.check_item(item)
    if code is None:
        assert got is None
    else:
        assert got is not None and got[0] == code
        assert f"MAV_CMD {item.command}" in got[1]


def test_check_item_names_the_command():
    # The pure check knows numbers; the MAVLink adapter's names make the label readable.
    assert ms.check_item(MissionItem(22)) == (
        D.MAV_MISSION_UNSUPPORTED, "MAV_CMD 22 is not supported")
    assert ms.check_item(MissionItem(22), mav.enum_name) == (
        D.MAV_MISSION_UNSUPPORTED, "MAV_CMD 22 (NAV_TAKEOFF) is not supported")
    assert "(NAV_LOITER_TURNS)" in ms.check_item(_loiter(param1=0.0), mav.enum_name)[1]
    bad_frame = ms.check_item(_loiter(frame=1), mav.enum_name)[1]
    assert "frame 1 (LOCAL_NED)" in bad_frame


def test_the_mission_numbers_are_the_dialects():
    for name in ("NAV_WAYPOINT", "NAV_LOITER_TURNS", "DO_CHANGE_SPEED"):
        assert getattr(ms, name) == getattr(D, "MAV_CMD_" + name)
    for name in ("GLOBAL", "MISSION", "GLOBAL_RELATIVE_ALT", "GLOBAL_INT",
                 "GLOBAL_RELATIVE_ALT_INT", "GLOBAL_TERRAIN_ALT", "GLOBAL_TERRAIN_ALT_INT"):
        assert getattr(ms, "FRAME_" + name) == getattr(D, "MAV_FRAME_" + name)
    for result in ms.Result:
        assert result == getattr(D, "MAV_MISSION_" + result.name)


def test_check_mission():
    items = _mission()
    assert ms.check_mission(items) is None
    assert ms.check_mission(items, max_items=3)[0] == D.MAV_MISSION_NO_SPACE
    code, text = ms.check_mission([items[0], items[1], MissionItem(22)], names=mav.enum_name)
    assert code == D.MAV_MISSION_UNSUPPORTED
    assert text == "item 2: MAV_CMD 22 (NAV_TAKEOFF) is not supported"
    assert ms.check_mission([]) is None


def test_statustext_callback_may_take_the_text_only(tmp_path):
    path = tmp_path / "mission.json"
    path.write_text('{"format": "mission"')  # cut off
    texts = []
    server = MissionServer(str(path), statustext=lambda text: texts.append(text))
    assert server.items == [] and "starting empty" in texts[0]
    link = Link(server)
    assert acked(upload(link, [MissionItem(22)]), D.MAV_MISSION_UNSUPPORTED)
    assert "NAV_TAKEOFF" in texts[-1]
