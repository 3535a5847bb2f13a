"""``make bench``: speed of the plant, printed as JSON (recorded in BENCHMARKS.md).

- ``rhs_us`` / ``rk4_step_us``: median cost of one right-hand-side evaluation and of one RK4
  step, called from Python (what a Python control loop pays) and inside compiled code
  (``*_compiled_us``, the arithmetic alone);
- ``open_loop_*``: simulated seconds per wall second of a 600 s open-loop flight at 100 Hz
  through Scenario III's disturbance, uncertainty and 1-cosine gust (trim commands held), and
  the same with the seeded turbulence field on;
- ``control``: median (and p99) cost of one autopilot tick (guidance, observers, laws,
  allocation) and the in-process closed-loop realtime factor of DO-BSMC2 in Scenario III.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time

import numpy as np
from numba import njit

from airship import vehicle as V
from sitl.environment import Turbulence
from sitl.plant import Plant, derivatives, rk4_into, rk4_step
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


def _median_us(fn, n_inner: int, repeats: int = 15) -> float:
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
        "rhs_us": _median_us(rhs_py, 2000),
        "rk4_step_us": _median_us(rk4_py, 2000),
        "rhs_compiled_us": _median_us(lambda n: _rhs_loop(n, t, x, act, *args), 20000),
        "rk4_step_compiled_us": _median_us(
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
    from autopilot.core import AutopilotCore
    from gcs_tools.harness import fly, measure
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


def run_bench(out_path: str | None = None) -> int:
    result = {"machine": machine(), "plant": plant_bench(), "control": control_bench(),
              "targets": {"rk4_step_us": 20.0, "open_loop_sim_s_per_wall_s": 5000.0,
                          "control_cycle_us": 200.0, "closed_loop_realtime_factor": 300.0}}
    text = json.dumps(result, indent=2)
    print(text)
    if out_path:
        with open(out_path, "w") as fh:
            fh.write(text + "\n")
    return 0



