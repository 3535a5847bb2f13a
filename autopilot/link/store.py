"""Crash-safe files for what the autopilot keeps across restarts (parameters, the mission,
the flight's state, the MAVLink signing key).

A store file is one JSON document ``{"format": ..., "version": 1, "sha256": ..., "data": ...}``
whose digest covers the canonical encoding of ``data``. :func:`save` writes a temporary file in
the same directory, flushes and fsyncs it, renames it over the old one and fsyncs the
directory, so a reader sees the old file or the new one, never a mix; the autopilot's saves
go through one :class:`Writer`, a thread off the control task. :func:`load` refuses anything
cut off, edited, of another format or, for the formats kept here, whose data does not have
the layout they write, and says why; :func:`load_last_good` then falls back to the previous
version (``.prev``), then to the defaults, and says which it took. Every store file is the
owner's only (mode 0600): the signing key is a secret, and the others need no wider reading.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import dataclasses
import math
import threading
from pathlib import Path

from airship.mission.items import MAX_ITEMS, MissionItem, check_mission
from params import table

VERSION = 1
OWNER_ONLY = 0o600


class StoreError(ValueError):
    """The file exists but is not a valid store (truncated, corrupt, wrong format)."""


def _digest(data) -> str:
    canon = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canon.encode()).hexdigest()


def previous(path: str | os.PathLike) -> Path:
    """Where :func:`save` keeps the file it replaces (the last good one)."""
    path = Path(path)
    return path.with_name(path.name + ".prev")


def save(path: str | os.PathLike, fmt: str, data) -> None:
    """Write ``data`` (JSON-able, finite numbers) atomically to ``path``.

    The file it replaces is kept beside it (:func:`previous`) when it is a valid store, so that
    a store damaged later (a disk error, a hand edit) still has a last good version; a damaged
    one is dropped, so that saving over it never loses the good previous version.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": fmt, "version": VERSION, "sha256": _digest(data), "data": data}
    text = json.dumps(doc, sort_keys=True, indent=1, allow_nan=False) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, OWNER_ONLY)  # mkstemp's mode already; said here, not left to it
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if path.exists() and _valid(path, fmt):
            os.replace(path, previous(path))
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    dirfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dirfd)
    finally:
        os.close(dirfd)


def load(path: str | os.PathLike, fmt: str):
    """The ``data`` of a valid store file; None when there is no file.

    Raises :class:`StoreError` naming the problem when the file is not a valid store.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise StoreError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        doc = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, ValueError):
        # ValueError: an integer literal longer than Python converts; RecursionError: nesting
        # deeper than the parser goes. Neither is a store.
        raise StoreError(f"{path}: not a complete store file (truncated or corrupt)") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise StoreError(f"{path}: not a {fmt} store")
    if doc.get("version") != VERSION:
        raise StoreError(f"{path}: store version {doc.get('version')!r}, expected {VERSION}")
    try:
        ok = "data" in doc and doc.get("sha256") == _digest(doc["data"])
    except ValueError:  # a non-finite number: never written by save()
        ok = False
    if not ok:
        raise StoreError(f"{path}: checksum mismatch (truncated or edited)")
    layout = _LAYOUTS.get(fmt)
    if layout is not None:
        try:
            layout(doc["data"])
        except StoreError as exc:
            raise StoreError(f"{path}: {exc}") from None
    return doc["data"]


def _valid(path: Path, fmt: str) -> bool:
    try:
        return load(path, fmt) is not None
    except StoreError:
        return False


def load_last_good(path: str | os.PathLike, fmt: str, check=None, empty: str = "the defaults"):
    """``(value, note)``: the first of the store and its previous version that loads (and that
    ``check(data)`` takes: its result is the value, a StoreError refuses it), else None.

    ``note`` is empty when the store was taken (or neither file exists) and otherwise says
    what was refused, why, and what was taken instead (``empty`` when neither), for a
    STATUSTEXT and the log.
    """
    path = Path(path)
    refused = []
    for p in (path, previous(path)):
        try:
            data = load(p, fmt)
            if data is None:  # none, or a crash between the two renames of save()
                continue
            value = data if check is None else check(data)
        except StoreError as exc:
            msg = str(exc)
            refused.append(msg if msg.startswith(str(p)) else f"{p}: {msg}")
            continue
        if not refused:
            return value, ""
        return value, f"{'; '.join(refused)}; using the last good version {p.name}"
    return None, (f"{'; '.join(refused)}; using {empty}" if refused else "")


# ---------------------------------------------------------------------------------------------
# What is kept: the parameters set over MAVLink, and the mission.

class ParamStore:
    """The values set over MAVLink, kept across restarts (atomic, crash-safe): :meth:`values`
    are ``start`` (the defaults and the ready set) with the stored values over them; saved by
    ``writer``'s thread (:class:`Writer`), without one at once, on the caller."""

    def __init__(self, path: Path, start: dict, writer: Writer | None = None):
        self.path = path
        self.start = dict(start)
        self.writer = writer
        data, self.note = load_last_good(path, "params")
        self.saved: dict = {}
        self.refused: list[str] = []
        for name, value in (data or {}).items():
            try:
                self.saved[name] = table.BY_NAME[name].check(value)
            except KeyError:
                self.refused.append(f"stored parameter {name!r} no longer exists")
            except ValueError as exc:
                self.refused.append(f"stored {exc}")

    def values(self) -> dict:
        return {**self.start, **self.saved}

    def save(self, params: dict) -> None:
        """Keep the values of ``params`` that differ from ``start``: queued (a copy, so that the
        caller may change ``params`` at once), else written here (OSError if it cannot be)."""
        self.saved = {k: v for k, v in params.items() if self.start.get(k) != v}
        if self.writer is not None:
            self.writer.save(self.path, "params", dict(self.saved))
        else:
            save(self.path, "params", self.saved)


MISSION_FORMAT = "mission"
MISSION_FIELDS = [f.name for f in dataclasses.fields(MissionItem)]
"""Order of an item's fields in the store file (each item is a list of them)."""


def mission_data(items, current: int) -> dict:
    """The mission as the store keeps it: the field names, one row per item, the current."""
    return {"fields": MISSION_FIELDS, "items": [_item_row(it) for it in items],
            "current": current}


def _json_float(v: float):
    # The store writes strict JSON: NaN (an allowed yaw) and infinities travel as text.
    v = float(v)
    return v if math.isfinite(v) else repr(v)


def _item_row(it: MissionItem) -> list:
    return [int(it.command), int(it.frame), _json_float(it.param1), _json_float(it.param2),
            _json_float(it.param3), _json_float(it.param4), int(it.x), int(it.y),
            _json_float(it.z), int(it.autocontinue)]


_FLOAT_TEXT = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def mission_from_data(data) -> tuple[list[MissionItem], int]:
    """Items and current from a store's data; StoreError if it is not a mission's layout."""
    def bad(why: str):
        return StoreError(f"mission store: {why}")

    if not isinstance(data, dict) or data.get("fields") != MISSION_FIELDS:
        raise bad("unknown layout")
    rows, current = data.get("items"), data.get("current")
    if not isinstance(rows, list) or not isinstance(current, int) or isinstance(current, bool):
        raise bad("unknown layout")
    items = []
    for k, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != len(MISSION_FIELDS):
            raise bad(f"item {k} has the wrong shape")
        vals = []
        for name, v in zip(MISSION_FIELDS, row, strict=True):
            if name in ("param1", "param2", "param3", "param4", "z"):
                v = _FLOAT_TEXT.get(v, v) if isinstance(v, str) else v
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise bad(f"item {k}: {name} is not a number")
                try:
                    v = float(v)
                except OverflowError:
                    raise bad(f"item {k}: {name} is beyond a float") from None
            elif isinstance(v, bool) or not isinstance(v, int):
                raise bad(f"item {k}: {name} is not an integer")
            vals.append(v)
        items.append(MissionItem(**dict(zip(MISSION_FIELDS, vals, strict=True))))
    return items, current


def _params_layout(data) -> None:
    """StoreError unless ``data`` is what :class:`ParamStore` writes: names to numbers."""
    if not isinstance(data, dict):
        raise StoreError(f"params store: data is a {type(data).__name__}, "
                         "not a table of parameters")
    for name, value in data.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise StoreError(f"params store: {name!r} is not a number")


FLIGHT_FORMAT = "flight"


def _flight_layout(data) -> None:
    """StoreError unless ``data`` is a flight state: armed, mode, mission item, time."""
    kinds = {"armed": bool, "mode": int, "mission_current": int, "t": (int, float)}
    if not isinstance(data, dict) or set(data) != set(kinds):
        raise StoreError(f"flight store: expected the fields {', '.join(kinds)}")
    for k, kind in kinds.items():
        v = data[k]
        if not isinstance(v, kind) or (k != "armed" and isinstance(v, bool)):
            raise StoreError(f"flight store: {k} is not a {getattr(kind, '__name__', 'number')}")
        if k == "t" and not (math.isfinite(v) and v >= 0.0):
            raise StoreError("flight store: t is not a time")


class Writer:
    """Store saves off the control task, one thread for all the stores of a process:
    :meth:`save` queues the data for a path (the latest queued for a path replaces what is not
    written yet) and the thread writes it (:func:`save`: atomic and durable). A failed write is
    kept for the one who reports them (:meth:`take_errors`, :meth:`take_texts`). :meth:`close`
    writes what is queued first; a save after it is written at once, on the caller."""

    def __init__(self):
        self._pending: dict = {}
        self._cv = threading.Condition()
        self._busy = self._closed = False
        self._errors: list[tuple[str, str, str]] = []  # (path, reason, format)
        self._thread = threading.Thread(target=self._run, name="store-writer", daemon=True)
        self._thread.start()

    def save(self, path, fmt: str, data) -> None:
        """Queue ``data`` for ``path``; the caller hands a copy that nothing changes after."""
        with self._cv:
            if not self._closed:
                self._pending[str(path)] = (fmt, data)
                self._cv.notify()
                return
        self._write(str(path), fmt, data)

    def _write(self, path: str, fmt: str, data) -> None:
        try:
            save(path, fmt, data)
        except Exception as exc:  # kept for the report: the thread goes on with the others
            with self._cv:
                self._errors.append((path, str(exc) or type(exc).__name__, fmt))

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._pending and not self._closed:
                    self._cv.wait()
                if not self._pending:
                    return  # closed, and everything written
                path = next(iter(self._pending))  # the oldest first: none waits for ever
                fmt, data = self._pending.pop(path)
                self._busy = True
            self._write(path, fmt, data)
            with self._cv:
                self._busy = False
                self._cv.notify_all()

    def _take(self) -> list[tuple[str, str, str]]:
        with self._cv:
            errors, self._errors = self._errors, []
        return errors

    def take_errors(self) -> list[tuple[str, str]]:
        """The writes that failed since the last call: (path, reason)."""
        return [(path, why) for path, why, _ in self._take()]

    def take_texts(self) -> list[str]:
        """The writes that failed since the last call, in words for a STATUSTEXT and the log:
        which store, its file and why."""
        return [f"{_STORES.get(fmt, 'Store')} not saved ({path}): {why}"
                for path, why, fmt in self._take()]

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every queued save is written; False if that took beyond ``timeout``."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._pending and not self._busy, timeout)

    def close(self, timeout: float = 5.0) -> bool:
        """Write what is queued and end the thread; False if that took beyond ``timeout``."""
        done = self.flush(timeout)
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout)
        return done


SIGNING_FORMAT = "signing"
SIGNING_KEY_LEN = 32
SIGNING_TIMESTAMP_MAX = 2**48 - 1


def key_from_data(data) -> tuple[bytes | None, int]:
    """(key or None, timestamp) of a signing store's data; StoreError if it is not that
    layout: ``key`` 64 hexadecimal digits (not all zeros) or null (signing off), ``timestamp``
    the MAVLink signing timestamp to start from (10 us units since 2015, 48 bits)."""
    if not isinstance(data, dict) or set(data) != {"key", "timestamp"}:
        raise StoreError("signing store: expected the fields key, timestamp")
    key, stamp = data["key"], data["timestamp"]
    if isinstance(stamp, bool) or not isinstance(stamp, int) or \
            not 0 <= stamp <= SIGNING_TIMESTAMP_MAX:
        raise StoreError("signing store: timestamp is not a 48-bit signing timestamp")
    if key is None:
        return None, stamp
    try:
        raw = bytes.fromhex(key) if isinstance(key, str) else b""
    except ValueError:
        raw = b""
    if len(raw) != SIGNING_KEY_LEN or not any(raw):
        raise StoreError(f"signing store: key is not {2 * SIGNING_KEY_LEN} hexadecimal digits "
                         "of a key")
    return raw, stamp


def key_data(key: bytes | None, timestamp: int) -> dict:
    """A signing store's data: ``key`` (None: signing off) and the signing timestamp (what
    :func:`save_key` writes; for :class:`Writer` to write off the caller)."""
    return {"key": None if key is None else bytes(key).hex(), "timestamp": int(timestamp)}


def save_key(path: str | os.PathLike, key: bytes | None, timestamp: int) -> None:
    """Keep ``key`` (None: signing off) and the signing timestamp at ``path``, atomically and
    for the owner only."""
    save(path, SIGNING_FORMAT, key_data(key, timestamp))


class TimestampKeeper:
    """The signing timestamp kept in the key store at ``path`` every ``every`` s of the
    caller's clock and at the end, as the signing specification asks, so that after a restart
    it never goes back (:func:`load_key`'s timestamp). The periodic saves are written by a
    :class:`Writer` thread, off the caller (the control task): ``writer``, the process's,
    whose owner reports its failed writes and closes it, else one of its own, made at the
    first save; nothing is written without a key or a path."""

    def __init__(self, path: str | os.PathLike | None, every: float, now: float,
                 writer: Writer | None = None):
        self.path, self.every, self._at = path, every, now
        self._writer, self._shared = writer, writer is not None

    def due(self, now: float) -> bool:
        return self.path is not None and now - self._at >= self.every

    def keep(self, key: bytes | None, timestamp: int, now: float) -> list[tuple[str, str]]:
        """Queue ``key`` and ``timestamp`` for the store; the writes of its own writer that
        failed since the last call, (path, reason) (none with a shared one: its owner's)."""
        self._at = now
        if self.path is None or key is None:
            return []
        if self._writer is None:
            self._writer = Writer()
        errors = [] if self._shared else self._writer.take_errors()
        self._writer.save(self.path, SIGNING_FORMAT, key_data(key, timestamp))
        return errors

    def flush(self) -> None:
        """Wait until what is queued is written (before the store is written another way)."""
        if self._writer is not None:
            self._writer.flush()

    def close(self, key: bytes | None, timestamp: int) -> None:
        """The end: what is queued written, then ``timestamp`` (with a key), at once."""
        last = self.path is not None and key is not None
        if self._shared:  # flushed, not closed: its owner reports a failure and closes it
            if last:
                self._writer.save(self.path, SIGNING_FORMAT, key_data(key, timestamp))
            self._writer.flush()
            return
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if last:
            try:
                save_key(self.path, key, timestamp)
            except (OSError, ValueError):
                pass  # closing: the last periodic save stands


def load_key(path: str | os.PathLike) -> tuple[bytes | None, int, str]:
    """``(key, timestamp, note)``: the stored key if valid, else its previous version, else no
    key (signing off); ``note`` as :func:`load_last_good`'s, and also says when a key file
    others could read was made the owner's only."""
    value, note = load_last_good(path, SIGNING_FORMAT, key_from_data,
                                 empty="no key (signing off)")
    key, stamp = value if value is not None else (None, 0)
    for p in (Path(path), previous(path)):
        try:
            mode = p.stat().st_mode & 0o777
            if mode & ~OWNER_ONLY:
                p.chmod(OWNER_ONLY)
                note = "; ".join(filter(None, (note, f"{p} was mode {mode:04o}; now 0600")))
        except OSError:
            continue
    return key, stamp, note


def read_key_file(path: str | os.PathLike) -> bytes | None:
    """The key of a key file: 64 hexadecimal digits (``openssl rand -hex 32``), or a signing
    store (:func:`save_key`; its last good version). None for all zeros or a store that says
    signing off. StoreError naming the problem."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise StoreError(f"{path}: cannot read ({exc.strerror})") from None
    text = raw.decode("ascii", errors="replace").strip()
    if text.startswith("{"):
        value, note = load_last_good(path, SIGNING_FORMAT, key_from_data)
        if value is None:
            raise StoreError(note or f"{path}: no key")
        return value[0]
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != SIGNING_KEY_LEN:
        raise StoreError(f"{path}: not a key (64 hexadecimal digits, or a signing store)")
    return key if any(key) else None


_STORES = {"params": "Parameters", MISSION_FORMAT: "Mission", FLIGHT_FORMAT: "Flight state",
           SIGNING_FORMAT: "Signing timestamp"}  # the stores, in Writer.take_texts's words

_LAYOUTS = {"params": _params_layout, MISSION_FORMAT: mission_from_data,
            FLIGHT_FORMAT: _flight_layout, SIGNING_FORMAT: key_from_data}
"""The data layout of each format kept here, checked by :func:`load` after the checksum."""


def load_mission(path: str | os.PathLike, max_items: int = MAX_ITEMS, names=None):
    """``(items, current, note)``: the stored mission if the vehicle takes it
    (:func:`airship.mission.items.check_mission`, enum ``names`` for its messages), else its
    previous version, else no mission; ``note`` as :func:`load_last_good`'s."""
    def check(data):
        items, current = mission_from_data(data)
        bad = check_mission(items, max_items, **({} if names is None else {"names": names}))
        if bad is not None:
            raise StoreError(f"stored mission refused: {bad[1]}")
        return items, (current if 0 <= current < len(items) else 0)

    value, note = load_last_good(path, MISSION_FORMAT, check, empty="an empty mission")
    items, current = value if value is not None else ([], 0)
    return items, current, note
