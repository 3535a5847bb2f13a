"""Ground tools for the Zenoh telemetry: ``airship monitor`` and ``airship record``.

- :func:`record` writes every sample of ``airship/<sysid>/**`` (autopilot and SITL truth) to a
  JSON-lines file, one ``{"key": ..., "rx": wall time, "payload": {...}}`` per line;
  :func:`load_record` reads it back as columns per topic and field; :func:`flight_arrays` and
  :class:`RecordedFlight` put it in the layout that ``gcs_tools.studies.plots`` and
  ``gcs_tools.sim.metrics`` read.
- :func:`monitor` is a live terminal view (plain ANSI) of one vehicle, refreshed about twice a
  second; ``once=True`` prints one snapshot as soon as every autopilot topic has arrived.
- :func:`telemetry_md` writes docs/telemetry.md from the topic declarations
  (``python -m gcs_tools.ground.telemetry docs`` rewrites the file).

Both tools are zenoh peers that listen on nothing and connect, by default, to the autopilot and
SITL endpoints of ``--instance N`` on 127.0.0.1 (multicast scouting off); ``--connect``
replaces those, ``--config`` loads a json5 zenoh configuration (client/router deployments).
``python -m gcs_tools.ground.telemetry monitor|record|docs ...`` runs them without ``airship``.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import pathlib
import signal
import sys
import threading
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
DOC = "docs/telemetry.md"
RATE_WINDOW = 5.0  # s of wall time the monitor's rates are counted over
MONITOR_TOPICS = ("state", "reference", "tracking_error", "observer", "wind_estimate",
                  "actuators", "timing", "status")


# ---------------------------------------------------------------------------------------------
# sessions and stopping

def _session(instance: int, connect, config_file):
    from airship.io import zenoh_link as Z
    if connect is None:
        ep = Z.endpoints(instance)
        connect = [ep["autopilot"], ep["sitl"]]
    return Z.open_session(listen=(), connect=list(connect), config_file=config_file)


class _Stop:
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


# ---------------------------------------------------------------------------------------------
# record

def record(out_path, instance: int = 0, sysid: int = 1, duration: float | None = None,
           connect=None, config_file: str | None = None, flush_every: float = 0.5,
           quiet: bool = True) -> dict:
    """Record ``airship/<sysid>/**`` to ``out_path`` (JSON lines) until ``duration`` wall
    seconds have passed, Ctrl-C or SIGTERM; the file is flushed every ``flush_every`` s and
    closed cleanly. Returns ``{"path", "messages", "topics": {topic: count}, "bad": n}``.
    """
    from airship.io import zenoh_link as Z
    queue = collections.deque()
    counts: dict[str, int] = collections.Counter()
    bad = [0]

    def on_sample(sample):
        key = str(sample.key_expr)
        text = sample.payload.to_bytes().decode("utf-8", "replace")
        try:
            obj = json.loads(text)
        except ValueError:
            obj = None
        if not isinstance(obj, dict):
            bad[0] += 1
            queue.append(json.dumps({"key": key, "rx": time.time(), "payload": None,
                                     "raw": text}) + "\n")
            return
        if "\n" in text or "\r" in text:
            text = json.dumps(obj, separators=(",", ":"))
        queue.append('{"key":%s,"rx":%.6f,"payload":%s}\n' % (json.dumps(key), time.time(),
                                                              text))
        counts[Z.topic_of(key)] += 1

    n = 0
    with open(out_path, "w", encoding="utf-8") as f, _Stop() as stop:
        session = _session(instance, connect, config_file)
        sub = session.declare_subscriber(Z.vehicle_keys(sysid), on_sample)
        end = math.inf if duration is None else time.monotonic() + duration
        if not quiet:
            print(f"recording {Z.vehicle_keys(sysid)} to {out_path}", file=sys.stderr,
                  flush=True)

        def drain():
            nonlocal n
            while queue:
                f.write(queue.popleft())
                n += 1
            f.flush()

        try:
            while not stop.is_set():
                left = end - time.monotonic()
                if left <= 0.0:
                    break
                stop.wait(min(flush_every, left))
                drain()
        except KeyboardInterrupt:
            pass
        finally:
            sub.undeclare()
            session.close()
            drain()
    return {"path": str(out_path), "messages": n, "topics": dict(counts), "bad": bad[0]}


def _column(values: list):
    """One field's values as an array: floats (None as NaN), bools, 2-D floats or objects."""
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        if len(present) == len(values):
            return np.array(values, dtype=bool)
        return np.array(values, dtype=object)
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        if present and len(present) == len(values) and all(isinstance(v, int) for v in values):
            return np.array(values, dtype=np.int64)
        return np.array([math.nan if v is None else v for v in values], dtype=float)
    if all(isinstance(v, list) for v in present):
        lens = {len(v) for v in present}
        if len(lens) == 1:
            k = lens.pop()
            rows = [[math.nan] * k if v is None else v for v in values]
            try:
                return np.array([[math.nan if x is None else x for x in r] for r in rows],
                                dtype=float)
            except (TypeError, ValueError):
                pass
    out = np.empty(len(values), dtype=object)
    out[:] = values
    return out


def load_record(path) -> dict:
    """A record file as ``{topic: {field: ndarray}}``, rows in arrival order.

    Topics are named as :func:`airship.io.zenoh_link.topic_of` does (``state``, ``sitl/wind``);
    every field, ``t`` and ``seq`` included, is one array: numbers as float (null as NaN;
    ``seq`` as int), vectors as 2-D float arrays (n, k), flags as bool, anything else as
    objects. A field missing from some samples is NaN (or None) there. Lines that are not
    JSON (a file cut short) are skipped.
    """
    from airship.io import zenoh_link as Z
    rows: dict[str, list] = {}
    with open(path, encoding="utf-8") as f:
        for line in f:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            payload = rec.get("payload") if isinstance(rec, dict) else None
            if not isinstance(payload, dict):
                continue
            rows.setdefault(Z.topic_of(rec.get("key", "")), []).append(payload)
    out = {}
    for topic, items in rows.items():
        names = list(dict.fromkeys(k for p in items for k in p))
        out[topic] = {k: _column([p.get(k) for p in items]) for k in names}
    return out


def _align(t_ref: np.ndarray, cols: dict | None, field: str, width: int) -> np.ndarray:
    """``cols[field]`` at the times ``t_ref`` (exact match within 1 us), NaN where absent."""
    out = np.full((len(t_ref), width), math.nan)
    if not cols or field not in cols or len(cols["t"]) == 0:
        return out
    t = np.asarray(cols["t"], dtype=float)
    order = np.argsort(t, kind="stable")
    t = t[order]
    vals = np.asarray(cols[field], dtype=float).reshape(len(order), -1)[order]
    i = np.clip(np.searchsorted(t, t_ref - 1e-6), 0, len(t) - 1)
    hit = np.abs(t[i] - t_ref) <= 1e-6
    out[hit] = vals[i[hit]]
    return out


def flight_arrays(data: dict) -> dict:
    """A loaded record in the layout of ``gcs_tools.sim.Flight.arrays()``.

    Rows are the samples of ``state``; the other topics are matched by simulated time (NaN
    where a sample is missing); ``f_true`` and ``v_w`` come from the SITL truth when it was
    recorded (NaN otherwise).
    """
    from airship.physics import dynamics as D
    st = data.get("state") or {"t": np.zeros(0)}
    t = np.asarray(st["t"], dtype=float)
    ref, obs = data.get("reference"), data.get("observer")
    act = data.get("actuators")
    out = {"t": t, "p": _align(t, st, "p_n", 3), "p_r": _align(t, ref, "p_r", 3),
           "eta": _align(t, st, "euler", 3), "eta_d": _align(t, ref, "eta_d", 3),
           "w_b": _align(t, st, "w_b", 3), "v_b": _align(t, st, "v_b", 3),
           "f_hat": _align(t, obs, "f_hat", 6), "d_hat": _align(t, obs, "d_hat", 3),
           "f_true": _align(t, data.get("sitl/disturbance"), "f", 6),
           "v_w_hat": _align(t, data.get("wind_estimate"), "v_w_hat", 3),
           "v_w": _align(t, data.get("sitl/wind"), "v_w", 3),
           "cmd": np.column_stack([_align(t, act, n, 1) for n in D.ACT_NAMES])
           if len(t) else np.zeros((0, D.N_ACT))}
    sat = _align(t, act, "saturated", 1)[:, 0]
    out["saturated"] = np.where(np.isnan(sat), False, sat > 0.5)
    return out


class RecordedFlight:
    """A recorded flight that ``gcs_tools.studies.plots.write_figures`` and ``harness.metrics`` take."""

    def __init__(self, path, controller: str = "recorded", scenario: str = "",
                 profile: str = "", disturbance_scale: float = math.nan):
        self.controller, self.scenario, self.profile = controller, scenario, profile
        self.disturbance_scale = disturbance_scale
        self.lost_control_at, self.lost_reason, self.wall_s = None, "", 0.0
        self._arrays = flight_arrays(load_record(path))

    def arrays(self) -> dict:
        return self._arrays


# ---------------------------------------------------------------------------------------------
# monitor

def _num(v, fmt="{:.2f}", scale=1.0) -> str:
    if isinstance(v, bool) or v is None:
        return "-" if v is None else ("yes" if v else "no")
    if isinstance(v, int) and scale == 1.0:
        return str(v)
    if isinstance(v, int | float):
        return "-" if not math.isfinite(v) else fmt.format(v * scale)
    return str(v)


def _vec(v, fmt="{:9.2f}", scale=1.0) -> str:
    if not isinstance(v, list):
        return "-"
    return " ".join(_num(x, fmt, scale) for x in v)


def render(latest: dict, sysid: int = 1, rates: dict | None = None) -> str:
    """The monitor's text for the latest payload of each topic (plain text, no ANSI)."""
    from airship.physics import dynamics as D
    deg = 180.0 / math.pi
    g = {k: latest.get(k) or {} for k in MONITOR_TOPICS}
    st, s, ref, err = g["status"], g["state"], g["reference"], g["tracking_error"]
    obs, wind, act, tim = g["observer"], g["wind_estimate"], g["actuators"], g["timing"]
    extra = ", ".join(f"{k} {_num(v)}" for k, v in st.items()
                      if k not in ("t", "seq", "mode", "armed"))
    lines = [
        f"airship {sysid}   t {_num(s.get('t'), '{:.2f}')} s   mode {_num(st.get('mode'))}"
        f"   armed {_num(st.get('armed'))}" + (f"   {extra}" if extra else ""),
        f"position NED (m)     {_vec(s.get('p_n'), '{:10.1f}')}",
        f"reference NED (m)    {_vec(ref.get('p_r'), '{:10.1f}')}",
        f"velocity NED (m/s)   {_vec(s.get('v_n'), '{:10.2f}')}   airspeed "
        f"{_num(s.get('airspeed'))} m/s  alpha {_num(s.get('alpha'), '{:.1f}', deg)} deg  "
        f"beta {_num(s.get('beta'), '{:.1f}', deg)} deg",
        f"attitude (deg)       {_vec(s.get('euler'), '{:10.1f}', deg)}   desired "
        f"{_vec(ref.get('eta_d'), '{:7.1f}', deg)}",
        f"error (m)            {_vec(err.get('e_p'), '{:10.2f}')}   |e| "
        f"{_num(err.get('e_p_norm'))} m   attitude {_vec(err.get('e_eta'), '{:6.1f}', deg)} deg",
        f"observer f_hat       {_vec(obs.get('f_hat'), '{:8.4f}')}",
        f"         d_hat       {_vec(obs.get('d_hat'), '{:8.4f}')}",
        f"wind estimate (m/s)  {_vec(wind.get('v_w_hat'), '{:10.2f}')}",
        "actuators            "
        + "  ".join(f"{n.rsplit('_', 1)[0]} "
                    + (_num(act.get(n), "{:.0f}") + " N" if n.endswith("_N")
                       else _num(act.get(n), "{:.1f}", deg) + " deg")
                    for n in D.ACT_NAMES)
        + ("   SATURATED" if act.get("saturated") is True else ""),
        f"demand (N, N m)      {_vec(act.get('demand'), '{:9.0f}')}",
        f"achieved             {_vec(act.get('achieved'), '{:9.0f}')}",
        "timing               " + ", ".join(f"{k} {_num(v)}" for k, v in tim.items()
                                            if k not in ("t", "seq")),
    ]
    if rates is not None:
        lines.append("rates (1/s)          " + "  ".join(
            f"{k} {rates.get(k, 0.0):.1f}" for k in MONITOR_TOPICS))
    return "\n".join(lines) + "\n"


def monitor(instance: int = 0, sysid: int = 1, connect=None, once: bool = False,
            config_file: str | None = None, timeout: float = 30.0, out=None,
            refresh: float = 0.5) -> int:
    """Live view of vehicle ``sysid``; with ``once``, one snapshot after every topic came.

    Returns 0, or 1 when ``once`` waited ``timeout`` s without the full set (naming the
    missing topics on stderr). Stops on Ctrl-C or SIGTERM.
    """
    from airship.io import zenoh_link as Z
    out = sys.stdout if out is None else out
    latest: dict = {}
    counts = collections.Counter()
    seen: dict = {}

    def on_sample(sample):
        topic = Z.topic_of(str(sample.key_expr))
        try:
            latest[topic] = Z.decode(sample.payload, null=None)
        except ValueError:
            return
        counts[topic] += 1
        seen[topic] = time.monotonic()

    session = _session(instance, connect, config_file)
    sub = session.declare_subscriber(Z.vehicle_keys(sysid), on_sample)
    t_start = time.monotonic()
    try:
        with _Stop() as stop:
            history = collections.deque([(time.monotonic(), dict(counts))])
            while not stop.is_set():
                if once:
                    if all(k in latest for k in MONITOR_TOPICS):
                        out.write(render(dict(latest), sysid))
                        out.flush()
                        return 0
                    if time.monotonic() - t_start > timeout:
                        missing = [k for k in MONITOR_TOPICS if k not in latest]
                        print(f"monitor: no {', '.join(missing)} from {Z.vehicle_keys(sysid)} "
                              f"within {timeout:g} s", file=sys.stderr)
                        return 1
                    stop.wait(0.05)
                    continue
                stop.wait(refresh)
                now = time.monotonic()
                history.append((now, dict(counts)))
                while len(history) > 2 and now - history[1][0] >= RATE_WINDOW:
                    history.popleft()  # rates over the last RATE_WINDOW s of wall time
                t_old, old = history[0]
                rates = {k: (history[-1][1].get(k, 0) - old.get(k, 0)) / max(now - t_old, 1e-9)
                         for k in MONITOR_TOPICS}
                age = now - seen.get("state", t_start)
                head = (f"no telemetry for {age:.0f} s from {Z.vehicle_keys(sysid)}\n"
                        if age > 2.0 else "")
                out.write("\x1b[H\x1b[2J" + head + render(dict(latest), sysid, rates))
                out.flush()
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        session.close()
    return 0


# ---------------------------------------------------------------------------------------------
# documentation

def _topic_table(prefix: str, specs: dict) -> list:
    from airship.io.zenoh_link import COMMON_FIELDS

    lines = []
    for spec in specs.values():
        key = prefix.format(topic=spec.name)
        rate = f"{spec.rate_hz:g} Hz" + (" and on change" if spec.on_change else "")
        lines += [f"### `{key}`", "", f"{spec.text[0].upper() + spec.text[1:]}.", "",
                  f"- rate: {rate} (simulated time)",
                  f"- congestion control: {spec.congestion.upper()}, priority "
                  f"{spec.priority.upper()}, express {'yes' if spec.express else 'no'}", "",
                  "| field | size | unit | frame | content |", "|---|---|---|---|---|"]
        for fld in COMMON_FIELDS + tuple(spec.fields):
            if fld.name == "...":
                lines.append(f"| (passed through) | | | | {fld.text} |")
                continue
            lines.append(f"| `{fld.name}` | {fld.size} | {fld.unit} | {fld.frame} | {fld.text} |")
        lines.append("")
    return lines


def telemetry_md() -> str:
    """docs/telemetry.md, from ``Telemetry.TOPICS`` and ``sitl.truth.TOPICS``."""
    from airship.io import zenoh_link as Z
    from autopilot.link.telemetry import Telemetry
    from sitl.truth import TOPICS as TRUTH

    ep0, ep1 = Z.endpoints(0), Z.endpoints(1)
    lines = [
        "# Telemetry on Zenoh",
        "",
        "Generated by `python -m gcs_tools.ground.telemetry docs` from "
        "`autopilot/link/telemetry.py` (`Telemetry.TOPICS`) and `sitl/truth.py`; do not edit.",
        "",
        "The autopilot publishes the signals of its control ticks (`autopilot.link.telemetry."
        "Telemetry`, called on every 100 Hz tick) and the SITL its ground truth "
        "(`sitl.truth.SitlTruth`). `airship record` and `airship monitor` read them.",
        "",
        "## Connecting",
        "",
        "- Zenoh 1.x, **peer mode**, multicast scouting **off**, explicit TCP endpoints on "
        "127.0.0.1 (`airship.io.zenoh_link.open_session`).",
        f"- Instance N: the autopilot listens on `tcp/127.0.0.1:(7447 + 10 N)`, the SITL on "
        f"`tcp/127.0.0.1:(7448 + 10 N)` (instance 0: `{ep0['autopilot']}`, `{ep0['sitl']}`; "
        f"instance 1: `{ep1['autopilot']}`, `{ep1['sitl']}`).",
        "- A subscriber is a peer that listens on nothing and connects to both; it may start "
        "before the publishers (a peer retries its connect endpoints every second at most).",
        "- Client/router deployments: pass a json5 zenoh configuration (`--config FILE`, "
        "`open_session(config_file=...)`). It is loaded as it is (`--connect` and the listen "
        "endpoints of the process override it); multicast scouting stays off unless the file "
        "sets `scouting: {multicast: {enabled: true}}` itself. State `listen/endpoints` in "
        "the file: zenoh's default listens on every interface.",
        "- Example, any language: a zenoh peer with `connect/endpoints: "
        f"[\"{ep0['autopilot']}\", \"{ep0['sitl']}\"]`, `scouting/multicast/enabled: false`, "
        "subscribing to `airship/1/**`.",
        "",
        "## Keys and payloads",
        "",
        "- Autopilot: `airship/<sysid>/v1/<topic>`; SITL truth: `airship/<sysid>/sitl/v1/<topic>`"
        "; `airship/<sysid>/**` takes both. `v1` is the payload schema version.",
        "- Payload: one compact JSON object, UTF-8, zenoh encoding `application/json`. Every "
        "object has `t` (simulated time, s) and `seq` (sample number on its topic, from 0 when "
        "the publisher starts: a gap is a lost sample).",
        "- Vectors are JSON arrays of floats in the order stated; NaN and infinities are sent "
        "as `null` (read back as NaN by `airship.io.zenoh_link.decode`).",
        "- SI units; angles in rad; `NED` is the local north-east-down frame, `body` the "
        "body axes (x forward, y right, z down), `body to NED` the attitude of body in NED "
        "(ZYX Euler angles roll, pitch, yaw; quaternions scalar first).",
        "- Rates are in **simulated** time: a 10 Hz topic is sent on every tick whose time "
        "crosses the next multiple of 0.1 s, whatever the speed-up of the flight "
        "(`Telemetry(rates={...})` changes them; 0 turns a topic off).",
        "- Congestion control is DROP on every topic: a slow or stalled subscriber loses "
        "samples and never holds the control loop (a put waits at most "
        f"{Z.DROP_WAIT_US} us for room in a full queue). `status` is repeated at 1 Hz, so a "
        "dropped change is mended within a second.",
        "- Records (`airship record OUT`): one JSON object per line, "
        "`{\"key\": ..., \"rx\": wall time of reception (s since the epoch), \"payload\": "
        "{...}}`; `gcs_tools.ground.telemetry.load_record(OUT)` gives columns per topic "
        "(`state`, `sitl/wind`, ...) and field.",
        "",
        "## Autopilot topics",
        "",
    ]
    lines += _topic_table(Z.AUTOPILOT_KEY.replace("{sysid}", "<sysid>"), Telemetry.TOPICS)
    lines += ["## SITL truth topics", ""]
    lines += _topic_table(Z.SITL_KEY.replace("{sysid}", "<sysid>"), TRUTH)
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------------------------------------------------
# command line

def _int(kind: str, low: int, high: int | None = None):
    def parse(text: str) -> int:
        try:
            val = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{kind} must be an integer, got {text!r}") from None
        if val < low or (high is not None and val > high):
            rng = f">= {low}" if high is None else f"in {low}..{high}"
            raise argparse.ArgumentTypeError(f"{kind} must be {rng}, got {text!r}")
        return val

    return parse


def _seconds(text: str) -> float:
    try:
        val = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"duration must be a number, got {text!r}") from None
    if not (math.isfinite(val) and val > 0.0):
        raise argparse.ArgumentTypeError(f"duration must be > 0 s, got {text!r}")
    return val


def _endpoint(text: str) -> str:
    proto, sep, addr = text.partition("/")
    if not sep or not proto or ":" not in addr:
        raise argparse.ArgumentTypeError(
            f"endpoint must look like tcp/127.0.0.1:7447, got {text!r}")
    return text


def _config(text: str) -> str:
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"zenoh config file not found: {text!r}")
    return text


def _common(p) -> None:
    p.add_argument("--instance", type=_int("instance", 0), default=0,
                   help="connect to the endpoints of instance N (ports 7447/7448 + 10 N)")
    p.add_argument("--sysid", type=_int("sysid", 1, 255), default=1,
                   help="MAVLink system id of the vehicle (default 1)")
    p.add_argument("--connect", type=_endpoint, action="append", default=None,
                   metavar="ENDPOINT", help="zenoh endpoint to connect to instead (repeatable)")
    p.add_argument("--config", type=_config, default=None, metavar="FILE",
                   help="json5 zenoh configuration (client/router deployments)")


def cmd_monitor(args) -> int:
    from airship.io.zenoh_link import ZenohLinkError

    try:
        return monitor(args.instance, args.sysid, args.connect, once=args.once,
                       config_file=args.config, timeout=args.timeout)
    except ZenohLinkError as exc:
        print(f"monitor: {exc}", file=sys.stderr)
        return 1


def cmd_record(args) -> int:
    from airship.io.zenoh_link import ZenohLinkError

    try:
        res = record(args.out, args.instance, args.sysid, args.duration, args.connect,
                     config_file=args.config, quiet=False)
    except ZenohLinkError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"record: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(res))
    return 0


def add_parsers(subparsers) -> None:
    """Register ``monitor`` and ``record`` on an argparse subparsers object."""
    p = subparsers.add_parser("monitor", help="live terminal view of a vehicle's telemetry")
    _common(p)
    p.add_argument("--once", action="store_true",
                   help="print one snapshot once every topic has arrived, then exit")
    p.add_argument("--timeout", type=_seconds, default=30.0,
                   help="with --once: seconds to wait before giving up (exit 1; default 30)")
    p.set_defaults(func=cmd_monitor)

    p = subparsers.add_parser("record", help="record a vehicle's telemetry to JSON lines")
    p.add_argument("out", metavar="OUT", help="output file (JSON lines)")
    _common(p)
    p.add_argument("--duration", type=_seconds, default=None,
                   help="wall seconds to record (default: until Ctrl-C or SIGTERM)")
    p.set_defaults(func=cmd_record)


def cmd_docs(args) -> int:
    (ROOT / DOC).write_text(telemetry_md())
    print(f"wrote {DOC}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gcs_tools.ground.telemetry",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_parsers(sub)
    sub.add_parser("docs", help=f"rewrite {DOC}").set_defaults(func=cmd_docs)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
