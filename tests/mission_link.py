"""A MissionServer behind a real MAVLink 2 link, and the missions and messages the mission
protocol tests send it."""

from __future__ import annotations

import math
import struct
from dataclasses import replace

from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from airship.mission import items as ms
from airship.mission.items import MissionItem
from autopilot.link.missions import MissionServer

D = mav.dialect
GCS = (255, 190)       # MAVProxy / pymavlink scripts
MAVSDK = (245, 190)    # docs/ground-stations.md: MAVSDK's ids
HOME = geo.Home(47.0, 8.0, 500.0)
A = D.MAV_MISSION_ACCEPTED


def mission():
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
