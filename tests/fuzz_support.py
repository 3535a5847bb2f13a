"""Helpers shared by the property-based fuzz tests (tests/test_fuzz_*.py)."""

from __future__ import annotations

import os
import tempfile

_SHM = "/dev/shm"


def scratch() -> tempfile.TemporaryDirectory:
    """A temporary directory, in memory where the system has one: the stores fsync every
    save (about 7 ms a call on a disk, 0.5 ms on tmpfs) and the fuzz tests save thousands of
    times. Crash safety itself is not what they test."""
    where = _SHM if os.path.isdir(_SHM) and os.access(_SHM, os.W_OK | os.X_OK) else None
    return tempfile.TemporaryDirectory(prefix="fuzz-", dir=where)
