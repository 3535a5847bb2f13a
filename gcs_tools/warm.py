"""``airship warm``: every compiled kernel in numba's on-disk cache, ahead of the processes.

The plant, the HIL framing, the control tick and its blocks are numba kernels cached on disk
(beside their sources, or under NUMBA_CACHE_DIR). A fresh clone or an upgrade compiles them
the first time they run, 20-60 s on 2 cores during which a starting autopilot has nothing to
fly with; ``make install`` runs this once, so that every SITL, autopilot and in-process flight
afterwards loads them in well under a second. Run again, it loads them and says so.
"""

from __future__ import annotations

import sys
import time

PACKAGES = ("airship", "autopilot", "sitl", "gcs_tools")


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


def run_warm() -> int:
    """Warm the cache (:func:`gcs_tools.sim.warm_kernels`) and say in one line what it took."""
    t0 = time.perf_counter()
    from gcs_tools.sim import warm_kernels

    warm_kernels()
    n, took = compiled_so_far(), time.perf_counter() - t0
    if n:
        print(f"warm: compiled {n} kernels in {took:.1f} s")
    else:
        print(f"warm: kernels loaded from cache in {took:.1f} s")
    return 0
