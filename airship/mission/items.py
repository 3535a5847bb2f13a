"""Waypoint missions: the item type shared by the autopilot, the ground tools and the files.

A mission is a list of :class:`MissionItem`, the fields of MISSION_ITEM_INT without the
addressing. Positions are geodetic (``x`` latitude and ``y`` longitude in degE7, ``z`` altitude
in m) in the frames GLOBAL_INT (above mean sea level) or GLOBAL_RELATIVE_ALT_INT (above home);
home is the geodetic origin of the local NED frame (:class:`airship.io.mavlink.Home`, set by the
HOME_* parameters). Item 0 is an ordinary item, not home (the MAVLink mission protocol's rule;
ArduPilot's row-0-is-home convention is not used).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from airship.io import mavlink as mav
# The commands and frames a mission may hold (values of common.xml).
NAV_WAYPOINT = mav.dialect.MAV_CMD_NAV_WAYPOINT            # 16
NAV_LOITER_TURNS = mav.dialect.MAV_CMD_NAV_LOITER_TURNS    # 18
DO_CHANGE_SPEED = mav.dialect.MAV_CMD_DO_CHANGE_SPEED      # 178
SUPPORTED_COMMANDS = {NAV_WAYPOINT: "NAV_WAYPOINT", NAV_LOITER_TURNS: "NAV_LOITER_TURNS",
                      DO_CHANGE_SPEED: "DO_CHANGE_SPEED"}

FRAME_GLOBAL_INT = mav.dialect.MAV_FRAME_GLOBAL_INT                        # 5
FRAME_GLOBAL_RELATIVE_ALT_INT = mav.dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6
FRAME_GLOBAL = mav.dialect.MAV_FRAME_GLOBAL                                # 0 (files)
FRAME_GLOBAL_RELATIVE_ALT = mav.dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT      # 3 (files)
FRAME_MISSION = mav.dialect.MAV_FRAME_MISSION                              # 2 (DO_ items)
POSITION_FRAMES = {FRAME_GLOBAL_INT: "GLOBAL_INT",
                   FRAME_GLOBAL_RELATIVE_ALT_INT: "GLOBAL_RELATIVE_ALT_INT"}

MAX_ITEMS = 1000
"""Largest mission the autopilot takes (an upload of more is refused with NO_SPACE)."""


@dataclass(frozen=True)
class MissionItem:
    """One mission item: MISSION_ITEM_INT's payload (common.xml), without seq and addresses."""

    command: int
    frame: int = FRAME_GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0          # latitude, degE7
    y: int = 0          # longitude, degE7
    z: float = 0.0      # altitude, m (above home or MSL, by frame)
    autocontinue: int = 1

    @property
    def is_nav(self) -> bool:
        """A position item (the vehicle goes somewhere), as opposed to a DO_ command."""
        return self.command in (NAV_WAYPOINT, NAV_LOITER_TURNS)

    def ned(self, home: mav.Home) -> np.ndarray:
        """The item's position in the local NED frame about ``home`` (m)."""
        alt = self.z if self.frame in (FRAME_GLOBAL_INT, FRAME_GLOBAL) else self.z + home.alt_m
        return mav.local_from_global(self.x, self.y, int(round(alt * 1e3)), home)


def item_at(p_n, home: mav.Home, command: int = NAV_WAYPOINT, relative: bool = True,
            **params) -> MissionItem:
    """A position item at NED ``p_n`` (m) about ``home``; ``params`` are param1..param4."""
    lat, lon, alt_mm = mav.global_from_local(p_n, home)
    alt = alt_mm * 1e-3 - (home.alt_m if relative else 0.0)
    if not all(math.isfinite(float(v)) for v in params.values()):
        raise ValueError("mission item parameters must be finite")
    return MissionItem(command=command,
                       frame=FRAME_GLOBAL_RELATIVE_ALT_INT if relative else FRAME_GLOBAL_INT,
                       x=lat, y=lon, z=alt, **params)


# ---------------------------------------------------------------------------------------------
# Validation: what the autopilot accepts, with the MAV_MISSION_RESULT a refusal is acked with.
# The MAVLink mission protocol (mavlink.io/en/services/mission.html, "Errors/Completion") ends
# a refused upload with one MISSION_ACK carrying the MAV_MISSION_RESULT code; the INVALID_PARAMn
# codes name the offending field, so the checks below go field by field, in field order.

_R = mav.dialect
NAV_FRAMES = {FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL,
              FRAME_GLOBAL_RELATIVE_ALT}
"""Frames a position item may use: the _INT frames and their float aliases (MAVProxy files)."""
LAT_MAX_E7 = 900_000_000
LON_MAX_E7 = 1_800_000_000
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
LOITER_TURNS_MAX = 1000.0
LOITER_RADIUS_MIN_M = 50.0
LOITER_RADIUS_MAX_M = 100e3
SPEED_TYPES = (0.0, 1.0, 2.0, 3.0)  # DO_CHANGE_SPEED param1 (SPEED_TYPE, common.xml)
SPEED_MAX_MS = 100.0


def command_label(command: int) -> str:
    """``MAV_CMD 22 (NAV_TAKEOFF)``: the number and, when the dialect knows it, the name."""
    entry = _R.enums["MAV_CMD"].get(command)
    if entry is None or command == getattr(_R, "MAV_CMD_ENUM_END", None):
        return f"MAV_CMD {command}"
    return f"MAV_CMD {command} ({entry.name.removeprefix('MAV_CMD_')})"


def _frame_label(frame: int) -> str:
    entry = _R.enums["MAV_FRAME"].get(frame)
    return (f"frame {frame} ({entry.name.removeprefix('MAV_FRAME_')})" if entry is not None
            else f"frame {frame}")


def _finite(v) -> bool:
    try:
        return math.isfinite(v)
    except TypeError:
        return False


def _is_int32(v) -> bool:
    return isinstance(v, numbers.Integral) and INT32_MIN <= v <= INT32_MAX


def check_item(item: MissionItem) -> tuple[int, str] | None:
    """None if the autopilot accepts ``item``, else (MAV_MISSION_RESULT, reason).

    The reason names the command (``MAV_CMD 16 (NAV_WAYPOINT): ...``); callers that know the
    item's index prefix ``item N: ``. ``x``/``y`` must be integers (degE7 for position items);
    a caller converting a float MISSION_ITEM passes NaN for a non-finite latitude or longitude,
    which is refused here like any other invalid value.
    """
    cmd = item.command
    label = command_label(cmd)
    if cmd not in SUPPORTED_COMMANDS:
        return _R.MAV_MISSION_UNSUPPORTED, f"{label} is not supported"
    if item.command in (NAV_WAYPOINT, NAV_LOITER_TURNS):
        if item.frame not in NAV_FRAMES:
            return (_R.MAV_MISSION_UNSUPPORTED_FRAME,
                    f"{label}: {_frame_label(item.frame)} is not supported (use GLOBAL_INT or "
                    "GLOBAL_RELATIVE_ALT_INT)")
        if not (isinstance(item.x, numbers.Integral) and abs(item.x) <= LAT_MAX_E7):
            return (_R.MAV_MISSION_INVALID_PARAM5_X,
                    f"{label}: latitude {item.x} degE7 is not within +-90 deg")
        if not (isinstance(item.y, numbers.Integral) and abs(item.y) <= LON_MAX_E7):
            return (_R.MAV_MISSION_INVALID_PARAM6_Y,
                    f"{label}: longitude {item.y} degE7 is not within +-180 deg")
        if not _finite(item.z):
            return _R.MAV_MISSION_INVALID_PARAM7, f"{label}: altitude {item.z} is not finite"
    else:
        # Non-position items travel x and y in MISSION_ITEM_INT's int32 fields as they are.
        if not _is_int32(item.x):
            return _R.MAV_MISSION_INVALID_PARAM5_X, f"{label}: param5 {item.x} is not an int32"
        if not _is_int32(item.y):
            return _R.MAV_MISSION_INVALID_PARAM6_Y, f"{label}: param6 {item.y} is not an int32"
    p1, p2, p3, p4 = item.param1, item.param2, item.param3, item.param4
    if cmd == NAV_WAYPOINT:
        if not (_finite(p1) and p1 >= 0):
            return _R.MAV_MISSION_INVALID_PARAM1, f"{label}: hold time {p1} s must be >= 0"
        if not (_finite(p2) and p2 >= 0):
            return (_R.MAV_MISSION_INVALID_PARAM2,
                    f"{label}: acceptance radius {p2} m must be >= 0")
        if not _finite(p3):
            return _R.MAV_MISSION_INVALID_PARAM3, f"{label}: pass radius {p3} is not finite"
        if not (_finite(p4) or _is_nan(p4)):
            return _R.MAV_MISSION_INVALID_PARAM4, f"{label}: yaw {p4} must be finite or NaN"
    elif cmd == NAV_LOITER_TURNS:
        if not (_finite(p1) and 0 < p1 <= LOITER_TURNS_MAX):
            return (_R.MAV_MISSION_INVALID_PARAM1,
                    f"{label}: turns {p1} must be in (0, {LOITER_TURNS_MAX:g}]")
        if p2 not in (0.0, 1.0):
            return (_R.MAV_MISSION_INVALID_PARAM2,
                    f"{label}: heading required {p2} must be 0 or 1")
        if not (_finite(p3) and LOITER_RADIUS_MIN_M <= abs(p3) <= LOITER_RADIUS_MAX_M):
            return (_R.MAV_MISSION_INVALID_PARAM3,
                    f"{label}: radius {p3} m must be {LOITER_RADIUS_MIN_M:g} m to "
                    f"{LOITER_RADIUS_MAX_M / 1e3:g} km in magnitude")
        if not (_finite(p4) or _is_nan(p4)):
            return _R.MAV_MISSION_INVALID_PARAM4, f"{label}: xtrack {p4} must be finite or NaN"
    elif cmd == DO_CHANGE_SPEED:
        if p1 not in SPEED_TYPES:
            return (_R.MAV_MISSION_INVALID_PARAM1,
                    f"{label}: speed type {p1} must be 0, 1, 2 or 3")
        if not (_finite(p2) and (p2 in (-1.0, -2.0) or 0 < p2 <= SPEED_MAX_MS)):
            return (_R.MAV_MISSION_INVALID_PARAM2,
                    f"{label}: speed {p2} m/s must be -1, -2 or in (0, {SPEED_MAX_MS:g}]")
    return None


def _is_nan(v) -> bool:
    try:
        return math.isnan(v)
    except TypeError:
        return False


def check_mission(items, max_items: int = MAX_ITEMS) -> tuple[int, str] | None:
    """None if the autopilot accepts the whole mission, else (MAV_MISSION_RESULT, reason).

    More than ``max_items`` items: MAV_MISSION_NO_SPACE. Otherwise the first refused item's
    result, its reason prefixed with ``item N: `` (N its seq, from 0).
    """
    items = list(items)
    if len(items) > max_items:
        return (_R.MAV_MISSION_NO_SPACE,
                f"mission of {len(items)} items exceeds the limit of {max_items}")
    for seq, item in enumerate(items):
        bad = check_item(item)
        if bad is not None:
            return bad[0], f"item {seq}: {bad[1]}"
    return None
