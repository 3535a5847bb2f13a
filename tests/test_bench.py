"""``airship bench``'s two-process sections: parsing the processes' stats, failing softly."""

from __future__ import annotations

import pytest

from gcs_tools.studies import bench, bench_pair
from gcs_tools.rig import last_json
from params import table


def test_last_json_takes_the_stats_line():
    text = '$ python -m sitl ...\nwarning: {not json\n{"a": 1}\n{"speedup": 9.5}\ntrailer\n'
    assert last_json(text) == {"speedup": 9.5}
    assert last_json("no stats here\n[1, 2]\n") == {}


def test_a_failed_flight_is_recorded_not_raised(monkeypatch, tmp_path):
    def boom(*args, **kw):
        raise RuntimeError("no heartbeat")

    monkeypatch.setattr(bench, "rig_flight", boom)
    out = bench.lockstep_bench(seconds=1.0, workdir=tmp_path)
    for name in ("telemetry_off", "telemetry_on", "telemetry_on_ctrl_20hz"):
        assert out[name]["error"] == "no heartbeat"
        assert "telemetry" in out[name]["settings"]
    assert out["settings"]["scenario"] == "I"
    assert bench._section(lambda: 1 / 0) == {"error": "ZeroDivisionError: division by zero"}


@pytest.mark.slow
def test_short_lockstep_flight(tmp_path):
    res = bench.rig_flight(tmp_path / "rig", 2.0, telemetry=False,
                           autopilot_args=["--arm", "--mode", "AUTO"], timeout=60.0)
    assert res["sitl"]["steps"] == 200 and res["sitl"]["speedup"] > 0.0
    assert res["autopilot"]["ticks"] >= 200 and res["autopilot"]["cycle_us_p50"] > 0.0


def test_the_loopback_floor_is_measured_against_a_real_echo_process():
    out = bench_pair.floor_bench(exchanges=400, batches=2)
    assert len(out["round_trip_us_batches"]) == 2 and out["round_trip_us"] > 0.0
    assert out["lockstep_ceiling_realtime_factor_100hz"] == \
        pytest.approx(out["exchanges_per_s"] / 100.0)


def test_setup_sets_every_parameter_and_the_39_item_mission(tmp_path):
    out = bench_pair.setup_bench(workdir=tmp_path)
    assert out["parameters"] == len(table.TABLE) and out["mission_items"] == 39
    assert 0.0 < out["parameters_s"] < out["total_s"]


@pytest.mark.serial
def test_the_campaign_section_measures_a_real_cluster():
    from gcs_tools.studies.bench_campaign import throughput, worker_memory

    t = throughput(duration=20.0, runs=2)
    assert t["runs"] == 4 and t["failed"] == 0 and t["efficiency"] > 0.0
    m = worker_memory(first=2, total=6, duration=5.0)
    assert m["failed"] == 0 and m["worker_rss_mb"][0] > 50.0 and m["ratio"] > 0.5
