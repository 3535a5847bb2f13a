"""Property-based fuzzing of the mission protocol: the real
:class:`autopilot.link.missions.MissionServer` driven in process (as
tests/test_mission_protocol.py does), every message through a real ``mav.Codec`` encode and
decode, against a small model of the upload rules of the module's docstring. The rule
checked: the mission in force is replaced only by an upload that completed with every item
accepted (or a clear), and always passes check_mission."""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path

from hypothesis import event, given, settings
from hypothesis import strategies as st

from airship.io import mavlink as mav
from airship.mission import items as ms
from airship.mission.items import MissionItem, check_item, check_mission
from autopilot.link import store
from autopilot.link.missions import MissionServer
from fuzz_support import scratch
from mission_link import mission
from params import table

D = mav.dialect
NAMES = [p.name for p in table.TABLE]
f32 = st.floats(width=32)


def as_f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


# ---------------------------------------------------------------------------------------------
# Missions: the server against a model of its upload rules.

GCS, MAVSDK, OTHER = (255, 190), (245, 190), (250, 1)
SOURCES = [GCS, MAVSDK, OTHER]
MAX_ITEMS = 5
TIMEOUT = 1.5
RETRIES = 2
_TYPED = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
          "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL"}
_POSITION = (ms.NAV_WAYPOINT, ms.NAV_LOITER_TURNS)


def key(it: MissionItem) -> tuple:
    """An item's fields, NaN comparable."""
    return tuple("nan" if isinstance(v, float) and math.isnan(v) else v
                 for v in dataclasses.astuple(it))


def keys(items) -> list:
    return [key(it) for it in items]


def item_of(m) -> MissionItem:
    """The item of a decoded MISSION_ITEM_INT or MISSION_ITEM, by the protocol's rules: the
    float message's x/y are degrees for position items (degE7 here, NaN if not finite) and
    plain numbers for others (0 if not finite)."""
    x, y = m.x, m.y
    if m.get_type() == "MISSION_ITEM":
        pos = m.command in _POSITION

        def conv(v):
            if not math.isfinite(v):
                return math.nan if pos else 0
            return int(round(v * 1e7)) if pos else int(round(v))
        x, y = conv(x), conv(y)
    return MissionItem(m.command, m.frame, float(m.param1), float(m.param2), float(m.param3),
                       float(m.param4), x, y, float(m.z), m.autocontinue)


@dataclasses.dataclass
class Up:
    partner: tuple
    count: int
    items: list
    deadline: float
    retries: int = 0


class Model:
    """What the mission in force and the upload state must be (autopilot/link/missions.py's
    docstring): returns what happened, for the checks of the answers."""

    def __init__(self, mission_items):
        self.mission = list(mission_items)
        self.up: Up | None = None

    def handle(self, m, src, now) -> str:
        kind = m.get_type()
        if kind not in _TYPED and kind != "MISSION_SET_CURRENT":
            return "ignored"
        if getattr(m, "target_system", 0) not in (1, 0):
            return "ignored"
        up = self.up
        ours = up is not None and up.partner == src
        if kind in _TYPED:
            mtype = getattr(m, "mission_type", 0)
            if kind == "MISSION_ACK":
                if ours and mtype == 0 and m.type != D.MAV_MISSION_ACCEPTED:
                    self.up = None
                return "ack"
            if mtype != 0 and not (kind == "MISSION_CLEAR_ALL" and mtype == 255):
                if ours:
                    self.up = None
                return "unsupported"
        if kind == "MISSION_COUNT":
            if up is not None and not ours:
                return "denied"
            self.up = None
            if m.count == 0:
                self.mission = []
                return "replaced"
            if m.count > MAX_ITEMS:
                return "no_space"
            self.up = Up(src, m.count, [], now + TIMEOUT)
            return "started"
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            if not ours or m.seq != len(up.items):
                return "stray"
            it = item_of(m)
            if check_item(it) is not None:
                self.up = None
                return "refused"
            up.items.append(it)
            up.retries = 0
            if len(up.items) < up.count:
                up.deadline = now + TIMEOUT
                return "progress"
            self.up = None
            self.mission = up.items
            return "replaced"
        if kind == "MISSION_CLEAR_ALL":
            if up is not None and not ours:
                return "denied"
            self.up = None
            self.mission = []
            return "replaced"
        return "read"

    def poll(self, now) -> str:
        up = self.up
        if up is None or now < up.deadline:
            return "idle"
        if up.retries < RETRIES:
            up.retries += 1
            up.deadline = now + TIMEOUT
            return "again"
        self.up = None
        return "cancelled"


good_items = st.one_of(
    st.sampled_from(mission()),
    st.builds(lambda x, y, z, cmd, rel: MissionItem(
        cmd, ms.FRAME_GLOBAL_RELATIVE_ALT_INT if rel else ms.FRAME_GLOBAL_INT,
        param1=1.0, param2=0.0 if cmd == ms.NAV_LOITER_TURNS else 5.0,
        param3=200.0 if cmd == ms.NAV_LOITER_TURNS else 0.0, x=x, y=y, z=z),
        st.integers(-ms.LAT_MAX_E7, ms.LAT_MAX_E7), st.integers(-ms.LON_MAX_E7, ms.LON_MAX_E7),
        st.floats(-1e4, 1e5, width=32), st.sampled_from(_POSITION), st.booleans()),
    st.builds(lambda t, s: MissionItem(ms.DO_CHANGE_SPEED, ms.FRAME_MISSION, param1=t,
                                       param2=s), st.sampled_from(ms.SPEED_TYPES),
              st.sampled_from([-1.0, -2.0, 0.5, 12.5, 100.0])))
random_items = st.builds(
    MissionItem, st.sampled_from([16, 18, 178, 22, 0, 65535]), st.integers(0, 255), f32, f32,
    f32, f32, st.integers(-2**31, 2**31 - 1), st.integers(-2**31, 2**31 - 1), f32,
    st.integers(0, 255))
mtypes = st.sampled_from([0] * 12 + [1, 2, 255])
tsys = st.sampled_from([1] * 12 + [0, 2])


def _item_msg(seq, it, legacy, mtype, t):
    if legacy:
        scale = 1e-7 if it.command in _POSITION else 1.0
        x, y = it.x * scale, it.y * scale
        if not (abs(x) < 3e38 and abs(y) < 3e38):
            x, y = math.nan, math.nan
        return D.MAVLink_mission_item_message(t, 1, seq, it.frame, it.command, 0,
                                              it.autocontinue, it.param1, it.param2, it.param3,
                                              it.param4, x, y, it.z, mtype)
    return D.MAVLink_mission_item_int_message(t, 1, seq, it.frame, it.command, 0,
                                              it.autocontinue, it.param1, it.param2, it.param3,
                                              it.param4, it.x, it.y, it.z, mtype)


@st.composite
def mission_ops(draw):
    """(source, message or None for a poll, seconds to let pass, corrupt the frame)."""
    # "partner": the station uploading now (GCS when none is), so that uploads progress.
    src = draw(st.sampled_from(["partner"] * 4 + SOURCES))
    kind = draw(st.sampled_from(["count"] * 3 + ["item"] * 10 + ["poll"] * 2 + [
        "ack", "clear", "list", "request", "current", "other"]))
    dt = draw(st.sampled_from([0.0] * 6 + [0.5, TIMEOUT, 3 * TIMEOUT]))
    t = draw(tsys)
    if kind == "count":
        n = draw(st.sampled_from([1, 2, 3, 4, MAX_ITEMS] * 3 + [0, MAX_ITEMS + 1, 65535]))
        msg = D.MAVLink_mission_count_message(t, 1, n, draw(mtypes))
    elif kind == "item":
        it = draw(st.one_of(good_items, good_items, good_items, random_items))
        seq = draw(st.sampled_from(["wanted"] * 6 + [0, 1, 2, 5, 65535]))
        msg = ("item", seq, it, draw(st.booleans()), draw(mtypes), t)
    elif kind == "poll":
        return src, None, dt, False
    elif kind == "ack":
        msg = D.MAVLink_mission_ack_message(t, 1, draw(st.sampled_from([0, 1, 5, 13, 15])),
                                            draw(mtypes))
    elif kind == "clear":
        msg = D.MAVLink_mission_clear_all_message(t, 1, draw(mtypes))
    elif kind == "list":
        msg = D.MAVLink_mission_request_list_message(t, 1, draw(mtypes))
    elif kind == "request":
        seq = draw(st.integers(0, 6))
        msg = (D.MAVLink_mission_request_message(t, 1, seq, draw(mtypes)) if draw(st.booleans())
               else D.MAVLink_mission_request_int_message(t, 1, seq, draw(mtypes)))
    elif kind == "current":
        msg = D.MAVLink_mission_set_current_message(t, 1, draw(st.integers(0, 6)))
    else:
        msg = mav.heartbeat(0, False)
    return src, msg, dt, draw(st.integers(0, 15)) == 0


@st.composite
def uploads(draw):
    """A station uploading n items in the order asked, mostly good ones, with other operations
    (from it or from other stations) slipped in between."""
    src = draw(st.sampled_from(SOURCES))
    n = draw(st.sampled_from([1, 2, 3, MAX_ITEMS] * 4 + [MAX_ITEMS + 1]))
    ops = [(src, D.MAVLink_mission_count_message(1, 1, n, 0), 0.0, False)]
    sent = draw(st.one_of(st.just(n), st.integers(0, n)))  # fewer: the station goes quiet
    for _ in range(min(sent, MAX_ITEMS)):
        if draw(st.integers(0, 3)) == 0:
            ops.append(draw(mission_ops()))
        it = draw(st.one_of(*[good_items] * 6, random_items))
        ops.append((src, ("item", "wanted", it, draw(st.booleans()), 0, 1), 0.0, False))
    if sent < n:  # time passes: re-requests, then the upload is cancelled
        ops += [(src, None, draw(st.sampled_from([0.1, TIMEOUT, TIMEOUT + 0.1])), False)
                for _ in range(draw(st.integers(0, RETRIES + 2)))]
    return ops


mission_scripts = st.lists(st.one_of(mission_ops().map(lambda op: [op]), uploads()),
                           min_size=1, max_size=8).map(lambda xs: [op for x in xs for op in x])


@settings(max_examples=150, deadline=None, database=None)
@given(st.integers(0, 4), mission_scripts, st.booleans())
def test_mission_uploads_replace_the_mission_only_when_complete(start, ops, stored):
    """Random upload sequences from three stations: counts 0 and beyond the limit, items out of
    order, repeated, refused (bad command, frame, params), legacy float items, cancellations,
    timeouts, other mission types and systems, corrupted frames."""
    with scratch() as tmp:
        path = str(Path(tmp) / "mission.json") if stored else None
        if path is not None:
            store.save(path, "mission", store.mission_data(mission()[:start], 0))
        log = {"texts": [], "changes": []}

        def say(severity, text):
            mav.Codec().statustext(severity, text)  # encodable (chunks)
            log["texts"].append(text)

        server = MissionServer(path, max_items=MAX_ITEMS, item_timeout=TIMEOUT,
                               retries=RETRIES, statustext=say,
                               on_change=log["changes"].append)
        assert keys(server.items) == keys(mission()[:start] if stored else [])
        model = Model(server.items)
        vehicle = mav.Codec(1, 1)
        grounds = {s: mav.Codec(*s) for s in set(SOURCES)}
        now = 100.0
        for src, msg, dt, corrupt in ops:
            now += dt
            if src == "partner":
                src = GCS if model.up is None else model.up.partner
            said = len(log["texts"])
            what = "nothing decoded"
            if msg is None:
                partner = None if model.up is None else model.up.partner
                what, out = model.poll(now), server.poll(now)
                event(f"mission poll: {what}")
                assert [m.get_type() for m, _ in out] == {
                    "idle": [], "again": ["MISSION_REQUEST_INT"],
                    "cancelled": ["MISSION_ACK"]}[what]
                assert all(dest == partner for _, dest in out)
            else:
                if isinstance(msg, tuple):  # an item: the one wanted, or another
                    _, seq, it, legacy, mtype, t = msg
                    up = model.up
                    if seq == "wanted":  # what the partner was asked for last
                        seq = len(up.items) if up is not None and up.partner == src else 0
                    msg = _item_msg(seq, it, legacy, mtype, t)
                data = bytearray(grounds[src].encode(msg))
                if corrupt:
                    data[len(data) // 2] ^= 0x10
                out = []
                for m in vehicle.decode(bytes(data)):
                    h = m.get_header()
                    what = model.handle(m, (h.srcSystem, h.srcComponent), now)
                    got = server.handle(m, (h.srcSystem, h.srcComponent), now)
                    check_answers(what, got, src, m)
                    event(f"mission: {what}")
                    out += got
            # The answers are valid messages on the wire.
            if out:
                assert len(mav.Codec().decode(vehicle.encode_datagram([m for m, _ in out]))) \
                    == len(out)
            # The mission in force: the model's, valid, and no partial upload.
            assert keys(server.items) == keys(model.mission)
            assert check_mission(server.items, MAX_ITEMS) is None
            assert server.uploading == (model.up is not None)
            assert 0 <= server.current < max(1, len(server.items))
            if what in ("refused", "no_space", "denied"):
                assert len(log["texts"]) > said  # a refusal is said in words
        for change in log["changes"]:
            assert check_mission(change, MAX_ITEMS) is None
        if log["changes"]:
            assert keys(log["changes"][-1]) == keys(server.items)
        if path is not None:  # what is in force is what is kept
            items, current, note = store.load_mission(path, MAX_ITEMS)
            assert note == "" and keys(items) == keys(server.items)
            assert keys(MissionServer(path, max_items=MAX_ITEMS).items) == keys(server.items)


def check_answers(what: str, out, src, m) -> None:
    """The server's answer to one message, by what the model says happened."""
    types = [x.get_type() for x, _ in out]
    for x, dest in out:
        if x.get_type() != "MISSION_CURRENT":
            assert dest == src  # addressed to the requester
            assert (x.target_system, x.target_component) == src
    if what == "ignored":
        assert out == []
    elif what == "replaced":
        assert types == ["MISSION_ACK", "MISSION_CURRENT"]
        assert out[0][0].type == D.MAV_MISSION_ACCEPTED and out[1][1] is None
    elif what in ("started", "progress"):
        assert types == ["MISSION_REQUEST_INT"]
    elif what in ("refused", "no_space", "denied", "unsupported"):
        assert types == ["MISSION_ACK"] and out[0][0].type != D.MAV_MISSION_ACCEPTED
        want = {"no_space": D.MAV_MISSION_NO_SPACE, "denied": D.MAV_MISSION_DENIED,
                "unsupported": D.MAV_MISSION_UNSUPPORTED}.get(what)
        assert want is None or out[0][0].type == want
    elif what == "ack":
        assert out == []
