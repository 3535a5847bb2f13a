"""The Zenoh side of the ground tools: a subscriber's session and a clean stop.

Both tools (:mod:`record`, :mod:`monitor`) are zenoh peers that listen on nothing and connect,
by default, to the autopilot and SITL endpoints of instance N on 127.0.0.1 (multicast scouting
off); ``connect`` replaces those, ``config_file`` loads a json5 zenoh configuration
(client/router deployments).
"""

from __future__ import annotations

import signal
import threading

from airship.io import zenoh_link as Z


def session(instance: int, connect=None, config_file: str | None = None):
    """A peer session connected to the vehicle of ``instance`` (or to ``connect``)."""
    if connect is None:
        ep = Z.endpoints(instance)
        connect = [ep["autopilot"], ep["sitl"]]
    return Z.open_session(listen=(), connect=list(connect), config_file=config_file)


class StopOnSigterm:
    """Sets an event on SIGTERM (main thread only) and restores the old handler on exit."""

    def __init__(self):
        self.event = threading.Event()
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGTERM, lambda *_: self.event.set())
        return self.event

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)
