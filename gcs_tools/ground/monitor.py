"""``airship monitor``: a live terminal view (plain ANSI) of one vehicle's Zenoh telemetry,
refreshed about twice a second; ``once=True`` prints one snapshot as soon as every autopilot
topic has arrived."""

from __future__ import annotations

import collections
import math
import sys
import time

from airship.io import zenoh_link as Z
from airship.physics import dynamics as D
from gcs_tools.ground.subscribe import StopOnSigterm, session

RATE_WINDOW = 5.0  # s of wall time the monitor's rates are counted over
MONITOR_TOPICS = ("state", "reference", "tracking_error", "observer", "wind_estimate",
                  "actuators", "timing", "status")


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

    zs = session(instance, connect, config_file)
    sub = zs.declare_subscriber(Z.vehicle_keys(sysid), on_sample)
    t_start = time.monotonic()
    try:
        with StopOnSigterm() as stop:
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
        zs.close()
    return 0
