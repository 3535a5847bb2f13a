"""Zenoh telemetry: the session configuration, key scheme and payload encoding of every process.

This is the one module of :mod:`airship` that touches the network (the rest of the package is
pure); the autopilot (:mod:`autopilot.link.telemetry`), the SITL (:mod:`sitl.truth`) and the ground
tools (:mod:`gcs_tools.ground.subscribe`) all open their sessions and name their keys here.

Sessions
    :func:`open_session` opens a **peer** session with multicast scouting **off** and explicit
    endpoints, on loopback by default: instance N of the autopilot listens on
    ``tcp/127.0.0.1:(7447 + 10 N)``, its SITL on ``tcp/127.0.0.1:(7448 + 10 N)``
    (:func:`endpoints`); tools connect to both. A json5 ``config_file`` (client or router
    deployments) is loaded as it is; multicast scouting is still forced off unless the file
    itself sets ``scouting: {multicast: {enabled: true}}``.

Keys
    ``airship/<sysid>/v1/<topic>`` for the autopilot, ``airship/<sysid>/sitl/v1/<topic>`` for
    the SITL's ground truth (:func:`autopilot_key`, :func:`sitl_key`); ``airship/<sysid>/**``
    takes both. ``v1`` is the payload schema version: a change that renames or re-types a field
    makes ``v2``.

Payloads
    One compact JSON object (UTF-8, zenoh encoding ``application/json``) per sample, with
    ``"t"`` (simulated time, s) and ``"seq"`` (the sample's number on its topic, from 0 when the
    publisher starts; a gap is a lost sample). Vectors are JSON arrays of floats; NaN and
    infinities, which JSON cannot carry, are sent as ``null`` (:func:`encode`) and read back as
    NaN (:func:`decode`).

Rates are in **simulated** time: a 10 Hz topic is published on every tick whose simulated time
crosses the next multiple of 0.1 s, whatever the speed-up of the flight.
"""

from __future__ import annotations

import errno
import json
import math
import socket
import time

import numpy as np
import orjson
import zenoh

from airship.topics import SCHEMA

HOST = "127.0.0.1"
AUTOPILOT_PORT = 7447
SITL_PORT = 7448
PORT_STRIDE = 10
"""Ports of instance N: ``AUTOPILOT_PORT + 10 N`` and ``SITL_PORT + 10 N`` (TCP, loopback)."""

AUTOPILOT_KEY = "airship/{sysid}/" + SCHEMA + "/{topic}"
SITL_KEY = "airship/{sysid}/sitl/" + SCHEMA + "/{topic}"
ENCODING = "application/json"

DROP_WAIT_US = 100
"""How long a DROP put waits for room in a full transmission queue before dropping, us.

Zenoh's default is 1000 us, which for the eight topics due on one tick could cost a control
tick 8 ms when a subscriber stalls; :func:`open_session` sets this unless told otherwise.
"""

CONNECT_RETRY = '{period_init_ms: 250, period_max_ms: 1000}'
"""Peer sessions retry an absent connect endpoint (zenoh's default backs off to 4 s)."""


class ZenohLinkError(RuntimeError):
    """A zenoh session could not be opened; the message names the endpoint or file."""


# ---------------------------------------------------------------------------------------------
# endpoints and keys

def endpoints(instance: int) -> dict:
    """``{"autopilot": listen endpoint, "sitl": listen endpoint}`` of instance N (loopback)."""
    if isinstance(instance, bool) or not isinstance(instance, int | np.integer) or instance < 0:
        raise ValueError(f"instance must be an integer >= 0, got {instance!r}")
    port = SITL_PORT + PORT_STRIDE * int(instance)
    if port > 65535:
        raise ValueError(f"instance {instance} puts the zenoh ports beyond 65535")
    return {"autopilot": f"tcp/{HOST}:{AUTOPILOT_PORT + PORT_STRIDE * int(instance)}",
            "sitl": f"tcp/{HOST}:{port}"}


def _sysid(sysid) -> int:
    if isinstance(sysid, bool) or not isinstance(sysid, int | np.integer) or not 0 < sysid < 256:
        raise ValueError(f"sysid must be an integer 1..255, got {sysid!r}")
    return int(sysid)


def autopilot_key(sysid: int, topic: str) -> str:
    """``airship/<sysid>/v1/<topic>``."""
    return AUTOPILOT_KEY.format(sysid=_sysid(sysid), topic=topic)


def sitl_key(sysid: int, topic: str) -> str:
    """``airship/<sysid>/sitl/v1/<topic>``."""
    return SITL_KEY.format(sysid=_sysid(sysid), topic=topic)


def vehicle_keys(sysid: int) -> str:
    """The key expression of everything one vehicle and its SITL publish."""
    return f"airship/{_sysid(sysid)}/**"


def queue_subscriber(session, keys: str, capacity: int = 1 << 16):
    """A subscriber of ``keys`` whose samples wait in a queue of ``capacity`` (the oldest kept,
    newer ones dropped when it is full) for ``try_recv()`` (a sample or None) from the
    caller's own thread: a recorder takes them in batches instead of zenoh calling into
    Python once per sample."""
    return session.declare_subscriber(keys, zenoh.handlers.FifoChannel(capacity))


def topic_of(key: str) -> str:
    """Topic name of a key: ``state`` for the autopilot's, ``sitl/state`` for the SITL's.

    A key outside the scheme (or of another schema version) is returned whole.
    """
    parts = str(key).split("/")
    if len(parts) == 4 and parts[0] == "airship" and parts[2] == SCHEMA:
        return parts[3]
    if len(parts) == 5 and parts[0] == "airship" and parts[2] == "sitl" and parts[3] == SCHEMA:
        return "sitl/" + parts[4]
    return str(key)


# ---------------------------------------------------------------------------------------------
# payloads

def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot encode {type(o).__name__} as JSON")


_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def encode(obj) -> bytes:
    """Compact UTF-8 JSON of ``obj``: numpy arrays become lists, NaN and inf become null.

    orjson writes it (about 2 us for a state sample, 13 us through the standard library's
    encoder, which made telemetry the largest cost of a lockstep exchange); it writes NaN and
    infinity as null itself. TypeError for a value JSON cannot hold.
    """
    return orjson.dumps(obj, default=_default, option=_OPTIONS)


def _nulls(o, null):
    if o is None:
        return null
    if isinstance(o, dict):
        return {k: _nulls(v, null) for k, v in o.items()}
    if isinstance(o, list):
        return [_nulls(v, null) for v in o]
    return o


def decode(data, null=math.nan) -> dict:
    """The object of one payload (bytes, str or zenoh ZBytes), JSON null read as ``null``.

    By default a JSON null (a NaN or infinity on the publisher's side, or an absent value)
    reads back as NaN; pass ``null=None`` to keep None. Raises ValueError when the payload is
    not a JSON object.
    """
    if hasattr(data, "to_bytes"):
        data = data.to_bytes()
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"payload is not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise ValueError(f"payload must be a JSON object, got {type(obj).__name__}")
    return obj if null is None else _nulls(obj, null)


# ---------------------------------------------------------------------------------------------
# sessions

def make_config(listen=(), connect=(), config_file: str | None = None, mode: str | None = None,
                drop_wait_us: int | None = DROP_WAIT_US) -> zenoh.Config:
    """The zenoh configuration :func:`open_session` opens (see there)."""
    listen, connect = [str(e) for e in listen], [str(e) for e in connect]
    if config_file is not None:
        try:
            cfg = zenoh.Config.from_file(str(config_file))
        except zenoh.ZError as exc:
            raise ZenohLinkError(f"zenoh config file {config_file}: "
                                 f"{str(exc).split(' at /')[0]}") from None
    else:
        cfg = zenoh.Config()
        mode = "peer" if mode is None else mode
    try:
        if mode is not None:
            cfg.insert_json5("mode", json.dumps(mode))
        # Without a file both lists are written, also when empty: zenoh's default listens on
        # every interface. A file's lists are replaced only by non-empty ones.
        if listen or config_file is None:
            cfg.insert_json5("listen/endpoints", json.dumps(listen))
        if connect or config_file is None:
            cfg.insert_json5("connect/endpoints", json.dumps(connect))
    except zenoh.ZError as exc:
        raise ZenohLinkError(f"bad zenoh mode {mode!r} or endpoint in listen {listen} / "
                             f"connect {connect}: {str(exc).split(' at /')[0]}") from None
    if config_file is None:
        cfg.insert_json5("connect/retry", CONNECT_RETRY)
    # Multicast scouting stays off unless a file says, in so many words, to use it.
    if json.loads(cfg.get_json("scouting/multicast/enabled")) is not True:
        cfg.insert_json5("scouting/multicast/enabled", "false")
    if drop_wait_us is not None:
        cfg.insert_json5("transport/link/tx/queue/congestion_control/drop/wait_before_drop",
                         str(int(drop_wait_us)))
    return cfg


def _in_use(endpoint: str) -> bool:
    """Whether a tcp/udp ``host:port`` endpoint cannot be bound now."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.split("?")[0].split("#")[0].rpartition(":")
    if proto not in ("tcp", "udp") or not port.isdigit():
        return False
    host = host.strip("[]")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    kind = socket.SOCK_STREAM if proto == "tcp" else socket.SOCK_DGRAM
    with socket.socket(family, kind) as s:
        try:
            s.bind((host, int(port)))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def open_session(listen=(), connect=(), config_file: str | None = None,
                 mode: str | None = None, drop_wait_us: int | None = DROP_WAIT_US):
    """Open a zenoh session: peer mode, multicast scouting off, explicit endpoints.

    Parameters
    ----------
    listen, connect : sequences of str
        Endpoints such as ``tcp/127.0.0.1:7447`` (see :func:`endpoints`). Without a config
        file both lists are written as given, empty ones included, so that the session never
        listens on zenoh's default ``tcp/[::]:0`` (every interface).
    config_file : str, optional
        A json5 zenoh configuration (client/router deployments), loaded as it is; ``listen``,
        ``connect`` and ``mode`` override its values when given. Multicast scouting is forced
        off unless the file sets ``scouting/multicast/enabled`` to true itself. A file that sets
        no ``listen/endpoints`` gets zenoh's default ones (every interface): state them.
    mode : str, optional
        ``peer`` (the default without a file), ``client`` or ``router``; with a file, the
        file's mode unless given.
    drop_wait_us : int or None
        See :data:`DROP_WAIT_US`; None keeps the file's (or zenoh's) value.

    Raises :class:`ZenohLinkError` naming the endpoint when a listen endpoint is in use, and
    naming the endpoints or file for any other failure (a client with nothing to connect to
    fails at once; a peer keeps retrying its connect endpoints in the background).
    """
    listen, connect = [str(e) for e in listen], [str(e) for e in connect]
    cfg = make_config(listen, connect, config_file, mode, drop_wait_us)
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        text = str(exc)
        for ep in listen:
            if (ep in text and "in use" in text) or _in_use(ep):
                raise ZenohLinkError(
                    f"cannot listen on {ep}: address already in use (is another process of the "
                    f"same --instance running?)") from None
        where = f"config file {config_file}, " if config_file else ""
        raise ZenohLinkError(f"cannot open a zenoh session ({where}listen {listen}, connect "
                             f"{connect}): {text.split(' at /')[0]}") from None


def publisher_session(endpoint: str, config_file: str | None = None, log_path=None):
    """``(session, log)`` for a process's publisher: a session listening on ``endpoint``
    (:func:`open_session`) and the onboard log on ``log_path``
    (:func:`airship.io.samplelog.open_log`; None for none). ValueError naming the log's file
    when it cannot be written; the log is closed again when the session cannot be opened."""
    from airship.io.samplelog import open_log

    log = open_log(log_path)
    try:
        return open_session(listen=[endpoint], config_file=config_file), log
    except Exception:
        if log is not None:
            log.close()
        raise


def wait_for_peers(session, n: int = 1, timeout: float = 10.0) -> bool:
    """Wait until ``session`` is connected to at least ``n`` other peers or routers."""
    deadline = time.monotonic() + timeout
    while True:
        info = session.info
        count = len(list(info.peers_zid())) + len(list(info.routers_zid()))
        if count >= n:
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)


# ---------------------------------------------------------------------------------------------
# topic declarations and the decimating publisher

_CONGESTION = {"drop": zenoh.CongestionControl.DROP}  # "block" deliberately absent
_PRIORITY = {"interactive_high": zenoh.Priority.INTERACTIVE_HIGH,
             "data_high": zenoh.Priority.DATA_HIGH, "data": zenoh.Priority.DATA,
             "data_low": zenoh.Priority.DATA_LOW}
_EPS = 1e-6  # s: a tick within this of a period boundary counts as on it


class RatePublisher:
    """Zenoh publishers for a set of :class:`TopicSpec`, decimated by simulated time.

    Subclasses set ``TOPICS`` and ``KEY`` (a format with ``sysid`` and ``topic``) and call
    :meth:`_due` then :meth:`_send`. Never blocks on subscribers: every topic is declared with
    congestion control DROP; errors of a put are counted in ``stats``, never raised.

    Samples of non-express topics are handed to zenoh in bursts: kept (encoded, in order) until
    FLUSH_S of wall time has passed since the first of them or FLUSH_N are waiting, then put
    one after the other. A lockstep flight publishes thousands of samples per wall second;
    put one at a time, each wakes zenoh's transmission thread and the subscribers' (which then
    preempt the two processes' loops), about a third of the pair's speed with one recorder
    attached. Express topics (``status``) go out at once, after what is waiting. Call
    :meth:`flush_due` when idle and :meth:`flush` to send everything now; :meth:`close` does.

    ``log``: a :class:`~airship.io.samplelog.SampleLog` that gets every sample as it is put
    (the onboard log), closed with the publisher.
    """

    FLUSH_S = 0.05  # s of wall time a sample may wait for its burst
    FLUSH_N = 64    # samples that make a burst

    TOPICS: dict = {}
    KEY = AUTOPILOT_KEY
    ENDPOINT = "autopilot"

    def __init__(self, sysid: int = 1, session=None, rates: dict | None = None, *,
                 instance: int = 0, log=None):
        self.sysid = _sysid(sysid)
        self.log = log
        self.rates = {name: float(spec.rate_hz) for name, spec in self.TOPICS.items()}
        for name, hz in (rates or {}).items():
            if name not in self.TOPICS:
                raise ValueError(f"unknown topic {name!r}: choose from {', '.join(self.TOPICS)}")
            if not (isinstance(hz, int | float) and math.isfinite(hz) and hz >= 0.0):
                raise ValueError(f"rate of {name} must be a number of Hz >= 0, got {hz!r}")
            self.rates[name] = float(hz)
        self._own = session is None
        if session is None:
            session = open_session(listen=[endpoints(instance)[self.ENDPOINT]])
        self.session = session
        enc = zenoh.Encoding.APPLICATION_JSON
        self._pubs = {}
        for name, spec in self.TOPICS.items():
            self._pubs[name] = session.declare_publisher(
                self.KEY.format(sysid=self.sysid, topic=name), encoding=enc,
                congestion_control=_CONGESTION[spec.congestion],
                priority=_PRIORITY[spec.priority], express=spec.express)
        self.keys = {name: self.KEY.format(sysid=self.sysid, topic=name) for name in self.TOPICS}
        self._periodic = [n for n in self.TOPICS if self.rates[n] > 0.0]
        self._seq = dict.fromkeys(self.TOPICS, 0)
        self._express = {name: spec.express for name, spec in self.TOPICS.items()}
        self._pending: list[tuple[str, bytes]] = []
        self._flush_at = math.inf
        self._reset_schedule()
        self.closed = False
        self.stats = {"published": dict.fromkeys(self.TOPICS, 0), "errors": 0, "last_error": "",
                      "due_calls": 0, "cost_us_last": 0.0, "cost_us_mean": 0.0,
                      "cost_us_max": 0.0}

    def _reset_schedule(self) -> None:
        self._next = {n: -math.inf for n in self._periodic}
        self._next_any = -math.inf if self._periodic else math.inf
        self._t_last = -math.inf

    def _due(self, t: float) -> list:
        """Topics due at simulated time t; moves their next times to the next period."""
        if t < self._t_last:  # simulated time went back (a new flight): start again
            self._reset_schedule()
        self._t_last = t
        due = []
        nxt = self._next
        for name in self._periodic:
            if t >= nxt[name]:
                due.append(name)
                hz = self.rates[name]
                nxt[name] = (math.floor(t * hz + _EPS) + 1.0) / hz - _EPS
        self._next_any = min(nxt.values()) if nxt else math.inf
        return due

    def _send(self, name: str, t: float, fields: dict) -> None:
        payload = {"t": t, "seq": self._seq[name]}
        payload.update(fields)
        payload["t"], payload["seq"] = t, self._seq[name]  # a passed-through key never wins
        self._seq[name] += 1
        try:
            data = encode(payload)
        except Exception as exc:  # noqa: BLE001 - telemetry must never stop the loop
            self._error(name, exc)
            return
        if not self._pending:
            self._flush_at = time.monotonic() + self.FLUSH_S
        self._pending.append((name, data))
        if self._express[name] or len(self._pending) >= self.FLUSH_N:
            self.flush()

    def flush_due(self) -> None:
        """:meth:`flush` when the oldest waiting sample has waited FLUSH_S."""
        if self._pending and time.monotonic() >= self._flush_at:
            self.flush()
        if self.log is not None:
            self.log.flush_due()

    def flush(self) -> None:
        """Put every waiting sample, in order (and log it)."""
        pending, self._pending, self._flush_at = self._pending, [], math.inf
        if self.log is not None:
            keys, add = self.keys, self.log.add
            for name, data in pending:
                add(keys[name], data)
        for name, data in pending:
            try:
                self._pubs[name].put(data)
            except Exception as exc:  # noqa: BLE001 - telemetry must never stop the loop
                self._error(name, exc)
                continue
            self.stats["published"][name] += 1

    def _error(self, where: str, exc: Exception) -> None:
        self.stats["errors"] += 1
        self.stats["last_error"] = f"{where}: {type(exc).__name__}: {exc}"

    def _account(self, t0: float) -> None:
        cost = (time.perf_counter() - t0) * 1e6
        s = self.stats
        n = s["due_calls"] = s["due_calls"] + 1
        s["cost_us_last"] = cost
        s["cost_us_mean"] += (cost - s["cost_us_mean"]) / n
        if cost > s["cost_us_max"]:
            s["cost_us_max"] = cost

    def matching(self) -> dict:
        """Whether each topic has a subscriber now."""
        # The stub says bool; zenoh 1.10 returns a MatchingStatus (always truthy).
        return {n: bool(getattr(p.matching_status, "matching", p.matching_status))
                for n, p in self._pubs.items()}

    def close(self) -> None:
        """Undeclare the publishers; close the session when this object opened it."""
        if self.closed:
            return
        self.flush()
        self.closed = True
        self._next_any = math.inf
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:  # noqa: BLE001 - already closed with its session
                pass
        if self._own:
            self.session.close()
        if self.log is not None:
            self.log.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def vec(a) -> list:
    """A vector as a list of floats."""
    return a.tolist() if isinstance(a, np.ndarray) else [float(v) for v in a]
