"""Mission files (QGC WPL 110) and the paper's helix as a mission.

File format ("QGC WPL 110"): a header line ``QGC WPL 110``, then
one line per row with 12 TAB-separated columns::

    INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X/LAT Y/LON Z/ALT AUTOCONTINUE

Our choices, where the format leaves room:

* **Row 0 is home, the items are rows 1..N** (item k is row k + 1), the convention of
  QGroundControl (which reads row 0 of a WPL 110 file as its planned home and uploads the rest),
  Mission Planner and ArduPilot. Row 0 is written as a NAV_WAYPOINT in GLOBAL (frame 0, altitude
  above mean sea level) at home with CURRENT 1; on reading it must be a NAV_WAYPOINT (or
  command 0, Mission Planner's home) in a geodetic frame, and it is returned as the file's home,
  never as an item. Over MAVLink the vehicle's item 0 stays an ordinary item
  (:mod:`airship.mission.items`): the home row is a property of files. MAVProxy's ``wp load``
  uploads every row, row 0 included, and ``wp save`` writes item k as row k (docs/missions.md).
  CURRENT is written 1 for row 0 and 0 otherwise, and ignored on reading (beyond being 0 or 1).
* X/LAT and Y/LON are degrees in every frame (as MAVProxy and QGroundControl write them), written
  with 8 decimals from the items' degE7 integers, so they read back to the same integers. Z/ALT is
  metres (3 decimals when that is exact, else the shortest exact form); P1-P4 are written in the
  shortest form that reads back to the same float.
* The FRAME is kept as written: a file in GLOBAL_RELATIVE_ALT (3) reads as frame 3, not 6
  (:meth:`airship.mission.items.MissionItem.ned` understands both).
* NaN is allowed in P1-P4 (MAVLink's "unchanged", e.g. the yaw of NAV_WAYPOINT) but not in X, Y
  or Z. DO_ commands have no position: we write their X, Y and Z as 0.

The reader is tolerant in layout like pymavlink's (``mavwp.MAVWPLoader``): blank lines and lines
starting with ``#`` are skipped, fields are split on any whitespace (tabs or spaces). It is strict
in content: exactly 12 fields, indices 0..n-1 in order, plain decimal numbers (no ``1_0``, no
``inf``, no hex). Every problem raises :class:`ValueError` naming the line.

The helix (:func:`helix_mission`) is the paper's reference trajectory, eq. (66)
(:class:`airship.mission.trajectory.Helix`): horizontal speed V_h, a turn of period T (radius
R = V_h T / (2 pi), right/clockwise seen from above for ``direction=+1``) and a steady climb V_z,
from ``start`` in NED about home. It comes in two forms:

* ``"waypoints"``: NAV_WAYPOINT items: the start, the vertices of a polygon circumscribing the
  helix's circle with sides tangent to it at points evenly spaced in time (each vertex at the
  altitude of the helix half-way along its fillet), and the end. The mission reference's
  largest-fit fillets of such a polygon are the circle itself, so the flown path is eq. (66)
  to the items' resolution, leaving the start along the helix's tangent.
* ``"loiter"``: a NAV_WAYPOINT at the start, then ONE NAV_LOITER_TURNS about the helix centre at
  the final altitude, param1 = turns, param3 = the signed radius (positive = clockwise, MAVLink's
  convention). Our semantics of NAV_LOITER_TURNS: the vehicle climbs (or descends) evenly from
  the altitude at which it enters the loiter to the item's altitude over the turns, i.e. a whole
  helix in one item. Entered from the start waypoint (which lies on the circle, heading north),
  that is exactly eq. (66).
"""

from __future__ import annotations

import dataclasses
import math
import operator
import os
import re
import tempfile

from airship.mission import geodesy as geo
from airship.mission import items as M
from airship.mission.trajectory import Helix

HEADER = "QGC WPL 110"
COLUMNS = ("INDEX", "CURRENT", "FRAME", "COMMAND", "P1", "P2", "P3", "P4", "X/LAT", "Y/LON",
           "Z/ALT", "AUTOCONTINUE")

# Frames whose X/Y are a latitude and longitude (checked against +-90 and +-180 deg on reading).
GEODETIC_FRAMES = {M.FRAME_GLOBAL, M.FRAME_GLOBAL_RELATIVE_ALT, M.FRAME_GLOBAL_INT,
                    M.FRAME_GLOBAL_RELATIVE_ALT_INT, M.FRAME_GLOBAL_TERRAIN_ALT,
                    M.FRAME_GLOBAL_TERRAIN_ALT_INT}

# Plain decimal numbers only: Python's float() would also take "1_0", "inf" and " 1".
_INT_RE = re.compile(r"[+-]?\d+\Z")
_FLOAT_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_NAN_RE = re.compile(r"[+-]?nan\Z", re.IGNORECASE)


# ---------------------------------------------------------------------------------------------
# Writing.


def _deg_from_e7(e7: int) -> str:
    """degE7 integer -> degrees with 8 decimals, exactly (integer arithmetic, no rounding)."""
    sign = "-" if e7 < 0 else ""
    whole, frac = divmod(abs(e7), 10**7)
    return f"{sign}{whole}.{frac:07d}0"


def _float_text(v: float) -> str:
    """The shortest of a few readable forms that reads back to exactly ``v``."""
    if math.isnan(v):
        return "nan"
    for text in (f"{v:.8g}", repr(v)):
        if float(text) == v:
            return text
    return repr(v)  # repr always round-trips; not reached


def _alt_text(z: float) -> str:
    """Altitude in m: 3 decimals (mm) when that is exact, else the shortest exact form."""
    text = f"{z:.3f}"
    return text if float(text) == z else repr(z)


def check_int(value, what: str, low: int, high: int) -> int:
    try:
        v = operator.index(value)
    except TypeError:
        raise ValueError(f"{what} must be an integer, got {value!r}") from None
    if not low <= v <= high:
        raise ValueError(f"{what} must be in {low}..{high}, got {v}")
    return v


@dataclasses.dataclass(frozen=True)
class MissionFile:
    """What a mission file holds: its ``home`` (None when the file names none: a WPL file
    without rows, a .plan whose plannedHomePosition is null) and the mission ``items``, item 0
    first (:mod:`airship.mission.plan` reads and writes .plan files into the same)."""

    home: geo.Home | None
    items: list[M.MissionItem]


HOME_COMMANDS = (M.NAV_WAYPOINT, 0)
"""Commands a WPL row 0 (home) may carry: NAV_WAYPOINT, or 0 as Mission Planner writes home
(pymavlink's ``mavwp`` turns a command 0 in row 0 into NAV_WAYPOINT)."""


def home_row(home: geo.Home) -> M.MissionItem:
    """Home as WPL row 0 writes it: NAV_WAYPOINT in GLOBAL (altitude above mean sea level)."""
    return M.MissionItem(command=M.NAV_WAYPOINT, frame=M.FRAME_GLOBAL,
                         x=round(home.lat_deg * 1e7), y=round(home.lon_deg * 1e7),
                         z=float(home.alt_m))


def _item_line(row: int, it: M.MissionItem, where: str) -> str:
    command = check_int(it.command, f"{where}: command", 0, 65535)
    frame = check_int(it.frame, f"{where}: frame", 0, 255)
    x = check_int(it.x, f"{where}: x (degE7)", -geo.INT32_MAX, geo.INT32_MAX)
    y = check_int(it.y, f"{where}: y (degE7)", -geo.INT32_MAX, geo.INT32_MAX)
    autocontinue = check_int(it.autocontinue, f"{where}: autocontinue", 0, 1)
    params = []
    for k in range(1, 5):
        p = float(getattr(it, f"param{k}"))
        if math.isinf(p):
            raise ValueError(f"{where}: param{k} must be finite or NaN, got {p!r}")
        params.append(_float_text(p))
    z = float(it.z)
    if not math.isfinite(z):
        raise ValueError(f"{where}: z (altitude) must be finite, got {z!r}")
    cols = [str(row), "1" if row == 0 else "0", str(frame), str(command), *params,
            _deg_from_e7(x), _deg_from_e7(y), _alt_text(z), str(autocontinue)]
    return "\t".join(cols)


def write_wpl(items: list[M.MissionItem], home: geo.Home = geo.HOME_ORIGIN) -> str:
    """The QGC WPL 110 text of ``items``: row 0 ``home`` (default the HOME_* parameters'
    defaults, 0, 0, 0), then item k as row k + 1; ends with a newline."""
    lines = [HEADER, _item_line(0, home_row(home), "home")]
    lines += [_item_line(k + 1, it, f"item {k}") for k, it in enumerate(items)]
    return "\n".join(lines) + "\n"


def save_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file beside it, then a rename)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".mission-", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def save_wpl(path, items: list[M.MissionItem], home: geo.Home = geo.HOME_ORIGIN) -> None:
    """Write ``items`` (and ``home`` as row 0) to ``path`` as QGC WPL 110, atomically."""
    save_text(path, write_wpl(items, home))  # any ValueError before the file is touched


# ---------------------------------------------------------------------------------------------
# Reading.


def _parse_int(text: str, column: str, where: str) -> int:
    if not _INT_RE.match(text):
        raise ValueError(f"{where}: {column} must be an integer, got {text!r}")
    return int(text)


def _parse_float(text: str, column: str, where: str, allow_nan: bool) -> float:
    if allow_nan and _NAN_RE.match(text):
        return math.nan
    if not _FLOAT_RE.match(text):
        kind = "a number or nan" if allow_nan else "a finite number"
        raise ValueError(f"{where}: {column} must be {kind}, got {text!r}")
    v = float(text)
    if math.isinf(v):  # e.g. 1e999
        raise ValueError(f"{where}: {column} is out of range, got {text!r}")
    return v


def _parse_item(fields: list[str], expected_index: int, where: str) -> M.MissionItem:
    if len(fields) != 12:
        raise ValueError(f"{where}: expected 12 fields, got {len(fields)}")
    index, current, frame, command = (_parse_int(t, c, where)
                                      for t, c in zip(fields[:4], COLUMNS[:4], strict=True))
    if index != expected_index:
        raise ValueError(f"{where}: INDEX {index} out of order, expected {expected_index}")
    if current not in (0, 1):
        raise ValueError(f"{where}: CURRENT must be 0 or 1, got {current}")
    if not 0 <= frame <= 255:
        raise ValueError(f"{where}: FRAME must be in 0..255, got {frame}")
    if not 0 <= command <= 65535:
        raise ValueError(f"{where}: COMMAND must be in 0..65535, got {command}")
    params = [_parse_float(t, c, where, allow_nan=True)
              for t, c in zip(fields[4:8], COLUMNS[4:8], strict=True)]
    lat, lon, alt = (_parse_float(t, c, where, allow_nan=False)
                     for t, c in zip(fields[8:11], COLUMNS[8:11], strict=True))
    if frame in GEODETIC_FRAMES:
        if not -90.0 <= lat <= 90.0:
            raise ValueError(f"{where}: X/LAT must be within +-90 deg, got {fields[8]!r}")
        if not -180.0 <= lon <= 180.0:
            raise ValueError(f"{where}: Y/LON must be within +-180 deg, got {fields[9]!r}")
    x, y = round(lat * 1e7), round(lon * 1e7)
    for v, c, t in ((x, "X/LAT", fields[8]), (y, "Y/LON", fields[9])):
        if abs(v) > geo.INT32_MAX:
            raise ValueError(f"{where}: {c} does not fit degE7 int32, got {t!r}")
    autocontinue = _parse_int(fields[11], COLUMNS[11], where)
    if autocontinue not in (0, 1):
        raise ValueError(f"{where}: AUTOCONTINUE must be 0 or 1, got {autocontinue}")
    return M.MissionItem(command=command, frame=frame, param1=params[0], param2=params[1],
                         param3=params[2], param4=params[3], x=x, y=y, z=alt,
                         autocontinue=autocontinue)


def _home_of(row: M.MissionItem, where: str) -> geo.Home:
    """The home a WPL row 0 names; ValueError unless it is a home row."""
    if row.command not in HOME_COMMANDS:
        raise ValueError(
            f"{where}: row 0 is home in QGC WPL 110 (the items start at row 1), so it must be "
            f"a NAV_WAYPOINT (16) at home, got {M.command_label(row.command)}; a file whose "
            "row 0 is its first item needs a home row before it (docs/missions.md)")
    if row.frame not in GEODETIC_FRAMES:
        raise ValueError(f"{where}: row 0 (home) must be in a geodetic frame (0, 3, 5, 6, 10 "
                         f"or 11), got frame {row.frame}")
    try:
        return geo.Home(lat_deg=row.x / 1e7, lon_deg=row.y / 1e7, alt_m=row.z)
    except ValueError as exc:
        raise ValueError(f"{where}: row 0 (home): {exc}") from None


def parse_wpl(text: str) -> MissionFile:
    """Home (row 0) and items (rows 1..N) of a QGC WPL 110 text; :class:`ValueError` naming
    the line on any problem. A text with the header and no rows has no home and no items."""
    if text.startswith("\ufeff"):  # a UTF-8 byte-order mark some Windows tools write
        text = text[1:]
    rows: list[M.MissionItem] = []
    home = None
    header_seen = False
    lineno = 0
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"line {lineno}"
        if not header_seen:
            header = " ".join(line.split())
            if header != HEADER:
                if header.startswith("QGC WPL"):
                    raise ValueError(f"{where}: unsupported format {header!r}, "
                                     f"only {HEADER!r} is read")
                raise ValueError(f"{where}: expected the header {HEADER!r}, got {line[:40]!r}")
            header_seen = True
            continue
        rows.append(_parse_item(line.split(), len(rows), where))
        if len(rows) == 1:
            home = _home_of(rows[0], where)
    if not header_seen:
        raise ValueError(f"line {lineno + 1}: no {HEADER!r} header (empty file)")
    return MissionFile(home=home, items=rows[1:])


def read_wpl(text: str) -> list[M.MissionItem]:
    """The items (rows 1..N) of a QGC WPL 110 text; row 0, home, is checked and left out."""
    return parse_wpl(text).items


def load_text(path, parse):
    """``parse`` of the UTF-8 text of the file ``path``; ValueError messages start with the
    path (also for a file that is not UTF-8 text)."""
    try:
        with open(path, encoding="utf-8") as f:
            return parse(f.read())
    except UnicodeDecodeError as exc:
        raise ValueError(f"{os.fspath(path)}: not a text file (byte {exc.start} is not "
                         "UTF-8)") from None
    except ValueError as exc:
        raise ValueError(f"{os.fspath(path)}: {exc}") from None


def load_wpl(path) -> list[M.MissionItem]:
    """The items of the QGC WPL 110 file ``path`` (rows 1..N; row 0 is home)."""
    return load_text(path, parse_wpl).items


# ---------------------------------------------------------------------------------------------
# The helix, eq. (66), as a mission.

FORMS = ("waypoints", "loiter")
DEFAULT_PERIOD = 300.0
"""The paper's turn period T, s (eq. 66), used when neither period nor radius is given."""


def _finite(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def helix_turn(speed: float, period: float | None = None,
               radius: float | None = None) -> tuple[float, float]:
    """(period s, radius m) of the turn, from one of them: R = V_h T / (2 pi), eq. (66).

    Both positive (the direction of the turn is separate). Neither given: the paper's 300 s.
    """
    speed = _finite("speed", speed)
    if speed <= 0.0:
        raise ValueError(f"speed must be > 0, got {speed:g}")
    if period is not None and radius is not None:
        raise ValueError("give either period or radius, not both")
    if radius is not None:
        radius = _finite("radius", radius)
        if radius <= 0.0:
            raise ValueError(f"radius must be > 0 (use direction=-1 to turn left), "
                             f"got {radius:g}")
        return 2.0 * math.pi * radius / speed, radius
    period = DEFAULT_PERIOD if period is None else _finite("period", period)
    if period <= 0.0:
        raise ValueError(f"period must be > 0 (use direction=-1 to turn left), got {period:g}")
    return period, speed * period / (2.0 * math.pi)


def _change_speed(speed: float) -> M.MissionItem:
    # MAV_CMD_DO_CHANGE_SPEED: param1 speed type (1 = ground speed), param2 speed m/s,
    # param3 throttle (-1 = no change); no position.
    return M.MissionItem(command=M.DO_CHANGE_SPEED, frame=M.FRAME_MISSION, param1=1.0,
                         param2=speed, param3=-1.0, param4=0.0, x=0, y=0, z=0.0)


def _tidy_alt(it: M.MissionItem) -> M.MissionItem:
    """Snap z to whole mm when it is only float noise away (842.9200000000001 -> 842.92).

    item_at gives alt_mm * 1e-3 - home alt; the snap moves z by < 1e-9 m, keeps the same mm on
    the wire, and lets the file say ``842.920``.
    """
    snapped = round(it.z, 3)
    return dataclasses.replace(it, z=snapped) if abs(snapped - it.z) < 1e-9 else it


def _waypoint(p_n, home: geo.Home) -> M.MissionItem:
    # NAV_WAYPOINT: param1 hold 0 s, param2 acceptance radius 0 (the autopilot's default),
    # param3 pass radius 0, param4 yaw NaN (unchanged). item_at refuses NaN, so set it after.
    it = M.item_at(p_n, home, M.NAV_WAYPOINT, relative=True,
                   param1=0.0, param2=0.0, param3=0.0, param4=0.0)
    return dataclasses.replace(_tidy_alt(it), param4=math.nan)


def helix_mission(home: geo.Home, speed: float = 20.0, period: float | None = None,
                  radius: float | None = None, climb: float = 1.0, turns: float = 1.0,
                  points_per_turn: int = 36,
                  start: tuple[float, float, float] = (40.0, -50.0, -19960.0),
                  form: str = "waypoints", direction: int = +1) -> list[M.MissionItem]:
    """The paper's helix, eq. (66), as a mission about ``home`` (altitudes above home).

    ``speed`` V_h (m/s, > 0); the turn from ``period`` T (s) or ``radius`` (m), not both
    (neither: T = 300 s); ``climb`` V_z (m/s, positive up); ``turns`` (> 0, fractional ok);
    ``start`` the NED point at t = 0 (m about home); ``direction`` +1 turns right (clockwise seen
    from above), -1 left. Items: DO_CHANGE_SPEED to ``speed``, then for ``form`` "waypoints"
    NAV_WAYPOINTs at the start, at ``ceil(turns * points_per_turn)`` vertices of the circumscribed
    polygon and at the end (see the module docstring), or for "loiter" a NAV_WAYPOINT at the
    start and one NAV_LOITER_TURNS about the centre at the final altitude (see the module
    docstring for its climbing semantics).
    """
    period, radius = helix_turn(speed, period, radius)
    speed = float(speed)
    climb = _finite("climb", climb)
    turns = _finite("turns", turns)
    if turns <= 0.0:
        raise ValueError(f"turns must be > 0, got {turns:g}")
    if isinstance(points_per_turn, bool) or not isinstance(points_per_turn, int):
        raise ValueError(f"points_per_turn must be an integer, got {points_per_turn!r}")
    if points_per_turn < 3:
        raise ValueError(f"points_per_turn must be >= 3, got {points_per_turn}")
    try:
        start = tuple(_finite("start", v) for v in start)
    except TypeError:
        raise ValueError(f"start must be three numbers (N, E, D), got {start!r}") from None
    if len(start) != 3:
        raise ValueError(f"start must be three numbers (N, E, D), got {len(start)}")
    if form not in FORMS:
        raise ValueError(f"form must be one of {', '.join(FORMS)}, got {form!r}")
    if direction not in (1, -1) or isinstance(direction, bool):
        raise ValueError(f"direction must be +1 (right) or -1 (left), got {direction!r}")

    duration = turns * period
    helix = Helix(start=start, v_h=speed, v_z=climb, period=direction * period)
    end_down = start[2] - climb * duration
    for what, down in (("start", start[2]), ("final", end_down)):
        if abs(home.alt_m - down) * 1e3 > geo.INT32_MAX:
            raise ValueError(f"the {what} altitude {home.alt_m - down:.6g} m does not fit "
                             "MAVLink's int32 mm")

    items = [_change_speed(speed)]
    targets = []  # (item, intended NED) of the position items, checked below
    centre = (start[0], start[1] + direction * radius)  # R to the right of north for a right turn
    if form == "waypoints":
        segments = max(1, math.ceil(turns * points_per_turn - 1e-9))
        if segments + 3 > M.MAX_ITEMS:
            raise ValueError(f"{turns:g} turns at {points_per_turn} points per turn need "
                             f"{segments + 3} items, more than the autopilot's {M.MAX_ITEMS}")
        # The polygon circumscribes the circle, its sides tangent to it at the points
        # k * duration / segments, the start and the end among them: the largest-fit fillets
        # of the mission reference (autopilot/control/reference.py) then have radius R and
        # touch the sides at those points, so the flown path is the circle itself from the
        # first metre, leaving the start along the helix's tangent. Each vertex's altitude is
        # the helix's at its fillet's midpoint, where the reference attains it.
        half = 0.5 * duration / segments
        out = 1.0 / math.cos(math.pi * turns / segments)  # centre to vertex, in radii
        targets.append((_waypoint(start, home), start))
        for k in range(segments):
            p = helix.sample((2 * k + 1) * half)[0]
            vertex = (centre[0] + out * (p[0] - centre[0]), centre[1] + out * (p[1] - centre[1]),
                      p[2])
            targets.append((_waypoint(vertex, home), vertex))
        end = helix.sample(duration)[0]
        targets.append((_waypoint(end, home), end))
    else:
        # The loiter about eq. (66)'s centre, at the final altitude.
        centre = (*centre, end_down)
        loiter = _tidy_alt(M.item_at(centre, home, M.NAV_LOITER_TURNS, relative=True,
                                     param1=turns, param2=0.0, param3=direction * radius,
                                     param4=0.0))
        targets.append((_waypoint(start, home), start))
        targets.append((loiter, centre))
    items += [it for it, _ in targets]

    # The items must hold the helix: flat earth about home, degE7 (1.1 cm) and mm resolution.
    for it, p in targets:
        err = math.dist(it.ned(home), p)
        if err > 0.05:
            raise ValueError(f"the helix point {tuple(round(float(a), 2) for a in p)} m NED is "
                             f"not representable about home (off by {err:.3g} m)")
    if form == "loiter":
        # The loiter's implied climb (our semantics: even over the turns) must be V_z.
        rise = targets[1][0].z - targets[0][0].z
        if abs(rise - climb * duration) > 2e-3:
            raise ValueError(f"loiter rises {rise:.3f} m over {duration:g} s, not "
                             f"{climb * duration:.3f} m (climb {climb:g} m/s)")
    return items
