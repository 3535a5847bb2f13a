"""``airship warm``: every compiled kernel in numba's on-disk cache, ahead of the processes.

The plant, the HIL framing, the control tick and its blocks are numba kernels cached on disk
(beside their sources, or under NUMBA_CACHE_DIR). A fresh clone or an upgrade compiles them
the first time they run, 20-60 s on 2 cores during which a starting autopilot has nothing to
fly with; ``make install`` runs this once, so that every SITL, autopilot and in-process flight
afterwards loads them in well under a second. Run again, it loads them and says so.

Compiling is single-threaded, so on a cold cache and more than one core the work is split in
two sides compiled at once, each in its own process: the control side (one control tick, the
tick and all its blocks: more than half of the compiling) here, the plant side (the plant and
its open-loop run, the wire's rounding, both ends of the HIL framing with a session, the rest
of the autopilot's warm-up) in a child process. Then
:func:`gcs_tools.sim.warm_kernels` runs here as it does alone: it loads what the sides
compiled and compiles whatever they left, so the cache ends the same either way.

Two processes writing numba's cache at once: each data file is written whole and renamed into
place, but a function's index (which signatures have which data file) is read, extended and
written back, so two processes saving signatures of one function at the same moment could
lose one or point an index entry at the other's data. :func:`lock_cache_files` makes every
index read a shared and every save an exclusive ``flock`` on one lock file that both sides use.
Loading a kernel from the cache instead of compiling it gives the same code: the cache keeps
the optimised module that callers link and inline, as a fresh compile does.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import subprocess
import sys
import tempfile
import time

PACKAGES = ("airship", "autopilot", "sitl", "gcs_tools")
SIDES = ("control", "plant")


def compiled_so_far() -> int:
    """How many kernels (one per signature) of the project's modules imported so far this
    process has compiled because numba's cache did not hold them."""
    from numba.core.dispatcher import Dispatcher

    seen, n = set(), 0
    for name, module in list(sys.modules.items()):
        if module is None or name.partition(".")[0] not in PACKAGES:
            continue
        for obj in vars(module).values():
            if isinstance(obj, Dispatcher) and id(obj) not in seen:
                seen.add(id(obj))
                n += sum(obj.stats.cache_misses.values())
    return n


@contextlib.contextmanager
def lock_cache_files(lock_path: str):
    """While the block runs in this process, numba reads a kernel's cache entry holding a
    shared lock on ``lock_path`` and saves one holding an exclusive lock (the index's read,
    extension and rewrite and the data file together), so that processes doing the same never
    interleave a save with another save or a read."""
    from numba.core.caching import IndexDataCacheFile as cache_file

    def locked(method, mode):
        def call(self, *args):
            with open(lock_path, "ab") as fh:
                fcntl.flock(fh, mode)
                return method(self, *args)

        return call

    load, save = cache_file.load, cache_file.save
    cache_file.load, cache_file.save = locked(load, fcntl.LOCK_SH), locked(save, fcntl.LOCK_EX)
    try:
        yield
    finally:
        cache_file.load, cache_file.save = load, save


def warm_side(side: str) -> None:
    """Compile (or load) one side's kernels, with the argument types the flights use:
    ``control``, one control tick of DO-BSMC2 on Scenario III's helix; ``plant``, Scenario
    III's plant stepped and sensed through the wire's rounding, its aerodynamic uncertainty
    and an open-loop run (the demo's), one HIL exchange through both ends of
    :mod:`airship.io.hil_wire`, and the rest of :func:`autopilot.__main__.warm_up` (the
    sensor check, a mission reference)."""
    import numpy as np

    from airship.physics import state as S
    from airship.physics import vehicle as V
    from params import table
    from sitl.scenarios import get_scenario

    scenario, profile = get_scenario("III", disturbance_scale=0.0127), V.PAPER_DT
    if side == "control":
        from autopilot.control.core import AutopilotCore

        core = AutopilotCore(profile, table.load_set("do-bsmc2"), scenario.reference)
        x0 = scenario.x0
        core.step(S.Measurement(0.0, x0[S.PN], x0[S.QUAT], x0[S.VB], x0[S.WB], 20.0, 0.0, 0.0))
    elif side == "plant":
        from airship.io import hil_wire
        from airship.io import mavlink as mav
        from airship.mission import geodesy, wpl
        from airship.physics import frames
        from autopilot.control.reference import MissionReference
        from autopilot.link import sanity
        from gcs_tools.sim import measure
        from sitl.plant import Plant
        from sitl.truth import uncertainty_force

        plant = Plant(profile, scenario.env, scenario.x0)
        cmd = mav.wire_round_actuators(np.zeros(len(plant.act)), mav.actuator_scales(profile))
        sample = measure(plant, wire=True).values
        plant.step_sense(cmd, np.empty(S.N_SENSORS), np.empty(3))
        plant.lumped(np.zeros(3))
        uncertainty_force(plant)
        plant.run(np.tile(plant.act, (2, 1)))
        sitl_end = hil_wire.SensorLink(mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1), profile,
                                       session=hil_wire.new_session())
        autopilot_end = hil_wire.ActuatorLink(mav.Codec(1, 1), profile)
        m = autopilot_end.measurement(sitl_end.datagram(sample, 0))
        sitl_end.answers(autopilot_end.answer(0, cmd, True, True, 10000,
                                              autopilot_end.session), 0)
        # The rest of the autopilot's warm-up (autopilot.__main__.warm_up) but the tick.
        sanity.sensor_fault(m.values, -1.0)
        frames.wrap_angles(np.zeros(3))
        home = geodesy.Home()
        MissionReference(wpl.helix_mission(home, turns=0.25), home, 0.0,
                         scenario.x0[S.PN]).sample(1.0)
    else:
        raise ValueError(f"unknown side {side!r}: choose one of {', '.join(SIDES)}")


def _cold() -> bool:
    """Whether a side's kernels are missing from the cache (then both sides are compiled at
    once)."""
    from airship.io import hil_wire
    from autopilot.__main__ import cache_is_cold
    from autopilot.control.core import tick
    from sitl import plant

    return cache_is_cold([tick, plant.step_sense_into, plant.simulate,
                          hil_wire.encode_sensor_frames])


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def _plant_side_beside(lock_path: str):
    """The plant side compiling in a child process while the block runs; yields a function
    that waits for it and returns how many kernels it compiled."""
    child = subprocess.Popen([sys.executable, "-m", "gcs_tools.warm", "plant", lock_path],
                             stdout=subprocess.PIPE, text=True)

    def finished() -> int:
        out, _ = child.communicate()
        if child.returncode != 0:
            raise RuntimeError(f"warm: the plant side failed (exit code {child.returncode})")
        return int(out.split()[-1])

    try:
        yield finished
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def run_warm() -> int:
    """Warm the cache (:func:`gcs_tools.sim.warm_kernels`; on a cold cache and more than one
    core, its two sides at once first) and say in one line what it took."""
    t0 = time.perf_counter()
    processes, others = 1, 0
    if _cores() > 1 and _cold():
        with tempfile.TemporaryDirectory(prefix="airship-warm-") as tmp:
            lock_path = os.path.join(tmp, "numba-cache.lock")
            with lock_cache_files(lock_path), _plant_side_beside(lock_path) as plant_side:
                warm_side("control")
                others = plant_side()
            processes = 2
    from gcs_tools.sim import warm_kernels

    warm_kernels()
    n, took = compiled_so_far() + others, time.perf_counter() - t0
    if n:
        print(f"warm: compiled {n} kernels in {took:.1f} s"
              + (f" ({processes} processes)" if processes > 1 else ""))
    else:
        print(f"warm: kernels loaded from cache in {took:.1f} s")
    return 0


def _side_main(argv: list[str]) -> int:
    """``python -m gcs_tools.warm SIDE LOCK``: one side, printing how many kernels it
    compiled."""
    side, lock_path = argv
    with lock_cache_files(lock_path):
        warm_side(side)
    print(compiled_so_far())
    return 0


if __name__ == "__main__":
    sys.exit(_side_main(sys.argv[1:]))
