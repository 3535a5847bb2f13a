"""``airship record``: the Zenoh telemetry of a vehicle to a JSON-lines file, and back.

:func:`record` writes every sample of ``airship/<sysid>/**`` (autopilot and SITL truth), one
``{"key": ..., "rx": wall time, "payload": {...}}`` per line (``rx``: when it was taken from
the subscriber's queue, within POLL_S of its arrival); :func:`load_record` reads it
back as columns per topic and field; :func:`flight_arrays` and :class:`RecordedFlight` put it
in the layout of :meth:`gcs_tools.sim.Flight.arrays`, which ``gcs_tools.studies.plots`` and
``gcs_tools.studies.metrics`` read.
"""

from __future__ import annotations

import collections
import json
import math
import sys
import time

import numpy as np
import orjson

from airship.io import zenoh_link as Z
from airship.physics import dynamics as D
from gcs_tools.ground.subscribe import StopOnSigterm, session


POLL_S = 0.02  # s between takes of the samples waiting in the subscriber's queue


def record(out_path, instance: int = 0, sysid: int = 1, duration: float | None = None,
           connect=None, config_file: str | None = None, flush_every: float = 0.5,
           quiet: bool = True) -> dict:
    """Record ``airship/<sysid>/**`` to ``out_path`` (JSON lines) until ``duration`` wall
    seconds have passed, Ctrl-C or SIGTERM; the file is flushed every ``flush_every`` s and
    closed cleanly. Returns ``{"path", "messages", "topics": {topic: count}, "bad": n}``.
    """
    counts: dict[str, int] = collections.Counter()
    bad = [0]
    keys: dict[str, tuple[str, str]] = {}  # key expression -> (JSON of it, topic)

    def take(sample):
        key = str(sample.key_expr)
        if key not in keys:
            keys[key] = (json.dumps(key), Z.topic_of(key))
        key_json, topic = keys[key]
        raw = sample.payload.to_bytes()
        try:
            obj = orjson.loads(raw)  # about 3 times json's speed: a flight is 1e4 samples/s
        except ValueError:
            obj = None
        text = raw.decode("utf-8", "replace")
        if not isinstance(obj, dict):
            bad[0] += 1
            return json.dumps({"key": key, "rx": time.time(), "payload": None,
                               "raw": text}) + "\n"
        if "\n" in text or "\r" in text:
            text = json.dumps(obj, separators=(",", ":"))
        counts[topic] += 1
        return '{"key":%s,"rx":%.6f,"payload":%s}\n' % (key_json, time.time(), text)

    n = 0
    with open(out_path, "w", encoding="utf-8") as f, StopOnSigterm() as stop:
        zs = session(instance, connect, config_file)
        sub = Z.queue_subscriber(zs, Z.vehicle_keys(sysid))
        end = math.inf if duration is None else time.monotonic() + duration
        if not quiet:
            print(f"recording {Z.vehicle_keys(sysid)} to {out_path}", file=sys.stderr,
                  flush=True)

        def drain():
            nonlocal n
            lines = []
            while (sample := sub.try_recv()) is not None:
                lines.append(take(sample))
            f.writelines(lines)
            n += len(lines)

        try:
            flushed = time.monotonic()
            while not stop.is_set():
                now = time.monotonic()
                if now >= end:
                    break
                stop.wait(min(POLL_S, end - now))
                drain()
                if now - flushed >= flush_every:
                    f.flush()
                    flushed = now
        except KeyboardInterrupt:
            pass
        finally:
            drain()
            sub.undeclare()
            zs.close()
            f.flush()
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

    Rows are the samples of ``state`` from the first with a ``reference`` (the first control
    tick: an onboard log also holds the measurements taken before it); the other topics are
    matched by simulated time (NaN where a sample is missing); ``f_true`` and ``v_w`` come
    from the SITL truth when it was recorded (NaN otherwise).
    """
    st = data.get("state") or {"t": np.zeros(0)}
    t = np.asarray(st["t"], dtype=float)
    ref, obs = data.get("reference"), data.get("observer")
    if ref is not None and len(ref["t"]) and len(t):
        t = t[t >= np.min(np.asarray(ref["t"], dtype=float)) - 1e-6]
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
    """A recorded flight, as ``gcs_tools.studies.plots.write_figures`` and
    ``gcs_tools.studies.metrics.metrics`` take it."""

    def __init__(self, path, controller: str = "recorded", scenario: str = "",
                 profile: str = "", disturbance_scale: float = math.nan):
        self.controller, self.scenario, self.profile = controller, scenario, profile
        self.disturbance_scale = disturbance_scale
        self.lost_control_at, self.lost_reason, self.wall_s = None, "", 0.0
        self._arrays = flight_arrays(load_record(path))

    def arrays(self) -> dict:
        return self._arrays
