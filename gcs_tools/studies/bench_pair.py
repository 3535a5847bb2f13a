"""``make bench``'s user paths: the two processes as users start them, beside their floor.

- ``floor``: the bare loopback round trip of two processes, without physics or control: the
  bench process and an echo process (``python -m gcs_tools.studies.bench_pair echo``) trade
  datagrams of the lockstep exchange's sizes, both polling their socket as the SITL and the
  autopilot do. Its exchanges per second over 100 (the exchanges of one simulated second at
  100 Hz control) is the lockstep ceiling in times real time.
- ``pair``: ``airship autopilot --reference helix --mode AUTO --arm --telemetry on`` beside
  ``airship sitl --scenario I --disturbance-scale 0.0127``, the console scripts started as the
  README starts them (on a free instance, with a state directory of their own).
- ``fly``: ``airship fly --scenario I --controller do-bsmc2`` itself: its flight's speed as its
  SITL counts it (as for the pair), the end-to-end figure of ``metrics.json`` and its set-up.
- ``setup``: the set-up of a flight at protocol speed: every parameter of the DO-BSMC2 set by
  PARAM_SET, the helix as a 39-item waypoint mission, AUTO and arming, timed from the ground.
- ``first_start``: a clone of the committed HEAD, ``make install`` in it, then the time from
  starting ``airship autopilot`` to its first HEARTBEAT and to its first answer over the HIL
  link, and the same with numba's cache emptied (what a start that must compile costs).

The pair and ``fly`` alternate (pair, fly, pair, fly, four rounds) and their ratio is taken of
the medians: the machine's speed drifts (on the 2-core machine of BENCHMARKS.md a pair's speed
ranges over 80-140x from one minute to the next), so only figures of one run are compared.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gcs_tools.rig import free_instance, free_udp_ports, last_json, stop_process

PAIR = {"scenario": "I", "disturbance_scale": 0.0127, "controller": "do-bsmc2",
        "reference": "helix", "telemetry": "on", "SCHED_CTRL_HZ": 100}
# The lockstep exchange's datagrams: ODOMETRY + AOA_SSA + AIRSPEED + HIL_STATE_QUATERNION +
# NAMED_VALUE_INT (the session), and HIL_ACTUATOR_CONTROLS.
SENSOR_BYTES, ANSWER_BYTES = 379, 93
STOP = b"stop"


def _airship() -> str:
    """The ``airship`` console script beside this interpreter."""
    return str(Path(sys.executable).with_name("airship"))


def _spin_recv(sock) -> bytes:
    while True:
        try:
            return sock.recv(65536)
        except BlockingIOError:
            pass


def echo(port: int, peer: int, reply_bytes: int) -> None:
    """Answer every datagram on ``port`` with ``reply_bytes`` bytes to ``peer`` until STOP."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.connect(("127.0.0.1", peer))
    sock.setblocking(False)
    reply = bytes(reply_bytes)
    while (data := _spin_recv(sock)) != STOP:
        if data:
            sock.send(reply)


def floor_bench(exchanges: int = 20000, batches: int = 5) -> dict:
    """Round trips of the exchange's datagrams between this process and an echo process."""
    mine, theirs = free_udp_ports(2)
    proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.studies.bench_pair", "echo",
                             str(theirs), str(mine), str(ANSWER_BYTES)])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", mine))
    sock.connect(("127.0.0.1", theirs))
    sock.settimeout(0.05)
    payload = bytes(SENSOR_BYTES)
    try:
        for _ in range(400):  # until the echo process is up
            try:
                sock.send(b"\x00")
                sock.recv(65536)
                break
            except OSError:
                time.sleep(0.02)
        else:
            raise RuntimeError("the echo process did not answer")
        sock.setblocking(False)
        rtts = []
        for _ in range(batches):
            t0 = time.perf_counter()
            for _ in range(exchanges // batches):
                sock.send(payload)
                _spin_recv(sock)
            rtts.append((time.perf_counter() - t0) / (exchanges // batches) * 1e6)
        sock.send(STOP)
    finally:
        sock.close()
        proc.wait(10)
    rtt = statistics.median(rtts)
    return {"round_trip_us": rtt, "round_trip_us_batches": rtts,
            "exchanges_per_s": 1e6 / rtt,
            "lockstep_ceiling_realtime_factor_100hz": 1e6 / rtt / PAIR["SCHED_CTRL_HZ"],
            "settings": {"sensor_bytes": SENSOR_BYTES, "answer_bytes": ANSWER_BYTES,
                         "polling": "non-blocking receive in a loop, both ends"}}


def pair_flight(workdir: Path, seconds: float) -> dict:
    """The README's pair, flown ``seconds`` simulated: both processes' stats."""
    workdir.mkdir(parents=True, exist_ok=True)
    inst = str(free_instance())
    ap_cmd = [_airship(), "autopilot", "--reference", PAIR["reference"], "--mode", "AUTO",
              "--arm", "--telemetry", PAIR["telemetry"], "--controller", PAIR["controller"],
              "--instance", inst, "--state-dir", str(workdir / "state")]
    sitl_cmd = [_airship(), "sitl", "--scenario", PAIR["scenario"], "--disturbance-scale",
                str(PAIR["disturbance_scale"]), "--duration", repr(float(seconds)),
                "--instance", inst]
    with open(workdir / "autopilot.log", "wb") as ap_log, \
            open(workdir / "sitl.log", "wb") as sitl_log:
        autopilot = subprocess.Popen(ap_cmd, stdout=ap_log, stderr=subprocess.STDOUT)
        try:
            sitl = subprocess.run(sitl_cmd, stdout=sitl_log, stderr=subprocess.STDOUT,
                                  timeout=seconds + 300)
        finally:
            stop_process(autopilot)
    s = last_json((workdir / "sitl.log").read_text(errors="replace"))
    a = last_json((workdir / "autopilot.log").read_text(errors="replace"))
    if sitl.returncode != 0 or "speedup" not in s:
        raise RuntimeError(f"sitl exited {sitl.returncode}: "
                           f"{(workdir / 'sitl.log').read_text(errors='replace')[-400:]}")
    return {"realtime_factor": s["speedup"], "wall_s": s["wall_s"],
            "us_per_exchange": s["wall_s"] / max(1, a.get("ticks", s["steps"])) * 1e6,
            "autopilot_cycle_us_p50": a.get("cycle_us_p50"), "commands": [ap_cmd, sitl_cmd]}


def fly_flight(workdir: Path, seconds: float) -> dict:
    """``airship fly`` of Scenario I for ``seconds``: its flight's speed and its set-up."""
    cmd = [_airship(), "fly", "--scenario", PAIR["scenario"], "--controller",
           PAIR["controller"], "--duration", repr(float(seconds)), "--out", str(workdir)]
    t0 = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 600)
    total = time.perf_counter() - t0
    if run.returncode != 0:
        raise RuntimeError(f"airship fly exited {run.returncode}: {run.stderr[-400:]}")
    m = json.loads((workdir / "metrics.json").read_text())
    two = m["two_process"]
    # The SITL's own count, as for the pair; metrics.json's figure also holds the processes'
    # exit and the ground client's polling of it (about 0.3 s).
    return {"realtime_factor": two["sitl"]["speedup"],
            "end_to_end_realtime_factor": m["realtime_factor"], "flight_wall_s": m["wall_s"],
            "wait_armed_s": two["sitl"].get("wait_armed_s"),
            "autopilot_cycle_us_p50": two["autopilot"].get("cycle_us_p50"),
            "total_wall_s": total, "command": cmd}


def user_paths_bench(seconds: float = 120.0, rounds: int = 4, workdir=None) -> dict:
    """The pair and ``fly`` alternately, ``rounds`` times each, beside the floor."""
    base = Path(tempfile.mkdtemp(prefix="airship-bench-") if workdir is None else workdir)
    out: dict = {"settings": {**PAIR, "seconds": seconds, "rounds": rounds}}
    try:
        out["floor"] = floor_bench()
        pairs, flies = [], []
        for k in range(rounds):
            pairs.append(pair_flight(base / f"pair{k}", seconds))
            flies.append(fly_flight(base / f"fly{k}", seconds))
        out["pair"], out["fly"] = pairs, flies
        pair = statistics.median(p["realtime_factor"] for p in pairs)
        fly = statistics.median(f["realtime_factor"] for f in flies)
        ceiling = out["floor"]["lockstep_ceiling_realtime_factor_100hz"]
        out["summary"] = {"pair_realtime_factor": pair, "fly_realtime_factor": fly,
                          "fly_over_pair": fly / pair, "pair_over_floor": pair / ceiling,
                          "floor_realtime_factor": ceiling}
    finally:
        if workdir is None:
            shutil.rmtree(base, ignore_errors=True)
    return out


def setup_bench(workdir=None) -> dict:
    """A flight's set-up over MAVLink, phase by phase (wall s)."""
    from airship.io import mavlink as mav
    from airship.mission import geodesy as geo
    from airship.mission.wpl import helix_mission
    from autopilot.flight.vehicle import AUTO
    from gcs_tools.rig import SitlRig
    from params import table

    base = Path(tempfile.mkdtemp(prefix="airship-bench-") if workdir is None else workdir)
    values = table.load_set(PAIR["controller"])
    items = helix_mission(geo.Home(values["HOME_LAT"], values["HOME_LON"], values["HOME_ALT"]),
                          form="waypoints", turns=1)
    rig = SitlRig(base / "rig", scenario=PAIR["scenario"],
                  disturbance_scale=PAIR["disturbance_scale"], duration=5.0, telemetry=True)
    try:
        g = rig.start()
        t0 = time.perf_counter()
        refused = [n for n, v in values.items() if g.param_set(n, float(v))[1]]
        t1 = time.perf_counter()
        result = g.mission_upload(items)
        t2 = time.perf_counter()
        mode, arm = g.set_mode(AUTO).result, g.arm().result
        t3 = time.perf_counter()
    finally:
        rig.stop()
        if workdir is None:
            shutil.rmtree(base, ignore_errors=True)
    ok = mav.dialect.MAV_RESULT_ACCEPTED
    if refused or result != mav.dialect.MAV_MISSION_ACCEPTED or mode != ok or arm != ok:
        raise RuntimeError(f"set-up refused: params {refused}, mission {result}, mode {mode}, "
                           f"arm {arm}")
    return {"parameters": len(values), "mission_items": len(items),
            "parameters_s": t1 - t0, "mission_s": t2 - t1, "mode_and_arm_s": t3 - t2,
            "total_s": t3 - t0}


def first_start_bench(repo: Path, timeout: float = 900.0) -> dict:
    """Clone ``repo``'s HEAD, ``make install`` in the clone, and time its first autopilot
    start (and, for contrast, a start with an empty compile cache): :func:`_first_start`."""
    base = Path(tempfile.mkdtemp(prefix="airship-first-"))
    clone = base / "clone"
    try:
        subprocess.run(["git", "clone", "-q", str(repo), str(clone)], check=True,
                       timeout=120)
        t0 = time.perf_counter()
        subprocess.run(["make", "-s", "install"], cwd=clone, check=True, timeout=timeout,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out = {"make_install_s": time.perf_counter() - t0,
               "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=clone,
                                        capture_output=True, text=True).stdout.strip()}
        for name, env in (("after_make_install", {}),
                          ("cache_empty", {"NUMBA_CACHE_DIR": str(base / "empty-cache")})):
            out[name] = _first_start(clone, base / name, env)
    finally:
        shutil.rmtree(base, ignore_errors=True)
    return out


def _first_start(clone: Path, state: Path, env: dict) -> dict:
    """Seconds from starting the clone's ``airship autopilot`` to its first HEARTBEAT and to
    its first answer to a sensor datagram (this process standing in for the SITL)."""
    import numpy as np

    from airship.io import hil_wire, mavlink as mav
    from airship.physics import state as S
    from airship.physics import vehicle as V
    from gcs_tools.ground.client import GroundClient
    from sitl.plant import Plant
    from sitl.scenarios import get_scenario

    gcs_port, listen, sitl_port, hil_port = free_udp_ports(4)
    cmd = [str(clone / ".venv" / "bin" / "airship"), "autopilot", "--telemetry", "off",
           "--state-dir", str(state), "--gcs-port", str(gcs_port), "--gcs-listen-port",
           str(listen), "--sitl-port", str(sitl_port), "--hil-port", str(hil_port)]
    sc = get_scenario("I")
    sample = np.empty(S.N_SENSORS)
    Plant(V.PAPER_DT, sc.env, sc.x0).sense(sample, np.empty(3))
    link = hil_wire.SensorLink(mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1), V.PAPER_DT)
    datagram = link.datagram(sample, 0)
    sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sitl.bind(("127.0.0.1", sitl_port))
    sitl.settimeout(0.05)
    out = {}
    with GroundClient(port=listen, bind_port=gcs_port) as g:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=clone, env={**os.environ, **env},
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            g.wait_heartbeat(120.0)
            out["heartbeat_s"] = time.perf_counter() - t0
            while time.perf_counter() - t0 < 300.0:
                sitl.sendto(datagram, ("127.0.0.1", hil_port))
                try:
                    if link.answers(sitl.recv(65536), 0)[0] is not None:
                        out["first_answer_s"] = time.perf_counter() - t0
                        break
                except (socket.timeout, ConnectionRefusedError):
                    pass
        finally:
            sitl.close()
            stop_process(proc)
    return out


if __name__ == "__main__" and len(sys.argv) == 5 and sys.argv[1] == "echo":
    echo(int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
