"""Figures of merit of a flight: tracking, attitude, observer error, effort (the fields of
``metrics.json`` that ``airship compare``, ``airship fly`` and ``airship campaign`` write).

The approach and the steady tracking are given apart: the approach is the time until the
position error first comes within 2 m, its peak error and the time the allocation spent
saturated; the steady tracking is the RMS error from ``STEADY_FROM`` s on (300 s of a 600 s
flight; the second half of a flight shorter than 600 s). The paper's figure, the RMS error
after 60 s, is given beside them.
"""

from __future__ import annotations

import numpy as np

from airship.physics import frames

STEADY_FROM = 300.0
"""s: the steady tracking window starts here (or at half the flight, if that is earlier)."""
APPROACH_WITHIN = 2.0
"""m: the approach ends when the position error first comes within this."""


def metrics(f, after: float = 60.0) -> dict:
    """Tracking and effort figures of a flight: a :class:`gcs_tools.sim.Flight` or anything
    with its ``arrays()`` and attributes (a recorded flight)."""
    a = f.arrays()
    t = a["t"]
    err = np.linalg.norm(a["p"] - a["p_r"], axis=1)
    late = t >= after
    att_err = a["eta"] - a["eta_d"]
    att_err[:, 2] = frames.wrap_angles(att_err[:, 2])
    settle = None
    bad = np.where(err > 2.0)[0]
    if len(bad) == 0:
        settle = 0.0
    elif bad[-1] + 1 < len(t):
        settle = float(t[bad[-1] + 1])
    obs_err = a["f_hat"] - a["f_true"]
    thrust = np.abs(a["cmd"][:, :2]).max() if len(t) else 0.0
    duration = float(t[-1]) if len(t) else 0.0
    steady_from = min(STEADY_FROM, 0.5 * duration)
    steady = t >= steady_from
    near = np.where(err <= APPROACH_WITHIN)[0]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return {
        "controller": f.controller, "scenario": f.scenario, "profile": f.profile,
        "disturbance_scale": f.disturbance_scale,
        "duration_s": duration,
        "lost_control_at_s": f.lost_control_at, "lost_control_reason": f.lost_reason,
        "rms_error_after_60s_m": float(np.sqrt(np.mean(err[late] ** 2))) if late.any() else None,
        "max_error_after_60s_m": float(err[late].max()) if late.any() else None,
        "final_error_m": float(err[-1]),
        "approach_time_2m_s": float(t[near[0]]) if len(near) else None,
        "peak_error_m": float(err.max()),
        "saturated_time_s": float(np.count_nonzero(a["saturated"]) * dt),
        "steady_from_s": steady_from,
        "steady_rms_error_m": float(np.sqrt(np.mean(err[steady] ** 2))) if steady.any()
        else None,
        "settling_time_2m_s": settle,
        "rms_attitude_error_deg": [float(v) for v in np.degrees(
            np.sqrt(np.mean(att_err[late] ** 2, axis=0)))] if late.any() else None,
        "observer_rms_error": [float(v) for v in np.sqrt(np.mean(obs_err[late] ** 2, axis=0))]
        if late.any() else None,
        "saturated_fraction": float(np.mean(a["saturated"])),
        "peak_thrust_N": float(thrust),
        "wall_s": f.wall_s,
        "realtime_factor": duration / f.wall_s if f.wall_s > 0 else None,
    }
