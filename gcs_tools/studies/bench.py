"""``make bench``: speed of the plant, printed as JSON (recorded in BENCHMARKS.md).

- ``rhs_us`` / ``rk4_step_us``: median cost of one right-hand-side evaluation and of one RK4
  step, called from Python (what a Python control loop pays) and inside compiled code
  (``*_compiled_us``, the arithmetic alone);
- ``open_loop_*``: simulated seconds per wall second of a 600 s open-loop flight at 100 Hz
  through Scenario III's disturbance, uncertainty and 1-cosine gust (trim commands held), and
  the same with the seeded turbulence field on;
- ``control``: median (and p99) cost of one autopilot tick (guidance, observers, laws,
  allocation) and the in-process closed-loop realtime factor of DO-BSMC2 in Scenario III;
- ``parts``: the allocators, the MAVLink HIL paths and the references, one call each
  (:mod:`gcs_tools.studies.bench_parts`);
- ``lockstep``: the two-process (SITL + autopilot over MAVLink, ``gcs_tools.rig``)
  lockstep realtime factor of DO-BSMC2 in Scenario I flying the helix for 120 s, with the
  telemetry off, on (Zenoh), and on at SCHED_CTRL_HZ 20; the SITL's achieved speed-up and the
  autopilot's cycle time, per flight;
- ``user_paths``, ``setup``, ``first_start``: the pair as the README starts it beside
  ``airship fly`` and the loopback floor, a flight's set-up over MAVLink, and the first start
  of a fresh clone (:mod:`gcs_tools.studies.bench_pair`);
- ``campaign``: a campaign's throughput on the local cluster against one in-process flight
  times the worker count, and a worker's memory after 50 and 500 runs
  (:mod:`gcs_tools.studies.bench_campaign`);
- ``realtime``: both processes paced on the wall clock (``--realtime --speedup 1``) for 20 s:
  the autopilot's start jitter, overruns and cycle time and the SITL's lateness, alone and
  with five Zenoh subscriber processes (``airship record``) attached.

Every section states the settings it used; a section (or one flight of it) that fails records
``{"error": ...}`` instead of stopping the bench.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import traceback

import numpy as np
from numba import njit

from airship.physics import vehicle as V
from sitl.environment import Turbulence
from sitl.plant import Plant, derivatives, rk4_into, rk4_step
from gcs_tools.rig import last_json, mode_then_arm, stop_process
from sitl.scenarios import get_scenario


@njit(cache=True)
def _rhs_loop(n, t, x, act, P, Minv, env, turb):
    acc = 0.0
    for i in range(n):
        acc += derivatives(t + i * 1e-9, x, act, P, Minv, env, turb, True)[7]
    return acc


@njit(cache=True)
def _rk4_loop(n, t, x, act, dt, P, Minv, env, turb):
    xn, work = np.empty_like(x), np.empty((5, x.shape[0]))
    x = x.copy()
    for i in range(n):
        rk4_into(xn, work, t + i * dt, x, act, dt, P, Minv, env, turb)
        x, xn = xn, x
    return x


def median_us(fn, n_inner: int, repeats: int = 15) -> float:
    """Median over ``repeats`` of the cost of one of the ``n_inner`` iterations that
    ``fn(n_inner)`` runs, us."""
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n_inner)
        samples.append((time.perf_counter() - t0) / n_inner * 1e6)
    return statistics.median(samples)


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba
    import scipy

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
            "system": platform.platform()}


def plant_bench() -> dict:
    prof = V.PAPER_DT
    sc = get_scenario("III", disturbance_scale=0.0127)
    cmd = np.array([1.11e3, 1.11e3, -0.646, 0.0013, 0.0013, 0.0, 0.0])
    plant = Plant(prof, sc.env, sc.x0, act0=cmd)
    args = (plant.P, plant.Minv, plant.E, plant.turb)
    x, act, t = plant.x.copy(), plant.act.copy(), 0.0
    # Compile (or load from the cache) before timing.
    derivatives(t, x, act, *args, True)
    rk4_step(t, x, act, 0.01, *args)
    _rhs_loop(10, t, x, act, *args)
    _rk4_loop(10, t, x, act, 0.01, *args)

    def rhs_py(n):
        for _ in range(n):
            derivatives(t, x, act, *args, True)

    def rk4_py(n):
        for _ in range(n):
            rk4_step(t, x, act, 0.01, *args)

    out = {
        "rhs_us": median_us(rhs_py, 2000),
        "rk4_step_us": median_us(rk4_py, 2000),
        "rhs_compiled_us": median_us(lambda n: _rhs_loop(n, t, x, act, *args), 20000),
        "rk4_step_compiled_us": median_us(
            lambda n: _rk4_loop(n, t, x, act, 0.01, *args), 20000),
    }
    cmds = np.tile(cmd, (60000, 1))
    for key, env in (("open_loop_gust", sc.env),
                     ("open_loop_gust_turbulence",
                      type(sc.env)(**{**sc.env.__dict__, "turbulence": Turbulence(seed=1)}))):
        walls = []
        for _ in range(3):
            p = Plant(prof, env, sc.x0, act0=cmd)
            p.run(cmds[:10])
            p = Plant(prof, env, sc.x0, act0=cmd)
            t0 = time.perf_counter()
            p.run(cmds, record_every=100)
            walls.append(time.perf_counter() - t0)
        wall = statistics.median(walls)
        out[key + "_sim_s_per_wall_s"] = 600.0 / wall
        out[key + "_wall_s"] = wall
    return out


def control_bench(scale: float = 0.0127, seconds: float = 120.0) -> dict:
    """Median cost of one autopilot tick, and the in-process closed-loop speed (DO-BSMC2, III)."""
    from autopilot.control.core import AutopilotCore
    from gcs_tools.sim import fly, measure
    from params import table

    prof = V.PAPER_DT
    sc = get_scenario("III", disturbance_scale=scale)
    plant = Plant(prof, sc.env, sc.x0)
    core = AutopilotCore(prof, table.load_set("do-bsmc2"), sc.reference)
    ticks = []
    for _ in range(int(seconds / plant.dt)):
        m = measure(plant)
        t0 = time.perf_counter()
        cmd = core.step(m)
        ticks.append(time.perf_counter() - t0)
        plant.step(cmd)
    tick_us = statistics.median(ticks[1000:]) * 1e6
    f = fly("do-bsmc2", sc, prof, duration=seconds)
    return {"control_cycle_us": tick_us,
            "control_cycle_p99_us": float(np.percentile(ticks[1000:], 99) * 1e6),
            "closed_loop_do_bsmc2_III_realtime_factor": seconds / f.wall_s,
            "closed_loop_seconds": seconds, "disturbance_scale": scale}


# ---------------------------------------------------------------------------------------------
# two processes: SITL + autopilot (gcs_tools.rig)

RIG = {"controller": "do-bsmc2", "scenario": "I", "disturbance_scale": 0.0127,
       "reference": "helix"}
SITL_KEYS = ("speedup", "steps", "wall_s", "wait_armed_s", "resends", "stale", "late_p99_ms")
AUTOPILOT_KEYS = ("ticks", "holds", "repeats", "overruns", "cycle_us_p50", "cycle_us_p99",
                  "cycle_us_max", "jitter_us_p50", "jitter_us_p99", "jitter_us_max")


def _tail(text: str, n: int = 6) -> list[str]:
    return [line[:300] for line in text.strip().splitlines()[-n:]]


def _subscribers(rig, n: int, timeout: float = 30.0) -> list[tuple[subprocess.Popen, object]]:
    """``n`` ``record /dev/null`` processes on the rig's instance, each subscribed."""
    from gcs_tools.rig import wait_until

    subs = []
    for k in range(n):
        log = open(rig.dir / f"record{k}.log", "w+b")
        subs.append((subprocess.Popen(
            [sys.executable, "-m", "gcs_tools.cli", "record", os.devnull,
             "--instance", str(rig.instance)], stdout=log, stderr=subprocess.STDOUT), log))

    def ready():
        for proc, _ in subs:
            if proc.poll() is not None:
                raise RuntimeError(f"subscriber exited with {proc.returncode}")
        return all(b"recording" in (rig.dir / f"record{k}.log").read_bytes()
                   for k in range(n))

    wait_until(ready, timeout, f"{n} subscribers")
    return subs


def rig_flight(workdir, seconds: float, telemetry: bool, autopilot_args=(), sitl_args=(),
               params: dict | None = None, arm_from_ground: bool = False,
               subscribers: int = 0, settle_s: float = 0.0, timeout: float = 150.0) -> dict:
    """Fly one SITL + autopilot pair (``RIG``) for ``seconds`` simulated; both processes' stats.

    ``params`` are set over MAVLink before arming; with ``arm_from_ground`` (implied by
    ``params`` or ``subscribers``) the ground client sets AUTO and arms once they are set and
    ``subscribers`` telemetry recorders are attached (and ``settle_s`` more wall seconds have
    passed); otherwise ``autopilot_args`` should arm (``--arm --mode AUTO``).
    """
    from gcs_tools.rig import SitlRig

    rig = SitlRig(workdir, scenario=RIG["scenario"],
                  disturbance_scale=RIG["disturbance_scale"], controller=RIG["controller"],
                  reference=RIG["reference"], duration=seconds, telemetry=telemetry,
                  autopilot_args=list(autopilot_args), sitl_args=list(sitl_args))
    subs, out, codes = [], {}, {}
    t0 = time.perf_counter()
    try:
        ground = rig.start()
        out["start_s"] = time.perf_counter() - t0
        if subscribers:
            subs = _subscribers(rig, subscribers)
            time.sleep(settle_s)
        for name, value in (params or {}).items():
            got, why = ground.param_set(name, value)
            if why:
                raise RuntimeError(f"PARAM_SET {name}={value}: {why} (in force: {got})")
        if params or subscribers or arm_from_ground:
            mode_then_arm(ground)
        t_armed = time.perf_counter()
        code = rig.wait_sitl(timeout)
        out["flight_wall_s"] = time.perf_counter() - t_armed
        if code != 0:
            raise RuntimeError(f"SITL exited with {code}")
    except BaseException as exc:
        codes = rig.stop()
        for proc, log in subs:
            stop_process(proc)
            log.close()
        msg = f"{type(exc).__name__}: {exc}"
        raise RuntimeError(msg + " | sitl: " + " / ".join(_tail(rig.log_text("sitl")))
                           + " | autopilot: " + " / ".join(_tail(rig.log_text("autopilot")))
                           + f" | exit codes {codes}") from exc
    codes = rig.stop()  # the autopilot prints its stats on SIGTERM
    if subs:
        got = []
        for proc, log in subs:
            stop_process(proc)
            log.seek(0)
            got.append((last_json(log.read().decode(errors="replace")) or {}).get("messages"))
            log.close()
        out["subscriber_messages"] = got
    sitl = last_json(rig.log_text("sitl"))
    autopilot = last_json(rig.log_text("autopilot"))
    if sitl is None or autopilot is None:
        raise RuntimeError(f"no stats line (exit codes {codes}): sitl "
                           f"{_tail(rig.log_text('sitl'))}, autopilot "
                           f"{_tail(rig.log_text('autopilot'))}")
    out["sitl"] = {k: sitl[k] for k in SITL_KEYS if k in sitl}
    out["autopilot"] = {k: autopilot[k] for k in AUTOPILOT_KEYS if k in autopilot}
    out["total_wall_s"] = time.perf_counter() - t0
    return out


def _guarded(fn, *args, **kw) -> dict:
    try:
        return fn(*args, **kw)
    except Exception as exc:  # noqa: BLE001 - one failed flight does not stop the bench
        return {"error": str(exc) or traceback.format_exc(limit=2)}


def lockstep_bench(seconds: float = 120.0, workdir=None) -> dict:
    """Two-process lockstep realtime factor: telemetry off, on, and on at SCHED_CTRL_HZ 20."""
    base = tempfile.mkdtemp(prefix="airship-bench-") if workdir is None else str(workdir)
    arm = ["--arm", "--mode", "AUTO"]
    cases = {
        "telemetry_off": dict(telemetry=False, autopilot_args=arm),
        "telemetry_on": dict(telemetry=True, autopilot_args=arm),
        "telemetry_on_ctrl_20hz": dict(telemetry=True, params={"SCHED_CTRL_HZ": 20}),
    }
    out = {"settings": {**RIG, "seconds": seconds, "clock": "lockstep (no pace cap)",
                        "SCHED_CTRL_HZ": "100 (default) unless stated",
                        "armed": "AUTO from t = 0: --arm --mode AUTO, or from the ground "
                                 "client after PARAM_SET (the SITL holds t = 0 until armed)",
                        "subscribers": 0}}
    try:
        for name, kw in cases.items():
            res = _guarded(rig_flight, os.path.join(base, name), seconds, **kw)
            res["settings"] = {"telemetry": kw["telemetry"],
                               "autopilot_args": kw.get("autopilot_args", []),
                               "params": kw.get("params", {}),
                               "armed_by": "ground client" if "params" in kw else "--arm"}
            if "sitl" in res:
                res["realtime_factor"] = res["sitl"].get("speedup")
            out[name] = res
    finally:
        if workdir is None:
            shutil.rmtree(base, ignore_errors=True)
    return out


def realtime_bench(seconds: float = 20.0, subscribers: int = 5, settle_s: float = 2.0,
                   workdir=None) -> dict:
    """Real-time mode at speed-up 1: loop timing alone and with Zenoh subscribers attached."""
    base = tempfile.mkdtemp(prefix="airship-bench-") if workdir is None else str(workdir)
    clock = ["--realtime", "--speedup", "1"]
    out = {"settings": {**RIG, "seconds": seconds, "autopilot_args": clock, "sitl_args": clock,
                        "telemetry": True, "SCHED_CTRL_HZ": "100 (default)",
                        "armed": "AUTO from the ground client once the subscribers are "
                                 f"attached and {settle_s:g} s more have passed",
                        "note": "the autopilot's jitter, overrun and cycle statistics "
                                "cover the armed flight (they restart at arming), as do the "
                                "SITL's late_p99_ms and speedup"}}
    try:
        for name, n in (("alone", 0), (f"subscribers_{subscribers}", subscribers)):
            res = _guarded(rig_flight, os.path.join(base, name), seconds, telemetry=True,
                           autopilot_args=clock, sitl_args=clock, arm_from_ground=True,
                           subscribers=n, settle_s=settle_s if n else 0.0,
                           timeout=seconds * 3 + 30)
            res["settings"] = {"subscribers": n}
            out[name] = res
    finally:
        if workdir is None:
            shutil.rmtree(base, ignore_errors=True)
    return out


def _section(fn) -> dict:
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - one failed section does not stop the bench
        return {"error": f"{type(exc).__name__}: {exc}"}


def run_bench(out_path: str | None = None) -> int:
    from pathlib import Path

    from gcs_tools.studies import bench_pair
    from gcs_tools.studies.bench_campaign import campaign_bench
    from gcs_tools.studies.bench_parts import parts_bench

    repo = Path(__file__).resolve().parents[2]
    result = {"machine": machine(), "plant": _section(plant_bench),
              "control": _section(control_bench), "parts": _section(parts_bench),
              "lockstep": _section(lockstep_bench),
              "user_paths": _section(bench_pair.user_paths_bench),
              "setup": _section(bench_pair.setup_bench),
              "realtime": _section(realtime_bench),
              "first_start": _section(lambda: bench_pair.first_start_bench(repo)),
              "campaign": _section(campaign_bench),
              "targets": {"rk4_step_us": 20.0, "open_loop_sim_s_per_wall_s": 5000.0,
                          "control_cycle_us": 30.0, "closed_loop_realtime_factor": 300.0,
                          "lockstep_realtime_factor_with_telemetry": 100.0,
                          "fly_over_pair": 0.8, "setup_s": 3.0,
                          "first_heartbeat_after_make_install_s": 5.0,
                          "campaign_efficiency": 0.85, "worker_memory_500_over_50": 1.10}}
    text = json.dumps(result, indent=2)
    print(text)
    if out_path:
        with open(out_path, "w") as fh:
            fh.write(text + "\n")
    return 0
