"""Waypoint missions: the item type shared by the autopilot, the ground tools and the files.

A mission is a list of :class:`MissionItem`, the fields of MISSION_ITEM_INT without the
addressing. Positions are geodetic (``x`` latitude and ``y`` longitude in degE7, ``z`` altitude
in m) in the frames GLOBAL_INT (above mean sea level) or GLOBAL_RELATIVE_ALT_INT (above home);
home is the geodetic origin of the local NED frame (:class:`airship.mission.geodesy.Home`, set
by the HOME_* parameters). Item 0 is an ordinary item, not home (the MAVLink mission protocol's
rule; ArduPilot's row-0-is-home convention is not used).
"""

from __future__ import annotations

import enum
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from airship.mission import geodesy as geo

# The MAVLink numbers a mission uses (common.xml; a test checks them against the dialect).
NAV_WAYPOINT = 16                # MAV_CMD_NAV_WAYPOINT
NAV_LOITER_TURNS = 18            # MAV_CMD_NAV_LOITER_TURNS
DO_CHANGE_SPEED = 178            # MAV_CMD_DO_CHANGE_SPEED
SUPPORTED_COMMANDS = {NAV_WAYPOINT: "NAV_WAYPOINT", NAV_LOITER_TURNS: "NAV_LOITER_TURNS",
                      DO_CHANGE_SPEED: "DO_CHANGE_SPEED"}

FRAME_GLOBAL = 0                 # MAV_FRAME_GLOBAL (files)
FRAME_MISSION = 2                # MAV_FRAME_MISSION (DO_ items)
FRAME_GLOBAL_RELATIVE_ALT = 3    # MAV_FRAME_GLOBAL_RELATIVE_ALT (files)
FRAME_GLOBAL_INT = 5             # MAV_FRAME_GLOBAL_INT
FRAME_GLOBAL_RELATIVE_ALT_INT = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_GLOBAL_TERRAIN_ALT = 10    # MAV_FRAME_GLOBAL_TERRAIN_ALT
FRAME_GLOBAL_TERRAIN_ALT_INT = 11  # MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
POSITION_FRAMES = {FRAME_GLOBAL_INT: "GLOBAL_INT",
                   FRAME_GLOBAL_RELATIVE_ALT_INT: "GLOBAL_RELATIVE_ALT_INT"}


class Result(enum.IntEnum):
    """MAV_MISSION_RESULT (common.xml): how a MISSION_ACK answers an upload."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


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

    def ned(self, home: geo.Home) -> np.ndarray:
        """The item's position in the local NED frame about ``home`` (m)."""
        alt = self.z if self.frame in (FRAME_GLOBAL_INT, FRAME_GLOBAL) else self.z + home.alt_m
        return geo.local_from_global(self.x, self.y, int(round(alt * 1e3)), home)


HOME_ROW_M = 1.5
"""m: how near home an item 0 waypoint must be to be taken as the home row (a file's row 0 as
MAVProxy uploads it, written with 6 decimals of a degree: 0.11 m)."""


def is_home_row(mission: list, home: geo.Home) -> bool:
    """Whether item 0 of ``mission`` is a home row rather than a first target: a NAV_WAYPOINT
    within HOME_ROW_M of home, altitude included, with a position item after it. ArduPilot
    takes item 0 as home and so do the QGC WPL files MAVProxy's ``wp load`` uploads row by
    row; for an airship at altitude, flying to home on the ground first is never meant."""
    if len(mission) < 2 or mission[0].command != NAV_WAYPOINT:
        return False
    if not any(it.is_nav for it in mission[1:]):
        return False
    return bool(np.linalg.norm(mission[0].ned(home)) < HOME_ROW_M)


def item_at(p_n, home: geo.Home, command: int = NAV_WAYPOINT, relative: bool = True,
            **params) -> MissionItem:
    """A position item at NED ``p_n`` (m) about ``home``; ``params`` are param1..param4."""
    lat, lon, alt_mm = geo.global_from_local(p_n, home)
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

NAV_FRAMES = {FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL,
              FRAME_GLOBAL_RELATIVE_ALT}
"""Frames a position item may use: the _INT frames and their float aliases (MAVProxy files)."""
LAT_MAX_E7 = 900_000_000
LON_MAX_E7 = 1_800_000_000
LOITER_TURNS_MAX = 1000.0
LOITER_RADIUS_MIN_M = 50.0
LOITER_RADIUS_MAX_M = 100e3
SPEED_TYPES = (0.0, 1.0, 2.0, 3.0)  # DO_CHANGE_SPEED param1 (SPEED_TYPE, common.xml)
SPEED_MAX_MS = 100.0


Names = Callable[[str, int], "str | None"]
"""``names(enum, value)``: the MAVLink name of a MAV_CMD or MAV_FRAME value (without the
prefix), or None; the MAVLink adapter's :func:`airship.io.mavlink.enum_name` is one."""


def _no_names(enum_name: str, value: int) -> str | None:
    return None


def command_label(command: int, names: Names = _no_names) -> str:
    """``MAV_CMD 22 (NAV_TAKEOFF)``: the number and, when ``names`` knows it, the name."""
    name = names("MAV_CMD", command)
    return f"MAV_CMD {command}" if name is None else f"MAV_CMD {command} ({name})"


def _frame_label(frame: int, names: Names) -> str:
    name = names("MAV_FRAME", frame)
    return f"frame {frame}" if name is None else f"frame {frame} ({name})"


def _finite(v) -> bool:
    try:
        return math.isfinite(v)
    except TypeError:
        return False


def _is_int32(v) -> bool:
    return isinstance(v, numbers.Integral) and geo.INT32_MIN <= v <= geo.INT32_MAX


def check_item(item: MissionItem, names: Names = _no_names) -> tuple[int, str] | None:
    """None if the autopilot accepts ``item``, else (MAV_MISSION_RESULT, reason).

    The reason names the command (``MAV_CMD 16 (NAV_WAYPOINT): ...``); callers that know the
    item's index prefix ``item N: ``. ``x``/``y`` must be integers (degE7 for position items);
    a caller converting a float MISSION_ITEM passes NaN for a non-finite latitude or longitude,
    which is refused here like any other invalid value.
    """
    cmd = item.command
    label = command_label(cmd, names)
    if cmd not in SUPPORTED_COMMANDS:
        return Result.UNSUPPORTED, f"{label} is not supported"
    if item.command in (NAV_WAYPOINT, NAV_LOITER_TURNS):
        if item.frame not in NAV_FRAMES:
            return (Result.UNSUPPORTED_FRAME,
                    f"{label}: {_frame_label(item.frame, names)} is not supported (use "
                    "GLOBAL_INT or GLOBAL_RELATIVE_ALT_INT)")
        if not (isinstance(item.x, numbers.Integral) and abs(item.x) <= LAT_MAX_E7):
            return (Result.INVALID_PARAM5_X,
                    f"{label}: latitude {item.x} degE7 is not within +-90 deg")
        if not (isinstance(item.y, numbers.Integral) and abs(item.y) <= LON_MAX_E7):
            return (Result.INVALID_PARAM6_Y,
                    f"{label}: longitude {item.y} degE7 is not within +-180 deg")
        if not _finite(item.z):
            return Result.INVALID_PARAM7, f"{label}: altitude {item.z} is not finite"
    else:
        # Non-position items travel x and y in MISSION_ITEM_INT's int32 fields as they are.
        if not _is_int32(item.x):
            return Result.INVALID_PARAM5_X, f"{label}: param5 {item.x} is not an int32"
        if not _is_int32(item.y):
            return Result.INVALID_PARAM6_Y, f"{label}: param6 {item.y} is not an int32"
    p1, p2, p3, p4 = item.param1, item.param2, item.param3, item.param4
    if cmd == NAV_WAYPOINT:
        if not (_finite(p1) and p1 >= 0):
            return Result.INVALID_PARAM1, f"{label}: hold time {p1} s must be >= 0"
        if not (_finite(p2) and p2 >= 0):
            return (Result.INVALID_PARAM2,
                    f"{label}: acceptance radius {p2} m must be >= 0")
        if not _finite(p3):
            return Result.INVALID_PARAM3, f"{label}: pass radius {p3} is not finite"
        if not (_finite(p4) or _is_nan(p4)):
            return Result.INVALID_PARAM4, f"{label}: yaw {p4} must be finite or NaN"
    elif cmd == NAV_LOITER_TURNS:
        if not (_finite(p1) and 0 < p1 <= LOITER_TURNS_MAX):
            return (Result.INVALID_PARAM1,
                    f"{label}: turns {p1} must be in (0, {LOITER_TURNS_MAX:g}]")
        if p2 not in (0.0, 1.0):
            return (Result.INVALID_PARAM2,
                    f"{label}: heading required {p2} must be 0 or 1")
        if not (_finite(p3) and LOITER_RADIUS_MIN_M <= abs(p3) <= LOITER_RADIUS_MAX_M):
            return (Result.INVALID_PARAM3,
                    f"{label}: radius {p3} m must be {LOITER_RADIUS_MIN_M:g} m to "
                    f"{LOITER_RADIUS_MAX_M / 1e3:g} km in magnitude")
        if not (_finite(p4) or _is_nan(p4)):
            return Result.INVALID_PARAM4, f"{label}: xtrack {p4} must be finite or NaN"
    elif cmd == DO_CHANGE_SPEED:
        if p1 not in SPEED_TYPES:
            return (Result.INVALID_PARAM1,
                    f"{label}: speed type {p1} must be 0, 1, 2 or 3")
        if not (_finite(p2) and (p2 in (-1.0, -2.0) or 0 < p2 <= SPEED_MAX_MS)):
            return (Result.INVALID_PARAM2,
                    f"{label}: speed {p2} m/s must be -1, -2 or in (0, {SPEED_MAX_MS:g}]")
    return None


def _is_nan(v) -> bool:
    try:
        return math.isnan(v)
    except TypeError:
        return False


def check_mission(items, max_items: int = MAX_ITEMS, names: Names = _no_names
                  ) -> tuple[int, str] | None:
    """None if the autopilot accepts the whole mission, else (MAV_MISSION_RESULT, reason).

    More than ``max_items`` items: MAV_MISSION_NO_SPACE. Otherwise the first refused item's
    result, its reason prefixed with ``item N: `` (N its seq, from 0).
    """
    items = list(items)
    if len(items) > max_items:
        return (Result.NO_SPACE,
                f"mission of {len(items)} items exceeds the limit of {max_items}")
    for seq, item in enumerate(items):
        bad = check_item(item, names)
        if bad is not None:
            return bad[0], f"item {seq}: {bad[1]}"
    return None
