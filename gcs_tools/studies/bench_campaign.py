"""``make bench``'s campaign section: throughput on the local cluster and a worker's memory.

- **Throughput**: simulated seconds flown per wall second by a campaign on the embedded local
  cluster (one worker per core), against one in-process flight's rate times the worker count,
  measured in turn in the same run (medians of three campaigns and four single flights, the
  cluster up throughout). The first campaign's rate is also given with the cluster's start.
- **Memory**: the resident size of one worker after 50 runs and after 500, on a cluster of one
  worker, and their ratio.
"""

from __future__ import annotations

import os
import statistics
import time

import psutil

from gcs_tools.campaign import engine, runs as R
from gcs_tools.campaign.spec import parse


def _spec(duration: float, runs: int, controllers=("bsmc2", "do-bsmc2")):
    return parse({"name": "bench", "controllers": list(controllers), "scenarios": ["III"],
                  "disturbance_scales": [0.0127], "duration": duration, "runs": runs,
                  "seed": 1,
                  "factors": {"start_north": {"distribution": "uniform", "min": -0.01,
                                              "max": 0.01},
                              "gust_start": {"distribution": "uniform", "min": 50.0,
                                             "max": 150.0},
                              "turbulence_sigma": {"distribution": "uniform", "min": 0.0,
                                                   "max": 0.3}}})


def _single_rate(spec) -> float:
    """Simulated seconds per wall second of one in-process flight of ``spec``'s first run."""
    run = spec.all_runs()[0]
    _, row = R.fly_one(spec, run)
    return row["duration_s"] / row["wall_s"]


def throughput(duration: float = 300.0, runs: int = 8, rounds: int = 3) -> dict:
    """Single flights and campaigns in turn (``rounds`` of each, the cluster up throughout),
    so that both medians see the same machine; the first campaign's wall time with the
    cluster's start is given too."""
    spec = _spec(duration, runs)
    workers = os.cpu_count() or 1
    R.warm()
    _single_rate(spec)  # the first flight in a process pays for its imports and caches
    singles, rates = [], []
    t0 = time.perf_counter()
    with engine.client_for(workers, None) as client:
        started = time.perf_counter() - t0
        for k in range(rounds):
            singles.append(_single_rate(spec))
            t1 = time.perf_counter()
            rows = list(engine.flown_rows(client, spec, spec.all_runs()))
            wall = time.perf_counter() - t1
            failed = sum(1 for r in rows if r["error"])
            rates.append(sum(r["duration_s"] or 0.0 for r in rows) / wall)
            if k == 0:
                whole = rates[0] * wall / (wall + started)
    singles.append(_single_rate(spec))
    single, flying = statistics.median(singles), statistics.median(rates)
    return {"workers": workers, "runs": len(spec.all_runs()), "rounds": rounds,
            "failed": failed, "flight_s": duration,
            "single_flight_sim_s_per_wall_s": round(single, 1),
            "single_flights": [round(x, 1) for x in singles],
            "campaign_sim_s_per_wall_s_flying": round(flying, 1),
            "campaigns": [round(x, 1) for x in rates],
            "campaign_sim_s_per_wall_s_with_cluster_start": round(whole, 1),
            "cluster_start_s": round(started, 2),
            "efficiency": round(flying / (single * workers), 3),
            "efficiency_with_cluster_start": round(whole / (single * workers), 3),
            "target_efficiency": 0.85}


def worker_memory(first: int = 50, total: int = 500, duration: float = 30.0) -> dict:
    spec = _spec(duration, total, controllers=("do-bsmc2",))
    todo = spec.all_runs()

    def rss():
        return psutil.Process().memory_info().rss

    with engine.client_for(1, None) as client:
        t0 = time.perf_counter()
        rows = list(engine.flown_rows(client, spec, todo[:first]))
        rss_first = next(iter(client.run(rss).values()))
        rows += list(engine.flown_rows(client, spec, todo[first:]))
        rss_total = next(iter(client.run(rss).values()))
        wall = time.perf_counter() - t0
    return {"runs": [first, total], "flight_s": duration,
            "failed": sum(1 for r in rows if r["error"]),
            "worker_rss_mb": [round(rss_first / 2**20, 1), round(rss_total / 2**20, 1)],
            "ratio": round(rss_total / rss_first, 3), "target_ratio_at_most": 1.10,
            "wall_s": round(wall, 1)}


def campaign_bench() -> dict:
    return {"throughput": throughput(), "worker_memory": worker_memory()}
