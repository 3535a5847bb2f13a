"""One run of a campaign: its scenario from the run's draws, its flight in process, its row.

This is what a worker executes. The scenario is the preset of :mod:`sitl.scenarios` with only
the drawn factors changed, so a spec that randomises nothing flies exactly what
``airship compare`` flies. A factor acts only where its scenario has the effect it changes (the
eq. (67) factors in II and III, the gust's in III); its drawn value is in the row either way.
A run that raises is a row with its error, not a lost campaign.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

from airship.physics import vehicle as V
from airship.physics.constants import DEG
from airship.physics.state import State
from gcs_tools import version
from gcs_tools.campaign.spec import FACTORS, CampaignSpec, Run
from gcs_tools.sim import Flight, fly
from gcs_tools.studies.metrics import metrics
from sitl.scenarios import INITIAL_STATE, Scenario, get_scenario

AXES_ATT = ("roll", "pitch", "yaw")
AXES_NU = ("u", "v", "w", "p", "q", "r")

# The metrics of metrics.json a row holds: name -> column suffixes (None: a scalar).
METRIC_FIELDS = {
    "duration_s": None, "lost_control_at_s": None, "lost_control_reason": None,
    "approach_time_2m_s": None, "peak_error_m": None, "saturated_time_s": None,
    "steady_from_s": None, "steady_rms_error_m": None, "rms_error_after_60s_m": None,
    "max_error_after_60s_m": None, "final_error_m": None, "settling_time_2m_s": None,
    "rms_attitude_error_deg": AXES_ATT, "observer_rms_error": AXES_NU,
    "saturated_fraction": None, "peak_thrust_N": None,
}
STRING_COLUMNS = ("run_id", "controller", "scenario", "vehicle", "lost_control_reason", "error",
                  "version")
INT_COLUMNS = ("index", "seed")


def metric_columns() -> list[str]:
    cols = []
    for k, axes in METRIC_FIELDS.items():
        cols += [k] if axes is None else [f"{k}_{a}" for a in axes]
    return cols


def columns(spec: CampaignSpec) -> list[str]:
    """A campaign's columns, in order: the run, its draws, its metrics, its bookkeeping."""
    return (["run_id", "index", "seed", "controller", "scenario", "disturbance_scale",
             "vehicle"] + [f.name for f in spec.factors] + metric_columns()
            + ["error", "wall_s", "version"])


def scenario_of(spec: CampaignSpec, run: Run, draws: dict[str, float]) -> Scenario:
    """The scenario run ``run`` flies: the preset, changed by exactly the drawn factors."""
    v = {k: d[2] for k, d in FACTORS.items()} | draws
    sigma = v["turbulence_sigma"]
    sc = get_scenario(run.scenario, disturbance_scale=run.disturbance_scale,
                      gust_start=v["gust_start"],
                      gust_h=v["gust_length"] if "gust_length" in draws else None,
                      turbulence_seed=spec.run_seed(run.index) if sigma > 0.0 else None,
                      turbulence_sigma=max(sigma, 0.0))
    env = sc.env
    if env.gust is not None:
        env = replace(env, gust=replace(env.gust, u_ref=v["gust_speed"],
                                        heading=v["gust_heading_deg"] * DEG))
    aero = {k: v[k] for k in ("aero_xy", "aero_z", "aero_moment")}
    slope = {k: v[k + "_slope"] for k in aero}
    if any(k in draws for k in aero):
        env = replace(env, aero_delta=tuple(x - 1.0 for x in aero.values()))
    if any(k + "_slope" in draws for k in aero):
        env = replace(env, aero_slope=tuple(slope.values()))
    env = replace(env, disturbance_azimuth=v["disturbance_azimuth_deg"] * DEG)
    start = INITIAL_STATE
    if any(k.startswith("start_") for k in draws):
        p0 = start.p_n
        start = State(p_n=(p0[0] + v["start_north"], p0[1] + v["start_east"],
                           p0[2] + v["start_down"]),
                      euler=(0.0, 0.0, v["start_heading_deg"] * DEG),
                      v_b=(v["start_speed"], 0.0, 0.0), w_b=(0.0, 0.0, 0.0))
    return replace(sc, env=env, initial=start)


def base_row(spec: CampaignSpec, run: Run) -> dict:
    """The row of ``run`` before its flight: what it is and what it drew."""
    row = dict.fromkeys(columns(spec))
    row.update(run_id=run.run_id, index=run.index, seed=spec.run_seed(run.index),
               controller=run.controller, scenario=run.scenario,
               disturbance_scale=run.disturbance_scale, vehicle=spec.vehicle, error="",
               version=version())
    return row


def _finite(v):
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v


def fly_one(spec: CampaignSpec, run: Run) -> tuple[Flight | None, dict]:
    """Fly ``run``: its flight (None if it failed) and its row."""
    t0 = time.perf_counter()
    row = base_row(spec, run)
    flight = None
    try:
        draws = spec.draws(run.index)
        row.update(draws)
        flight = fly(run.controller, scenario_of(spec, run, draws),
                     V.get_profile(spec.vehicle), duration=spec.duration,
                     params=dict(spec.params))
        m = metrics(flight)
        for k, axes in METRIC_FIELDS.items():
            if axes is None:
                row[k] = _finite(m[k])
            else:
                vals = m[k] or [None] * len(axes)
                row.update({f"{k}_{a}": _finite(x) for a, x in zip(axes, vals, strict=True)})
    except Exception as exc:  # the run's failure is its row
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    return flight, row


def fly_run(spec: CampaignSpec, run: Run) -> dict:
    """A worker's task: the row of ``run``."""
    return fly_one(spec, run)[1]


def warm() -> None:
    """Load the harness's compiled kernels (numba's cache) before the first run."""
    fly("do-bsmc2", get_scenario("III", disturbance_scale=0.0127), V.PAPER_DT, duration=0.05)
