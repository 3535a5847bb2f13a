"""The onboard telemetry log: every sample a process publishes, kept in a file beside it.

A :class:`~airship.io.zenoh_link.RatePublisher` given a :class:`SampleLog` writes each sample
it hands to zenoh to the log as well, byte for byte the payload its subscribers get, one JSON
line per sample in the format of ``airship record`` (``{"key", "rx", "payload"}``, ``rx`` the
wall time at the put): :func:`gcs_tools.ground.record.load_record` reads either. This is the
onboard log of ArduPilot's dataflash or PX4's ulog: complete whatever the network does (a
subscriber of a DROP topic loses samples when it falls behind, the log does not), and costing
no network traffic. ``airship autopilot --telemetry-log`` and ``airship sitl --telemetry-log``
keep one; ``airship fly`` records its flight from the two instead of subscribing.

Lines go through a 1 MiB buffer and reach the file at least every :data:`SampleLog.FLUSH_S`
of wall time and at :meth:`SampleLog.close`; a process killed with -9 loses at most that much
(a line cut in the middle is skipped by the reader). A failed write (a full disk) never stops
the flight: the log says so in :attr:`SampleLog.error`, keeps what it has and takes no more.
"""

from __future__ import annotations

import json
import os
import time


class SampleLog:
    """JSON lines of published samples, appended to ``path``."""

    FLUSH_S = 1.0  # s of wall time between writes of the buffer to the file
    BUFFER = 1 << 20

    def __init__(self, path):
        self.path = os.fspath(path)
        # OSError (a missing directory, no permission) is the caller's to report.
        self._f = open(self.path, "ab", buffering=self.BUFFER)
        self._keys: dict[str, bytes] = {}
        self._flushed = time.monotonic()
        self.lines = 0
        self.error = ""

    def add(self, key: str, payload: bytes) -> None:
        """One sample of ``key`` (its encoded JSON object)."""
        if self._f is None:
            return
        k = self._keys.get(key)
        if k is None:
            k = self._keys[key] = json.dumps(key).encode()
        try:
            self._f.write(b'{"key":%s,"rx":%.6f,"payload":%s}\n' % (k, time.time(), payload))
        except (OSError, ValueError) as exc:
            self._fail(exc)
            return
        self.lines += 1

    def flush_due(self) -> None:
        """The buffer to the file when :data:`FLUSH_S` has passed since the last time."""
        if self._f is not None and time.monotonic() - self._flushed >= self.FLUSH_S:
            self.flush()

    def flush(self) -> None:
        if self._f is None:
            return
        self._flushed = time.monotonic()
        try:
            self._f.flush()
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        """Everything written, the file closed; safe to call twice."""
        if self._f is None:
            return
        self.flush()
        f, self._f = self._f, None
        if f is None:  # the flush failed and closed it
            return
        try:
            f.close()
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        self.error = f"{self.path}: {getattr(exc, 'strerror', None) or exc}"
        f, self._f = self._f, None
        if f is not None:
            try:
                f.close()
            except (OSError, ValueError):
                pass

    def stats(self) -> dict:
        return {"path": self.path, "lines": self.lines, "error": self.error}


def open_log(path) -> SampleLog | None:
    """A :class:`SampleLog` on ``path`` (None for None); ValueError naming the file and the
    reason when it cannot be written."""
    if path is None:
        return None
    try:
        return SampleLog(path)
    except OSError as exc:
        raise ValueError(f"cannot write the telemetry log {path}: "
                         f"{exc.strerror or exc}") from None
