"""Campaigns: specs, draws, the embedded and an external Dask cluster, a killed worker, an
interrupted campaign resumed, replays, and the report's statistics.

Every cluster here is real: the embedded LocalCluster of ``airship campaign``, or a
``dask scheduler`` and ``dask worker`` processes started on loopback and stopped by the test.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from gcs_tools.campaign import runs as R
from gcs_tools.campaign import spec as S
from gcs_tools.campaign.report import paired, wilson
from gcs_tools.cli import main
from sitl.scenarios import get_scenario

AIRSHIP = [sys.executable, "-m", "gcs_tools.cli"]
DASK = [sys.executable, "-m", "dask"]

SPEC = """
name = "test"
controllers = ["bsmc2", "do-bsmc2"]
scenarios = ["I", "III"]
disturbance_scales = [0.0127]
duration = {duration}
runs = {runs}
seed = 7

[params]
SCHED_CTRL_HZ = 50

[factors.start_north]
distribution = "uniform"
min = -0.01
max = 0.01

[factors.gust_start]
distribution = "normal"
mean = 5.0
std = 2.0
min = 0.0

[factors.gust_heading_deg]
distribution = "choice"
values = [0, 90, 180]

[factors.turbulence_sigma]
distribution = "uniform"
min = 0.0
max = 0.3
"""


def write_spec(tmp_path, name="spec.toml", duration=8.0, runs=3, text=None) -> str:
    path = tmp_path / name
    path.write_text(text if text is not None else SPEC.format(duration=duration, runs=runs))
    return str(path)


def rows_of(folder) -> list[dict]:
    rows = pq.read_table(os.path.join(folder, "runs.parquet")).to_pylist()
    for r in rows:
        r.pop("wall_s")
    return rows


# --- the spec ------------------------------------------------------------------------------


BAD = [
    ('controllers = ["bsmc2", "pid"]', "controllers", "unknown 'pid'"),
    ("runs = -1", "runs", "between 1"),
    ("[factors.start_east]\ndistribution = \"uniform\"\nmin = 1.0\nmax = -1.0",
     "factors.start_east", "min 1 > max -1"),
    ("", "seed", "missing"),
    ('scenarios = ["IV"]', "scenarios", "unknown 'IV'"),
    ("[factors.wobble]\ndistribution = \"uniform\"\nmin = 0\nmax = 1", "factors.wobble",
     "unknown factor"),
    ("[params]\nNOPE = 1", "params.NOPE", "unknown parameter"),
    ("duration = 0", "duration", "> 0"),
]


@pytest.mark.parametrize("line, field, words", BAD)
def test_a_bad_spec_exits_2_naming_the_field_and_writes_nothing(tmp_path, capsys, line, field,
                                                                words):
    base = {"controllers": 'controllers = ["bsmc2"]', "runs": "runs = 2", "seed": "seed = 1",
            "scenarios": 'scenarios = ["I"]', "duration": "duration = 5"}
    key = line.split(" ")[0]
    if key in base:
        base[key] = line
    text = "\n".join(v for k, v in base.items() if not (field == "seed" and k == "seed"))
    text += "\ndisturbance_scales = [0.01]\n"
    if key not in base:
        text += line + "\n"
    out = tmp_path / "out"
    assert main(["campaign", write_spec(tmp_path, text=text), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{field}:" in err and words in err, err
    assert not out.exists()


def test_bad_arguments_exit_2_without_a_traceback(tmp_path):
    spec = write_spec(tmp_path)
    for args, words in ((["--workers", "0"], "workers"),
                        (["--scheduler", "localhost:8786"], "tcp://HOST:PORT"),
                        (["--replay", "I-s0.0127-bsmc2-99999"], "no run"),
                        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
                         "--workers sizes the embedded cluster")):
        p = subprocess.run(AIRSHIP + ["campaign", spec, "--out", str(tmp_path / "o")] + args,
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and words in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run(AIRSHIP + ["campaign", str(tmp_path / "none.toml"), "--out", "x"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "none.toml" in p.stderr
    assert not (tmp_path / "o").exists()


def test_draws_are_common_to_every_controller_and_derive_from_seed_and_index(tmp_path):
    spec, _ = S.load(write_spec(tmp_path, runs=40))
    runs = spec.all_runs()
    assert len(runs) == 2 * 2 * 40 and len({r.run_id for r in runs}) == len(runs)
    # the same index: the same draws and seed whatever the controller or scenario
    assert spec.draws(3) == spec.draws(3) and spec.run_seed(3) == spec.run_seed(3)
    assert spec.draws(3) != spec.draws(4)
    d = [spec.draws(i) for i in range(40)]
    assert all(-0.01 <= x["start_north"] <= 0.01 and x["gust_start"] >= 0.0 for x in d)
    assert {x["gust_heading_deg"] for x in d} == {0.0, 90.0, 180.0}
    # another base seed, other draws; a factor's draws do not depend on the other factors
    other = S.parse({**spec.as_dict(), "seed": 8})
    assert other.draws(3) != spec.draws(3)
    fewer = S.parse({**spec.as_dict(), "factors": {"start_north": spec.as_dict()["factors"][
        "start_north"]}})
    assert fewer.draws(5)["start_north"] == spec.draws(5)["start_north"]
    assert fewer.digest != spec.digest and S.parse(spec.as_dict()).digest == spec.digest


def test_a_run_without_factors_flies_the_preset_scenario(tmp_path):
    spec = S.parse({"controllers": ["bsmc2"], "scenarios": ["III"],
                    "disturbance_scales": [0.0127], "duration": 5.0, "runs": 1, "seed": 0})
    run = spec.all_runs()[0]
    assert R.scenario_of(spec, run, {}) == get_scenario("III", disturbance_scale=0.0127)
    drawn = R.scenario_of(spec, run, {"aero_xy": 1.5, "gust_heading_deg": 90.0,
                                      "start_east": 3.0, "disturbance_azimuth_deg": 90.0})
    assert drawn.env.aero_delta[0] == pytest.approx(0.5)
    assert drawn.env.gust.heading == pytest.approx(math.pi / 2)
    assert drawn.initial.p_n[1] == 3.0
    f0, f1 = get_scenario("I", 1.0).env.scaled_disturbance, drawn.env.scaled_disturbance
    assert f1[0] == pytest.approx(-f0[1] * 0.0127) and f1[1] == pytest.approx(f0[0] * 0.0127)


# --- flying ----------------------------------------------------------------------------------


def _start_cluster(tmp_path, workers=2, nanny=False):
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen(DASK + ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                      "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                                      "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    deadline = time.monotonic() + 60
    while not sched_file.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(0.3)
    address = json.loads(sched_file.read_text())["address"]
    for _ in range(workers):
        procs.append(subprocess.Popen(
            DASK + ["worker", "--scheduler-file", str(sched_file), "--nthreads", "1",
                    "--host", "127.0.0.1", "--no-dashboard",
                    "--nanny" if nanny else "--no-nanny"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return address, procs


def _stop(procs):
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()


@pytest.fixture
def cluster(tmp_path):
    address, procs = _start_cluster(tmp_path)
    yield address, procs
    _stop(procs)


def test_embedded_and_external_clusters_fly_identical_rows_and_replays_match(tmp_path,
                                                                             cluster):
    spec = write_spec(tmp_path)
    a, b = tmp_path / "embedded", tmp_path / "external"
    assert main(["campaign", spec, "--out", str(a), "--workers", "2"]) == 0
    assert main(["campaign", spec, "--out", str(b), "--scheduler", cluster[0],
                 "--no-report"]) == 0
    ra, rb = rows_of(a), rows_of(b)
    assert len(ra) == 12 and ra == rb
    assert not any(r["error"] for r in ra) and all(r["steady_rms_error_m"] > 0 for r in ra)
    meta = pq.read_schema(a / "runs.parquet").metadata
    assert json.loads(meta[b"airship.spec"])["seed"] == 7 and b"cores" in meta[
        b"airship.machine"]
    report = (a / "report.md").read_text()
    assert "do-bsmc2 - bsmc2" in report and "fig-III-s0.0127.png" in report
    assert (a / "fig-III-s0.0127.png").stat().st_size > 1000
    # the same spec again: nothing to fly
    p = subprocess.run(AIRSHIP + ["campaign", spec, "--out", str(a), "--no-report"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and json.loads(p.stdout)["flown"] == 0
    # another spec into the same folder is refused
    other = write_spec(tmp_path, "other.toml", runs=4)
    assert main(["campaign", other, "--out", str(a)]) == 2
    # a replay of any row reproduces it
    for row in (ra[0], ra[-1]):
        assert main(["campaign", spec, "--out", str(a), "--replay", row["run_id"]]) == 0
        got = json.loads((a / "replay" / row["run_id"] / "metrics.json").read_text())
        got.pop("wall_s")
        assert got == row
        assert (a / "replay" / row["run_id"] / "position_error.png").exists()


def test_a_worker_killed_mid_campaign_loses_and_duplicates_nothing(tmp_path, cluster):
    address, procs = cluster
    spec = write_spec(tmp_path, duration=60.0, runs=15)
    out = tmp_path / "out"
    camp = subprocess.Popen(AIRSHIP + ["campaign", spec, "--out", str(out), "--scheduler",
                                       address, "--no-report"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list((out / "parts").glob("*.parquet")) if (out / "parts").exists() else True:
        assert time.monotonic() < deadline and camp.poll() is None
        time.sleep(0.05)
    procs[1].send_signal(signal.SIGKILL)
    assert camp.poll() is None  # killed mid-campaign
    at_kill = sum(pq.read_table(p).num_rows for p in (out / "parts").glob("*.parquet"))
    stdout, stderr = camp.communicate(timeout=300)
    assert camp.returncode == 0, stderr
    assert json.loads(stdout)["failed"] == 0 and at_kill < 60
    ids = [r["run_id"] for r in rows_of(out)]
    assert len(ids) == len(set(ids)) == 60
    assert sorted(ids) == sorted(r.run_id for r in S.load(spec)[0].all_runs())


def test_an_interrupted_campaign_resumes_flying_only_the_missing_runs(tmp_path):
    spec = write_spec(tmp_path, duration=60.0, runs=10)
    whole, out = tmp_path / "whole", tmp_path / "out"
    camp = subprocess.Popen(AIRSHIP + ["campaign", spec, "--out", str(out), "--workers", "2",
                                       "--no-report"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list((out / "parts").glob("*.parquet")) if (out / "parts").exists() else True:
        assert time.monotonic() < deadline and camp.poll() is None
        time.sleep(0.05)
    camp.send_signal(signal.SIGINT)
    _, stderr = camp.communicate(timeout=120)
    assert camp.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    kept = sum(pq.read_table(p).num_rows for p in (out / "parts").glob("*.parquet"))
    assert 0 < kept < 40
    p = subprocess.run(AIRSHIP + ["campaign", spec, "--out", str(out), "--workers", "2",
                                  "--no-report"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["flown"] == 40 - kept
    assert main(["campaign", spec, "--out", str(whole), "--workers", "2", "--no-report"]) == 0
    assert rows_of(out) == rows_of(whole)


def test_a_failing_run_is_a_row_with_its_error(tmp_path):
    text = SPEC.format(duration=3.0, runs=2).replace(
        'scenarios = ["I", "III"]', 'scenarios = ["III"]') + (
        '\n[factors.gust_length]\ndistribution = "uniform"\nmin = -10.0\nmax = -5.0\n')
    spec = write_spec(tmp_path, text=text)
    out = tmp_path / "out"
    assert main(["campaign", spec, "--out", str(out), "--workers", "1"]) == 0
    rows = rows_of(out)
    assert len(rows) == 4 and all("gust H must be a positive distance" in r["error"]
                                  for r in rows)
    assert all(r["gust_length"] < 0 and r["steady_rms_error_m"] is None for r in rows)
    assert "Failed runs" in (out / "report.md").read_text()


# --- the report's statistics -----------------------------------------------------------------


def test_wilson_interval_and_paired_statistics():
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    rng = np.random.default_rng(0)
    a = np.array([1.0, 2.0, 3.0, math.inf, math.inf])
    b = np.array([2.0, 2.0, 1.0, 5.0, math.inf])
    s = paired(a, b, rng)
    # differences -1, 0, 2, inf, tie (both lost): median 0, wins (1 + 0.5 + 0.5) / 5
    assert s["median"] == 0.0 and s["wins"] == pytest.approx(0.4) and s["n"] == 5
    assert s["low"] <= s["median"] <= s["high"]


def test_the_guide_names_every_factor_and_distribution_and_its_spec_parses():
    root = os.path.join(os.path.dirname(__file__), "..")
    guide = open(os.path.join(root, "docs", "campaigns.md")).read()
    for name in list(S.FACTORS) + list(S.DISTRIBUTIONS):
        assert f"`{name}`" in guide, name
    spec, _ = S.load(os.path.join(root, "docs", "campaigns", "small.toml"))
    assert len(spec.all_runs()) >= 8


def test_a_damaged_part_is_set_aside_and_its_runs_flown_again(tmp_path):
    from gcs_tools.campaign.store import Store, held_rows

    spec, text = S.load(write_spec(tmp_path, duration=3.0, runs=1))
    out = tmp_path / "out"
    store = Store(str(out), spec, text, {})
    first = R.fly_run(spec, spec.all_runs()[0])
    store.add(first)
    store.flush()
    (out / "parts" / "part-9.parquet").write_bytes(b"not parquet")
    assert set(held_rows(str(out))) == {first["run_id"]}  # read, nothing written
    assert (out / "parts" / "part-9.parquet").exists()
    again = Store(str(out), spec, text, {})
    assert again.done == {first["run_id"]}
    assert (out / "parts" / "part-9.parquet.damaged").exists()
