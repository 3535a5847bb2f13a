"""`airship fly`: the helix uploaded as a mission and flown by the two processes in lockstep.

The same 600 s of Scenario I are flown once in process on the analytic helix of eq. (66); both
mission forms must track it as well (RMS error after 60 s within 20 %), report the items
reached in order, and keep every telemetry sample of both processes on board.

The scale is 0.0075, holdable with a margin, not the edge of authority (0.0127, `make demo`'s):
there the joining is authority-limited (surfaces at their limits from 2 s to 100 s) and the
tail of its transient, which the RMS after 60 s measures, is bimodal. Moving the analytic
helix's start by up to 1 cm gives about 1.55 or 2.3 m; at 0.0075 it gives 0.231-0.240 m, and the
waypoint form 0.24 m at 36 and 72 points per turn (docs/missions.md).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from airship import topics
from airship.physics import vehicle as V
from gcs_tools.studies.fly import run_fly
from gcs_tools.sim import fly
from gcs_tools.studies.metrics import metrics
from gcs_tools.ground.record import flight_arrays, load_record
from sitl.scenarios import get_scenario

SCALE = 0.0075
DURATION = 600.0


def _rms_after(arrays: dict, t0: float) -> float:
    late = arrays["t"] >= t0
    err = np.linalg.norm(arrays["p"][late] - arrays["p_r"][late], axis=1)
    return float(np.sqrt(np.mean(err**2)))


@pytest.fixture(scope="module")
def in_process():
    f = fly("do-bsmc2", get_scenario("I", disturbance_scale=SCALE), V.PAPER_DT, DURATION,
            wire=True)
    return {**metrics(f), "rms_after_150": _rms_after(f.arrays(), 150.0)}


@pytest.mark.slow
@pytest.mark.parametrize("form", ["loiter", "waypoints"])
def test_the_uploaded_helix_flies_like_the_analytic_one(tmp_path, in_process, form):
    m = run_fly("I", "do-bsmc2", duration=DURATION, out=str(tmp_path), form=form,
                disturbance_scale=SCALE, quiet=True)
    assert m["lost_control_at_s"] is None
    # Both forms fly the analytic helix to the items' resolution (test_mission_reference.py).
    ratio = m["rms_error_after_60s_m"] / in_process["rms_error_after_60s_m"]
    assert 0.8 < ratio < 1.2, (m["rms_error_after_60s_m"], in_process["rms_error_after_60s_m"])
    steady = _rms_after(flight_arrays(load_record(tmp_path / "telemetry.jsonl")), 150.0)
    # Steady tracking (6-9 cm, the guider's lag on the circle): within 3 cm of the analytic.
    assert abs(steady - in_process["rms_after_150"]) < 0.03, (steady,
                                                               in_process["rms_after_150"])
    reached = m["items_reached"]
    assert reached and reached == sorted(set(reached)), reached
    if form == "waypoints":
        assert len(reached) > 30  # one per 10 degrees of the 2 turns flown
    assert (tmp_path / "report.md").exists() and (tmp_path / "flight.tlog").stat().st_size
    assert json.loads((tmp_path / "metrics.json").read_text())["mission_form"] == form
    assert m["two_process"]["exit_codes"] == {"sitl": 0, "autopilot": 0}

    # The processes' onboard logs hold every documented topic at its documented rate, and
    # every sample each published: no gap in any topic's numbers.
    rec = load_record(tmp_path / "telemetry.jsonl")
    for prefix, declared in (("", topics.AUTOPILOT), ("sitl/", topics.SITL)):
        for name, spec in declared.items():
            seq = rec[prefix + name]["seq"]
            assert list(seq) == list(range(len(seq))), prefix + name
            n = len(rec[prefix + name]["t"])
            want = spec.rate_hz * DURATION
            most = math.inf if spec.on_change else 1.05 * want + 5  # also sent on change
            assert 0.95 * want <= n <= most, (prefix + name, n, want)
