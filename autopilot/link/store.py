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
from pathlib import Path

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
