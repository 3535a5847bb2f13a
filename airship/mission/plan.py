"""QGroundControl ``.plan`` mission files, and a mission file's format chosen by its extension.

What QGroundControl writes and reads (its source: src/MissionManager/PlanMasterController.cc
``saveToJson``/``loadFromFile``, MissionController.cc ``save``/``_loadJsonMissionFileV2``,
MissionItem.cc ``save``/``load``, SimpleMissionItem.cc ``save``, GeoFenceController.cc,
PlanManager.cc ``_handleMissionRequest``; src/Utilities/JsonHelper.cc): one JSON object,

* ``fileType`` "Plan", ``version`` 1, ``groundStation`` (QGroundControl writes its name; we
  write "airship"), and the objects ``mission``, ``geoFence`` {``version`` 2, ``circles``,
  ``polygons``} and ``rallyPoints`` {``version`` 2, ``points``};
* ``mission``: ``version`` 2, ``firmwareType`` (MAV_AUTOPILOT), ``vehicleType`` (MAV_TYPE),
  ``cruiseSpeed`` and ``hoverSpeed`` (m/s, for QGroundControl's time estimates),
  ``globalPlanAltitudeMode``, ``plannedHomePosition`` [lat deg, lon deg, alt m above mean sea
  level] and ``items``;
* a ``SimpleItem`` is one MAVLink mission item: ``type`` "SimpleItem", ``command``, ``frame``,
  ``autoContinue`` (a boolean), ``doJumpId`` (QGroundControl's sequence number, from 1: its home
  is 0) and ``params`` [param1..param4, x, y, z]: x and y in degrees, except in
  MAV_FRAME_MISSION where they are the integers MISSION_ITEM_INT carries (PlanManager scales
  them by 1e7 on the wire in every other frame). A NaN is written ``null`` (Qt writes
  non-finite numbers so) and ``null`` reads as NaN (JsonHelper::possibleNaNJsonValue). An item
  with a position also carries QGroundControl's editor state: ``AltitudeMode`` (1 above home,
  2 above mean sea level, 4 terrain frame), ``Altitude`` (params[6]) and
  ``AMSLAltAboveTerrain`` (null unless terrain heights were looked up).

Home is ``plannedHomePosition``: QGroundControl does not upload it to a vehicle whose firmware
is not ArduPilot (``FirmwarePlugin::sendHomePositionToVehicle`` is false for the generic
firmware this vehicle reports, and for PX4), so the items are the vehicle's items 0..N-1.

Our choices: we write SimpleItems only, and read SimpleItems only: a ``ComplexItem`` (survey,
corridor or structure scan, landing pattern) is refused, since QGroundControl generates its
mission items when it uploads and they are not in the file; so are geofences and rally points
(the vehicle supports neither). ``params`` are the item; ``Altitude`` must agree with params[6]
when the mode is 1 or 2. The JSON is read strictly: no NaN or Infinity literals, no key twice in
an object. Every problem raises :class:`ValueError` naming the place (``mission.items[3]``).
"""

from __future__ import annotations

import json
import math
import os

from airship.mission import geodesy as geo
from airship.mission import items as M
from airship.mission import wpl as MF
from airship.mission.wpl import MissionFile

FILE_TYPE = "Plan"
FILE_VERSION = 1
MISSION_VERSION = 2
FENCE_VERSION = RALLY_VERSION = 2
GROUND_STATION = "airship"
FIRMWARE_GENERIC = 0      # MAV_AUTOPILOT_GENERIC, as the vehicle's HEARTBEAT says
VEHICLE_AIRSHIP = 7       # MAV_TYPE_AIRSHIP
DEFAULT_CRUISE_SPEED = 20.0
"""m/s, MIS_SPEED's default: cruiseSpeed of a mission without a DO_CHANGE_SPEED."""

# QGroundControlQmlGlobal::AltMode: 0 mixed (the plan's global mode only), 1 relative to home,
# 2 above mean sea level, 3 calculated above terrain, 4 terrain frame, 5 none.
ALT_MIXED, ALT_RELATIVE, ALT_ABSOLUTE, ALT_TERRAIN_FRAME = 0, 1, 2, 4
ALT_MODES = {M.FRAME_GLOBAL_RELATIVE_ALT: ALT_RELATIVE,
             M.FRAME_GLOBAL_RELATIVE_ALT_INT: ALT_RELATIVE,
             M.FRAME_GLOBAL: ALT_ABSOLUTE, M.FRAME_GLOBAL_INT: ALT_ABSOLUTE,
             M.FRAME_GLOBAL_TERRAIN_ALT: ALT_TERRAIN_FRAME,
             M.FRAME_GLOBAL_TERRAIN_ALT_INT: ALT_TERRAIN_FRAME}
"""The AltitudeMode written for an item in each frame with a position."""

PLAN_EXTENSIONS = (".plan",)
WPL_EXTENSIONS = (".waypoints", ".txt")
ACCEPTED = ".plan (QGroundControl plan), .waypoints or .txt (QGC WPL 110)"


# ---------------------------------------------------------------------------------------------
# Writing.


def _out_number(v, where: str) -> float | None:
    v = float(v)
    if math.isinf(v):
        raise ValueError(f"{where} must be finite or NaN, got {v!r}")
    return None if math.isnan(v) else v


def _json_item(k: int, it: M.MissionItem) -> dict:
    where = f"item {k}"
    command = MF.check_int(it.command, f"{where}: command", 0, 65535)
    frame = MF.check_int(it.frame, f"{where}: frame", 0, 255)
    x = MF.check_int(it.x, f"{where}: x", -geo.INT32_MAX, geo.INT32_MAX)
    y = MF.check_int(it.y, f"{where}: y", -geo.INT32_MAX, geo.INT32_MAX)
    autocontinue = MF.check_int(it.autocontinue, f"{where}: autocontinue", 0, 1)
    params = [_out_number(getattr(it, f"param{n}"), f"{where}: param{n}") for n in range(1, 5)]
    z = float(it.z)
    if not math.isfinite(z):
        raise ValueError(f"{where}: z (altitude) must be finite, got {z!r}")
    params += [x, y] if frame == M.FRAME_MISSION else [x / 1e7, y / 1e7]
    params.append(z)
    out = {"autoContinue": bool(autocontinue), "command": command, "doJumpId": k + 1,
           "frame": frame, "params": params, "type": "SimpleItem"}
    if frame in ALT_MODES:
        out.update(AMSLAltAboveTerrain=None, Altitude=z, AltitudeMode=ALT_MODES[frame])
    return out


def _cruise_speed(items) -> float:
    for it in items:
        if it.command == M.DO_CHANGE_SPEED and math.isfinite(it.param2) and it.param2 > 0:
            return float(it.param2)
    return DEFAULT_CRUISE_SPEED


def write_plan(items: list[M.MissionItem], home: geo.Home = geo.HOME_ORIGIN) -> str:
    """The QGroundControl .plan (JSON) of ``items`` with ``home`` as plannedHomePosition
    (default the HOME_* parameters' defaults, 0, 0, 0); ends with a newline."""
    rows = [_json_item(k, it) for k, it in enumerate(items)]
    modes = {r["AltitudeMode"] for r in rows if "AltitudeMode" in r}
    speed = _cruise_speed(items)
    mission = {
        "version": MISSION_VERSION, "firmwareType": FIRMWARE_GENERIC,
        "vehicleType": VEHICLE_AIRSHIP, "cruiseSpeed": speed, "hoverSpeed": speed,
        "globalPlanAltitudeMode": modes.pop() if len(modes) == 1 else
        (ALT_RELATIVE if not modes else ALT_MIXED),
        "plannedHomePosition": [float(home.lat_deg), float(home.lon_deg), float(home.alt_m)],
        "items": rows,
    }
    doc = {"fileType": FILE_TYPE, "version": FILE_VERSION, "groundStation": GROUND_STATION,
           "mission": mission,
           "geoFence": {"version": FENCE_VERSION, "circles": [], "polygons": []},
           "rallyPoints": {"version": RALLY_VERSION, "points": []}}
    return json.dumps(doc, indent=4, sort_keys=True, allow_nan=False) + "\n"


def save_plan(path, items: list[M.MissionItem], home: geo.Home = geo.HOME_ORIGIN) -> None:
    """Write ``items`` and ``home`` to ``path`` as a .plan, atomically."""
    MF.save_text(path, write_plan(items, home))  # any ValueError before the file is touched


# ---------------------------------------------------------------------------------------------
# Reading.


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not JSON (QGroundControl writes a NaN as null)")


def _pairs(pairs) -> dict:
    out = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"the key {key!r} appears twice in one object")
        out[key] = value
    return out


def _need(obj: dict, key: str, where: str):
    if key not in obj:
        raise ValueError(f"{where}: the key {key!r} is missing")
    return obj[key]


def _object(v, where: str) -> dict:
    if not isinstance(v, dict):
        raise ValueError(f"{where} must be an object, got {type(v).__name__}")
    return v


def _integer(v, where: str, low: int, high: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int | float) or \
            (isinstance(v, float) and not v.is_integer()):
        raise ValueError(f"{where} must be an integer, got {v!r}")
    v = int(v)
    if not low <= v <= high:
        raise ValueError(f"{where} must be in {low}..{high}, got {v}")
    return v


def _number(v, where: str, null: bool) -> float:
    if v is None and null:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        kind = "a number or null" if null else "a number"
        raise ValueError(f"{where} must be {kind}, got {v!r}")
    v = float(v)
    if math.isinf(v):  # e.g. 1e999
        raise ValueError(f"{where} is out of range")
    return v


def _degrees_e7(v, where: str, limit: float | None) -> int:
    deg = _number(v, where, null=False)
    if limit is not None and not -limit <= deg <= limit:
        raise ValueError(f"{where} must be within +-{limit:g} deg, got {deg!r}")
    e7 = round(deg * 1e7)
    if abs(e7) > geo.INT32_MAX:
        raise ValueError(f"{where} does not fit degE7 int32, got {deg!r}")
    return e7


def _home(v) -> geo.Home | None:
    where = "mission.plannedHomePosition"
    if not isinstance(v, list) or len(v) != 3:
        raise ValueError(f"{where} must be [latitude, longitude, altitude], got {v!r}")
    lat, lon, alt = (_number(c, f"{where}[{n}]", null=True) for n, c in enumerate(v))
    if any(math.isnan(c) for c in (lat, lon, alt)):
        return None  # QGroundControl's "no planned home"
    try:
        return geo.Home(lat_deg=lat, lon_deg=lon, alt_m=alt)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _item(v, where: str) -> M.MissionItem:
    obj = _object(v, where)
    kind = obj.get("type")
    if kind == "ComplexItem":
        raise ValueError(
            f"{where}: a ComplexItem ({obj.get('complexItemType', 'of no type')}) is not read: "
            "QGroundControl generates its mission items when it uploads them, they are not in "
            "the file; only SimpleItems are (upload it from QGroundControl, or plan it with "
            "simple items)")
    if kind != "SimpleItem":
        raise ValueError(f"{where}: unknown item type {kind!r}, expected 'SimpleItem'")
    command = _integer(_need(obj, "command", where), f"{where}.command", 0, 65535)
    frame = _integer(_need(obj, "frame", where), f"{where}.frame", 0, 255)
    autocontinue = _need(obj, "autoContinue", where)
    if not isinstance(autocontinue, bool):
        raise ValueError(f"{where}.autoContinue must be true or false, got {autocontinue!r}")
    params = _need(obj, "params", where)
    if not isinstance(params, list) or len(params) != 7:
        raise ValueError(f"{where}.params must be an array of 7 values, got {params!r}")
    p = [_number(params[n], f"{where}.params[{n}]", null=True) for n in range(4)]
    if frame == M.FRAME_MISSION:
        x, y = (_integer(params[n], f"{where}.params[{n}]", geo.INT32_MIN, geo.INT32_MAX)
                for n in (4, 5))
    else:
        geodetic = frame in MF.GEODETIC_FRAMES
        x = _degrees_e7(params[4], f"{where}.params[4] (latitude)", 90.0 if geodetic else None)
        y = _degrees_e7(params[5], f"{where}.params[5] (longitude)",
                        180.0 if geodetic else None)
    z = _number(params[6], f"{where}.params[6] (altitude)", null=False)
    if "doJumpId" in obj:
        _integer(obj["doJumpId"], f"{where}.doJumpId", -1, 2**31 - 1)
    if "AMSLAltAboveTerrain" in obj:
        _number(obj["AMSLAltAboveTerrain"], f"{where}.AMSLAltAboveTerrain", null=True)
    if "AltitudeMode" in obj or "Altitude" in obj:
        mode = _integer(_need(obj, "AltitudeMode", where), f"{where}.AltitudeMode", 0, 5)
        alt = _number(_need(obj, "Altitude", where), f"{where}.Altitude", null=True)
        if mode in (ALT_RELATIVE, ALT_ABSOLUTE) and not math.isnan(alt) and alt != z:
            raise ValueError(f"{where}: Altitude {alt!r} differs from params[6] {z!r}")
    return M.MissionItem(command=command, frame=frame, param1=p[0], param2=p[1], param3=p[2],
                         param4=p[3], x=x, y=y, z=z, autocontinue=int(autocontinue))


def _no_fence_or_rally(root: dict) -> None:
    for key, lists in (("geoFence", ("circles", "polygons")), ("rallyPoints", ("points",))):
        if key not in root:
            continue
        obj = _object(root[key], key)
        for name in lists:
            if obj.get(name):
                raise ValueError(f"{key}.{name}: the vehicle supports no {key} (fence and "
                                 "rally missions are refused); remove them from the plan")


def parse_plan(text: str) -> MissionFile:
    """Home (plannedHomePosition) and items of a QGroundControl .plan text."""
    if text.startswith("\ufeff"):
        text = text[1:]
    try:
        root = json.loads(text, parse_constant=_refuse_constant, object_pairs_hook=_pairs)
    except json.JSONDecodeError as exc:
        raise ValueError(f"line {exc.lineno} column {exc.colno}: not JSON: {exc.msg}") from None
    root = _object(root, "the plan")
    if root.get("fileType") != FILE_TYPE:
        raise ValueError(f"fileType must be {FILE_TYPE!r}, got {root.get('fileType')!r}")
    version = _integer(_need(root, "version", "the plan"), "version", 0, 2**31 - 1)
    if version != FILE_VERSION:
        raise ValueError(f"plan version {version} is not read, only {FILE_VERSION}")
    if "groundStation" in root and not isinstance(root["groundStation"], str):
        raise ValueError(f"groundStation must be a string, got {root['groundStation']!r}")
    _no_fence_or_rally(root)
    mission = _object(_need(root, "mission", "the plan"), "mission")
    if "version" in mission:  # QGroundControl writes it and does not check it on loading
        version = _integer(mission["version"], "mission.version", 0, 2**31 - 1)
        if version != MISSION_VERSION:
            raise ValueError(f"mission version {version} is not read, only {MISSION_VERSION}")
    for key in ("firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed",
                "globalPlanAltitudeMode"):
        if key in mission:
            _number(mission[key], f"mission.{key}", null=False)
    home = _home(_need(mission, "plannedHomePosition", "mission"))
    rows = _need(mission, "items", "mission")
    if not isinstance(rows, list):
        raise ValueError(f"mission.items must be an array, got {type(rows).__name__}")
    return MissionFile(home=home,
                       items=[_item(v, f"mission.items[{k}]") for k, v in enumerate(rows)])


def read_plan(text: str) -> list[M.MissionItem]:
    """The items of a .plan text."""
    return parse_plan(text).items


def load_plan(path) -> list[M.MissionItem]:
    """The items of the .plan file ``path``; ValueError messages start with the path."""
    return MF.load_text(path, parse_plan).items


# ---------------------------------------------------------------------------------------------
# Either format, by extension.


def file_format(path) -> str:
    """``"plan"`` or ``"wpl"`` by the extension of ``path`` (any case); ValueError naming the
    file and the accepted extensions otherwise."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext in PLAN_EXTENSIONS:
        return "plan"
    if ext in WPL_EXTENSIONS:
        return "wpl"
    raise ValueError(f"{os.fspath(path)}: unknown mission file extension "
                     f"{ext or '(none)'!r}: use {ACCEPTED}")


def load_mission(path) -> MissionFile:
    """Home and items of the mission file ``path``, .plan or QGC WPL 110 by its extension."""
    parse = parse_plan if file_format(path) == "plan" else MF.parse_wpl
    return MF.load_text(path, parse)


def save_mission(path, items: list[M.MissionItem], home: geo.Home = geo.HOME_ORIGIN) -> None:
    """Write ``items`` and ``home`` to ``path``, .plan or QGC WPL 110 by its extension."""
    write = write_plan if file_format(path) == "plan" else MF.write_wpl
    MF.save_text(path, write(items, home))
