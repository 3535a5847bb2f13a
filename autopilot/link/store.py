"""Crash-safe files for what the autopilot keeps across restarts (parameters, the mission).

A store file is one JSON document ``{"format": ..., "version": 1, "sha256": ..., "data": ...}``
whose digest covers the canonical encoding of ``data``. :func:`save` writes a temporary file in
the same directory, flushes and fsyncs it, renames it over the old one and fsyncs the
directory, so a reader sees the old file or the new one, never a mix. :func:`load` refuses
anything cut off, edited or of another format and says why; the caller then falls back to
the last good values or the defaults.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import dataclasses
import math
from pathlib import Path

from airship.mission.items import MissionItem
from params import table

VERSION = 1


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

    The file it replaces is kept beside it (:func:`previous`), so that a store damaged later
    (a disk error, a hand edit) still has a last good version.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": fmt, "version": VERSION, "sha256": _digest(data), "data": data}
    text = json.dumps(doc, sort_keys=True, indent=1, allow_nan=False) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if path.exists():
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
    except (UnicodeDecodeError, json.JSONDecodeError):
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
    return doc["data"]


def load_last_good(path: str | os.PathLike, fmt: str):
    """``(data, note)``: the store's data, else its previous version's, else None.

    ``note`` is empty when the store was valid (or absent) and otherwise says what was refused
    and what was taken instead, for a STATUSTEXT and the log.
    """
    try:
        data = load(path, fmt)
        if data is None:  # a crash between the two renames of save(): the previous is good
            data = load(previous(path), fmt)
        return data, ""
    except StoreError as exc:
        try:
            data = load(previous(path), fmt)
        except StoreError:
            data = None
        taken = "the last good version" if data is not None else "the defaults"
        return data, f"{exc}; using {taken}"


# ---------------------------------------------------------------------------------------------
# What is kept: the parameters set over MAVLink, and the mission.

class ParamStore:
    """The values set over MAVLink, kept across restarts (atomic, crash-safe): :meth:`values`
    are ``start`` (the defaults and the ready set) with the stored values over them."""

    def __init__(self, path: Path, start: dict):
        self.path = path
        self.start = dict(start)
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
        self.saved = {k: v for k, v in params.items() if self.start.get(k) != v}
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
                v = float(v)
            elif isinstance(v, bool) or not isinstance(v, int):
                raise bad(f"item {k}: {name} is not an integer")
            vals.append(v)
        items.append(MissionItem(**dict(zip(MISSION_FIELDS, vals, strict=True))))
    return items, current
