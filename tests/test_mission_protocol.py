"""The vehicle side of the MAVLink mission protocol (autopilot/link/missions.py).

The server is driven directly, with a fake clock. Every message in either direction goes
through real ``mav.Codec`` encode + decode, so what is checked is what would be on the wire.
Sequences follow mavlink.io/en/services/mission.html.
"""

from __future__ import annotations

import json
import math

import pytest

from airship.io import mavlink as mav
from airship.mission import items as ms
from airship.mission.items import MissionItem
from autopilot.link import store
from autopilot.link.missions import MissionServer
from mission_link import (A, D, GCS, MAVSDK, Link, acked, as_item, assert_mission, count,
                          download, item_float, item_int, make, mission, same, upload)

# ---------------------------------------------------------------------------------------------
# Upload and download.


def test_upload_download_round_trip(tmp_path):
    link, log = make(tmp_path)
    items = mission()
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
    items = mission()
    out = upload(link, items, src=MAVSDK)
    assert acked(out, A, src=MAVSDK)
    got = download(link, src=MAVSDK)  # download() checks target (245, 190) on each item
    assert all(m.target_system == 245 and m.target_component == 190 for m in got)
    assert len(got) == len(items)


def test_legacy_float_items_upload_and_download(tmp_path):
    link, _ = make(tmp_path)
    items = mission()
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
    upload(link, mission()[:2])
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
    upload(link, mission())
    out = link.send(D.MAVLink_mission_clear_all_message(1, 1, 0))
    assert acked(out, A)
    assert out[1][0].get_type() == "MISSION_CURRENT" and out[1][0].total == 65535
    assert link.server.items == [] and log["changes"][-1] == []
    assert store.load(tmp_path / "mission.json", "mission")["items"] == []
    assert download(link) == []
    upload(link, mission())
    assert acked(upload(link, []), A)  # "an empty mission ... same effect as clearing"
    assert link.server.items == [] and len(log["changes"]) == 4
    # MAV_MISSION_TYPE_ALL clears all plans: the mission is the only one; ack echoes 255
    out = link.send(D.MAVLink_mission_clear_all_message(1, 1, D.MAV_MISSION_TYPE_ALL))
    assert acked(out, A, mission_type=D.MAV_MISSION_TYPE_ALL)


def test_set_current(tmp_path):
    link, log = make(tmp_path)
    upload(link, mission())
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
    upload(link, mission()[:2])
    assert link.server.current == 0 and log["currents"][-1] == 0


def test_mission_current_is_a_valid_message():
    link, _ = make()
    upload(link, mission())
    server = link.server
    out = link._out([(server.mission_current_msg(mission_state=D.MISSION_STATE_ACTIVE,
                                                 mission_mode=1), None)])
    cur = out[0][0]
    assert (cur.seq, cur.total, cur.mission_state, cur.mission_mode) == (0, 4, 3, 1)
    assert server.mission_current_msg().mission_state == D.MISSION_STATE_UNKNOWN


# ---------------------------------------------------------------------------------------------
# Refused uploads leave the old mission.


def test_unsupported_command_keeps_previous_mission(tmp_path):
    link, log = make(tmp_path)
    old = mission()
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
    old = mission()[:1]
    upload(link, old)
    link.send(count(2))
    (req, _), = link.send(item_float(0, mission()[0]))
    assert req.seq == 1
    out = link.send(item_float(1, mission()[3], lat=math.nan))
    assert acked(out, D.MAV_MISSION_INVALID_PARAM5_X)
    assert "latitude" in log["texts"][-1][1]
    link.send(count(1))
    out = link.send(item_float(0, mission()[0], lon=math.inf))
    assert acked(out, D.MAV_MISSION_INVALID_PARAM6_Y)
    assert_mission(link, old)


@pytest.mark.parametrize("frame,ok", [(D.MAV_FRAME_LOCAL_NED, False), (D.MAV_FRAME_MISSION, False),
                                      (D.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, False),
                                      (D.MAV_FRAME_GLOBAL_RELATIVE_ALT, True),
                                      (D.MAV_FRAME_GLOBAL, True)])
def test_frames(frame, ok):
    link, _ = make()
    wp = mission()[0]
    out = upload(link, [MissionItem(**{**wp.__dict__, "frame": frame})])
    assert acked(out, A if ok else D.MAV_MISSION_UNSUPPORTED_FRAME)
    assert len(link.server.items) == int(ok)


def test_too_many_items_no_space(tmp_path):
    link, log = make(tmp_path, max_items=4)
    old = mission()[:2]
    upload(link, old)
    out = link.send(count(5))
    assert acked(out, D.MAV_MISSION_NO_SPACE) and len(out) == 1
    assert not link.server.uploading and "limit is 4" in log["texts"][-1][1]
    assert_mission(link, old)
    assert acked(upload(link, mission()), A)  # exactly max_items is fine


def test_abandoned_upload_retries_then_gives_up(tmp_path):
    link, log = make(tmp_path, item_timeout=1.5, retries=5)
    old = mission()[:2]
    upload(link, old)
    new = mission()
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
    new = mission()
    link.send(count(4))
    for seq in range(3):
        (m, _), = link.poll(1.0)  # one re-request per item is allowed
        assert m.seq == seq
        (m, _), = link.send(item_int(seq, new[seq]))
        assert m.seq == seq + 1
    assert acked(link.send(item_int(3, new[3])), A)


def test_duplicate_and_out_of_order_items():
    link, log = make()
    new = mission()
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
    new = mission()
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
    old = mission()[:1]
    upload(link, old)
    link.send(count(3))
    link.send(item_int(0, mission()[1]))
    # another system's ACK does not touch the upload
    assert link.send(D.MAVLink_mission_ack_message(1, 1, 15, 0), MAVSDK) == []
    assert link.server.uploading
    out = link.send(D.MAVLink_mission_ack_message(1, 1, D.MAV_MISSION_OPERATION_CANCELLED, 0))
    assert out == [] and not link.server.uploading and link.poll(30.0) == []
    assert_mission(link, old)


def test_fence_and_rally_refused(tmp_path):
    link, _ = make(tmp_path)
    old = mission()[:2]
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
    items = mission()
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
    upload(link, mission())
    path = tmp_path / "mission.json"
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])  # a write cut off half-way
    again, log = make(tmp_path)
    assert again.server.items == [] and again.server.current == 0
    (severity, text), = log["texts"]
    assert severity == D.MAV_SEVERITY_ERROR
    assert "starting empty" in text and "truncated" in text
    assert acked(upload(again, mission()[:1]), A)  # a new upload repairs the file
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
    out = upload(link, mission())
    assert acked(out, D.MAV_MISSION_ERROR) and link.server.items == []
    assert "not saved" in texts[-1]


def test_constructor_checks_its_arguments():
    for kw in ({"sysid": 0}, {"compid": 256}, {"max_items": 0}, {"item_timeout": 0},
               {"item_timeout": math.inf}, {"retries": -1}):
        with pytest.raises(ValueError):
            MissionServer(None, **kw)


def test_statustext_callback_may_take_the_text_only(tmp_path):
    path = tmp_path / "mission.json"
    path.write_text('{"format": "mission"')  # cut off
    texts = []
    server = MissionServer(str(path), statustext=lambda text: texts.append(text))
    assert server.items == [] and "starting empty" in texts[0]
    link = Link(server)
    assert acked(upload(link, [MissionItem(22)]), D.MAV_MISSION_UNSUPPORTED)
    assert "NAV_TAKEOFF" in texts[-1]
