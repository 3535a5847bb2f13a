"""The vehicle side of the MAVLink mission protocol, without sockets.

The protocol is the one of mavlink.io/en/services/mission.html ("Mission Protocol"); section
names below refer to it. :class:`MissionServer` takes decoded messages with their sender and
a monotonic time and returns the messages to send with their destination; the link
(``autopilot/link/gcs.py``) does the I/O and calls :meth:`MissionServer.poll` for the timeouts.

- **Upload** ("Upload a Mission to the Vehicle"): MISSION_COUNT starts a transaction with its
  sender (the partner); the vehicle pulls each item with MISSION_REQUEST_INT, addressed to
  the partner, and checks it on arrival (:func:`airship.mission.items.check_item`). The new mission
  replaces the old one only after the last item, as one step, and is saved; a refused item,
  a timeout or a cancellation leaves the old mission in force ("A new mission should be fully
  uploaded and accepted before the old mission is replaced"). In the autopilot the save is
  queued to its store writer's thread: the ACK does not wait for the disk, and a failed write
  is said by the loop after it (the new mission in force, not kept). A server without a
  writer saves at once, and a failed save refuses the upload.
  MISSION_COUNT 0 is a clear. Items may come as MISSION_ITEM_INT or the deprecated float
  MISSION_ITEM ("Protocol implementations must also support MISSION_ITEM and MISSION_REQUEST").
- **Download**: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT -> MISSION_ITEM_INT,
  each addressed to the requester (MAVSDK is 245/190 and ignores what is sent to 255/0). The
  vehicle keeps no download state: every request is answered from the mission in force.
- **Clear**: MISSION_CLEAR_ALL -> MISSION_ACK ACCEPTED. **Set current**: MISSION_SET_CURRENT
  (and :meth:`MissionServer.set_current` for MAV_CMD_DO_SET_MISSION_CURRENT) -> a broadcast
  MISSION_CURRENT, or on failure a STATUSTEXT ("Set Current Mission Item").
- Every MISSION_ACK carries the mission_type it answers. Only MAV_MISSION_TYPE_MISSION is
  stored: fence and rally requests are answered MAV_MISSION_UNSUPPORTED.

Choices where the specification leaves room (see also the class docstring):

- Timeouts ("Timeouts and Retries"): the vehicle re-sends MISSION_REQUEST_INT when the item
  does not arrive within ``item_timeout`` (1.5 s, the specification's default timeout; its
  250 ms item timeout is for fast links, a stratospheric telemetry link is not one), at most
  ``retries`` (5) times without progress, then cancels: MISSION_ACK
  MAV_MISSION_OPERATION_CANCELLED to the partner ("Canceling Operations") and a STATUSTEXT.
- Busy: one upload at a time. MISSION_COUNT or MISSION_CLEAR_ALL from another system or
  component during an upload is answered MAV_MISSION_DENIED ("not accepting any mission
  commands from this communication partner") and the upload goes on; from the partner itself
  it restarts the upload (COUNT) or clears (CLEAR_ALL).
- Out-of-sequence items (a repeat, a jump ahead) are dropped and the wanted item is
  re-requested at once; they do not count as progress, so a confused partner still times out.
- An item from the partner after its upload ended, with the seq that ended it, is answered
  with the same final MISSION_ACK again (the partner re-sends when that ACK was lost).
- MISSION_REQUEST (deprecated) is answered with a float MISSION_ITEM, latitude and longitude
  in degrees for position items, for clients that only read MISSION_ITEM (the current text of
  the specification prefers MISSION_ITEM_INT; MAVProxy and MAVSDK use the _INT messages).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable

from airship.io import mavlink as mav
from airship.mission.items import (
    MAX_ITEMS,
    NAV_LOITER_TURNS,
    NAV_WAYPOINT,
    MissionItem,
    check_item,
    check_mission,
)
from autopilot.link import store

_D = mav.dialect
_MISSION = _D.MAV_MISSION_TYPE_MISSION
_ALL = _D.MAV_MISSION_TYPE_ALL
_UINT16_MAX = 65535
_POSITION_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_TURNS)
_TYPED = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
          "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL"}

Dest = tuple[int, int] | None
Out = list[tuple[object, Dest]]


@dataclasses.dataclass
class _Upload:
    """An upload in progress: the partner, what has arrived, when to re-request."""

    partner: tuple[int, int]
    count: int
    items: list
    deadline: float
    retries_used: int = 0

    @property
    def wanted(self) -> int:
        return len(self.items)


class MissionServer:
    """The mission in force and the protocol around it, for one vehicle (sysid, compid).

    Parameters
    ----------
    store_path : str or None
        Store file of the mission (``autopilot.link.store``, format ``"mission"``); None keeps the
        mission in memory only. A missing file is an empty mission; a file that is not a valid
        store (cut off, edited) is never used: the server starts empty and says why through
        ``statustext``.
    sysid, compid : int
        This vehicle's ids: messages addressed to another system are ignored.
    max_items : int
        Largest mission accepted (MISSION_COUNT above it: MAV_MISSION_NO_SPACE).
    item_timeout : float
        Seconds to wait for a requested item before requesting it again.
    retries : int
        Re-requests of one item before the upload is cancelled.
    on_change : callable(items) or None
        Called with the new list after every change of the mission (upload, clear).
    statustext : callable(severity, text) or None
        Called with what the ground should be told in a STATUSTEXT (refusals, timeouts, store
        problems); the link sends it (``Codec.statustext`` chunks long texts). A callable that
        takes a single positional argument is called with the text alone.
    on_current : callable(seq) or None
        Called when the current item changes (:meth:`set_current`, MISSION_SET_CURRENT, or
        0 after a new mission).
    writer : autopilot.link.store.Writer or None
        Queue the store file for this writer's thread, off the caller (the control task): the
        mission is in force at the ACK, and a failed write is the writer owner's to report (the
        mission stays in force, unkept). None: written at once, and a failed save refuses the
        upload (MAV_MISSION_ERROR, the old mission in force).

    The link sets ``reply_text``, callable(severity, text, (system, component)): the words
    that answer one station's request (a refusal, its upload's timeout) go there, to that
    station only; without it they go to ``statustext`` with the others.

    Attributes
    ----------
    items : list[MissionItem]
        The mission in force, never a partial upload.
    current : int
        Seq of the current item (0 for an empty mission).
    """

    def __init__(self, store_path: str | None, *, sysid: int = 1, compid: int = 1,
                 max_items: int = MAX_ITEMS, item_timeout: float = 1.5, retries: int = 5,
                 on_change: Callable[[list], None] | None = None,
                 statustext: Callable[[int, str], None] | None = None,
                 on_current: Callable[[int], None] | None = None,
                 writer: store.Writer | None = None):
        for name, v in (("sysid", sysid), ("compid", compid)):
            if not isinstance(v, int) or not 1 <= v <= 255:
                raise ValueError(f"{name} must be an integer in 1..255, got {v!r}")
        if not isinstance(max_items, int) or not 1 <= max_items <= _UINT16_MAX:
            raise ValueError(f"max_items must be an integer in 1..65535, got {max_items!r}")
        if not (isinstance(item_timeout, (int, float)) and math.isfinite(item_timeout)
                and item_timeout > 0):
            raise ValueError(f"item_timeout must be a positive number of s, got {item_timeout}")
        if not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
        self.store_path = store_path
        self.writer = writer
        self.sysid = sysid
        self.compid = compid
        self.max_items = max_items
        self.item_timeout = float(item_timeout)
        self.retries = retries
        self.on_change = on_change
        self.statustext = statustext
        self._say_text_only = _takes_text_only(statustext)
        self.on_current = on_current
        self.reply_text: Callable[[int, str, tuple[int, int]], None] | None = None
        self.items: list[MissionItem] = []
        self.current = 0
        self._upload: _Upload | None = None
        # (partner, seq, result) of the last upload that ended: re-acked on a repeated item.
        self._ended: tuple[tuple[int, int], int, int] | None = None
        self._load()

    # -- state --------------------------------------------------------------------------------
    @property
    def uploading(self) -> bool:
        """An upload is in progress (another partner's COUNT or CLEAR_ALL would be DENIED)."""
        return self._upload is not None

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (saved); False, unchanged, when there is no such item.

        The caller broadcasts :meth:`mission_current_msg` on success (MISSION_SET_CURRENT
        through :meth:`handle` does it itself).
        """
        if not isinstance(seq, int) or not 0 <= seq < len(self.items):
            return False
        if seq != self.current:
            self.current = seq
            try:
                self._save(self.items, seq)
            except OSError as exc:  # the change stands; only a restart would lose it
                self._say(mav.MAV_SEVERITY_WARNING, f"Mission: current item not saved: {exc}")
            if self.on_current is not None:
                self.on_current(seq)
        return True

    def mission_current_msg(self, *, mission_state: int | None = None, mission_mode: int = 0):
        """MISSION_CURRENT: seq, total (UINT16_MAX for no mission), mission_state, mission_mode.

        ``mission_state`` defaults to MISSION_STATE_NO_MISSION for an empty mission, else
        MISSION_STATE_UNKNOWN (whoever executes the mission knows better and passes it);
        ``mission_mode`` 0 unknown, 1 in mission mode, 2 suspended (common.xml).
        """
        n = len(self.items)
        if mission_state is None:
            mission_state = _D.MISSION_STATE_NO_MISSION if n == 0 else _D.MISSION_STATE_UNKNOWN
        return _D.MAVLink_mission_current_message(
            self.current, n if n else _UINT16_MAX, mission_state, mission_mode)

    def handle(self, msg, src: tuple[int, int], now: float) -> Out:
        """Answer one decoded message from ``src`` = (system, component) at time ``now`` (s).

        Returns (message, destination) pairs: destination the requester's (system, component),
        or None for a broadcast. Messages of other protocols, and messages addressed to
        another system, give [].
        """
        kind = msg.get_type()
        if kind not in _TYPED and kind != "MISSION_SET_CURRENT":
            return []
        if getattr(msg, "target_system", 0) not in (self.sysid, 0):
            return []  # MAVLink routing: not for us
        src = (int(src[0]), int(src[1]))
        if kind in _TYPED:
            mtype = getattr(msg, "mission_type", _MISSION)
            if kind == "MISSION_ACK":
                return self._on_ack(msg, src, mtype)
            if mtype != _MISSION and not (kind == "MISSION_CLEAR_ALL" and mtype == _ALL):
                # Fence and rally plans are not stored: refuse ("Mission Types").
                self._cancel_if_partner(src, "Mission: upload cancelled by a "
                                        f"mission_type {mtype} message")
                return [(self._ack(src, _D.MAV_MISSION_UNSUPPORTED, mtype), src)]
        if kind == "MISSION_COUNT":
            return self._on_count(msg.count, src, now)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, src, now)
        if kind == "MISSION_REQUEST_LIST":
            return [(_D.MAVLink_mission_count_message(src[0], src[1], len(self.items),
                                                      _MISSION), src)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(msg.seq, src, legacy=kind == "MISSION_REQUEST")
        if kind == "MISSION_CLEAR_ALL":
            return self._on_clear(src, getattr(msg, "mission_type", _MISSION))
        # MISSION_SET_CURRENT: answered by a broadcast MISSION_CURRENT, failure by STATUSTEXT.
        if self.set_current(msg.seq):
            return [(self.mission_current_msg(), None)]
        self._say(mav.MAV_SEVERITY_WARNING,
                  f"MISSION_SET_CURRENT: no item {msg.seq} (mission has {len(self.items)})",
                  to=src)
        return []

    def poll(self, now: float) -> Out:
        """Re-request an overdue item, or cancel the upload after ``retries`` re-requests."""
        up = self._upload
        if up is None or now < up.deadline:
            return []
        if up.retries_used < self.retries:
            up.retries_used += 1
            up.deadline = now + self.item_timeout
            return [(self._request(up), up.partner)]
        # "If no response is received after a number of retries then the client must cancel
        # the operation and return to an idle state" ("Timeouts and Retries").
        self._upload = None
        self._ended = (up.partner, up.wanted, _D.MAV_MISSION_OPERATION_CANCELLED)
        self._say(mav.MAV_SEVERITY_WARNING,
                  f"Mission upload timed out waiting for item {up.wanted} of {up.count}; "
                  "mission unchanged", to=up.partner)
        return [(self._ack(up.partner, _D.MAV_MISSION_OPERATION_CANCELLED), up.partner)]

    # -- upload -------------------------------------------------------------------------------
    def _busy_with_other(self, src) -> bool:
        return self._upload is not None and self._upload.partner != src

    def _denied(self, src, what: str) -> Out:
        self._say(mav.MAV_SEVERITY_WARNING,
                  f"{what} from {src[0]}/{src[1]} denied: upload from "
                  f"{self._upload.partner[0]}/{self._upload.partner[1]} in progress", to=src)
        return [(self._ack(src, _D.MAV_MISSION_DENIED), src)]

    def _on_count(self, count: int, src, now: float) -> Out:
        if self._busy_with_other(src):
            return self._denied(src, "MISSION_COUNT")
        self._upload = None  # the partner's new COUNT restarts its upload
        self._ended = None
        if count == 0:  # "Uploading an empty mission ... has the same effect as clearing"
            return self._replace(src, [], _MISSION)
        if count > self.max_items:
            self._say(mav.MAV_SEVERITY_WARNING,
                      f"Mission upload refused: {count} items, the limit is {self.max_items}",
                      to=src)
            return [(self._ack(src, _D.MAV_MISSION_NO_SPACE), src)]
        self._upload = _Upload(src, count, [], now + self.item_timeout)
        return [(self._request(self._upload), src)]

    def _on_item(self, msg, src, now: float) -> Out:
        up = self._upload
        if up is None or up.partner != src:
            ended = self._ended
            if up is None and ended is not None and ended[0] == src and ended[1] == msg.seq:
                return [(self._ack(src, ended[2]), src)]  # our final ACK was lost
            return []  # no transfer with this partner: ignore the stray item
        if msg.seq != up.wanted:
            # "If an item is received out-of-sequence the expected item should be re-requested
            # by the vehicle (the out-of-sequence item is dropped)."
            return [(self._request(up), src)]
        item = (_from_float_item(msg) if msg.get_type() == "MISSION_ITEM"
                else _from_int_item(msg))
        bad = check_item(item, mav.enum_name)
        if bad is not None:
            # An error ends the transaction at both ends; the mission stays as it was.
            self._upload = None
            self._ended = (src, msg.seq, bad[0])
            self._say(mav.MAV_SEVERITY_WARNING,
                      f"Mission upload refused: item {msg.seq}: {bad[1]}", to=src)
            return [(self._ack(src, bad[0]), src)]
        up.items.append(item)
        up.retries_used = 0
        if up.wanted < up.count:
            up.deadline = now + self.item_timeout
            return [(self._request(up), src)]
        self._upload = None
        out = self._replace(src, up.items, _MISSION)
        self._ended = (src, msg.seq, out[0][0].type)
        return out

    def _on_ack(self, msg, src, mtype: int) -> Out:
        # The GCS's final ACK of a download needs no answer; an error from the upload partner
        # cancels the upload ("Canceling Operations").
        up = self._upload
        if (up is not None and up.partner == src and mtype == _MISSION
                and msg.type != _D.MAV_MISSION_ACCEPTED):
            self._upload = None
            self._say(mav.MAV_SEVERITY_INFO,
                      f"Mission upload cancelled by {src[0]}/{src[1]} (result {msg.type}); "
                      "mission unchanged", to=src)
        return []

    def _cancel_if_partner(self, src, text: str) -> None:
        if self._upload is not None and self._upload.partner == src:
            self._upload = None
            self._say(mav.MAV_SEVERITY_WARNING, text + "; mission unchanged", to=src)

    def _on_clear(self, src, mtype: int) -> Out:
        if self._busy_with_other(src):
            return self._denied(src, "MISSION_CLEAR_ALL")
        self._upload = None
        self._ended = None
        return self._replace(src, [], mtype)

    def _replace(self, src, items: list, mtype: int) -> Out:
        """Save and put ``items`` in force; the ACK (ERROR if the save failed) and, on success,
        the broadcast MISSION_CURRENT of the new mission."""
        try:
            self._save(items, 0)
        except OSError as exc:
            self._say(mav.MAV_SEVERITY_ERROR, f"Mission not saved ({exc}); mission unchanged",
                      to=src)
            return [(self._ack(src, _D.MAV_MISSION_ERROR, mtype), src)]
        self.items = list(items)
        changed = self.current != 0
        self.current = 0
        if self.on_change is not None:
            self.on_change(list(self.items))
        if changed and self.on_current is not None:
            self.on_current(0)
        return [(self._ack(src, _D.MAV_MISSION_ACCEPTED, mtype), src),
                (self.mission_current_msg(), None)]

    # -- download -----------------------------------------------------------------------------
    def _on_request(self, seq: int, src, legacy: bool) -> Out:
        if not 0 <= seq < len(self.items):
            return [(self._ack(src, _D.MAV_MISSION_INVALID_SEQUENCE), src)]
        it = self.items[seq]
        current = int(seq == self.current)
        if legacy:
            scale = 1e-7 if it.command in _POSITION_COMMANDS else 1.0
            msg = _D.MAVLink_mission_item_message(
                src[0], src[1], seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x * scale, it.y * scale, it.z,
                _MISSION)
        else:
            msg = _D.MAVLink_mission_item_int_message(
                src[0], src[1], seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, _MISSION)
        return [(msg, src)]

    # -- messages -----------------------------------------------------------------------------
    def _request(self, up: _Upload):
        return _D.MAVLink_mission_request_int_message(up.partner[0], up.partner[1], up.wanted,
                                                      _MISSION)

    @staticmethod
    def _ack(dest, result: int, mtype: int = _MISSION):
        return _D.MAVLink_mission_ack_message(dest[0], dest[1], result, mtype)

    def _say(self, severity: int, text: str, to: Dest = None) -> None:
        """What the ground should be told; ``to`` the (system, component) it answers, told
        through :attr:`reply_text` when the link gave one (that station only), else
        through ``statustext``."""
        if to is not None and self.reply_text is not None:
            self.reply_text(severity, text, to)
            return
        if self.statustext is None:
            return
        if self._say_text_only:
            self.statustext(text)
        else:
            self.statustext(severity, text)

    # -- persistence --------------------------------------------------------------------------
    def _save(self, items, current: int) -> None:
        if self.store_path is None:
            return
        data = store.mission_data(items, current)  # new rows: a copy the items' changes miss
        if self.writer is not None:
            self.writer.save(self.store_path, store.MISSION_FORMAT, data)
        else:
            store.save(self.store_path, store.MISSION_FORMAT, data)

    def _load(self) -> None:
        if self.store_path is None:
            return
        try:
            data = store.load(self.store_path, store.MISSION_FORMAT)
            if data is None:
                return
            items, current = store.mission_from_data(data)
        except store.StoreError as exc:
            self._say(mav.MAV_SEVERITY_ERROR, f"Mission store not used, starting empty: {exc}")
            return
        bad = check_mission(items, self.max_items, mav.enum_name)
        if bad is not None:
            self._say(mav.MAV_SEVERITY_ERROR,
                      f"Stored mission refused, starting empty: {bad[1]}")
            return
        self.items = items
        self.current = current if 0 <= current < len(items) else 0


def _takes_text_only(fn) -> bool:
    """``fn`` accepts exactly one positional argument (``fn(text)``, not ``fn(severity, text)``)."""
    if fn is None:
        return False
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):  # no signature (some builtins): the documented form
        return False
    kinds = [p.kind for p in params]
    if inspect.Parameter.VAR_POSITIONAL in kinds:
        return False
    positional = [p for p in params if p.kind in (inspect.Parameter.POSITIONAL_ONLY,
                                                  inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    return len(positional) == 1


# ---------------------------------------------------------------------------------------------
# Conversions.


def _from_int_item(m) -> MissionItem:
    return MissionItem(command=m.command, frame=m.frame, param1=float(m.param1),
                       param2=float(m.param2), param3=float(m.param3), param4=float(m.param4),
                       x=int(m.x), y=int(m.y), z=float(m.z), autocontinue=int(m.autocontinue))


def _float_param(v: float, position: bool):
    """MISSION_ITEM's float x/y as MISSION_ITEM_INT's int: degE7 for a position, as is for
    other items ("Param 5, 6 For Non-Positional Data"), as MAVProxy converts. A non-finite
    latitude or longitude becomes NaN, which check_item refuses (INVALID_PARAM5_X/6_Y); in an
    item that does not use x/y it becomes 0."""
    if not math.isfinite(v):
        return math.nan if position else 0
    return int(round(v * 1e7)) if position else int(round(v))


def _from_float_item(m) -> MissionItem:
    position = m.command in _POSITION_COMMANDS
    return MissionItem(command=m.command, frame=m.frame, param1=float(m.param1),
                       param2=float(m.param2), param3=float(m.param3), param4=float(m.param4),
                       x=_float_param(m.x, position), y=_float_param(m.y, position),
                       z=float(m.z), autocontinue=int(m.autocontinue))
