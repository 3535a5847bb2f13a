"""Synthetic telemetry for the tests: a tick's Measurement and TickLog, subscriber processes,
real-time pacing."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np

from autopilot.control.core import Measurement, TickLog
from gcs_tools import gendocs

ROOT = gendocs.ROOT
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}

# A subscriber process: counts (and decodes) every sample of a key, optionally sleeping in
# its callback; prints "ready" once connected, its count on SIGTERM.
SUBSCRIBER = r"""
import json, os, signal, sys, threading, time
from airship.io import zenoh_link as Z
ep, key, nap = sys.argv[1], sys.argv[2], float(sys.argv[3])
s = Z.open_session(connect=[ep])
n = [0]
def cb(sample):
    Z.decode(sample.payload)
    n[0] += 1
    if nap:
        time.sleep(nap)
sub = s.declare_subscriber(key, cb)
Z.wait_for_peers(s, 1, 20.0)
print("ready", flush=True)
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *a: stop.set())
stop.wait(60.0)
print(json.dumps({"n": n[0]}), flush=True)
os._exit(0)
"""


def subscriber(ep, key, nap=0.0):
    return subprocess.Popen([sys.executable, "-c", SUBSCRIBER, ep, key, str(nap)], cwd=ROOT,
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def stop_all(procs) -> list:
    """SIGTERM every process; their last stdout lines (counts) as dicts."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    out = []
    for p in procs:
        try:
            text, _ = p.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            text, _ = p.communicate()
        lines = [ln for ln in text.splitlines() if ln.startswith("{")]
        out.append(json.loads(lines[-1]) if lines else {})
    return out


def wait_ready(procs, timeout=20.0):
    for p in procs:
        line = p.stdout.readline()
        assert line.strip() == "ready", p.stderr.read() if p.poll() is not None else line


def wait_until(cond, timeout=20.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def tick(t: float, nan_airspeed=False):
    """Synthetic Measurement and TickLog at simulated time t."""
    yaw = 0.1 * t
    q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    p = np.array([123.4 + 18.0 * t, -56.7, -20000.0])
    m = Measurement(t, p, q, np.array([18.0, 0.1, 0.0]), np.array([0.0, 0.0, 0.1]),
                    math.nan if nan_airspeed else 18.2, 0.02, -0.01)
    eta = np.array([0.0, 0.0, yaw])
    log = TickLog.of(t=t, p_r=p + np.array([1.0, -2.0, 2.0]), eta=eta, eta_d=eta + 0.01,
                     f_hat=np.arange(6) * 0.1, d_hat=np.full(3, 0.01),
                     v_w_hat=np.array([1.0, 2.0, 0.0]), demand=np.arange(6.0) * 100,
                     achieved=np.arange(6.0) * 90, saturated=t > 5.0,
                     cmd=np.array([300.0, 310.0, 0.1, 0, 0, 0.05, 0.05]))
    return m, log


STATUS = {"mode": "AUTO", "armed": True, "failsafe": "none", "mission_seq": 0}


def pace(t_sim, t0_wall, speed):
    ahead = t_sim / speed - (time.perf_counter() - t0_wall)
    if ahead > 0:
        time.sleep(ahead)


# ---------------------------------------------------------------------------------------------
# encoding, keys, configuration
